//! When a sensor reading was taken, and what the drone was doing then.
//!
//! A MAVLink reading carries the end of its sampling interval on the
//! sensor's own clock. [`SensorClock`] learns how that clock maps onto ours
//! (an offset and a drift) from the lower envelope of arrival minus stamp:
//! the smallest delay in each bin of a few intervals, with a Theil–Sen line
//! through the bins, so neither one fast delivery nor a run of slow ones
//! sets the clock. [`Track`] keeps what the drone did lately on our clock
//! (moving, or hovering at a cell), and [`Track::place`] says from a
//! reading's interval whether it is this hover's observation, was taken
//! while moving, came after an earlier cell's observation, or is older than
//! anything the survey can still use.
//!
//! Times here are vehicle seconds (simulated seconds in a sped-up
//! simulation) since the mission started.

use std::collections::VecDeque;

/// Sampling intervals in one bin of the clock's envelope.
pub const BIN_INTERVALS: f64 = 5.0;
/// Bins the clock keeps (at 1 s intervals, the last two minutes).
pub const BINS: usize = 24;
/// The most drift a sensor's clock is believed to have against ours.
pub const MAX_DRIFT: f64 = 0.05;
/// Sampling intervals without a reading on the learnt clock after which
/// readings that agree with each other on another offset mean the sensor's
/// clock restarted (a rebooted sensor).
pub const RELEARN_INTERVALS: f64 = 3.0;
/// A restarted clock starts near zero: the first reading of such a run is
/// stamped within this many sampling intervals of the sensor's boot (a
/// replay of old readings, stamped far from zero, never resets the clock).
pub const RESTART_STAMP_INTERVALS: f64 = 8.0;

#[derive(Debug, Clone, Copy)]
struct Bin {
    index: i64,
    sensor_s: f64,
    min_offset_s: f64,
}

/// A sensor's clock against ours (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct SensorClock {
    bins: VecDeque<Bin>,
    /// Our time of the last reading on the learnt clock.
    consistent_at_s: f64,
    /// The offset of the last reading off the learnt clock, and the stamp
    /// of the first of the run of readings that agree with it.
    candidate: Option<(f64, f64)>,
}

/// How one reading's stamp sits on the learnt clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamp {
    /// Our time minus the sensor's, to map this reading's interval.
    pub offset_s: f64,
    /// How much later than the envelope it arrived, seconds (0 or more).
    pub delay_s: f64,
    /// The clock was learnt anew from this reading (a restarted sensor).
    pub relearnt: bool,
}

impl SensorClock {
    /// The offset (our time − the sensor's) the envelope gives at sensor
    /// time `sensor_s`; `None` before any reading.
    pub fn offset_at(&self, sensor_s: f64) -> Option<f64> {
        let n = self.bins.len();
        if n == 0 {
            return None;
        }
        if n < 3 {
            // Too few bins for a line: the envelope's lowest point.
            return self.bins.iter().map(|b| b.min_offset_s).min_by(f64::total_cmp);
        }
        let mut slopes = Vec::with_capacity(n * (n - 1) / 2);
        for (k, a) in self.bins.iter().enumerate() {
            for b in self.bins.iter().skip(k + 1) {
                let dt = b.sensor_s - a.sensor_s;
                if dt > 0.0 {
                    slopes.push((b.min_offset_s - a.min_offset_s) / dt);
                }
            }
        }
        let slope = if slopes.is_empty() { 0.0 } else { median(&mut slopes).clamp(-MAX_DRIFT, MAX_DRIFT) };
        let mut icepts: Vec<f64> = self.bins.iter().map(|b| b.min_offset_s - slope * b.sensor_s).collect();
        Some(median(&mut icepts) + slope * sensor_s)
    }

    /// Takes a reading stamped `sensor_s` (the sensor's clock) that arrived
    /// at `local_s` (ours): how it maps, or `Err(by_s)` when it is stamped
    /// ahead of the learnt clock by more than `tolerance_s`. A reading on
    /// the clock (within `tolerance_s`) teaches it; `interval_s` is the
    /// sensor's sampling interval.
    pub fn stamp(
        &mut self,
        local_s: f64,
        sensor_s: f64,
        tolerance_s: f64,
        interval_s: f64,
    ) -> Result<Stamp, f64> {
        let offset = local_s - sensor_s;
        let Some(predicted) = self.offset_at(sensor_s) else {
            self.learn(local_s, sensor_s, interval_s);
            return Ok(Stamp { offset_s: offset, delay_s: 0.0, relearnt: false });
        };
        let residual = offset - predicted;
        if residual.abs() <= tolerance_s {
            self.learn(local_s, sensor_s, interval_s);
            self.candidate = None;
            return Ok(Stamp { offset_s: predicted, delay_s: residual.max(0.0), relearnt: false });
        }
        let run_from = match self.candidate {
            Some((c, first)) if (offset - c).abs() <= tolerance_s => Some(first),
            _ => None,
        };
        self.candidate = Some((offset, run_from.unwrap_or(sensor_s)));
        let restarted = run_from.is_some_and(|first| first <= RESTART_STAMP_INTERVALS * interval_s);
        if restarted && local_s - self.consistent_at_s > RELEARN_INTERVALS * interval_s {
            self.bins.clear();
            self.candidate = None;
            self.learn(local_s, sensor_s, interval_s);
            return Ok(Stamp { offset_s: offset, delay_s: 0.0, relearnt: true });
        }
        if residual > 0.0 {
            Ok(Stamp { offset_s: predicted, delay_s: residual, relearnt: false })
        } else {
            Err(-residual)
        }
    }

    fn learn(&mut self, local_s: f64, sensor_s: f64, interval_s: f64) {
        let offset = local_s - sensor_s;
        self.consistent_at_s = local_s;
        let index = (sensor_s / (BIN_INTERVALS * interval_s)).floor() as i64;
        match self.bins.iter_mut().find(|b| b.index == index) {
            Some(b) => b.min_offset_s = b.min_offset_s.min(offset),
            None => {
                self.bins.push_back(Bin { index, sensor_s, min_offset_s: offset });
                self.bins.make_contiguous().sort_by_key(|b| b.index);
                while self.bins.len() > BINS {
                    self.bins.pop_front();
                }
            }
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// What the drone was doing from a time on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activity {
    /// Climbing, flying between cells, holding off a cell or returning.
    Moving,
    /// Hovering at a cell; `observed` once its observation is taken.
    Hover {
        /// The cell, `(i, j)`.
        cell: (usize, usize),
        /// Whether this hover's observation was taken.
        observed: bool,
    },
}

/// Where a reading's interval falls in the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    /// Inside the current hover, whose observation is still to be taken.
    Hover,
    /// It overlaps a move (or the climb): set aside, not a fault.
    Moving,
    /// Inside a hover whose observation was already taken: set aside.
    AfterObservation((usize, usize)),
    /// It ended before the hover before this one began: refused as late.
    Late,
    /// It ended before the survey's first move (the climb) began: taken on
    /// the ground, set aside as a reading before take-off is, however late
    /// it arrived.
    BeforeTakeoff,
}

/// What the drone did lately, as activities from their start times on.
#[derive(Debug, Clone, Default)]
pub struct Track {
    segments: VecDeque<(f64, Activity)>,
    /// When the first activity began (the climb), kept when the
    /// segments are not.
    began_s: Option<f64>,
}

/// Activities kept: the current one back to the hover before the last.
const SEGMENTS: usize = 6;

impl Track {
    /// From `at_s` on the drone moves (a no-op while it already does).
    pub fn moving(&mut self, at_s: f64) {
        if !matches!(self.segments.back(), Some((_, Activity::Moving))) {
            self.push(at_s, Activity::Moving);
        }
    }

    /// From `at_s` on the drone hovers at `cell` (a no-op while it already
    /// waits there for the observation).
    pub fn hover(&mut self, at_s: f64, cell: (usize, usize)) {
        if !self.awaiting_observation_at(cell) {
            self.push(at_s, Activity::Hover { cell, observed: false });
        }
    }

    /// Whether the drone hovers at `cell` waiting for its observation.
    pub fn awaiting_observation_at(&self, cell: (usize, usize)) -> bool {
        matches!(self.segments.back(), Some((_, Activity::Hover { observed: false, cell: c })) if *c == cell)
    }

    /// The current hover's observation is taken.
    pub fn observed(&mut self) {
        if let Some((_, Activity::Hover { observed, .. })) = self.segments.back_mut() {
            *observed = true;
        }
    }

    /// When the current hover began, while its observation is still to come.
    pub fn awaiting_since_s(&self) -> Option<f64> {
        match self.segments.back() {
            Some(&(at_s, Activity::Hover { observed: false, .. })) => Some(at_s),
            _ => None,
        }
    }

    fn push(&mut self, at_s: f64, a: Activity) {
        self.began_s.get_or_insert(at_s);
        self.segments.push_back((at_s, a));
        while self.segments.len() > SEGMENTS {
            self.segments.pop_front();
        }
    }

    /// Where the interval `[start_s, end_s]` falls, edges `tolerance_s`
    /// soft; `None` while nothing is recorded.
    pub fn place(&self, start_s: f64, end_s: f64, tolerance_s: f64) -> Option<Place> {
        let &(now_start, now) = self.segments.back()?;
        if self.began_s.is_some_and(|b| end_s < b - tolerance_s) {
            return Some(Place::BeforeTakeoff);
        }
        if let Activity::Hover { observed, cell } = now
            && start_s >= now_start - tolerance_s
        {
            return Some(if observed { Place::AfterObservation(cell) } else { Place::Hover });
        }
        // The oldest usable time: the start of the hover before the current
        // activity (or of the first move when there was none).
        let before_now = self.segments.len() - 1;
        let usable_s = self
            .segments
            .iter()
            .take(before_now)
            .rev()
            .find(|(_, a)| matches!(a, Activity::Hover { .. }))
            .or_else(|| self.segments.iter().find(|(_, a)| *a == Activity::Moving))
            .map_or(now_start, |s| s.0);
        if end_s < usable_s - tolerance_s {
            return Some(Place::Late);
        }
        let (lo, hi) = (start_s + tolerance_s, (end_s - tolerance_s).max(start_s + tolerance_s));
        let mut last_hover = None;
        for (k, &(from, a)) in self.segments.iter().enumerate() {
            let to = self.segments.get(k + 1).map_or(f64::INFINITY, |s| s.0);
            if to <= lo || from >= hi {
                continue;
            }
            match a {
                Activity::Moving => return Some(Place::Moving),
                Activity::Hover { cell, .. } => last_hover = Some(cell),
            }
        }
        Some(last_hover.map_or(Place::Late, Place::AfterObservation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_follows_the_envelope_and_its_drift_not_one_fast_reading() {
        let mut c = SensorClock::default();
        // The sensor's clock starts 35 s after ours and runs 1% slow; the
        // link adds 5 to 60 ms, and every fifth reading waits 3 s more.
        let mut used = Vec::new();
        for k in 0..200 {
            let sensor = f64::from(k);
            let true_local = 35.0 + sensor * 1.01;
            let delay = 0.005 + 0.055 * f64::from((k * 7) % 11) / 10.0 + if k % 5 == 4 { 3.0 } else { 0.0 };
            let s = c.stamp(true_local + delay, sensor, 1.0, 1.0).unwrap();
            used.push((sensor, s));
        }
        for (sensor, s) in used.iter().skip(40) {
            let mapped = sensor + s.offset_s;
            let truth = 35.0 + sensor * 1.01;
            assert!((mapped - truth).abs() < 0.07, "sensor {sensor}: mapped {mapped} truth {truth}");
        }
        // The delayed readings are placed by their stamp, their delay measured.
        let (_, s) = used[104];
        assert!((s.delay_s - 3.0).abs() < 0.1, "{s:?}");
        // A stamp far ahead of the clock is refused, and teaches nothing.
        assert!(c.stamp(35.0 + 200.0 * 1.01, 200.0 + 30.0, 1.0, 1.0).is_err());
        assert!(c.stamp(35.0 + 201.0 * 1.01 + 0.01, 201.0, 1.0, 1.0).is_ok());
    }

    #[test]
    fn a_silent_sensor_replayed_never_teaches_the_clock() {
        let mut c = SensorClock::default();
        for k in 0..60 {
            let t = f64::from(k);
            assert!(c.stamp(t + 0.1, t, 1.0, 1.0).is_ok());
        }
        // The sensor falls silent; readings 30 s old keep coming.
        for k in 60..120 {
            let t = f64::from(k);
            let s = c.stamp(t + 0.1, t - 30.0, 1.0, 1.0).unwrap();
            assert!(!s.relearnt && (s.delay_s - 30.0).abs() < 0.01, "{k}: {s:?}");
        }
    }

    #[test]
    fn a_restarted_sensor_clock_is_learnt_anew_but_a_replay_is_not() {
        let mut c = SensorClock::default();
        for k in 0..20 {
            let t = f64::from(k);
            assert!(c.stamp(t + 0.1, t, 1.0, 1.0).unwrap().delay_s < 1e-9, "reading {k}");
        }
        // Replays 30 s old between on-time readings: delayed, never a new clock.
        for k in 20..30 {
            let t = f64::from(k);
            let replay = c.stamp(t + 0.1, t - 30.0, 1.0, 1.0).unwrap();
            assert!(!replay.relearnt && (replay.delay_s - 30.0).abs() < 0.01);
            assert!(c.stamp(t + 0.6, t + 0.5, 1.0, 1.0).is_ok());
        }
        // The sensor reboots: its clock starts at 0 again.
        let after: Vec<bool> =
            (0..6).map(|k| c.stamp(31.1 + f64::from(k), f64::from(k), 1.0, 1.0).unwrap().relearnt).collect();
        assert_eq!(after, [false, false, true, false, false, false]);
        assert!(c.stamp(37.1, 6.0, 1.0, 1.0).unwrap().delay_s < 1e-9);
    }

    #[test]
    fn a_reading_is_placed_by_its_interval() {
        let mut t = Track::default();
        assert_eq!(t.place(0.0, 1.0, 0.05), None);
        t.moving(10.0); // the climb
        t.hover(20.0, (5, 5));
        assert_eq!(t.place(20.2, 21.2, 0.05), Some(Place::Hover));
        assert_eq!(t.place(19.5, 20.5, 0.05), Some(Place::Moving));
        // Taken on the ground, before the climb: set aside, not late.
        assert_eq!(t.place(5.0, 6.0, 0.05), Some(Place::BeforeTakeoff));
        t.observed();
        assert_eq!(t.place(21.3, 22.3, 0.05), Some(Place::AfterObservation((5, 5))));
        t.moving(22.5);
        t.hover(27.0, (5, 6));
        // The rest of the last hover, however late it arrives, is set aside.
        assert_eq!(t.place(21.3, 22.3, 0.05), Some(Place::AfterObservation((5, 5))));
        assert_eq!(t.place(22.0, 23.0, 0.05), Some(Place::Moving));
        assert_eq!(t.place(24.0, 25.0, 0.05), Some(Place::Moving));
        assert_eq!(t.place(27.01, 28.01, 0.05), Some(Place::Hover));
        // Older than the hover before this one: late (the climb).
        assert_eq!(t.place(18.0, 19.0, 0.05), Some(Place::Late));
        assert_eq!(t.place(10.5, 11.5, 0.05), Some(Place::Late));
        // On the ground, however late it arrives: before take-off.
        assert_eq!(t.place(-5.0, -4.0, 0.05), Some(Place::BeforeTakeoff));
        assert_eq!(t.place(9.5, 10.5, 0.05), Some(Place::Late));
        // Once the segments of the climb are gone, the start is kept.
        for k in 0..10 {
            t.moving(30.0 + 2.0 * f64::from(k));
            t.hover(31.0 + 2.0 * f64::from(k), (5, 5));
        }
        assert_eq!(t.place(5.0, 6.0, 0.05), Some(Place::BeforeTakeoff));
        assert_eq!(t.place(12.0, 13.0, 0.05), Some(Place::Late));
    }
}
