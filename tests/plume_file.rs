//! A foreign plume world: the shipped field file (written by an Eulerian
//! advection-diffusion solver, not by our plumes) laid on the survey grid,
//! read by the simulated concentration sensor and counted by the daemon's
//! front end, exactly as a real drone's sensor would be; and the refusal of
//! a malformed field file at the command line.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::config::StopRule;
use plumepilot::demo::{DemoOptions, run};
use plumepilot::mission::config::{FileConfig, SensorKind, SurveySection};
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot_sitl::field::PlumeField;
use std::path::Path;
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/fields/meander.npz");

#[tokio::test(start_paused = true)]
async fn the_shipped_field_file_flies_a_survey() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut base = FileConfig::default();
    base.sensor.kind = SensorKind::Concentration;
    let opts = DemoOptions {
        seed: 4,
        speedup: 20.0,
        log: log.clone(),
        base,
        survey: SurveySection {
            stop: StopRule { max_steps: 40, ..StopRule::default() },
            ..SurveySection::default()
        },
        plume_field: Some(Arc::new(PlumeField::load(Path::new(EXAMPLE)).unwrap())),
        ..DemoOptions::default()
    };
    let result = run(&opts, CancellationToken::new(), |_| {}).await.expect("survey runs");
    // The truth is the file's source, (27, 63) m in the grid frame: grid
    // (2.7, 6.3) cells, the start cell (5, 5) at home, +i east, +j south.
    let t = &result.truth;
    assert!((t.east_m + 23.0).abs() < 1e-9 && (t.north_m + 13.0).abs() < 1e-9, "{t:?}");
    assert_eq!([t.i, t.j], [3, 6]);
    assert!(t.flux.is_nan(), "the file gives no rate: the flux is not scored");
    let m = &result.mission;
    assert!(m.completed, "{}", m.reason);
    let records = read_log(&log).unwrap();
    let windows: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Samples { window, .. } => Some(window.clone()),
            _ => None,
        })
        .collect();
    // The sensor read the file's gas: the background is the sensor's clean
    // 2 ppm, and whiffs above it were counted.
    assert!(windows.len() as f64 >= m.flight_s, "{} windows in {} s", windows.len(), m.flight_s);
    let peak = windows.iter().flat_map(|w| w.ppm.iter().copied()).fold(0.0, f64::max);
    assert!(peak > 2.5, "the drone never met the file's plume (peak {peak} ppm)");
    let hits: f64 = windows.iter().map(|w| w.reading()).filter(|h| h.is_finite()).sum();
    assert!(hits > 0.0, "no whiff counted");
}

#[test]
fn a_malformed_field_file_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.npz");
    // 3 x 3 points 10 m apart: far smaller than the 110 m survey.
    let c = ndarray::Array3::<f32>::zeros((2, 3, 3));
    plumepilot_sitl::field::write_npz(&path, &c, 1.0, [0.0, 0.0], 10.0, [5.0, 5.0]).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "1..1", "--plume-file"])
        .arg(&path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("--plume-file") && err.contains("covers") && err.contains("survey needs"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "1..1", "--sensor", "hits", "--plume-file", EXAMPLE])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--sensor concentration"), "{err}");
}
