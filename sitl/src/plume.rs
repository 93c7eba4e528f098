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

use crate::concentration::Air;
use crate::field::PlumeField;
use crate::filament::{FilamentConfig, FilamentPlume, PlumeKind};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use statrs::distribution::{Discrete, Poisson};
use std::sync::Arc;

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
    /// A foreign plume world read from a field file, instead of `kind`
    /// (set by `--plume-file`; not part of a config file).
    #[serde(skip)]
    pub field: Option<FieldPlacement>,
}

/// Where a field file's grid frame lies in the world (docs/sitl.md).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldPlacement {
    /// The field.
    pub field: Arc<PlumeField>,
    /// North/east of the grid frame's origin (the centre of grid cell
    /// `(0, 0)`) from home, metres.
    pub origin_ne_m: [f64; 2],
    /// Direction of the grid frame's first axis, degrees clockwise from
    /// north (the survey's downwind direction).
    pub axis_deg: f64,
    /// Seconds into the record at which the world starts.
    pub time_offset_s: f64,
}

impl FieldPlacement {
    /// `field` laid on a survey grid of `grid_size` cells a side, each
    /// `cell_m` metres, whose start cell `start` is at `start_ne_m` from
    /// home and whose `+i` axis points downwind of `wind_from_deg`;
    /// refused if the field does not cover the grid's cells.
    pub fn for_grid(
        field: Arc<PlumeField>,
        grid_size: usize,
        cell_m: f64,
        start: [usize; 2],
        start_ne_m: [f64; 2],
        wind_from_deg: f64,
    ) -> Result<FieldPlacement, crate::field::FieldError> {
        field.check_covers_grid(grid_size, cell_m)?;
        let mut p = FieldPlacement {
            field,
            origin_ne_m: start_ne_m,
            axis_deg: wind_from_deg + 180.0,
            time_offset_s: 0.0,
        };
        // The origin is the centre of cell (0, 0): `start` cells back.
        let back = p.to_ne([-(start[0] as f64) * cell_m, -(start[1] as f64) * cell_m]);
        p.origin_ne_m = back;
        Ok(p)
    }

    /// Unit vectors (north, east) of the frame's two axes.
    fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let a = self.axis_deg.to_radians();
        let u = [a.cos(), a.sin()];
        (u, [-u[1], u[0]])
    }

    /// Grid-frame metres of a north/east position.
    pub fn to_frame(&self, north_m: f64, east_m: f64) -> [f64; 2] {
        let (u, v) = self.axes();
        let d = [north_m - self.origin_ne_m[0], east_m - self.origin_ne_m[1]];
        [d[0] * u[0] + d[1] * u[1], d[0] * v[0] + d[1] * v[1]]
    }

    /// North/east of grid-frame metres.
    pub fn to_ne(&self, frame_m: [f64; 2]) -> [f64; 2] {
        let (u, v) = self.axes();
        [
            self.origin_ne_m[0] + frame_m[0] * u[0] + frame_m[1] * v[0],
            self.origin_ne_m[1] + frame_m[0] * u[1] + frame_m[1] * v[1],
        ]
    }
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
            field: None,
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
    field: Option<FieldPlacement>,
    interval_s: f64,
    /// Seconds since the world started.
    t_s: f64,
}

impl WorldPlume {
    /// The plume of `cfg` for a sensor sampling every `interval_s` seconds
    /// (the model's time unit), seeded by `seed`.
    pub fn new(cfg: PlumeConfig, interval_s: f64, seed: u64) -> Self {
        let field = cfg.field.clone();
        let filament = (cfg.kind == PlumeKind::Filament && field.is_none())
            .then(|| FilamentPlume::new(&cfg, cfg.filament, seed));
        let mean = Plume::new(cfg);
        let mut p = WorldPlume { mean, filament, field, interval_s: interval_s.max(1e-6), t_s: 0.0 };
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
        self.t_s += dt_s;
        if let Some(f) = &mut self.filament {
            f.step(dt_s / self.interval_s);
        }
    }

    /// Hits per sampling interval at (`north_m`, `east_m`) now: Eq. 1's
    /// mean, or the filament field's instantaneous rate (0 in a field
    /// file's world, which only a concentration sensor can read).
    pub fn rate(&self, north_m: f64, east_m: f64) -> f64 {
        if self.field.is_some() {
            return 0.0;
        }
        match &self.filament {
            None => self.mean.mean_hits(north_m, east_m),
            Some(f) => {
                let c = &self.mean.cfg;
                f.rate([(north_m - c.source_north_m) / c.cell_m, (east_m - c.source_east_m) / c.cell_m])
            }
        }
    }

    /// The air a concentration sensor at (`north_m`, `east_m`) breathes
    /// now: whiffs at the plume's hit rate, or a field file's ppm.
    pub fn air(&self, north_m: f64, east_m: f64) -> Air {
        match &self.field {
            Some(f) => {
                let x = f.to_frame(north_m, east_m);
                Air::Ppm(f.field.ppm_at(x[0], x[1], self.t_s + f.time_offset_s))
            }
            None => Air::Whiffs { rate_hz: self.rate(north_m, east_m) / self.interval_s },
        }
    }

    /// Whether the world is a field file's (readable only as ppm).
    pub fn is_field(&self) -> bool {
        self.field.is_some()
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
        if let Some(f) = &self.field
            && let (Some(w), Some(mean)) =
                (f.field.wind_at(self.t_s + f.time_offset_s), f.field.mean_wind_speed_m_s())
        {
            let (u, v) = f.axes();
            let (n, e) = (w[0] * u[0] + w[1] * v[0], w[0] * u[1] + w[1] * v[1]);
            let from = (e.atan2(n).to_degrees() + 180.0).rem_euclid(360.0);
            return (from, if mean > 0.0 { n.hypot(e) / mean } else { 1.0 });
        }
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
