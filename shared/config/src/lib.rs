//! How every trackdrop config is read: one typed struct per config, `#[serde(deny_unknown_fields,
//! default)]`, units in the field names, paths relative to the file that names them, and a
//! range check naming the key. The core crates implement `ServiceConfig` for their own configs;
//! the services, the supervisor's `--check` and the fuzzers read them all through `parse_config`.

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
    #[error("invalid config{}: {message}", path.as_ref().map(|p| format!(" file {}", p.display())).unwrap_or_default())]
    Invalid {
        path: Option<PathBuf>,
        message: String,
    },
}

/// A service's config: one typed struct, `#[serde(deny_unknown_fields, default)]`, units in the
/// field names, and a check of the ranges that serde cannot express.
pub trait ServiceConfig: DeserializeOwned + Serialize + Default {
    /// Says what is wrong, naming the key and its allowed range.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }

    /// Makes the file paths a config names relative to `base`, the folder of its file.
    fn resolve(&mut self, _base: &Path) {}
}

/// The range check most config values need: each `(key, value)` finite and above zero.
pub fn require_positive(values: &[(&str, f64)]) -> Result<(), String> {
    match values.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some((name, v)) => Err(format!("{name} = {v} must be a positive number")),
        None => Ok(()),
    }
}

/// Reads and validates a TOML config; without a path, the defaults. Config structs use
/// `#[serde(deny_unknown_fields)]`, so a misspelt key is an error, not a silent default.
pub fn load_config<C: ServiceConfig>(path: Option<&Path>) -> Result<C, ConfigError> {
    let Some(path) = path else {
        return checked(C::default(), None);
    };
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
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
    config.validate().map_err(|message| ConfigError::Invalid {
        path: path.map(Path::to_owned),
        message,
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
        fn validate(&self) -> Result<(), String> {
            if self.rate_hz < 0.0 {
                return Err(format!("rate_hz = {} must not be negative", self.rate_hz));
            }
            Ok(())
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
        assert!(matches!(err, ConfigError::Invalid { .. }));
        assert!(err.to_string().contains("rate_hz = -1"), "{err}");
    }

    #[test]
    fn a_missing_file_is_an_error_that_names_it() {
        let err = load_config::<Example>(Some(Path::new("/nonexistent/x.toml"))).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/x.toml"));
    }
}
