//! A config file as the daemon reads it: the core's `[model]`, `[belief]`
//! and `[world]` tables and the flight daemon's `[link]`, `[sensor]`,
//! `[survey]` and `[log]`. The flight sections live here, beside the
//! mission, so that the model, belief, policies and evaluator know nothing
//! of links or missions. Absent keys take the defaults below; present but
//! invalid values are errors that name the key and the value.

use crate::config::{BeliefConfig, ConfigError, ModelConfig, StopRule};
use crate::eval::World;
use crate::link::Endpoint;
use crate::model::HitKernel;
use crate::policy::{PolicyKind, PolicySpec};
use crate::valuenet::{StopNet, ValueNet, is_stop_net};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::path::PathBuf;
use std::sync::Arc;

fn invalid(key: &str, value: impl std::fmt::Debug, reason: &str) -> ConfigError {
    ConfigError::Invalid { key: key.to_string(), value: format!("{value:?}"), reason: reason.to_string() }
}

/// A config file: the model, and the flight daemon's sections. Every
/// section is optional; `plumepilot eval` uses only `[model]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FileConfig {
    /// The model table.
    pub model: ModelConfig,
    /// The true world of `plumepilot eval` (the paper's by default; `fly`
    /// and `demo` ignore it).
    pub world: World,
    /// The belief the planner keeps (`fly` and `demo`; `eval` takes
    /// `--belief` and uses this table's field settings).
    pub belief: BeliefConfig,
    /// The autopilot link.
    pub link: LinkSection,
    /// The gas sensor.
    pub sensor: SensorSection,
    /// The survey's geometry and policy.
    pub survey: SurveySection,
    /// The flight log.
    pub log: LogSection,
    /// `[fleet]`: the drones this one shares its belief with; none = a
    /// single drone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fleet: Option<crate::mission::fleet::FleetSection>,
}

impl FileConfig {
    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: FileConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { path: origin.to_string(), source: Box::new(e) })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Validates every section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.model.validate()?;
        self.belief.validate()?;
        self.world.validate()?;
        validate(&self.link, &self.sensor, &self.survey)?;
        if let Some(fleet) = &self.fleet {
            fleet.validate()?;
            if self.survey.wind_from_deg.deg().is_none() {
                return Err(invalid(
                    "survey.wind_from_deg",
                    "auto",
                    "a fleet needs one grid: give the wind direction in degrees",
                ));
            }
            let top = self.survey.altitude_m + fleet.altitude_step_m * fleet.peers.len() as f64;
            if top > self.survey.max_altitude_m {
                return Err(invalid(
                    "fleet.altitude_step_m",
                    fleet.altitude_step_m,
                    &format!("the top layer, {top} m, is above survey.max_altitude_m"),
                ));
            }
        }
        Ok(())
    }

    /// This vehicle's start cell: `[model]`'s, or in a fleet its slot
    /// beside it ([`crate::mission::fleet::FleetSection::start_slot`]).
    pub fn start_cell(&self) -> [usize; 2] {
        let start = self.model.start();
        match &self.fleet {
            Some(f) => f.slot(start, self.model.grid_size),
            None => start,
        }
    }

    /// This vehicle's survey altitude: `[survey]`'s, plus its fleet layer.
    pub fn altitude_m(&self) -> f64 {
        let layer = self.fleet.as_ref().map_or(0.0, |f| f.altitude_step_m * f.rank() as f64);
        self.survey.altitude_m + layer
    }

    /// Reads, parses and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Read { path: path.display().to_string(), source: e })?;
        Self::from_toml(&text, &path.display().to_string())
    }
}

impl FileConfig {
    /// How the survey is flown: the planners' horizon and the stop rule.
    pub fn plan(&self) -> crate::mission::survey::Plan {
        crate::mission::survey::Plan { horizon_steps: self.model.steps, stop: self.survey.stop }
    }
}

impl SurveySection {
    /// The policy of this survey section: its kind and depth, for
    /// `value-net` the model of `self.model`, loaded and checked against
    /// the running configuration, and its planning on cells
    /// (`coarse_plan`); `kernel` is the survey's (of `belief`, its wind
    /// factors scaled to a measured wind or not).
    pub fn policy_spec(
        &self,
        model: &ModelConfig,
        belief: &BeliefConfig,
        kernel: &HitKernel,
    ) -> Result<PolicySpec, crate::mission::MissionError> {
        let kind = PolicyKind::parse(&self.policy).unwrap_or(PolicyKind::Infotaxis);
        let stop_net = match (kind, &self.model) {
            (PolicyKind::ValueNet, Some(path)) if is_stop_net(path) => {
                Some(Arc::new(StopNet::load_for(path, model, belief, kernel)?))
            }
            _ => None,
        };
        let net = match (kind, &self.model) {
            _ if stop_net.is_some() => None,
            (PolicyKind::ValueNet, Some(path)) => Some(Arc::new(ValueNet::load_for(path, model, kernel)?)),
            _ => None,
        };
        Ok(PolicySpec {
            kind,
            depth: self.depth.unwrap_or(if stop_net.is_some() { 1 } else { 2 }),
            net,
            stop_net,
            success_steps: self.success_steps,
            success_threshold: model.success_threshold,
            skip_mass: self.skip_mass,
            mirror: self.mirror,
            objective: belief.objective,
            ..PolicySpec::default()
        }
        .with_coarse(model, belief, kernel, self.coarse_plan)?)
    }
}

/// `survey.wind_from_deg`: a direction, or `"auto"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum WindFrom {
    /// Degrees clockwise from north, where the wind blows from.
    Deg(f64),
    /// Measured from the autopilot (the single value `"auto"`).
    Auto(AutoWind),
}

/// The single value `"auto"` of [`WindFrom::Auto`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoWind {
    /// Measure the wind.
    Auto,
}

impl WindFrom {
    /// The configured direction; `None` for `"auto"`.
    pub fn deg(self) -> Option<f64> {
        match self {
            WindFrom::Deg(d) => Some(d),
            WindFrom::Auto(_) => None,
        }
    }
}

/// `[link]`: how to reach the autopilot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkSection {
    /// Connection string: `serial:PATH:BAUD`, `udpin:`, `udpout:`, `tcpout:`.
    pub autopilot: Endpoint,
    /// A ground station to send the daemon's telemetry to, relaying the
    /// vehicle's (e.g. `udpout:192.168.1.10:14550`); none by default.
    pub gcs: Option<Endpoint>,
    /// MAVLink 2 signing on the autopilot link: a file holding the 32-byte
    /// key as 64 hex digits (or 32 raw bytes); none = unsigned.
    pub signing_key_file: Option<PathBuf>,
    /// With signing: also accept unsigned frames from the autopilot.
    pub signing_allow_unsigned: bool,
    /// Serial device path with colons in its name (overrides `autopilot`).
    pub serial_path: Option<PathBuf>,
    /// Baud rate with `serial_path`.
    pub baud: u32,
    /// Our MAVLink component id (191, onboard computer).
    pub component_id: u8,
    /// The vehicle's system id until its heartbeat tells us.
    pub system_id: u8,
    /// Setpoint stream rate, Hz (PX4 needs more than 2).
    pub setpoint_hz: f64,
    /// No autopilot heartbeat for this long counts as a lost link, seconds.
    pub heartbeat_timeout_s: f64,
    /// At start, how long a `tcpout:` autopilot that refuses the connection
    /// is retried (every second), then how long its heartbeat and its
    /// pre-arm checks are waited for, each, seconds (the pre-arm checks at
    /// least 180 s: a GPS's cold start on the ground).
    pub connect_timeout_s: f64,
    /// After losing the link in flight, wait this long for it to come back, seconds.
    pub lost_wait_s: f64,
    /// Resume the survey when the link returns with the vehicle still under
    /// our control (else end the mission).
    pub resume_after_loss: bool,
    /// When the link returns with the vehicle in HOLD (PX4 AUTO.LOITER,
    /// ArduPilot LOITER), take that as the autopilot's own link failsafe and
    /// switch back to OFFBOARD/GUIDED. Any pilot mode always ends the mission.
    pub retake_after_failsafe: bool,
    /// The live map's budget on each link, bytes a second averaged over the
    /// survey (docs/telemetry.md, "The live map"); 0 sends no map.
    pub map_bytes_per_s: f64,
}

impl Default for LinkSection {
    fn default() -> Self {
        LinkSection {
            autopilot: Endpoint::UdpIn(std::net::SocketAddr::from(([0, 0, 0, 0], 14540))),
            gcs: None,
            signing_key_file: None,
            signing_allow_unsigned: false,
            serial_path: None,
            baud: 921_600,
            component_id: 191,
            system_id: 1,
            setpoint_hz: 20.0,
            heartbeat_timeout_s: 3.0,
            connect_timeout_s: 60.0,
            lost_wait_s: 30.0,
            resume_after_loss: true,
            retake_after_failsafe: true,
            map_bytes_per_s: 150.0,
        }
    }
}

impl LinkSection {
    /// Reads the signing key, if one is configured.
    pub fn signing_key(&self) -> Result<Option<[u8; 32]>, ConfigError> {
        let Some(path) = &self.signing_key_file else { return Ok(None) };
        crate::mission::fleet::config::read_key(path, "link.signing_key_file").map(Some)
    }

    /// The endpoint to open.
    pub fn endpoint(&self) -> Endpoint {
        match &self.serial_path {
            Some(path) => Endpoint::Serial { path: path.clone(), baud: self.baud },
            None => self.autopilot.clone(),
        }
    }
}

/// Where gas readings come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    /// NAMED_VALUE_INT/FLOAT on the autopilot link (the sitl world's sensor too).
    Mavlink,
    /// One integer per line on a serial port.
    Serial,
    /// A concentration (ppm, or the sensor's own units), one value a
    /// sample at the sensor's rate: on `serial_path` one a line, else
    /// NAMED_VALUE_FLOAT `name` on the autopilot link; counted into hits
    /// by `[sensor.concentration]` (`sensor::concentration`).
    Concentration,
}

/// `[sensor]`: the gas sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSection {
    /// `mavlink`, `serial` or `concentration`.
    pub kind: SensorKind,
    /// NAMED_VALUE name (at most 10 characters).
    pub name: String,
    /// Only accept readings from this system id.
    pub source_system: Option<u8>,
    /// Only accept readings from this component id.
    pub source_component: Option<u8>,
    /// Serial device of a line sensor.
    pub serial_path: Option<PathBuf>,
    /// Baud rate of a line sensor.
    pub baud: u32,
    /// Sampling interval `Δt` of the sensor, seconds.
    pub sample_s: f64,
    /// Extra wait beyond `Δt` before a reading counts as missing, seconds.
    pub grace_s: f64,
    /// Missing readings at one cell tolerated (holding and retrying) before
    /// the mission ends.
    pub retries: usize,
    /// The most hits the sensor can physically count in one interval: a
    /// reading above it is refused (one between the model's top bin and
    /// this is clipped to that bin).
    pub max_hits: f64,
    /// How far a reading's stamp may stray from the sensor's learnt clock,
    /// seconds, and still teach it; one stamped further ahead is refused
    /// (a clock that makes no sense). Readings are placed by their stamped
    /// interval, however late they arrive (`mission::readings`); 0 ignores
    /// the stamps and uses arrival times. The floor is 0.2 wall seconds of
    /// scheduling jitter.
    pub max_delay_s: f64,
    /// `kind = "concentration"`: how the stream becomes hits.
    pub concentration: crate::sensor::concentration::ConcentrationSection,
}

impl Default for SensorSection {
    fn default() -> Self {
        SensorSection {
            kind: SensorKind::Mavlink,
            name: "GAS_HITS".into(),
            source_system: None,
            source_component: None,
            serial_path: None,
            baud: 9600,
            sample_s: 1.0,
            grace_s: 2.0,
            retries: 2,
            max_hits: 1000.0,
            max_delay_s: 1.0,
            concentration: Default::default(),
        }
    }
}

/// What ends the survey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Finish {
    /// Return to launch.
    Rtl,
    /// Land where the survey ended.
    Land,
}

/// `[survey]`: how the grid sits in the world and how it is flown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurveySection {
    /// Side of one cell, metres.
    pub cell_m: f64,
    /// Survey altitude above home, metres.
    pub altitude_m: f64,
    /// Wind direction, degrees clockwise from north, the direction it blows
    /// FROM; or `"auto"`: measured from the autopilot's wind estimate after
    /// the climb (see [`crate::mission::wind`]).
    pub wind_from_deg: WindFrom,
    /// With `wind_from_deg = "auto"`: how long to average the autopilot's
    /// wind estimate while hovering at the start cell, seconds.
    pub wind_sample_s: f64,
    /// ... the weakest mean wind that defines a downwind axis, m/s.
    pub wind_min_m_s: f64,
    /// ... the largest circular spread of the wind direction over the
    /// sample, degrees.
    pub wind_max_spread_deg: f64,
    /// North/east of the start cell in local NED metres; absent: the take-off point.
    pub origin_ned_m: Option<[f64; 2]>,
    /// A step counts as arrived within this distance, metres.
    pub acceptance_radius_m: f64,
    /// ... and below this horizontal speed, m/s.
    pub settle_speed_m_s: f64,
    /// Policy: infotaxis, n-step, space-aware, random, lawnmower, stay, value-net.
    pub policy: String,
    /// The ONNX value net of the value-net policy (loaded and checked
    /// against `[model]` at start-up, before the link opens).
    pub model: Option<std::path::PathBuf>,
    /// Lookahead depth of the n-step and value-net policies; absent: the
    /// policy's own (2; 1 for a stop-rule net, whose depth-2 decision
    /// costs about twenty depth-1 ones).
    pub depth: Option<usize>,
    /// Value net: over this many last actions, maximise the probability of
    /// success instead of the entropy (0 = never).
    pub success_steps: usize,
    /// Value net: skip the net on each move's least likely outcomes whose
    /// probabilities add up to at most this (0 = evaluate all; at most 0.5).
    pub skip_mass: f64,
    /// Value net: average the net over each leaf and its crosswind mirror
    /// image (twice the net evaluations).
    pub mirror: bool,
    /// With sub-cell source positions (`belief.source_hypotheses > 1`):
    /// plan on cells (the sub-cells summed out, `K²` times cheaper) while
    /// the sub-cell positions hold at least this fraction of their uniform
    /// entropy; 0 = always, above 1 = never (docs/results.md, "Planning on
    /// cells").
    pub coarse_plan: f64,
    /// Seed of random policies.
    pub seed: u64,
    /// After the last step: `rtl` or `land`.
    pub finish: Finish,
    /// Refuse to take off below this battery charge, percent.
    pub min_battery_pct: f64,
    /// Give up a move that takes longer than this, seconds.
    pub move_timeout_s: f64,
    /// Geofence: how far outside the grid's cells the vehicle may be, metres.
    pub geofence_margin_m: f64,
    /// Geofence: maximum altitude above home during the survey, metres.
    pub max_altitude_m: f64,
    /// No valid local position for this long in flight, seconds: the
    /// "position invalid" failsafe (hold, then return).
    pub position_timeout_s: f64,
    /// Return to launch when the battery falls below this, percent (0 = off).
    pub rtl_battery_pct: f64,
    /// ... or below this voltage, volts (0 = off).
    pub rtl_battery_v: f64,
    /// After an operator's mode change, resume if they give control back
    /// (switch to OFFBOARD/GUIDED again) within `override_wait_s`.
    pub resume_after_override: bool,
    /// How long to wait for control to come back, seconds.
    pub override_wait_s: f64,
    /// On SIGINT/SIGTERM: `hold` or `rtl`.
    pub on_shutdown: ShutdownAction,
    /// `[survey.stop]`: end when the answer is sure, or on the budget.
    pub stop: StopRule,
}

/// What a shutdown request does with an airborne vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShutdownAction {
    /// Hold position (the operator decides).
    Hold,
    /// Return to launch.
    Rtl,
}

impl Default for SurveySection {
    fn default() -> Self {
        SurveySection {
            cell_m: 10.0,
            altitude_m: 10.0,
            wind_from_deg: WindFrom::Deg(270.0),
            wind_sample_s: 20.0,
            wind_min_m_s: 1.0,
            wind_max_spread_deg: 30.0,
            origin_ned_m: None,
            acceptance_radius_m: 1.0,
            settle_speed_m_s: 0.5,
            policy: "infotaxis".into(),
            model: None,
            depth: None,
            success_steps: 0,
            skip_mass: 0.0,
            mirror: false,
            coarse_plan: crate::policy::COARSE_PLAN,
            seed: 1,
            finish: Finish::Rtl,
            min_battery_pct: 30.0,
            move_timeout_s: 60.0,
            geofence_margin_m: 10.0,
            max_altitude_m: 60.0,
            position_timeout_s: 5.0,
            rtl_battery_pct: 25.0,
            rtl_battery_v: 0.0,
            resume_after_override: false,
            override_wait_s: 60.0,
            on_shutdown: ShutdownAction::Hold,
            stop: StopRule::default(),
        }
    }
}

/// `[log]`: the flight log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSection {
    /// JSON-lines flight log path.
    pub path: PathBuf,
}

impl Default for LogSection {
    fn default() -> Self {
        LogSection { path: PathBuf::from("plumepilot-flight.jsonl") }
    }
}

/// Checks the flight sections.
pub fn validate(
    link: &LinkSection,
    sensor: &SensorSection,
    survey: &SurveySection,
) -> Result<(), ConfigError> {
    let positive = |key: &str, x: f64| {
        if x.is_finite() && x > 0.0 { Ok(()) } else { Err(invalid(key, x, "must be finite and > 0")) }
    };
    positive("link.setpoint_hz", link.setpoint_hz)?;
    if link.setpoint_hz <= 2.0 {
        return Err(invalid("link.setpoint_hz", link.setpoint_hz, "PX4 needs more than 2 Hz"));
    }
    positive("link.heartbeat_timeout_s", link.heartbeat_timeout_s)?;
    positive("link.connect_timeout_s", link.connect_timeout_s)?;
    positive("link.lost_wait_s", link.lost_wait_s)?;
    if !(link.map_bytes_per_s.is_finite() && link.map_bytes_per_s >= 0.0) {
        return Err(invalid(
            "link.map_bytes_per_s",
            link.map_bytes_per_s,
            "must be finite and >= 0 (0: no map)",
        ));
    }
    if link.serial_path.is_some() && link.baud == 0 {
        return Err(invalid("link.baud", link.baud, "must be > 0"));
    }
    if sensor.name.is_empty() || sensor.name.len() > 10 {
        return Err(invalid("sensor.name", &sensor.name, "1 to 10 characters (a MAVLink NAMED_VALUE name)"));
    }
    if sensor.kind == SensorKind::Serial && sensor.serial_path.is_none() {
        return Err(invalid("sensor.serial_path", "none", "a serial sensor needs a device path"));
    }
    sensor.concentration.validate()?;
    positive("sensor.sample_s", sensor.sample_s)?;
    if !(sensor.grace_s.is_finite() && sensor.grace_s >= 0.0) {
        return Err(invalid("sensor.grace_s", sensor.grace_s, "must be finite and >= 0"));
    }
    if !(sensor.max_hits.is_finite() && sensor.max_hits >= 1.0) {
        return Err(invalid("sensor.max_hits", sensor.max_hits, "must be finite and >= 1"));
    }
    if !(sensor.max_delay_s.is_finite() && sensor.max_delay_s >= 0.0) {
        return Err(invalid("sensor.max_delay_s", sensor.max_delay_s, "must be finite and >= 0"));
    }
    positive("survey.position_timeout_s", survey.position_timeout_s)?;
    positive("survey.cell_m", survey.cell_m)?;
    positive("survey.altitude_m", survey.altitude_m)?;
    positive("survey.acceptance_radius_m", survey.acceptance_radius_m)?;
    positive("survey.settle_speed_m_s", survey.settle_speed_m_s)?;
    positive("survey.move_timeout_s", survey.move_timeout_s)?;
    if let WindFrom::Deg(d) = survey.wind_from_deg
        && !d.is_finite()
    {
        return Err(invalid("survey.wind_from_deg", d, "must be finite or \"auto\""));
    }
    positive("survey.wind_sample_s", survey.wind_sample_s)?;
    if !(survey.wind_min_m_s.is_finite() && survey.wind_min_m_s >= 0.0) {
        return Err(invalid("survey.wind_min_m_s", survey.wind_min_m_s, "must be finite and >= 0"));
    }
    if !(survey.wind_max_spread_deg > 0.0 && survey.wind_max_spread_deg <= 180.0) {
        return Err(invalid("survey.wind_max_spread_deg", survey.wind_max_spread_deg, "must be in (0, 180]"));
    }
    if crate::policy::PolicyKind::parse(&survey.policy).is_none() {
        return Err(invalid(
            "survey.policy",
            &survey.policy,
            "infotaxis, n-step, space-aware, random, lawnmower, stay or value-net",
        ));
    }
    if survey.policy == "value-net" && survey.model.is_none() {
        return Err(invalid("survey.model", "(absent)", "the value-net policy needs a model file"));
    }
    if !(survey.geofence_margin_m.is_finite() && survey.geofence_margin_m >= 0.0) {
        return Err(invalid("survey.geofence_margin_m", survey.geofence_margin_m, "must be finite and >= 0"));
    }
    if !(survey.max_altitude_m.is_finite() && survey.max_altitude_m >= survey.altitude_m) {
        return Err(invalid(
            "survey.max_altitude_m",
            survey.max_altitude_m,
            "must be at least survey.altitude_m",
        ));
    }
    if !(0.0..=100.0).contains(&survey.rtl_battery_pct) {
        return Err(invalid("survey.rtl_battery_pct", survey.rtl_battery_pct, "must be 0..=100"));
    }
    if !(survey.rtl_battery_v.is_finite() && survey.rtl_battery_v >= 0.0) {
        return Err(invalid("survey.rtl_battery_v", survey.rtl_battery_v, "must be finite and >= 0"));
    }
    positive("survey.override_wait_s", survey.override_wait_s)?;
    if !(survey.skip_mass.is_finite() && (0.0..=0.5).contains(&survey.skip_mass)) {
        return Err(invalid("survey.skip_mass", survey.skip_mass, "must be within 0..=0.5"));
    }
    if !(survey.coarse_plan.is_finite() && survey.coarse_plan >= 0.0) {
        return Err(invalid("survey.coarse_plan", survey.coarse_plan, "must be finite and >= 0"));
    }
    if survey.depth == Some(0) {
        return Err(invalid("survey.depth", 0, "must be at least 1"));
    }
    survey.stop.validate()?;
    if !(0.0..=100.0).contains(&survey.min_battery_pct) {
        return Err(invalid("survey.min_battery_pct", survey.min_battery_pct, "must be 0..=100"));
    }
    Ok(())
}
