//! Simulated surveys in the turbulent (filament) plume: they complete, end
//! safely and keep their log, and `plumepilot flights` reports them.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::demo::{DemoOptions, run};
use plumepilot::eval::PlumeModel;
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot_sitl::Autopilot;
use std::process::Command;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

async fn turbulent_survey(autopilot: Autopilot, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut opts = DemoOptions { autopilot, seed, speedup: 25.0, log: log.clone(), ..DemoOptions::default() };
    opts.base.world.plume = PlumeModel::Filament;
    let r = tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("within two minutes")
        .expect("the survey runs");
    let m = &r.mission;
    assert!(m.completed && m.steps <= 151, "{autopilot:?} seed {seed}: {}", m.reason);
    let last = r.track.last().unwrap();
    assert!(!last.armed && last.alt_m < 0.2 && last.north_m.hypot(last.east_m) < 2.0, "{last:?}");
    let records = read_log(&log).unwrap();
    assert_eq!(common::logged_steps(&records), (0..m.steps).collect::<Vec<_>>());
    assert!(matches!(records.last(), Some(LogRecord::End { .. })));
    let Some(LogRecord::Start { config, .. }) = records.first() else { panic!("no start record") };
    assert_eq!(config.world.plume, PlumeModel::Filament);
    let mismatches = common::replay_mismatches(&records);
    assert!(mismatches.is_empty(), "{mismatches:?}");
}

#[tokio::test(start_paused = true)]
async fn px4_turbulent_surveys_complete_safely() {
    for seed in 1..=3 {
        turbulent_survey(Autopilot::Px4, seed).await;
    }
}

#[tokio::test(start_paused = true)]
async fn ardupilot_turbulent_surveys_complete_safely() {
    for seed in 1..=2 {
        turbulent_survey(Autopilot::Ardupilot, seed).await;
    }
}

#[test]
fn flights_reports_many_turbulent_surveys_as_json() {
    let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "3..8", "--plume", "filament", "--quiet", "--json", "-"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&stdout[stdout.find('{').unwrap()..]).unwrap();
    assert_eq!(r["flights"], 6);
    assert_eq!(r["plume"], "filament");
    assert_eq!(r["belief"], "field");
    assert_eq!(r["seeds"], serde_json::json!([3, 8]));
    assert_eq!(r["completed"], 1.0, "{}", r["reasons"]);
    assert_eq!(r["results"].as_array().unwrap().len(), 6);
    for key in ["success", "success_ci95", "mean_steps", "location_error_m", "flux_error_mean", "wall_s"] {
        assert!(r.get(key).is_some(), "missing {key}");
    }
    // The same seeds give the same flights (the virtual clock).
    let again = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "3..8", "--plume", "filament", "--quiet", "--json", "-"])
        .output()
        .unwrap();
    let s2 = String::from_utf8_lossy(&again.stdout);
    let r2: serde_json::Value = serde_json::from_str(&s2[s2.find('{').unwrap()..]).unwrap();
    assert_eq!(r["results"], r2["results"]);
    // A bad seed range names the flag.
    let bad =
        Command::new(env!("CARGO_BIN_EXE_plumepilot")).args(["flights", "--seeds", "9..2"]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--seeds"));
}
