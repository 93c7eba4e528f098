//! The telemetry the vehicle sends, built from the world's state.

use crate::flavor::{Autopilot, Mode};
use crate::wire::MavMessage;
use crate::world::World;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, EXTENDED_SYS_STATE_DATA,
    GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot,
    MavCmd, MavLandedState, MavModeFlag, MavProtocolCapability, MavResult, MavSeverity, MavState,
    MavSysStatusSensor, MavType, MavVtolState, NAMED_VALUE_FLOAT_DATA, NAMED_VALUE_INT_DATA, STATUSTEXT_DATA,
    SYS_STATUS_DATA, WIND_COV_DATA, WIND_DATA,
};

/// AUTOPILOT_VERSION message id.
pub const AUTOPILOT_VERSION_ID: u32 = 148;
/// HOME_POSITION message id.
pub const HOME_POSITION_ID: u32 = 242;
/// WIND (ArduPilot) message id.
pub const WIND_ID: u32 = 168;
/// WIND_COV (PX4's wind estimate) message id.
pub const WIND_COV_ID: u32 = 231;

/// LOCAL_POSITION_NED message id.
pub const LOCAL_POSITION_NED_ID: u32 = 32;
/// GLOBAL_POSITION_INT message id.
pub const GLOBAL_POSITION_INT_ID: u32 = 33;

const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// MAV_CMD_SET_MESSAGE_INTERVAL to the autopilot of `target_system`: send
/// message `id` at `hz` on the link this arrives on.
pub fn set_message_interval(target_system: u8, id: u32, hz: f64) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system,
        target_component: 1,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        confirmation: 0,
        param1: id as f32,
        param2: (1e6 / hz) as f32,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
    })
}

/// A STATUSTEXT, cut to the 50 characters of one frame.
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let cut: String = text.chars().take(50).collect();
    MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: cut.as_str().into(), id: 0, chunk_seq: 0 })
}

/// The gas sensor's reading: `value` hits in the interval ending at `t_s`.
pub fn named_value_int(name: &str, t_s: f64, value: i32) -> MavMessage {
    MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
        time_boot_ms: (t_s * 1000.0).round() as u32,
        value,
        name: name.into(),
    })
}

/// A NAMED_VALUE_FLOAT stamped `t_s` on the sender's boot clock.
pub fn named_value_float(name: &str, t_s: f64, value: f32) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms: (t_s * 1000.0).round() as u32,
        value,
        name: name.into(),
    })
}

/// The answer to a COMMAND_LONG.
pub fn command_ack(command: MavCmd, result: MavResult, to_system: u8, to_component: u8) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to_system,
        target_component: to_component,
    })
}

impl World {
    fn boot_ms(&self) -> u32 {
        (self.t_boot_s * 1000.0) as u32
    }

    fn global(&self) -> (i32, i32, i32) {
        let home = self.cfg.home;
        let p = self.vehicle.pos_m;
        let lat = home.lat_deg + (p[0] / EARTH_RADIUS_M).to_degrees();
        let lon = home.lon_deg + (p[1] / (EARTH_RADIUS_M * home.lat_deg.to_radians().cos())).to_degrees();
        let alt_mm = ((home.alt_amsl_m - p[2]) * 1000.0) as i32;
        ((lat * 1e7) as i32, (lon * 1e7) as i32, alt_mm)
    }

    fn heartbeat(&self) -> MavMessage {
        let v = &self.vehicle;
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if v.armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        if matches!(
            v.mode,
            Mode::Offboard | Mode::Guided | Mode::Rtl | Mode::Land | Mode::Takeoff | Mode::Hold
        ) {
            base_mode |=
                MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        }
        let autopilot = match self.cfg.autopilot {
            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Autopilot::Ardupilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        };
        let system_status = if v.armed {
            MavState::MAV_STATE_ACTIVE
        } else if self.position_valid() {
            MavState::MAV_STATE_STANDBY
        } else {
            MavState::MAV_STATE_BOOT
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.cfg.autopilot.custom_mode(v.mode),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode,
            system_status,
            mavlink_version: 3,
        })
    }

    fn sys_status(&self) -> MavMessage {
        let basic = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
        let gps = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
        let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        let mut present = basic | gps;
        let mut health = if self.position_valid() { present } else { basic };
        // The pre-arm bit: ArduPilot marks it present and sets its health
        // when the checks pass; PX4 1.15 sets only the health bit, then
        // (both measured against their SITL).
        if self.cfg.autopilot == Autopilot::Ardupilot {
            present |= prearm;
        }
        if self.prearm_failure().is_none() {
            health |= prearm;
        }
        let b = self.cfg.battery;
        let volts = b.empty_v + (b.full_v - b.empty_v) * self.battery;
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            onboard_control_sensors_enabled: present | prearm,
            onboard_control_sensors_health: health,
            load: 250,
            voltage_battery: (volts * 1000.0) as u16,
            current_battery: if self.vehicle.armed { 1500 } else { 50 },
            battery_remaining: (self.battery * 100.0).round() as i8,
            ..Default::default()
        })
    }

    fn home_position(&self) -> MavMessage {
        let home = self.cfg.home;
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (home.lat_deg * 1e7) as i32,
            longitude: (home.lon_deg * 1e7) as i32,
            altitude: (home.alt_amsl_m * 1000.0) as i32,
            q: [1.0, 0.0, 0.0, 0.0],
            time_usec: (self.t_boot_s * 1e6) as u64,
            ..Default::default()
        })
    }

    /// Builds message `id` from the current state; `None` when the mock
    /// does not produce it (or cannot now, e.g. position without estimate).
    /// Whether this personality has message `id` at all (whether or not it
    /// can be built now).
    pub(crate) fn streamable(&self, id: u32) -> bool {
        match id {
            0
            | 1
            | 30
            | LOCAL_POSITION_NED_ID
            | GLOBAL_POSITION_INT_ID
            | 245
            | HOME_POSITION_ID
            | AUTOPILOT_VERSION_ID => true,
            WIND_ID => self.cfg.autopilot == Autopilot::Ardupilot,
            WIND_COV_ID => self.cfg.autopilot == Autopilot::Px4,
            _ => false,
        }
    }

    /// The autopilot's wind estimate, the velocity the air moves with,
    /// north and east, m/s: the world's wind now (its meander and mismatch
    /// included) plus the estimator's error.
    fn estimated_wind_to_m_s(&self) -> [f64; 2] {
        let (from, factor) = self.plume.wind();
        let to = (from + 180.0).to_radians();
        let speed = self.cfg.wind_speed_m_s * factor;
        let e = self.wind_error_m_s;
        [speed * to.cos() + e[0], speed * to.sin() + e[1]]
    }

    pub(crate) fn build(&self, id: u32) -> Option<MavMessage> {
        let v = &self.vehicle;
        let position = self.position_valid();
        Some(match id {
            0 => self.heartbeat(),
            1 => self.sys_status(),
            30 => {
                let (roll, pitch) = v.tilt_rad();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: self.boot_ms(),
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: 0.0,
                    ..Default::default()
                })
            }
            // An estimator glitch: the autopilot flies on, its output is garbage.
            32 if position && self.t_s < self.nan_position_until => {
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: self.boot_ms(),
                    x: f32::NAN,
                    y: v.pos_m[1] as f32,
                    z: f32::NEG_INFINITY,
                    ..Default::default()
                })
            }
            32 if position => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: self.boot_ms(),
                x: v.pos_m[0] as f32,
                y: v.pos_m[1] as f32,
                z: v.pos_m[2] as f32,
                vx: v.vel_m_s[0] as f32,
                vy: v.vel_m_s[1] as f32,
                vz: v.vel_m_s[2] as f32,
            }),
            33 if position => {
                let (lat, lon, alt) = self.global();
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: self.boot_ms(),
                    lat,
                    lon,
                    alt,
                    relative_alt: (-v.pos_m[2] * 1000.0) as i32,
                    vx: (v.vel_m_s[0] * 100.0) as i16,
                    vy: (v.vel_m_s[1] * 100.0) as i16,
                    vz: (v.vel_m_s[2] * 100.0) as i16,
                    hdg: 0,
                })
            }
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: if !v.armed || v.on_ground() {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if v.mode == Mode::Land || v.vel_m_s[2] > 0.3 && v.alt_m() < 3.0 {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else if v.mode == Mode::Takeoff {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                },
            }),
            HOME_POSITION_ID if position => self.home_position(),
            AUTOPILOT_VERSION_ID => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                flight_sw_version: match self.cfg.autopilot {
                    Autopilot::Px4 => (1 << 24) | (15 << 16) | 0xFF,
                    Autopilot::Ardupilot => (4 << 24) | (5 << 16) | 0xFF,
                },
                uid: 0x504C_554D_4550_494C,
                ..Default::default()
            }),
            WIND_ID if self.cfg.autopilot == Autopilot::Ardupilot => {
                // ArduPilot reports the direction the wind comes from.
                let [wn, we] = self.estimated_wind_to_m_s();
                MavMessage::WIND(WIND_DATA {
                    direction: (we.atan2(wn).to_degrees() + 180.0).rem_euclid(360.0) as f32,
                    speed: wn.hypot(we) as f32,
                    speed_z: 0.0,
                })
            }
            WIND_COV_ID if self.cfg.autopilot == Autopilot::Px4 => {
                let [wn, we] = self.estimated_wind_to_m_s();
                MavMessage::WIND_COV(WIND_COV_DATA {
                    time_usec: (self.t_boot_s * 1e6) as u64,
                    wind_x: wn as f32,
                    wind_y: we as f32,
                    wind_z: 0.0,
                    var_horiz: (2.0 * self.cfg.wind_error_sd_m_s.powi(2)) as f32,
                    var_vert: 0.1,
                    wind_alt: (self.cfg.home.alt_amsl_m - v.pos_m[2]) as f32,
                    horiz_accuracy: 0.5,
                    vert_accuracy: 0.5,
                })
            }
            _ => return None,
        })
    }
}
