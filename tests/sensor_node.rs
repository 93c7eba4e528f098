//! `plumepilot fly` through a complete survey using only two separate
//! processes: the sitl vehicle as "the real autopilot" (no sensor of its own)
//! and the `plumepilot-sitl sensor` node, over loopback.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::mission::flightlog::{LogRecord, read_log};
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

/// Simulated seconds per wall second, for all three processes. They run in
/// real time, each on its own clock, so the margin for a scheduling stall
/// is the mock PX4's 1 s offboard timeout divided by this: 100 ms. 20x left
/// 50 ms, which a noisy 2-core VM has been seen to exceed.
const SPEEDUP: &str = "10";

/// Starts `plumepilot-sitl ARGS`, piping stdout.
fn spawn(sitl: &std::path::Path, args: &[&str]) -> Child {
    Command::new(sitl).args(args).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap()
}

/// Starts the sitl vehicle on a free UDP port: the process and its address.
fn vehicle(sitl: &std::path::Path, extra: &[&str]) -> (Proc, String) {
    let mut args = vec!["--mavlink", "udpin:127.0.0.1:0", "--speedup", SPEEDUP];
    args.extend_from_slice(extra);
    let mut child = spawn(sitl, &args);
    let line = first_line(&mut child);
    let addr = line.trim().strip_prefix("endpoint udpin ").expect("endpoint line").to_string();
    (Proc(child), addr)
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
    let (_vehicle, addr) = vehicle(&sitl, &["--no-sensor"]);
    // The source two cells downwind and one across of the start (wind from the west).
    let target = format!("udpout:{addr}");
    let mut sensor = spawn(
        &sitl,
        &[
            "sensor",
            "--mavlink",
            &target,
            "--speedup",
            SPEEDUP,
            "--source-ned=-10,20",
            "--flux",
            "4",
            "--wind-from-deg",
            "270",
        ],
    );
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
        .args(["fly", "--time-scale", SPEEDUP, "--config"])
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
    assert!((2..=151).contains(&hits.len()), "{}", hits.len());
    // Readings came from the node's plume: a flux-4 source two cells from the
    // start gives hits somewhere along the survey.
    assert!(hits.iter().any(|&h| h > 0), "{hits:?}");
    assert!(matches!(records.last(), Some(LogRecord::End { reason, steps, .. })
        if (reason == "sure" || reason == "budget: steps") && *steps == hits.len()));
}

#[test]
fn sigint_holds_flushes_and_exits_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let sitl = sitl();
    let (_vehicle, addr) = vehicle(&sitl, &[]);
    let log = dir.path().join("fly.jsonl");
    let cfg = dir.path().join("fly.toml");
    std::fs::write(
        &cfg,
        format!("[link]\nautopilot = \"udpout:{addr}\"\n\n[log]\npath = \"{}\"\n", log.display()),
    )
    .unwrap();
    let mut fly = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["fly", "--time-scale", SPEEDUP, "--config"])
        .arg(&cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for three observations in the log, then ask the daemon to stop.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        let n = std::fs::read_to_string(&log).map_or(0, |t| t.matches("\"observation\"").count());
        if n >= 3 {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "no observations");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Command::new("kill").args(["-INT", &fly.id().to_string()]).status().unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let status = loop {
        if let Some(s) = fly.try_wait().unwrap() {
            break s;
        }
        assert!(std::time::Instant::now() < deadline, "daemon did not exit");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert!(status.success(), "clean exit: {status:?}");
    let records = read_log(&log).unwrap();
    assert!(matches!(records.last(), Some(LogRecord::End { reason, .. }) if reason == "cancelled"));
    assert!(
        records
            .iter()
            .any(|r| matches!(r, LogRecord::Event { what, .. } if what.starts_with("Hold: Accepted")))
    );
}

#[test]
fn unreachable_ports_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (toml, needle) in [
        (
            "[link]\nautopilot = \"serial:/dev/plumepilot-missing:57600\"\n",
            "cannot open serial:/dev/plumepilot-missing:57600",
        ),
        (
            "[link]\nautopilot = \"udpout:127.0.0.1:9\"\n[sensor]\nkind = \"serial\"\nserial_path = \"/dev/plumepilot-missing\"\n",
            "cannot open sensor serial port /dev/plumepilot-missing",
        ),
        ("[sensor]\nkind = \"sniffer\"\n", "sniffer"),
        ("[sensor]\nname = \"GAS_HITS_TOO_LONG\"\n", "sensor.name"),
        ("[survey]\npolicy = \"dowsing\"\n", "survey.policy"),
        ("[survey]\ndepth = 0\n", "`survey.depth`: 0"),
        ("[link]\nautopilot = \"udp:1.2.3.4\"\n", "invalid endpoint"),
    ] {
        let cfg = dir.path().join("bad.toml");
        std::fs::write(&cfg, toml).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
            .args(["fly", "--config"])
            .arg(&cfg)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{toml}");
        assert!(err.contains(needle), "{toml}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
