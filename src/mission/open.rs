//! Opening the links beside the autopilot's: the ground station's (with
//! the vehicle's frames relayed to it) and the fleet's.

use super::MissionError;
use super::config::FileConfig;
use super::fleet::{self, Fleet, FleetSection};
use crate::link::{self, Link, LinkConfig, Outbound};
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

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
