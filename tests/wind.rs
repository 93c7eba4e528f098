//! `survey.wind_from_deg = "auto"` against the mock autopilot, whose wind
//! estimate (WIND on ArduPilot, WIND_COV on PX4) is the simulated world's
//! true wind: the grid turns downwind of the measured wind, not the
//! config's, the log records it and replays; a wind that defines no axis
//! stops the survey before its first observation, with the vehicle holding.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::demo::{DemoOptions, DemoResult, run};
use plumepilot::mission::config::{AutoWind, WindFrom};
use plumepilot::mission::flightlog::{LogRecord, read_log, survey_grid};
use plumepilot::mission::wind::kernel_for;
use plumepilot_sitl::{Autopilot, Mode};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

async fn fly(
    autopilot: Autopilot,
    true_wind_from_deg: f64,
    min_m_s: f64,
    log: &std::path::Path,
) -> DemoResult {
    let mut opts = DemoOptions {
        autopilot,
        seed: 4,
        speedup: 25.0,
        log: log.to_path_buf(),
        true_wind_from_deg: Some(true_wind_from_deg),
        ..DemoOptions::default()
    };
    // The config says "measure it"; its own default would be 270 degrees.
    opts.survey.wind_from_deg = WindFrom::Auto(AutoWind::Auto);
    opts.survey.wind_sample_s = 10.0;
    opts.survey.wind_min_m_s = min_m_s;
    tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("within two minutes")
        .expect("the mission runs")
}

#[tokio::test(start_paused = true)]
async fn px4_auto_wind_turns_the_grid_to_the_measured_wind() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let r = fly(Autopilot::Px4, 200.0, 1.0, &log).await;
    assert!(r.mission.completed, "{}", r.mission.reason);
    // The mock's estimate is not the true wind (an error of 0.3 m/s per
    // axis wandering over 30 s, 0.9 degrees at 20 m/s): the grid turns to
    // the measurement, within a few degrees of the truth, never exactly.
    let off = (r.mission.map.wind_from_deg - 200.0).abs();
    assert!(off < 3.0 && off > 1e-6, "{:?}", r.mission.map);
    let records = read_log(&log).unwrap();
    let (map, wind) = survey_grid(&records).unwrap();
    let wind = wind.expect("a wind record");
    assert_eq!(map, r.mission.map);
    // V = 2 in the model is 20 m/s over 10 m cells and 1 s samples.
    assert!((wind.speed_m_s - 20.0).abs() < 0.5 && wind.spread_deg < 5.0, "{wind:?}");
    // The wind record comes before the first observation.
    let wind_at = records.iter().position(|r| matches!(r, LogRecord::Wind { .. })).unwrap();
    let first_obs = records.iter().position(|r| matches!(r, LogRecord::Observation { .. })).unwrap();
    assert!(wind_at < first_obs);
    // The log replays with the measured wind's belief to the same decisions.
    let mismatches = common::replay_mismatches(&records);
    assert!(mismatches.is_empty(), "{mismatches:?}");
    // ... which a belief built for the config's wind would not be.
    let Some(LogRecord::Start { config, .. }) = records.first() else { panic!() };
    assert!(
        kernel_for(config, None).unwrap().prob(2, 0, 1, 0)
            != kernel_for(config, Some(&wind)).unwrap().prob(2, 0, 1, 0)
    );
}

#[tokio::test(start_paused = true)]
async fn ardupilot_refuses_a_wind_too_weak_and_holds() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    // 20 m/s measured, 50 m/s asked for: no survey.
    let r = fly(Autopilot::Ardupilot, 120.0, 50.0, &log).await;
    assert!(!r.mission.completed);
    assert!(r.mission.reason.contains("wind too weak"), "{}", r.mission.reason);
    assert_eq!(r.mission.steps, 0);
    let records = read_log(&log).unwrap();
    let events = common::logged_events(&records);
    assert!(events.contains("survey not started, holding"), "{events}");
    assert!(!records.iter().any(|r| matches!(r, LogRecord::Observation { .. })));
    // The vehicle was left holding in the air, not landed or returned.
    let last = r.track.last().unwrap();
    assert!(last.armed && last.alt_m > 5.0 && last.mode == Mode::Hold, "{last:?}");
}
