//! The daemon killed mid-survey and restarted with `--resume`: the belief is
//! rebuilt from the flight log, control is retaken from the hovering
//! vehicle, and the survey finishes with no observation lost or counted twice.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::link::Endpoint;
use plumepilot::mission;
use plumepilot::mission::config::FileConfig;
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot_sitl::{Autopilot, EndpointSpec, Mode, SitlConfig};
use std::sync::Arc;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

#[tokio::test(start_paused = true)]
async fn killed_and_resumed_from_its_log() {
    let world = plumepilot_sitl::start(SitlConfig {
        autopilot: Autopilot::Px4,
        endpoints: vec![EndpointSpec::UdpIn("127.0.0.1:0".parse().unwrap())],
        speedup: 25.0,
        ..SitlConfig::default()
    })
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut cfg = FileConfig::default();
    cfg.link.autopilot = Endpoint::UdpOut(world.local_addr(0).unwrap());
    cfg.log.path = log.clone();

    // First run: killed (its task aborted, no clean-up) after step 6.
    let at_six = Arc::new(tokio::sync::Notify::new());
    let notify = at_six.clone();
    let first_cfg = cfg.clone();
    let first = tokio::spawn(async move {
        mission::fly(&first_cfg, 25.0, None, CancellationToken::new(), move |s| {
            if s.step == 6 {
                notify.notify_one();
            }
        })
        .await
    });
    tokio::time::timeout(Duration::from_secs(60), at_six.notified()).await.expect("six steps");
    first.abort();
    let _ = first.await;
    // Without setpoints PX4 falls back to its failsafe hold.
    tokio::time::timeout(Duration::from_secs(20), async {
        while world.snapshot().mode != Mode::Hold {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("vehicle holds after the daemon dies");
    let before = read_log(&log).unwrap();
    let logged = before.iter().filter(|r| matches!(r, LogRecord::Observation { .. })).count();
    assert!(logged >= 7, "{logged} observations before the kill");

    // Second run: resume from the log.
    let summary = tokio::time::timeout(
        Duration::from_secs(120),
        mission::fly(&cfg, 25.0, Some(log.as_path()), CancellationToken::new(), |_| {}),
    )
    .await
    .unwrap()
    .unwrap();
    assert!(summary.completed, "{}", summary.reason);
    assert!(summary.steps > logged && summary.steps <= 61, "{}", summary.steps);
    let records = read_log(&log).unwrap();
    let steps = common::logged_steps(&records);
    assert_eq!(steps, (0..summary.steps).collect::<Vec<_>>(), "no observation lost or counted twice");
    assert_eq!(records.iter().filter(|r| matches!(r, LogRecord::Start { .. })).count(), 1);
    assert!(
        records
            .iter()
            .any(|r| matches!(r, LogRecord::Event { what, .. } if what.starts_with("resumed from the log")))
    );
    // The first run's observations are untouched.
    assert_eq!(&records[..before.len()], &before[..]);
    let track = world.shutdown().await;
    let last = track.last().unwrap();
    assert!(!last.armed && last.north_m.hypot(last.east_m) < 2.0, "{last:?}");
}

#[test]
fn resume_refuses_a_log_of_another_model() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("x.jsonl");
    std::fs::write(&log, "{\"type\":\"event\",\"t_s\":0.0,\"what\":\"x\"}\n").unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[link]\nautopilot = \"udpout:127.0.0.1:9\"\nconnect_timeout_s = 1.0\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["fly", "--config"])
        .arg(&cfg)
        .arg("--resume")
        .arg(&log)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no start record"), "{err}");
}
