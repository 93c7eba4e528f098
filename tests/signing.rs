//! MAVLink 2 message signing on the autopilot link: a survey flies with a
//! shared key, a wrong key hears nothing, a bad key file is refused.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::demo::{DemoOptions, run};
use plumepilot::link::Endpoint;
use plumepilot::mission::config::FileConfig;
use plumepilot::mission::{self, MissionError};
use plumepilot_sitl::{Autopilot, EndpointSpec, SitlConfig};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

const KEY: &str = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff";

#[tokio::test(start_paused = true)]
async fn a_signed_survey_flies() {
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("key.hex");
    std::fs::write(&key, format!("{KEY}\n")).unwrap();
    let mut base = FileConfig::default();
    base.link.signing_key_file = Some(key);
    let opts = DemoOptions {
        base,
        speedup: 25.0,
        seed: 4,
        log: dir.path().join("s.jsonl"),
        ..DemoOptions::default()
    };
    let r = tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .unwrap()
        .unwrap();
    assert!(r.mission.completed, "{}", r.mission.reason);
    assert!(r.mission.steps >= 2, "{}", r.mission.steps);
}

#[tokio::test(start_paused = true)]
async fn a_wrong_key_hears_no_autopilot() {
    let world = plumepilot_sitl::start(SitlConfig {
        autopilot: Autopilot::Ardupilot,
        endpoints: vec![EndpointSpec::UdpIn("127.0.0.1:0".parse().unwrap())],
        speedup: 25.0,
        signing_key: Some([7u8; 32]),
        ..SitlConfig::default()
    })
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("key.bin");
    std::fs::write(&key, [9u8; 32]).unwrap();
    let mut cfg = FileConfig::default();
    cfg.link.autopilot = Endpoint::UdpOut(world.local_addr(0).unwrap());
    cfg.link.signing_key_file = Some(key);
    cfg.link.connect_timeout_s = 5.0;
    cfg.log.path = dir.path().join("w.jsonl");
    let r = mission::fly(&cfg, 25.0, None, CancellationToken::new(), |_| {}).await;
    assert!(matches!(r, Err(MissionError::NoAutopilot(..))), "{:?}", r.map(|s| s.reason));
    world.shutdown().await;
}

#[test]
fn a_bad_key_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("key.txt");
    std::fs::write(&key, "not a key").unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        format!("[link]\nautopilot = \"udpout:127.0.0.1:9\"\nsigning_key_file = \"{}\"\n", key.display()),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["fly", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("link.signing_key_file"), "{err}");
}
