//! `plumepilot demo`: a complete simulated survey against the built-in mock
//! autopilot, in one process, on loopback.
//!
//! The true source is drawn from the seed, placed in the world with the same
//! grid mapping the daemon uses, and handed to the sitl world, whose own
//! plume and sensor produce the readings. The daemon flies the ordinary
//! mission over UDP, exactly as it would against PX4 or ArduPilot.

use crate::eval::episode_rng;
use crate::grid::Cell;
use crate::link::Endpoint;
use crate::mission::config::{FileConfig, LogSection, SurveySection};
use crate::mission::grid_map::GridMap;
use crate::mission::{self, MissionError, MissionSummary, StepReport};
use plumepilot_sitl::field::PlumeField;
use plumepilot_sitl::filament::PlumeKind;
use plumepilot_sitl::plume::{FieldPlacement, PlumeConfig};
use plumepilot_sitl::{Autopilot, EndpointSpec, SitlConfig, TrackPoint};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

mod fleet;
pub use fleet::{FleetDemoResult, OnFleetStep, fleet_key, member_log, run_fleet, run_fleet_on};

/// Options of a simulated survey.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Mock personality.
    pub autopilot: Autopilot,
    /// Seed of the true source, the sensor and the world.
    pub seed: u64,
    /// Simulated seconds per wall second.
    pub speedup: f64,
    /// Survey settings (policy, geometry); the origin is home.
    pub survey: SurveySection,
    /// Flight log path.
    pub log: PathBuf,
    /// Model and the rest of the configuration.
    pub base: FileConfig,
    /// Faults the world injects, at simulated seconds since it started.
    pub faults: Vec<plumepilot_sitl::ScheduledFault>,
    /// The world's true wind, where it blows from, degrees (default: the
    /// survey's `wind_from_deg`, or 270 with `"auto"`). The mock autopilot
    /// reports it in WIND / WIND_COV at `V * cell_m / sample_s` m/s.
    pub true_wind_from_deg: Option<f64>,
    /// Vehicles: 1 flies [`run`]'s single survey; more fly [`run_fleet`].
    pub drones: usize,
    /// In a fleet: the chance that the radio mesh drops each datagram
    /// between vehicles.
    pub fleet_loss: f64,
    /// In a fleet: only this member's world injects `faults` (`None`: all).
    pub fault_member: Option<u8>,
    /// In a fleet: `fleet.turn_wait_s` (`None`: the default).
    pub fleet_turn_wait_s: Option<f64>,
    /// In a fleet: `fleet.slot_spacing_cells` (`None`: the default).
    pub fleet_slot_spacing_cells: Option<usize>,
    /// In a fleet: member `.0`'s companion loses power after observation
    /// `.1` and its daemon comes back with `--resume` 5 s later.
    pub reboot_member: Option<(u8, usize)>,
    /// The mock autopilot has been up this long when the world starts,
    /// simulated seconds: its boot clock runs that far ahead of the
    /// sensor's (a sensor switched on once the autopilot was ready).
    pub autopilot_uptime_s: f64,
    /// The world's sensor prints its readings on a pseudo-terminal and the
    /// daemon reads them there, as from a serial sensor (`sensor.kind`
    /// `serial` or `concentration`, with `serial_path` set to it).
    pub serial_sensor: bool,
    /// A foreign plume world (`--plume-file`): the field laid on the
    /// survey grid, its source the truth; the sensor is a concentration
    /// sensor.
    pub plume_field: Option<Arc<PlumeField>>,
}

impl DemoOptions {
    /// The world's true wind direction.
    pub fn wind_from_deg(&self) -> f64 {
        self.true_wind_from_deg.or(self.survey.wind_from_deg.deg()).unwrap_or(270.0)
    }
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            autopilot: Autopilot::Px4,
            seed: 1,
            speedup: 20.0,
            survey: SurveySection::default(),
            log: PathBuf::from("plumepilot-demo.jsonl"),
            base: FileConfig::default(),
            faults: Vec::new(),
            true_wind_from_deg: None,
            drones: 1,
            fleet_loss: 0.0,
            fault_member: None,
            fleet_turn_wait_s: None,
            fleet_slot_spacing_cells: None,
            reboot_member: None,
            autopilot_uptime_s: 0.0,
            serial_sensor: false,
            plume_field: None,
        }
    }
}

/// The true source of a demo.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Source cell, wind axis.
    pub i: usize,
    /// Source cell, crosswind.
    pub j: usize,
    /// Flux.
    pub flux: f64,
    /// Local NED north, metres.
    pub north_m: f64,
    /// Local NED east, metres.
    pub east_m: f64,
}

/// The outcome of a demo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoResult {
    /// The mission's summary.
    pub mission: MissionSummary,
    /// The true source.
    pub truth: Truth,
    /// The estimate is the truth with at least the success probability.
    pub success: bool,
    /// The world's ground-truth track.
    pub track: Vec<TrackPoint>,
    /// What the world's hostile mode sent (all zero without it).
    pub hostile: plumepilot_sitl::HostileCounts,
}

/// Draws the true source from the seed: uniform over cells and fluxes, and
/// uniform within its cell (a real source sits anywhere, not at a cell's
/// centre).
/// Cells are those of the grid downwind of `wind_from_deg`.
pub fn draw_truth(base: &FileConfig, survey: &SurveySection, wind_from_deg: f64, seed: u64) -> Truth {
    let m = &base.model;
    let n = m.grid_size;
    let mut rng = episode_rng(seed, 0, 0xDE30);
    let hyp = rng.random_range(0..n * n * m.fluxes.len());
    let (f, i, j) = (hyp / (n * n), (hyp % (n * n)) / n, hyp % n);
    let map = survey_map(base, survey, wind_from_deg);
    let (du, dv) = (rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
    let ne = map.fractional_ne_m(i as f64 + du, j as f64 + dv);
    Truth { i, j, flux: m.fluxes[f], north_m: ne[0], east_m: ne[1] }
}

/// The grid of a survey with its start cell at the origin of the
/// north/east frame.
fn survey_map(base: &FileConfig, survey: &SurveySection, wind_from_deg: f64) -> GridMap {
    let start = base.model.start();
    GridMap {
        origin_ne_m: [0.0, 0.0],
        start: Cell::new(start[0], start[1]),
        grid_size: base.model.grid_size,
        cell_m: survey.cell_m,
        wind_from_deg,
        altitude_m: survey.altitude_m,
    }
}

/// The true source of a demo: the field file's, or drawn from the seed
/// ([`draw_truth`]).
pub fn truth_of(opts: &DemoOptions) -> Truth {
    let Some(field) = &opts.plume_field else {
        return draw_truth(&opts.base, &opts.survey, opts.wind_from_deg(), opts.seed);
    };
    let map = survey_map(&opts.base, &opts.survey, opts.wind_from_deg());
    let [a, b] = field.source_m();
    let (i, j) = (a / map.cell_m, b / map.cell_m);
    let ne = map.fractional_ne_m(i, j);
    let hi = (map.grid_size - 1) as f64;
    let cell = |x: f64| x.round().clamp(0.0, hi) as usize;
    // Without a rate in the file the flux is not scored (NaN matches none).
    let flux = field.rate().map_or(f64::NAN, |r| {
        let m = &opts.base.model;
        m.fluxes.iter().copied().min_by(|x, y| (x - r).abs().total_cmp(&(y - r).abs())).unwrap_or(r)
    });
    Truth { i: cell(i), j: cell(j), flux, north_m: ne[0], east_m: ne[1] }
}

/// The mock world of one vehicle whose home is `home_ne_m` from the grid's
/// start (the world's frame): the config's `[world]` plume around `truth`,
/// seen from that home.
fn world_config(
    opts: &DemoOptions,
    truth: &Truth,
    endpoints: Vec<EndpointSpec>,
    home_ne_m: [f64; 2],
) -> Result<SitlConfig, MissionError> {
    let m = &opts.base.model;
    // The config's [world]: the plume, and the atmosphere where it is not
    // the model's (the source is anywhere in its cell, the hover error is
    // the mock vehicle's).
    let w = &opts.base.world;
    let wind_speed = w.wind_speed.unwrap_or(m.wind_speed);
    let home = plumepilot_sitl::Home::default();
    let r_m = 6_378_137.0;
    let field = match &opts.plume_field {
        None => None,
        Some(f) => {
            let start = m.start();
            let mut p = FieldPlacement::for_grid(
                f.clone(),
                m.grid_size,
                opts.survey.cell_m,
                start,
                [-home_ne_m[0], -home_ne_m[1]],
                opts.wind_from_deg(),
            )
            .map_err(|e| {
                MissionError::Config(crate::config::invalid("--plume-file", f.path(), &e.to_string()))
            })?;
            // Each seed starts somewhere else in the record.
            p.time_offset_s = episode_rng(opts.seed, 0, 0xF1E1).random::<f64>() * f.duration_s();
            Some(p)
        }
    };
    Ok(SitlConfig {
        autopilot: opts.autopilot,
        endpoints,
        speedup: opts.speedup,
        home: plumepilot_sitl::Home {
            lat_deg: home.lat_deg + (home_ne_m[0] / r_m).to_degrees(),
            lon_deg: home.lon_deg + (home_ne_m[1] / (r_m * home.lat_deg.to_radians().cos())).to_degrees(),
            ..home
        },
        plume: PlumeConfig {
            source_north_m: truth.north_m - home_ne_m[0],
            source_east_m: truth.east_m - home_ne_m[1],
            // A field file's world has no flux of ours (NaN when unknown).
            flux: if truth.flux.is_finite() { truth.flux } else { PlumeConfig::default().flux },
            wind_from_deg: opts.wind_from_deg(),
            cell_m: opts.survey.cell_m,
            wind_speed,
            diffusivity: w.diffusivity.unwrap_or(m.diffusivity),
            lifetime: m.lifetime,
            agent_radius: m.agent_radius,
            wind_offset_deg: w.wind_offset_deg,
            zero_probability: w.zero_p,
            kind: match w.plume {
                crate::eval::PlumeModel::Mean => PlumeKind::Mean,
                crate::eval::PlumeModel::Filament => PlumeKind::Filament,
            },
            field,
            ..PlumeConfig::default()
        },
        sensor: plumepilot_sitl::SensorConfig {
            name: opts.base.sensor.name.clone(),
            interval_s: opts.base.sensor.sample_s,
            // A concentration front end gets a concentration sensor
            // (plumepilot_sitl::concentration, its defaults).
            concentration: (opts.base.sensor.kind == crate::mission::config::SensorKind::Concentration)
                .then(plumepilot_sitl::concentration::ConcentrationConfig::default),
            pty: opts.serial_sensor,
            ..Default::default()
        },
        seed: opts.seed,
        uptime_s: opts.autopilot_uptime_s,
        // The autopilot's wind estimate is the plume's wind, in m/s.
        wind_speed_m_s: wind_speed * opts.survey.cell_m / opts.base.sensor.sample_s,
        faults: opts.faults.clone(),
        // The mock autopilot shares the daemon's signing key, if any.
        signing_key: opts.base.link.signing_key().map_err(MissionError::Config)?,
        ..SitlConfig::default()
    })
}

fn sitl_error(e: plumepilot_sitl::SitlError) -> MissionError {
    MissionError::Link(crate::link::LinkError::Open {
        endpoint: "sitl".into(),
        source: std::io::Error::other(e.to_string()),
    })
}

/// Runs the simulated survey; `on_step` sees every observation.
pub async fn run(
    opts: &DemoOptions,
    cancel: CancellationToken,
    on_step: impl FnMut(&StepReport),
) -> Result<DemoResult, MissionError> {
    let truth = truth_of(opts);
    let endpoints = vec![EndpointSpec::UdpIn(std::net::SocketAddr::from(([127, 0, 0, 1], 0)))];
    let sitl_cfg = world_config(opts, &truth, endpoints, [0.0, 0.0])?;
    let world = plumepilot_sitl::start(sitl_cfg).await.map_err(sitl_error)?;
    let addr = world.local_addr(0).unwrap_or_else(|| std::net::SocketAddr::from(([127, 0, 0, 1], 0)));
    let mut cfg = opts.base.clone();
    cfg.link.autopilot = Endpoint::UdpOut(addr);
    cfg.link.connect_timeout_s = 30.0;
    if let Some(path) = world.sensor_pty().filter(|_| opts.serial_sensor) {
        cfg.sensor.serial_path = Some(path.to_path_buf());
    }
    cfg.survey = SurveySection { origin_ned_m: None, ..opts.survey.clone() };
    cfg.log = LogSection { path: opts.log.clone() };
    let result = mission::fly(&cfg, opts.speedup, None, cancel, on_step).await;
    let hostile = world.snapshot().hostile;
    let track = world.shutdown().await;
    let mission = result?;
    let e = &mission.estimate;
    let success = e.i == truth.i
        && e.j == truth.j
        && (e.flux - truth.flux).abs() < 1e-12
        && e.p >= opts.base.model.success_threshold;
    Ok(DemoResult { mission, truth, success, track, hostile })
}
