//! `demo --drones N`: N mock vehicles (system ids 1..N), each with its own
//! MAVLink endpoint and its own daemon, in one world and one plume. Each
//! mock autopilot forwards between its daemon's port and a second port on
//! a radio mesh ([`plumepilot_sitl::hub::Hub`]) that joins the vehicles, so
//! the fleet's TUNNEL frames travel daemon → autopilot → mesh → autopilot
//! → daemon, as through ArduPilot's routing and a mavlink-router.

use super::{DemoOptions, DemoResult, Truth, sitl_error, world_config};
use crate::grid::Cell;
use crate::link::Endpoint;
use crate::mission::config::{LogSection, SurveySection};
use crate::mission::fleet::FleetSection;
use crate::mission::grid_map::GridMap;
use crate::mission::{self, MissionError, StepReport};
use plumepilot_sitl::EndpointSpec;
use plumepilot_sitl::hub::Hub;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

/// What sees every member's observations: its system id and the step.
pub type OnFleetStep = Arc<dyn Fn(u8, &StepReport) + Send + Sync>;

/// The outcome of a fleet demo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetDemoResult {
    /// Each member's survey (its track in its own home's frame, as the mock
    /// reports it), in system id order.
    pub drones: Vec<DemoResult>,
    /// Where each member's home is from the grid's start, metres north, east.
    pub homes_ne_m: Vec<[f64; 2]>,
    /// The true source.
    pub truth: Truth,
    /// Which of `drones` gives the fleet's answer: the member whose belief
    /// holds the most observations (the lowest system id among equals).
    pub answer: usize,
    /// Every member that ran to its end holds the same estimate.
    pub beliefs_equal: bool,
    /// The fleet's flight time: the longest member's, seconds.
    pub flight_s: f64,
    /// Observations the members took, and how many of them the answering
    /// (lowest) member's belief lacks at the end.
    pub observations: usize,
    /// ... lacking.
    pub lost: usize,
    /// Datagrams the mesh relayed and dropped.
    pub mesh: (u64, u64),
}

/// The log of member `k` of a fleet whose demo log is `log`.
pub fn member_log(log: &Path, k: u8) -> PathBuf {
    let stem = log.file_stem().map_or_else(|| "plumepilot-demo".into(), |s| s.to_string_lossy().into_owned());
    log.with_file_name(format!("{stem}-{k}.jsonl"))
}

/// The fleet key of a demo with `seed`.
pub fn fleet_key(seed: u64) -> [u8; 32] {
    crate::eval::episode_rng(seed, 0, 0xF1EE7).random()
}

/// Runs a fleet of `opts.drones` vehicles joined by a radio mesh
/// ([`Hub`], dropping `opts.fleet_loss` of its datagrams); `on_step` sees
/// every member's observations with its system id.
pub async fn run_fleet(
    opts: &DemoOptions,
    cancel: CancellationToken,
    on_step: OnFleetStep,
) -> Result<FleetDemoResult, MissionError> {
    let hub = Hub::start(opts.fleet_loss, opts.seed).await.map_err(|e| io_error(Path::new("hub"), e))?;
    let mesh = vec![hub.local_addr(); opts.drones.clamp(2, 16)];
    let mut r = run_fleet_on(opts, &mesh, cancel, on_step).await;
    let counts = hub.counts();
    hub.shutdown().await;
    if let Ok(r) = &mut r {
        r.mesh = counts;
    }
    r
}

/// [`run_fleet`] with member `k`'s mock autopilot sending its second port
/// to `mesh[k - 1]` (a hub, or a mavlink-router's UDP endpoints).
pub async fn run_fleet_on(
    opts: &DemoOptions,
    mesh: &[SocketAddr],
    cancel: CancellationToken,
    on_step: OnFleetStep,
) -> Result<FleetDemoResult, MissionError> {
    let n = mesh.len().clamp(2, 16);
    let base = &opts.base;
    let truth = super::truth_of(opts);
    // One key for the fleet, from the seed, in a file only we can read.
    let key = fleet_key(opts.seed);
    let key_file = opts.log.with_extension("key");
    if let Some(dir) = key_file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| io_error(&key_file, e))?;
    }
    crate::mission::fleet::config::write_key(&key_file, &key).map_err(|e| io_error(&key_file, e))?;
    let members: Vec<u8> = (1..=n as u8).collect();
    let anchor = base.model.start();
    let grid = GridMap {
        origin_ne_m: [0.0, 0.0],
        start: Cell::new(anchor[0], anchor[1]),
        grid_size: base.model.grid_size,
        cell_m: opts.survey.cell_m,
        wind_from_deg: opts.wind_from_deg(),
        altitude_m: opts.survey.altitude_m,
    };
    let mut worlds = Vec::new();
    let mut flights = tokio::task::JoinSet::new();
    let mut homes = Vec::new();
    for &k in &members {
        let mut fleet =
            FleetSection::new(k, members.iter().copied().filter(|&p| p != k).collect(), key_file.clone());
        if let Some(s) = opts.fleet_turn_wait_s {
            fleet.turn_wait_s = s;
        }
        fleet.slot_spacing_cells = opts.fleet_slot_spacing_cells.unwrap_or(fleet.slot_spacing_cells);
        let slot = fleet.slot(anchor, base.model.grid_size);
        // Each vehicle stands under its start slot.
        let home = grid.cell_ne_m(Cell::new(slot[0], slot[1]));
        let endpoints = vec![
            EndpointSpec::UdpIn(SocketAddr::from(([127, 0, 0, 1], 0))),
            EndpointSpec::UdpOut(mesh[usize::from(k - 1)]),
        ];
        let mut sitl = world_config(opts, &truth, endpoints, home)?;
        if opts.fault_member.is_some_and(|m| m != k) {
            sitl.faults.clear();
        }
        sitl.system_id = k;
        sitl.seed = opts.seed.wrapping_add(u64::from(k - 1) * 0x9E37_79B9);
        sitl.plume_seed = Some(opts.seed);
        let world = plumepilot_sitl::start(sitl).await.map_err(sitl_error)?;
        let addr = world.local_addr(0).unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 0)));
        let mut cfg = base.clone();
        cfg.link.autopilot = Endpoint::UdpOut(addr);
        cfg.link.connect_timeout_s = 30.0;
        cfg.link.system_id = k;
        cfg.survey = SurveySection { origin_ned_m: None, ..opts.survey.clone() };
        cfg.log = LogSection { path: member_log(&opts.log, k) };
        cfg.fleet = Some(fleet);
        cfg.validate().map_err(MissionError::Config)?;
        let (speedup, stop, show) = (opts.speedup, cancel.clone(), on_step.clone());
        let reboot = opts.reboot_member.filter(|(m, _)| *m == k).map(|(_, n)| n);
        flights.spawn(async move {
            if let Some(n) = reboot {
                rebooted(&cfg, speedup, n, &stop, &show, k).await;
            }
            let resume = reboot.map(|_| cfg.log.path.clone());
            let r = mission::fly(&cfg, speedup, resume.as_deref(), stop, |s| show(k, s)).await;
            (k, r)
        });
        worlds.push(world);
        homes.push(home);
    }
    let mut missions = Vec::new();
    while let Some(done) = flights.join_next().await {
        match done {
            Ok(r) => missions.push(r),
            Err(e) => return Err(MissionError::Resume(format!("a member's task failed: {e}"))),
        }
    }
    missions.sort_by_key(|(k, _)| *k);
    let mut tracks = Vec::new();
    for w in worlds {
        tracks.push(w.shutdown().await);
    }
    let mut drones = Vec::new();
    for ((_, r), track) in missions.into_iter().zip(tracks) {
        let mission = r?;
        let e = &mission.estimate;
        let success = e.i == truth.i
            && e.j == truth.j
            && (e.flux - truth.flux).abs() < 1e-12
            && e.p >= base.model.success_threshold;
        drones.push(DemoResult { mission, truth, success, track, hostile: Default::default() });
    }
    let finished: Vec<&DemoResult> = drones.iter().filter(|d| d.mission.completed).collect();
    let beliefs_equal =
        finished.windows(2).all(|w| w[0].mission.estimate.same_belief(&w[1].mission.estimate));
    let observations: usize = drones.iter().map(|d| d.mission.steps).sum();
    let held_by = |d: &DemoResult| d.mission.steps + d.mission.fleet.as_ref().map_or(0, |f| f.merged);
    let mut answer = 0;
    for (k, d) in drones.iter().enumerate() {
        if held_by(d) > drones.get(answer).map_or(0, held_by) {
            answer = k;
        }
    }
    let held = drones.get(answer).map_or(0, held_by);
    Ok(FleetDemoResult {
        answer,
        flight_s: drones.iter().map(|d| d.mission.flight_s).fold(0.0, f64::max),
        beliefs_equal,
        observations,
        lost: observations.saturating_sub(held),
        truth,
        homes_ne_m: homes,
        drones,
        mesh: (0, 0),
    })
}

/// Flies member `k` until its log holds observation `n`, then kills its
/// daemon (no clean-up, as a companion that loses power) and keeps it down
/// for 5 simulated seconds; the caller resumes it from its log.
async fn rebooted(
    cfg: &crate::mission::config::FileConfig,
    speedup: f64,
    n: usize,
    stop: &CancellationToken,
    show: &OnFleetStep,
    k: u8,
) {
    let reached = Arc::new(tokio::sync::Notify::new());
    let (first_cfg, tell, show, stop) = (cfg.clone(), reached.clone(), show.clone(), stop.clone());
    let first = tokio::spawn(async move {
        mission::fly(&first_cfg, speedup, None, stop, move |s| {
            show(k, s);
            if s.step == n {
                tell.notify_one();
            }
        })
        .await
    });
    reached.notified().await;
    first.abort();
    let _ = first.await;
    tokio::time::sleep(std::time::Duration::from_secs_f64(5.0 / speedup)).await;
}

fn io_error(path: &Path, e: std::io::Error) -> MissionError {
    MissionError::Link(crate::link::LinkError::Open { endpoint: path.display().to_string(), source: e })
}
