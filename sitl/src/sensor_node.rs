//! `plumepilot-sitl sensor`: a synthetic gas sensor for flights against a
//! real autopilot (PX4 SITL, ArduPilot SITL, or a vehicle on a bench), which
//! have no gas sensor.
//!
//! It joins the autopilot's MAVLink endpoint as its own component, follows
//! the vehicle's position from its telemetry (LOCAL_POSITION_NED, or
//! GLOBAL_POSITION_INT against a configured origin), and publishes the hits
//! of the plume world exactly as the simulated vehicle's sensor does:
//! NAMED_VALUE_INT on the link, and optionally text lines on a
//! pseudo-terminal or serial port.
//!
//! A window's mean rate is integrated only over time covered by a fresh
//! position (at most `max_position_age_s` old); a window less than 90%
//! covered publishes nothing, so no reading is ever made up for a position
//! the node has not received, and a dropped link simply pauses it.

use crate::config::SensorConfig;
use crate::endpoint::{self, EndpointCtx, EndpointSpec, Outgoing};
use crate::faults::LinkFaults;
use crate::plume::{PlumeConfig, WorldPlume};
use crate::wire::{Frame, MavMessage, encode};
use crate::{SitlError, messages};
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, watch};
use tokio_util::sync::CancellationToken;

/// Where the node takes the vehicle's position from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PositionSource {
    /// LOCAL_POSITION_NED (metres from the autopilot's local origin = home).
    Local,
    /// GLOBAL_POSITION_INT, converted to north/east of this origin (degrees).
    Global {
        /// Origin latitude, degrees.
        lat_deg: f64,
        /// Origin longitude, degrees.
        lon_deg: f64,
    },
}

/// The sensor node's configuration.
#[derive(Debug, Clone)]
pub struct SensorNodeConfig {
    /// The autopilot's endpoint (`udpout:`/`udpin:`/`tcpout:`/`tcpin:`).
    pub endpoint: EndpointSpec,
    /// The true plume.
    pub plume: PlumeConfig,
    /// Name, component id, interval, pseudo-terminal.
    pub sensor: SensorConfig,
    /// Position source.
    pub position: PositionSource,
    /// Simulated seconds per wall second (match the autopilot's).
    pub speedup: f64,
    /// A position older than this (simulated seconds) does not count.
    pub max_position_age_s: f64,
    /// Seed of the hit draws.
    pub seed: u64,
    /// The vehicle this sensor rides on; `None`: the first autopilot heard.
    /// On a routed network (a fleet) other vehicles' telemetry arrives too:
    /// the node keeps to its vehicle's heartbeat and position only.
    pub vehicle_system_id: Option<u8>,
}

/// A running sensor node.
pub struct SensorNode {
    local_addr: SocketAddr,
    pty_path: Option<std::path::PathBuf>,
    readings: watch::Receiver<u64>,
    cancel: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl SensorNode {
    /// The node's local socket address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The pseudo-terminal carrying the text lines, if asked for.
    pub fn pty_path(&self) -> Option<&std::path::Path> {
        self.pty_path.as_deref()
    }

    /// Readings published so far.
    pub fn readings(&self) -> u64 {
        *self.readings.borrow()
    }

    /// Stops the node.
    pub async fn shutdown(self) {
        self.cancel.cancel();
        let _ = self.task.await;
    }
}

const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// The position stream the node asks for, Hz.
const POSITION_RATE_HZ: f64 = 10.0;
/// A position this old (simulated seconds) means the stream stopped.
const REQUEST_AFTER_S: f64 = 1.0;
/// At most one request this often while it stays stopped, simulated seconds.
const REQUEST_EVERY_S: f64 = 2.0;

/// Starts a sensor node.
pub async fn start(cfg: SensorNodeConfig) -> Result<SensorNode, SitlError> {
    if !(cfg.speedup > 0.0 && cfg.sensor.interval_s > 0.0) {
        return Err(SitlError::Config("speedup and sample interval must be > 0".into()));
    }
    crate::check_field_sensor(&cfg.plume, &cfg.sensor)?;
    let cancel = CancellationToken::new();
    let (in_tx, mut in_rx) = mpsc::channel::<Frame>(256);
    let (out_tx, _) = broadcast::channel::<Outgoing>(256);
    let ctx = EndpointCtx {
        incoming: in_tx,
        outgoing: out_tx.clone(),
        faults: watch::channel(LinkFaults::default()).1,
        speedup: cfg.speedup,
        cancel: cancel.clone(),
        seed: cfg.seed,
        forward: false,
        signing: None,
    };
    let local_addr = endpoint::start(cfg.endpoint, 0, ctx)
        .await
        .map_err(|source| SitlError::Bind { spec: cfg.endpoint, source })?;
    #[cfg(unix)]
    let (pty_path, pty_tx) = if cfg.sensor.pty {
        let (path, tx) = crate::pty::open().map_err(SitlError::Pty)?;
        (Some(path), Some(tx))
    } else {
        (None, None)
    };
    #[cfg(not(unix))]
    let (pty_path, pty_tx): (Option<std::path::PathBuf>, Option<std::sync::mpsc::Sender<f64>>) = (None, None);
    let (count_tx, count_rx) = watch::channel(0u64);
    let stop = cancel.clone();
    let task = tokio::spawn(async move {
        let mut plume = WorldPlume::new(cfg.plume.clone(), cfg.sensor.interval_s, cfg.seed ^ 0x44);
        let mut rng = Pcg64::seed_from_u64(cfg.seed ^ 0x22);
        let start = Instant::now();
        let sim_now = || start.elapsed().as_secs_f64() * cfg.speedup;
        let step = Duration::from_secs_f64((0.02 / cfg.speedup).max(0.002));
        let mut ticker = tokio::time::interval(step);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut vehicle_sys: Option<u8> = None;
        let mut position: Option<([f64; 2], f64)> = None;
        let (mut window_start, mut mu_dt, mut covered, mut last_t) = (0.0, 0.0, 0.0, 0.0);
        let mut next_heartbeat = 0.0;
        // ArduPilot streams nothing to a port that has not asked (or whose
        // SRn_* rates are zero): ask for the position message on our own
        // link, and again whenever it stops arriving.
        let position_id = match cfg.position {
            PositionSource::Local => messages::LOCAL_POSITION_NED_ID,
            PositionSource::Global { .. } => messages::GLOBAL_POSITION_INT_ID,
        };
        let mut next_request = 0.0;
        let mut requests = 0u32;
        let mut seq = 0u8;
        let mut published = 0u64;
        let mut concentration =
            cfg.sensor.concentration.clone().map(crate::concentration::ConcentrationSensor::new);
        let send = |msg: &MavMessage, sys: u8, seq: &mut u8| {
            let bytes = encode(sys, cfg.sensor.component_id, *seq, msg);
            *seq = seq.wrapping_add(1);
            let _ = out_tx.send(Outgoing { bytes: Arc::new(bytes), origin: None, port: None });
        };
        // A reading leaves: on the link, on the pseudo-terminal, in the count.
        let publish = |msg: &MavMessage, value: f64, sys: u8, seq: &mut u8, published: &mut u64| {
            send(msg, sys, seq);
            if let Some(tx) = &pty_tx {
                let _ = tx.send(value);
            }
            *published += 1;
            let _ = count_tx.send(*published);
        };
        loop {
            tokio::select! {
                _ = stop.cancelled() => break,
                Some(frame) = in_rx.recv() => {
                    let t = sim_now();
                    match frame.msg {
                        MavMessage::HEARTBEAT(hb) if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID => {
                            let ours = cfg.vehicle_system_id.or(vehicle_sys).is_none_or(|s| s == frame.system_id);
                            if ours {
                                vehicle_sys = Some(frame.system_id);
                            }
                        }
                        // Only our vehicle's position (once we know which it is).
                        _ if cfg.vehicle_system_id.or(vehicle_sys) != Some(frame.system_id) => {}
                        MavMessage::LOCAL_POSITION_NED(p) if cfg.position == PositionSource::Local => {
                            position = Some(([f64::from(p.x), f64::from(p.y)], t));
                        }
                        MavMessage::GLOBAL_POSITION_INT(g) => {
                            if let PositionSource::Global { lat_deg, lon_deg } = cfg.position {
                                let lat = f64::from(g.lat) / 1e7;
                                let lon = f64::from(g.lon) / 1e7;
                                let n = (lat - lat_deg).to_radians() * EARTH_RADIUS_M;
                                let e = (lon - lon_deg).to_radians() * EARTH_RADIUS_M * lat_deg.to_radians().cos();
                                position = Some(([n, e], t));
                            }
                        }
                        _ => {}
                    }
                }
                _ = ticker.tick() => {
                    let t = sim_now();
                    let dt = t - last_t;
                    last_t = t;
                    let sys = vehicle_sys.unwrap_or(1);
                    let stale = position.is_none_or(|(_, at)| t - at > REQUEST_AFTER_S);
                    if let Some(target) = vehicle_sys
                        && stale
                        && t >= next_request
                    {
                        next_request = t + REQUEST_EVERY_S;
                        requests += 1;
                        tracing::info!(id = position_id, requests, "asking the autopilot for the position stream");
                        let ask = messages::set_message_interval(target, position_id, POSITION_RATE_HZ);
                        send(&ask, sys, &mut seq);
                    }
                    if t >= next_heartbeat {
                        next_heartbeat = t + 1.0;
                        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                            custom_mode: 0,
                            mavtype: MavType::MAV_TYPE_GENERIC,
                            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                            base_mode: MavModeFlag::empty(),
                            system_status: MavState::MAV_STATE_ACTIVE,
                            mavlink_version: 3,
                        });
                        send(&hb, sys, &mut seq);
                    }
                    plume.step(dt);
                    if let Some((ne, at)) = position
                        && t - at <= cfg.max_position_age_s
                    {
                        let mu = plume.rate(ne[0], ne[1]);
                        mu_dt += if mu.is_finite() { mu * dt } else { f64::INFINITY };
                        covered += dt;
                        // The concentration sensor samples the air where it is.
                        if let Some(c) = &mut concentration
                            && let Some(ppm) = c.step(dt, plume.air(ne[0], ne[1]), &mut rng)
                            && vehicle_sys.is_some()
                        {
                            let msg = messages::named_value_float(&cfg.sensor.name, t, ppm as f32);
                            publish(&msg, ppm, sys, &mut seq, &mut published);
                        }
                    }
                    let interval = cfg.sensor.interval_s;
                    if concentration.is_none() && t - window_start >= interval {
                        let full = covered >= 0.9 * (t - window_start);
                        if full && vehicle_sys.is_some() {
                            let hits = plume.sample(mu_dt / covered, &mut rng);
                            let msg = messages::named_value_int(&cfg.sensor.name, t, hits as i32);
                            publish(&msg, f64::from(hits), sys, &mut seq, &mut published);
                        } else {
                            tracing::debug!(covered, "window without a fresh position: no reading");
                        }
                        window_start = t;
                        mu_dt = 0.0;
                        covered = 0.0;
                    }
                }
            }
        }
    });
    Ok(SensorNode { local_addr, pty_path, readings: count_rx, cancel, task })
}
