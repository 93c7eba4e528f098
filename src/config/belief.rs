//! The `[belief]` table: which belief the planner keeps.
//!
//! `paper` is the paper's: the source at a cell's centre, the sensor
//! exactly at its cell's centre, the model's own V and D, Poisson hits (a
//! reading it calls impossible is left out). `field` is the belief built for
//! flying: the source anywhere within its cell, the sensor's position
//! error, a set of atmospheres (wind-speed factors and intermittency
//! levels) as nuisance hypotheses, and a floor under every hit law so that
//! no reading can eliminate the truth. See `docs/architecture.md`.

use super::{ConfigError, invalid};
use serde::{Deserialize, Serialize};

/// Which belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BeliefKind {
    /// The paper's belief (its kernel, one atmosphere).
    Paper,
    /// The field belief.
    #[default]
    Field,
}

impl BeliefKind {
    /// Parses `paper` or `field`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(BeliefKind::Paper),
            "field" => Some(BeliefKind::Field),
            _ => None,
        }
    }

    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            BeliefKind::Paper => "paper",
            BeliefKind::Field => "field",
        }
    }
}

/// What the entropy-based planners minimise with a field belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The entropy of the whole belief, atmosphere included.
    #[default]
    Joint,
    /// The entropy of the (cell, flux) marginal: the atmosphere is learnt
    /// only as far as it helps locate the source.
    Source,
    /// The entropy of the position marginal (sub-cell and cell): what the
    /// position stop rule asks; the flux is learnt only as it helps.
    Position,
}

/// The `[belief]` table. Absent keys take the documented defaults (the
/// field belief of a multicopter hovering within half a metre, the
/// source's position held to a quarter of a cell (4 x 4 sub-cell
/// hypotheses), negative-binomial hit laws of dispersion 0.5 and a
/// 0.8-tempered update: the position belief of docs/results.md, "Answers in
/// metres").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BeliefConfig {
    /// `field` (default, what `fly` and `demo` use) or `paper`.
    pub kind: BeliefKind,
    /// Source positions per axis within a cell that each hit law averages
    /// over (sub-cell midpoints; 1 = the centre only).
    pub source_points: usize,
    /// Sub-cell source positions per axis kept as hypotheses: 4 (default)
    /// holds the source's position to a quarter of a cell, what a position
    /// answer within a radius needs; 1 averages each law over the whole
    /// cell (the cell belief; K² times cheaper, and never sure within a
    /// radius under half a cell).
    pub source_hypotheses: usize,
    /// The sensor's position error about its cell's centre, per axis,
    /// metres (one standard deviation).
    pub position_sd_m: f64,
    /// Wind-speed hypotheses as multiples of `model.wind_speed` (`D` fixed).
    pub wind_factors: Vec<f64>,
    /// Prior weights of the wind factors (empty = uniform).
    pub wind_prior: Vec<f64>,
    /// Intermittency hypotheses: the probability that a whole interval
    /// reads zero.
    pub zero_p: Vec<f64>,
    /// Prior weights of the intermittency levels (empty = uniform).
    pub zero_prior: Vec<f64>,
    /// Probability mixed uniformly over every hit value, so that no reading
    /// has likelihood zero.
    pub floor: f64,
    /// What infotaxis minimises: `joint`, `source` or `position`.
    pub objective: Objective,
    /// Each reading's likelihood enters the update raised to this power,
    /// in (0, 1]: 1 is plain Bayes; below 1 a reading counts as a fraction
    /// of an independent one, as successive readings of a meandering,
    /// puffing plume are not independent (a tempered or "power" posterior).
    pub temper: f64,
    /// The correlation of readings taken at one cell, in [0, 1): the
    /// `n`-th reading there enters the update as the increment of an
    /// equicorrelated effective sample size, `n / (1 + (n - 1) rho)`, so
    /// hovering or returning to a cell never adds more than `1 / rho`
    /// readings' worth of evidence (0 = independent readings). On top of
    /// `temper`; a fleet's members share the count of each cell.
    pub repeat_correlation: f64,
    /// The readings of a cell count as correlated only among the latest
    /// this many readings (every member's, in a fleet): the plume's puffs
    /// and meander pass, so a return much later is a fresh reading. 0 =
    /// the whole survey.
    pub repeat_window: usize,
    /// Overdispersion of the hit law: each reading's mean varies by a gamma
    /// factor of this squared coefficient of variation (a negative binomial
    /// law, variance `mu + dispersion mu²`); 0 is Poisson. Puffs make
    /// turbulent readings burstier than Poisson.
    pub dispersion: f64,
    /// The plume's meander as a latent state that moves between readings:
    /// the plume axis' turns off the mean wind, degrees (e.g. `[-20.0,
    /// 0.0, 20.0]`; empty = a straight plume, the default). Each state is a
    /// nuisance hypothesis, uniform a priori.
    pub meander_deg: Vec<f64>,
    /// Between two readings the meander keeps its state with this
    /// probability, else it is redrawn from its prior (a Markov chain; 1 =
    /// a fixed, unknown turn).
    pub meander_stay: f64,
}

impl Default for BeliefConfig {
    fn default() -> Self {
        BeliefConfig {
            kind: BeliefKind::Field,
            source_points: 5,
            source_hypotheses: 4,
            position_sd_m: 0.5,
            wind_factors: vec![0.5, 0.71, 1.0, 1.41, 2.0],
            wind_prior: Vec::new(),
            zero_p: vec![0.0, 0.2, 0.4],
            zero_prior: Vec::new(),
            floor: 1e-3,
            objective: Objective::Joint,
            temper: 0.8,
            repeat_correlation: 0.0,
            repeat_window: 0,
            dispersion: 0.5,
            meander_deg: Vec::new(),
            meander_stay: 0.5,
        }
    }
}

impl BeliefConfig {
    /// The paper's belief.
    pub fn paper() -> Self {
        BeliefConfig { kind: BeliefKind::Paper, ..BeliefConfig::default() }
    }

    /// The cell belief: the field belief's default before the position
    /// belief (one hypothesis a cell, each law averaged over the cell,
    /// 0.8-tempered), the belief `models/fc-field.onnx` was made for.
    pub fn cell() -> Self {
        BeliefConfig { source_hypotheses: 1, ..BeliefConfig::default() }
    }

    /// Checks every value; the error names the key (`belief.*`) and value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.source_points == 0 || self.source_points > 15 {
            return Err(invalid("belief.source_points", self.source_points, "must be 1..=15"));
        }
        if !(self.position_sd_m.is_finite() && (0.0..=100.0).contains(&self.position_sd_m)) {
            return Err(invalid("belief.position_sd_m", self.position_sd_m, "must be in [0, 100] m"));
        }
        if self.wind_factors.is_empty() || self.wind_factors.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(invalid(
                "belief.wind_factors",
                &self.wind_factors,
                "needs values, each finite and >= 0",
            ));
        }
        if self.zero_p.is_empty() || self.zero_p.iter().any(|z| !(0.0..1.0).contains(z)) {
            return Err(invalid("belief.zero_p", &self.zero_p, "needs values, each in [0, 1)"));
        }
        for (key, prior, len) in [
            ("belief.wind_prior", &self.wind_prior, self.wind_factors.len()),
            ("belief.zero_prior", &self.zero_prior, self.zero_p.len()),
        ] {
            let bad_values = prior.iter().any(|p| !(p.is_finite() && *p > 0.0));
            if !prior.is_empty() && (prior.len() != len || bad_values) {
                return Err(invalid(key, prior, &format!("needs {len} weights, each finite and > 0")));
            }
        }
        if !(0.0..0.5).contains(&self.floor) {
            return Err(invalid("belief.floor", self.floor, "must be in [0, 0.5)"));
        }
        if self.meander_deg.len() > 9 || self.meander_deg.iter().any(|d| !(d.is_finite() && d.abs() <= 90.0))
        {
            return Err(invalid(
                "belief.meander_deg",
                &self.meander_deg,
                "at most 9 turns, each within +-90 degrees",
            ));
        }
        if !(0.0..=1.0).contains(&self.meander_stay) {
            return Err(invalid("belief.meander_stay", self.meander_stay, "must be in [0, 1]"));
        }
        if !(self.dispersion.is_finite() && (0.0..=10.0).contains(&self.dispersion)) {
            return Err(invalid("belief.dispersion", self.dispersion, "must be in [0, 10]"));
        }
        if !(0.0..1.0).contains(&self.repeat_correlation) {
            return Err(invalid("belief.repeat_correlation", self.repeat_correlation, "must be in [0, 1)"));
        }
        if self.repeat_window > 100_000 {
            return Err(invalid(
                "belief.repeat_window",
                self.repeat_window,
                "must be at most 100000 readings",
            ));
        }
        if !(self.temper > 0.0 && self.temper <= 1.0) {
            return Err(invalid("belief.temper", self.temper, "must be in (0, 1]"));
        }
        if self.source_hypotheses == 0 || self.source_hypotheses > 5 {
            return Err(invalid("belief.source_hypotheses", self.source_hypotheses, "must be 1..=5"));
        }
        if self.wind_factors.len() * self.zero_p.len() > 64 {
            return Err(invalid(
                "belief.wind_factors",
                &self.wind_factors,
                "with belief.zero_p, at most 64 atmospheres",
            ));
        }
        Ok(())
    }
}
