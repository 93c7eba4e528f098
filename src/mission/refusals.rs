//! Every input the daemon refuses is on record: sensor readings that are
//! not counts (or are late), telemetry the link refused, frames that held
//! nothing, another autopilot, stray ACKs. Each kind is counted for the end
//! record ([`Refused`]); readings are logged one by one, the rest the first
//! time and then at most every [`NOTE_EVERY_S`] with the count since; a
//! STATUSTEXT goes out at most every [`STATUSTEXT_EVERY_S`].

use super::Mission;
use crate::link::sanity::{TelemetryKind, TelemetryRefusals};
use crate::sensor::Reading;
use serde::{Deserialize, Serialize};
use tokio::time::Instant;

/// At most one log line per kind of refused telemetry this often, vehicle seconds.
pub const NOTE_EVERY_S: f64 = 10.0;
/// At most one STATUSTEXT about refused input this often, vehicle seconds.
pub const STATUSTEXT_EVERY_S: f64 = 5.0;
/// Scheduling jitter a reading's delay may show, wall seconds (times the
/// time scale in a sped-up simulation).
pub const JITTER_WALL_S: f64 = 0.2;
/// Sampling intervals without an on-time reading after which readings
/// that are all delayed alike mean the sensor's clock restarted.
pub const RELEARN_INTERVALS: f64 = 3.0;

/// Why a sensor reading was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReadingFault {
    /// NaN or infinite (or a serial line that is not a number).
    NotFinite,
    /// Below zero.
    Negative,
    /// A fraction where counts are expected.
    NotIntegral,
    /// Above the sensor's physical maximum (`sensor.max_hits`).
    AboveMax,
    /// Its own timestamp says it is older than `sensor.max_delay_s`.
    Late,
}

impl ReadingFault {
    /// In words, for the log.
    pub fn reason(self) -> &'static str {
        match self {
            ReadingFault::NotFinite => "not a finite number",
            ReadingFault::Negative => "negative",
            ReadingFault::NotIntegral => "not a whole count",
            ReadingFault::AboveMax => "above the sensor's maximum",
            ReadingFault::Late => "late",
        }
    }
}

/// Refused sensor readings, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReadingRefusals {
    /// Not finite.
    pub not_finite: u64,
    /// Negative.
    pub negative: u64,
    /// Fractional.
    pub not_integral: u64,
    /// Above `sensor.max_hits`.
    pub above_max: u64,
    /// Older than `sensor.max_delay_s`.
    pub late: u64,
}

impl ReadingRefusals {
    fn bump(&mut self, f: ReadingFault) {
        *match f {
            ReadingFault::NotFinite => &mut self.not_finite,
            ReadingFault::Negative => &mut self.negative,
            ReadingFault::NotIntegral => &mut self.not_integral,
            ReadingFault::AboveMax => &mut self.above_max,
            ReadingFault::Late => &mut self.late,
        } += 1;
    }

    /// All reasons together.
    pub fn total(&self) -> u64 {
        self.not_finite + self.negative + self.not_integral + self.above_max + self.late
    }
}

/// Everything refused during a mission, in the end record.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Refused {
    /// Sensor readings, by reason.
    pub readings: ReadingRefusals,
    /// Telemetry samples, by kind.
    pub telemetry: TelemetryRefusals,
    /// Heartbeats of another autopilot (another system, component or
    /// flight stack than the one chosen at start-up).
    pub foreign_heartbeats: u64,
    /// Frames with a valid CRC that did not decode or were refused.
    pub bad_frames: u64,
    /// UDP datagrams that held no valid frame.
    pub junk_datagrams: u64,
    /// COMMAND_ACKs that answered no command.
    pub stray_acks: u64,
}

/// Checks a sensor reading against what a count can be.
pub fn check_value(hits: f64, max_hits: f64) -> Result<(), ReadingFault> {
    if !hits.is_finite() {
        Err(ReadingFault::NotFinite)
    } else if hits < 0.0 {
        Err(ReadingFault::Negative)
    } else if hits.fract() != 0.0 {
        Err(ReadingFault::NotIntegral)
    } else if hits > max_hits {
        Err(ReadingFault::AboveMax)
    } else {
        Ok(())
    }
}

/// The sensor's clock against ours: the smallest delay seen is the link's
/// own latency; a reading that took more than the limit longer is late. A
/// sensor whose clock restarted (a reboot) sends only "late" readings, all
/// delayed alike: after [`RELEARN_INTERVALS`] sampling intervals without an
/// on-time reading, two readings that agree set the clock anew.
#[derive(Debug, Clone, Default)]
pub struct SensorClock {
    /// Least (our time − sensor time) seen, seconds.
    best_offset_s: Option<f64>,
    /// Our time of the last on-time reading.
    on_time_s: f64,
    /// The offset of the last late reading.
    late_offset_s: Option<f64>,
}

impl SensorClock {
    /// Whether a reading stamped `sensor_s` (its clock) that arrived at
    /// `local_s` (ours, same units) is late by more than `limit_s`;
    /// `interval_s` is the sensor's sampling interval.
    pub fn late(&mut self, local_s: f64, sensor_s: f64, limit_s: f64, interval_s: f64) -> bool {
        let offset = local_s - sensor_s;
        let best = *self.best_offset_s.get_or_insert(offset);
        if offset - best <= limit_s {
            self.best_offset_s = Some(best.min(offset));
            self.on_time_s = local_s;
            self.late_offset_s = None;
            return false;
        }
        let alike = self.late_offset_s.is_some_and(|o| (offset - o).abs() <= limit_s);
        self.late_offset_s = Some(offset);
        if alike && local_s - self.on_time_s > RELEARN_INTERVALS * interval_s {
            self.best_offset_s = Some(offset);
            self.on_time_s = local_s;
            self.late_offset_s = None;
            return false;
        }
        true
    }
}

/// The mission's side of the record: counts, what was noted when, the
/// sensor's clock.
#[derive(Debug, Clone, Default)]
pub(super) struct Watch {
    readings: ReadingRefusals,
    clock: SensorClock,
    /// Per telemetry kind: the count at the last note, and when.
    noted: [(u64, Option<Instant>); 4],
    foreign_noted: u64,
    stray_noted: u64,
    junk_noted: (u64, Option<Instant>),
    last_statustext: Option<Instant>,
}

const KINDS: [TelemetryKind; 4] =
    [TelemetryKind::Position, TelemetryKind::GlobalPosition, TelemetryKind::Battery, TelemetryKind::Wind];

impl Mission<'_> {
    /// Classifies one reading; a refused one is logged with its value and
    /// reason and counted.
    pub(super) fn admit(&mut self, r: &Reading) -> bool {
        let s = &self.cfg.sensor;
        let mut verdict = check_value(r.hits, s.max_hits);
        if let (Ok(()), Some(ms)) = (verdict, r.sensor_time_ms)
            && s.max_delay_s > 0.0
        {
            let rate = self.vehicle_rate();
            let local_s = r.received.saturating_duration_since(self.t0).as_secs_f64() * rate;
            let limit_s = s.max_delay_s.max(JITTER_WALL_S * rate);
            if self.refusals.clock.late(local_s, f64::from(ms) / 1e3, limit_s, s.sample_s) {
                verdict = Err(ReadingFault::Late);
            }
        }
        let Err(fault) = verdict else { return true };
        self.refusals.readings.bump(fault);
        let n = self.refusals.readings.total();
        let what = format!("sensor reading {} refused: {} ({n} refused so far)", r.hits, fault.reason());
        self.note(&what);
        false
    }

    /// Notes what the link and the vehicle refused since the last look.
    pub(super) fn note_refusals(&mut self) {
        let status = self.vehicle.link().status();
        let now = Instant::now();
        for (k, kind) in KINDS.iter().enumerate() {
            let n = status.refused.get(*kind);
            let (seen, at) = self.refusals.noted[k];
            let due = at.is_none_or(|t| self.vehicle.since_s(t) >= NOTE_EVERY_S);
            if n > seen && due {
                self.refusals.noted[k] = (n, Some(now));
                let last = status.last_refused[*kind as usize];
                let sample = last.map_or(String::new(), |b| format!("; last {b}"));
                self.note(&format!("telemetry refused: {} {} samples so far{sample}", n, kind.message()));
            }
        }
        if status.foreign_heartbeats > self.refusals.foreign_noted && self.refusals.foreign_noted == 0 {
            let who = status
                .last_foreign
                .map_or(String::new(), |(s, c, f)| format!(" (system {s}, component {c}, {f:?})"));
            self.note(&format!("another autopilot on the link{who}: ignored; keeping to ours"));
            self.refusals.foreign_noted = status.foreign_heartbeats;
        }
        let junk = status.bad_frames + status.junk_datagrams;
        let (seen, at) = self.refusals.junk_noted;
        if junk > seen && at.is_none_or(|t| self.vehicle.since_s(t) >= NOTE_EVERY_S) {
            self.refusals.junk_noted = (junk, Some(now));
            self.note(&format!(
                "link: {} bad frames and {} datagrams without a frame so far, skipped",
                status.bad_frames, status.junk_datagrams
            ));
        }
        let stray = self.vehicle.telemetry().stray_acks;
        if stray > self.refusals.stray_noted && self.refusals.stray_noted == 0 {
            self.note("a COMMAND_ACK that answered no command: ignored");
        }
        self.refusals.stray_noted = stray;
    }

    /// Everything refused so far.
    pub(super) fn refused(&self) -> Refused {
        let status = self.vehicle.link().status();
        Refused {
            readings: self.refusals.readings,
            telemetry: status.refused,
            foreign_heartbeats: status.foreign_heartbeats,
            bad_frames: status.bad_frames,
            junk_datagrams: status.junk_datagrams,
            stray_acks: self.vehicle.telemetry().stray_acks,
        }
    }

    /// A log event, shown as a STATUSTEXT at most every [`STATUSTEXT_EVERY_S`].
    fn note(&mut self, what: &str) {
        let quiet =
            self.refusals.last_statustext.is_some_and(|t| self.vehicle.since_s(t) < STATUSTEXT_EVERY_S);
        if quiet {
            self.record(what);
        } else {
            self.refusals.last_statustext = Some(Instant::now());
            self.event(what);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_that_are_not_counts_are_refused_with_their_reason() {
        assert_eq!(check_value(3.0, 1000.0), Ok(()));
        assert_eq!(check_value(0.0, 1000.0), Ok(()));
        assert_eq!(check_value(-7.0, 1000.0), Err(ReadingFault::Negative));
        assert_eq!(check_value(2_147_483_647.0, 1000.0), Err(ReadingFault::AboveMax));
        assert_eq!(check_value(f64::NAN, 1000.0), Err(ReadingFault::NotFinite));
        assert_eq!(check_value(f64::NEG_INFINITY, 1000.0), Err(ReadingFault::NotFinite));
        assert_eq!(check_value(2.5, 1000.0), Err(ReadingFault::NotIntegral));
    }

    #[test]
    fn late_readings_are_caught_and_a_restarted_clock_is_learnt() {
        let mut c = SensorClock::default();
        // Every second, 0.1 s of link latency, some jitter.
        for k in 0..10 {
            let t = f64::from(k);
            assert!(!c.late(t + 0.1 + 0.05 * (t % 2.0), t, 1.0, 1.0), "reading {k}");
        }
        // Readings replayed 30 s after they were taken, between on-time ones.
        for k in 10..20 {
            let t = f64::from(k);
            for _ in 0..3 {
                assert!(c.late(t + 0.1, t - 30.0, 1.0, 1.0), "replay at {k}");
            }
            assert!(!c.late(t + 0.6, t + 0.5, 1.0, 1.0));
        }
        // The sensor reboots: its clock starts at 0 again, 20 s behind.
        let after: Vec<bool> = (0..6).map(|k| c.late(21.1 + f64::from(k), f64::from(k), 1.0, 1.0)).collect();
        assert_eq!(after, [true, true, false, false, false, false]);
    }
}
