//! `trackdrop certs`: the fleet's certificate authority and the certificates it signs for the
//! Zenoh link's mutual TLS (docs/security.md).

use std::path::PathBuf;

use trackdrop_ground::certs;

#[derive(clap::Subcommand)]
pub enum CertsCommand {
    /// Make the fleet's CA: DIR/ca.pem (give it to every vehicle and station) and DIR/ca.key
    /// (keep it off the vehicles).
    Ca {
        #[arg(long)]
        dir: PathBuf,
        #[arg(long, default_value = "trackdrop-fleet")]
        name: String,
        #[arg(long, default_value_t = 3650)]
        days: u32,
    },
    /// Sign a certificate for a vehicle's router or a ground station: DIR/NAME.pem, DIR/NAME.key.
    Issue {
        #[arg(long)]
        dir: PathBuf,
        /// The certificate's name: the vehicle id, or the station's name.
        name: String,
        /// `router` (a vehicle's Zenoh router: answers only) or `station` (dials only).
        #[arg(long, value_enum)]
        role: certs::Role,
        /// An address peers dial this one at (DNS name or IP; repeat for several). A router's
        /// certificate must name the host in the ground's `tls/HOST:PORT`.
        #[arg(long = "host")]
        hosts: Vec<String>,
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
}

pub fn run(command: &CertsCommand) -> anyhow::Result<()> {
    let (dir, name, issued) = match command {
        CertsCommand::Ca { dir, name, days } => (dir, certs::CA_NAME, certs::new_ca(name, *days)?),
        CertsCommand::Issue {
            dir,
            name,
            role,
            hosts,
            days,
        } => {
            let ca = certs::load_ca(dir)?;
            (
                dir,
                name.as_str(),
                certs::issue(&ca, name, *role, hosts, *days)?,
            )
        }
    };
    let (certificate, key) = certs::save(dir, name, &issued)?;
    println!("{}\n{}", certificate.display(), key.display());
    Ok(())
}
