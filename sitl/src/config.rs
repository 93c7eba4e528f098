//! The world's configuration.

use crate::endpoint::EndpointSpec;
use crate::faults::ScheduledFault;
use crate::flavor::{Autopilot, Mode};
use crate::plume::PlumeConfig;
use crate::vehicle::VehicleParams;

/// Where home is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, metres.
    pub alt_amsl_m: f64,
}

impl Default for Home {
    /// PX4 SITL's default home (Zurich).
    fn default() -> Self {
        Home { lat_deg: 47.397_742, lon_deg: 8.545_594, alt_amsl_m: 488.0 }
    }
}

/// The simulated gas sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Publish readings at all.
    pub enabled: bool,
    /// NAMED_VALUE_INT name (at most 10 characters).
    pub name: String,
    /// The sensor's MAVLink component id.
    pub component_id: u8,
    /// Sampling interval, simulated seconds.
    pub interval_s: f64,
    /// Also write each reading as a text line on a new pseudo-terminal
    /// (Unix), for the serial-sensor path.
    pub pty: bool,
    /// The PX4 personality republishes each reading as a NAMED_VALUE_FLOAT
    /// of the autopilot's own component, stamped with its boot clock, as
    /// real PX4 does with a NAMED_VALUE_INT it hears (measured against
    /// PX4 1.15.4 SITL; docs/flying.md). ArduPilot routes, never republishes.
    pub px4_relay: bool,
    /// Report a concentration (NAMED_VALUE_FLOAT `name`, ppm, at the
    /// concentration sensor's rate) instead of hit counts.
    pub concentration: Option<crate::concentration::ConcentrationConfig>,
}

impl Default for SensorConfig {
    fn default() -> Self {
        // 158: MAV_COMP_ID_PERIPHERAL.
        SensorConfig {
            enabled: true,
            name: "GAS_HITS".into(),
            component_id: 158,
            interval_s: 1.0,
            pty: false,
            px4_relay: true,
            concentration: None,
        }
    }
}

/// The battery model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryConfig {
    /// Flight time from full to empty at nominal drain, simulated seconds.
    pub capacity_s: f64,
    /// Below this fraction arming is refused.
    pub low_fraction: f64,
    /// Voltage when full, volts.
    pub full_v: f64,
    /// Voltage when empty, volts.
    pub empty_v: f64,
}

impl Default for BatteryConfig {
    /// A 4S pack and 20 minutes of hover.
    fn default() -> Self {
        BatteryConfig { capacity_s: 1200.0, low_fraction: 0.2, full_v: 16.8, empty_v: 13.2 }
    }
}

/// Everything the world needs to start.
#[derive(Debug, Clone)]
pub struct SitlConfig {
    /// PX4 or ArduPilot behaviour.
    pub autopilot: Autopilot,
    /// Endpoints to open (port 0 picks a free port).
    pub endpoints: Vec<EndpointSpec>,
    /// Simulated seconds per wall-clock second.
    pub speedup: f64,
    /// Simulation step, simulated seconds (the finest telemetry period).
    pub sim_dt_s: f64,
    /// The vehicle's MAVLink system id.
    pub system_id: u8,
    /// Home position.
    pub home: Home,
    /// Airframe limits.
    pub vehicle: VehicleParams,
    /// The true plume.
    pub plume: PlumeConfig,
    /// The gas sensor.
    pub sensor: SensorConfig,
    /// Battery.
    pub battery: BatteryConfig,
    /// Simulated seconds after boot before a position estimate exists.
    pub ekf_ready_s: f64,
    /// PX4: setpoint gap that ends OFFBOARD (COM_OF_LOSS_T), seconds.
    pub offboard_loss_s: f64,
    /// PX4: the mode OFFBOARD loss falls back to (Hold, Land or Rtl).
    pub offboard_loss_mode: Mode,
    /// Wind speed reported in the wind messages, m/s.
    pub wind_speed_m_s: f64,
    /// The autopilot's wind estimate is not the wind: its error, per axis
    /// (north, east), is an Ornstein-Uhlenbeck process of this standard
    /// deviation, m/s, and correlation time [`WIND_ERROR_TAU_S`] (0 = the
    /// true wind exactly). WIND_COV's `var_horiz` reports it.
    pub wind_error_sd_m_s: f64,
    /// Seed of every random draw (hits, noise, faults).
    pub seed: u64,
    /// The autopilot has been up this long when the world starts, simulated
    /// seconds: its boot clock (its telemetry's stamps, PX4's relay of the
    /// readings) runs that far ahead of the sensor's, as when a sensor is
    /// switched on once the autopilot is ready (PX4 SITL: about 38 s).
    pub uptime_s: f64,
    /// Seed of the plume alone (default: `seed`): vehicles of one fleet
    /// each run a world of their own, with one plume seed and one source
    /// in the world's frame, so they fly through the same puffs.
    pub plume_seed: Option<u64>,
    /// Faults to inject at given simulated times.
    pub faults: Vec<ScheduledFault>,
    /// Forward frames between peers (as mavlink-router or PX4's
    /// MAV_X_FORWARD does), so a ground station sees the companion's messages.
    pub forward: bool,
    /// MAVLink 2 signing key: frames out are signed, frames in must verify.
    pub signing_key: Option<[u8; 32]>,
}

/// Correlation time of the wind estimate's error, seconds (an EKF's wind
/// states wander over tens of seconds).
pub const WIND_ERROR_TAU_S: f64 = 30.0;

impl Default for SitlConfig {
    fn default() -> Self {
        SitlConfig {
            autopilot: Autopilot::Px4,
            endpoints: Vec::new(),
            speedup: 1.0,
            sim_dt_s: 0.02,
            system_id: 1,
            home: Home::default(),
            vehicle: VehicleParams::default(),
            plume: PlumeConfig::default(),
            sensor: SensorConfig::default(),
            battery: BatteryConfig::default(),
            ekf_ready_s: 3.0,
            offboard_loss_s: 1.0,
            offboard_loss_mode: Mode::Hold,
            wind_speed_m_s: 3.0,
            wind_error_sd_m_s: 0.3,
            seed: 1,
            uptime_s: 0.0,
            plume_seed: None,
            faults: Vec::new(),
            forward: true,
            signing_key: None,
        }
    }
}
