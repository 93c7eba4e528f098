//! The `plumepilot-sitl` binary: help text, start-up lines, bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plumepilot-sitl"))
}

#[test]
fn help_documents_every_option() {
    let out = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for opt in [
        "--mavlink",
        "--autopilot",
        "--speedup",
        "--system-id",
        "--seed",
        "--home",
        "--source-ned",
        "--flux",
        "--wind-from-deg",
        "--cell-m",
        "--plume-v",
        "--plume-d",
        "--wind-offset-deg",
        "--zero-probability",
        "--sensor-name",
        "--sensor-component",
        "--sample-s",
        "--sensor-pty",
        "--concentration",
        "--background-ppm",
        "--noise-ppm",
        "--response-s",
        "--drift-ppm-per-min",
        "--whiff-ppm",
        "--sensor-hz",
        "--ekf-ready-s",
        "--battery-s",
        "--offboard-loss",
        "--fault-at",
        "--track",
        "--duration-s",
        "--drones",
    ] {
        assert!(help.contains(opt), "--help lacks {opt}");
    }
}

#[test]
fn bad_input_is_one_clear_line() {
    for (args, needle) in [
        (vec!["--mavlink", "udp:1.2.3.4"], "invalid endpoint"),
        (vec!["--mavlink", "udpin:127.0.0.1:0", "--autopilot", "inav"], "--autopilot"),
        (vec!["--mavlink", "udpin:127.0.0.1:0", "--fault-at", "3:warp"], "unknown fault name"),
        (vec!["--mavlink", "udpin:127.0.0.1:0", "--speedup", "0"], "speedup"),
    ] {
        let out = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"));
    }
}

#[test]
fn prints_bound_ports_and_writes_the_track() {
    let dir = tempfile::tempdir().unwrap();
    let track = dir.path().join("track.jsonl");
    let mut child = bin()
        .args(["--mavlink", "udpin:127.0.0.1:0", "--speedup", "50", "--duration-s", "5", "--track"])
        .arg(&track)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.starts_with("endpoint udpin 127.0.0.1:"), "{first}");
    assert!(!first.trim().ends_with(":0"));
    assert!(child.wait().unwrap().success());
    let lines = std::fs::read_to_string(&track).unwrap();
    assert!(lines.lines().count() >= 40, "10 Hz track of 5 simulated seconds");
}

#[test]
fn drones_run_one_vehicle_each_on_a_mesh() {
    let out = bin()
        .args(["--mavlink", "udpin:127.0.0.1:0", "--drones", "3", "--speedup", "50", "--duration-s", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for k in 1..=3 {
        assert!(text.contains(&format!("vehicle {k} endpoint udpin 127.0.0.1:")), "{text}");
        assert!(
            text.lines().any(|l| l.starts_with(&format!("vehicle {k} ")) && l.ends_with("(mesh)")),
            "{text}"
        );
    }
    let bad = bin().args(["--mavlink", "udpin:127.0.0.1:0", "--drones", "0"]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--drones"));
}
