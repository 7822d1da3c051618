//! How every trackdrop config is read: one typed struct per config, `#[serde(deny_unknown_fields,
//! default)]`, units in the field names, paths relative to the file that names them, and a
//! range check naming the key. The core crates implement `ServiceConfig` for their own configs;
//! the services, the supervisor's `--check` and the fuzzers read them all through `parse_config`.
//! Ranges are stated one way, with [`require`] and its shorthands, as [`Invalid`]: the key and
//! what is wrong with its value.

use std::fmt::Debug;
use std::path::{Path, PathBuf};

use serde::{de::DeserializeOwned, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax errors, unknown keys, wrong types: the message names the line and the key.
    #[error("invalid config file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// Well-formed, but a value is out of its range or inconsistent with another.
    #[error("invalid config{}: {source}", in_file(path))]
    Invalid {
        path: Option<PathBuf>,
        #[source]
        source: Invalid,
    },
    /// In range, but what it names cannot be used: a model that does not load, a key that is
    /// not one, an autopilot set up so that it cannot be followed.
    #[error("unusable config: {source}")]
    Unusable {
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

fn in_file(path: &Option<PathBuf>) -> String {
    path.as_ref()
        .map(|p| format!(" file {}", p.display()))
        .unwrap_or_default()
}

impl ConfigError {
    /// A config that cannot be used, and why (the source names the file it could not use).
    pub fn unusable(source: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        ConfigError::Unusable {
            source: source.into(),
        }
    }
}

/// The text of a file a config names, from the file system: what the services and the CLI
/// hand the cores that take a `read` function (a named function, unlike
/// `std::fs::read_to_string`, is one for every lifetime of its path).
pub fn read_text(path: &Path) -> std::io::Result<String> {
    std::fs::read_to_string(path)
}

/// A value out of its range, or inconsistent with another: its key, dotted as the file spells
/// it (`controller.kp_per_s`), and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {problem}")]
pub struct Invalid {
    pub key: String,
    pub problem: String,
}

impl Invalid {
    pub fn new(key: impl Into<String>, problem: impl Into<String>) -> Self {
        Invalid {
            key: key.into(),
            problem: problem.into(),
        }
    }

    /// The same problem, its key inside `table` (`kp_per_s` of `controller` is
    /// `controller.kp_per_s`).
    pub fn within(self, table: &str) -> Self {
        Invalid {
            key: format!("{table}.{}", self.key),
            problem: self.problem,
        }
    }
}

/// The one way configs and scenarios state a range: `Ok` when `ok`, else `key`, its `value` and
/// the `rule` it breaks (`rate_hz: 600.0 is outside (0, 500]`).
pub fn require(ok: bool, key: &str, value: impl Debug, rule: &str) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("{value:?} {rule}")))
    }
}

/// A service's config: one typed struct, `#[serde(deny_unknown_fields, default)]`, units in the
/// field names, and a check of the ranges that serde cannot express.
pub trait ServiceConfig: DeserializeOwned + Serialize + Default {
    /// Says what is wrong, naming the key and its allowed range.
    fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }

    /// Makes the file paths a config names relative to `base`, the folder of its file.
    fn resolve(&mut self, _base: &Path) {}
}

/// The range check most config values need: each `(key, value)` finite and above zero.
pub fn require_positive(values: &[(&str, f64)]) -> Result<(), Invalid> {
    values.iter().try_for_each(|&(key, v)| {
        require(
            v.is_finite() && v > 0.0,
            key,
            v,
            "must be a positive number",
        )
    })
}

/// Each `(key, value)` finite and 0 or more.
pub fn require_non_negative(values: &[(&str, f64)]) -> Result<(), Invalid> {
    values
        .iter()
        .try_for_each(|&(key, v)| require(v.is_finite() && v >= 0.0, key, v, "must be 0 or more"))
}

/// A loop's rate: above zero, at most `max_hz` (what the loop can keep up with).
pub fn require_rate(key: &str, hz: f64, max_hz: f64) -> Result<(), Invalid> {
    require(
        hz > 0.0 && hz <= max_hz,
        key,
        hz,
        &format!("Hz is outside (0, {max_hz}]"),
    )
}

/// `[low, high]`, both finite, low below high.
pub fn require_ordered(key: &str, window: [f64; 2]) -> Result<(), Invalid> {
    let [low, high] = window;
    require(
        low.is_finite() && high.is_finite() && low < high,
        key,
        window,
        "must be [low, high] with low < high",
    )
}

/// Reads and validates a TOML config; without a path, the defaults. Config structs use
/// `#[serde(deny_unknown_fields)]`, so a misspelt key is an error, not a silent default.
pub fn load_config<C: ServiceConfig>(path: Option<&Path>) -> Result<C, ConfigError> {
    let Some(path) = path else {
        return checked(C::default(), None);
    };
    let text = read_text(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse_config(&text, path)
}

/// A config from the TOML text of the file at `path` (which errors name), checked.
pub fn parse_config<C: ServiceConfig>(text: &str, path: &Path) -> Result<C, ConfigError> {
    let mut config: C = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    config.resolve(path.parent().unwrap_or(Path::new(".")));
    checked(config, Some(path))
}

fn checked<C: ServiceConfig>(config: C, path: Option<&Path>) -> Result<C, ConfigError> {
    config.validate().map_err(|source| ConfigError::Invalid {
        path: path.map(Path::to_owned),
        source,
    })?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, PartialEq, serde::Deserialize, serde::Serialize)]
    #[serde(deny_unknown_fields, default)]
    struct Example {
        rate_hz: f64,
    }

    impl ServiceConfig for Example {
        fn validate(&self) -> Result<(), Invalid> {
            require_non_negative(&[("rate_hz", self.rate_hz)])
        }
    }

    fn file_with(text: &str) -> tempfile::NamedTempFile {
        let file = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(file.path(), text).unwrap();
        file
    }

    #[test]
    fn no_path_gives_the_defaults() {
        assert_eq!(load_config::<Example>(None).unwrap(), Example::default());
    }

    #[test]
    fn a_valid_file_is_read() {
        let file = file_with("rate_hz = 20.0\n");
        assert_eq!(
            load_config::<Example>(Some(file.path())).unwrap(),
            Example { rate_hz: 20.0 }
        );
    }

    #[test]
    fn a_misspelt_key_is_an_error_that_names_it() {
        let file = file_with("rate_hzz = 20.0\n");
        let err = load_config::<Example>(Some(file.path())).unwrap_err();
        assert!(err.to_string().contains("rate_hzz"), "{err}");
    }

    #[test]
    fn an_out_of_range_value_is_an_error_that_names_it() {
        let file = file_with("rate_hz = -1.0\n");
        let err = load_config::<Example>(Some(file.path())).unwrap_err();
        let ConfigError::Invalid { source, .. } = &err else {
            panic!("{err:?}");
        };
        assert_eq!(source, &Invalid::new("rate_hz", "-1.0 must be 0 or more"));
        assert!(
            err.to_string().contains("rate_hz: -1.0 must be 0 or more"),
            "{err}"
        );
    }

    #[test]
    fn each_check_names_the_first_key_that_breaks_it() {
        let positive = require_positive(&[("a", 1.0), ("b", f64::NAN), ("c", -1.0)]);
        assert_eq!(
            positive,
            Err(Invalid::new("b", "NaN must be a positive number"))
        );
        assert_eq!(require_positive(&[("a", 1e-9)]), Ok(()));
        assert_eq!(require_non_negative(&[("a", 0.0)]), Ok(()));
        assert_eq!(
            require_ordered("w", [2.0, 1.0]).map_err(|e| e.within("t").to_string()),
            Err("t.w: [2.0, 1.0] must be [low, high] with low < high".into())
        );
        assert_eq!(require_ordered("w", [1.0, 2.0]), Ok(()));
        assert_eq!(
            require_rate("rate_hz", 600.0, 500.0).map_err(|e| e.to_string()),
            Err("rate_hz: 600.0 Hz is outside (0, 500]".into())
        );
        assert!(require_rate("rate_hz", f64::NAN, 500.0).is_err());
        assert_eq!(require_rate("rate_hz", 500.0, 500.0), Ok(()));
    }

    #[test]
    fn a_missing_file_is_an_error_that_names_it() {
        let err = load_config::<Example>(Some(Path::new("/nonexistent/x.toml"))).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/x.toml"));
    }
}
