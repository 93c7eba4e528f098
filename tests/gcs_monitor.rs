//! A ground station follows a simulated survey: `docs/gcs_monitor.py`
//! (pymavlink) listens on UDP, `plumepilot demo --gcs` sends it the
//! daemon's telemetry, and what it printed must match the survey.
//!
//! Needs `PLUMEPILOT_PYTHON` (set by tests/run-all.sh); skipped with a
//! message without it, except in CI, where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn pymavlink_monitor_prints_the_live_estimate() {
    let Some(python) = std::env::var_os("PLUMEPILOT_PYTHON") else {
        assert!(std::env::var_os("CI").is_none(), "CI must run the monitor test: run tests/run-all.sh");
        eprintln!("skipped: PLUMEPILOT_PYTHON is not set (tests/run-all.sh sets it)");
        return;
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/gcs_monitor.py");
    let mut monitor = Command::new(python)
        .args([script, "--listen", "udpin:127.0.0.1:0", "--exit-on-estimate", "--timeout", "120"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(monitor.stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    let addr = first.trim().strip_prefix("listening ").expect("monitor prints its port").to_string();
    let dir = tempfile::tempdir().unwrap();
    // The cell belief and its cell rule (60 moves): this test is about the
    // telemetry, and on the wall clock it must not hang on the position
    // belief's decision time (about 10 ms a decision, 100 times the cell
    // belief's) on a loaded 2-core machine.
    let config = dir.path().join("cell.toml");
    std::fs::write(
        &config,
        "[belief]\nsource_hypotheses = 1\ntemper = 0.8\n\n[survey.stop]\non = \"location\"\nmax_steps = 60\n",
    )
    .unwrap();
    let demo = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args([
            "demo",
            "--json",
            "--seed",
            "3",
            // Real time, as a ground station needs. Beside pymavlink
            // parsing every relayed frame, 2 cores are busy. At 5x a stall
            // must last 200 ms to miss the mock PX4's 1 s offboard deadline.
            // On a slow VM, 25x failed in CI rehearsals, and so did 10x in
            // 3 of 5 idle runs.
            "--speedup",
            "5",
            "--gcs",
            &format!("udpout:{addr}"),
            "--log",
        ])
        .arg(dir.path().join("d.jsonl"))
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert!(demo.status.success(), "{}", String::from_utf8_lossy(&demo.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&demo.stdout).unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while monitor.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "monitor did not see the final estimate");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut printed = String::new();
    out.read_to_string(&mut printed).unwrap();
    let steps = printed.lines().filter(|l| l.starts_with("step ")).count();
    let flown = summary["steps"].as_u64().unwrap() as usize;
    assert!(steps + 2 >= flown, "{steps} of {flown} live estimates over loopback UDP:\n{printed}");
    // The end: its reason and the answer, before the estimate.
    let end = format!("PP: survey end: {}", summary["reason"].as_str().unwrap());
    let answer = format!("PP: answer {},{} p=", summary["answer"]["cell"][0], summary["answer"]["cell"][1]);
    let at = |s: &str| printed.find(s).unwrap_or_else(|| panic!("{s} not in:\n{printed}"));
    assert!(at(&end) < at(&answer) && at(&answer) < at("PP: estimate"), "{printed}");
    // The answer in metres, as text and as values, before the estimate.
    assert!(at(&answer) < at("PP: position N") && at("PP: position N") < at("PP: estimate"), "{printed}");
    let want_r95 = summary["position"]["radius_95_m"].as_f64().unwrap();
    let line = printed.lines().find(|l| l.starts_with("answer N")).unwrap_or_else(|| panic!("{printed}"));
    let r95: f64 = line.split("within ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!(
        (r95 - want_r95).abs() < 0.06 && at(line) < at("PP: estimate"),
        "{line} against {want_r95}:\n{printed}"
    );
    let e = &summary["estimate"];
    let want = format!("PP: estimate {},{} flux {}", e["i"], e["j"], e["flux"].as_f64().unwrap());
    assert!(printed.contains(&want), "{want} not in:\n{printed}");
    assert!(printed.contains("status[5] PP: armed; climbing to survey altitude"), "{printed}");
}
