//! The ground side's way onto a vehicle's bus: a Zenoh client of the vehicle's router.

use std::time::{Duration, Instant};

use anyhow::Context;
use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings};

pub fn connect(endpoint: &str, vehicle: &str) -> anyhow::Result<ZenohBus> {
    let settings = ZenohSettings {
        mode: "client".into(),
        listen: vec![],
        connect: vec![endpoint.to_owned()],
        multicast_scouting: false,
    };
    let session = settings.open().with_context(|| {
        format!("cannot reach vehicle `{vehicle}` at {endpoint}: is `trackdrop run` up there?")
    })?;
    Ok(ZenohBus::new(session, vehicle))
}

/// [`connect`], trying again until `deadline`: the vehicle may still be starting.
pub fn connect_until(endpoint: &str, vehicle: &str, deadline: Instant) -> anyhow::Result<ZenohBus> {
    loop {
        match connect(endpoint, vehicle) {
            Ok(bus) => return Ok(bus),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(500)),
        }
    }
}
