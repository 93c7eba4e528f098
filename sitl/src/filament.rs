//! The filament (puff) plume: a turbulent, intermittent world whose long-run
//! mean is the paper's Eq. (1).
//!
//! After Farrell, Murlis, Long, Li and Cardé, "Filament-based atmospheric
//! dispersion model to achieve short time-scale structure of odor plumes"
//! (Environmental Fluid Mechanics, 2002): the source releases puffs, each
//! puff is carried by the wind, its centre wanders (small-scale turbulence)
//! and it grows (relative dispersion); the sensor meets the gas of the puffs
//! near it. Here, in the model's units (lengths in cells, time in sampling
//! intervals):
//!
//! - **Release**: a Poisson process of rate `phi` puffs per interval, `phi`
//!   the true flux, each puff of unit mass decaying as `exp(-age / tau)`.
//! - **Wind**: one wind for the whole field, the mean `V` from the mean
//!   direction, times `1 + s(t)` and turned by `theta(t)`, where `s` and
//!   `theta` are independent Ornstein-Uhlenbeck processes (standard
//!   deviations `speed_sd` and `meander_sd_deg`, correlation time
//!   `meander_intervals`). All puffs turn together: the plume meanders.
//! - **Puffs**: each centre moves with the wind plus a random walk of
//!   diffusivity `(1 - growth_share) D`; each puff is a Gaussian whose
//!   variance grows from `release_sd_cells²` at `2 growth_share D` per
//!   interval. Centre walk and growth add up to `D`, so without meander the
//!   ensemble mean density is the steady advection-diffusion solution
//!   `c = phi / (2 pi D) exp(x V / 2D) K0(d / lambda)`.
//! - **Hits**: the sensor (radius `r`) absorbs at the rate
//!   `k c` with `k = 2 pi D / ln(lambda / r)`, the rate of a perfect
//!   absorber of radius `r` in 2-D, so the long-run mean rate is exactly
//!   Eq. (1): `phi / ln(lambda / r) exp(x V / 2D) K0(d / lambda)`. An
//!   interval's hits are a Poisson draw of the rate integrated over it: a
//!   doubly stochastic count, far more variable than Poisson when puffs come
//!   and go.
//!
//! Seeded and deterministic; a puff is dropped once its mass is below 1e-4
//! or it is more than [`MAX_RANGE_CELLS`] from the source.

use crate::vehicle::gauss;
use rand::{Rng, RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// Puffs farther than this from the source (cells) are dropped.
pub const MAX_RANGE_CELLS: f64 = 40.0;

/// Which plume the world has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PlumeKind {
    /// Eq. (1)'s mean rate, Poisson hits (the estimator's own model).
    #[default]
    Mean,
    /// The filament plume of this module.
    Filament,
}

impl PlumeKind {
    /// Parses `mean` or `filament`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "mean" => Some(PlumeKind::Mean),
            "filament" => Some(PlumeKind::Filament),
            _ => None,
        }
    }
}

/// The filament plume's constants (documented in docs/sitl.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilamentConfig {
    /// Share of `D` that grows the puffs (the rest moves their centres).
    pub growth_share: f64,
    /// Puff standard deviation at release, cells.
    pub release_sd_cells: f64,
    /// Standard deviation of the wind direction's meander, degrees.
    pub meander_sd_deg: f64,
    /// Standard deviation of the wind speed, as a fraction of the mean.
    pub speed_sd: f64,
    /// Correlation time of the meander, sampling intervals.
    pub meander_intervals: f64,
}

impl Default for FilamentConfig {
    fn default() -> Self {
        FilamentConfig {
            growth_share: 0.02,
            release_sd_cells: 0.25,
            meander_sd_deg: 20.0,
            speed_sd: 0.15,
            meander_intervals: 10.0,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Puff {
    /// Position relative to the source, cells, (north, east).
    x: [f64; 2],
    /// Age, intervals.
    age: f64,
}

/// A running filament plume.
#[derive(Debug, Clone)]
pub struct FilamentPlume {
    fc: FilamentConfig,
    flux: f64,
    v: f64,
    d: f64,
    tau: f64,
    /// Absorption rate constant `2 pi D / ln(lambda / r)`.
    k: f64,
    /// Mean direction the wind blows towards, radians from north.
    to_rad: f64,
    puffs: Vec<Puff>,
    theta_rad: f64,
    speed_dev: f64,
    next_release: f64,
    rng: Pcg64,
}

/// The wait to the next event of a Poisson process of `rate` per interval.
fn exponential(rng: &mut impl Rng, rate: f64) -> f64 {
    if rate > 0.0 { -rng.random::<f64>().max(1e-300).ln() / rate } else { f64::MAX }
}

impl FilamentPlume {
    /// A plume with no puffs yet, for the source of `cfg`, seeded by `seed`.
    pub fn new(cfg: &crate::plume::PlumeConfig, fc: FilamentConfig, seed: u64) -> Self {
        let (v, d, tau) = (cfg.wind_speed, cfg.diffusivity, cfg.lifetime);
        let lambda = (d * tau / (1.0 + v * v * tau / (4.0 * d))).sqrt();
        let mut rng = Pcg64::seed_from_u64(seed ^ 0xF11A_3E47);
        let next_release = exponential(&mut rng, cfg.flux);
        FilamentPlume {
            fc,
            flux: cfg.flux,
            v,
            d,
            tau,
            k: std::f64::consts::TAU * d / (lambda / cfg.agent_radius).ln(),
            to_rad: (cfg.wind_from_deg + cfg.wind_offset_deg + 180.0).to_radians(),
            puffs: Vec::new(),
            theta_rad: 0.0,
            speed_dev: 0.0,
            next_release,
            rng,
        }
    }

    /// Advances the plume by `dt` sampling intervals.
    pub fn step(&mut self, dt: f64) {
        let fc = self.fc;
        // The meander: exact Ornstein-Uhlenbeck steps.
        let a = (-dt / fc.meander_intervals.max(1e-9)).exp();
        let b = (1.0 - a * a).sqrt();
        self.theta_rad = a * self.theta_rad + b * fc.meander_sd_deg.to_radians() * gauss(&mut self.rng);
        self.speed_dev = a * self.speed_dev + b * fc.speed_sd * gauss(&mut self.rng);
        let dir = self.to_rad + self.theta_rad;
        let speed = self.v * (1.0 + self.speed_dev).max(0.0);
        let drift = [speed * dir.cos() * dt, speed * dir.sin() * dt];
        let walk = (2.0 * (1.0 - fc.growth_share) * self.d * dt).sqrt();
        for p in &mut self.puffs {
            p.x[0] += drift[0] + walk * gauss(&mut self.rng);
            p.x[1] += drift[1] + walk * gauss(&mut self.rng);
            p.age += dt;
        }
        let tau = self.tau;
        self.puffs.retain(|p| (-p.age / tau).exp() > 1e-4 && p.x[0].hypot(p.x[1]) < MAX_RANGE_CELLS);
        // Releases during this step start at the source.
        self.next_release -= dt;
        while self.next_release <= 0.0 {
            self.puffs.push(Puff { x: [0.0, 0.0], age: 0.0 });
            self.next_release += exponential(&mut self.rng, self.flux);
        }
    }

    /// The wind now: where it blows from (degrees) and its speed (cells per
    /// interval).
    pub fn wind(&self) -> (f64, f64) {
        let from = (self.to_rad + self.theta_rad).to_degrees() - 180.0;
        (from.rem_euclid(360.0), self.v * (1.0 + self.speed_dev).max(0.0))
    }

    /// Puff centres relative to the source, cells (north, east), with their
    /// standard deviations: for drawing.
    pub fn puff_shapes(&self) -> Vec<([f64; 2], f64)> {
        self.puffs.iter().map(|p| (p.x, self.puff_var(p).sqrt())).collect()
    }

    fn puff_var(&self, p: &Puff) -> f64 {
        self.fc.release_sd_cells.powi(2) + 2.0 * self.fc.growth_share * self.d * p.age
    }

    /// Instantaneous hit rate, hits per interval, at `x` cells (north, east)
    /// from the source.
    pub fn rate(&self, x: [f64; 2]) -> f64 {
        let mut c = 0.0;
        for p in &self.puffs {
            let s2 = self.puff_var(p);
            let d2 = (x[0] - p.x[0]).powi(2) + (x[1] - p.x[1]).powi(2);
            if d2 < 50.0 * s2 {
                c += (-p.age / self.tau).exp() * (-d2 / (2.0 * s2)).exp() / (std::f64::consts::TAU * s2);
            }
        }
        self.k * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plume::{Plume, PlumeConfig};

    /// Long-run mean rate and per-interval count statistics at offsets
    /// (cells downwind, cells crosswind to the right).
    fn measure(offsets: &[[f64; 2]], intervals: usize) -> Vec<(f64, f64, f64)> {
        // Wind from the west: downwind is east, right of downwind is south.
        let cfg = PlumeConfig { source_north_m: 0.0, source_east_m: 0.0, ..PlumeConfig::default() };
        let mut plume = FilamentPlume::new(&cfg, FilamentConfig::default(), 7);
        let mut rng = Pcg64::seed_from_u64(3);
        // Poisson draws without a cap.
        let draws = Plume::new(PlumeConfig { cap: Some(1000), ..cfg.clone() });
        let dt = 0.1;
        for _ in 0..(50.0 / dt) as usize {
            plume.step(dt);
        }
        let mut out = vec![(0.0, 0.0, 0.0); offsets.len()];
        let mut counts: Vec<Vec<f64>> = vec![Vec::new(); offsets.len()];
        for _ in 0..intervals {
            let mut integral = vec![0.0; offsets.len()];
            for _ in 0..(1.0 / dt) as usize {
                plume.step(dt);
                for (acc, o) in integral.iter_mut().zip(offsets) {
                    *acc += plume.rate([-o[1], o[0]]) * dt;
                }
            }
            for ((o, c), mu) in out.iter_mut().zip(&mut counts).zip(&integral) {
                o.0 += mu / intervals as f64;
                let h = f64::from(draws.sample(*mu, &mut rng));
                c.push(h);
            }
        }
        for (o, c) in out.iter_mut().zip(&counts) {
            let m = c.iter().sum::<f64>() / c.len() as f64;
            o.1 = m;
            o.2 = c.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (c.len() - 1) as f64;
        }
        out
    }

    #[test]
    fn the_long_run_mean_is_eq1_and_counts_are_bursty() {
        let cfg = PlumeConfig { source_north_m: 0.0, source_east_m: 0.0, ..PlumeConfig::default() };
        let eq1 = Plume::new(cfg.clone());
        let offsets = [[1.0, 0.0], [2.0, 0.0], [3.0, 1.0], [4.0, -1.0], [2.0, 2.0], [-1.0, 0.0]];
        let got = measure(&offsets, 4000);
        for (o, (rate, mean, var)) in offsets.iter().zip(&got) {
            // Offset (down, right) in metres: east = down * cell, north = -right * cell.
            let want = eq1.mean_hits(-o[1] * cfg.cell_m, o[0] * cfg.cell_m);
            let ratio = rate / want;
            println!(
                "offset {o:?}: rate {rate:.3} Eq.1 {want:.3} ratio {ratio:.2} counts mean {mean:.2} var {var:.2}"
            );
            assert!((0.8..1.2).contains(&ratio), "offset {o:?}: ratio {ratio}");
        }
        // Two cells downwind: bursts, not Poisson.
        let (_, mean, var) = got[1];
        assert!(var >= 2.0 * mean, "variance {var} against mean {mean}");
    }
}
