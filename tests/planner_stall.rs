//! The setpoint stream is tied to the planner's health: when the planner
//! stops vouching for it, the stream stops even though the link is alive,
//! and PX4's own offboard failsafe takes over. On tokio's paused clock,
//! so the world and the link share one virtual time.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::link::{self, Endpoint, LinkConfig, Setpoint};
use plumepilot::vehicle::{FlightMode, Vehicle};
use plumepilot_sitl::{Autopilot, EndpointSpec, Mode, SitlConfig};
use std::sync::Arc;
use std::time::Duration;

#[tokio::test(start_paused = true)]
async fn a_stalled_planner_lets_px4_fail_safe() {
    let world = plumepilot_sitl::start(SitlConfig {
        autopilot: Autopilot::Px4,
        endpoints: vec![EndpointSpec::UdpIn("127.0.0.1:0".parse().unwrap())],
        speedup: 20.0,
        ..SitlConfig::default()
    })
    .await
    .unwrap();
    let link = Arc::new(
        link::open(LinkConfig {
            vehicle_system_id: None,
            endpoint: Endpoint::UdpOut(world.local_addr(0).unwrap()),
            component_id: 191,
            default_system_id: 1,
            setpoint_hz: 10.0,
            time_scale: 20.0,
            signing: None,
            connect_timeout_s: 0.0,
        })
        .await
        .unwrap(),
    );
    let v = Vehicle::new(link.clone(), 20.0);
    assert!(v.wait_until(20.0, |t| t.pos_m.is_some()).await, "position estimate");
    let sp = Setpoint { north_m: 0.0, east_m: 0.0, down_m: -5.0 };
    // A healthy planner: vouch for the stream for a long time.
    link.set_setpoint(Some(sp), Duration::from_secs(60));
    // PX4 accepts OFFBOARD once the stream has run for a second: ask until it does.
    let offboard = tokio::time::timeout(Duration::from_secs(10), async {
        // Paced like the daemon's own retries. On the paused clock this
        // also matters: an unpaced command/ack ping-pong keeps the runtime
        // busy on I/O, and virtual time would never advance.
        while !v.ensure_mode(FlightMode::External, 1).await.ok() {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    assert!(offboard.is_ok(), "OFFBOARD accepted");
    assert!(v.arm().await.ok());
    assert!(v.wait_until(30.0, |t| t.pos_m.is_some_and(|(p, _)| p[2] < -4.5)).await, "climbed");
    // The planner stalls: its last vouch runs out after one vehicle second.
    link.refresh_health(Duration::from_millis(50));
    assert!(v.wait_until(10.0, |t| t.mode == Some(FlightMode::Hold)).await, "PX4 offboard failsafe");
    assert_eq!(world.snapshot().mode, Mode::Hold);
    // The link itself stayed up the whole time.
    assert!(v.telemetry().heard_at.is_some_and(|t| t.elapsed() < Duration::from_millis(200)));
    drop(v);
    if let Ok(l) = Arc::try_unwrap(link) {
        l.close().await;
    }
    world.shutdown().await;
}
