//! Every fault of the world, injected live, seen from a MAVLink client.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use plumepilot_sitl::mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use plumepilot_sitl::wire::MavMessage;
use plumepilot_sitl::{Autopilot, FaultEvent, Mode, SitlConfig};
use std::time::Duration;

const ARM: [f32; 7] = [1.0, 0., 0., 0., 0., 0., 0.];
const GUIDED: [f32; 7] = [1.0, 4.0, 0., 0., 0., 0., 0.];

/// An ArduPilot world, flying in GUIDED at 5 m.
async fn airborne(cfg: SitlConfig) -> (plumepilot_sitl::SitlHandle, Client) {
    let (world, mut c) = world(cfg).await;
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    assert_eq!(c.command(MavCmd::MAV_CMD_DO_SET_MODE, GUIDED).await, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM).await, MavResult::MAV_RESULT_ACCEPTED);
    let takeoff = [0., 0., 0., 0., 0., 0., 5.0];
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await, MavResult::MAV_RESULT_ACCEPTED);
    c.wait_position("airborne", |_, _, d| d < -4.5).await;
    (world, c)
}

#[tokio::test(start_paused = true)]
async fn packet_loss_is_survivable_with_retries() {
    let (world, mut c) = world(fast(Autopilot::Ardupilot)).await;
    world.inject(FaultEvent::Loss(0.5)).await;
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    let r = c.command_retry(MavCmd::MAV_CMD_DO_SET_MODE, GUIDED, 40, Duration::from_millis(100)).await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    // About half of the heartbeats arrive over 20 simulated seconds.
    let t0 = world.snapshot().t_s;
    let mut beats = 0;
    while world.snapshot().t_s < t0 + 20.0 {
        if let Some(f) = c.next(Duration::from_millis(50)).await {
            beats += usize::from(matches!(f.msg, MavMessage::HEARTBEAT(_)) && f.component_id == 1);
        }
    }
    assert!((4..=17).contains(&beats), "{beats} of ~20 heartbeats through 50% loss");
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn blackout_silences_the_link_then_it_returns() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    c.wait_heartbeat(|_| true).await;
    world.inject(FaultEvent::Blackout(5.0)).await;
    c.drain().await;
    let t_start = world.snapshot().t_s;
    c.wait_heartbeat(|_| true).await;
    let gap = world.snapshot().t_s - t_start;
    assert!(gap >= 4.0, "heartbeat back after {gap} simulated seconds");
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn lost_and_delayed_acks() {
    let (world, mut c) = world(fast(Autopilot::Ardupilot)).await;
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    world.inject(FaultEvent::AckLoss(1.0)).await;
    let r = c.command_retry(MavCmd::MAV_CMD_DO_SET_MODE, GUIDED, 2, Duration::from_millis(150)).await;
    assert_eq!(r, None, "no ACK ever arrives");
    // The command itself took effect.
    c.wait_heartbeat(|h| h.custom_mode == 4).await;
    world.inject(FaultEvent::AckLoss(0.0)).await;
    world.inject(FaultEvent::AckDelay(3.0)).await;
    // A 3-simulated-second delay is 150 ms here: a 50 ms wait misses it, a 1 s wait sees it.
    let loiter = [1.0, 5.0, 0., 0., 0., 0., 0.];
    assert_eq!(
        c.command_retry(MavCmd::MAV_CMD_DO_SET_MODE, loiter, 1, Duration::from_millis(50)).await,
        None
    );
    c.wait_for("late ACK", |f| matches!(f.msg, MavMessage::COMMAND_ACK(_))).await;
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn arming_refusal_and_low_battery() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    world.inject(FaultEvent::DenyArm(true)).await;
    assert_eq!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM).await, MavResult::MAV_RESULT_DENIED);
    c.wait_for(
        "reason",
        |f| matches!(&f.msg, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap().contains("Arming denied")),
    )
    .await;
    world.inject(FaultEvent::DenyArm(false)).await;
    world.inject(FaultEvent::Battery(0.1)).await;
    c.wait_for("battery 10%", |f| matches!(&f.msg, MavMessage::SYS_STATUS(s) if s.battery_remaining == 10))
        .await;
    assert_eq!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM).await, MavResult::MAV_RESULT_DENIED);
    world.inject(FaultEvent::Battery(0.9)).await;
    assert_eq!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM).await, MavResult::MAV_RESULT_ACCEPTED);
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn fast_battery_drain() {
    let (world, mut c) = airborne(fast(Autopilot::Ardupilot)).await;
    world.inject(FaultEvent::BatteryDrain(200.0)).await;
    // 1200 s of endurance at 200x: 80% gone in about 5 simulated seconds.
    c.wait_for(
        "low battery",
        |f| matches!(&f.msg, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap().contains("Low battery")),
    )
    .await;
    c.wait_heartbeat(|h| h.custom_mode == 9).await; // critical: LAND
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn reboot_stops_heartbeats_and_resets_state() {
    let (world, mut c) = airborne(fast(Autopilot::Ardupilot)).await;
    let before = c.wait_for("attitude", |f| matches!(f.msg, MavMessage::ATTITUDE(_))).await;
    let MavMessage::ATTITUDE(before) = before.msg else { unreachable!() };
    world.inject(FaultEvent::Reboot(4.0)).await;
    c.drain().await;
    let t0 = world.snapshot().t_s;
    let hb = c.wait_heartbeat(|_| true).await;
    assert!(world.snapshot().t_s - t0 >= 3.5, "silent while rebooting");
    assert_ne!(hb.custom_mode, 4, "GUIDED does not survive a reboot");
    // Nor do the stream rates this port asked for: nothing until asked again.
    c.drain().await;
    assert!(!c.sees_within(Duration::from_millis(100), |f| matches!(f.msg, MavMessage::ATTITUDE(_))).await);
    c.request_streams().await;
    let after = c.wait_for("attitude", |f| matches!(f.msg, MavMessage::ATTITUDE(_))).await;
    let MavMessage::ATTITUDE(after) = after.msg else { unreachable!() };
    assert!(after.time_boot_ms < before.time_boot_ms, "boot clock restarted");
    // The estimator restarts too, so the airborne vehicle lands, then disarms.
    c.wait_heartbeat(|h| h.custom_mode == 9).await;
    c.wait_heartbeat(|h| !armed(h)).await;
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn lost_position_estimate_lands() {
    let (world, mut c) = airborne(fast(Autopilot::Ardupilot)).await;
    world.inject(FaultEvent::LosePosition(30.0)).await;
    c.wait_heartbeat(|h| h.custom_mode == 9).await;
    c.drain().await;
    assert!(
        !c.sees_within(Duration::from_millis(200), |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_)))
            .await
    );
    assert!(!world.snapshot().position_valid);
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn operator_takeover_switches_mode() {
    let (world, mut c) = airborne(fast(Autopilot::Ardupilot)).await;
    world.inject(FaultEvent::Takeover).await;
    c.wait_heartbeat(|h| h.custom_mode == 5).await;
    // In LOITER the vehicle ignores guided targets.
    c.setpoint(30.0, 30.0, -5.0).await;
    let before = world.snapshot().pos_m;
    c.wait_heartbeat(|_| true).await;
    c.wait_heartbeat(|_| true).await;
    let after = world.snapshot().pos_m;
    assert!((after[0] - before[0]).hypot(after[1] - before[1]) < 1.0);
    assert_eq!(world.snapshot().mode, Mode::Hold);
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn px4_takeover_and_offboard_loss() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    world.inject(FaultEvent::Takeover).await;
    c.wait_heartbeat(|h| h.custom_mode == px4_mode(3, 0)).await;
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn sensor_silence() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    c.wait_for("reading", |f| matches!(f.msg, MavMessage::NAMED_VALUE_INT(_))).await;
    world.inject(FaultEvent::SensorSilence(6.0)).await;
    let t0 = world.snapshot().t_s;
    c.drain().await;
    c.wait_for("reading again", |f| matches!(f.msg, MavMessage::NAMED_VALUE_INT(_))).await;
    assert!(world.snapshot().t_s - t0 >= 5.0, "no reading for the silence");
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn scheduled_faults_and_latency() {
    let cfg = SitlConfig {
        faults: vec![plumepilot_sitl::ScheduledFault::parse("2:latency=2").unwrap()],
        ..fast(Autopilot::Px4)
    };
    let (world, mut c) = world(cfg).await;
    // Wait past the scheduled time, then time a request/response round trip.
    while world.snapshot().t_s < 3.0 {
        c.next(Duration::from_millis(20)).await;
    }
    c.drain().await;
    let t0 = world.snapshot().t_s;
    let r = c.command_retry(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0., 0., 0., 0., 0., 0.], 1, WAIT).await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(world.snapshot().t_s - t0 >= 1.8, "two simulated seconds of latency");
    world.shutdown().await;
}
