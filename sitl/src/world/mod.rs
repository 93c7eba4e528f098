//! The world: one vehicle, its autopilot's rules, the plume and the sensor,
//! advanced by a simulated clock. Pure logic: frames in, frames out; the
//! async driver in `lib.rs` owns the sockets and the clock.

mod commands;
mod hostile;

pub use hostile::HostileCounts;

use crate::config::SitlConfig;
use crate::faults::{FaultEvent, LinkFaults, ScheduledFault};
use crate::flavor::{Autopilot, Mode};
use crate::plume::WorldPlume;
use crate::vehicle::{Vehicle, VehicleEvent};
use crate::wire::MavMessage;
use mavlink::dialects::ardupilotmega::MavSeverity;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The autopilot's component id.
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// One sample of the ground-truth track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackPoint {
    /// Simulated seconds since the world started.
    pub t_s: f64,
    /// North of home, metres.
    pub north_m: f64,
    /// East of home, metres.
    pub east_m: f64,
    /// Altitude above home, metres.
    pub alt_m: f64,
    /// Armed.
    pub armed: bool,
    /// Flight mode.
    pub mode: Mode,
}

/// The world's state as tests and the demo see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Simulated seconds since the world started.
    pub t_s: f64,
    /// Position, local NED metres.
    pub pos_m: [f64; 3],
    /// Armed.
    pub armed: bool,
    /// Flight mode.
    pub mode: Mode,
    /// On the ground.
    pub on_ground: bool,
    /// Battery charge, fraction.
    pub battery: f64,
    /// A position estimate exists.
    pub position_valid: bool,
    /// The autopilot is rebooting (silent).
    pub rebooting: bool,
    /// Sensor readings published so far.
    pub readings: u64,
    /// What the hostile mode sent so far.
    pub hostile: HostileCounts,
}

struct Stream {
    interval_s: f64,
    next_s: f64,
}

/// The simulated vehicle, autopilot and plume.
pub struct World {
    pub(crate) cfg: SitlConfig,
    pub(crate) vehicle: Vehicle,
    pub(crate) plume: WorldPlume,
    /// Simulated seconds since the autopilot (re)booted.
    pub(crate) t_boot_s: f64,
    /// Simulated seconds since the world started.
    pub(crate) t_s: f64,
    rng: Pcg64,
    sensor_rng: Pcg64,
    fault_rng: Pcg64,
    wind_rng: Pcg64,
    /// The wind estimate's error now, north and east, m/s.
    pub(crate) wind_error_m_s: [f64; 2],
    /// Telemetry streams by (port, message id): port `None` streams to every
    /// endpoint (PX4's default streams), `Some(p)` only to endpoint `p`
    /// (ArduPilot's are per serial port, and only once asked for).
    streams: BTreeMap<(Option<usize>, u32), Stream>,
    sp_last_s: Option<f64>,
    pub(crate) battery: f64,
    drain: f64,
    link: LinkFaults,
    ack_loss: f64,
    ack_delay_s: f64,
    deny_arm: bool,
    blackout_until: f64,
    reboot_until: f64,
    position_lost_until: f64,
    /// Until then LOCAL_POSITION_NED carries NaN and -inf (the nan-position fault).
    pub(crate) nan_position_until: f64,
    sensor_silent_until: f64,
    /// The sensor-delay fault: bursts this far apart (0: none).
    sensor_delay_s: f64,
    /// Readings held by the sensor-delay fault, and when the next burst goes.
    held_readings: Vec<MavMessage>,
    next_burst_s: f64,
    pending_acks: Vec<(f64, Option<usize>, MavMessage)>,
    out: Vec<(u8, Option<usize>, MavMessage)>,
    sensor_window_s: f64,
    sensor_mu_dt: f64,
    /// `sensor.concentration`: the sensor that reports ppm instead.
    concentration: Option<crate::concentration::ConcentrationSensor>,
    pub(crate) readings: u64,
    /// Readings not yet written to the pseudo-terminal.
    pub(crate) new_readings: Vec<f64>,
    schedule: Vec<ScheduledFault>,
    pub(crate) track: Vec<TrackPoint>,
    track_next_s: f64,
    low_battery_warned: bool,
    junk: f64,
    /// Raw junk bytes to send (the junk and hostile faults).
    pub(crate) junk_out: Vec<Vec<u8>>,
    /// Probability per step of a hostile item (the hostile fault).
    hostile: f64,
    hostile_rng: Pcg64,
    hostile_sent: HostileCounts,
}

impl World {
    /// A world at boot: vehicle disarmed at home.
    pub fn new(cfg: SitlConfig) -> Self {
        let mut schedule = cfg.faults.clone();
        schedule.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let seed = cfg.seed;
        let mut w = World {
            vehicle: Vehicle::new(cfg.vehicle.clone(), cfg.autopilot.boot_mode()),
            plume: WorldPlume::new(
                cfg.plume.clone(),
                cfg.sensor.interval_s,
                cfg.plume_seed.unwrap_or(seed) ^ 0x44,
            ),
            t_boot_s: cfg.uptime_s,
            t_s: 0.0,
            rng: Pcg64::seed_from_u64(seed ^ 0x11),
            sensor_rng: Pcg64::seed_from_u64(seed ^ 0x22),
            fault_rng: Pcg64::seed_from_u64(seed ^ 0x33),
            wind_rng: Pcg64::seed_from_u64(seed ^ 0x55),
            wind_error_m_s: [0.0; 2],
            streams: BTreeMap::new(),
            sp_last_s: None,
            battery: 1.0,
            drain: 1.0,
            link: LinkFaults::default(),
            ack_loss: 0.0,
            ack_delay_s: 0.0,
            deny_arm: false,
            blackout_until: 0.0,
            reboot_until: 0.0,
            position_lost_until: 0.0,
            nan_position_until: 0.0,
            sensor_silent_until: 0.0,
            sensor_delay_s: 0.0,
            held_readings: Vec::new(),
            next_burst_s: 0.0,
            pending_acks: Vec::new(),
            out: Vec::new(),
            sensor_window_s: 0.0,
            sensor_mu_dt: 0.0,
            concentration: cfg
                .sensor
                .concentration
                .clone()
                .map(crate::concentration::ConcentrationSensor::new),
            readings: 0,
            new_readings: Vec::new(),
            schedule,
            track: Vec::new(),
            track_next_s: 0.0,
            low_battery_warned: false,
            junk: 0.0,
            junk_out: Vec::new(),
            hostile: 0.0,
            hostile_rng: Pcg64::seed_from_u64(seed ^ 0x66),
            hostile_sent: HostileCounts::default(),
            cfg,
        };
        w.reset_streams();
        w.step_wind_error(0.0);
        w
    }

    /// The streams after boot. PX4 streams its defaults on every link;
    /// ArduPilot Copter with stock parameters (`SRn_*` zero) sends only its
    /// heartbeat until a port asks (measured against ArduCopter 4.5.7 SITL).
    fn reset_streams(&mut self) {
        self.streams.clear();
        let defaults: &[(u32, f64)] = match self.cfg.autopilot {
            Autopilot::Px4 => &[
                (0, 1.0),
                (1, 0.5),
                (30, 0.1),
                (32, 0.1),
                (33, 0.2),
                (245, 1.0),
                (242, 5.0),
                (crate::messages::WIND_COV_ID, 1.0),
            ],
            Autopilot::Ardupilot => &[(0, 1.0)],
        };
        for &(id, interval_s) in defaults {
            self.streams.insert((None, id), Stream { interval_s, next_s: 0.0 });
        }
    }

    /// The port a stream request or a reply belongs to: ArduPilot answers
    /// and streams per serial port, PX4 (as modelled) on every link.
    pub(crate) fn reply_port(&self, port: usize) -> Option<usize> {
        match self.cfg.autopilot {
            Autopilot::Px4 => None,
            Autopilot::Ardupilot => Some(port),
        }
    }

    /// The autopilot is rebooting.
    pub fn rebooting(&self) -> bool {
        self.t_s < self.reboot_until
    }

    /// A position estimate exists.
    pub fn position_valid(&self) -> bool {
        !self.rebooting() && self.t_boot_s >= self.cfg.ekf_ready_s && self.t_s >= self.position_lost_until
    }

    /// What the endpoints must apply now.
    pub fn link_faults(&self) -> LinkFaults {
        LinkFaults { blackout: self.link.blackout || self.t_s < self.blackout_until, ..self.link }
    }

    /// The state as a snapshot.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            t_s: self.t_s,
            pos_m: self.vehicle.pos_m,
            armed: self.vehicle.armed,
            mode: self.vehicle.mode,
            on_ground: self.vehicle.on_ground(),
            battery: self.battery,
            position_valid: self.position_valid(),
            rebooting: self.rebooting(),
            readings: self.readings,
            hostile: self.hostile_sent,
        }
    }

    /// Frames to send since the last call: `(component id, only to this
    /// endpoint or to all, message)`.
    pub fn take_outgoing(&mut self) -> Vec<(u8, Option<usize>, MavMessage)> {
        let rebooting = self.rebooting();
        let mut out = std::mem::take(&mut self.out);
        if rebooting {
            out.retain(|(comp, _, _)| *comp != AUTOPILOT_COMPONENT);
        }
        out
    }

    pub(crate) fn text(&mut self, severity: MavSeverity, text: &str) {
        let msg = crate::messages::statustext(severity, text);
        self.out.push((AUTOPILOT_COMPONENT, None, msg));
    }

    fn set_mode(&mut self, mode: Mode) {
        if self.vehicle.mode != mode {
            self.vehicle.set_mode(mode);
            if mode == self.cfg.autopilot.external_control_mode() {
                // A fresh OFFBOARD/GUIDED entry starts from the current point.
                self.vehicle.target_m = self.vehicle.target_m.or(Some(self.vehicle.pos_m));
            }
        }
    }

    /// Applies a fault now.
    pub fn apply_fault(&mut self, event: FaultEvent) {
        tracing::info!(t_s = self.t_s, ?event, "fault");
        match event {
            FaultEvent::LossIn(p) => self.link.loss_in = p,
            FaultEvent::LossOut(p) => self.link.loss_out = p,
            FaultEvent::Loss(p) => {
                self.link.loss_in = p;
                self.link.loss_out = p;
            }
            FaultEvent::Latency(s) => self.link.latency_s = s,
            FaultEvent::AckLoss(p) => self.ack_loss = p,
            FaultEvent::AckDelay(s) => self.ack_delay_s = s,
            FaultEvent::DenyArm(b) => self.deny_arm = b,
            FaultEvent::BatteryDrain(f) => self.drain = f,
            FaultEvent::Battery(f) => self.battery = f,
            FaultEvent::Blackout(d) => self.blackout_until = self.t_s + d,
            FaultEvent::Reboot(d) => {
                self.reboot_until = self.t_s + d;
                // The airframe holds while the autopilot is down.
                self.vehicle.set_mode(Mode::Hold);
            }
            FaultEvent::LosePosition(d) => self.position_lost_until = self.t_s + d,
            FaultEvent::NanPosition(d) => self.nan_position_until = self.t_s + d,
            FaultEvent::SensorSilence(d) => self.sensor_silent_until = self.t_s + d,
            FaultEvent::SensorDelay(d) => {
                self.sensor_delay_s = d;
                self.next_burst_s = self.t_s + d;
            }
            FaultEvent::Junk(p) => self.junk = p,
            FaultEvent::Hostile(p) => self.hostile = p,
            FaultEvent::Push(north_m) => {
                self.vehicle.pos_m[0] += north_m;
                // Position modes hold the new place, as after an estimator reset.
                let mode = self.vehicle.mode;
                self.vehicle.set_mode(Mode::Hold);
                self.vehicle.set_mode(mode);
            }
            FaultEvent::Takeover => {
                let mode = self.cfg.autopilot.takeover_mode();
                self.set_mode(mode);
                self.text(MavSeverity::MAV_SEVERITY_WARNING, "Pilot took over: mode switched by RC");
            }
        }
    }

    /// Advances the wind estimate's error by `dt_s` (an exact
    /// Ornstein-Uhlenbeck step; `keep = 0` draws from its stationary law).
    fn step_wind_error(&mut self, keep: f64) {
        let sd = self.cfg.wind_error_sd_m_s;
        if sd <= 0.0 {
            return;
        }
        let fresh = sd * (1.0 - keep * keep).sqrt();
        for e in &mut self.wind_error_m_s {
            *e = keep * *e + fresh * crate::vehicle::gauss(&mut self.wind_rng);
        }
    }

    /// Advances the world by `dt_s` simulated seconds.
    pub fn step(&mut self, dt_s: f64) {
        let was_rebooting = self.rebooting();
        self.t_s += dt_s;
        self.t_boot_s += dt_s;
        while self.schedule.first().is_some_and(|f| f.at_s <= self.t_s) {
            let f = self.schedule.remove(0);
            self.apply_fault(f.event);
        }
        if was_rebooting && !self.rebooting() {
            self.after_reboot();
        }
        if !self.rebooting() {
            self.autopilot_rules();
        }
        self.step_wind_error((-dt_s / crate::config::WIND_ERROR_TAU_S).exp());
        for event in self.vehicle.step(dt_s, &mut self.rng) {
            match event {
                VehicleEvent::TakeoffComplete => {
                    self.text(MavSeverity::MAV_SEVERITY_INFO, "Takeoff complete")
                }
                VehicleEvent::Landed => self.text(MavSeverity::MAV_SEVERITY_INFO, "Landing detected"),
                VehicleEvent::AutoDisarmed => {
                    self.text(MavSeverity::MAV_SEVERITY_INFO, "Disarmed by auto disarm")
                }
            }
        }
        if self.vehicle.armed {
            self.battery = (self.battery - dt_s * self.drain / self.cfg.battery.capacity_s).max(0.0);
        }
        self.sense(dt_s);
        if !self.rebooting() {
            self.telemetry();
        }
        self.release_acks();
        if self.junk > 0.0 && self.fault_rng.random::<f64>() < self.junk {
            self.make_junk();
        }
        self.hostile_step();
        if self.t_s >= self.track_next_s {
            self.track_next_s = self.t_s + 0.1;
            self.record_track();
        }
    }

    fn make_junk(&mut self) {
        let mut noise = vec![0u8; 24];
        for b in &mut noise {
            *b = self.fault_rng.random();
        }
        // A real frame with its CRC broken, and one cut short.
        let hb = crate::wire::encode(
            self.cfg.system_id,
            AUTOPILOT_COMPONENT,
            0,
            &self
                .build(0)
                .unwrap_or_else(|| crate::messages::statustext(MavSeverity::MAV_SEVERITY_DEBUG, "junk")),
        );
        let mut bad_crc = hb.clone();
        if let Some(last) = bad_crc.last_mut() {
            *last ^= 0xFF;
        }
        let truncated = hb[..hb.len() / 2].to_vec();
        // MAVLink 2 frame of message id 0xFFFFFF (not in any dialect), 4-byte payload.
        let mut unknown = vec![0xFD, 4, 0, 0, 0, self.cfg.system_id, AUTOPILOT_COMPONENT, 0xFF, 0xFF, 0xFF];
        unknown.extend_from_slice(&[1, 2, 3, 4, 0x12, 0x34]);
        self.junk_out.extend([noise, bad_crc, truncated, unknown]);
    }

    /// Appends the current state to the ground-truth track.
    pub(crate) fn record_track(&mut self) {
        let p = self.vehicle.pos_m;
        self.track.push(TrackPoint {
            t_s: self.t_s,
            north_m: p[0],
            east_m: p[1],
            alt_m: -p[2],
            armed: self.vehicle.armed,
            mode: self.vehicle.mode,
        });
    }

    fn after_reboot(&mut self) {
        self.t_boot_s = 0.0;
        self.reset_streams();
        self.sp_last_s = None;
        let mode = if self.vehicle.on_ground() { self.cfg.autopilot.boot_mode() } else { Mode::Hold };
        self.vehicle.set_mode(mode);
        self.vehicle.target_m = None;
        self.text(MavSeverity::MAV_SEVERITY_WARNING, "Autopilot rebooted");
    }

    /// Failsafes the firmware itself applies.
    fn autopilot_rules(&mut self) {
        let airborne = self.vehicle.armed && !self.vehicle.on_ground();
        let mode = self.vehicle.mode;
        // Without a position estimate, position modes land.
        if airborne && !self.position_valid() && !matches!(mode, Mode::Land) {
            self.set_mode(Mode::Land);
            self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: position estimate lost, landing");
        }
        // PX4: OFFBOARD needs the setpoint stream.
        if self.cfg.autopilot == Autopilot::Px4 && self.vehicle.mode == Mode::Offboard {
            let age = self.sp_last_s.map_or(f64::INFINITY, |t| self.t_s - t);
            if age > self.cfg.offboard_loss_s {
                let fallback = if airborne { self.cfg.offboard_loss_mode } else { Mode::Posctl };
                self.set_mode(fallback);
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: offboard control lost");
            }
        }
        if self.vehicle.armed && self.battery < self.cfg.battery.low_fraction && !self.low_battery_warned {
            self.low_battery_warned = true;
            self.text(MavSeverity::MAV_SEVERITY_WARNING, "Low battery");
        }
        if airborne && self.battery < 0.05 && mode != Mode::Land {
            self.set_mode(Mode::Land);
            self.text(MavSeverity::MAV_SEVERITY_EMERGENCY, "Battery critical: landing");
        }
    }

    fn sense(&mut self, dt_s: f64) {
        self.plume.step(dt_s);
        if !self.cfg.sensor.enabled {
            return;
        }
        let p = self.vehicle.pos_m;
        let mu = self.plume.rate(p[0], p[1]);
        if let Some(c) = &mut self.concentration {
            // Whiffs at the plume's hit rate (or a field's ppm), a sample at
            // the sensor's own rate.
            if let Some(ppm) = c.step(dt_s, self.plume.air(p[0], p[1]), &mut self.sensor_rng)
                && self.t_s >= self.sensor_silent_until
            {
                let msg = crate::messages::named_value_float(&self.cfg.sensor.name, self.t_s, ppm as f32);
                self.publish(msg, ppm);
            }
        } else {
            self.sensor_mu_dt += if mu.is_finite() { mu * dt_s } else { f64::INFINITY };
            self.sensor_window_s += dt_s;
        }
        if self.concentration.is_none() && self.sensor_window_s + 1e-9 >= self.cfg.sensor.interval_s {
            let mean = self.sensor_mu_dt / self.sensor_window_s;
            self.sensor_window_s = 0.0;
            self.sensor_mu_dt = 0.0;
            let hits = self.plume.sample(mean, &mut self.sensor_rng);
            if self.t_s >= self.sensor_silent_until {
                let msg = crate::messages::named_value_int(&self.cfg.sensor.name, self.t_s, hits as i32);
                self.publish(msg, f64::from(hits));
            }
        }
        // After this step's reading: a burst carries one reading just taken.
        self.release_readings();
    }

    /// A reading `msg` (its value `value` for the pseudo-terminal) leaves
    /// the sensor: now, or with the next burst under the sensor-delay fault.
    fn publish(&mut self, msg: MavMessage, value: f64) {
        self.readings += 1;
        if self.cfg.sensor.pty {
            self.new_readings.push(value);
        }
        if self.sensor_delay_s > 0.0 {
            self.held_readings.push(msg);
        } else {
            self.deliver_reading(msg);
        }
    }

    /// A reading reaches the autopilot's links: PX4 sends its own copy
    /// first (its NAMED_VALUE_FLOAT stream runs ahead of the forwarding),
    /// stamped with its boot clock.
    fn deliver_reading(&mut self, msg: MavMessage) {
        if self.cfg.autopilot == Autopilot::Px4
            && self.cfg.sensor.px4_relay
            && let MavMessage::NAMED_VALUE_INT(v) = &msg
        {
            let copy =
                MavMessage::NAMED_VALUE_FLOAT(mavlink::dialects::ardupilotmega::NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: (self.t_boot_s * 1000.0).round() as u32,
                    value: v.value as f32,
                    name: v.name,
                });
            self.out.push((AUTOPILOT_COMPONENT, None, copy));
        }
        self.out.push((self.cfg.sensor.component_id, None, msg));
    }

    /// The sensor-delay fault lets its held readings through in a burst.
    fn release_readings(&mut self) {
        let ended = self.sensor_delay_s <= 0.0 && !self.held_readings.is_empty();
        if ended || (self.sensor_delay_s > 0.0 && self.t_s >= self.next_burst_s) {
            self.next_burst_s = self.t_s + self.sensor_delay_s;
            for msg in std::mem::take(&mut self.held_readings) {
                self.deliver_reading(msg);
            }
        }
    }

    fn telemetry(&mut self) {
        let due: Vec<(Option<usize>, u32)> = self
            .streams
            .iter()
            .filter(|(_, s)| s.interval_s > 0.0 && self.t_boot_s >= s.next_s)
            .map(|(&key, _)| key)
            .collect();
        for key in due {
            if let Some(s) = self.streams.get_mut(&key) {
                s.next_s = self.t_boot_s + s.interval_s;
            }
            if let Some(msg) = self.build(key.1) {
                self.out.push((AUTOPILOT_COMPONENT, key.0, msg));
            }
        }
    }

    fn release_acks(&mut self) {
        let now = self.t_s;
        let (due, keep): (Vec<_>, Vec<_>) =
            std::mem::take(&mut self.pending_acks).into_iter().partition(|(t, _, _)| *t <= now);
        self.pending_acks = keep;
        for (_, port, msg) in due {
            self.out.push((AUTOPILOT_COMPONENT, port, msg));
        }
    }
}

#[cfg(test)]
mod tests;
