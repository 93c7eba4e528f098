//! Both personalities through the standard sequence: connect, arm, mode,
//! takeoff, setpoints, land or return, over real UDP and TCP on loopback.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use plumepilot_sitl::mavlink::dialects::ardupilotmega::{MavAutopilot, MavCmd, MavResult};
use plumepilot_sitl::wire::MavMessage;
use plumepilot_sitl::{Autopilot, Mode};
use std::time::Duration;

#[tokio::test(start_paused = true)]
async fn px4_offboard_sequence() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    let hb = c.wait_heartbeat(|_| true).await;
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.custom_mode, px4_mode(3, 0), "boots in POSCTL");
    // Pre-arm: no position estimate yet.
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.]).await,
        MavResult::MAV_RESULT_DENIED
    );
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    // OFFBOARD without a setpoint stream is refused.
    let offboard = [1.0, 6.0, 0.0, 0., 0., 0., 0.];
    assert_eq!(
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard).await,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    // Stream setpoints (5 Hz simulated) until OFFBOARD is accepted.
    let mut accepted = false;
    for _ in 0..40 {
        c.setpoint(0.0, 0.0, -5.0).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
        let r = c.command_retry(MavCmd::MAV_CMD_DO_SET_MODE, offboard, 1, Duration::from_millis(30)).await;
        accepted = r == Some(MavResult::MAV_RESULT_ACCEPTED);
        if accepted {
            break;
        }
    }
    assert!(accepted, "OFFBOARD accepted once setpoints streamed");
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.]).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Climb and fly to a setpoint while streaming.
    let deadline = tokio::time::Instant::now() + WAIT;
    let mut target = (0.0f32, 0.0f32);
    loop {
        c.setpoint(target.0, target.1, -5.0).await;
        let s = world.snapshot();
        if s.pos_m[2] < -4.5 {
            target = (10.0, 5.0);
        }
        if (s.pos_m[0] - 10.0).hypot(s.pos_m[1] - 5.0) < 0.5 {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "did not reach the setpoint: {s:?}");
        c.drain().await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(world.snapshot().mode, Mode::Offboard);
    // Stop streaming: PX4 leaves OFFBOARD for its failsafe (hold).
    c.wait_heartbeat(|h| h.custom_mode == px4_mode(4, 3)).await;
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).await, MavResult::MAV_RESULT_ACCEPTED);
    c.wait_heartbeat(|h| !armed(h)).await;
    let track = world.shutdown().await;
    assert!(track.iter().any(|p| p.alt_m > 4.5));
    let last = track.last().unwrap();
    assert!(!last.armed && last.alt_m < 0.1 && (last.north_m - 10.0).hypot(last.east_m - 5.0) < 1.5);
}

#[tokio::test(start_paused = true)]
async fn ardupilot_guided_sequence() {
    let (world, mut c) = world(fast(Autopilot::Ardupilot)).await;
    let hb = c.wait_heartbeat(|_| true).await;
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(hb.custom_mode, 0, "boots in STABILIZE");
    let arm = [1.0, 0., 0., 0., 0., 0., 0.];
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await,
        MavResult::MAV_RESULT_FAILED,
        "PreArm: Need Position Estimate"
    );
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    let guided = [1.0, 4.0, 0., 0., 0., 0., 0.];
    assert_eq!(c.command(MavCmd::MAV_CMD_DO_SET_MODE, guided).await, MavResult::MAV_RESULT_ACCEPTED);
    c.wait_heartbeat(|h| h.custom_mode == 4).await;
    let takeoff = [0., 0., 0., 0., 0., 0., 6.0];
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await,
        MavResult::MAV_RESULT_FAILED,
        "not armed"
    );
    assert_eq!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await, MavResult::MAV_RESULT_ACCEPTED);
    c.wait_position("takeoff altitude", |_, _, d| d < -5.5).await;
    // GUIDED position targets persist: send one, no stream.
    c.setpoint(-8.0, 12.0, -6.0).await;
    c.wait_position("guided target", |n, e, _| (n + 8.0).hypot(e - 12.0) < 0.5).await;
    assert_eq!(world.snapshot().mode, Mode::Guided);
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    c.wait_heartbeat(|h| h.custom_mode == 6).await;
    c.wait_heartbeat(|h| !armed(h)).await;
    let track = world.shutdown().await;
    let last = track.last().unwrap();
    assert!(!last.armed && last.north_m.hypot(last.east_m) < 1.5, "{last:?}");
    assert!(track.iter().any(|p| p.alt_m > 25.0), "RTL climbs to its return altitude");
}

#[tokio::test(start_paused = true)]
async fn telemetry_requests_and_unsupported_commands() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    c.wait_heartbeat(|_| true).await;
    let r = c.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0., 0., 0., 0., 0., 0.]).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    c.wait_for("AUTOPILOT_VERSION", |f| matches!(f.msg, MavMessage::AUTOPILOT_VERSION(_))).await;
    c.wait_for("PX4 wind estimate", |f| matches!(f.msg, MavMessage::WIND_COV(_))).await;
    c.wait_for("EXTENDED_SYS_STATE", |f| matches!(f.msg, MavMessage::EXTENDED_SYS_STATE(_))).await;
    c.wait_for("SYS_STATUS", |f| matches!(&f.msg, MavMessage::SYS_STATUS(s) if s.voltage_battery > 16_000))
        .await;
    // Disable GLOBAL_POSITION_INT, then ask for it at 20 Hz (simulated).
    c.wait_for("position", |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_))).await;
    let r = c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [33.0, -1.0, 0., 0., 0., 0., 0.]).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    c.drain().await;
    // 300 ms of wall time is 6 simulated seconds at this speed-up.
    assert!(
        !c.sees_within(Duration::from_millis(300), |f| matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_)))
            .await
    );
    let r = c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [33.0, 50_000.0, 0., 0., 0., 0., 0.]).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let t0 = world.snapshot().t_s;
    let mut n = 0;
    while world.snapshot().t_s < t0 + 2.0 {
        if let Some(f) = c.next(Duration::from_millis(100)).await {
            n += usize::from(matches!(f.msg, MavMessage::GLOBAL_POSITION_INT(_)));
        }
    }
    assert!((30..=50).contains(&n), "{n} GLOBAL_POSITION_INT in 2 simulated seconds at 20 Hz");
    let r = c.command(MavCmd::MAV_CMD_DO_SET_SERVO, [1.0; 7]).await;
    assert_eq!(r, MavResult::MAV_RESULT_UNSUPPORTED);
    world.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn gas_sensor_publishes_one_reading_per_interval() {
    let (world, mut c) = world(fast(Autopilot::Px4)).await;
    let mut readings = Vec::new();
    while readings.len() < 5 {
        let f = c.wait_for("GAS_HITS", |f| matches!(f.msg, MavMessage::NAMED_VALUE_INT(_))).await;
        assert_eq!(f.component_id, 158);
        if let MavMessage::NAMED_VALUE_INT(v) = f.msg {
            assert_eq!(v.name.to_str().unwrap().trim_end_matches('\0'), "GAS_HITS");
            readings.push(v.time_boot_ms);
        }
    }
    for w in readings.windows(2) {
        assert_eq!(w[1] - w[0], 1000, "one reading per simulated second: {readings:?}");
    }
    world.shutdown().await;
}

// Real sockets on the real clock: with a paused clock the runtime jumps
// time ahead whenever it waits on the kernel's sockets, so a loaded machine
// made the waits below time out in virtual seconds.
#[tokio::test]
async fn tcp_and_udpout_endpoints() {
    use plumepilot_sitl::wire::encode;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    // udpout: the vehicle sends first, to a socket we bound.
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let cfg = plumepilot_sitl::SitlConfig {
        endpoints: vec![
            plumepilot_sitl::EndpointSpec::UdpOut(gcs.local_addr().unwrap()),
            "tcpin:127.0.0.1:0".parse().unwrap(),
        ],
        ..fast(Autopilot::Ardupilot)
    };
    let world = plumepilot_sitl::start(cfg).await.unwrap();
    let mut buf = vec![0u8; 2048];
    let (len, _) = tokio::time::timeout(WAIT, gcs.recv_from(&mut buf)).await.unwrap().unwrap();
    assert!(!plumepilot_sitl::wire::decode_datagram(&buf[..len]).is_empty());
    let mut tcp = tokio::net::TcpStream::connect(world.local_addr(1).unwrap()).await.unwrap();
    let cmd = plumepilot_sitl::mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 5.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    };
    // Wait for the position estimate, then ask for LOITER over TCP.
    tokio::time::timeout(WAIT, async {
        while !world.snapshot().position_valid {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .unwrap();
    tcp.write_all(&encode(255, 190, 0, &MavMessage::COMMAND_LONG(cmd))).await.unwrap();
    let mut got = Vec::new();
    let ack = tokio::time::timeout(WAIT, async {
        loop {
            let mut chunk = [0u8; 1024];
            let n = tcp.read(&mut chunk).await.unwrap();
            got.extend_from_slice(&chunk[..n]);
            for f in plumepilot_sitl::wire::decode_datagram(&got) {
                if let MavMessage::COMMAND_ACK(a) = f.msg {
                    return a;
                }
            }
        }
    })
    .await
    .unwrap();
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    // The snapshot follows at the world's next tick.
    tokio::time::timeout(WAIT, async {
        while world.snapshot().mode != Mode::Hold {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .unwrap();
    world.shutdown().await;
}

#[cfg(unix)]
// Real time: the pseudo-terminal is written by a thread outside the runtime.
#[tokio::test]
async fn sensor_lines_on_a_pseudo_terminal() {
    use tokio::io::AsyncBufReadExt;
    let mut cfg = fast(Autopilot::Px4);
    cfg.sensor.pty = true;
    let (world, _c) = world(cfg).await;
    let path = world.sensor_pty().unwrap().to_path_buf();
    let file = tokio::fs::File::open(&path).await.unwrap();
    let mut lines = tokio::io::BufReader::new(file).lines();
    for _ in 0..3 {
        let line = tokio::time::timeout(WAIT, lines.next_line()).await.unwrap().unwrap().unwrap();
        let hits: u32 = line.trim().parse().unwrap();
        assert!(hits <= 6, "capped at the true flux's hmax: {hits}");
    }
    world.shutdown().await;
}
