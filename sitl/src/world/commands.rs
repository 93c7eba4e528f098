//! How the simulated autopilot answers its peers: mode changes, arming,
//! take-off and the other commands, with the firmware's refusals.

use super::{AUTOPILOT_COMPONENT, Stream, World};
use crate::flavor::{Autopilot, Mode};
use crate::messages::{GLOBAL_POSITION_INT_ID, LOCAL_POSITION_NED_ID, WIND_ID};
use crate::wire::{Frame, MavMessage};
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavResult, MavSeverity, PositionTargetTypemask,
};
use rand::RngExt;

impl World {
    /// Handles one frame from a peer.
    pub fn handle(&mut self, frame: Frame) {
        if self.rebooting() {
            return;
        }
        let sys = self.cfg.system_id;
        let for_us = |ts: u8, tc: u8| (ts == sys || ts == 0) && (tc == AUTOPILOT_COMPONENT || tc == 0);
        match frame.msg {
            MavMessage::COMMAND_LONG(cmd) if for_us(cmd.target_system, cmd.target_component) => {
                let result = self.command(&cmd, frame.port);
                let ack =
                    crate::messages::command_ack(cmd.command, result, frame.system_id, frame.component_id);
                if self.ack_loss > 0.0 && self.fault_rng.random::<f64>() < self.ack_loss {
                    return;
                }
                let port = self.reply_port(frame.port);
                self.pending_acks.push((self.t_s + self.ack_delay_s, port, ack));
                self.release_acks();
            }
            // The legacy stream request MAVProxy and QGroundControl send to
            // ArduPilot; PX4 ignores it.
            #[allow(deprecated)]
            MavMessage::REQUEST_DATA_STREAM(r)
                if self.cfg.autopilot == Autopilot::Ardupilot
                    && (r.target_system == sys || r.target_system == 0) =>
            {
                let interval_s = if r.start_stop == 0 || r.req_message_rate == 0 {
                    0.0
                } else {
                    1.0 / f64::from(r.req_message_rate)
                };
                for &id in data_stream_messages(r.req_stream_id as u8) {
                    self.streams.insert((Some(frame.port), id), Stream { interval_s, next_s: self.t_boot_s });
                }
            }
            // Deprecated in MAVLink, but pymavlink and older tools still send it
            // and both firmwares accept it.
            #[allow(deprecated)]
            MavMessage::SET_MODE(m) if m.target_system == sys || m.target_system == 0 => {
                if let Some(mode) = self.cfg.autopilot.mode_from_custom(m.custom_mode) {
                    let _ = self.change_mode(mode);
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp)
                if for_us(sp.target_system, sp.target_component) =>
            {
                let position_ignored = sp.type_mask.intersects(
                    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
                );
                if sp.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED || position_ignored {
                    return;
                }
                self.sp_last_s = Some(self.t_s);
                match self.cfg.autopilot {
                    Autopilot::Px4 => {
                        self.vehicle.target_m = Some([f64::from(sp.x), f64::from(sp.y), f64::from(sp.z)]);
                    }
                    // ArduCopter: a position target on the ground replaces a
                    // pending take-off and never lifts off; the copter sits
                    // armed and disarms itself (measured on 4.5.7 SITL).
                    Autopilot::Ardupilot if self.vehicle.mode == Mode::Guided && self.vehicle.on_ground() => {
                        self.vehicle.target_m = None;
                    }
                    Autopilot::Ardupilot if self.vehicle.mode == Mode::Guided => {
                        self.vehicle.target_m = Some([f64::from(sp.x), f64::from(sp.y), f64::from(sp.z)]);
                    }
                    Autopilot::Ardupilot => {}
                }
            }
            _ => {}
        }
    }

    /// PX4 (`offboardCheck.cpp`): OFFBOARD is available while the last
    /// setpoint is younger than COM_OF_LOSS_T; one setpoint is enough.
    fn offboard_ready(&self) -> bool {
        self.sp_last_s.is_some_and(|t| self.t_s - t <= self.cfg.offboard_loss_s)
    }

    /// Switches mode if the firmware would.
    fn change_mode(&mut self, mode: Mode) -> MavResult {
        let needs_position = !matches!(mode, Mode::Stabilize | Mode::Land);
        if needs_position && !self.position_valid() {
            self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Mode change rejected: no position estimate");
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if mode == Mode::Offboard && !self.offboard_ready() {
            self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available");
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if mode == Mode::Takeoff && !self.vehicle.armed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if mode == Mode::Takeoff {
            let alt = self.cfg.vehicle.takeoff_alt_m;
            self.vehicle.start_takeoff(alt, false);
        }
        self.set_mode(mode);
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn arm(&mut self, arm: bool, force: bool) -> MavResult {
        let refuse = match self.cfg.autopilot {
            Autopilot::Px4 => MavResult::MAV_RESULT_DENIED,
            Autopilot::Ardupilot => MavResult::MAV_RESULT_FAILED,
        };
        if !arm {
            if !self.vehicle.on_ground() && !force {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Disarming denied: not landed");
                return refuse;
            }
            self.vehicle.set_armed(false);
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if self.vehicle.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let reason = if let Some(why) = self.prearm_failure() {
            Some(why)
        } else if self.cfg.autopilot == Autopilot::Ardupilot
            && !matches!(self.vehicle.mode, Mode::Guided | Mode::Hold | Mode::Stabilize)
        {
            Some("Arm: Mode not armable")
        } else {
            None
        };
        if let Some(r) = reason {
            self.text(MavSeverity::MAV_SEVERITY_CRITICAL, r);
            return refuse;
        }
        self.vehicle.set_armed(true);
        self.text(MavSeverity::MAV_SEVERITY_INFO, "Armed");
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Why the pre-arm checks fail now, if they do (SYS_STATUS reports the
    /// result, arming refuses with it).
    pub(crate) fn prearm_failure(&self) -> Option<&'static str> {
        if self.deny_arm {
            Some("Arming denied: safety check failed")
        } else if !self.position_valid() {
            Some(match self.cfg.autopilot {
                Autopilot::Px4 => "Arming denied: no valid position estimate",
                Autopilot::Ardupilot => "PreArm: Need Position Estimate",
            })
        } else if self.battery < self.cfg.battery.low_fraction {
            Some("Arming denied: battery low")
        } else {
            None
        }
    }

    fn command(&mut self, cmd: &COMMAND_LONG_DATA, port: usize) -> MavResult {
        match cmd.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.arm(cmd.param1 > 0.5, cmd.param2 as i32 == 21196),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if (cmd.param1 as u32) & 1 == 0 {
                    return MavResult::MAV_RESULT_DENIED;
                }
                match self.cfg.autopilot.requested_mode(cmd.param2 as u32, cmd.param3 as u32) {
                    Some(mode) => self.change_mode(mode),
                    None => MavResult::MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.takeoff(cmd.param7),
            MavCmd::MAV_CMD_NAV_LAND => self.change_mode(Mode::Land),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.change_mode(Mode::Rtl),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = cmd.param1 as u32;
                let key = (self.reply_port(port), id);
                // A message the firmware has, even if it cannot send it yet
                // (a position before the EKF has one), is accepted.
                if !self.streamable(id) {
                    return MavResult::MAV_RESULT_DENIED;
                }
                // -1 disables, 0 restores the default, else microseconds.
                let interval_s = if cmd.param2 < 0.0 {
                    0.0
                } else if cmd.param2 == 0.0 {
                    1.0
                } else {
                    f64::from(cmd.param2) / 1e6
                };
                self.streams.insert(key, Stream { interval_s, next_s: self.t_boot_s });
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => match self.build(cmd.param1 as u32) {
                Some(msg) => {
                    let to = self.reply_port(port);
                    self.out.push((AUTOPILOT_COMPONENT, to, msg));
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None => MavResult::MAV_RESULT_DENIED,
            },
            // Superseded by REQUEST_MESSAGE, still sent by MAVSDK and QGroundControl.
            #[allow(deprecated)]
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                if let Some(msg) = self.build(crate::messages::AUTOPILOT_VERSION_ID) {
                    let to = self.reply_port(port);
                    self.out.push((AUTOPILOT_COMPONENT, to, msg));
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    fn takeoff(&mut self, param7: f32) -> MavResult {
        if !self.vehicle.armed {
            return match self.cfg.autopilot {
                Autopilot::Px4 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                Autopilot::Ardupilot => MavResult::MAV_RESULT_FAILED,
            };
        }
        if !self.position_valid() {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        match self.cfg.autopilot {
            Autopilot::Px4 => {
                // PX4: param7 is an AMSL altitude; NaN means MIS_TAKEOFF_ALT.
                let alt = if param7.is_finite() {
                    f64::from(param7) - self.cfg.home.alt_amsl_m
                } else {
                    self.cfg.vehicle.takeoff_alt_m
                };
                self.vehicle.start_takeoff(alt, false);
            }
            Autopilot::Ardupilot => {
                // Only from the ground: a second NAV_TAKEOFF while climbing
                // or flying fails (measured on 4.5.7 SITL).
                if self.vehicle.mode != Mode::Guided || !self.vehicle.on_ground() {
                    return MavResult::MAV_RESULT_FAILED;
                }
                // ArduPilot: param7 is the altitude above home.
                self.vehicle.start_takeoff(f64::from(param7), true);
            }
        }
        MavResult::MAV_RESULT_ACCEPTED
    }
}

/// The messages of a REQUEST_DATA_STREAM group (MAV_DATA_STREAM), as
/// ArduPilot Copter assigns them, limited to what the mock builds.
fn data_stream_messages(stream_id: u8) -> &'static [u32] {
    match stream_id {
        0 => &[1, 30, LOCAL_POSITION_NED_ID, GLOBAL_POSITION_INT_ID, 245, WIND_ID],
        2 => &[1, 245],
        6 => &[LOCAL_POSITION_NED_ID, GLOBAL_POSITION_INT_ID],
        10 => &[30],
        12 => &[WIND_ID],
        _ => &[],
    }
}
