//! The concentration front end: a gas sensor that reports a concentration
//! (ppm, or a raw voltage in its own units) at its own rate becomes one hit
//! count per sampling interval, the reading the belief's likelihood is
//! written for.
//!
//! **The law.** A hit is a *whiff*: the concentration rising above the
//! background by more than a threshold. Counting rising crossings (not time
//! above the threshold, not the mean) is what makes the count a count of
//! encounters with the plume's filaments, the Poisson events of the paper's
//! Eq. 1: a puff that lingers is one hit, two puffs are two.
//!
//! - The **background** `b` and the **noise** `sigma` come from the samples
//!   of the last `background_s` seconds, from their lower part only, so the
//!   plume's puffs (which only ever add gas) do not lift them while they
//!   occupy under 70% of the window: `sigma = (q30 - q10) / 0.7572` and
//!   `b = q30 + 0.5244 sigma` (the median of Gaussian noise whose 10th and
//!   30th percentiles are `q10` and `q30`). A slow drift moves both.
//!   Inside a dense plume the window's lower part is gas too, so neither
//!   may follow it fast: the background may rise at most
//!   `max_drift_ppm_per_min` (it falls at once), and the noise is the
//!   least of the window's estimates over the last `noise_memory_s` (a
//!   sensor's noise changes over minutes, a plume's spread in seconds).
//! - The **level** is `b + threshold`, with `threshold = threshold_ppm` if
//!   set, else `threshold_sd * sigma`, and never below `min_threshold_ppm`.
//! - A **hit** is counted when the stream, smoothed over
//!   [`SMOOTH_SAMPLES`] samples, rises `threshold` above the higher of the
//!   background and its lowest point since the last whiff; the next whiff
//!   can count once it has fallen `rearm * threshold` below this one's
//!   peak (the lowest point creeps up at `max_drift_ppm_per_min`, so a
//!   drift is not a whiff). On clean air that is a crossing of `b + threshold`; in a dense
//!   plume, where whiffs overlap and the stream never returns to the
//!   background, each new whiff on the last one's tail still counts, and
//!   noise on a flank does not. No hit is counted before
//!   [`WARMUP_SAMPLES`] samples over a quarter of `background_s` have set
//!   the background (the climb to survey altitude takes longer).
//! - **Overlapping whiffs.** Where whiffs come faster than the sensor can
//!   fall between them, crossings undercount. So the interval's gas is
//!   weighed too: its excess over the background (ppm·s, over the samples
//!   more than half a threshold above it) divided by the mean excess of
//!   the last [`AREA_MEMORY`] *isolated* whiffs (a run above half a
//!   threshold holding one crossing, with clean air [`ISOLATION_MS`]
//!   before and after it; two whiffs that overlap closely read as one
//!   large one, so in a dense plume the size reads large and the count
//!   low, but in proportion); the count is the larger of the two, once
//!   [`AREA_MIN_WHIFFS`] isolated whiffs were seen, in an interval that
//!   held gas for more than 80% of its time (`count_by_area`; apart, a
//!   whiff's own size would count a large one as several).
//!   A linear sensor's excess is the sum of its whiffs', so this counts
//!   whiffs however they overlap. A calibrated `whiff_ppm_s` counts every
//!   interval by its gas instead (bursty plumes rarely offer the isolated
//!   whiffs that size one; docs/flying.md).
//! - Samples fall into intervals `floor(t / sample_s)` of the sensor's own
//!   clock (its MAVLink `time_boot_ms`, or the arrival time of a serial
//!   line); an interval's count is sent when the first sample of a later
//!   interval arrives, stamped with the interval's end.
//!
//! **Refused samples** (counted per interval, logged with it): not finite,
//! outside `range_ppm`, stale (a stamp that does not advance), and stuck
//! (the same value `stuck_samples` times in a row: a frozen sensor). An
//! interval without one good sample is sent as NaN ([`Window::reading`]),
//! so the mission refuses it on record and treats the sensor as silent.

use crate::config::ConfigError;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Samples averaged into the stream the whiffs are found in (noise / 1.7).
pub const SMOOTH_SAMPLES: usize = 3;
/// Samples that set the background before any hit is counted.
pub const WARMUP_SAMPLES: usize = 30;
/// The most samples the background window holds (a fast sensor's window
/// is cut to its latest samples).
pub const MAX_WINDOW_SAMPLES: usize = 4096;
/// Isolated whiffs whose mean excess sizes a whiff.
pub const AREA_MEMORY: usize = 64;
/// Clean air before and after a whiff that sizes one, ms.
pub const ISOLATION_MS: f64 = 1000.0;
/// Isolated whiffs needed before the excess is counted in whiffs.
pub const AREA_MIN_WHIFFS: usize = 8;
/// A stamp this many intervals before the last one is a restarted sensor
/// (its intervals start anew), not a stale sample.
pub const RESTART_INTERVALS: f64 = 5.0;

/// `[sensor.concentration]`: how a concentration stream becomes hits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConcentrationSection {
    /// The threshold above the background, in the sensor's units (ppm);
    /// unset: `threshold_sd` noise deviations.
    pub threshold_ppm: Option<f64>,
    /// The threshold in noise deviations of the background, when
    /// `threshold_ppm` is unset.
    pub threshold_sd: f64,
    /// The least threshold, ppm (a noise-free stream has `sigma = 0`).
    pub min_threshold_ppm: f64,
    /// After a whiff, the stream must fall this share of the threshold
    /// below the whiff's peak before the next rise counts (0 to 1).
    pub rearm: f64,
    /// The background's window, seconds of the sensor's clock.
    pub background_s: f64,
    /// The sensor's range `[low, high]`, ppm: a sample outside is refused.
    pub range_ppm: [f64; 2],
    /// The same value this many times in a row is a stuck sensor (0: never).
    pub stuck_samples: usize,
    /// The fastest the background may rise, ppm a minute (a sensor's drift;
    /// a plume lifts the window's quantiles much faster).
    pub max_drift_ppm_per_min: f64,
    /// The noise is the least estimate of this many seconds, once a second.
    pub noise_memory_s: f64,
    /// Where whiffs overlap, count the interval's gas in whiffs too: its
    /// excess over the background divided by an isolated whiff's mean
    /// excess, when that is more than the crossings.
    pub count_by_area: bool,
    /// One whiff's excess over the background, ppm·s, when it is known (a
    /// calibration: the simulated sensor's is `whiff_ppm * whiff_s`, 1.5):
    /// every interval then counts its excess in whiffs of this size, a
    /// count linear in the whiffs however they overlap. Unset: the size is
    /// learnt from isolated whiffs and weighs only dense intervals.
    pub whiff_ppm_s: Option<f64>,
}

impl Default for ConcentrationSection {
    fn default() -> Self {
        ConcentrationSection {
            threshold_ppm: None,
            threshold_sd: 4.0,
            min_threshold_ppm: 0.01,
            rearm: 0.5,
            background_s: 60.0,
            range_ppm: [-1000.0, 1.0e6],
            stuck_samples: 100,
            max_drift_ppm_per_min: 3.0,
            noise_memory_s: 600.0,
            count_by_area: true,
            whiff_ppm_s: None,
        }
    }
}

impl ConcentrationSection {
    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid = |key: &str, value: String, reason: &str| ConfigError::Invalid {
            key: key.to_string(),
            value,
            reason: reason.to_string(),
        };
        let bad = |k: &str, v: f64, why: &str| Err(invalid(k, v.to_string(), why));
        if let Some(t) = self.threshold_ppm
            && !(t.is_finite() && t > 0.0)
        {
            return bad("sensor.concentration.threshold_ppm", t, "must be above 0");
        }
        if !(self.threshold_sd.is_finite() && self.threshold_sd > 0.0) {
            return bad("sensor.concentration.threshold_sd", self.threshold_sd, "must be above 0");
        }
        if !(self.min_threshold_ppm.is_finite() && self.min_threshold_ppm > 0.0) {
            return bad("sensor.concentration.min_threshold_ppm", self.min_threshold_ppm, "must be above 0");
        }
        if !(0.0..1.0).contains(&self.rearm) {
            return bad("sensor.concentration.rearm", self.rearm, "must be in [0, 1)");
        }
        if !(self.background_s.is_finite() && self.background_s > 0.0) {
            return bad("sensor.concentration.background_s", self.background_s, "must be above 0 s");
        }
        if !(self.max_drift_ppm_per_min.is_finite() && self.max_drift_ppm_per_min > 0.0) {
            return bad(
                "sensor.concentration.max_drift_ppm_per_min",
                self.max_drift_ppm_per_min,
                "must be above 0",
            );
        }
        if !(self.noise_memory_s.is_finite() && self.noise_memory_s > 0.0) {
            return bad("sensor.concentration.noise_memory_s", self.noise_memory_s, "must be above 0 s");
        }
        if let Some(a) = self.whiff_ppm_s
            && !(a.is_finite() && a > 0.0)
        {
            return bad("sensor.concentration.whiff_ppm_s", a, "must be above 0 ppm s");
        }
        let [lo, hi] = self.range_ppm;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(invalid(
                "sensor.concentration.range_ppm",
                format!("[{lo}, {hi}]"),
                "must be [low, high], low < high",
            ));
        }
        Ok(())
    }
}

/// Why a concentration sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleFault {
    /// NaN or infinite (or a line that is not a number).
    NotFinite,
    /// Outside `range_ppm`.
    OutOfRange,
    /// Its stamp does not advance past the previous sample's.
    Stale,
    /// The same value `stuck_samples` times in a row.
    Stuck,
}

/// Refused samples of one interval, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleRefusals {
    /// Not finite.
    pub not_finite: u32,
    /// Outside the range.
    pub out_of_range: u32,
    /// Stale stamps.
    pub stale: u32,
    /// Stuck values.
    pub stuck: u32,
}

impl SampleRefusals {
    fn bump(&mut self, f: SampleFault) {
        *match f {
            SampleFault::NotFinite => &mut self.not_finite,
            SampleFault::OutOfRange => &mut self.out_of_range,
            SampleFault::Stale => &mut self.stale,
            SampleFault::Stuck => &mut self.stuck,
        } += 1;
    }

    /// All reasons together.
    pub fn total(&self) -> u32 {
        self.not_finite + self.out_of_range + self.stale + self.stuck
    }
}

/// One sampling interval of a concentration stream: its raw samples and
/// the hits counted in it, for the mission and the flight log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// The interval's end on the sensor's clock, ms.
    pub end_ms: u32,
    /// The interval's hits: its crossings, or its excess in whiffs when
    /// that is more (`None`: no good sample in it).
    pub hits: Option<u32>,
    /// Rising crossings of the level in the interval.
    #[serde(default)]
    pub rises: u32,
    /// The interval's excess over the background, ppm·s.
    #[serde(default)]
    pub excess_ppm_s: f64,
    /// The whiff size the interval was weighed with, ppm·s: the configured
    /// `whiff_ppm_s`, or an isolated whiff's mean excess when it closed.
    #[serde(default)]
    pub whiff_ppm_s: Option<f64>,
    /// Seconds of the interval more than half a threshold above the background.
    #[serde(default)]
    pub gas_s: f64,
    /// Every sample's stamp on the sensor's clock, ms (refused ones too).
    pub t_ms: Vec<u32>,
    /// Every sample as sent (refused ones too; `null` in the log for one
    /// that was not a finite number).
    #[serde(with = "finite_or_null")]
    pub ppm: Vec<f64>,
    /// The background at the interval's end, ppm (`None` during warm-up).
    pub background_ppm: Option<f64>,
    /// The threshold above the background at the interval's end, ppm.
    pub threshold_ppm: Option<f64>,
    /// Refused samples.
    pub refused: SampleRefusals,
}

/// Turns one stream's samples into one [`Window`] per sampling interval.
#[derive(Debug, Clone)]
pub struct HitCounter {
    cfg: ConcentrationSection,
    interval_ms: f64,
    /// Good samples of the background window: (stamp ms, value).
    recent: VecDeque<(f64, f64)>,
    /// The same values, sorted, for the quantiles.
    sorted: Vec<f64>,
    /// The last samples, for the smoothed stream.
    latest: VecDeque<f64>,
    /// The peak of the whiff being counted (`None`: armed for the next).
    peak: Option<f64>,
    /// The lowest smoothed value since the stream re-armed.
    trough: f64,
    last_t_ms: Option<f64>,
    last_value: Option<f64>,
    repeats: usize,
    open: Option<(i64, Window)>,
    /// The level as tracked: (stamp ms, background ppm, noise ppm).
    tracked: Option<(f64, f64, f64)>,
    /// The window's noise estimates, once a second: (stamp ms, ppm).
    noise: VecDeque<(f64, f64)>,
    /// The run above half a threshold now: its excess (ppm·s), crossings,
    /// and whether clean air came before it.
    episode: Option<(f64, u32, bool)>,
    /// Since when the stream is within half a threshold of the background.
    quiet_since_ms: Option<f64>,
    /// An isolated whiff's excess, until the air stayed clean after it.
    pending_area: Option<f64>,
    /// The excess of the last isolated whiffs, ppm·s.
    areas: VecDeque<f64>,
    /// Whiffs' worth of excess not yet counted.
    carry: f64,
}

impl HitCounter {
    /// A counter for intervals of `sample_s` seconds.
    pub fn new(cfg: ConcentrationSection, sample_s: f64) -> Self {
        HitCounter {
            cfg,
            interval_ms: sample_s * 1000.0,
            recent: VecDeque::new(),
            sorted: Vec::new(),
            latest: VecDeque::new(),
            peak: None,
            trough: f64::INFINITY,
            last_t_ms: None,
            last_value: None,
            repeats: 0,
            open: None,
            tracked: None,
            noise: VecDeque::new(),
            episode: None,
            quiet_since_ms: None,
            pending_area: None,
            areas: VecDeque::new(),
            carry: 0.0,
        }
    }

    /// The background and the threshold above it now, ppm (`None` during
    /// warm-up).
    pub fn level(&self) -> Option<(f64, f64)> {
        let (_, background, sigma) = self.tracked?;
        let threshold =
            self.cfg.threshold_ppm.unwrap_or(self.cfg.threshold_sd * sigma).max(self.cfg.min_threshold_ppm);
        Some((background, threshold))
    }

    /// The window's own background and noise (its lower quantiles), ppm.
    fn window_level(&self) -> Option<(f64, f64)> {
        let span_ms = match (self.recent.front(), self.recent.back()) {
            (Some(a), Some(b)) => b.0 - a.0,
            _ => 0.0,
        };
        if self.sorted.len() < WARMUP_SAMPLES || span_ms < 250.0 * self.cfg.background_s {
            return None;
        }
        let q = |p: f64| {
            let x = p * (self.sorted.len() - 1) as f64;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            self.sorted[lo] + (self.sorted[hi] - self.sorted[lo]) * (x - lo as f64)
        };
        let (q10, q30) = (q(0.1), q(0.3));
        let sigma = (q30 - q10) / 0.7572;
        Some((q30 + 0.5244 * sigma, sigma))
    }

    /// Follows the window's level at `t_ms`: the background rising no
    /// faster than a drift, the noise the least of its memory.
    fn track(&mut self, t_ms: f64) {
        let Some((b, sigma)) = self.window_level() else { return };
        if self.noise.back().is_none_or(|&(t, _)| t_ms - t >= 1000.0) {
            self.noise.push_back((t_ms, sigma));
        }
        let horizon = t_ms - self.cfg.noise_memory_s * 1000.0;
        while self.noise.front().is_some_and(|&(t, _)| t < horizon) {
            self.noise.pop_front();
        }
        let noise = self.noise.iter().map(|n| n.1).fold(sigma, f64::min);
        let background = match self.tracked {
            Some((t0, b0, _)) => b.min(b0 + self.cfg.max_drift_ppm_per_min * (t_ms - t0).max(0.0) / 60_000.0),
            None => b,
        };
        self.tracked = Some((t_ms, background, noise));
    }

    /// One sample `value` stamped `t_ms` on the sensor's clock; the
    /// interval it closed, if it is the first of a later one.
    pub fn push(&mut self, t_ms: f64, value: f64) -> Option<Window> {
        let restarted = self.last_t_ms.is_some_and(|l| t_ms < l - RESTART_INTERVALS * self.interval_ms);
        if restarted {
            self.last_t_ms = None;
        }
        let index = (t_ms / self.interval_ms).floor() as i64;
        let later = self.open.as_ref().is_some_and(|(k, _)| *k != index && (restarted || index > *k));
        let closed = if later { self.close() } else { None };
        let fault = self.check(t_ms, value);
        let dt_s = self.last_t_ms.map_or(0.0, |l| ((t_ms - l) / 1000.0).clamp(0.0, 1.0));
        let (counted, excess) = if fault.is_none() { self.count(t_ms, dt_s, value) } else { (false, 0.0) };
        if fault.is_none() {
            self.remember(t_ms, value);
            self.track(t_ms);
            self.last_t_ms = Some(t_ms);
        }
        let end_ms = ((index + 1) as f64 * self.interval_ms).clamp(0.0, f64::from(u32::MAX)) as u32;
        let (_, w) = self.open.get_or_insert_with(|| (index, Window::empty(end_ms)));
        w.t_ms.push(t_ms.clamp(0.0, f64::from(u32::MAX)) as u32);
        w.ppm.push(value);
        match fault {
            Some(f) => w.refused.bump(f),
            None => {
                w.hits = Some(w.hits.unwrap_or(0) + u32::from(counted));
                w.rises += u32::from(counted);
                w.excess_ppm_s += excess;
                w.gas_s += if excess > 0.0 { dt_s } else { 0.0 };
            }
        }
        closed
    }

    fn check(&mut self, t_ms: f64, value: f64) -> Option<SampleFault> {
        if !value.is_finite() || !t_ms.is_finite() {
            return Some(SampleFault::NotFinite);
        }
        let [lo, hi] = self.cfg.range_ppm;
        if !(lo..=hi).contains(&value) {
            return Some(SampleFault::OutOfRange);
        }
        if self.last_t_ms.is_some_and(|l| t_ms <= l) {
            return Some(SampleFault::Stale);
        }
        if self.last_value == Some(value) {
            self.repeats += 1;
        } else {
            (self.last_value, self.repeats) = (Some(value), 1);
        }
        (self.cfg.stuck_samples > 0 && self.repeats >= self.cfg.stuck_samples).then_some(SampleFault::Stuck)
    }

    /// Whether a good sample is a new hit (the level as it stands before
    /// it), and its excess over the background in a whiff, ppm·s; `dt_s`
    /// since the last good sample.
    fn count(&mut self, t_ms: f64, dt_s: f64, value: f64) -> (bool, f64) {
        self.latest.push_back(value);
        if self.latest.len() > SMOOTH_SAMPLES {
            self.latest.pop_front();
        }
        let smooth = self.latest.iter().sum::<f64>() / self.latest.len() as f64;
        let Some((background, threshold)) = self.level() else { return (false, 0.0) };
        let hit = match self.peak {
            Some(peak) => {
                if smooth < peak - self.cfg.rearm * threshold {
                    (self.peak, self.trough) = (None, smooth);
                } else {
                    self.peak = Some(peak.max(smooth));
                }
                false
            }
            None => {
                // The trough creeps up at a drift's pace: a slow rise is
                // drift, a whiff is fast.
                self.trough = (self.trough + self.cfg.max_drift_ppm_per_min * dt_s / 60.0).min(smooth);
                let hit = smooth > self.trough.max(background) + threshold;
                if hit {
                    self.peak = Some(smooth);
                }
                hit
            }
        };
        let above = smooth - background;
        if above > 0.5 * threshold {
            // A whiff's excess sizes one only if the air was clean a second
            // before it and stays clean a second after.
            let clean_before = self.quiet_since_ms.is_some_and(|q| t_ms - q >= ISOLATION_MS);
            let e = self.episode.get_or_insert((0.0, 0, clean_before));
            e.0 += above * dt_s;
            e.1 += u32::from(hit);
            (self.quiet_since_ms, self.pending_area) = (None, None);
            return (hit, above * dt_s);
        }
        let quiet_since = *self.quiet_since_ms.get_or_insert(t_ms);
        if let Some((area, 1, true)) = self.episode.take() {
            self.pending_area = Some(area);
        }
        if t_ms - quiet_since >= ISOLATION_MS
            && let Some(area) = self.pending_area.take()
        {
            self.areas.push_back(area);
            if self.areas.len() > AREA_MEMORY {
                self.areas.pop_front();
            }
        }
        (hit, 0.0)
    }

    /// An isolated whiff's mean excess, ppm·s, once enough were seen.
    pub fn whiff_ppm_s(&self) -> Option<f64> {
        let mean = self.areas.iter().sum::<f64>() / self.areas.len().max(1) as f64;
        (self.areas.len() >= AREA_MIN_WHIFFS && mean > 0.0).then_some(mean)
    }

    fn remember(&mut self, t_ms: f64, value: f64) {
        self.recent.push_back((t_ms, value));
        let at = self.sorted.partition_point(|&v| v < value);
        self.sorted.insert(at, value);
        let horizon = t_ms - self.cfg.background_s * 1000.0;
        while let Some(&(t, v)) = self.recent.front() {
            if t >= horizon && self.recent.len() <= MAX_WINDOW_SAMPLES {
                break;
            }
            self.recent.pop_front();
            if let Ok(i) = self.sorted.binary_search_by(|x| x.total_cmp(&v)) {
                self.sorted.remove(i);
            }
        }
    }

    /// Closes the open interval: its count (NaN without a good sample) and
    /// the level it ended on.
    fn close(&mut self) -> Option<Window> {
        let (_, mut w) = self.open.take()?;
        let level = self.level();
        (w.background_ppm, w.threshold_ppm) = (level.map(|l| l.0), level.map(|l| l.1));
        // A configured size counts every interval by its gas; a learnt one
        // only where the gas hardly left: there whiffs overlap, and apart
        // each whiff's own size would count (a large one as several).
        let (size, every) = match self.cfg.whiff_ppm_s {
            Some(a) => (Some(a), true),
            None => (self.whiff_ppm_s(), false),
        };
        w.whiff_ppm_s = size;
        let dense = every || w.gas_s > 0.8 * self.interval_ms / 1000.0;
        if let (true, true, Some(area), Some(h)) = (self.cfg.count_by_area, dense, size, w.hits) {
            // Whole whiffs; the fraction left carries into the next interval
            // (a whiff split between two is counted once).
            let whiffs = w.excess_ppm_s / area + self.carry;
            let by_area = whiffs.floor();
            if every || by_area > f64::from(h) {
                w.hits = Some(by_area as u32);
                self.carry = whiffs - by_area;
            } else {
                self.carry = 0.0;
            }
        }
        Some(w)
    }
}

impl Window {
    fn empty(end_ms: u32) -> Self {
        Window {
            end_ms,
            hits: None,
            rises: 0,
            excess_ppm_s: 0.0,
            whiff_ppm_s: None,
            gas_s: 0.0,
            t_ms: Vec::new(),
            ppm: Vec::new(),
            background_ppm: None,
            threshold_ppm: None,
            refused: SampleRefusals::default(),
        }
    }

    /// The interval's count as a reading: NaN without a good sample, for
    /// the mission to refuse on record.
    pub fn reading(&self) -> f64 {
        self.hits.map_or(f64::NAN, f64::from)
    }
}

/// JSON has no NaN: a sample that was not a finite number is `null`.
mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v: Vec<Option<f64>> = Vec::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}

#[cfg(test)]
#[path = "concentration_tests.rs"]
mod tests;
