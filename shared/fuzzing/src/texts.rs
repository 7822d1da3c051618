//! Config and deploy files as an operator writes them (or a broken editor leaves them): the
//! same `parse_config` every service runs at start and under `trackdrop run --check`.

use std::path::Path;

use trackdrop_runtime::{parse_config, ServiceConfig};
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

/// The OpenCV services (camera, detector, sim, recorder, gateway) share this parser and their
/// configs the same serde and range checks; they stay out to keep the fuzz build lean.
const FILES: &[fn(&str)] = &[
    deploy,
    service::<trackdrop_autopilot::BridgeConfig>,
    service::<trackdrop_planner::PlannerServiceConfig>,
    service::<trackdrop_fusion_service::FusionConfig>,
    service::<trackdrop_geolocator::GeolocatorConfig>,
    service::<trackdrop_gimbal::GimbalConfig>,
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
