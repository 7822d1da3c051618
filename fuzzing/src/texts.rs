//! Config and deploy files as an operator writes them (or a broken editor leaves them): the
//! same `parse_config` every service runs at start and under `trackdrop run --check`.

use std::path::Path;

use trackdrop_config::{parse_config, ServiceConfig};
use trackdrop_supervision::DeployFile;

/// A config that parses and passes its checks survives being written out and read back.
fn service<C: ServiceConfig>(text: &str) {
    let path = Path::new("fuzz.toml");
    let Ok(config) = parse_config::<C>(text, path) else {
        return;
    };
    let written = toml::to_string(&config).expect("a checked config serializes");
    if let Err(e) = parse_config::<C>(&written, path) {
        panic!("a checked config does not read back: {e}\n{written}");
    }
}

fn deploy(text: &str) {
    let _ = DeployFile::parse(text, Path::new("deploy/fuzz.toml"));
}

/// The cores' configs, which the services flatten into theirs beside a rate or a topic; the
/// OpenCV services (camera, detector, sim, recorder, gateway) share this parser and the same
/// serde and range checks, and stay out to keep the fuzz build lean.
const FILES: &[fn(&str)] = &[
    deploy,
    service::<trackdrop_mavlink::BridgeConfig>,
    service::<trackdrop_planning::decision::PlannerConfig>,
    service::<trackdrop_fusion::FusionConfig>,
    service::<trackdrop_geolocation::LocateConfig>,
    service::<trackdrop_pointing::PointingConfig>,
];

/// A selector byte (which file), then the file's text.
pub fn config_file(data: &[u8]) {
    let Some((&selector, text)) = data.split_first() else {
        return;
    };
    if let Ok(text) = std::str::from_utf8(text) {
        FILES[usize::from(selector) % FILES.len()](text);
    }
}
