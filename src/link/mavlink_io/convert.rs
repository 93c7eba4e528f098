//! Conversions between MAVLink messages and the daemon's typed messages:
//! the heartbeat we send, command ids and results, STATUSTEXT severities,
//! and the decoding of everything the daemon reads.

use super::super::{AckResult, CommandKind, Flavor, Inbound, Landed};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity,
    MavState, MavSysStatusSensor, MavType,
};

pub(super) fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        // Set flags explicitly: the default has the armed bit.
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

pub(super) fn severity_from(s: u8) -> MavSeverity {
    match s {
        0 => MavSeverity::MAV_SEVERITY_EMERGENCY,
        1 => MavSeverity::MAV_SEVERITY_ALERT,
        2 => MavSeverity::MAV_SEVERITY_CRITICAL,
        3 => MavSeverity::MAV_SEVERITY_ERROR,
        4 => MavSeverity::MAV_SEVERITY_WARNING,
        5 => MavSeverity::MAV_SEVERITY_NOTICE,
        6 => MavSeverity::MAV_SEVERITY_INFO,
        _ => MavSeverity::MAV_SEVERITY_DEBUG,
    }
}

pub(super) fn to_mav_cmd(c: CommandKind) -> MavCmd {
    match c {
        CommandKind::ArmDisarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        CommandKind::SetMode => MavCmd::MAV_CMD_DO_SET_MODE,
        CommandKind::Takeoff => MavCmd::MAV_CMD_NAV_TAKEOFF,
        CommandKind::Land => MavCmd::MAV_CMD_NAV_LAND,
        CommandKind::ReturnToLaunch => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        CommandKind::SetMessageInterval => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        CommandKind::RequestMessage => MavCmd::MAV_CMD_REQUEST_MESSAGE,
    }
}

fn from_mav_cmd(c: MavCmd) -> Option<CommandKind> {
    Some(match c {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => CommandKind::ArmDisarm,
        MavCmd::MAV_CMD_DO_SET_MODE => CommandKind::SetMode,
        MavCmd::MAV_CMD_NAV_TAKEOFF => CommandKind::Takeoff,
        MavCmd::MAV_CMD_NAV_LAND => CommandKind::Land,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => CommandKind::ReturnToLaunch,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => CommandKind::SetMessageInterval,
        MavCmd::MAV_CMD_REQUEST_MESSAGE => CommandKind::RequestMessage,
        _ => return None,
    })
}

fn ack_result(r: MavResult) -> AckResult {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => AckResult::Accepted,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => AckResult::TemporarilyRejected,
        MavResult::MAV_RESULT_DENIED => AckResult::Denied,
        MavResult::MAV_RESULT_UNSUPPORTED => AckResult::Unsupported,
        MavResult::MAV_RESULT_FAILED => AckResult::Failed,
        MavResult::MAV_RESULT_IN_PROGRESS => AckResult::InProgress,
        _ => AckResult::Other,
    }
}

fn text_of(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// Converts a received message to the daemon's view; `None` for messages
/// the daemon does not use or that are not for it.
pub(super) fn to_inbound(h: &MavHeader, msg: MavMessage, our_sys: u8, our_comp: u8) -> Option<Inbound> {
    let system_id = h.system_id as u8;
    Some(match msg {
        MavMessage::HEARTBEAT(hb) => {
            let flavor = match hb.autopilot {
                MavAutopilot::MAV_AUTOPILOT_PX4 => Flavor::Px4,
                MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Flavor::Ardupilot,
                MavAutopilot::MAV_AUTOPILOT_INVALID => return None,
                _ => Flavor::Other,
            };
            if matches!(hb.mavtype, MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER) {
                return None;
            }
            Inbound::Heartbeat {
                system_id,
                component_id: h.component_id,
                flavor,
                custom_mode: hb.custom_mode,
                armed: hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            }
        }
        MavMessage::LOCAL_POSITION_NED(p) => Inbound::LocalPosition {
            pos_m: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
            vel_m_s: [f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)],
        },
        MavMessage::GLOBAL_POSITION_INT(g) => Inbound::GlobalPosition {
            lat_deg: f64::from(g.lat) / 1e7,
            lon_deg: f64::from(g.lon) / 1e7,
            alt_amsl_m: f64::from(g.alt) / 1e3,
        },
        MavMessage::SYS_STATUS(s) => {
            let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            Inbound::Battery {
                // UINT16_MAX and -1 are the message's "unknown".
                battery: super::super::sanity::battery(
                    (s.voltage_battery != u16::MAX).then_some(f64::from(s.voltage_battery) / 1e3),
                    (s.battery_remaining != -1).then_some(f64::from(s.battery_remaining)),
                ),
                // PX4 1.15 sets only the health bit, once its checks pass;
                // ArduPilot marks the check present too.
                prearm_ok: if s.onboard_control_sensors_present.contains(prearm) {
                    Some(s.onboard_control_sensors_health.contains(prearm))
                } else {
                    s.onboard_control_sensors_health.contains(prearm).then_some(true)
                },
            }
        }
        // ArduPilot's WIND gives the direction the wind comes from.
        MavMessage::WIND(w) => {
            Inbound::Wind { from_deg: f64::from(w.direction), speed_m_s: f64::from(w.speed) }
        }
        // PX4's WIND_COV gives the wind's velocity, NED: where it blows to.
        MavMessage::WIND_COV(w) => {
            // Not finite: refused and counted by the link's sanity check.
            let (n, e) = (f64::from(w.wind_x), f64::from(w.wind_y));
            Inbound::Wind { from_deg: (-e).atan2(-n).to_degrees().rem_euclid(360.0), speed_m_s: n.hypot(e) }
        }
        MavMessage::EXTENDED_SYS_STATE(e) => Inbound::Landed(match e.landed_state {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND => Landed::OnGround,
            MavLandedState::MAV_LANDED_STATE_IN_AIR => Landed::InAir,
            MavLandedState::MAV_LANDED_STATE_TAKEOFF => Landed::Takeoff,
            MavLandedState::MAV_LANDED_STATE_LANDING => Landed::Landing,
            _ => Landed::Undefined,
        }),
        MavMessage::COMMAND_ACK(a) => {
            let for_us = (a.target_system == our_sys || a.target_system == 0)
                && (a.target_component == our_comp || a.target_component == 0);
            if !for_us {
                return None;
            }
            Inbound::CommandAck { command: from_mav_cmd(a.command)?, result: ack_result(a.result) }
        }
        MavMessage::NAMED_VALUE_INT(v) => Inbound::NamedValue {
            system_id,
            component_id: h.component_id,
            name: text_of(&v.name[..]),
            value: f64::from(v.value),
            time_boot_ms: v.time_boot_ms,
        },
        MavMessage::NAMED_VALUE_FLOAT(v) => Inbound::NamedValue {
            system_id,
            component_id: h.component_id,
            name: text_of(&v.name[..]),
            value: f64::from(v.value),
            time_boot_ms: v.time_boot_ms,
        },
        MavMessage::STATUSTEXT(t) => {
            Inbound::StatusText { severity: t.severity as u8, text: text_of(&t.text[..]) }
        }
        _ => return None,
    })
}
