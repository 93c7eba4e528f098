//! Opening the links beside the autopilot's: the ground station's (with
//! the vehicle's frames relayed to it) and the fleet's.

use super::MissionError;
use super::config::{FileConfig, SensorKind};
use super::fleet::{self, Fleet, FleetSection};
use crate::link::{self, Link, LinkConfig, Outbound};
use crate::sensor::{self, GasSensor};
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

/// The gas sensor of `[sensor]`, opened (a serial port now, so a wrong
/// path is an error at start-up).
pub(super) fn gas_sensor(
    cfg: &FileConfig,
    link: &Link,
    time_scale: f64,
) -> Result<Box<dyn GasSensor>, MissionError> {
    let s = &cfg.sensor;
    // In a fleet the other vehicles' sensors are heard too: only our
    // vehicle's readings count unless the config names a source.
    let named = || -> Box<dyn GasSensor> {
        let system = s.source_system.or(cfg.fleet.as_ref().map(|f| f.system_id));
        Box::new(sensor::MavlinkNamedValue::new(link, &s.name, system, s.source_component))
    };
    let serial = |path: &std::path::Path| -> Result<Box<dyn GasSensor>, MissionError> {
        Ok(Box::new(sensor::SerialLine::open(path, s.baud)?))
    };
    Ok(match (s.kind, &s.serial_path) {
        (SensorKind::Mavlink, _) => named(),
        (SensorKind::Serial, path) => serial(path.as_deref().unwrap_or(std::path::Path::new("")))?,
        (SensorKind::Concentration, path) => {
            let inner = match path {
                Some(p) => serial(p)?,
                None => named(),
            };
            Box::new(sensor::Concentration::new(inner, s.concentration.clone(), s.sample_s, time_scale))
        }
    })
}

/// The ground station's link of `[link] gcs`, if any, relaying every frame
/// of the vehicle's `link` to it until `cancel`.
pub(super) async fn ground_station(
    cfg: &FileConfig,
    time_scale: f64,
    link: &Arc<Link>,
    cancel: &CancellationToken,
) -> Result<Option<Arc<Link>>, MissionError> {
    let Some(endpoint) = &cfg.link.gcs else { return Ok(None) };
    let g = link::open(LinkConfig {
        endpoint: endpoint.clone(),
        component_id: cfg.link.component_id,
        default_system_id: cfg.link.system_id,
        vehicle_system_id: None,
        setpoint_hz: cfg.link.setpoint_hz,
        time_scale,
        signing: None,
        connect_timeout_s: cfg.link.connect_timeout_s,
    })
    .await?;
    let g = Arc::new(g);
    // Relay the vehicle's frames to the ground station.
    let mut frames = link.subscribe_raw();
    let (to, stop) = (g.clone(), cancel.clone());
    tokio::spawn(async move {
        loop {
            let frame = tokio::select! {
                _ = stop.cancelled() => break,
                f = frames.recv() => f,
            };
            match frame {
                Ok(bytes) => {
                    if !to.send(Outbound::Raw(bytes)).await {
                        break;
                    }
                }
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
            }
        }
    });
    Ok(Some(g))
}

/// The fleet link of `section`: on the autopilot `link`, or on an endpoint
/// of its own; `resumed` are the observations a log already holds.
pub(super) async fn fleet(
    cfg: &FileConfig,
    section: &FleetSection,
    key: [u8; 32],
    link: &Arc<Link>,
    n_hits: usize,
    time_scale: f64,
    resumed: &[fleet::SharedObservation],
) -> Result<Fleet, MissionError> {
    let carrier = match &section.endpoint {
        None => link.clone(),
        Some(endpoint) => Arc::new(
            link::open(LinkConfig {
                endpoint: endpoint.clone(),
                component_id: cfg.link.component_id,
                default_system_id: section.system_id,
                vehicle_system_id: Some(section.system_id),
                setpoint_hz: cfg.link.setpoint_hz,
                time_scale,
                signing: None,
                connect_timeout_s: cfg.link.connect_timeout_s,
            })
            .await?,
        ),
    };
    Ok(Fleet::start(cfg, section, key, carrier, n_hits, time_scale, resumed))
}
