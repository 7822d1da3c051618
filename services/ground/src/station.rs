//! The station's config: where the dashboard is served and the vehicles it follows, each with
//! its link and the operator key that signs its commands. `trackdrop ground --config FILE`
//! reads it; the one-vehicle flags make the same thing.

use std::collections::HashSet;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trackdrop_bus::zenoh::ZenohTls;
use trackdrop_messages::Name;
use trackdrop_runtime::{load_config, require, ConfigError, Invalid, ServiceConfig};

use crate::link::VehicleLink;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleEntry {
    pub name: String,
    pub connect: Vec<String>,
    #[serde(default)]
    pub tls: Option<ZenohTls>,
    /// The operator's private key for this vehicle; without it the station only watches it.
    #[serde(default)]
    pub key: Option<PathBuf>,
    #[serde(default = "defaults::key_id")]
    pub key_id: u32,
}

impl VehicleEntry {
    pub fn link(&self) -> VehicleLink {
        VehicleLink {
            vehicle: self.name.clone(),
            connect: self.connect.clone(),
            tls: self.tls.clone(),
        }
    }
}

mod defaults {
    pub fn key_id() -> u32 {
        1
    }
    pub fn listen() -> std::net::SocketAddr {
        ([127, 0, 0, 1], 8080).into()
    }
    pub fn authorize_s() -> f64 {
        120.0
    }
    /// Foxglove's own default, so that its "Open connection" finds the station as it is.
    pub fn foxglove() -> super::FoxgloveListen {
        super::FoxgloveListen::On(([127, 0, 0, 1], 8765).into())
    }
}

/// Where Foxglove live is served, or `off`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum FoxgloveListen {
    On(SocketAddr),
    Off,
}

impl std::str::FromStr for FoxgloveListen {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "off" => Ok(Self::Off),
            address => address.parse().map(Self::On).map_err(|e| {
                format!("`{address}` is neither `off` nor an address (HOST:PORT): {e}")
            }),
        }
    }
}

impl TryFrom<String> for FoxgloveListen {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<FoxgloveListen> for String {
    fn from(listen: FoxgloveListen) -> String {
        match listen {
            FoxgloveListen::On(address) => address.to_string(),
            FoxgloveListen::Off => "off".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// Where the dashboard is served (keep it on loopback or a trusted network).
    #[serde(default = "defaults::listen")]
    pub listen: SocketAddr,
    /// How long an authorization from the page holds.
    #[serde(default = "defaults::authorize_s")]
    pub authorize_s: f64,
    /// Where Foxglove's WebSocket protocol is served (`off`: not at all).
    #[serde(default = "defaults::foxglove")]
    pub foxglove: FoxgloveListen,
    #[serde(rename = "vehicle")]
    pub vehicles: Vec<VehicleEntry>,
}

/// An authorization is for an engagement, not a shift.
const MAX_AUTHORIZE_S: f64 = 3600.0;

impl Default for StationConfig {
    /// No vehicle, so not valid: a station file names at least one.
    fn default() -> Self {
        Self {
            listen: defaults::listen(),
            authorize_s: defaults::authorize_s(),
            foxglove: defaults::foxglove(),
            vehicles: Vec::new(),
        }
    }
}

impl StationConfig {
    /// Reads and checks a station file (as services read theirs); key and certificate paths
    /// become relative to it.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_config(Some(path))
    }
}

impl ServiceConfig for StationConfig {
    fn resolve(&mut self, base: &Path) {
        for vehicle in &mut self.vehicles {
            if let Some(tls) = &mut vehicle.tls {
                tls.resolve(base);
            }
            vehicle.key = vehicle.key.as_ref().map(|k| base.join(k));
        }
    }

    fn validate(&self) -> Result<(), Invalid> {
        if self.vehicles.is_empty() {
            return Err(Invalid::new("vehicle", "no [[vehicle]] entries"));
        }
        require(
            self.authorize_s > 0.0 && self.authorize_s <= MAX_AUTHORIZE_S,
            "authorize_s",
            self.authorize_s,
            &format!("is outside (0, {MAX_AUTHORIZE_S}]"),
        )?;
        let mut names = HashSet::new();
        for vehicle in &self.vehicles {
            let name = &vehicle.name;
            let key = |field: &str| format!("vehicle `{name}` {field}");
            Name::identifier(name).map_err(|e| Invalid::new(key("name"), e.to_string()))?;
            require(names.insert(name), &key("name"), name, "is listed twice")?;
            require(
                !vehicle.connect.is_empty(),
                &key("connect"),
                &vehicle.connect,
                "lists no endpoint",
            )?;
            vehicle
                .link()
                .settings()
                .validate()
                .map_err(|e| e.within(&key("link")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let path = dir.join("station.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn paths_are_relative_to_the_station_file_and_defaults_fill_in() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(
            dir.path(),
            r#"
            [[vehicle]]
            name = "uav1"
            connect = ["tls/localhost:7448"]
            key = "keys/op.key"
            tls = { root_ca_certificate = "tls/ca.pem", certificate = "tls/gs.pem", private_key = "tls/gs.key" }

            [[vehicle]]
            name = "uav2"
            connect = ["tcp/127.0.0.1:7450"]
            "#,
        );
        let config = StationConfig::load(&path).unwrap();
        assert_eq!(config.listen, defaults::listen());
        let [one, two] = &config.vehicles[..] else {
            panic!("two vehicles")
        };
        assert_eq!(
            one.key.as_deref(),
            Some(dir.path().join("keys/op.key").as_path())
        );
        let tls = one.tls.as_ref().unwrap();
        assert_eq!(tls.root_ca_certificate, dir.path().join("tls/ca.pem"));
        assert_eq!(
            tls.private_key.as_deref(),
            Some(dir.path().join("tls/gs.key").as_path())
        );
        assert!(tls.mutual, "mutual TLS unless turned off");
        assert_eq!(
            (two.key.as_ref(), two.key_id, two.tls.as_ref()),
            (None, 1, None)
        );
    }

    #[test]
    fn the_shipped_station_file_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/ground.toml");
        let config = StationConfig::load(&path).unwrap();
        let names: Vec<&str> = config.vehicles.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["uav1", "uav2"]);
        assert!(config
            .vehicles
            .iter()
            .all(|v| v.tls.as_ref().is_some_and(|t| t.mutual)));
    }

    #[test]
    fn mistakes_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            ("listen = \"127.0.0.1:8080\"\n", "missing field `vehicle`"),
            ("vehicle = []\n", "no [[vehicle]] entries"),
            (
                "[[vehicle]]\nname = \"a\"\nconnect = [\"tcp/x:1\"]\n[[vehicle]]\nname = \"a\"\nconnect = [\"tcp/x:2\"]\n",
                "vehicle `a` name: \"a\" is listed twice",
            ),
            (
                "[[vehicle]]\nname = \"a\"\nconnect = [\"tls/x:1\"]\n",
                "vehicle `a` link.tls: a tls/ endpoint needs tls settings",
            ),
            (
                "[[vehicle]]\nname = \"a\"\nconnect = [\"tls/x:1\"]\ntls = { root_ca_certificate = \"ca.pem\" }\n",
                "mutual TLS needs this side's certificate and private_key",
            ),
            (
                "[[vehicle]]\nname = \"a\"\nconnect = []\n",
                "connect: [] lists no endpoint",
            ),
        ];
        for (text, expected) in cases {
            let error = StationConfig::load(&write(dir.path(), text))
                .unwrap_err()
                .to_string();
            assert!(error.contains(expected), "{text}: {error}");
        }
    }
}
