//! plumepilot-sitl: the simulated world of every hardware-free flight.
//!
//! A mock flight controller that behaves like PX4 or ArduPilot Copter over
//! real MAVLink 2 on real sockets, a vehicle with bounded kinematics, and a
//! plume with a simulated gas sensor publishing `NAMED_VALUE_INT` hit counts.
//! It is the ground truth of simulated missions, so it shares no code with
//! the estimator: its plume is its own, tested against the shared vectors.
//!
//! # Layout
//! - [`config`]: what a world is made of ([`SitlConfig`]).
//! - [`flavor`]: PX4 and ArduPilot mode numbers and rules.
//! - [`vehicle`]: point-mass kinematics and mode behaviour (pure).
//! - [`plume`]: the true plume and the sensor's Poisson draws (pure).
//! - [`faults`]: link and vehicle faults, scheduled or injected live.
//! - [`world`]: the autopilot logic: frames in, frames out, a clock (pure).
//! - [`endpoint`], [`wire`]: sockets and framing.
//! - [`hub`]: a radio mesh between several simulated vehicles.
//!
//! [`start`] runs a world on tokio and returns a [`SitlHandle`] with the
//! bound addresses (port 0 works), live fault injection, the state and the
//! ground-truth track.
//!
//! # Errors
//! [`SitlError`] at start-up (a socket that cannot be bound, a bad
//! configuration); once running, the world never fails: bad frames are
//! skipped, as firmware does.

pub mod concentration;
pub mod config;
pub mod endpoint;
pub mod faults;
pub mod field;
pub mod filament;
pub mod flavor;
pub mod hub;
mod messages;
pub mod plume;
#[cfg(unix)]
mod pty;
pub mod sensor_node;
pub mod vehicle;
pub mod wire;
pub mod world;

pub use config::{Home, SensorConfig, SitlConfig};
pub use endpoint::EndpointSpec;
pub use faults::{FaultEvent, ScheduledFault};
pub use flavor::{Autopilot, Mode};
pub use mavlink;
pub use world::{HostileCounts, Snapshot, TrackPoint, World};

use endpoint::{EndpointCtx, Outgoing};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, watch};
use tokio_util::sync::CancellationToken;

/// The world could not start.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// An endpoint could not be bound.
    #[error("cannot open endpoint {spec:?}: {source}")]
    Bind {
        /// The endpoint.
        spec: EndpointSpec,
        /// The socket error.
        #[source]
        source: std::io::Error,
    },
    /// The sensor's pseudo-terminal could not be created.
    #[error("cannot create the sensor pseudo-terminal: {0}")]
    Pty(#[source] std::io::Error),
    /// A configuration value is out of range.
    #[error("invalid sitl configuration: {0}")]
    Config(String),
}

/// A running world.
pub struct SitlHandle {
    addrs: Vec<SocketAddr>,
    pty_path: Option<std::path::PathBuf>,
    control: mpsc::Sender<FaultEvent>,
    snapshot: watch::Receiver<Snapshot>,
    track: Arc<Mutex<Vec<TrackPoint>>>,
    cancel: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl SitlHandle {
    /// Local address of endpoint `index` (in the order configured).
    pub fn local_addr(&self, index: usize) -> Option<SocketAddr> {
        self.addrs.get(index).copied()
    }

    /// Path of the sensor's pseudo-terminal, when one was asked for.
    pub fn sensor_pty(&self) -> Option<&std::path::Path> {
        self.pty_path.as_deref()
    }

    /// Applies a fault now.
    pub async fn inject(&self, event: FaultEvent) {
        // The world ends only with the handle, so the channel is open.
        let _ = self.control.send(event).await;
    }

    /// The latest state.
    pub fn snapshot(&self) -> Snapshot {
        *self.snapshot.borrow()
    }

    /// A receiver of state updates (one per simulation tick).
    pub fn watch(&self) -> watch::Receiver<Snapshot> {
        self.snapshot.clone()
    }

    /// The ground-truth track so far (10 Hz of simulated time).
    pub fn track(&self) -> Vec<TrackPoint> {
        self.track.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    /// Stops the world and its endpoints; returns the final track.
    pub async fn shutdown(self) -> Vec<TrackPoint> {
        self.cancel.cancel();
        let _ = self.task.await;
        self.track.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }
}

/// A field file's world holds ppm, not hit rates: only a concentration
/// sensor can read it.
pub(crate) fn check_field_sensor(
    plume: &plume::PlumeConfig,
    sensor: &config::SensorConfig,
) -> Result<(), SitlError> {
    if plume.field.is_some() && sensor.enabled && sensor.concentration.is_none() {
        return Err(SitlError::Config(
            "a plume file's world holds concentrations: the sensor must report them (--concentration)".into(),
        ));
    }
    Ok(())
}

fn validate(cfg: &SitlConfig) -> Result<(), SitlError> {
    let bad = |m: String| Err(SitlError::Config(m));
    if !(cfg.speedup.is_finite() && cfg.speedup > 0.0 && cfg.speedup <= 1000.0) {
        return bad(format!("speedup {} must be in (0, 1000]", cfg.speedup));
    }
    if !(cfg.sim_dt_s > 0.0 && cfg.sim_dt_s <= 0.1) {
        return bad(format!("simulation step {} s must be in (0, 0.1]", cfg.sim_dt_s));
    }
    if cfg.sensor.interval_s.is_nan() || cfg.sensor.interval_s <= 0.0 {
        return bad(format!("sensor interval {} s must be > 0", cfg.sensor.interval_s));
    }
    check_field_sensor(&cfg.plume, &cfg.sensor)?;
    if cfg.sensor.name.is_empty() || cfg.sensor.name.len() > 10 {
        return bad(format!("sensor name {:?} must have 1 to 10 characters", cfg.sensor.name));
    }
    let p = &cfg.plume;
    if !(p.cell_m > 0.0 && p.flux > 0.0 && p.diffusivity > 0.0 && p.lifetime > 0.0 && p.agent_radius > 0.0) {
        return bad("plume cell size, flux, diffusivity, lifetime and radius must be > 0".into());
    }
    if cfg.endpoints.is_empty() {
        return bad("at least one endpoint is needed".into());
    }
    Ok(())
}

/// Starts a world: binds every endpoint, then runs the simulation loop until
/// [`SitlHandle::shutdown`].
pub async fn start(cfg: SitlConfig) -> Result<SitlHandle, SitlError> {
    validate(&cfg)?;
    let cancel = CancellationToken::new();
    let (in_tx, mut in_rx) = mpsc::channel(1024);
    let (out_tx, _) = broadcast::channel::<Outgoing>(1024);
    let mut world = World::new(cfg.clone());
    let (faults_tx, faults_rx) = watch::channel(world.link_faults());
    let (snap_tx, snap_rx) = watch::channel(world.snapshot());
    let (control_tx, mut control_rx) = mpsc::channel(64);
    let signing = cfg
        .signing_key
        .map(|k| Arc::new(mavlink::SigningData::from_config(mavlink::SigningConfig::new(k, 0, true, false))));
    let ctx = EndpointCtx {
        signing: signing.clone(),
        incoming: in_tx,
        outgoing: out_tx.clone(),
        faults: faults_rx,
        speedup: cfg.speedup,
        cancel: cancel.clone(),
        seed: cfg.seed,
        forward: cfg.forward,
    };
    let mut addrs = Vec::new();
    for (i, spec) in cfg.endpoints.iter().enumerate() {
        let addr = endpoint::start(*spec, i, ctx.clone())
            .await
            .map_err(|source| SitlError::Bind { spec: *spec, source })?;
        addrs.push(addr);
    }
    #[cfg(unix)]
    let (pty_path, pty_tx) = if cfg.sensor.pty {
        let (path, tx) = pty::open().map_err(SitlError::Pty)?;
        (Some(path), Some(tx))
    } else {
        (None, None)
    };
    #[cfg(not(unix))]
    let (pty_path, pty_tx): (Option<std::path::PathBuf>, Option<std::sync::mpsc::Sender<f64>>) = (None, None);
    let track = Arc::new(Mutex::new(Vec::new()));
    let track_out = track.clone();
    let stop = cancel.clone();
    let task = tokio::spawn(async move {
        // Wall period of the loop: one simulation step, but no faster than
        // 500 Hz; at high speed-ups several steps run per tick.
        let wall_tick_s = (cfg.sim_dt_s / cfg.speedup).max(0.002);
        let substeps = ((wall_tick_s * cfg.speedup / cfg.sim_dt_s).round() as usize).max(1);
        let mut ticker = tokio::time::interval(Duration::from_secs_f64(wall_tick_s));
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let dt_s = wall_tick_s * cfg.speedup / substeps as f64;
        // Simulated time follows the wall clock times the speed-up, not the
        // count of ticks: a tick the scheduler delayed (a busy host) is made
        // up with more steps on the next, so the world's clock (the
        // sensor's stamps, the autopilot's boot time) does not fall behind
        // the daemon's, as a real sensor's does not. At most one simulated
        // second is made up at once.
        let mut last = tokio::time::Instant::now();
        let mut owed_s = substeps as f64 * dt_s;
        let mut seq = [0u8; 256];
        loop {
            tokio::select! {
                _ = stop.cancelled() => {
                    // The track ends with the state at shutdown.
                    world.record_track();
                    let mut t = track_out.lock().unwrap_or_else(PoisonError::into_inner);
                    t.append(&mut world.track);
                    break;
                }
                _ = ticker.tick() => {
                    let now = tokio::time::Instant::now();
                    // The first tick completes at once: it steps `substeps`.
                    owed_s = (owed_s + (now - last).as_secs_f64() * cfg.speedup).min(1.0);
                    last = now;
                    // Whole steps; on time (the paused clock) exactly `substeps`.
                    let x = owed_s / dt_s;
                    let steps = if (x - x.round()).abs() < 1e-3 { x.round() } else { x.floor() }.max(0.0) as usize;
                    for _ in 0..steps {
                        world.step(dt_s);
                    }
                    owed_s -= steps as f64 * dt_s;
                    faults_tx.send_if_modified(|f| {
                        let now = world.link_faults();
                        let changed = *f != now;
                        *f = now;
                        changed
                    });
                    let _ = snap_tx.send(world.snapshot());
                    let mut t = track_out.lock().unwrap_or_else(PoisonError::into_inner);
                    t.append(&mut world.track);
                    for value in world.new_readings.drain(..) {
                        if let Some(tx) = &pty_tx {
                            let _ = tx.send(value);
                        }
                    }
                }
                Some(frame) = in_rx.recv() => world.handle(frame),
                Some(event) = control_rx.recv() => world.apply_fault(event),
            }
            for bytes in world.junk_out.drain(..) {
                let _ = out_tx.send(Outgoing { bytes: Arc::new(bytes), origin: None, port: None });
            }
            for (comp, port, msg) in world.take_outgoing() {
                let s = &mut seq[usize::from(comp)];
                let bytes = wire::encode_signed(cfg.system_id, comp, *s, &msg, signing.as_deref());
                *s = s.wrapping_add(1);
                let _ = out_tx.send(Outgoing { bytes: Arc::new(bytes), origin: None, port });
            }
        }
    });
    Ok(SitlHandle { addrs, pty_path, control: control_tx, snapshot: snap_rx, track, cancel, task })
}
