//! Model configuration: the grid, the plume constants and the episode rules.
//!
//! Every constant of `shared/spec/model.md` is a field here, and
//! [`ModelConfig::default`] is the paper setting (11×11 grid, fluxes 1..=5,
//! `V = D = 2`, `tau = 1e7`, `r = 0.5`, 20 steps from the centre cell).
//! Lengths are non-dimensional, in cell units (cell size 1).
//!
//! # Errors
//! Parsing is strict (`deny_unknown_fields`): a misspelt key is an error, an
//! absent key takes its default, and a present but invalid value gives a
//! [`ConfigError::Invalid`] that names the key and the value.

pub mod belief;
pub mod stop;

pub use belief::{BeliefConfig, BeliefKind, Objective};
use serde::{Deserialize, Serialize};
pub use stop::{StopOn, StopRule};

/// How the per-flux hit caps `hmax(phi)` are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", untagged)]
pub enum HitCaps {
    /// `"auto"`: `hmax(phi) = ceil(mu1 + sqrt(mu1))` with `mu1` the mean one
    /// cell downwind of the source (the spec's rule).
    Auto(AutoCaps),
    /// One explicit cap per flux, in the order of [`ModelConfig::fluxes`].
    Explicit(Vec<u32>),
}

/// The single value `"auto"` of [`HitCaps::Auto`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoCaps {
    /// Automatic per-flux caps.
    Auto,
}

impl Default for HitCaps {
    fn default() -> Self {
        HitCaps::Auto(AutoCaps::Auto)
    }
}

/// The model and episode constants (the `[model]` table of a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Cells per side of the square grid (`N`).
    pub grid_size: usize,
    /// The flux hypotheses `phi`, in hits per sampling interval units.
    pub fluxes: Vec<f64>,
    /// Mean wind speed `V` (non-dimensional), blowing towards increasing `i`.
    pub wind_speed: f64,
    /// Effective diffusivity `D` (non-dimensional).
    pub diffusivity: f64,
    /// Particle lifetime `tau` (non-dimensional).
    pub lifetime: f64,
    /// Agent (sensor) radius `r`, in cell units.
    pub agent_radius: f64,
    /// Actions per episode (`T`); one observation follows each.
    pub steps: usize,
    /// Start cell `[i, j]`; absent means the centre `(N/2, N/2)`.
    pub start_cell: Option<[usize; 2]>,
    /// Hit caps: `"auto"` or a list of one cap per flux.
    pub hit_caps: HitCaps,
    /// Success: the largest posterior probability is at least this and sits
    /// on the true hypothesis.
    pub success_threshold: f64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            grid_size: 11,
            fluxes: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            wind_speed: 2.0,
            diffusivity: 2.0,
            lifetime: 1.0e7,
            agent_radius: 0.5,
            steps: 20,
            start_cell: None,
            hit_caps: HitCaps::default(),
            success_threshold: 0.5,
        }
    }
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A key holds a value outside its domain.
    #[error("invalid value for `{key}`: {value} ({reason})")]
    Invalid {
        /// Dotted key, such as `model.grid_size`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
    /// The file is not valid TOML for this schema (unknown key, wrong type).
    #[error("cannot parse config {path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's error, which names the key and line.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// The file cannot be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

pub(crate) fn invalid(key: &str, value: impl std::fmt::Debug, reason: &str) -> ConfigError {
    ConfigError::Invalid { key: key.to_string(), value: format!("{value:?}"), reason: reason.to_string() }
}

impl ModelConfig {
    /// Checks every value; the error names the first bad key (prefixed
    /// `model.`) and its value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.grid_size == 0 || self.grid_size > 255 {
            return Err(invalid("model.grid_size", self.grid_size, "must be 1..=255"));
        }
        if self.fluxes.is_empty() {
            return Err(invalid("model.fluxes", &self.fluxes, "needs at least one flux"));
        }
        for &phi in &self.fluxes {
            if !(phi.is_finite() && phi > 0.0) {
                return Err(invalid("model.fluxes", phi, "each flux must be finite and > 0"));
            }
        }
        let finite_nonneg = |key: &str, x: f64| {
            if x.is_finite() && x >= 0.0 { Ok(()) } else { Err(invalid(key, x, "must be finite and >= 0")) }
        };
        finite_nonneg("model.wind_speed", self.wind_speed)?;
        if !(self.diffusivity.is_finite() && self.diffusivity > 0.0) {
            return Err(invalid("model.diffusivity", self.diffusivity, "must be finite and > 0"));
        }
        if !(self.lifetime.is_finite() && self.lifetime > 0.0) {
            return Err(invalid("model.lifetime", self.lifetime, "must be finite and > 0"));
        }
        if !(self.agent_radius.is_finite() && self.agent_radius > 0.0) {
            return Err(invalid("model.agent_radius", self.agent_radius, "must be finite and > 0"));
        }
        if self.lambda() <= self.agent_radius {
            return Err(invalid(
                "model.agent_radius",
                self.agent_radius,
                &format!(
                    "must be below the dispersion length lambda = {:.6} (ln(lambda/r) > 0)",
                    self.lambda()
                ),
            ));
        }
        if let Some([i, j]) = self.start_cell
            && (i >= self.grid_size || j >= self.grid_size)
        {
            return Err(invalid("model.start_cell", [i, j], "must lie inside the grid"));
        }
        if let HitCaps::Explicit(caps) = &self.hit_caps {
            if caps.len() != self.fluxes.len() {
                return Err(invalid(
                    "model.hit_caps",
                    caps,
                    &format!("needs one cap per flux ({} fluxes)", self.fluxes.len()),
                ));
            }
            if caps.iter().any(|&c| c == 0 || c > 1000) {
                return Err(invalid("model.hit_caps", caps, "each cap must be 1..=1000"));
            }
        }
        if !(self.success_threshold > 0.0 && self.success_threshold <= 1.0) {
            return Err(invalid("model.success_threshold", self.success_threshold, "must be in (0, 1]"));
        }
        Ok(())
    }

    /// Dispersion length `lambda = sqrt(D tau / (1 + V^2 tau / (4 D)))`.
    pub fn lambda(&self) -> f64 {
        let (v, d, tau) = (self.wind_speed, self.diffusivity, self.lifetime);
        (d * tau / (1.0 + v * v * tau / (4.0 * d))).sqrt()
    }

    /// The start cell, the centre when none is configured.
    pub fn start(&self) -> [usize; 2] {
        self.start_cell.unwrap_or([self.grid_size / 2, self.grid_size / 2])
    }
}

/// A file holding only the core's tables (`plumepilot eval`'s view of a
/// config file is [`crate::mission::config::FileConfig`], which has these
/// and the daemon's).
#[cfg(test)]
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CoreFile {
    #[serde(default)]
    model: ModelConfig,
}

#[cfg(test)]
impl CoreFile {
    fn from_toml(text: &str, _origin: &str) -> Result<Self, ConfigError> {
        let cfg: CoreFile =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: "t".into(), source: Box::new(e) })?;
        cfg.model.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper_setting_and_valid() {
        let cfg = ModelConfig::default();
        cfg.validate().unwrap();
        assert_eq!(cfg.start(), [5, 5]);
        assert!((cfg.lambda() - 1.999_999_800_000_03).abs() < 1e-12);
    }

    #[test]
    fn unknown_key_is_named() {
        let err = CoreFile::from_toml("[model]\ngrid_sise = 7\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("grid_sise"), "{err}");
    }

    #[test]
    fn invalid_value_names_key_and_value() {
        let err = CoreFile::from_toml("[model]\ndiffusivity = -1.5\n", "t.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("model.diffusivity") && msg.contains("-1.5"), "{msg}");
        let err = CoreFile::from_toml("[model]\nfluxes = []\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("model.fluxes"));
        let err = CoreFile::from_toml("[model]\nstart_cell = [3, 11]\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("model.start_cell"));
    }

    #[test]
    fn caps_parse_both_forms() {
        let c = CoreFile::from_toml("[model]\nhit_caps = \"auto\"\n", "t").unwrap();
        assert_eq!(c.model.hit_caps, HitCaps::default());
        let c = CoreFile::from_toml("[model]\nhit_caps = [3,4,6,7,8]\n", "t").unwrap();
        assert_eq!(c.model.hit_caps, HitCaps::Explicit(vec![3, 4, 6, 7, 8]));
        let e = CoreFile::from_toml("[model]\nhit_caps = [3,4]\n", "t").unwrap_err();
        assert!(e.to_string().contains("model.hit_caps"));
    }
}
