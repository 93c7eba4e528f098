//! Worlds that are not the belief's model, for `plumepilot eval`.
//!
//! The paper's world (the default) draws each reading from the belief's own
//! kernel: the source at a cell centre, the sensor at a cell centre, the
//! belief's V and D, wind along `+i`. A [`World`] can instead put the source
//! anywhere in the grid's area, the sensor a Gaussian error off its cell's
//! centre, use another V and D, make whole intervals read zero
//! (intermittency), and turn the true wind off the grid's axis. Its mean
//! hits are paper Eq. 1 at the continuous agent-source offset; its readings
//! are Poisson draws clipped to the true flux's top hit value in the
//! paper's kernel (where that kernel puts every reading at the source), so
//! the world and the belief differ only in the knobs set.

use crate::config::{ConfigError, ModelConfig, invalid};
use crate::grid::Cell;
use crate::model::Plume;
use crate::model::kernel::capped_poisson;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Where the true source sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SourcePlacement {
    /// At the centre of the true cell (the paper's).
    #[default]
    Centre,
    /// Uniform over the true cell, so uniform over the grid's area.
    Continuous,
}

/// The plume of a simulated flight's world (`demo`, `flights`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PlumeModel {
    /// Eq. (1)'s mean rate with Poisson hits.
    #[default]
    Mean,
    /// Puffs that meander with the wind (the sitl crate's filament plume;
    /// its long-run mean is Eq. 1). Flights only: `eval` draws from Eq. 1.
    Filament,
}

/// The true world of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct World {
    /// Where the true source sits.
    pub source: SourcePlacement,
    /// Standard deviation of the sensor's true position about its cell's
    /// centre, per axis, metres.
    pub position_sd_m: f64,
    /// Cell size, metres (converts the position error to cells and the
    /// location error to metres).
    pub cell_m: f64,
    /// The world's V (`None`: the belief's).
    pub wind_speed: Option<f64>,
    /// The world's D (`None`: the belief's).
    pub diffusivity: Option<f64>,
    /// Probability that a whole interval reads zero.
    pub zero_p: f64,
    /// The true wind's direction off the grid's `+i` axis, degrees.
    pub wind_offset_deg: f64,
    /// The plume of simulated flights (`demo`, `flights`); `eval` refuses
    /// `filament`.
    pub plume: PlumeModel,
}

impl Default for World {
    fn default() -> Self {
        World {
            source: SourcePlacement::Centre,
            position_sd_m: 0.0,
            cell_m: 10.0,
            wind_speed: None,
            diffusivity: None,
            zero_p: 0.0,
            wind_offset_deg: 0.0,
            plume: PlumeModel::Mean,
        }
    }
}

/// The true source of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Its cell.
    pub cell: Cell,
    /// Its offset from the cell's centre, cells, in `[-0.5, 0.5)` per axis.
    pub offset: [f64; 2],
    /// Flux index.
    pub flux_index: usize,
}

impl Truth {
    /// The source's continuous position, cells (`i`, `j`).
    pub fn position(&self) -> [f64; 2] {
        [self.cell.i as f64 + self.offset[0], self.cell.j as f64 + self.offset[1]]
    }
}

impl World {
    /// The paper's world: readings from the belief's own kernel.
    pub fn is_paper(&self) -> bool {
        let d = World::default();
        self.source == d.source
            && self.position_sd_m == 0.0
            && self.wind_speed.is_none()
            && self.diffusivity.is_none()
            && self.zero_p == 0.0
            && self.wind_offset_deg == 0.0
    }

    /// A short name for reports: `paper`, or the knobs that differ.
    pub fn label(&self) -> String {
        if self.is_paper() {
            return "paper".into();
        }
        let mut parts = Vec::new();
        if self.source == SourcePlacement::Continuous {
            parts.push("continuous source".to_string());
        }
        if self.position_sd_m > 0.0 {
            parts.push(format!("position sd {} m", self.position_sd_m));
        }
        if let Some(v) = self.wind_speed {
            parts.push(format!("V {v}"));
        }
        if let Some(d) = self.diffusivity {
            parts.push(format!("D {d}"));
        }
        if self.zero_p > 0.0 {
            parts.push(format!("zero p {}", self.zero_p));
        }
        if self.wind_offset_deg != 0.0 {
            parts.push(format!("wind offset {} deg", self.wind_offset_deg));
        }
        parts.join(", ")
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, v: f64, why: &str| Err(invalid(&format!("world.{k}"), v, why));
        if !(self.position_sd_m.is_finite() && self.position_sd_m >= 0.0) {
            return bad("position_sd_m", self.position_sd_m, "must be finite and >= 0");
        }
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return bad("cell_m", self.cell_m, "must be finite and > 0");
        }
        if let Some(v) = self.wind_speed.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            return bad("wind_speed", v, "must be finite and >= 0");
        }
        if let Some(d) = self.diffusivity.filter(|d| !(d.is_finite() && *d > 0.0)) {
            return bad("diffusivity", d, "must be finite and > 0");
        }
        if !(0.0..1.0).contains(&self.zero_p) {
            return bad("zero_p", self.zero_p, "must be in [0, 1)");
        }
        if !self.wind_offset_deg.is_finite() {
            return bad("wind_offset_deg", self.wind_offset_deg, "must be finite");
        }
        Ok(())
    }

    /// The true source for hypothesis (`cell`, `flux_index`), its offset
    /// drawn from `rng` when the source is continuous.
    pub fn truth(&self, cell: Cell, flux_index: usize, rng: &mut impl Rng) -> Truth {
        let offset = match self.source {
            SourcePlacement::Centre => [0.0, 0.0],
            SourcePlacement::Continuous => [rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5],
        };
        Truth { cell, offset, flux_index }
    }

    /// The world's plume for the model `cfg`: its own V and D, and so its
    /// own dispersion length lambda.
    pub fn plume(&self, cfg: &ModelConfig) -> Plume {
        Plume::new(&ModelConfig {
            wind_speed: self.wind_speed.unwrap_or(cfg.wind_speed),
            diffusivity: self.diffusivity.unwrap_or(cfg.diffusivity),
            ..cfg.clone()
        })
    }

    /// One reading at `cell` in `plume` (see [`Self::plume`]): the sensor's
    /// true position drawn about the cell's centre, Eq. 1 at the continuous
    /// offset in the true wind's frame, intermittency, a Poisson draw
    /// clipped to `max_hits`.
    pub fn reading(
        &self,
        plume: &Plume,
        cfg: &ModelConfig,
        truth: &Truth,
        cell: Cell,
        max_hits: usize,
        rng: &mut impl Rng,
    ) -> usize {
        let sd = self.position_sd_m / self.cell_m;
        let noise = |rng: &mut _| if sd > 0.0 { sd * gauss(rng) } else { 0.0 };
        let agent = [cell.i as f64 + noise(rng), cell.j as f64 + noise(rng)];
        let src = truth.position();
        let (di, dj) = (agent[0] - src[0], agent[1] - src[1]);
        // Downwind and crosswind components along the true wind.
        let (s, c) = self.wind_offset_deg.to_radians().sin_cos();
        let (down, cross) = (di * c + dj * s, -di * s + dj * c);
        let mu = plume.mean_hits(cfg.fluxes[truth.flux_index], down.hypot(cross), down);
        if self.zero_p > 0.0 && rng.random::<f64>() < self.zero_p {
            return 0;
        }
        // A Poisson draw clipped to max_hits is a draw from the capped law.
        let mut dist = vec![0.0; max_hits + 1];
        capped_poisson(mu, max_hits, &mut dist);
        super::sample_hits(&dist, rng)
    }
}

/// A standard normal draw (Box-Muller).
fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_default_is_the_papers_world_and_knobs_name_themselves() {
        assert!(World::default().is_paper());
        assert_eq!(World::default().label(), "paper");
        let w = World { source: SourcePlacement::Continuous, position_sd_m: 0.5, ..World::default() };
        assert!(!w.is_paper());
        assert_eq!(w.label(), "continuous source, position sd 0.5 m");
        let bad = World { zero_p: 1.0, ..World::default() };
        let msg = bad.validate().unwrap_err().to_string();
        assert!(msg.contains("world.zero_p") && msg.contains("1.0"), "{msg}");
    }

    #[test]
    fn readings_follow_eq1_at_the_continuous_offset() {
        let cfg = ModelConfig::default();
        let plume = Plume::new(&cfg);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let w = World::default();
        // A source a quarter cell off centre, the sensor two cells downwind.
        let truth = Truth { cell: Cell::new(3, 4), offset: [0.25, 0.0], flux_index: 2 };
        let n = 20_000;
        let sum: usize =
            (0..n).map(|_| w.reading(&w.plume(&cfg), &cfg, &truth, Cell::new(5, 4), 1000, &mut rng)).sum();
        let want = plume.mean_hits_at_offset(cfg.fluxes[2], 1.75, 0.0);
        let got = sum as f64 / f64::from(n);
        assert!((got / want - 1.0).abs() < 0.03, "mean {got} against Eq. 1's {want}");
        // A 90-degree wind offset makes the same sensor crosswind.
        let turned = World { wind_offset_deg: 90.0, ..w };
        let sum: usize = (0..n)
            .map(|_| turned.reading(&turned.plume(&cfg), &cfg, &truth, Cell::new(5, 4), 1000, &mut rng))
            .sum();
        let cross = plume.mean_hits_at_offset(cfg.fluxes[2], 0.0, 1.75);
        assert!((sum as f64 / f64::from(n) / cross - 1.0).abs() < 0.03);
        // Intermittency removes its share of intervals.
        let gusty = World { zero_p: 0.5, ..w };
        let zeros = (0..n)
            .filter(|_| gusty.reading(&gusty.plume(&cfg), &cfg, &truth, Cell::new(3, 4), 1000, &mut rng) == 0)
            .count();
        assert!((zeros as f64 / f64::from(n) - 0.5).abs() < 0.02, "{zeros}");
    }
}
