//! The deploy file: which services run on a vehicle, how, and how they are restarted.
//! The keys and their defaults are listed in docs/deploy.md.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trackdrop_bus::zenoh::ZenohSettings;
use trackdrop_messages::{Name, MAX_SUPERVISED_SERVICES};
use trackdrop_runtime::{require, ConfigError, Invalid};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    /// Restart after a non-zero exit or a death by signal, not after a clean exit.
    OnFailure,
    #[default]
    Always,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceSpec {
    /// Instance name: the service's `--name`, its heartbeat source, its row in the health table.
    pub name: String,
    /// A program name is looked up beside the supervisor's own executable first, then on PATH.
    pub binary: PathBuf,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Passed as `--config`; relative to the deploy file.
    #[serde(default)]
    pub config: Option<PathBuf>,
    #[serde(default)]
    pub restart: RestartPolicy,
    #[serde(default = "defaults::backoff_initial_ms")]
    pub backoff_initial_ms: u64,
    #[serde(default = "defaults::backoff_max_ms")]
    pub backoff_max_ms: u64,
    /// More restarts than this within `restart_window_s` and the supervisor gives up.
    #[serde(default = "defaults::max_restarts")]
    pub max_restarts: u32,
    #[serde(default = "defaults::restart_window_s")]
    pub restart_window_s: f64,
    /// Overrides the supervisor's `heartbeat_timeout_ms` for this service.
    #[serde(default)]
    pub heartbeat_timeout_ms: Option<u64>,
    /// Services that must have sent a heartbeat before this one starts.
    #[serde(default)]
    pub after: Vec<String>,
}

mod defaults {
    pub fn backoff_initial_ms() -> u64 {
        100
    }
    pub fn backoff_max_ms() -> u64 {
        5_000
    }
    pub fn max_restarts() -> u32 {
        10
    }
    pub fn restart_window_s() -> f64 {
        60.0
    }
    pub fn vehicle() -> String {
        "uav1".to_owned()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorSettings {
    /// A service silent for this long is killed and restarted.
    pub heartbeat_timeout_ms: u64,
    /// Until its first heartbeat, a starting service (a model to load, a camera to open, a
    /// loaded machine) has this long instead.
    pub startup_timeout_ms: u64,
    /// How often the health table is published.
    pub health_period_ms: u64,
    /// On stop, how long services get between SIGTERM and SIGKILL.
    pub stop_grace_ms: u64,
    /// When set, health and events are also published over this Zenoh session, which runs as
    /// the vehicle's router: the gateway and ground tools connect to its endpoints.
    pub zenoh: Option<ZenohSettings>,
}

impl Default for SupervisorSettings {
    fn default() -> Self {
        Self {
            heartbeat_timeout_ms: 2_000,
            startup_timeout_ms: 10_000,
            health_period_ms: 500,
            stop_grace_ms: 3_000,
            zenoh: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployFile {
    #[serde(default = "defaults::vehicle")]
    pub vehicle: String,
    #[serde(default)]
    pub supervisor: SupervisorSettings,
    #[serde(default, rename = "service")]
    pub services: Vec<ServiceSpec>,
}

/// A heartbeat timeout must span several heartbeats (every 200 ms), or healthy services are
/// killed; more than an hour is no watch at all.
const HEARTBEAT_TIMEOUT_MS: std::ops::RangeInclusive<u64> = 400..=3_600_000;

fn in_range(key: &str, value: u64, range: std::ops::RangeInclusive<u64>) -> Result<(), Invalid> {
    require(
        range.contains(&value),
        key,
        value,
        &format!("is outside [{}, {}]", range.start(), range.end()),
    )
}

/// Each service is told the deploy file it runs under in this variable (an absolute path), so
/// that the recorder can write what flew into the flight log.
pub const DEPLOY_ENV: &str = "TRACKDROP_DEPLOY";

impl DeployFile {
    /// Reads, checks and resolves a deploy file: config paths become relative to its folder,
    /// and each service's environment names the file ([`DEPLOY_ENV`]) unless it names one.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// A deploy file from the TOML text of the file at `path`, checked and resolved.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut deploy: DeployFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        deploy.validate().map_err(|source| ConfigError::Invalid {
            path: Some(path.to_owned()),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        if let Some(zenoh) = &mut deploy.supervisor.zenoh {
            zenoh.resolve(base);
        }
        let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
        for service in &mut deploy.services {
            if let Some(config) = &service.config {
                service.config = Some(base.join(config));
            }
            service
                .env
                .entry(DEPLOY_ENV.to_owned())
                .or_insert_with(|| absolute.display().to_string());
        }
        Ok(deploy)
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        let count = self.services.len();
        if count == 0 {
            return Err(Invalid::new("service", "no [[service]] entries"));
        }
        if count > MAX_SUPERVISED_SERVICES {
            return Err(Invalid::new(
                "service",
                format!(
                    "{count} entries, at most {MAX_SUPERVISED_SERVICES} fit in the health table"
                ),
            ));
        }
        Name::identifier(&self.vehicle).map_err(|e| Invalid::new("vehicle", e.to_string()))?;
        let supervisor = &self.supervisor;
        if let Some(zenoh) = &supervisor.zenoh {
            zenoh.validate().map_err(|e| e.within("supervisor.zenoh"))?;
        }
        for (key, value, range) in [
            (
                "heartbeat_timeout_ms",
                supervisor.heartbeat_timeout_ms,
                HEARTBEAT_TIMEOUT_MS,
            ),
            (
                "startup_timeout_ms",
                supervisor.startup_timeout_ms,
                HEARTBEAT_TIMEOUT_MS,
            ),
            ("health_period_ms", supervisor.health_period_ms, 10..=60_000),
            ("stop_grace_ms", supervisor.stop_grace_ms, 0..=600_000),
        ] {
            in_range(key, value, range).map_err(|e| e.within("supervisor"))?;
        }
        let mut names = HashSet::new();
        for service in &self.services {
            let name = &service.name;
            let key = |field: &str| format!("service `{name}` {field}");
            if let Some(timeout) = service.heartbeat_timeout_ms {
                in_range(&key("heartbeat_timeout_ms"), timeout, HEARTBEAT_TIMEOUT_MS)?;
            }
            in_range(
                &key("backoff_max_ms"),
                service.backoff_max_ms,
                1..=3_600_000,
            )?;
            Name::identifier(name).map_err(|e| Invalid::new(key("name"), e.to_string()))?;
            require(
                names.insert(name.as_str()),
                &key("name"),
                name,
                "is listed twice",
            )?;
            require(
                !service.binary.as_os_str().is_empty(),
                &key("binary"),
                &service.binary,
                "is empty",
            )?;
            require(
                service.backoff_initial_ms > 0
                    && service.backoff_initial_ms <= service.backoff_max_ms,
                &key("backoff_initial_ms"),
                service.backoff_initial_ms,
                &format!(
                    "must be above 0 and at most backoff_max_ms ({})",
                    service.backoff_max_ms
                ),
            )?;
            require(
                service.restart_window_s > 0.0 && service.restart_window_s <= 86_400.0,
                &key("restart_window_s"),
                service.restart_window_s,
                "is outside (0, 86400]",
            )?;
        }
        for service in &self.services {
            for dependency in &service.after {
                require(
                    names.contains(dependency.as_str()) && dependency != &service.name,
                    &format!("service `{}` after", service.name),
                    dependency,
                    "names no other service",
                )?;
            }
        }
        self.check_no_cycles()
    }

    fn check_no_cycles(&self) -> Result<(), Invalid> {
        let index = |name: &str| self.services.iter().position(|s| s.name == name);
        // 0 = unvisited, 1 = on the current path, 2 = done.
        fn visit(
            deploy: &DeployFile,
            i: usize,
            marks: &mut [u8],
            index: &dyn Fn(&str) -> Option<usize>,
        ) -> Result<(), Invalid> {
            match marks[i] {
                1 => {
                    return Err(Invalid::new(
                        format!("service `{}` after", deploy.services[i].name),
                        "makes the services depend on each other in a cycle",
                    ))
                }
                2 => return Ok(()),
                _ => {}
            }
            marks[i] = 1;
            for dependency in &deploy.services[i].after {
                if let Some(j) = index(dependency) {
                    visit(deploy, j, marks, index)?;
                }
            }
            marks[i] = 2;
            Ok(())
        }
        let mut marks = vec![0u8; self.services.len()];
        for i in 0..self.services.len() {
            visit(self, i, &mut marks, &index)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<DeployFile, String> {
        let deploy: DeployFile = toml::from_str(text).map_err(|e| e.to_string())?;
        deploy.validate().map_err(|e| e.to_string())?;
        Ok(deploy)
    }

    const TWO: &str = r#"
        vehicle = "uav7"
        [[service]]
        name = "echo"
        binary = "trackdrop-echo"
        [[service]]
        name = "ticker"
        binary = "trackdrop-ticker"
        restart = "on-failure"
        after = ["echo"]
    "#;

    #[test]
    fn a_minimal_deploy_file_gets_the_documented_defaults() {
        let deploy = parse(TWO).unwrap();
        assert_eq!(deploy.vehicle, "uav7");
        assert_eq!(deploy.supervisor, SupervisorSettings::default());
        let echo = &deploy.services[0];
        assert_eq!(
            (echo.restart, echo.backoff_initial_ms, echo.max_restarts),
            (RestartPolicy::Always, 100, 10)
        );
        assert_eq!(deploy.services[1].restart, RestartPolicy::OnFailure);
    }

    #[test]
    fn an_unknown_key_is_refused_by_name() {
        let err = parse(&TWO.replace("restart = ", "restrat = ")).unwrap_err();
        assert!(err.contains("restrat"), "{err}");
    }

    #[test]
    fn a_heartbeat_timeout_shorter_than_two_heartbeats_is_refused() {
        let err = parse(&format!(
            "{TWO}\n[supervisor]\nheartbeat_timeout_ms = 100\n"
        ))
        .unwrap_err();
        assert!(
            err.contains("supervisor.heartbeat_timeout_ms: 100 is outside"),
            "{err}"
        );
    }

    #[test]
    fn a_vehicle_id_that_would_be_a_key_expression_wildcard_is_refused() {
        let err = parse(&TWO.replace("\"uav7\"", "\"uav*\"")).unwrap_err();
        assert!(err.contains("vehicle: `uav*`: use letters"), "{err}");
    }

    #[test]
    fn a_duplicate_service_is_refused() {
        let err = parse(&TWO.replace("\"ticker\"", "\"echo\"")).unwrap_err();
        assert!(err.contains("listed twice"), "{err}");
    }

    #[test]
    fn a_dependency_on_an_unknown_service_is_refused() {
        let err = parse(&TWO.replace("after = [\"echo\"]", "after = [\"camera\"]")).unwrap_err();
        assert!(err.contains("camera"), "{err}");
    }

    #[test]
    fn a_dependency_cycle_is_refused() {
        let text = TWO.replace(
            "binary = \"trackdrop-echo\"",
            "binary = \"trackdrop-echo\"\nafter = [\"ticker\"]",
        );
        let err = parse(&text).unwrap_err();
        assert!(err.contains("cycle"), "{err}");
    }

    #[test]
    fn config_paths_are_relative_to_the_deploy_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.toml");
        std::fs::write(
            &path,
            TWO.replace("name = \"echo\"", "name = \"echo\"\nconfig = \"echo.toml\""),
        )
        .unwrap();
        let deploy = DeployFile::load(&path).unwrap();
        assert_eq!(
            deploy.services[0].config,
            Some(dir.path().join("echo.toml"))
        );
    }

    #[test]
    fn a_missing_deploy_file_names_its_path() {
        let err = DeployFile::load(Path::new("/nonexistent/sil.toml")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/sil.toml"));
    }
}
