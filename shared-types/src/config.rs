//! Configuration of the cell that every process reads: the camera.
//!
//! One TOML file, typed, unknown keys refused; every key has a default that reproduces the
//! paper's set-up, so an empty file is a valid configuration. An error names the file, the key and
//! the line.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::camera::CameraIntrinsics;

/// The configuration of the cell.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CellConfig {
    /// The arm's camera.
    pub camera: CameraIntrinsics,
}

/// A configuration could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The text is not valid TOML, has an unknown key, or a value of the wrong type.
    #[error("{origin}: {message}")]
    Parse {
        /// The file, or `<text>` for a string.
        origin: String,
        /// toml's message, which names the key and shows the line.
        message: String,
    },
    /// A value is of the right type but outside what makes sense.
    #[error("{origin}: `{key}` {problem}")]
    Invalid {
        /// The file, or `<text>` for a string.
        origin: String,
        /// The dotted key.
        key: &'static str,
        /// What is wrong with it.
        problem: String,
    },
}

impl CellConfig {
    /// Parses and checks a configuration from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let invalid = |key, problem: String| ConfigError::Invalid {
            origin: origin.to_owned(),
            key,
            problem,
        };
        let camera = &self.camera;
        if camera.width_px < 8 || camera.height_px < 8 {
            return Err(invalid(
                "camera.width_px",
                format!(
                    "image {}×{} px is too small",
                    camera.width_px, camera.height_px
                ),
            ));
        }
        for (key, value) in [
            ("camera.focal_x_px", camera.focal_x_px),
            ("camera.focal_y_px", camera.focal_y_px),
            ("camera.frame_rate_hz", camera.frame_rate_hz),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(key, format!("must be positive, got {value}")));
            }
        }
        let period_secs = 1.0 / camera.frame_rate_hz;
        if !(camera.exposure_secs > 0.0 && camera.exposure_secs <= period_secs) {
            return Err(invalid(
                "camera.exposure_secs",
                format!(
                    "must lie in (0, {period_secs:.6}] s (the frame period), got {}",
                    camera.exposure_secs
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_papers_defaults() {
        let config = CellConfig::from_toml("", "<text>").unwrap();
        assert_eq!(config, CellConfig::default());
        assert_eq!(config.camera.width_px, 512);
        assert_eq!(config.camera.height_px, 368);
        assert_eq!(config.camera.frame_rate_hz, 140.0);
    }

    #[test]
    fn a_partial_file_overrides_only_its_keys() {
        let config =
            CellConfig::from_toml("[camera]\nwidth_px = 640\nheight_px = 480\n", "cell.toml")
                .unwrap();
        assert_eq!(config.camera.width_px, 640);
        assert_eq!(config.camera.focal_x_px, 1550.0);
    }

    #[test]
    fn unknown_key_is_named_with_its_file() {
        let error = CellConfig::from_toml("[camera]\nfocal_px = 1.0\n", "cell.toml").unwrap_err();
        let message = error.to_string();
        assert!(message.starts_with("cell.toml:"), "{message}");
        assert!(message.contains("focal_px"), "{message}");
    }

    #[test]
    fn wrong_type_is_named() {
        let error =
            CellConfig::from_toml("[camera]\nframe_rate_hz = \"fast\"\n", "cell.toml").unwrap_err();
        assert!(error.to_string().contains("frame_rate_hz"), "{error}");
    }

    #[test]
    fn out_of_range_values_are_refused_with_their_key() {
        let error =
            CellConfig::from_toml("[camera]\nexposure_secs = 0.5\n", "cell.toml").unwrap_err();
        assert!(
            error.to_string().contains("`camera.exposure_secs`"),
            "{error}"
        );
        let error =
            CellConfig::from_toml("[camera]\nfocal_y_px = -3.0\n", "cell.toml").unwrap_err();
        assert!(error.to_string().contains("`camera.focal_y_px`"), "{error}");
    }

    #[test]
    fn missing_file_is_named() {
        let error = CellConfig::load(Path::new("/nonexistent/cell.toml")).unwrap_err();
        assert!(error.to_string().contains("/nonexistent/cell.toml"));
    }
}
