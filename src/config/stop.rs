//! The `[survey.stop]` table: when a survey ends.
//!
//! A survey ends when its answer is sure or when its budget runs out,
//! whichever comes first. Sure, for [`StopOn::Position`] (the default):
//! the posterior mass within `radius_m` of the estimate is at least
//! `confidence` for `hold_steps` consecutive updates, the estimate moving
//! less than `radius_m` between them; right when the source is within
//! `radius_m` of the estimate. For the cell rules: the most probable answer
//! (the source cell, marginal over flux, for [`StopOn::Location`]; cell and
//! flux for [`StopOn::Source`]) holds at least `confidence` for
//! `hold_steps` consecutive updates. Budget: `max_flight_s` seconds of
//! survey in flight (600 s, a 10-minute survey on a 20-minute battery) and
//! at most `max_steps` actions (the cap `eval`, which has no clock, flies
//! to); the battery floor of `[survey]` applies as before. With `enabled = false` the survey flies exactly
//! `[model] steps` actions, the paper's protocol (what `eval` does unless
//! told otherwise).

use super::{ConfigError, invalid};
use serde::{Deserialize, Serialize};

/// What must be sure for the survey to end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StopOn {
    /// The source position: the mass within `radius_m` of the estimate.
    #[default]
    Position,
    /// The source cell, marginal over the flux.
    Location,
    /// The source cell and its flux.
    Source,
}

impl StopOn {
    /// Parses `position`, `location` or `source`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "position" => Some(StopOn::Position),
            "location" => Some(StopOn::Location),
            "source" => Some(StopOn::Source),
            _ => None,
        }
    }

    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            StopOn::Position => "position",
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
    /// What must be sure: `position` (default), `location` or `source`.
    pub on: StopOn,
    /// The position rule's radius: sure when the mass within it of the
    /// estimate holds `confidence`; right when the source lies within it,
    /// metres.
    pub radius_m: f64,
    /// The budget: at most this many actions after the start observation.
    pub max_steps: usize,
    /// The budget in flight: seconds from the first observation (0 = none).
    pub max_flight_s: f64,
}

impl Default for StopRule {
    /// The flying default: stop when the source is within 5 m of the
    /// estimate at p >= 0.95, within 600 s of survey and 150 moves.
    fn default() -> Self {
        StopRule {
            enabled: true,
            confidence: 0.95,
            hold_steps: 2,
            on: StopOn::Position,
            radius_m: 5.0,
            max_steps: 150,
            max_flight_s: 600.0,
        }
    }
}

impl StopRule {
    /// The paper's protocol: no stop, `[model] steps` actions (answers
    /// judged on the cell, no flight-time budget).
    pub fn paper() -> Self {
        StopRule { enabled: false, on: StopOn::Location, max_flight_s: 0.0, ..StopRule::default() }
    }

    /// Actions the survey may take after its start observation.
    pub fn budget_steps(&self, model_steps: usize) -> usize {
        if self.enabled { self.max_steps } else { model_steps }
    }

    /// Whether a survey counts as answered: ended sure under the rule, or
    /// (with the rule off) its final answer stated at least `confidence`
    /// (`stated` holds the position's, the cell's and the (cell, flux)'s
    /// probabilities, in that order).
    pub fn counts_as_sure(&self, ended_sure: bool, stated: [f64; 3]) -> bool {
        if self.enabled {
            return ended_sure;
        }
        let p = match self.on {
            StopOn::Position => stated[0],
            StopOn::Location => stated[1],
            StopOn::Source => stated[2],
        };
        p >= self.confidence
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
        if !(self.radius_m.is_finite() && self.radius_m > 0.0 && self.radius_m <= 1000.0) {
            return Err(invalid("survey.stop.radius_m", self.radius_m, "must be in (0, 1000] m"));
        }
        if !(self.max_flight_s.is_finite() && self.max_flight_s >= 0.0) {
            return Err(invalid("survey.stop.max_flight_s", self.max_flight_s, "must be finite and >= 0"));
        }
        Ok(())
    }
}
