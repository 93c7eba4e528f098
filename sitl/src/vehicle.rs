//! The airframe: bounded point-mass kinematics and what each mode does with
//! it. Pure and stepped by the world's clock; knows nothing of MAVLink.
//!
//! Positions are local NED metres relative to home (`d` positive down, the
//! ground at `d = 0`).

use crate::flavor::Mode;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Kinematic limits and mode constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Horizontal speed limit, m/s.
    pub max_speed_m_s: f64,
    /// Acceleration limit per axis, m/s².
    pub max_accel_m_s2: f64,
    /// Climb rate limit, m/s.
    pub climb_m_s: f64,
    /// Descent rate limit, m/s.
    pub descent_m_s: f64,
    /// Position controller gain, 1/s.
    pub gain_per_s: f64,
    /// Hover error: the stationary standard deviation, per axis, of the
    /// position about the setpoint while airborne, m (a random walk pulled
    /// back by the position controller; real PX4 SITL hovers 0.3-0.7 m off).
    pub hover_sd_m: f64,
    /// PX4 AUTO.TAKEOFF altitude when NAV_TAKEOFF gives none (MIS_TAKEOFF_ALT), m.
    pub takeoff_alt_m: f64,
    /// Return altitude (PX4 RTL_RETURN_ALT, ArduPilot RTL_ALT), m above home.
    pub rtl_alt_m: f64,
    /// Disarm this long after touching down in LAND or RTL, s.
    pub disarm_after_land_s: f64,
    /// Disarm when armed on the ground without climbing this long, s.
    pub disarm_preflight_s: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            max_speed_m_s: 5.0,
            max_accel_m_s2: 3.0,
            climb_m_s: 2.5,
            descent_m_s: 1.5,
            gain_per_s: 1.0,
            hover_sd_m: 0.5,
            takeoff_alt_m: 2.5,
            rtl_alt_m: 30.0,
            disarm_after_land_s: 2.0,
            disarm_preflight_s: 10.0,
        }
    }
}

/// Something the airframe did during a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleEvent {
    /// Reached the takeoff altitude (PX4 AUTO.TAKEOFF then holds).
    TakeoffComplete,
    /// Touched down.
    Landed,
    /// Disarmed itself on the ground.
    AutoDisarmed,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// The airframe's state.
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: VehicleParams,
    /// Position, NED metres.
    pub pos_m: [f64; 3],
    /// Velocity, NED m/s.
    pub vel_m_s: [f64; 3],
    /// Armed.
    pub armed: bool,
    /// Flight mode.
    pub mode: Mode,
    /// Last external position target (OFFBOARD/GUIDED), NED metres.
    pub target_m: Option<[f64; 3]>,
    hold_m: [f64; 3],
    takeoff_alt_m: f64,
    rtl: RtlPhase,
    grounded_for_s: f64,
    last_accel: [f64; 3],
}

impl Vehicle {
    /// A disarmed vehicle on the ground at home in `mode`.
    pub fn new(params: VehicleParams, mode: Mode) -> Self {
        Vehicle {
            takeoff_alt_m: params.takeoff_alt_m,
            params,
            pos_m: [0.0; 3],
            vel_m_s: [0.0; 3],
            armed: false,
            mode,
            target_m: None,
            hold_m: [0.0; 3],
            rtl: RtlPhase::Climb,
            grounded_for_s: 0.0,
            last_accel: [0.0; 3],
        }
    }

    /// The kinematic parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// On the ground (within 10 cm, nearly still).
    pub fn on_ground(&self) -> bool {
        self.pos_m[2] > -0.1 && self.vel_m_s[2].abs() < 0.3
    }

    /// Altitude above home, metres.
    pub fn alt_m(&self) -> f64 {
        -self.pos_m[2]
    }

    /// Switches mode, capturing the hold point where the mode holds.
    pub fn set_mode(&mut self, mode: Mode) {
        if mode != self.mode {
            self.hold_m = self.pos_m;
            self.rtl = RtlPhase::Climb;
        }
        self.mode = mode;
    }

    /// Starts a climb to `alt_m` above home from here (PX4 AUTO.TAKEOFF, or
    /// ArduPilot GUIDED takeoff, which then keeps the point as its target).
    pub fn start_takeoff(&mut self, alt_m: f64, guided: bool) {
        self.takeoff_alt_m = alt_m.max(0.5);
        let point = [self.pos_m[0], self.pos_m[1], -self.takeoff_alt_m];
        if guided {
            self.target_m = Some(point);
        } else {
            self.set_mode(Mode::Takeoff);
            self.hold_m = [self.pos_m[0], self.pos_m[1], self.pos_m[2]];
        }
    }

    /// Arms or disarms.
    pub fn set_armed(&mut self, armed: bool) {
        self.armed = armed;
        self.grounded_for_s = 0.0;
        if armed {
            self.hold_m = self.pos_m;
        } else {
            // A position target does not outlive the flight: armed again in
            // GUIDED, the copter waits on the ground for its take-off.
            self.target_m = None;
        }
    }

    fn control_target(&mut self) -> [f64; 3] {
        let p = self.pos_m;
        match self.mode {
            Mode::Posctl | Mode::Stabilize | Mode::Hold => self.hold_m,
            Mode::Offboard | Mode::Guided => self.target_m.unwrap_or(self.hold_m),
            Mode::Takeoff => [self.hold_m[0], self.hold_m[1], -self.takeoff_alt_m],
            Mode::Land => [p[0], p[1], 1.0],
            Mode::Rtl => {
                let alt = self.params.rtl_alt_m.max(self.hold_m[2].abs().min(1e4));
                match self.rtl {
                    RtlPhase::Climb => {
                        if self.alt_m() >= alt - 0.5 {
                            self.rtl = RtlPhase::Return;
                        }
                        [p[0], p[1], -alt]
                    }
                    RtlPhase::Return => {
                        if p[0].hypot(p[1]) < 1.0 {
                            self.rtl = RtlPhase::Descend;
                        }
                        [0.0, 0.0, -alt]
                    }
                    RtlPhase::Descend => [0.0, 0.0, 1.0],
                }
            }
        }
    }

    /// Advances the airframe by `dt_s`; `rng` drives the hover noise.
    pub fn step(&mut self, dt_s: f64, rng: &mut impl Rng) -> Vec<VehicleEvent> {
        let mut events = Vec::new();
        if !self.armed {
            self.vel_m_s = [0.0; 3];
            self.pos_m[2] = 0.0;
            self.last_accel = [0.0; 3];
            return events;
        }
        let was_airborne = !self.on_ground();
        let target = self.control_target();
        let prm = &self.params;
        let k = prm.gain_per_s;
        let mut want = [(target[0] - self.pos_m[0]) * k, (target[1] - self.pos_m[1]) * k, 0.0];
        let h = want[0].hypot(want[1]);
        if h > prm.max_speed_m_s {
            want[0] *= prm.max_speed_m_s / h;
            want[1] *= prm.max_speed_m_s / h;
        }
        let descent = if matches!(self.mode, Mode::Land) || self.rtl == RtlPhase::Descend {
            prm.descent_m_s.min(if self.alt_m() < 3.0 { 0.7 } else { prm.descent_m_s })
        } else {
            prm.descent_m_s
        };
        want[2] = ((target[2] - self.pos_m[2]) * k).clamp(-prm.climb_m_s, descent);
        if matches!(self.mode, Mode::Land) || (self.mode == Mode::Rtl && self.rtl == RtlPhase::Descend) {
            want[2] = descent;
        }
        let dv_max = prm.max_accel_m_s2 * dt_s;
        for (axis, w) in want.iter().enumerate() {
            let dv = (w - self.vel_m_s[axis]).clamp(-dv_max, dv_max);
            self.last_accel[axis] = dv / dt_s.max(1e-9);
            self.vel_m_s[axis] += dv;
            self.pos_m[axis] += self.vel_m_s[axis] * dt_s;
        }
        if self.alt_m() > 0.2 && prm.hover_sd_m > 0.0 {
            // An Ornstein-Uhlenbeck error with rate `gain`: increments of
            // sd * sqrt(2 gain dt) keep its stationary spread at sd.
            let s = prm.hover_sd_m * (2.0 * prm.gain_per_s * dt_s).sqrt();
            // Height holds about three times tighter than position.
            for (axis, scale) in [1.0, 1.0, 0.3].into_iter().enumerate() {
                self.pos_m[axis] += scale * s * gauss(rng);
            }
        }
        if self.pos_m[2] >= 0.0 {
            self.pos_m[2] = 0.0;
            self.vel_m_s[2] = self.vel_m_s[2].min(0.0);
        }
        let grounded = self.on_ground() && target[2] > -0.5;
        if grounded {
            if was_airborne {
                events.push(VehicleEvent::Landed);
            }
            self.vel_m_s[0] = 0.0;
            self.vel_m_s[1] = 0.0;
            self.grounded_for_s += dt_s;
            let landing = matches!(self.mode, Mode::Land | Mode::Rtl);
            let limit =
                if landing { self.params.disarm_after_land_s } else { self.params.disarm_preflight_s };
            if self.grounded_for_s >= limit {
                self.set_armed(false);
                events.push(VehicleEvent::AutoDisarmed);
            }
        } else {
            self.grounded_for_s = 0.0;
        }
        if self.mode == Mode::Takeoff && (self.alt_m() - self.takeoff_alt_m).abs() < 0.3 {
            self.set_mode(Mode::Hold);
            events.push(VehicleEvent::TakeoffComplete);
        }
        events
    }

    /// Roll and pitch (radians) implied by the last horizontal acceleration.
    pub fn tilt_rad(&self) -> (f64, f64) {
        let g = 9.81;
        let (an, ae) = (self.last_accel[0], self.last_accel[1]);
        ((ae / g).atan(), (-an / g).atan())
    }
}

/// A standard normal draw (Box-Muller), for the world's noises.
pub(crate) fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn run(v: &mut Vehicle, seconds: f64) -> Vec<VehicleEvent> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut all = Vec::new();
        for _ in 0..(seconds / 0.02) as usize {
            all.extend(v.step(0.02, &mut rng));
        }
        all
    }

    #[test]
    fn takeoff_then_hold_then_land() {
        let mut v = Vehicle::new(VehicleParams::default(), Mode::Posctl);
        v.set_armed(true);
        v.start_takeoff(10.0, false);
        let ev = run(&mut v, 15.0);
        assert!(ev.contains(&VehicleEvent::TakeoffComplete));
        assert_eq!(v.mode, Mode::Hold);
        // Hold keeps where the climb ended, give or take the hover error.
        assert!((v.alt_m() - 10.0).abs() < 1.0, "alt {}", v.alt_m());
        v.set_mode(Mode::Land);
        let ev = run(&mut v, 20.0);
        assert!(ev.contains(&VehicleEvent::Landed) && ev.contains(&VehicleEvent::AutoDisarmed));
        assert!(!v.armed && v.on_ground());
    }

    #[test]
    fn guided_target_is_reached_within_speed_limits() {
        // The controller alone: no hover error.
        let params = VehicleParams { hover_sd_m: 0.0, ..VehicleParams::default() };
        let mut v = Vehicle::new(params, Mode::Guided);
        v.set_armed(true);
        v.target_m = Some([30.0, -40.0, -10.0]);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
        for _ in 0..2000 {
            v.step(0.02, &mut rng);
            assert!(v.vel_m_s[0].hypot(v.vel_m_s[1]) <= 5.0 + 1e-9);
        }
        let err = (v.pos_m[0] - 30.0).hypot(v.pos_m[1] + 40.0);
        assert!(err < 0.5, "error {err}");
    }

    #[test]
    fn rtl_comes_home_and_disarms() {
        let mut v = Vehicle::new(VehicleParams::default(), Mode::Guided);
        v.set_armed(true);
        v.target_m = Some([40.0, 10.0, -10.0]);
        run(&mut v, 20.0);
        v.set_mode(Mode::Rtl);
        run(&mut v, 90.0);
        assert!(!v.armed && v.pos_m[0].hypot(v.pos_m[1]) < 1.5, "{:?}", v.pos_m);
    }

    #[test]
    fn preflight_auto_disarm() {
        let mut v = Vehicle::new(VehicleParams::default(), Mode::Posctl);
        v.set_armed(true);
        let ev = run(&mut v, 11.0);
        assert!(ev.contains(&VehicleEvent::AutoDisarmed) && !v.armed);
    }
}
