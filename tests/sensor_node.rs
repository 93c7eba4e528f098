//! `plumepilot fly` through a complete survey using only two separate
//! processes: the sitl vehicle as "the real autopilot" (no sensor of its own)
//! and the `plumepilot-sitl sensor` node, over loopback.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::flightlog::{LogRecord, read_log};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The `plumepilot-sitl` binary beside ours (built here if this test runs
/// without the rest of the workspace).
fn sitl() -> std::path::PathBuf {
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_plumepilot")).with_file_name("plumepilot-sitl");
    let built = Command::new(env!("CARGO"))
        .args(["build", "--quiet", "-p", "plumepilot-sitl", "--bin", "plumepilot-sitl"])
        .status()
        .unwrap();
    assert!(built.success() && bin.exists(), "cannot build {}", bin.display());
    bin
}

/// Ends a child we started, politely (SIGINT), then for sure.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-INT", &self.0.id().to_string()]).status();
        for _ in 0..50 {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn first_line(child: &mut Child) -> String {
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    line
}

#[test]
fn fly_against_a_separate_vehicle_and_sensor_node() {
    let dir = tempfile::tempdir().unwrap();
    let sitl = sitl();
    let mut vehicle = Command::new(&sitl)
        .args(["--mavlink", "udpin:127.0.0.1:0", "--no-sensor", "--speedup", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let line = first_line(&mut vehicle);
    let _vehicle = Proc(vehicle);
    let addr = line.trim().strip_prefix("endpoint udpin ").unwrap().to_string();
    // The source two cells downwind and one across of the start (wind from the west).
    let mut sensor = Command::new(&sitl)
        .args(["sensor", "--mavlink", &format!("udpout:{addr}"), "--speedup", "20"])
        .args(["--source-ned=-10,20", "--flux", "4", "--wind-from-deg", "270"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    assert!(first_line(&mut sensor).starts_with("sensor 127.0.0.1:"));
    let _sensor = Proc(sensor);
    let log = dir.path().join("fly.jsonl");
    let cfg = dir.path().join("fly.toml");
    std::fs::write(
        &cfg,
        format!(
            "[link]\nautopilot = \"udpout:{addr}\"\n\n[survey]\nwind_from_deg = 270.0\n\n[log]\npath = \"{}\"\n",
            log.display()
        ),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["fly", "--time-scale", "20", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("estimate: cell"), "{stdout}");
    let records = read_log(&log).unwrap();
    let hits: Vec<usize> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { hits, .. } => Some(*hits),
            _ => None,
        })
        .collect();
    assert_eq!(hits.len(), 21);
    // Readings came from the node's plume: a flux-4 source two cells from the
    // start gives hits somewhere along the survey.
    assert!(hits.iter().any(|&h| h > 0), "{hits:?}");
    assert!(matches!(records.last(), Some(LogRecord::End { reason, .. }) if reason == "completed"));
}
