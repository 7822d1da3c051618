//! Mutual TLS on the Zenoh link, with certificates from `certs`: a station with the fleet's
//! certificate reaches the vehicle's router and messages flow; one without a certificate, with
//! another fleet's, or dialling a name the router's certificate does not carry, gets nothing.

use std::path::Path;
use std::time::Duration;

use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings, ZenohTls};
use trackdrop_bus::{recv_timeout, Publisher, Transport};
use trackdrop_ground::certs::{self, Role};
use trackdrop_messages::{topics, Header, Ping};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A fleet in `dir`: its CA, router certificates for `localhost`, a station certificate.
fn fleet(dir: &Path) {
    let ca = certs::new_ca("test-fleet", 1).unwrap();
    certs::save(dir, certs::CA_NAME, &ca).unwrap();
    for router in ["uav1", "uav2"] {
        let issued = certs::issue(&ca, router, Role::Router, &["localhost".to_owned()], 1);
        certs::save(dir, router, &issued.unwrap()).unwrap();
    }
    let station = certs::issue(&ca, "ground", Role::Station, &[], 1).unwrap();
    certs::save(dir, "ground", &station).unwrap();
}

fn tls(ca_dir: &Path, identity: Option<(&Path, &str)>) -> ZenohTls {
    ZenohTls {
        root_ca_certificate: certs::paths(ca_dir, certs::CA_NAME).0,
        certificate: identity.map(|(dir, name)| certs::paths(dir, name).0),
        private_key: identity.map(|(dir, name)| certs::paths(dir, name).1),
        mutual: identity.is_some(),
    }
}

/// The vehicle's router, listening with mutual TLS only.
fn router(dir: &Path, port: u16) -> zenoh::Session {
    ZenohSettings {
        mode: "router".into(),
        listen: vec![format!("tls/localhost:{port}")],
        connect: vec![],
        multicast_scouting: false,
        tls: Some(tls(dir, Some((dir, "uav1")))),
    }
    .open()
    .unwrap()
}

fn ping(seq: u64) -> Ping {
    Ping {
        header: Header {
            stamp_ns: seq,
            seq,
            ..Default::default()
        },
        origin_ns: seq,
        origin_seq: seq,
    }
}

/// Whether a client with `settings` receives what the router's side publishes.
fn hears_the_vehicle(router: &zenoh::Session, settings: ZenohSettings, vehicle: &str) -> bool {
    let Ok(session) = settings.open() else {
        return false;
    };
    let ground = ZenohBus::new(session, vehicle);
    let vehicle_bus = ZenohBus::new(router.clone(), vehicle);
    let mut pongs = ground.subscriber(topics::PONG).unwrap();
    let mut publisher = vehicle_bus.publisher(topics::PONG).unwrap();
    for seq in 1..=20 {
        publisher.send(&ping(seq)).unwrap();
        if recv_timeout(&ground, &mut pongs, Duration::from_millis(100))
            .unwrap()
            .is_some()
        {
            return true;
        }
    }
    false
}

#[test]
fn a_station_with_the_fleets_certificate_hears_the_vehicle() {
    let dir = tempfile::tempdir().unwrap();
    fleet(dir.path());
    let port = free_port();
    let router = router(dir.path(), port);
    let endpoint = vec![format!("tls/localhost:{port}")];
    let station = ZenohSettings::client(
        endpoint,
        Some(tls(dir.path(), Some((dir.path(), "ground")))),
    );
    assert!(hears_the_vehicle(&router, station, "tls-ok"));
}

#[test]
fn a_station_without_a_certificate_from_the_fleet_gets_nothing() {
    let dir = tempfile::tempdir().unwrap();
    fleet(dir.path());
    let other = tempfile::tempdir().unwrap();
    fleet(other.path());
    let port = free_port();
    let router = router(dir.path(), port);
    let endpoint = || vec![format!("tls/localhost:{port}")];
    let cases = [
        ("no certificate", tls(dir.path(), None)),
        (
            "another fleet's certificate",
            tls(dir.path(), Some((other.path(), "ground"))),
        ),
        (
            "trusting another fleet's CA",
            tls(other.path(), Some((other.path(), "ground"))),
        ),
        (
            "another vehicle's router certificate",
            tls(dir.path(), Some((dir.path(), "uav2"))),
        ),
    ];
    for (case, tls) in cases {
        let station = ZenohSettings::client(endpoint(), Some(tls));
        assert!(
            !hears_the_vehicle(&router, station, &format!("tls-{}", case.len())),
            "{case}"
        );
    }
    // The router's certificate names `localhost`, not the address dialled.
    let station = ZenohSettings::client(
        vec![format!("tls/127.0.0.1:{port}")],
        Some(tls(dir.path(), Some((dir.path(), "ground")))),
    );
    assert!(!hears_the_vehicle(&router, station, "tls-name"));
}

#[test]
fn missing_certificate_files_are_named_before_zenoh_starts() {
    let dir = tempfile::tempdir().unwrap();
    let station = ZenohSettings::client(
        vec!["tls/localhost:1".into()],
        Some(tls(dir.path(), Some((dir.path(), "ground")))),
    );
    let Err(error) = station.open() else {
        panic!("no files, no session")
    };
    let error = error.to_string();
    assert!(error.contains("ca.pem"), "{error}");
}
