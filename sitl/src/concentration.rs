//! A simulated concentration sensor (metal-oxide, electrochemical or PID
//! style): what a real gas sensor reports, in ppm, at its own rate, for
//! the daemon's concentration front end to count into hits.
//!
//! The air at the sensor carries *whiffs*: the plume's filaments arrive as
//! a Poisson process at the plume's instantaneous hit rate there (the
//! mean plume's Eq. 1, or the filament plume's puffs), each a square pulse
//! `whiff_s` long of an exponentially distributed height (mean
//! `whiff_ppm`: filament concentrations are roughly exponential). On top
//! sit the `background_ppm` and a linear `drift_ppm_per_min`. The sensor
//! follows the air with a first-order lag of `response_s` and adds white
//! noise of `noise_ppm` to each sample, `rate_hz` times a second.

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// How the simulated concentration sensor behaves (docs/sitl.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConcentrationConfig {
    /// Clean-air reading, ppm.
    pub background_ppm: f64,
    /// Drift of the background, ppm a minute.
    pub drift_ppm_per_min: f64,
    /// Standard deviation of each sample's noise, ppm.
    pub noise_ppm: f64,
    /// Time constant of the sensor's response, seconds (0: instant).
    pub response_s: f64,
    /// Mean height of a whiff, ppm.
    pub whiff_ppm: f64,
    /// Duration of a whiff, seconds.
    pub whiff_s: f64,
    /// Samples a second.
    pub rate_hz: f64,
}

impl Default for ConcentrationConfig {
    fn default() -> Self {
        ConcentrationConfig {
            background_ppm: 2.0,
            drift_ppm_per_min: 0.0,
            noise_ppm: 0.05,
            response_s: 0.2,
            whiff_ppm: 5.0,
            whiff_s: 0.3,
            rate_hz: 10.0,
        }
    }
}

/// The air at the sensor during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Air {
    /// Whiffs arrive at this rate, a second (a plume of hit rates).
    Whiffs {
        /// Whiffs a second.
        rate_hz: f64,
    },
    /// The air holds this much gas above the clean air, ppm (a field file).
    Ppm(f64),
}

/// The sensor's state: the whiffs in the air, its lagged reading, its clock.
#[derive(Debug, Clone)]
pub struct ConcentrationSensor {
    cfg: ConcentrationConfig,
    /// Whiffs at the sensor now: (seconds left, height ppm).
    whiffs: Vec<(f64, f64)>,
    /// The sensor element's reading, before noise and background.
    lagged_ppm: f64,
    t_s: f64,
    next_sample_s: f64,
}

impl ConcentrationSensor {
    /// A sensor in clean air at time 0.
    pub fn new(cfg: ConcentrationConfig) -> Self {
        let next_sample_s = 1.0 / cfg.rate_hz;
        ConcentrationSensor { cfg, whiffs: Vec::new(), lagged_ppm: 0.0, t_s: 0.0, next_sample_s }
    }

    /// Advances `dt_s` seconds in `air` (whiffs at the plume's hits per
    /// interval over the interval, or a field's ppm); the sample taken in
    /// that time, if one was due (ppm).
    pub fn step(&mut self, dt_s: f64, air: Air, rng: &mut impl Rng) -> Option<f64> {
        let c = &self.cfg;
        let air = match air {
            Air::Ppm(ppm) => ppm,
            Air::Whiffs { rate_hz } => {
                // New whiffs: Poisson arrivals in dt (an infinite rate saturates).
                let p = if rate_hz.is_finite() { 1.0 - (-rate_hz.max(0.0) * dt_s).exp() } else { 1.0 };
                if rng.random::<f64>() < p {
                    let height = -c.whiff_ppm * (1.0 - rng.random::<f64>()).ln();
                    self.whiffs.push((c.whiff_s, height));
                }
                self.whiffs.iter().map(|w| w.1).sum()
            }
        };
        for w in &mut self.whiffs {
            w.0 -= dt_s;
        }
        self.whiffs.retain(|w| w.0 > 0.0);
        self.lagged_ppm = if c.response_s > 0.0 {
            air + (self.lagged_ppm - air) * (-dt_s / c.response_s).exp()
        } else {
            air
        };
        self.t_s += dt_s;
        if self.t_s + 1e-9 < self.next_sample_s {
            return None;
        }
        self.next_sample_s += 1.0 / c.rate_hz;
        let (u, v): (f64, f64) = (rng.random(), rng.random());
        let normal = (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos();
        let drift = c.drift_ppm_per_min * self.t_s / 60.0;
        Some(c.background_ppm + drift + self.lagged_ppm + c.noise_ppm * normal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn clean_air_reads_the_background_at_the_sensors_rate() {
        let mut s = ConcentrationSensor::new(ConcentrationConfig::default());
        let mut rng = Pcg64::seed_from_u64(1);
        let samples: Vec<f64> =
            (0..5000).filter_map(|_| s.step(0.02, Air::Whiffs { rate_hz: 0.0 }, &mut rng)).collect();
        assert_eq!(samples.len(), 1000, "10 Hz for 100 s");
        let mean = samples.iter().sum::<f64>() / 1000.0;
        assert!((mean - 2.0).abs() < 0.01, "{mean}");
    }

    #[test]
    fn whiffs_come_at_the_plumes_rate() {
        let cfg = ConcentrationConfig { noise_ppm: 0.0, response_s: 0.0, ..ConcentrationConfig::default() };
        let mut s = ConcentrationSensor::new(cfg);
        let mut rng = Pcg64::seed_from_u64(2);
        // 0.5 whiffs a second for 2,000 s: about 1,000 rises above 2 ppm.
        let samples: Vec<f64> =
            (0..100_000).filter_map(|_| s.step(0.02, Air::Whiffs { rate_hz: 0.5 }, &mut rng)).collect();
        let rises = samples.windows(2).filter(|w| w[0] <= 2.0 + 1e-9 && w[1] > 2.0 + 1e-9).count();
        assert!((800..1050).contains(&rises), "{rises}");
    }
}
