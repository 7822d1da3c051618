//! How the ground reaches one vehicle: its router's Zenoh endpoints and, for `tls/` endpoints,
//! the fleet's CA and this station's certificate (mutual TLS, docs/security.md). The command
//! line's tools and the dashboard share it.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings, ZenohTls};

use crate::GroundError;

#[derive(Debug, Clone, PartialEq)]
pub struct VehicleLink {
    /// The vehicle's id (its deploy file's `vehicle`).
    pub vehicle: String,
    /// Its router's endpoints, e.g. `tls/uav1.local:7448`.
    pub connect: Vec<String>,
    pub tls: Option<ZenohTls>,
}

impl VehicleLink {
    pub fn settings(&self) -> ZenohSettings {
        ZenohSettings::client(self.connect.clone(), self.tls.clone())
    }

    pub fn endpoints(&self) -> String {
        self.connect.join(", ")
    }
}

/// One vehicle's link on the command line (`status`, `tail`, `authorize`, `abort`, `ground`).
#[derive(Debug, Clone, clap::Args)]
pub struct LinkArgs {
    /// The vehicle's Zenoh router: `tcp/HOST:7447`, or `tls/HOST:7448` with --tls-ca.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
    #[arg(long, env = "TRACKDROP_VEHICLE", default_value = "uav1")]
    pub vehicle: String,
    /// For a tls/ endpoint: the fleet's CA certificate (PEM, from `trackdrop certs ca`).
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
    /// For mutual TLS: this station's certificate (from `trackdrop certs issue`).
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
}

impl LinkArgs {
    pub fn link(&self) -> VehicleLink {
        let tls = self.tls_ca.as_ref().map(|ca| ZenohTls {
            root_ca_certificate: ca.clone(),
            certificate: self.tls_cert.clone(),
            private_key: self.tls_key.clone(),
            mutual: self.tls_cert.is_some(),
        });
        VehicleLink {
            vehicle: self.vehicle.clone(),
            connect: vec![self.connect.clone()],
            tls,
        }
    }
}

pub fn connect(link: &VehicleLink) -> Result<ZenohBus, GroundError> {
    let session = link
        .settings()
        .open()
        .map_err(|source| GroundError::Unreachable {
            vehicle: link.vehicle.clone(),
            endpoints: link.endpoints(),
            source,
        })?;
    Ok(ZenohBus::new(session, &link.vehicle))
}

/// [`connect`], trying again until `deadline`: the vehicle may still be starting.
pub fn connect_until(link: &VehicleLink, deadline: Instant) -> Result<ZenohBus, GroundError> {
    loop {
        match connect(link) {
            Ok(bus) => return Ok(bus),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(500)),
        }
    }
}
