//! The two autopilot personalities: how each names its modes on the wire
//! and answers the commands that differ between them.
//!
//! PX4 packs its mode as `main << 16 | sub << 24` in `custom_mode`;
//! ArduPilot Copter sends the mode number itself.

use serde::{Deserialize, Serialize};

/// Which flight stack the mock behaves like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// PX4: OFFBOARD needs a setpoint stream first and drops out when it stops.
    Px4,
    /// ArduPilot Copter: GUIDED accepts persistent position targets.
    Ardupilot,
}

/// The flight modes the mock models, common to both personalities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// PX4 POSCTL: pilot position control (holds position without sticks).
    Posctl,
    /// ArduPilot STABILIZE (holds position here; the mock has no sticks).
    Stabilize,
    /// PX4 AUTO.LOITER / ArduPilot LOITER: hold position.
    Hold,
    /// PX4 OFFBOARD: follow the streamed setpoint.
    Offboard,
    /// ArduPilot GUIDED: follow the last position target.
    Guided,
    /// PX4 AUTO.TAKEOFF: climb to the takeoff altitude, then hold.
    Takeoff,
    /// Descend and land, then disarm.
    Land,
    /// Return to launch: climb, fly home, land, disarm.
    Rtl,
}

/// PX4 main modes.
const PX4_MAIN_POSCTL: u32 = 3;
const PX4_MAIN_AUTO: u32 = 4;
const PX4_MAIN_OFFBOARD: u32 = 6;
/// PX4 AUTO sub modes.
const PX4_SUB_TAKEOFF: u32 = 2;
const PX4_SUB_LOITER: u32 = 3;
const PX4_SUB_RTL: u32 = 5;
const PX4_SUB_LAND: u32 = 6;

/// ArduPilot Copter mode numbers.
const AP_STABILIZE: u32 = 0;
const AP_GUIDED: u32 = 4;
const AP_LOITER: u32 = 5;
const AP_RTL: u32 = 6;
const AP_LAND: u32 = 9;

impl Autopilot {
    /// Parses `px4` or `ardupilot`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "px4" => Some(Autopilot::Px4),
            "ardupilot" | "apm" | "arducopter" => Some(Autopilot::Ardupilot),
            _ => None,
        }
    }

    /// The mode after boot.
    pub fn boot_mode(self) -> Mode {
        match self {
            Autopilot::Px4 => Mode::Posctl,
            Autopilot::Ardupilot => Mode::Stabilize,
        }
    }

    /// The mode an operator's takeover switches to.
    pub fn takeover_mode(self) -> Mode {
        match self {
            Autopilot::Px4 => Mode::Posctl,
            Autopilot::Ardupilot => Mode::Hold,
        }
    }

    /// `custom_mode` of the heartbeat for `mode`.
    pub fn custom_mode(self, mode: Mode) -> u32 {
        match self {
            Autopilot::Px4 => {
                let (main, sub) = match mode {
                    Mode::Posctl | Mode::Stabilize => (PX4_MAIN_POSCTL, 0),
                    Mode::Offboard | Mode::Guided => (PX4_MAIN_OFFBOARD, 0),
                    Mode::Hold => (PX4_MAIN_AUTO, PX4_SUB_LOITER),
                    Mode::Takeoff => (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
                    Mode::Land => (PX4_MAIN_AUTO, PX4_SUB_LAND),
                    Mode::Rtl => (PX4_MAIN_AUTO, PX4_SUB_RTL),
                };
                (main << 16) | (sub << 24)
            }
            Autopilot::Ardupilot => match mode {
                Mode::Stabilize | Mode::Posctl => AP_STABILIZE,
                Mode::Guided | Mode::Offboard | Mode::Takeoff => AP_GUIDED,
                Mode::Hold => AP_LOITER,
                Mode::Rtl => AP_RTL,
                Mode::Land => AP_LAND,
            },
        }
    }

    /// The mode a DO_SET_MODE asks for: PX4 `param2` main and `param3` sub,
    /// ArduPilot `param2` mode number. `None` for a mode the mock lacks.
    pub fn requested_mode(self, main_or_number: u32, sub: u32) -> Option<Mode> {
        match self {
            Autopilot::Px4 => match (main_or_number, sub) {
                (PX4_MAIN_POSCTL, _) => Some(Mode::Posctl),
                (PX4_MAIN_OFFBOARD, _) => Some(Mode::Offboard),
                (PX4_MAIN_AUTO, PX4_SUB_LOITER) => Some(Mode::Hold),
                (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF) => Some(Mode::Takeoff),
                (PX4_MAIN_AUTO, PX4_SUB_LAND) => Some(Mode::Land),
                (PX4_MAIN_AUTO, PX4_SUB_RTL) => Some(Mode::Rtl),
                _ => None,
            },
            Autopilot::Ardupilot => match main_or_number {
                AP_STABILIZE => Some(Mode::Stabilize),
                AP_GUIDED => Some(Mode::Guided),
                AP_LOITER => Some(Mode::Hold),
                AP_RTL => Some(Mode::Rtl),
                AP_LAND => Some(Mode::Land),
                _ => None,
            },
        }
    }

    /// The mode from a full `custom_mode` word (SET_MODE message).
    pub fn mode_from_custom(self, custom_mode: u32) -> Option<Mode> {
        match self {
            Autopilot::Px4 => self.requested_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF),
            Autopilot::Ardupilot => self.requested_mode(custom_mode, 0),
        }
    }

    /// The mode that follows position setpoints from a companion.
    pub fn external_control_mode(self) -> Mode {
        match self {
            Autopilot::Px4 => Mode::Offboard,
            Autopilot::Ardupilot => Mode::Guided,
        }
    }

    /// Whether `mode` exists in this personality.
    pub fn has_mode(self, mode: Mode) -> bool {
        self.mode_from_custom(self.custom_mode(mode)) == Some(mode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_custom_mode_words() {
        let px4 = Autopilot::Px4;
        assert_eq!(px4.custom_mode(Mode::Offboard), 6 << 16);
        assert_eq!(px4.custom_mode(Mode::Hold), (4 << 16) | (3 << 24));
        assert_eq!(px4.mode_from_custom((4 << 16) | (5 << 24)), Some(Mode::Rtl));
        assert_eq!(px4.requested_mode(4, 9), None);
    }

    #[test]
    fn ardupilot_mode_numbers() {
        let ap = Autopilot::Ardupilot;
        assert_eq!(ap.custom_mode(Mode::Guided), 4);
        assert_eq!(ap.custom_mode(Mode::Land), 9);
        assert_eq!(ap.requested_mode(6, 0), Some(Mode::Rtl));
        assert!(!ap.has_mode(Mode::Offboard) && ap.has_mode(Mode::Guided));
        assert!(Autopilot::Px4.has_mode(Mode::Offboard) && !Autopilot::Px4.has_mode(Mode::Guided));
    }
}
