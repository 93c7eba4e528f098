//! Telemetry that is not a measurement is not telemetry: positions, battery
//! and wind values that are not finite or lie outside what any vehicle can
//! report are refused here, before the vehicle's state sees them, and
//! counted by kind ([`TelemetryRefusals`]). One glitched estimator sample
//! then costs one sample; a position that stays invalid is the mission's
//! "position invalid" failsafe, never a geofence breach.

use super::{BatteryState, Inbound};
use serde::{Deserialize, Serialize};

/// Largest plausible local position component, metres from home.
pub const MAX_LOCAL_M: f64 = 100_000.0;
/// Largest plausible speed component, m/s.
pub const MAX_SPEED_M_S: f64 = 200.0;
/// Largest plausible battery voltage, volts (a 24-cell pack is under 101 V).
pub const MAX_BATTERY_V: f64 = 150.0;
/// Largest plausible wind speed, m/s.
pub const MAX_WIND_M_S: f64 = 100.0;
/// Plausible altitudes above mean sea level, metres.
pub const ALT_AMSL_RANGE_M: std::ops::RangeInclusive<f64> = -1_000.0..=20_000.0;

/// The kinds of telemetry the link checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TelemetryKind {
    /// LOCAL_POSITION_NED.
    Position,
    /// GLOBAL_POSITION_INT.
    GlobalPosition,
    /// SYS_STATUS's battery fields.
    Battery,
    /// WIND or WIND_COV.
    Wind,
}

impl TelemetryKind {
    /// The message's name, for log lines.
    pub fn message(self) -> &'static str {
        match self {
            TelemetryKind::Position => "LOCAL_POSITION_NED",
            TelemetryKind::GlobalPosition => "GLOBAL_POSITION_INT",
            TelemetryKind::Battery => "SYS_STATUS battery",
            TelemetryKind::Wind => "wind estimate",
        }
    }
}

/// Telemetry samples refused, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TelemetryRefusals {
    /// Local positions (or velocities) not finite or out of range.
    pub position: u64,
    /// Global positions out of range.
    pub global_position: u64,
    /// Battery voltages or charges not finite or out of range.
    pub battery: u64,
    /// Wind estimates not finite or out of range.
    pub wind: u64,
}

impl TelemetryRefusals {
    /// The count of one kind.
    pub fn get(&self, kind: TelemetryKind) -> u64 {
        match kind {
            TelemetryKind::Position => self.position,
            TelemetryKind::GlobalPosition => self.global_position,
            TelemetryKind::Battery => self.battery,
            TelemetryKind::Wind => self.wind,
        }
    }

    fn bump(&mut self, kind: TelemetryKind) {
        let c = match kind {
            TelemetryKind::Position => &mut self.position,
            TelemetryKind::GlobalPosition => &mut self.global_position,
            TelemetryKind::Battery => &mut self.battery,
            TelemetryKind::Wind => &mut self.wind,
        };
        *c += 1;
    }

    /// All kinds together.
    pub fn total(&self) -> u64 {
        self.position + self.global_position + self.battery + self.wind
    }
}

/// The latest refused sample: its kind and the values as received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BadTelemetry {
    /// What was refused.
    pub kind: TelemetryKind,
    /// The values (position then velocity; lat, lon, alt; volts, percent;
    /// from degrees, speed), unused ones NaN.
    pub values: [f64; 6],
}

impl std::fmt::Display for BadTelemetry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = &self.values;
        match self.kind {
            TelemetryKind::Position => write!(
                f,
                "{}: N {} E {} D {} (velocity {} {} {})",
                self.kind.message(),
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5]
            ),
            TelemetryKind::GlobalPosition => {
                write!(f, "{}: lat {} lon {} alt {} m", self.kind.message(), v[0], v[1], v[2])
            }
            TelemetryKind::Battery => write!(f, "{}: {} V {}%", self.kind.message(), v[0], v[1]),
            TelemetryKind::Wind => write!(f, "{}: from {} deg at {} m/s", self.kind.message(), v[0], v[1]),
        }
    }
}

fn finite_within(v: &[f64], limit: f64) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() <= limit)
}

/// Checks one inbound message: `Ok` with the message to deliver (a
/// SYS_STATUS with bad battery fields keeps its pre-arm bit), or the refused
/// sample.
pub fn check(msg: Inbound) -> Result<Inbound, (Option<Inbound>, BadTelemetry)> {
    const N: f64 = f64::NAN;
    match msg {
        Inbound::LocalPosition { pos_m, vel_m_s } => {
            if finite_within(&pos_m, MAX_LOCAL_M) && finite_within(&vel_m_s, MAX_SPEED_M_S) {
                Ok(msg)
            } else {
                let [a, b, c] = pos_m;
                let [d, e, f] = vel_m_s;
                Err((None, BadTelemetry { kind: TelemetryKind::Position, values: [a, b, c, d, e, f] }))
            }
        }
        Inbound::GlobalPosition { lat_deg, lon_deg, alt_amsl_m } => {
            if lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 && ALT_AMSL_RANGE_M.contains(&alt_amsl_m) {
                Ok(msg)
            } else {
                let values = [lat_deg, lon_deg, alt_amsl_m, N, N, N];
                Err((None, BadTelemetry { kind: TelemetryKind::GlobalPosition, values }))
            }
        }
        Inbound::Battery { battery: Some(b), prearm_ok } => {
            let volts_ok = b.voltage_v.is_none_or(|v| v.is_finite() && (0.0..=MAX_BATTERY_V).contains(&v));
            let pct_ok = b.remaining_pct.is_none_or(|p| p.is_finite() && (0.0..=100.0).contains(&p));
            if volts_ok && pct_ok {
                Ok(msg)
            } else {
                let values = [b.voltage_v.unwrap_or(N), b.remaining_pct.unwrap_or(N), N, N, N, N];
                let kept = Inbound::Battery { battery: None, prearm_ok };
                Err((Some(kept), BadTelemetry { kind: TelemetryKind::Battery, values }))
            }
        }
        Inbound::Wind { from_deg, speed_m_s } => {
            let ok = from_deg.is_finite()
                && from_deg.abs() <= 360.0
                && speed_m_s.is_finite()
                && (0.0..=MAX_WIND_M_S).contains(&speed_m_s);
            if ok {
                Ok(msg)
            } else {
                let values = [from_deg, speed_m_s, N, N, N, N];
                Err((None, BadTelemetry { kind: TelemetryKind::Wind, values }))
            }
        }
        other => Ok(other),
    }
}

/// Counts a refusal; true when it should be logged (the first of its kind,
/// then every 100th).
pub fn count(refused: &mut TelemetryRefusals, kind: TelemetryKind) -> bool {
    refused.bump(kind);
    let n = refused.get(kind);
    n == 1 || n.is_multiple_of(100)
}

/// Keeps a battery state only if it says something.
pub fn battery(voltage_v: Option<f64>, remaining_pct: Option<f64>) -> Option<BatteryState> {
    (voltage_v.is_some() || remaining_pct.is_some()).then_some(BatteryState { voltage_v, remaining_pct })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_and_out_of_range_are_refused_by_kind() {
        let nan = Inbound::LocalPosition { pos_m: [f64::NAN, 0.0, -10.0], vel_m_s: [0.0; 3] };
        let (kept, bad) = check(nan).unwrap_err();
        assert!(kept.is_none());
        assert_eq!(bad.kind, TelemetryKind::Position);
        assert!(bad.to_string().contains("NaN"), "{bad}");
        let far = Inbound::LocalPosition { pos_m: [0.0, 2e5, -10.0], vel_m_s: [0.0; 3] };
        assert!(check(far).is_err());
        let fast = Inbound::LocalPosition { pos_m: [0.0; 3], vel_m_s: [0.0, f64::INFINITY, 0.0] };
        assert!(check(fast).is_err());
        let fine = Inbound::LocalPosition { pos_m: [10.0, -3.0, -12.0], vel_m_s: [0.5, 0.0, 0.0] };
        assert!(check(fine).is_ok());
        let lat = Inbound::GlobalPosition { lat_deg: 91.0, lon_deg: 8.5, alt_amsl_m: 500.0 };
        assert_eq!(check(lat).unwrap_err().1.kind, TelemetryKind::GlobalPosition);
        let wind = Inbound::Wind { from_deg: 90.0, speed_m_s: f64::NAN };
        assert_eq!(check(wind).unwrap_err().1.kind, TelemetryKind::Wind);
        assert!(check(Inbound::Wind { from_deg: -90.0, speed_m_s: 4.0 }).is_ok());
    }

    #[test]
    fn bad_battery_keeps_the_prearm_bit() {
        let msg = Inbound::Battery { battery: battery(Some(12.1), Some(120.0)), prearm_ok: Some(true) };
        let (kept, bad) = check(msg).unwrap_err();
        assert_eq!(kept, Some(Inbound::Battery { battery: None, prearm_ok: Some(true) }));
        assert_eq!(bad.kind, TelemetryKind::Battery);
        let ok = Inbound::Battery { battery: battery(Some(12.1), None), prearm_ok: None };
        assert!(check(ok).is_ok());
    }

    #[test]
    fn counting_logs_the_first_then_every_hundredth() {
        let mut r = TelemetryRefusals::default();
        let logged: Vec<bool> = (0..200).map(|_| count(&mut r, TelemetryKind::Wind)).collect();
        assert_eq!(logged.iter().filter(|&&l| l).count(), 3);
        assert_eq!(r.wind, 200);
        assert_eq!(r.total(), 200);
    }
}
