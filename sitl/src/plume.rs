//! The true plume and the simulated gas sensor.
//!
//! This is the ground truth of every simulated flight, written apart from the
//! estimator's model: the source sits in continuous space (metres, local
//! NED relative to home), the wind comes *from* a compass direction, and the
//! mean hit rate of paper Eq. (1) is evaluated at the vehicle's actual
//! position, converted to cell units with the cell size. Hits per sampling
//! interval are Poisson draws of the interval's mean rate, capped at the
//! true flux's `hmax` (the spec's convention), so the estimator and the world
//! agree unless a mismatch knob says otherwise.

use crate::filament::{FilamentConfig, FilamentPlume, PlumeKind};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use statrs::distribution::{Discrete, Poisson};

/// The plume world's constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlumeConfig {
    /// Source position north of home, metres.
    pub source_north_m: f64,
    /// Source position east of home, metres.
    pub source_east_m: f64,
    /// True flux (same units as the estimator's flux list).
    pub flux: f64,
    /// Direction the wind comes from, degrees clockwise from north.
    pub wind_from_deg: f64,
    /// Size of one model cell, metres.
    pub cell_m: f64,
    /// Wind speed `V`, non-dimensional (cell units).
    pub wind_speed: f64,
    /// Diffusivity `D`, non-dimensional.
    pub diffusivity: f64,
    /// Particle lifetime `tau`, non-dimensional.
    pub lifetime: f64,
    /// Sensor radius `r`, cells.
    pub agent_radius: f64,
    /// Hit cap; `None` applies the spec's rule to the true flux.
    pub cap: Option<u32>,
    /// Mismatch: added to the wind direction the world really has, degrees.
    pub wind_offset_deg: f64,
    /// Mismatch: probability that a whole interval reads zero (intermittency).
    pub zero_probability: f64,
    /// `mean` (Eq. 1's rate, Poisson hits) or `filament` (puffs).
    pub kind: PlumeKind,
    /// The filament plume's constants.
    pub filament: FilamentConfig,
}

impl Default for PlumeConfig {
    fn default() -> Self {
        PlumeConfig {
            source_north_m: 30.0,
            source_east_m: -20.0,
            flux: 3.0,
            wind_from_deg: 270.0,
            cell_m: 10.0,
            wind_speed: 2.0,
            diffusivity: 2.0,
            lifetime: 1.0e7,
            agent_radius: 0.5,
            cap: None,
            wind_offset_deg: 0.0,
            zero_probability: 0.0,
            kind: PlumeKind::Mean,
            filament: FilamentConfig::default(),
        }
    }
}

/// The evaluated plume: constants derived once.
#[derive(Debug, Clone)]
pub struct Plume {
    cfg: PlumeConfig,
    lambda: f64,
    prefactor: f64,
    /// Unit vector the wind blows towards, (north, east).
    downwind: (f64, f64),
    cap: u32,
}

impl Plume {
    /// Derives the plume's constants from its configuration.
    pub fn new(cfg: PlumeConfig) -> Self {
        let (v, d, tau) = (cfg.wind_speed, cfg.diffusivity, cfg.lifetime);
        let lambda = (d * tau / (1.0 + v * v * tau / (4.0 * d))).sqrt();
        let prefactor = 1.0 / (lambda / cfg.agent_radius).ln();
        let to_rad = (cfg.wind_from_deg + cfg.wind_offset_deg + 180.0).to_radians();
        let downwind = (to_rad.cos(), to_rad.sin());
        let mut plume = Plume { cfg, lambda, prefactor, downwind, cap: 1 };
        plume.cap = match plume.cfg.cap {
            Some(c) => c.max(1),
            None => {
                // One cell downwind of the source, on the wind axis.
                let mu1 = plume.mean_hits_cells(1.0, 1.0);
                (mu1 + mu1.sqrt()).ceil().clamp(1.0, 1000.0) as u32
            }
        };
        plume
    }

    /// The configuration.
    pub fn config(&self) -> &PlumeConfig {
        &self.cfg
    }

    /// The hit cap of the true flux.
    pub fn cap(&self) -> u32 {
        self.cap
    }

    /// Dispersion length `lambda`, cells.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// Mean hits at `dist_cells` from the source, `down_cells` of it downwind.
    fn mean_hits_cells(&self, dist_cells: f64, down_cells: f64) -> f64 {
        if dist_cells <= 0.0 {
            return f64::INFINITY;
        }
        let c = &self.cfg;
        c.flux
            * self.prefactor
            * (down_cells * c.wind_speed / (2.0 * c.diffusivity)).exp()
            * puruspe::Kn(0, dist_cells / self.lambda)
    }

    /// Mean hits per sampling interval with the sensor at (`north_m`,
    /// `east_m`) relative to home; infinite exactly on the source.
    pub fn mean_hits(&self, north_m: f64, east_m: f64) -> f64 {
        let dn = (north_m - self.cfg.source_north_m) / self.cfg.cell_m;
        let de = (east_m - self.cfg.source_east_m) / self.cfg.cell_m;
        let down = dn * self.downwind.0 + de * self.downwind.1;
        self.mean_hits_cells(dn.hypot(de), down)
    }

    /// Draws the hits of one interval whose mean rate was `mu`.
    pub fn sample(&self, mu: f64, rng: &mut impl Rng) -> u32 {
        if self.cfg.zero_probability > 0.0 && rng.random::<f64>() < self.cfg.zero_probability {
            return 0;
        }
        if !mu.is_finite() {
            return self.cap;
        }
        if mu <= 0.0 {
            return 0;
        }
        let Ok(pois) = Poisson::new(mu) else { return 0 };
        let u: f64 = rng.random();
        let mut cum = 0.0;
        for h in 0..self.cap {
            cum += pois.pmf(u64::from(h));
            if u < cum {
                return h;
            }
        }
        self.cap
    }
}

/// The plume a world or sensor node runs: the mean field, or a filament
/// field stepped in time, read at the sensor's true position.
#[derive(Debug, Clone)]
pub struct WorldPlume {
    mean: Plume,
    filament: Option<FilamentPlume>,
    interval_s: f64,
}

impl WorldPlume {
    /// The plume of `cfg` for a sensor sampling every `interval_s` seconds
    /// (the model's time unit), seeded by `seed`.
    pub fn new(cfg: PlumeConfig, interval_s: f64, seed: u64) -> Self {
        let filament =
            (cfg.kind == PlumeKind::Filament).then(|| FilamentPlume::new(&cfg, cfg.filament, seed));
        let mean = Plume::new(cfg);
        let mut p = WorldPlume { mean, filament, interval_s: interval_s.max(1e-6) };
        // Start with a developed plume, not an empty sky.
        if p.filament.is_some() {
            for _ in 0..300 {
                p.step(0.1 * p.interval_s);
            }
        }
        p
    }

    /// Advances the plume by `dt_s` seconds (nothing to do for the mean).
    pub fn step(&mut self, dt_s: f64) {
        if let Some(f) = &mut self.filament {
            f.step(dt_s / self.interval_s);
        }
    }

    /// Hits per sampling interval at (`north_m`, `east_m`) now: Eq. 1's
    /// mean, or the filament field's instantaneous rate.
    pub fn rate(&self, north_m: f64, east_m: f64) -> f64 {
        match &self.filament {
            None => self.mean.mean_hits(north_m, east_m),
            Some(f) => {
                let c = &self.mean.cfg;
                f.rate([(north_m - c.source_north_m) / c.cell_m, (east_m - c.source_east_m) / c.cell_m])
            }
        }
    }

    /// Draws an interval's hits from its mean rate (see [`Plume::sample`]).
    pub fn sample(&self, mu: f64, rng: &mut impl Rng) -> u32 {
        self.mean.sample(mu, rng)
    }

    /// The wind the world has now: where it blows from (degrees) and its
    /// speed as a multiple of the mean (the filament's meander; steady
    /// otherwise).
    pub fn wind(&self) -> (f64, f64) {
        let c = &self.mean.cfg;
        match &self.filament {
            None => (c.wind_from_deg + c.wind_offset_deg, 1.0),
            Some(f) => {
                let (from, v) = f.wind();
                (from, if c.wind_speed > 0.0 { v / c.wind_speed } else { 1.0 })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_from_the_west_blows_east() {
        let p = Plume::new(PlumeConfig { source_north_m: 0.0, source_east_m: 0.0, ..Default::default() });
        // 2 cells east (downwind) against 2 cells west: exp(2 V/2D) / exp(-2 V/2D) = e^2.
        let ratio = p.mean_hits(0.0, 20.0) / p.mean_hits(0.0, -20.0);
        assert!((ratio - std::f64::consts::E.powi(2)).abs() < 1e-9, "{ratio}");
        assert!(p.mean_hits(0.0, 0.0).is_infinite());
        assert_eq!(p.cap(), 6); // flux 3 in the paper setting
    }
}
