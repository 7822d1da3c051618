//! How a process joins the Zenoh network, TLS included, and the checks that turn a wrong
//! setting into a clear error before Zenoh sees it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trackdrop_config::{require, Invalid};
use zenoh::Wait;

use crate::OpenError;

/// The defaults keep a process on this machine: no multicast scouting (which would announce
/// the vehicle on every interface) and loopback endpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` or `tls/0.0.0.0:7448`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// Needed by every `tls/` endpoint.
    pub tls: Option<ZenohTls>,
}

/// TLS for `tls/` endpoints: the certificate authority both sides trust, and this process's
/// own certificate. With `mutual` a listener admits only peers that show a certificate from
/// that authority, and a connecting process shows its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohTls {
    /// PEM: the authority that signed the other side's certificate.
    pub root_ca_certificate: PathBuf,
    /// PEM: this process's certificate (its names must match the address peers dial).
    pub certificate: Option<PathBuf>,
    /// PEM: the certificate's private key.
    pub private_key: Option<PathBuf>,
    #[serde(default = "mutual_by_default")]
    pub mutual: bool,
}

fn mutual_by_default() -> bool {
    true
}

impl Default for ZenohSettings {
    fn default() -> Self {
        Self {
            mode: "peer".to_owned(),
            listen: vec!["tcp/127.0.0.1:0".to_owned()],
            connect: Vec::new(),
            multicast_scouting: false,
            tls: None,
        }
    }
}

const MODES: [&str; 3] = ["peer", "client", "router"];

fn is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
}

impl ZenohSettings {
    /// A client of the given endpoints (how ground tools and the gateway join a router).
    pub fn client(connect: Vec<String>, tls: Option<ZenohTls>) -> Self {
        Self {
            mode: "client".to_owned(),
            listen: Vec::new(),
            connect,
            multicast_scouting: false,
            tls,
        }
    }

    /// Makes the TLS files' paths relative to `base` (the folder of the file that named them).
    pub fn resolve(&mut self, base: &Path) {
        if let Some(tls) = &mut self.tls {
            tls.resolve(base);
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        require(
            MODES.contains(&self.mode.as_str()),
            "mode",
            &self.mode,
            &format!("is none of {}", MODES.join(", ")),
        )?;
        let listens_tls = self.listen.iter().any(|e| is_tls(e));
        let connects_tls = self.connect.iter().any(|e| is_tls(e));
        match &self.tls {
            None if listens_tls || connects_tls => Err(Invalid::new(
                "tls",
                "a tls/ endpoint needs tls settings (root_ca_certificate, certificate, private_key)",
            )),
            None => Ok(()),
            Some(tls) => {
                let has_identity = tls.certificate.is_some() && tls.private_key.is_some();
                if tls.certificate.is_some() != tls.private_key.is_some() {
                    Err(Invalid::new(
                        "tls",
                        "certificate and private_key go together",
                    ))
                } else if (listens_tls || tls.mutual) && !has_identity {
                    Err(Invalid::new(
                        "tls",
                        format!(
                            "{} needs this side's certificate and private_key",
                            if listens_tls {
                                "listening on tls/"
                            } else {
                                "mutual TLS"
                            }
                        ),
                    ))
                } else {
                    Ok(())
                }
            }
        }
    }

    pub fn to_config(&self) -> Result<zenoh::Config, OpenError> {
        let invalid = |reason: String| OpenError::Connect { reason };
        self.validate().map_err(|e| invalid(e.to_string()))?;
        let mut settings = vec![
            ("mode", serde_json::json!(self.mode)),
            ("listen/endpoints", serde_json::json!(self.listen)),
            ("connect/endpoints", serde_json::json!(self.connect)),
            (
                "scouting/multicast/enabled",
                serde_json::json!(self.multicast_scouting),
            ),
        ];
        if let Some(tls) = &self.tls {
            settings.extend(tls.settings()?);
        }
        let mut config = zenoh::Config::default();
        for (key, value) in settings {
            config
                .insert_json5(key, &value.to_string())
                .map_err(|e| invalid(format!("zenoh setting {key} = {value}: {e}")))?;
        }
        Ok(config)
    }

    pub fn open(&self) -> Result<zenoh::Session, OpenError> {
        zenoh::open(self.to_config()?)
            .wait()
            .map_err(|e| OpenError::Connect {
                reason: format!("cannot open a zenoh session: {e}"),
            })
    }
}

impl ZenohTls {
    /// Makes the files' paths relative to `base` (the folder of the file that named them).
    pub fn resolve(&mut self, base: &Path) {
        for path in [
            Some(&mut self.root_ca_certificate),
            self.certificate.as_mut(),
        ]
        .into_iter()
        .chain([self.private_key.as_mut()])
        .flatten()
        {
            *path = base.join(&*path);
        }
    }

    /// Zenoh's keys for these files; one identity serves both roles (listening and dialling).
    fn settings(&self) -> Result<Vec<(&'static str, serde_json::Value)>, OpenError> {
        let readable = |path: &Path| -> Result<serde_json::Value, OpenError> {
            std::fs::metadata(path).map_err(|e| OpenError::Connect {
                reason: format!("zenoh.tls: cannot read {}: {e}", path.display()),
            })?;
            Ok(serde_json::json!(path.to_string_lossy()))
        };
        let mut settings = vec![
            (
                "transport/link/tls/root_ca_certificate",
                readable(&self.root_ca_certificate)?,
            ),
            (
                "transport/link/tls/enable_mtls",
                serde_json::json!(self.mutual),
            ),
        ];
        if let (Some(certificate), Some(key)) = (&self.certificate, &self.private_key) {
            let (certificate, key) = (readable(certificate)?, readable(key)?);
            settings.extend([
                ("transport/link/tls/listen_certificate", certificate.clone()),
                ("transport/link/tls/connect_certificate", certificate),
                ("transport/link/tls/listen_private_key", key.clone()),
                ("transport/link/tls/connect_private_key", key),
            ]);
        }
        Ok(settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tls(certificate: bool, mutual: bool) -> Option<ZenohTls> {
        Some(ZenohTls {
            root_ca_certificate: "ca.pem".into(),
            certificate: certificate.then(|| "me.pem".into()),
            private_key: certificate.then(|| "me.key".into()),
            mutual,
        })
    }

    #[test]
    fn tls_endpoints_need_what_their_role_needs() {
        let listen = |tls| ZenohSettings {
            mode: "router".into(),
            listen: vec!["tls/0.0.0.0:7448".into()],
            tls,
            ..Default::default()
        };
        let dial = |tls| ZenohSettings::client(vec!["tls/uav1:7448".into()], tls);
        let cases = [
            (listen(None), Some("needs tls settings")),
            (listen(tls(false, false)), Some("listening on tls/")),
            (listen(tls(true, true)), None),
            (dial(tls(false, true)), Some("mutual TLS needs")),
            // Server-only TLS: the client checks the router, the router admits anyone.
            (dial(tls(false, false)), None),
            (dial(tls(true, true)), None),
        ];
        for (settings, expected) in cases {
            match (settings.validate(), expected) {
                (Ok(()), None) => {}
                (Err(e), Some(part)) => assert!(e.to_string().contains(part), "{e}"),
                (got, _) => panic!("{settings:?}: {got:?}, expected {expected:?}"),
            }
        }
        let mut half = dial(tls(true, true));
        half.tls.as_mut().unwrap().private_key = None;
        assert!(half
            .validate()
            .unwrap_err()
            .to_string()
            .contains("go together"));
        let odd = ZenohSettings {
            mode: "server".into(),
            ..Default::default()
        };
        assert!(odd
            .validate()
            .unwrap_err()
            .to_string()
            .contains("mode: \"server\" is none of"));
    }

    #[test]
    fn tls_paths_resolve_against_the_files_folder() {
        let mut settings = ZenohSettings::client(vec![], tls(true, true));
        settings.resolve(Path::new("/etc/trackdrop"));
        let tls = settings.tls.unwrap();
        assert_eq!(tls.root_ca_certificate, Path::new("/etc/trackdrop/ca.pem"));
        assert_eq!(
            tls.private_key.as_deref(),
            Some(Path::new("/etc/trackdrop/me.key"))
        );
    }
}
