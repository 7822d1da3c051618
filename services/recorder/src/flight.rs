//! What flew, as metadata records at the head of every log: the build, the deploy file the
//! supervisor ran (named in `TRACKDROP_DEPLOY`), every service's config it names, and the
//! scenario a config plays. A file that cannot be read is recorded with the reason instead:
//! the flight is logged whatever its paperwork says.

use std::collections::BTreeMap;
use std::path::Path;

use trackdrop_supervision::deploy::{DeployFile, DEPLOY_ENV};

/// One metadata record: its name and its keys.
pub type Record = (String, BTreeMap<String, String>);

/// The build's revision, from `git` at build time ("unknown" outside a checkout).
const REVISION: &str = env!("TRACKDROP_REVISION");

pub fn records() -> Vec<Record> {
    let build = BTreeMap::from([
        ("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned()),
        ("revision".to_owned(), REVISION.to_owned()),
    ]);
    let mut out = vec![("trackdrop.build".to_owned(), build)];
    match std::env::var_os(DEPLOY_ENV) {
        Some(path) => out.extend(deploy(Path::new(&path))),
        None => out.push(unreadable(
            "trackdrop.deploy",
            Path::new(""),
            &format!("not run by the supervisor ({DEPLOY_ENV} unset)"),
        )),
    }
    out
}

fn deploy(path: &Path) -> Vec<Record> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) => return vec![unreadable("trackdrop.deploy", path, &e.to_string())],
    };
    let mut out = vec![file("trackdrop.deploy", path, text.clone())];
    let Ok(parsed) = DeployFile::parse(&text, path) else {
        // The supervisor ran it, so it parsed then; it changed on disk since.
        return out;
    };
    for service in &parsed.services {
        let Some(config) = &service.config else {
            continue;
        };
        let name = format!("trackdrop.config.{}", service.name);
        match std::fs::read_to_string(config) {
            Ok(text) => {
                out.extend(scenario(config, &text));
                out.push(file(&name, config, text));
            }
            Err(e) => out.push(unreadable(&name, config, &e.to_string())),
        }
    }
    out
}

/// The scenario a config names (the simulator's `scenario`), relative to the config.
fn scenario(config: &Path, text: &str) -> Option<Record> {
    let table: toml::Table = text.parse().ok()?;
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
    tracing::warn!(record = name, path = %path.display(), why, "not in the flight log's metadata");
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
        let text = "vehicle = \"uav1\"\n[[service]]\nname = \"sim\"\nbinary = \"trackdrop-sim\"\nconfig = \"sim.toml\"\n[[service]]\nname = \"planner\"\nbinary = \"trackdrop-planner\"\nconfig = \"missing.toml\"\n";
        std::fs::write(&deploy, text).unwrap();
        let records: BTreeMap<String, BTreeMap<String, String>> =
            super::deploy(&deploy).into_iter().collect();
        assert_eq!(records["trackdrop.deploy"]["toml"], text);
        assert_eq!(
            records["trackdrop.config.sim"]["toml"],
            "scenario = \"scenarios/drop.toml\"\n"
        );
        assert_eq!(records["trackdrop.scenario"]["toml"], "duration_s = 30.0\n");
        // A config that went missing is recorded as missing, with the path it was looked for at.
        let missing = &records["trackdrop.config.planner"];
        assert!(missing["path"].ends_with("missing.toml"), "{missing:?}");
        assert!(missing.contains_key("error"), "{missing:?}");
    }
}
