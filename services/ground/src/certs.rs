//! A small certificate authority for the Zenoh link's mutual TLS: one CA per fleet, and a
//! certificate for each vehicle's router and each ground station, signed by it. Files are PEM
//! as Zenoh (rustls) reads them; private keys are written readable by their owner only.

use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

#[derive(Debug, thiserror::Error)]
pub enum CertError {
    #[error("{0} exists: remove it first (a new one would not match what was issued before)")]
    Exists(PathBuf),
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read {path} (make the CA first: `trackdrop certs ca`)")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("`{0}` is not a usable certificate name: use letters, digits, '-' and '.'")]
    BadName(String),
    #[error("a router's certificate must name the address stations dial: give `{0}` a --host")]
    NoHost(String),
    #[error("certificate: {0}")]
    Rcgen(#[from] rcgen::Error),
}

/// What a certificate may be used for: a router only answers (TLS server), a station only
/// dials (TLS client), so that one vehicle's certificate never gets into another's router.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    Router,
    Station,
}

/// A certificate and its private key, as PEM.
#[derive(Debug, Clone)]
pub struct Issued {
    pub certificate_pem: String,
    pub private_key_pem: String,
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // A little slack for a ground station whose clock is behind the vehicle's.
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(i64::from(days));
}

fn check_name(name: &str) -> Result<(), CertError> {
    let usable = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.');
    usable
        .then_some(())
        .ok_or_else(|| CertError::BadName(name.to_owned()))
}

/// A self-signed certificate authority named `name`.
pub fn new_ca(name: &str, days: u32) -> Result<Issued, CertError> {
    check_name(name)?;
    let mut params = CertificateParams::new(Vec::new())?;
    params.distinguished_name.push(DnType::CommonName, name);
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut params, days);
    let key = KeyPair::generate()?;
    let certificate = params.self_signed(&key)?;
    Ok(Issued {
        certificate_pem: certificate.pem(),
        private_key_pem: key.serialize_pem(),
    })
}

/// A certificate for `name` in `role`, signed by `ca`, valid for the addresses in `hosts` (what
/// peers dial: a DNS name or an IP address; a router needs at least one).
pub fn issue(
    ca: &Issued,
    name: &str,
    role: Role,
    hosts: &[String],
    days: u32,
) -> Result<Issued, CertError> {
    if role == Role::Router && hosts.is_empty() {
        return Err(CertError::NoHost(name.to_owned()));
    }
    check_name(name)?;
    let ca_key = KeyPair::from_pem(&ca.private_key_pem)?;
    let issuer = Issuer::from_ca_cert_pem(&ca.certificate_pem, ca_key)?;
    let mut names = vec![name.to_owned()];
    names.extend(hosts.iter().filter(|h| *h != name).cloned());
    let mut params = CertificateParams::new(names)?;
    params.distinguished_name.push(DnType::CommonName, name);
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![match role {
        Role::Router => ExtendedKeyUsagePurpose::ServerAuth,
        Role::Station => ExtendedKeyUsagePurpose::ClientAuth,
    }];
    validity(&mut params, days);
    let key = KeyPair::generate()?;
    let certificate = params.signed_by(&key, &issuer)?;
    Ok(Issued {
        certificate_pem: certificate.pem(),
        private_key_pem: key.serialize_pem(),
    })
}

/// `DIR/NAME.pem` and `DIR/NAME.key`.
pub fn paths(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{name}.pem")),
        dir.join(format!("{name}.key")),
    )
}

fn write_new(path: &Path, text: &str, mode: u32) -> Result<(), CertError> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|source| match source.kind() {
            std::io::ErrorKind::AlreadyExists => CertError::Exists(path.to_owned()),
            _ => CertError::Write {
                path: path.to_owned(),
                source,
            },
        })?;
    file.write_all(text.as_bytes())
        .map_err(|source| CertError::Write {
            path: path.to_owned(),
            source,
        })
}

/// Writes `issued` as `DIR/NAME.pem` and `DIR/NAME.key`, never over existing files.
pub fn save(dir: &Path, name: &str, issued: &Issued) -> Result<(PathBuf, PathBuf), CertError> {
    std::fs::create_dir_all(dir).map_err(|source| CertError::Write {
        path: dir.to_owned(),
        source,
    })?;
    let (certificate, key) = paths(dir, name);
    if key.exists() {
        return Err(CertError::Exists(key));
    }
    write_new(&certificate, &issued.certificate_pem, 0o644)?;
    write_new(&key, &issued.private_key_pem, 0o600)?;
    Ok((certificate, key))
}

pub const CA_NAME: &str = "ca";

/// The CA that `trackdrop certs ca` saved in `dir`.
pub fn load_ca(dir: &Path) -> Result<Issued, CertError> {
    let (certificate, key) = paths(dir, CA_NAME);
    let read = |path: PathBuf| {
        std::fs::read_to_string(&path).map_err(|source| CertError::Read { path, source })
    };
    Ok(Issued {
        certificate_pem: read(certificate)?,
        private_key_pem: read(key)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_issued_certificate_chains_to_its_ca_and_names_its_hosts() {
        let ca = new_ca("fleet", 30).unwrap();
        let hosts = ["localhost".to_owned(), "127.0.0.1".to_owned()];
        let leaf = issue(&ca, "uav1", Role::Router, &hosts, 30).unwrap();
        let (_, parsed) =
            x509_parser::pem::parse_x509_pem(leaf.certificate_pem.as_bytes()).unwrap();
        let cert = parsed.parse_x509().unwrap();
        let (_, ca_pem) = x509_parser::pem::parse_x509_pem(ca.certificate_pem.as_bytes()).unwrap();
        let ca_cert = ca_pem.parse_x509().unwrap();
        assert_eq!(cert.issuer(), ca_cert.subject());
        cert.verify_signature(Some(ca_cert.public_key())).unwrap();
        assert!(ca_cert.is_ca());
        assert!(!cert.is_ca());
        let names: Vec<String> = cert
            .subject_alternative_name()
            .unwrap()
            .unwrap()
            .value
            .general_names
            .iter()
            .map(|n| n.to_string())
            .collect();
        assert_eq!(
            names,
            [
                "DNSName(uav1)",
                "DNSName(localhost)",
                "IPAddress(7f:00:00:01)"
            ]
        );
    }

    #[test]
    fn saving_never_overwrites_and_keeps_the_key_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let ca = new_ca("fleet", 30).unwrap();
        let (_, key) = save(dir.path(), CA_NAME, &ca).unwrap();
        let mode = std::fs::metadata(&key).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        let again = new_ca("fleet", 30).unwrap();
        assert!(matches!(
            save(dir.path(), CA_NAME, &again),
            Err(CertError::Exists(_))
        ));
        assert_eq!(
            load_ca(dir.path()).unwrap().private_key_pem,
            ca.private_key_pem
        );
    }

    #[test]
    fn a_router_only_answers_and_a_station_only_dials() {
        let ca = new_ca("fleet", 30).unwrap();
        let usage = |issued: &Issued| {
            let (_, pem) =
                x509_parser::pem::parse_x509_pem(issued.certificate_pem.as_bytes()).unwrap();
            let cert = pem.parse_x509().unwrap();
            let eku = cert.extended_key_usage().unwrap().unwrap().value.clone();
            (eku.server_auth, eku.client_auth)
        };
        let router = issue(&ca, "uav1", Role::Router, &["uav1.local".into()], 30).unwrap();
        assert_eq!(usage(&router), (true, false));
        let station = issue(&ca, "ground", Role::Station, &[], 30).unwrap();
        assert_eq!(usage(&station), (false, true));
        assert!(matches!(
            issue(&ca, "uav2", Role::Router, &[], 30),
            Err(CertError::NoHost(_))
        ));
    }

    #[test]
    fn names_that_are_not_host_names_are_refused() {
        assert!(matches!(new_ca("a/b", 1), Err(CertError::BadName(_))));
        assert!(matches!(new_ca("", 1), Err(CertError::BadName(_))));
    }
}
