//! The mission: connect, pre-flight, take off, survey the grid step by step,
//! estimate, and return or land.
//!
//! The decisions live in [`survey::Survey`] (pure) and the geometry in
//! [`grid_map::GridMap`] (pure); this module drives them with the vehicle's
//! telemetry, the sensor's readings and a clock. Every await refreshes the
//! planner-health deadline of the setpoint stream, so a hung mission stops
//! the stream and PX4's own offboard failsafe engages.

pub mod config;
mod error;
mod failsafe;
pub mod fleet;
mod flight;
pub mod flightlog;
pub mod grid_map;
mod open;
pub mod position;
pub mod readings;
pub mod refusals;
mod resume;
pub mod survey;
pub mod timing;
pub mod wind;

use crate::grid::{Action, Cell};
use crate::link::{self, Flavor, LinkConfig, LinkError, Outbound};
use crate::model::HitKernel;
use crate::policy::PolicySpec;
use crate::sensor::Reading;
use crate::vehicle::{Telemetry, Vehicle};
use config::FileConfig;
pub use error::MissionError;
use flightlog::{Estimate, FlightLog, LogRecord};
use grid_map::GridMap;
use resume::Resume;
pub use resume::{continue_from, fleet_observations};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use survey::Survey;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// What one survey step produced (for the console and the tests).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Step (0 = start observation).
    pub step: usize,
    /// Cell sampled.
    pub cell: [usize; 2],
    /// Hits used.
    pub hits: usize,
    /// Entropy after the update, nats.
    pub entropy: f64,
    /// Most probable (i, j, flux) and its probability.
    pub map: (usize, usize, f64, f64),
    /// Next action.
    pub action: Option<Action>,
    /// Compute time of the Bayes update and the decision, microseconds.
    pub compute_us: f64,
}

/// How the mission ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionSummary {
    /// `sure`, `budget: steps` or `budget: time` when the survey ran to
    /// its end, or why it stopped.
    pub reason: String,
    /// Whether the survey ran to its own end (sure, or its budget).
    pub completed: bool,
    /// Vehicle seconds from take-off to the end of the survey.
    #[serde(default)]
    pub flight_s: f64,
    /// Observations in the log.
    pub steps: usize,
    /// The final estimate.
    pub estimate: Estimate,
    /// The flight log.
    pub log: PathBuf,
    /// The grid's placement.
    pub map: GridMap,
    /// In a fleet: what the fleet link did.
    #[serde(default)]
    pub fleet: Option<fleet::FleetReport>,
    /// Every input refused, by kind.
    #[serde(default)]
    pub refused: refusals::Refused,
    /// Good readings that were not observations, by why (not faults).
    #[serde(default)]
    pub set_aside: refusals::SetAside,
}

/// Runs a mission with `cfg`; `time_scale` is the vehicle seconds per wall
/// second (1 on a real vehicle); `on_step` sees every observation. The
/// mission ends early, safely, when `cancel` fires.
pub async fn fly(
    cfg: &FileConfig,
    time_scale: f64,
    resume: Option<&std::path::Path>,
    cancel: CancellationToken,
    mut on_step: impl FnMut(&StepReport),
) -> Result<MissionSummary, MissionError> {
    let resume = match resume {
        Some(path) => Some(Resume::load(cfg, path)?),
        None => None,
    };
    let kernel = wind::kernel_for(cfg, resume.as_ref().and_then(|r| r.wind.as_ref()))?;
    // The policy (and its model, if any) is ready before anything is opened.
    let spec = cfg.survey.policy_spec(&cfg.model, &cfg.belief, &kernel)?;
    // A fleet's key is read (and its permissions checked) before anything opens.
    let fleet_key = match &cfg.fleet {
        Some(f) => Some(f.key().map_err(MissionError::Config)?),
        None => None,
    };
    let endpoint = cfg.link.endpoint();
    let signing = cfg.link.signing_key().map_err(MissionError::Config)?.map(|key| link::Signing {
        key,
        link_id: 0,
        allow_unsigned: cfg.link.signing_allow_unsigned,
    });
    let opening = link::open(LinkConfig {
        endpoint: endpoint.clone(),
        component_id: cfg.link.component_id,
        default_system_id: cfg.fleet.as_ref().map_or(cfg.link.system_id, |f| f.system_id),
        vehicle_system_id: cfg.fleet.as_ref().map(|f| f.system_id),
        setpoint_hz: cfg.link.setpoint_hz,
        time_scale,
        signing,
        connect_timeout_s: cfg.link.connect_timeout_s,
    });
    // Connecting can take `connect_timeout_s`: a shutdown meanwhile ends it.
    let link = Arc::new(tokio::select! {
        _ = cancel.cancelled() => return Err(MissionError::Link(LinkError::Cancelled(endpoint.to_string()))),
        l = opening => l?,
    });
    let readings = open::gas_sensor(cfg, &link, time_scale)?.start(cancel.clone());
    let gcs = open::ground_station(cfg, time_scale, &link, &cancel).await?;
    let fleet = match (&cfg.fleet, fleet_key) {
        (Some(section), Some(key)) => {
            let resumed = resume.as_ref().map(|r| fleet_observations(section.system_id, &r.records));
            let n_hits = kernel.n_hits();
            Some(
                open::fleet(cfg, section, key, &link, n_hits, time_scale, &resumed.unwrap_or_default())
                    .await?,
            )
        }
        _ => None,
    };
    let vehicle = Vehicle::new(link.clone(), time_scale);
    let mut m = Mission {
        cfg,
        vehicle,
        readings,
        cancel,
        t0: Instant::now(),
        log: None,
        map: None,
        flying: false,
        resume,
        gcs: gcs.clone(),
        keeper: None,
        airborne_at: None,
        fleet,
        refusals: Default::default(),
        live_map: crate::livemap::LiveMap::new(cfg.link.map_bytes_per_s),
    };
    let result = m.run(kernel, &spec, &mut on_step).await;
    if let Some(f) = m.fleet.take() {
        f.close().await;
    }
    if let Some(keeper) = m.keeper.take() {
        keeper.abort();
        let _ = keeper.await;
    }
    let link = m.vehicle.link().clone();
    drop(m);
    if let Ok(link) = Arc::try_unwrap(link) {
        link.close().await;
    }
    if let Some(g) = gcs.and_then(|g| Arc::try_unwrap(g).ok()) {
        g.close().await;
    }
    result.map_err(|e| {
        tracing::error!(error = %e, "mission failed");
        e
    })
}

/// The telemetry the mission asks for: (message id, Hz): LOCAL_POSITION_NED,
/// GLOBAL_POSITION_INT, SYS_STATUS, EXTENDED_SYS_STATE.
const STREAMS: &[(u32, f64)] = &[(32, 10.0), (33, 5.0), (1, 2.0), (245, 2.0)];
/// ArduPilot's wind estimate, WIND.
const WIND_ID: u32 = 168;
/// PX4's wind estimate, WIND_COV.
const WIND_COV_ID: u32 = 231;
/// The least time a vehicle on the ground is given to get a position and
/// pass its pre-arm checks, seconds (`link.connect_timeout_s` if longer).
/// PX4 SITL under a loaded host has needed more than 60.
const PREARM_WAIT_S: f64 = 180.0;

/// The wall time a decision may take while the setpoint stream is vouched
/// for (the stop-rule net's decision at 41 x 41 took 0.75 s on one core of
/// the development machine, docs/performance.md; a slower companion board
/// needs a smaller grid).
const DECISION_WALL_BUDGET: std::time::Duration = std::time::Duration::from_secs(2);

struct Mission<'a> {
    cfg: &'a FileConfig,
    vehicle: Vehicle,
    readings: mpsc::Receiver<Reading>,
    cancel: CancellationToken,
    t0: Instant,
    log: Option<FlightLog>,
    map: Option<GridMap>,
    /// Airborne under our control: the link watchdog applies.
    flying: bool,
    /// A log to continue from.
    resume: Option<Resume>,
    /// The ground station's link, if any.
    gcs: Option<Arc<link::Link>>,
    /// The task that re-requests telemetry streams.
    keeper: Option<tokio::task::JoinHandle<()>>,
    /// When the vehicle took off (or control was retaken after a restart).
    airborne_at: Option<Instant>,
    /// The fleet link, in a fleet.
    fleet: Option<fleet::Fleet>,
    /// What was refused, and noted when.
    refusals: refusals::Watch,
    /// The live map's sender.
    live_map: crate::livemap::LiveMap,
}

/// How the mission ends, for the final safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    Completed,
    Return,
    NotOurs,
    Shutdown,
    Hold,
}

/// Why a phase stopped early.
enum Stop {
    Cancelled,
    Failed(String),
    /// The link came back mid-step: fly to the cell and sample again.
    Retry,
    /// No reading within the sampling interval plus the grace period.
    SensorSilent,
    /// A failsafe wants the vehicle home (battery, geofence).
    Return(String),
    /// Someone else took control; never fight them.
    Override(String),
}

impl Mission<'_> {
    fn t_s(&self) -> f64 {
        self.vehicle.since_s(self.t0)
    }

    /// Vehicle seconds since take-off (0 before it).
    fn flight_s(&self) -> f64 {
        self.airborne_at.map_or(0.0, |t| self.vehicle.since_s(t))
    }

    /// Vouches for the setpoint stream for 1.5 more vehicle seconds.
    fn alive(&self) {
        self.vehicle.link().refresh_health(self.vehicle.wall(1.5));
    }

    /// Vouches for the setpoint stream while the planner decides, which
    /// blocks this task: 1.5 vehicle seconds or [`DECISION_WALL_BUDGET`],
    /// whichever is longer (a sped-up simulation would otherwise leave a
    /// slow planner a few tens of milliseconds). A decision that outlasts
    /// it is taken for hung: the stream stops and PX4's failsafe engages.
    fn deciding(&self) {
        self.vehicle.link().refresh_health(self.vehicle.wall(1.5).max(DECISION_WALL_BUDGET));
    }

    /// Awaits `op` (a bounded command exchange or pause) while vouching for
    /// the setpoint stream every half vehicle second: the planner is busy,
    /// not hung, so the autopilot keeps its setpoints.
    async fn vouching<T>(&self, op: impl std::future::Future<Output = T>) -> T {
        let mut tick = tokio::time::interval(self.vehicle.wall(0.5));
        tokio::pin!(op);
        loop {
            tokio::select! {
                r = &mut op => return r,
                _ = tick.tick() => self.alive(),
            }
        }
    }

    /// Sends telemetry to the autopilot link (whose router forwards it) and
    /// to the ground station's link, without waiting on either.
    fn telemeter(&self, msgs: Vec<Outbound>) {
        // One task per link keeps the messages in order.
        for l in std::iter::once(self.vehicle.link()).chain(self.gcs.as_ref()) {
            let (l, msgs) = (l.clone(), msgs.clone());
            tokio::spawn(async move {
                for m in msgs {
                    l.send(m).await;
                }
            });
        }
    }

    fn event(&mut self, what: &str) {
        let lower = what.to_ascii_lowercase();
        let sev = if [
            "lost",
            "override",
            "geofence",
            "battery",
            "silent",
            "cannot",
            "not confirmed",
            "invalid",
            "refused",
        ]
        .iter()
        .any(|k| lower.contains(k))
        {
            crate::telemetry::severity::WARNING
        } else {
            crate::telemetry::severity::NOTICE
        };
        self.telemeter(crate::telemetry::status(sev, what));
        self.record(what);
    }

    /// An event in the log (and the console), without a STATUSTEXT.
    fn record(&mut self, what: &str) {
        tracing::info!(t_s = self.t_s(), "{what}");
        self.log_only(what);
    }

    /// Waits up to `limit_s` vehicle seconds for `pred`, keeping the planner
    /// alive; `Err` on cancel.
    async fn wait(&mut self, limit_s: f64, mut pred: impl FnMut(&Telemetry) -> bool) -> Result<bool, Stop> {
        let mut deadline = Instant::now() + self.vehicle.wall(limit_s);
        loop {
            self.alive();
            if self.cancel.is_cancelled() {
                return Err(Stop::Cancelled);
            }
            let paused = Instant::now();
            if self.guard().await? {
                // Time without control does not count against the wait.
                deadline += paused.elapsed();
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            let slice = (left.as_secs_f64() * self.vehicle_rate()).min(0.2);
            if self.vehicle.wait_until(slice, &mut pred).await {
                return Ok(true);
            }
        }
    }

    fn vehicle_rate(&self) -> f64 {
        self.vehicle.wall(1.0).as_secs_f64().recip()
    }

    async fn pause(&mut self, s: f64) -> Result<(), Stop> {
        self.wait(s, |_| false).await.map(|_| ())
    }

    async fn run(
        &mut self,
        kernel: HitKernel,
        spec: &PolicySpec,
        on_step: &mut impl FnMut(&StepReport),
    ) -> Result<MissionSummary, MissionError> {
        let cfg = self.cfg;
        let connect_s = cfg.link.connect_timeout_s;
        let heard = self.wait(connect_s, |t| t.heartbeat_at.is_some()).await.unwrap_or(false);
        let Some(flavor) = self.vehicle.telemetry().flavor.filter(|_| heard) else {
            return Err(MissionError::NoAutopilot(cfg.link.endpoint().to_string(), connect_s));
        };
        if flavor == Flavor::Other {
            return Err(MissionError::UnknownAutopilot);
        }
        tracing::info!(?flavor, "autopilot found");
        // ArduPilot streams nothing to a port that has not asked (stock
        // SRn_* are zero), and forgets after a reboot: ask now, and again
        // whenever the position stops while the autopilot is still heard.
        self.vehicle.request_streams(STREAMS).await;
        if cfg.survey.wind_from_deg.deg().is_none() {
            let id = if flavor == Flavor::Px4 { WIND_COV_ID } else { WIND_ID };
            self.vehicle.request_streams(&[(id, 2.0)]).await;
        }
        self.keeper = Some(self.vehicle.keep_streams(STREAMS, self.cancel.child_token()));
        let start = cfg.start_cell();
        let start = Cell::new(start[0], start[1]);
        let anchor = cfg.model.start();
        let anchor = Cell::new(anchor[0], anchor[1]);
        let (mut survey, next) = match &self.resume {
            Some(r) => {
                let (survey, last, mismatches) =
                    Survey::replay(kernel, spec, start, cfg.plan(), cfg.survey.seed, &r.records)
                        .map_err(|e| MissionError::Resume(e.to_string()))?;
                for m in mismatches {
                    tracing::warn!("{m}");
                }
                let planned = r.records.iter().rev().find_map(|rec| match rec {
                    LogRecord::Observation { action, .. } => Some(*action),
                    _ => None,
                });
                let next = match planned {
                    Some(Some(a)) => last.step(a, cfg.model.grid_size),
                    Some(None) => None,
                    None => Some(start),
                };
                (survey, next)
            }
            None => {
                let mut survey = Survey::new(kernel, spec, start, cfg.plan(), cfg.survey.seed);
                if let Some(f) = &cfg.fleet {
                    survey.join_fleet(f.system_id);
                }
                (survey, Some(start))
            }
        };
        let outcome = match next {
            Some(next) => self.preflight_and_survey(flavor, start, next, &mut survey, on_step).await,
            None => Ok(()),
        };
        // From here on the vehicle returns, lands or holds: no more hovers.
        self.refusals.track.moving(self.t_s());
        let (reason, completed) = match &outcome {
            Ok(()) => (survey.end_reason().to_string(), true),
            Err(Stop::Cancelled) => ("cancelled".to_string(), false),
            Err(Stop::Failed(why)) => (why.clone(), false),
            Err(Stop::Retry) => ("interrupted".to_string(), false),
            Err(Stop::SensorSilent) => ("sensor silent".to_string(), false),
            Err(Stop::Return(why)) => (why.clone(), false),
            Err(Stop::Override(why)) => (why.clone(), false),
        };
        // Whatever happened, the vehicle ends in a known safe state.
        let end = match &outcome {
            Ok(()) => End::Completed,
            Err(Stop::Return(_)) => End::Return,
            Err(Stop::Override(_)) => End::NotOurs,
            Err(Stop::Cancelled) => End::Shutdown,
            Err(_) => End::Hold,
        };
        // The survey's own time, before the return and landing.
        let flight_s = self.flight_s();
        if self.fleet.is_some() {
            self.fleet_sync(&mut survey, outcome.is_ok()).await;
        }
        self.finish(end).await;
        let map = self.map.unwrap_or(GridMap {
            origin_ne_m: [0.0, 0.0],
            start: anchor,
            grid_size: cfg.model.grid_size,
            cell_m: cfg.survey.cell_m,
            wind_from_deg: cfg.survey.wind_from_deg.deg().unwrap_or(0.0),
            altitude_m: cfg.altitude_m(),
        });
        let estimate = survey.estimate(&map, self.vehicle.telemetry().global_deg);
        // The end, the last map and the final estimate are sent before the
        // links close, not spawned.
        let answer_ne = map.cell_ne_m(Cell::new(estimate.cell[0], estimate.cell[1]));
        let (drone, hits, step) = self.live_map.last().unwrap_or(([anchor.i, anchor.j], 0, 0));
        let last = self.map_update(&survey, drone, hits, step, true);
        let last_map = self.live_map.update(self.t_s(), &last).into_iter().map(flight::map_frame);
        for m in last_map.chain(crate::telemetry::survey_end(&reason, &estimate, answer_ne)) {
            self.vehicle.link().send(m.clone()).await;
            if let Some(g) = &self.gcs {
                g.send(m).await;
            }
        }
        // On the wire before the links close.
        self.vehicle.link().flush(Duration::from_secs(1)).await;
        if let Some(g) = &self.gcs {
            g.flush(Duration::from_secs(1)).await;
        }
        let fleet = self.fleet.as_ref().map(|f| {
            let mut r = f.report(survey.observations() - survey.taken());
            r.synced = f.synced();
            r
        });
        // Readings still queued are on record too.
        self.refusals.track.observed();
        while let Ok(r) = self.readings.try_recv() {
            self.take(&r);
        }
        self.note_refusals();
        let refused = self.refused();
        let end = LogRecord::End {
            t_s: self.t_s(),
            reason: reason.clone(),
            steps: survey.taken(),
            estimate: estimate.clone(),
            fleet: fleet.clone().map(Box::new),
            refused: Some(Box::new(refused)),
            set_aside: Some(self.refusals.set_aside),
        };
        if let Some(log) = &mut self.log {
            log.append(&end)?;
        }
        Ok(MissionSummary {
            reason,
            completed,
            flight_s,
            steps: survey.taken(),
            estimate,
            log: cfg.log.path.clone(),
            map,
            fleet,
            refused,
            set_aside: self.refusals.set_aside,
        })
    }

    async fn preflight_and_survey(
        &mut self,
        flavor: Flavor,
        start: Cell,
        first: Cell,
        survey: &mut Survey,
        on_step: &mut impl FnMut(&StepReport),
    ) -> Result<(), Stop> {
        let cfg = self.cfg;
        let min_pct = cfg.survey.min_battery_pct;
        // A booting autopilot (PX4 SITL needs 40 to 60 s, a real GPS's
        // cold start minutes) first gets a position, then passes its
        // pre-arm checks: arm only after both, waiting on the ground.
        let ready = self
            .wait(cfg.link.connect_timeout_s.max(PREARM_WAIT_S), |t| {
                t.pos_m.is_some() && t.battery_pct.is_none_or(|b| b >= min_pct) && t.armable()
            })
            .await?;
        if !ready {
            let t = self.vehicle.telemetry();
            return Err(Stop::Failed(match t.pos_m {
                None => "no position estimate".into(),
                Some(_) if !t.armable() => "the autopilot's pre-arm checks do not pass".into(),
                Some(_) => format!("battery {:.0}% below {min_pct}%", t.battery_pct.unwrap_or(0.0)),
            }));
        }
        if self.vehicle.telemetry().prearm_ok == Some(true) {
            self.event("pre-arm checks pass");
        }
        let here = self.vehicle.telemetry().pos_m.map_or([0.0; 3], |p| p.0);
        if let Some(r) = &self.resume {
            // Same grid, same log: continue where the last observation left off.
            let (map, path, n) = (r.map, r.path.clone(), survey.taken());
            self.map = Some(map);
            self.log = Some(FlightLog::open(&path, true).map_err(|e| Stop::Failed(e.to_string()))?);
            self.event(&format!(
                "resumed from the log: {n} observations replayed, next cell ({}, {})",
                first.i, first.j
            ));
            self.rejoin(flavor, &map, start).await?;
            return self.survey_loop(&map, first, survey, on_step).await;
        }
        let anchor = cfg.model.start();
        let mut map = GridMap {
            origin_ne_m: [0.0, 0.0],
            start: Cell::new(anchor[0], anchor[1]),
            grid_size: cfg.model.grid_size,
            cell_m: cfg.survey.cell_m,
            // "auto": provisional until the wind is measured (the start cell,
            // where the vehicle climbs and hovers, is at the origin either way).
            wind_from_deg: cfg.survey.wind_from_deg.deg().unwrap_or(0.0),
            altitude_m: cfg.altitude_m(),
        };
        // Without an origin the vehicle took off under its start cell (in
        // a fleet, its slot beside the grid's start).
        let slot = map.cell_ne_m(start);
        map.origin_ne_m = cfg.survey.origin_ned_m.unwrap_or([here[0] - slot[0], here[1] - slot[1]]);
        self.map = Some(map);
        let mut log = FlightLog::open(&cfg.log.path, false).map_err(|e| Stop::Failed(e.to_string()))?;
        let t_unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        log.append(&LogRecord::Start {
            t_unix_s,
            version: env!("CARGO_PKG_VERSION").into(),
            config: Box::new(cfg.clone()),
            flavor,
            map,
            time_scale: self.vehicle_rate(),
        })
        .map_err(|e| Stop::Failed(e.to_string()))?;
        self.log = Some(log);
        self.takeoff(flavor, &map, start).await?;
        let map = match cfg.survey.wind_from_deg.deg() {
            Some(_) => map,
            None => self.measure_wind(map, survey).await?,
        };
        self.survey_loop(&map, first, survey, on_step).await
    }
}
