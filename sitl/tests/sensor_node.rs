//! The sensor node against the simulated vehicle: it publishes readings
//! from the vehicle's telemetry, pauses when the link drops (never making up
//! a reading for a position it has not received) and carries on afterwards.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use plumepilot_sitl::sensor_node::{self, PositionSource, SensorNodeConfig};
use plumepilot_sitl::wire::MavMessage;
use plumepilot_sitl::{Autopilot, EndpointSpec, FaultEvent, Home, SensorConfig, SitlConfig};
use std::time::Duration;

async fn wait_sim(world: &plumepilot_sitl::SitlHandle, until_s: f64) {
    tokio::time::timeout(WAIT, async {
        while world.snapshot().t_s < until_s {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .unwrap();
}

fn node_cfg(addr: std::net::SocketAddr, position: PositionSource) -> SensorNodeConfig {
    SensorNodeConfig {
        endpoint: EndpointSpec::UdpOut(addr),
        plume: plumepilot_sitl::plume::PlumeConfig {
            source_north_m: 5.0,
            source_east_m: 5.0,
            ..Default::default()
        },
        sensor: SensorConfig::default(),
        position,
        speedup: 20.0,
        max_position_age_s: 0.5,
        seed: 3,
        vehicle_system_id: None,
    }
}

#[tokio::test]
async fn publishes_pauses_on_link_loss_and_resumes() {
    let mut cfg = SitlConfig { autopilot: Autopilot::Px4, speedup: 20.0, ..SitlConfig::default() };
    cfg.sensor.enabled = false;
    let (world, mut client) = world(cfg).await;
    let node =
        sensor_node::start(node_cfg(world.local_addr(0).unwrap(), PositionSource::Local)).await.unwrap();
    // The world forwards the node's readings to the other peer (this client).
    let f = client.wait_for("forwarded reading", |f| matches!(f.msg, MavMessage::NAMED_VALUE_INT(_))).await;
    assert_eq!(f.component_id, 158);
    assert_eq!(f.system_id, 1, "published as a component of the vehicle");
    let t0 = world.snapshot().t_s;
    wait_sim(&world, t0 + 3.0).await;
    assert!(node.readings() >= 2);
    world.inject(FaultEvent::Blackout(6.0)).await;
    let t1 = world.snapshot().t_s;
    wait_sim(&world, t1 + 1.0).await;
    let during_start = node.readings();
    wait_sim(&world, t1 + 5.5).await;
    let during_end = node.readings();
    assert!(during_end <= during_start + 1, "no readings without positions: {during_start} -> {during_end}");
    wait_sim(&world, t1 + 11.0).await;
    assert!(node.readings() >= during_end + 3, "readings resume after the link returns");
    node.shutdown().await;
    world.shutdown().await;
}

#[tokio::test]
async fn global_position_source() {
    let mut cfg = SitlConfig { autopilot: Autopilot::Ardupilot, speedup: 20.0, ..SitlConfig::default() };
    cfg.sensor.enabled = false;
    let (world, _client) = world(cfg).await;
    let home = Home::default();
    let position = PositionSource::Global { lat_deg: home.lat_deg, lon_deg: home.lon_deg };
    let node = sensor_node::start(node_cfg(world.local_addr(0).unwrap(), position)).await.unwrap();
    // Positions exist once the estimator is ready (3 simulated seconds).
    wait_sim(&world, 9.0).await;
    assert!(node.readings() >= 3, "{}", node.readings());
    node.shutdown().await;
    world.shutdown().await;
}
