//! Faults: continuous knobs (loss, latency, lost ACKs, ...) and timed events
//! (blackout, reboot, takeover, ...), deterministic from the world's seed and
//! switchable at run time through [`crate::SitlHandle::inject`] or scheduled
//! with `--fault-at T:NAME[=VALUE][/DURATION]`.

use serde::{Deserialize, Serialize};

/// What the endpoints apply to every frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkFaults {
    /// Probability of dropping a frame arriving at the vehicle.
    pub loss_in: f64,
    /// Probability of dropping a frame the vehicle sends.
    pub loss_out: f64,
    /// Added one-way latency of outgoing frames, simulated seconds.
    pub latency_s: f64,
    /// Nothing passes either way (a blackout or a rebooting autopilot).
    pub blackout: bool,
}

/// A fault to apply now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultEvent {
    /// Frame loss towards the vehicle, probability 0..=1.
    LossIn(f64),
    /// Frame loss from the vehicle, probability 0..=1.
    LossOut(f64),
    /// Loss both ways.
    Loss(f64),
    /// Outgoing latency, simulated seconds.
    Latency(f64),
    /// Probability that a COMMAND_ACK is lost.
    AckLoss(f64),
    /// Delay of every COMMAND_ACK, simulated seconds.
    AckDelay(f64),
    /// Refuse every arming request.
    DenyArm(bool),
    /// Battery drain multiplier (1 = nominal).
    BatteryDrain(f64),
    /// Set the battery's remaining charge, fraction 0..=1.
    Battery(f64),
    /// Nothing passes the link for this long, simulated seconds.
    Blackout(f64),
    /// The autopilot reboots: silent for this long, then back with its state reset.
    Reboot(f64),
    /// The position estimate is lost for this long.
    LosePosition(f64),
    /// For this long the autopilot flies on but its LOCAL_POSITION_NED
    /// carries NaN north and -inf down (an estimator glitch).
    NanPosition(f64),
    /// The gas sensor publishes nothing for this long.
    SensorSilence(f64),
    /// The sensor's path holds its readings and lets them through in bursts
    /// this many simulated seconds apart (0 ends it): late, bunched
    /// readings, each with its own stamp.
    SensorDelay(f64),
    /// An operator switches the mode (PX4 POSCTL, ArduPilot LOITER).
    Takeover,
    /// The vehicle is displaced this many metres north at once (a gust, an
    /// estimator reset), to exercise the companion's geofence.
    Push(f64),
    /// Probability per simulation step of sending junk: random bytes, a frame
    /// with a bad CRC, a truncated frame, and a valid frame of a message id
    /// the dialect does not define.
    Junk(f64),
    /// Probability per simulation step of a hostile item while the
    /// companion flies: bad telemetry, bad readings, junk, a stray ACK,
    /// another autopilot (see `world::hostile`).
    Hostile(f64),
}

/// A fault at a simulated time since the world started.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScheduledFault {
    /// When, simulated seconds since start.
    pub at_s: f64,
    /// What.
    pub event: FaultEvent,
}

/// A `--fault-at` value that cannot be understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid fault {spec:?}: {reason} (form T:NAME[=VALUE][/DURATION], e.g. 30:blackout/5, 10:loss=0.2)")]
pub struct FaultParseError {
    /// The text given.
    pub spec: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ScheduledFault {
    /// Parses `T:NAME[=VALUE][/DURATION]`, e.g. `30:blackout/5`, `10:loss=0.2`,
    /// `45:takeover`, `20:reboot/4`, `60:battery=0.15`, `0:deny-arm`.
    pub fn parse(spec: &str) -> Result<Self, FaultParseError> {
        let err = |reason: &str| FaultParseError { spec: spec.to_string(), reason: reason.to_string() };
        let (at, rest) = spec.split_once(':').ok_or_else(|| err("missing `T:`"))?;
        let at_s: f64 = at.trim().parse().map_err(|_| err("time is not a number"))?;
        if !(at_s.is_finite() && at_s >= 0.0) {
            return Err(err("time must be >= 0"));
        }
        let (head, duration) = match rest.split_once('/') {
            Some((h, d)) => (h, Some(d.trim().parse::<f64>().map_err(|_| err("duration is not a number"))?)),
            None => (rest, None),
        };
        let (name, value) = match head.split_once('=') {
            Some((n, v)) => {
                (n.trim(), Some(v.trim().parse::<f64>().map_err(|_| err("value is not a number"))?))
            }
            None => (head.trim(), None),
        };
        let need = |v: Option<f64>, what: &str| v.ok_or_else(|| err(&format!("`{name}` needs ={what}")));
        let dur = |d: Option<f64>| d.ok_or_else(|| err(&format!("`{name}` needs /DURATION")));
        let prob =
            |v: f64| if (0.0..=1.0).contains(&v) { Ok(v) } else { Err(err("probability must be 0..=1")) };
        let event = match name {
            "loss" => FaultEvent::Loss(prob(need(value, "P")?)?),
            "loss-in" => FaultEvent::LossIn(prob(need(value, "P")?)?),
            "loss-out" => FaultEvent::LossOut(prob(need(value, "P")?)?),
            "latency" => FaultEvent::Latency(need(value, "SECONDS")?.max(0.0)),
            "acks" | "ack-loss" => FaultEvent::AckLoss(prob(need(value, "P")?)?),
            "ack-delay" => FaultEvent::AckDelay(need(value, "SECONDS")?.max(0.0)),
            "deny-arm" => FaultEvent::DenyArm(value.is_none_or(|v| v != 0.0)),
            "drain" => FaultEvent::BatteryDrain(need(value, "FACTOR")?.max(0.0)),
            "battery" => FaultEvent::Battery(prob(need(value, "FRACTION")?)?),
            "blackout" => FaultEvent::Blackout(dur(duration)?),
            "reboot" => FaultEvent::Reboot(dur(duration)?),
            "position" | "lose-position" => FaultEvent::LosePosition(dur(duration)?),
            "nan-position" => FaultEvent::NanPosition(dur(duration)?),
            "sensor" | "sensor-silence" => FaultEvent::SensorSilence(dur(duration)?),
            "sensor-delay" => FaultEvent::SensorDelay(need(value, "SECONDS")?.max(0.0)),
            "takeover" => FaultEvent::Takeover,
            "junk" => FaultEvent::Junk(prob(need(value, "P")?)?),
            "hostile" => FaultEvent::Hostile(prob(need(value, "P")?)?),
            "push" => FaultEvent::Push(need(value, "METRES")?),
            _ => return Err(err("unknown fault name")),
        };
        Ok(ScheduledFault { at_s, event })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_forms() {
        assert_eq!(
            ScheduledFault::parse("30:blackout/5").unwrap(),
            ScheduledFault { at_s: 30.0, event: FaultEvent::Blackout(5.0) }
        );
        assert_eq!(ScheduledFault::parse("10:loss=0.2").unwrap().event, FaultEvent::Loss(0.2));
        assert_eq!(ScheduledFault::parse("0:deny-arm").unwrap().event, FaultEvent::DenyArm(true));
        assert_eq!(ScheduledFault::parse("45:takeover").unwrap().event, FaultEvent::Takeover);
        assert_eq!(ScheduledFault::parse("0:sensor-delay=4").unwrap().event, FaultEvent::SensorDelay(4.0));
        for bad in ["blackout/5", "x:takeover", "3:loss=2", "3:reboot", "3:warp"] {
            assert!(ScheduledFault::parse(bad).is_err(), "{bad}");
        }
    }
}
