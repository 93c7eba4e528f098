//! `survey.wind_from_deg = "auto"`: the downwind axis and the belief's wind
//! speed from the autopilot's own wind estimate.
//!
//! After the climb the vehicle hovers at the start cell for
//! `survey.wind_sample_s` and averages the autopilot's estimate (ArduPilot
//! WIND, PX4 WIND_COV) as vectors. The mean vector gives the direction and
//! speed; the spread of the directions, `sqrt(-2 ln R)` with `R` the length
//! of the mean unit vector (the circular standard deviation), says whether
//! a downwind axis exists. Too weak (below `survey.wind_min_m_s`) or too
//! variable (spread above `survey.wind_max_spread_deg`): the survey does not
//! start, an event says why, and the vehicle holds.
//!
//! The model's lengths are in cells and its time in sampling intervals, so a
//! wind of `v` m/s is `V = v * sensor.sample_s / survey.cell_m` in the
//! model's units. The field belief's wind factors are rescaled so that its V
//! hypotheses centre on the measured V (`model.wind_speed` times each
//! factor becomes the measured V times it); the paper's belief keeps
//! `model.wind_speed` (only the grid turns).

use super::config::FileConfig;
use crate::config::{BeliefConfig, BeliefKind};
use crate::model::HitKernel;
use crate::model::kernel::KernelError;
use serde::{Deserialize, Serialize};

/// What the wind sample measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindEstimate {
    /// Mean direction the wind blows from, degrees clockwise from north.
    pub from_deg: f64,
    /// Mean speed (length of the mean wind vector), m/s.
    pub speed_m_s: f64,
    /// Circular standard deviation of the direction, degrees.
    pub spread_deg: f64,
    /// Estimates averaged.
    pub samples: usize,
}

/// Averages wind estimates as vectors.
#[derive(Debug, Clone, Copy, Default)]
pub struct WindSampler {
    sum_m_s: [f64; 2],
    sum_unit: [f64; 2],
    n: usize,
}

impl WindSampler {
    /// Adds one estimate: where the wind blows from (degrees) and its speed.
    pub fn add(&mut self, from_deg: f64, speed_m_s: f64) {
        if !(from_deg.is_finite() && speed_m_s.is_finite()) {
            return;
        }
        let (s, c) = from_deg.to_radians().sin_cos();
        self.sum_m_s[0] += speed_m_s * c;
        self.sum_m_s[1] += speed_m_s * s;
        if speed_m_s > 0.0 {
            self.sum_unit[0] += c;
            self.sum_unit[1] += s;
        }
        self.n += 1;
    }

    /// The estimate so far; `None` before the first sample.
    pub fn estimate(&self) -> Option<WindEstimate> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let (x, y) = (self.sum_m_s[0] / n, self.sum_m_s[1] / n);
        let r = (self.sum_unit[0] / n).hypot(self.sum_unit[1] / n).clamp(1e-12, 1.0);
        Some(WindEstimate {
            from_deg: y.atan2(x).to_degrees().rem_euclid(360.0),
            speed_m_s: x.hypot(y),
            spread_deg: (-2.0 * r.ln()).sqrt().to_degrees(),
            samples: self.n,
        })
    }
}

impl WindEstimate {
    /// Why this wind defines no downwind axis under the survey's limits;
    /// `None` when it does.
    pub fn refusal(&self, min_m_s: f64, max_spread_deg: f64) -> Option<String> {
        if self.speed_m_s < min_m_s {
            Some(format!(
                "wind too weak to define a downwind axis ({:.2} m/s, below {min_m_s} m/s)",
                self.speed_m_s
            ))
        } else if self.spread_deg > max_spread_deg {
            Some(format!(
                "wind too variable to define a downwind axis (direction spread {:.0} deg, above {max_spread_deg} deg)",
                self.spread_deg
            ))
        } else {
            None
        }
    }

    /// The wind speed in the model's units, cells per sampling interval.
    pub fn model_speed(&self, cell_m: f64, sample_s: f64) -> f64 {
        self.speed_m_s * sample_s / cell_m
    }
}

/// The belief of `cfg` with its wind prior centred on `wind` (see the module
/// documentation); unchanged without a measurement or for the paper's belief.
pub fn belief_for(cfg: &FileConfig, wind: Option<&WindEstimate>) -> BeliefConfig {
    let mut b = cfg.belief.clone();
    if let Some(w) = wind
        && b.kind == BeliefKind::Field
        && cfg.model.wind_speed > 0.0
    {
        let scale = w.model_speed(cfg.survey.cell_m, cfg.sensor.sample_s) / cfg.model.wind_speed;
        for f in &mut b.wind_factors {
            *f *= scale;
        }
    }
    b
}

/// The kernel the survey flies with, given the wind measured (if any).
pub fn kernel_for(cfg: &FileConfig, wind: Option<&WindEstimate>) -> Result<HitKernel, KernelError> {
    HitKernel::for_belief(&cfg.model, &belief_for(cfg, wind), cfg.survey.cell_m)
}

impl super::Mission<'_> {
    /// Hovers at the start cell for `survey.wind_sample_s`, averaging the
    /// autopilot's wind; returns `map` turned downwind of it, with the
    /// survey's belief rebuilt for it, or stops (the vehicle then holds)
    /// when the wind defines no axis.
    pub(super) async fn measure_wind(
        &mut self,
        map: super::GridMap,
        survey: &mut super::Survey,
    ) -> Result<super::GridMap, super::Stop> {
        use super::Stop;
        let s = &self.cfg.survey;
        self.event(&format!("measuring the wind for {} s at the start cell", s.wind_sample_s));
        let mut sampler = WindSampler::default();
        let mut last = None;
        self.wait(s.wind_sample_s, |t| {
            if let Some((from_deg, speed_m_s, at)) = t.wind
                && last != Some(at)
            {
                last = Some(at);
                sampler.add(from_deg, speed_m_s);
            }
            false
        })
        .await?;
        let Some(est) = sampler.estimate() else {
            let why = format!("no wind estimate from the autopilot in {} s", s.wind_sample_s);
            self.event(&format!("{why}: survey not started, holding"));
            return Err(Stop::Failed(why));
        };
        if let Some(why) = est.refusal(s.wind_min_m_s, s.wind_max_spread_deg) {
            self.event(&format!("{why}: survey not started, holding"));
            return Err(Stop::Failed(why));
        }
        let map = super::GridMap { wind_from_deg: est.from_deg, ..map };
        self.map = Some(map);
        let rec = crate::mission::flightlog::LogRecord::Wind { t_s: self.t_s(), estimate: est, map };
        if let Some(log) = &mut self.log {
            log.append(&rec).map_err(|e| Stop::Failed(e.to_string()))?;
        }
        let kernel = kernel_for(self.cfg, Some(&est)).map_err(|e| Stop::Failed(e.to_string()))?;
        if !survey.rebase(kernel) {
            return Err(Stop::Failed("the wind was measured after the first observation".into()));
        }
        self.event(&format!(
            "wind from {:.0} deg at {:.1} m/s (spread {:.0} deg, {} estimates): grid turned downwind, V = {:.2}",
            est.from_deg,
            est.speed_m_s,
            est.spread_deg,
            est.samples,
            est.model_speed(s.cell_m, self.cfg.sensor.sample_s)
        ));
        Ok(map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_wind_averages_to_its_direction_and_speed() {
        let mut s = WindSampler::default();
        for k in 0..20 {
            // 350..10 degrees: the mean must not fall at 180.
            s.add(350.0 + f64::from(k), 4.0);
        }
        let e = s.estimate().unwrap();
        assert!((e.from_deg - 359.5).abs() < 0.01, "{e:?}");
        // The mean vector of directions 19 degrees apart is a little shorter.
        assert!((e.speed_m_s - 4.0).abs() < 0.05 && e.spread_deg < 7.0, "{e:?}");
        assert!(e.refusal(1.0, 30.0).is_none());
        assert!((e.model_speed(10.0, 1.0) - e.speed_m_s / 10.0).abs() < 1e-12);
    }

    #[test]
    fn weak_or_variable_wind_is_refused() {
        let mut calm = WindSampler::default();
        calm.add(90.0, 0.3);
        assert!(calm.estimate().unwrap().refusal(1.0, 30.0).unwrap().contains("too weak"));
        let mut gusty = WindSampler::default();
        for k in 0..8 {
            gusty.add(f64::from(k) * 45.0, 3.0);
        }
        let e = gusty.estimate().unwrap();
        assert!(e.refusal(0.0, 30.0).unwrap().contains("too variable"), "{e:?}");
    }

    #[test]
    fn the_field_beliefs_wind_prior_centres_on_the_measurement() {
        let cfg = FileConfig::default();
        let w = WindEstimate { from_deg: 200.0, speed_m_s: 30.0, spread_deg: 5.0, samples: 10 };
        // 30 m/s over 10 m cells and 1 s samples is V = 3, 1.5 x the model's 2.
        let b = belief_for(&cfg, Some(&w));
        assert_eq!(b.wind_factors.len(), cfg.belief.wind_factors.len());
        for (a, base) in b.wind_factors.iter().zip(&cfg.belief.wind_factors) {
            assert!((a - 1.5 * base).abs() < 1e-12);
        }
        let paper = FileConfig { belief: BeliefConfig::paper(), ..FileConfig::default() };
        assert_eq!(belief_for(&paper, Some(&w)), paper.belief);
    }
}
