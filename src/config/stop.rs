//! The `[survey.stop]` table: when a survey ends.
//!
//! A survey ends when its answer is sure or when its budget runs out,
//! whichever comes first. Sure: the most probable answer (the source cell,
//! marginal over flux, for [`StopOn::Location`]; cell and flux for
//! [`StopOn::Source`]) holds at least `confidence` for `hold_steps`
//! consecutive updates. Budget: `max_steps` actions and, in flight,
//! `max_flight_s` seconds of survey (the battery floor of `[survey]`
//! applies as before). With `enabled = false` the survey flies exactly
//! `[model] steps` actions, the paper's protocol (what `eval` does unless
//! told otherwise).

use super::{ConfigError, invalid};
use serde::{Deserialize, Serialize};

/// What must be sure for the survey to end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StopOn {
    /// The source cell, marginal over the flux.
    #[default]
    Location,
    /// The source cell and its flux.
    Source,
}

impl StopOn {
    /// Parses `location` or `source`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "location" => Some(StopOn::Location),
            "source" => Some(StopOn::Source),
            _ => None,
        }
    }

    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            StopOn::Location => "location",
            StopOn::Source => "source",
        }
    }
}

/// The stop rule and the survey's budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopRule {
    /// End the survey once the answer is sure (else fly `[model] steps`).
    pub enabled: bool,
    /// The probability the answer must hold, in (0, 1).
    pub confidence: f64,
    /// For this many consecutive updates (the same answer each time).
    pub hold_steps: usize,
    /// What must be sure: `location` or `source`.
    pub on: StopOn,
    /// The budget: at most this many actions after the start observation.
    pub max_steps: usize,
    /// The budget in flight: seconds from the first observation (0 = none).
    pub max_flight_s: f64,
}

impl Default for StopRule {
    /// The flying default: stop when the location is sure at 0.95, within
    /// 60 steps.
    fn default() -> Self {
        StopRule {
            enabled: true,
            confidence: 0.95,
            hold_steps: 2,
            on: StopOn::Location,
            max_steps: 60,
            max_flight_s: 0.0,
        }
    }
}

impl StopRule {
    /// The paper's protocol: no stop, `[model] steps` actions.
    pub fn paper() -> Self {
        StopRule { enabled: false, ..StopRule::default() }
    }

    /// Actions the survey may take after its start observation.
    pub fn budget_steps(&self, model_steps: usize) -> usize {
        if self.enabled { self.max_steps } else { model_steps }
    }

    /// Whether a survey counts as answered: ended sure under the rule, or
    /// (with the rule off) its final answer stated at least `confidence`
    /// (the cell's `location_p` or the (cell, flux)'s `source_p`).
    pub fn counts_as_sure(&self, ended_sure: bool, location_p: f64, source_p: f64) -> bool {
        if self.enabled {
            return ended_sure;
        }
        let stated = match self.on {
            StopOn::Location => location_p,
            StopOn::Source => source_p,
        };
        stated >= self.confidence
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(invalid("survey.stop.confidence", self.confidence, "must be in (0, 1)"));
        }
        if self.hold_steps == 0 {
            return Err(invalid("survey.stop.hold_steps", self.hold_steps, "must be at least 1"));
        }
        if self.max_steps == 0 || self.max_steps > 10_000 {
            return Err(invalid("survey.stop.max_steps", self.max_steps, "must be 1..=10000"));
        }
        if !(self.max_flight_s.is_finite() && self.max_flight_s >= 0.0) {
            return Err(invalid("survey.stop.max_flight_s", self.max_flight_s, "must be finite and >= 0"));
        }
        Ok(())
    }
}
