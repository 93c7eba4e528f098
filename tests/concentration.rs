//! The concentration front end end to end: the mock world's sensor reports
//! ppm at 10 Hz (whiffs of the filament plume through a lagged, noisy
//! sensor), the daemon counts them into hits, flies the survey on them and
//! logs every raw sample beside the count; over MAVLink (NAMED_VALUE_FLOAT)
//! and over a serial line (a pseudo-terminal).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::config::StopRule;
use plumepilot::demo::{DemoOptions, run};
use plumepilot::eval::PlumeModel;
use plumepilot::mission::config::{FileConfig, SensorKind, SurveySection};
use plumepilot::mission::flightlog::{LogRecord, read_log};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

async fn concentration_survey(serial: bool) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut base = FileConfig::default();
    base.sensor.kind = SensorKind::Concentration;
    base.sensor.name = "GAS_PPM".into();
    base.world.plume = PlumeModel::Filament;
    let opts = DemoOptions {
        seed: 3,
        speedup: 10.0,
        log: log.clone(),
        base,
        survey: SurveySection {
            stop: StopRule { max_steps: 25, ..StopRule::default() },
            ..SurveySection::default()
        },
        serial_sensor: serial,
        ..DemoOptions::default()
    };
    let result = tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("survey within two minutes")
        .expect("survey runs");
    let m = &result.mission;
    let records = read_log(&log).unwrap();
    let events = common::logged_events(&records);
    assert!(m.completed && ["sure", "budget: steps"].contains(&m.reason.as_str()), "{}\n{events}", m.reason);
    let windows: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Samples { window, component_id, .. } => Some((window, *component_id)),
            _ => None,
        })
        .collect();
    let observed: Vec<f64> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { hits_raw, .. } => Some(*hits_raw),
            _ => None,
        })
        .collect();
    assert_eq!(observed.len(), m.steps);
    // Every interval of the flight is on record with its raw samples: at
    // least one a second of flight, ten samples each (one may fall into
    // the next window on the sensor's clock), none refused.
    assert!(windows.len() as f64 >= m.flight_s, "{} windows in {} s", windows.len(), m.flight_s);
    // The first intervals may be partial (the daemon joined the stream in
    // one) or bunched (a serial port's buffer from before it was opened).
    for (w, component) in windows.iter().skip(2) {
        // A serial line is stamped on arrival: the pseudo-terminal may bunch lines.
        let n = if serial { 6..=14 } else { 9..=11 };
        assert!(n.contains(&w.ppm.len()) && w.ppm.len() == w.t_ms.len(), "{w:?}");
        assert_eq!(w.refused.total(), 0, "{w:?}");
        assert_eq!(component.is_none(), serial, "a serial line has no component");
    }
    // The background is the clean air's 2 ppm (the median over the
    // intervals: in the plume's core, whiffs over most of the window lift it).
    let mut b: Vec<f64> = windows.iter().filter_map(|(w, _)| w.background_ppm).collect();
    b.sort_by(f64::total_cmp);
    assert!(!b.is_empty() && (b[b.len() / 2] - 2.0).abs() < 0.1, "{b:?}");
    // The counts the belief used are the windows' counts, and the plume
    // was found: whiffs were counted near the source.
    let counted: Vec<f64> = windows.iter().map(|(w, _)| w.reading()).collect();
    assert!(observed.iter().all(|h| counted.contains(h)), "{observed:?}");
    assert!(observed.iter().any(|&h| h > 0.0), "no whiff counted in {} observations", observed.len());
    // The vehicle came home and disarmed.
    let last = result.track.last().unwrap();
    assert!(!last.armed && last.alt_m < 0.2, "{last:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_concentration_sensor_over_mavlink_flies_a_survey() {
    concentration_survey(false).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_concentration_sensor_on_a_serial_line_flies_a_survey() {
    concentration_survey(true).await;
}
