//! Every input the daemon refuses is on record: sensor readings that are
//! not counts (or too old to use, or off the sensor's clock), telemetry the link refused, frames that held
//! nothing, another autopilot, stray ACKs. Each kind is counted for the end
//! record ([`Refused`]); readings are logged one by one, the rest the first
//! time and then at most every [`NOTE_EVERY_S`] with the count since; a
//! STATUSTEXT goes out at most every [`STATUSTEXT_EVERY_S`].

use super::Mission;
use super::timing::{SensorClock, Track};
use crate::link::sanity::{TelemetryKind, TelemetryRefusals};
use serde::{Deserialize, Serialize};
use tokio::time::Instant;

/// At most one log line per kind of refused telemetry this often, vehicle seconds.
pub const NOTE_EVERY_S: f64 = 10.0;
/// At most one STATUSTEXT about refused input this often, vehicle seconds.
pub const STATUSTEXT_EVERY_S: f64 = 5.0;
/// Scheduling jitter a reading's stamp may show against the sensor's
/// learnt clock, wall seconds (times the time scale in a sped-up
/// simulation).
pub const JITTER_WALL_S: f64 = 0.2;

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
    /// Its interval ended before the hover before the current one began:
    /// older than anything the survey can still use.
    Late,
    /// Its stamp is ahead of the sensor's learnt clock by more than
    /// `sensor.max_delay_s`: a clock that makes no sense.
    ClockAhead,
}

impl ReadingFault {
    /// In words, for the log.
    pub fn reason(self) -> &'static str {
        match self {
            ReadingFault::NotFinite => "not a finite number",
            ReadingFault::Negative => "negative",
            ReadingFault::NotIntegral => "not a whole count",
            ReadingFault::AboveMax => "above the sensor's maximum",
            ReadingFault::Late => "late (taken before the previous cell's hover)",
            ReadingFault::ClockAhead => "stamped ahead of the sensor's clock",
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
    /// Taken before the previous cell's hover.
    pub late: u64,
    /// Stamped ahead of the sensor's learnt clock.
    #[serde(default)]
    pub clock_ahead: u64,
}

impl ReadingRefusals {
    fn bump(&mut self, f: ReadingFault) {
        *match f {
            ReadingFault::NotFinite => &mut self.not_finite,
            ReadingFault::Negative => &mut self.negative,
            ReadingFault::NotIntegral => &mut self.not_integral,
            ReadingFault::AboveMax => &mut self.above_max,
            ReadingFault::Late => &mut self.late,
            ReadingFault::ClockAhead => &mut self.clock_ahead,
        } += 1;
    }

    /// All reasons together.
    pub fn total(&self) -> u64 {
        self.not_finite + self.negative + self.not_integral + self.above_max + self.late + self.clock_ahead
    }
}

/// Good readings that were not this survey's observations, by why: not
/// faults, but on record (each one in the log, but those before take-off).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SetAside {
    /// Taken while moving (between cells, climbing, returning).
    pub moving: u64,
    /// Taken at a cell after its observation (or after the survey's last).
    pub after_observation: u64,
    /// Arrived before take-off.
    pub before_takeoff: u64,
    /// From another component than the sensor's (PX4 relays each
    /// NAMED_VALUE_INT it hears as a NAMED_VALUE_FLOAT of its own).
    pub other_source: u64,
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

/// The mission's side of the record: counts, what was noted when, the
/// sensor's clock.
#[derive(Debug, Clone, Default)]
pub(super) struct Watch {
    pub(super) readings: ReadingRefusals,
    pub(super) set_aside: SetAside,
    /// The sensor's clock against ours, and the autopilot relay's.
    pub(super) clocks: [SensorClock; 2],
    /// What the drone did lately, on our clock.
    pub(super) track: Track,
    /// The sensor's own component, once heard (MAVLink sensors).
    pub(super) sensor_component: Option<u8>,
    /// When it was last heard, vehicle seconds.
    pub(super) sensor_heard_s: Option<f64>,
    /// Whether the readings used now are the autopilot's relay.
    pub(super) on_relay: Option<bool>,
    /// Whether the relay was noted as ignored.
    pub(super) relay_noted: bool,
    /// Switches between the sensor's readings and the relay's.
    pub(super) switches: u32,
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
    /// Counts a refused reading and logs it with its value and reason.
    pub(super) fn refuse(&mut self, hits: f64, fault: ReadingFault) {
        self.refusals.readings.bump(fault);
        let n = self.refusals.readings.total();
        let what = format!("sensor reading {hits} refused: {} ({n} refused so far)", fault.reason());
        self.note(&what);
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
    pub(super) fn note(&mut self, what: &str) {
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
}
