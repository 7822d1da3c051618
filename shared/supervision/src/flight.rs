//! What flew, read from the deploy file the supervisor ran: the metadata records the recorder
//! writes at the head of every log: the build, the deploy file the
//! supervisor ran (named in `TRACKDROP_DEPLOY`), every service's config it names, and the
//! scenario a config plays; and the planner's geofence and the geolocator's camera, which the
//! log's scene and frame tree draw. A file
//! that cannot be read is recorded with the reason instead: the flight is logged whatever its
//! paperwork says.

use std::collections::BTreeMap;
use std::path::Path;

use crate::deploy::{DeployFile, DEPLOY_ENV};
use trackdrop_geolocation::LocateConfig;
use trackdrop_geometry::{CameraModel, Mount};
use trackdrop_planning::service_config::PlannerServiceConfig;
use trackdrop_view::VehicleSetup;

/// One metadata record: its name and its keys.
pub type Record = (String, BTreeMap<String, String>);

/// The build's revision, from `git` at build time ("unknown" outside a checkout).
const REVISION: &str = env!("TRACKDROP_REVISION");

/// What the recorder learns of the flight it records.
#[derive(Debug, Default)]
pub struct Flight {
    pub records: Vec<Record>,
    /// The planner's geofence (if its config gives one) and the geolocator's camera and
    /// mount, for the scene, the frustum and the frame tree.
    pub setup: VehicleSetup,
}

impl Flight {
    pub fn read() -> Self {
        let build = BTreeMap::from([
            ("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned()),
            ("revision".to_owned(), REVISION.to_owned()),
        ]);
        let mut flight = match std::env::var_os(DEPLOY_ENV) {
            Some(path) => deploy(Path::new(&path)),
            None => Self {
                records: vec![unreadable(
                    "trackdrop.deploy",
                    Path::new(""),
                    &format!("not run by the supervisor ({DEPLOY_ENV} unset)"),
                )],
                ..Default::default()
            },
        };
        flight
            .records
            .insert(0, ("trackdrop.build".to_owned(), build));
        flight
    }
}

fn deploy(path: &Path) -> Flight {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) => {
            return Flight {
                records: vec![unreadable("trackdrop.deploy", path, &e.to_string())],
                ..Default::default()
            }
        }
    };
    let mut flight = Flight {
        records: vec![file("trackdrop.deploy", path, text.clone())],
        ..Default::default()
    };
    let Ok(parsed) = DeployFile::parse(&text, path) else {
        // The supervisor ran it, so it parsed then; it changed on disk since.
        return flight;
    };
    for service in &parsed.services {
        if service.binary.ends_with("trackdrop-geolocator") {
            if let Some((camera, mount)) = camera(service.config.as_deref()) {
                flight.setup.camera = Some(camera);
                flight.setup.mount = mount;
            }
        }
        if service.binary.ends_with("trackdrop-planner") {
            flight.setup.geofence_ned_m = geofence(service.config.as_deref());
        }
        let Some(config) = &service.config else {
            continue;
        };
        let name = format!("trackdrop.config.{}", service.name);
        match std::fs::read_to_string(config) {
            Ok(text) => {
                let table: Option<toml::Table> = text.parse().ok();
                if let Some(table) = &table {
                    flight.records.extend(scenario(config, table));
                }
                flight.records.push(file(&name, config, text));
            }
            Err(e) => flight
                .records
                .push(unreadable(&name, config, &e.to_string())),
        }
    }
    flight
}

/// The geolocator's camera and mount, as it reads its config (its defaults without one).
fn camera(config: Option<&Path>) -> Option<(CameraModel, Mount)> {
    let located = trackdrop_config::load_config::<LocateConfig>(config)
        .map_err(|e| e.to_string())
        .and_then(|c| {
            let model = c
                .camera
                .model(trackdrop_config::read_text)
                .map_err(|e| e.to_string())?;
            Ok((model, c.mount))
        });
    located
        .inspect_err(|why| tracing::warn!(why, "no camera in the log's frame tree"))
        .ok()
}

/// The geofence the planner flies, as it reads its config (its default without one); none
/// if the planner could not read it either.
fn geofence(config: Option<&Path>) -> Vec<[f64; 2]> {
    trackdrop_config::load_config::<PlannerServiceConfig>(config)
        .map(|c| c.planner.geofence_ned_m)
        .inspect_err(|e| tracing::warn!(why = %e, "no geofence in the log's scene"))
        .unwrap_or_default()
}

/// The scenario a config names (the simulator's `scenario`), relative to the config.
fn scenario(config: &Path, table: &toml::Table) -> Option<Record> {
    let relative = table.get("scenario")?.as_str()?;
    let path = config.parent().unwrap_or(Path::new(".")).join(relative);
    Some(match std::fs::read_to_string(&path) {
        Ok(text) => file("trackdrop.scenario", &path, text),
        Err(e) => unreadable("trackdrop.scenario", &path, &e.to_string()),
    })
}

fn file(name: &str, path: &Path, toml: String) -> Record {
    let keys = BTreeMap::from([
        ("path".to_owned(), path.display().to_string()),
        ("toml".to_owned(), toml),
    ]);
    (name.to_owned(), keys)
}

fn unreadable(name: &str, path: &Path, why: &str) -> Record {
    tracing::warn!(record = name, path = %path.display(), why, "cannot say what flies");
    let keys = BTreeMap::from([
        ("path".to_owned(), path.display().to_string()),
        ("error".to_owned(), why.to_owned()),
    ]);
    (name.to_owned(), keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_geofence_drawn_is_the_one_the_planner_reads() {
        let dir = tempfile::tempdir().unwrap();
        let deploy = |config: &str| {
            let path = dir.path().join("deploy.toml");
            let text = format!("vehicle = \"uav1\"\n[[service]]\nname = \"planner\"\nbinary = \"trackdrop-planner\"\n{config}");
            std::fs::write(&path, text).unwrap();
            super::deploy(&path).setup.geofence_ned_m
        };
        // Without a config the planner flies its default fence, and the log draws that.
        let default = trackdrop_planning::decision::PlannerConfig::default().geofence_ned_m;
        assert_eq!(deploy(""), default);
        // A config the planner would refuse (a key it does not know) gives no fence to draw.
        std::fs::write(dir.path().join("typo.toml"), "geofence = [[0.0, 0.0]]\n").unwrap();
        assert!(deploy("config = \"typo.toml\"\n").is_empty());
    }

    #[test]
    fn the_deploy_its_configs_and_the_scenario_they_play_are_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let scenarios = dir.path().join("scenarios");
        std::fs::create_dir(&scenarios).unwrap();
        std::fs::write(scenarios.join("drop.toml"), "duration_s = 30.0\n").unwrap();
        std::fs::write(
            dir.path().join("sim.toml"),
            "scenario = \"scenarios/drop.toml\"\n",
        )
        .unwrap();
        let deploy = dir.path().join("deploy.toml");
        std::fs::write(
            dir.path().join("planner.toml"),
            "geofence_ned_m = [[-10.0, -5], [20.0, -5.0], [20.0, 5.0]]\n",
        )
        .unwrap();
        let text = "vehicle = \"uav1\"\n[[service]]\nname = \"sim\"\nbinary = \"trackdrop-sim\"\nconfig = \"sim.toml\"\n[[service]]\nname = \"gimbal\"\nbinary = \"trackdrop-gimbal\"\nconfig = \"missing.toml\"\n[[service]]\nname = \"plan\"\nbinary = \"trackdrop-planner\"\nconfig = \"planner.toml\"\n[[service]]\nname = \"geolocator\"\nbinary = \"trackdrop-geolocator\"\n";
        std::fs::write(&deploy, text).unwrap();
        let flight = super::deploy(&deploy);
        // The planner's geofence, whatever its instance is called, integers and all.
        assert_eq!(
            flight.setup.geofence_ned_m,
            [[-10.0, -5.0], [20.0, -5.0], [20.0, 5.0]]
        );
        // The geolocator without a config: its default camera.
        let camera = flight.setup.camera.unwrap();
        assert_eq!((camera.width_px, camera.fx_px), (640, 500.0));
        let records: BTreeMap<String, BTreeMap<String, String>> =
            flight.records.into_iter().collect();
        assert_eq!(records["trackdrop.deploy"]["toml"], text);
        assert_eq!(
            records["trackdrop.config.sim"]["toml"],
            "scenario = \"scenarios/drop.toml\"\n"
        );
        assert_eq!(records["trackdrop.scenario"]["toml"], "duration_s = 30.0\n");
        // A config that went missing is recorded as missing, with the path it was looked for at.
        let missing = &records["trackdrop.config.gimbal"];
        assert!(missing["path"].ends_with("missing.toml"), "{missing:?}");
        assert!(missing.contains_key("error"), "{missing:?}");
    }
}
