//! The hostile autopilot (`--hostile P`, fault `hostile=P`): a normal
//! flight with bad data mixed in while the companion flies the survey.
//! With probability `P` per simulation step one item of a kind drawn at
//! random is sent besides the normal traffic (never instead of it), drawn
//! from its own random stream, so the flight, the plume and the sensor's
//! readings are those of the same seed without it. What was sent is
//! counted by kind in [`HostileCounts`] ([`super::Snapshot::hostile`]).

use super::{AUTOPILOT_COMPONENT, World};
use crate::flavor::Autopilot;
use crate::wire::MavMessage;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavResult, NAMED_VALUE_FLOAT_DATA,
    WIND_COV_DATA, WIND_DATA,
};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// The items a hostile autopilot sent, by the kind of refusal each should
/// cause in the companion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostileCounts {
    /// LOCAL_POSITION_NED with NaN north and -inf down.
    pub position: u64,
    /// GLOBAL_POSITION_INT with latitude 100 degrees.
    pub global_position: u64,
    /// SYS_STATUS with 120% battery remaining.
    pub battery: u64,
    /// A wind estimate with a NaN speed (WIND) or NaN components (WIND_COV).
    pub wind: u64,
    /// GAS_HITS = -7.
    pub reading_negative: u64,
    /// GAS_HITS = 2147483647.
    pub reading_above_max: u64,
    /// GAS_HITS = NaN (NAMED_VALUE_FLOAT).
    pub reading_not_finite: u64,
    /// GAS_HITS = 2.5 (NAMED_VALUE_FLOAT).
    pub reading_not_integral: u64,
    /// GAS_HITS stamped 30 s before it was sent.
    pub reading_late: u64,
    /// A datagram of noise, of a frame cut in half, or of a frame with its
    /// CRC broken.
    pub junk_datagrams: u64,
    /// A COMMAND_ACK for a take-off nobody asked for.
    pub stray_acks: u64,
    /// A heartbeat from our system claiming the other flight stack, or
    /// from another system.
    pub foreign_heartbeats: u64,
}

const KINDS: usize = 14;

impl World {
    /// Whether hostile items go out now: armed, airborne above 3 m, in the
    /// companion's mode (the survey, not the take-off's command exchange).
    fn hostile_now(&self) -> bool {
        let v = &self.vehicle;
        v.armed && -v.pos_m[2] > 3.0 && v.mode == self.cfg.autopilot.external_control_mode()
    }

    /// One step of the hostile mode.
    pub(super) fn hostile_step(&mut self) {
        if self.hostile <= 0.0 || !self.hostile_now() {
            return;
        }
        if self.hostile_rng.random::<f64>() >= self.hostile {
            return;
        }
        let kind = self.hostile_rng.random_range(0..KINDS);
        let sys = self.cfg.system_id;
        let sensor = self.cfg.sensor.component_id;
        let name = self.cfg.sensor.name.clone();
        let now_ms = (self.t_s * 1000.0).round() as u32;
        let c = &mut self.hostile_sent;
        match kind {
            0 => {
                c.position += 1;
                let msg = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: now_ms,
                    x: f32::NAN,
                    y: 0.0,
                    z: f32::NEG_INFINITY,
                    ..Default::default()
                });
                self.out.push((AUTOPILOT_COMPONENT, None, msg));
            }
            1 => {
                c.global_position += 1;
                if let Some(MavMessage::GLOBAL_POSITION_INT(mut g)) = self.build(33) {
                    g.lat = 1_000_000_000;
                    self.out.push((AUTOPILOT_COMPONENT, None, MavMessage::GLOBAL_POSITION_INT(g)));
                }
            }
            2 => {
                c.battery += 1;
                if let Some(MavMessage::SYS_STATUS(mut s)) = self.build(1) {
                    s.battery_remaining = 120;
                    self.out.push((AUTOPILOT_COMPONENT, None, MavMessage::SYS_STATUS(s)));
                }
            }
            3 => {
                c.wind += 1;
                let msg = match self.cfg.autopilot {
                    Autopilot::Ardupilot => {
                        MavMessage::WIND(WIND_DATA { direction: 90.0, speed: f32::NAN, speed_z: 0.0 })
                    }
                    Autopilot::Px4 => MavMessage::WIND_COV(WIND_COV_DATA {
                        wind_x: f32::NAN,
                        wind_y: f32::NAN,
                        ..Default::default()
                    }),
                };
                self.out.push((AUTOPILOT_COMPONENT, None, msg));
            }
            4 => {
                c.reading_negative += 1;
                let msg = crate::messages::named_value_int(&name, self.t_s, -7);
                self.out.push((sensor, None, msg));
            }
            5 => {
                c.reading_above_max += 1;
                let msg = crate::messages::named_value_int(&name, self.t_s, i32::MAX);
                self.out.push((sensor, None, msg));
            }
            6 | 7 => {
                let value = if kind == 6 {
                    c.reading_not_finite += 1;
                    f32::NAN
                } else {
                    c.reading_not_integral += 1;
                    2.5
                };
                let msg = MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: now_ms,
                    value,
                    name: name.as_str().into(),
                });
                self.out.push((sensor, None, msg));
            }
            // A reading stamped 30 s before it was sent (from 40 s on, so
            // its stamp is one the sensor really had).
            8 if self.t_s >= 40.0 => {
                c.reading_late += 1;
                let msg = crate::messages::named_value_int(&name, self.t_s - 30.0, 1);
                self.out.push((sensor, None, msg));
            }
            8 => {}
            9 | 10 => self.hostile_bytes(kind == 9),
            11 => {
                c.stray_acks += 1;
                let msg = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_NAV_TAKEOFF,
                    result: MavResult::MAV_RESULT_DENIED,
                    ..Default::default()
                });
                self.out.push((AUTOPILOT_COMPONENT, None, msg));
            }
            _ => {
                c.foreign_heartbeats += 1;
                if let Some(MavMessage::HEARTBEAT(mut hb)) = self.build(0) {
                    if kind == 12 {
                        // Our system, claiming the other flight stack.
                        hb.autopilot = match self.cfg.autopilot {
                            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                            Autopilot::Ardupilot => MavAutopilot::MAV_AUTOPILOT_PX4,
                        };
                        self.out.push((AUTOPILOT_COMPONENT, None, MavMessage::HEARTBEAT(hb)));
                    } else {
                        // A second autopilot, another system id.
                        let other = sys.wrapping_add(100).max(1);
                        let bytes =
                            crate::wire::encode(other, AUTOPILOT_COMPONENT, 0, &MavMessage::HEARTBEAT(hb));
                        self.junk_out.push(bytes);
                    }
                }
            }
        }
    }

    /// A datagram of noise or of half a frame (`junk`), or a frame with a
    /// broken CRC.
    fn hostile_bytes(&mut self, junk: bool) {
        let frame = crate::wire::encode(
            self.cfg.system_id,
            AUTOPILOT_COMPONENT,
            0,
            &crate::messages::statustext(
                mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_DEBUG,
                "x",
            ),
        );
        self.hostile_sent.junk_datagrams += 1;
        let bytes = if !junk {
            let mut bad = frame;
            if let Some(last) = bad.last_mut() {
                *last ^= 0xFF;
            }
            bad
        } else if self.hostile_rng.random::<bool>() {
            frame[..frame.len() / 2].to_vec()
        } else {
            // Noise without a start-of-frame byte, so it holds no frame at all.
            let n = self.hostile_rng.random_range(1..64);
            (0..n)
                .map(|_| self.hostile_rng.random::<u8>())
                .map(|b| if b >= 0xFD { b - 3 } else { b })
                .collect()
        };
        self.junk_out.push(bytes);
    }
}
