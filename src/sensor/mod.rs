//! Gas sensors behind one trait, [`GasSensor`]: every kind delivers
//! [`Reading`]s on a channel, so the mission waits on one receiver whatever
//! the hardware.
//!
//! - [`MavlinkNamedValue`]: NAMED_VALUE_INT/FLOAT with a configured name
//!   (and optionally source ids) on the autopilot link; this is also how the
//!   simulated world's sensor (and `plumepilot-sitl sensor`) arrives.
//! - [`SerialLine`]: one integer per line on a serial port (serialport
//!   crate, on its own thread).
//! - [`Injected`]: readings from any other producer (a simulator in the same
//!   process, a test).
//! - [`Concentration`]: a concentration stream (either transport above,
//!   one value a sample) turned into one hit count per sampling interval
//!   by [`concentration::HitCounter`].
//!
//! A sensor never invents a reading: silence is the mission's to handle.

pub mod concentration;

use crate::link::{Inbound, Link};
use concentration::{ConcentrationSection, HitCounter, Window};
use std::io::BufRead;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// Readings queued for the mission: a chatty sensor's garbage between two
/// samples must not crowd out the next good reading.
const READING_QUEUE: usize = 256;

/// One sensor reading.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// Hits counted in the interval (as sent; may be fractional or negative
    /// from a faulty sensor, which the mission rejects).
    pub hits: f64,
    /// When it arrived here.
    pub received: Instant,
    /// The sensor's own timestamp of the interval's end, ms, when it has one.
    pub sensor_time_ms: Option<u32>,
    /// The MAVLink component that sent it (`None` for a serial sensor).
    pub component_id: Option<u8>,
    /// From a concentration sensor: the interval's raw samples and the
    /// level its hits were counted against.
    pub window: Option<Arc<Window>>,
}

/// A sensor could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// The serial port cannot be opened.
    #[error("cannot open sensor serial port {path}: {source}")]
    Serial {
        /// The device.
        path: String,
        /// The cause.
        #[source]
        source: serialport::Error,
    },
}

/// A source of gas readings.
pub trait GasSensor: Send {
    /// Starts delivering readings until `cancel` fires.
    fn start(self: Box<Self>, cancel: CancellationToken) -> mpsc::Receiver<Reading>;
}

/// NAMED_VALUE readings on the autopilot link.
pub struct MavlinkNamedValue {
    inbound: broadcast::Receiver<Inbound>,
    name: String,
    system: Option<u8>,
    component: Option<u8>,
}

impl MavlinkNamedValue {
    /// Readings named `name` (optionally only from `system`/`component`) on `link`.
    pub fn new(link: &Link, name: &str, system: Option<u8>, component: Option<u8>) -> Self {
        MavlinkNamedValue { inbound: link.subscribe(), name: name.to_string(), system, component }
    }
}

impl GasSensor for MavlinkNamedValue {
    fn start(self: Box<Self>, cancel: CancellationToken) -> mpsc::Receiver<Reading> {
        let MavlinkNamedValue { mut inbound, name, system, component } = *self;
        let (tx, rx) = mpsc::channel(READING_QUEUE);
        tokio::spawn(async move {
            loop {
                let msg = tokio::select! {
                    _ = cancel.cancelled() => break,
                    m = inbound.recv() => m,
                };
                match msg {
                    Ok(Inbound::NamedValue { system_id, component_id, name: n, value, time_boot_ms }) => {
                        let from_source = system.is_none_or(|s| s == system_id)
                            && component.is_none_or(|c| c == component_id);
                        if n == name && from_source {
                            tracing::debug!(value, system_id, component_id, time_boot_ms, "reading arrived");
                            let r = Reading {
                                hits: value,
                                received: Instant::now(),
                                sensor_time_ms: Some(time_boot_ms),
                                component_id: Some(component_id),
                                window: None,
                            };
                            if tx.send(r).await.is_err() {
                                break;
                            }
                        }
                    }
                    Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => break,
                }
            }
        });
        rx
    }
}

/// A line sensor on a serial port: one integer per line.
pub struct SerialLine {
    port: Box<dyn serialport::SerialPort>,
}

impl SerialLine {
    /// Opens the port now, so a wrong path is an error at start-up.
    pub fn open(path: &Path, baud: u32) -> Result<Self, SensorError> {
        let port = serialport::new(path.to_string_lossy(), baud)
            .timeout(Duration::from_millis(200))
            .open()
            .map_err(|source| SensorError::Serial { path: path.display().to_string(), source })?;
        Ok(SerialLine { port })
    }
}

impl GasSensor for SerialLine {
    fn start(self: Box<Self>, cancel: CancellationToken) -> mpsc::Receiver<Reading> {
        let port = self.port;
        let (tx, rx) = mpsc::channel(READING_QUEUE);
        std::thread::spawn(move || {
            let mut reader = std::io::BufReader::new(port);
            let mut line = String::new();
            while !cancel.is_cancelled() {
                match reader.read_line(&mut line) {
                    Ok(0) => break,
                    Ok(_) if line.ends_with('\n') => {
                        let hits = parse_line(&line);
                        if hits.is_nan() {
                            tracing::warn!(line = line.trim(), "sensor line is not a number");
                        }
                        // Garbage goes on as NaN, for the mission to refuse on record.
                        let r = Reading {
                            hits,
                            received: Instant::now(),
                            sensor_time_ms: None,
                            component_id: None,
                            window: None,
                        };
                        if tx.blocking_send(r).is_err() {
                            break;
                        }
                        line.clear();
                    }
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(e) => {
                        tracing::error!(error = %e, "sensor serial port failed");
                        break;
                    }
                }
            }
        });
        rx
    }
}

/// The reading on one line of a line sensor; NaN if it is not a number.
pub fn parse_line(line: &str) -> f64 {
    line.trim().parse::<f64>().unwrap_or(f64::NAN)
}

/// Readings pushed by another producer through a channel.
pub struct Injected(pub mpsc::Receiver<Reading>);

impl GasSensor for Injected {
    fn start(self: Box<Self>, _cancel: CancellationToken) -> mpsc::Receiver<Reading> {
        self.0
    }
}

/// A concentration sensor behind another transport: `inner` delivers one
/// raw sample a reading (its value in `hits`), and each of its streams (a
/// MAVLink component, or the serial line) gets its own [`HitCounter`]; one
/// reading an interval comes out, its count in `hits`, stamped with the
/// interval's end on the sensor's clock (a serial line's: its arrival on
/// ours, in vehicle seconds), carrying its [`Window`].
pub struct Concentration {
    inner: Box<dyn GasSensor>,
    cfg: ConcentrationSection,
    sample_s: f64,
    time_scale: f64,
}

impl Concentration {
    /// The front end over `inner`, for intervals of `sample_s` vehicle
    /// seconds, at `time_scale` vehicle seconds a wall second.
    pub fn new(inner: Box<dyn GasSensor>, cfg: ConcentrationSection, sample_s: f64, time_scale: f64) -> Self {
        Concentration { inner, cfg, sample_s, time_scale }
    }
}

impl GasSensor for Concentration {
    fn start(self: Box<Self>, cancel: CancellationToken) -> mpsc::Receiver<Reading> {
        let Concentration { inner, cfg, sample_s, time_scale } = *self;
        let mut raw = inner.start(cancel.clone());
        let (tx, rx) = mpsc::channel(READING_QUEUE);
        let t0 = Instant::now();
        tokio::spawn(async move {
            let mut streams: Vec<(Option<u8>, HitCounter)> = Vec::new();
            loop {
                let sample = tokio::select! {
                    _ = cancel.cancelled() => break,
                    r = raw.recv() => r,
                };
                let Some(s) = sample else { break };
                let t_ms = s.sensor_time_ms.map_or_else(
                    || s.received.saturating_duration_since(t0).as_secs_f64() * time_scale * 1000.0,
                    f64::from,
                );
                let k = match streams.iter().position(|(c, _)| *c == s.component_id) {
                    Some(k) => k,
                    None => {
                        streams.push((s.component_id, HitCounter::new(cfg.clone(), sample_s)));
                        streams.len() - 1
                    }
                };
                let Some(w) = streams[k].1.push(t_ms, s.hits) else { continue };
                let out = Reading {
                    hits: w.reading(),
                    received: s.received,
                    sensor_time_ms: Some(w.end_ms),
                    component_id: s.component_id,
                    window: Some(Arc::new(w)),
                };
                if tx.send(out).await.is_err() {
                    break;
                }
            }
        });
        rx
    }
}
