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
    let frames = tempfile::tempdir().unwrap();
    let mut monitor = Command::new(python)
        .args([script, "--listen", "udpin:127.0.0.1:0", "--exit-on-estimate", "--timeout", "120"])
        .args(["--map", "--headless", "--save-frames"])
        .arg(frames.path())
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
    live_map(&printed, &summary, frames.path());
}

/// The live map: drawn at (nearly) every update, the last one before the
/// estimate, within its traffic budget, and its saved frames hold the
/// posterior and the track (not a blank canvas).
fn live_map(printed: &str, summary: &serde_json::Value, frames: &std::path::Path) {
    let maps = printed.lines().filter(|l| l.starts_with("map step")).count();
    let flown = summary["steps"].as_u64().unwrap() as usize;
    assert!(maps + 2 >= flown, "{maps} maps of {flown} updates:\n{printed}");
    let last = printed.find(" final\n").unwrap_or_else(|| panic!("no final map:\n{printed}"));
    assert!(last < printed.find("PP: estimate").unwrap(), "{printed}");
    // Its estimate is the survey's: cells (the payload's 0.01) placed on the
    // default grid (start cell (5, 5) at home, +i east, +j south, 10 m).
    let line = printed[..last].lines().last().unwrap();
    let est = line.split("estimate ").nth(1).unwrap().split(' ').next().unwrap();
    let ij: Vec<f64> = est.split(',').map(|x| x.parse().unwrap()).collect();
    let pos = &summary["position"];
    let (north, east) = (pos["north_m"].as_f64().unwrap(), pos["east_m"].as_f64().unwrap());
    assert!(
        (east - (ij[0] - 5.0) * 10.0).abs() < 0.2 && (north + (ij[1] - 5.0) * 10.0).abs() < 0.2,
        "{line} against {pos}"
    );
    let r95: f64 = line.split("r95 ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    let want = pos["radius_95_m"].as_f64().unwrap();
    assert!((r95 - want).abs() < 1.5 + 0.1 * want, "map r95 {r95} m against the answer's {want} m");
    let traffic = printed.lines().find(|l| l.starts_with("map frames")).unwrap();
    let bytes: f64 = traffic.split("bytes ").nth(1).unwrap().trim().parse().unwrap();
    let flight_s = summary["flight_s"].as_f64().unwrap();
    assert!(bytes / flight_s <= 200.0, "{traffic} in {flight_s} s of flight");
    let saved = std::fs::read_dir(frames).unwrap().count();
    assert!(saved + 2 >= flown, "{saved} frames saved of {flown}");
    // The final frame: the track's red, and the posterior's colours.
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(frames.join("map-final.png")).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.line_size / info.width as usize;
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(channels).collect();
    let red = pixels.iter().filter(|p| p[0] > 200 && p[1] < 60 && p[2] < 60).count();
    let coloured: std::collections::HashSet<[u8; 3]> = pixels
        .iter()
        .filter(|p| {
            let (max, min) = (p[..3].iter().max().unwrap(), p[..3].iter().min().unwrap());
            max - min > 40 && !(p[0] > 200 && p[1] < 60 && p[2] < 60)
        })
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let posterior = pixels.iter().filter(|p| u16::from(p[2]) > u16::from(p[0]) + 20 && p[2] > 60).count();
    assert!(red > 100, "{red} track pixels");
    assert!(
        posterior > 5_000 && coloured.len() > 20,
        "{posterior} posterior pixels, {} colours",
        coloured.len()
    );
}
