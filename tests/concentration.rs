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

/// The surveys on the real clock fly at 5x, where PX4's 1 s without a
/// setpoint is 200 ms of wall time, and this file's tests take the machine
/// in turn. At 10x (100 ms) a survey lost OFFBOARD on a 2-core machine
/// beside another test, and once alone (over the serial line, 18
/// vehicle-seconds in): a stall that a vehicle in real time never notices.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

async fn concentration_survey(serial: bool) {
    let _turn = ONE_AT_A_TIME.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut base = FileConfig::default();
    base.sensor.kind = SensorKind::Concentration;
    base.sensor.name = "GAS_PPM".into();
    base.world.plume = PlumeModel::Filament;
    let opts = DemoOptions {
        seed: 3,
        speedup: 5.0,
        log: log.clone(),
        base,
        survey: SurveySection {
            stop: StopRule { max_steps: 25, ..StopRule::default() },
            ..SurveySection::default()
        },
        serial_sensor: serial,
        ..DemoOptions::default()
    };
    let result = tokio::time::timeout(Duration::from_secs(240), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("survey within four minutes")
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

/// A concentration sensor that dies mid-survey is a silent one: the
/// vehicle holds and retries, then the mission ends with the vehicle in
/// its safe state (HOLD, for the operator), and every observation and
/// every interval of samples before the silence is in the log.
#[tokio::test(start_paused = true)]
async fn a_dead_concentration_sensor_ends_the_survey_safely() {
    let _turn = ONE_AT_A_TIME.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut base = FileConfig::default();
    base.sensor.kind = SensorKind::Concentration;
    let opts = DemoOptions {
        seed: 2,
        speedup: 20.0,
        log: log.clone(),
        base,
        faults: vec![plumepilot_sitl::ScheduledFault::parse("60:sensor/2000").unwrap()],
        ..DemoOptions::default()
    };
    let r = run(&opts, CancellationToken::new(), |_| {}).await.expect("survey runs");
    let records = read_log(&log).unwrap();
    let events = common::logged_events(&records);
    assert_eq!(r.mission.reason, "sensor silent", "{events}");
    assert!(events.contains("sensor silent at cell"), "{events}");
    assert_eq!(common::logged_steps(&records), (0..r.mission.steps).collect::<Vec<_>>(), "{events}");
    assert!(r.mission.steps > 0, "observations before the silence");
    let windows = records.iter().filter(|r| matches!(r, LogRecord::Samples { .. })).count();
    assert!(windows >= r.mission.steps, "{windows} intervals of samples kept");
    let last = r.track.last().unwrap();
    assert!(last.mode == plumepilot_sitl::Mode::Hold || !last.armed, "{last:?}");
}

/// The front end's count against the whiffs that arrived, at fixed whiff
/// rates, through the simulated sensor at its defaults, as a survey meets
/// a plume: its edge (sparse whiffs), then a minute in clean air, a minute
/// in the plume, and again. The
/// efficiency curve docs/results.md quotes (`cargo test --test
/// concentration count_against -- --nocapture` prints it).
#[test]
fn the_count_against_the_whiff_rate() {
    let _turn = ONE_AT_A_TIME.blocking_lock();
    use plumepilot::sensor::concentration::{ConcentrationSection, HitCounter};
    use plumepilot_sitl::concentration::{Air, ConcentrationConfig, ConcentrationSensor};
    use rand::SeedableRng;
    let (mut efficiency, mut rates) = (Vec::new(), Vec::new());
    for rate_hz in [0.05, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0] {
        let mut sensor = ConcentrationSensor::new(ConcentrationConfig::default());
        let mut counter = HitCounter::new(ConcentrationSection::default(), 1.0);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (dt_s, seconds) = (0.02, 2600.0);
        let (mut counted, mut in_plume_s, mut peak_background) = (0.0, 0.0, 0.0f64);
        for k in 0..(seconds / dt_s) as usize {
            let t_s = k as f64 * dt_s;
            // The plume's edge first (0.1 whiffs a second for five minutes:
            // the whiffs that size one), then odd minutes in the plume.
            let edge = (60.0..360.0).contains(&t_s);
            let plume = t_s >= 360.0 && (t_s / 60.0) as usize % 2 == 1;
            in_plume_s += if plume { dt_s } else { 0.0 };
            let r = if plume {
                rate_hz
            } else if edge {
                0.1
            } else {
                0.0
            };
            let counting = t_s >= 360.0;
            if let Some(ppm) = sensor.step(dt_s, Air::Whiffs { rate_hz: r }, &mut rng)
                && let Some(w) = counter.push(t_s * 1000.0, ppm)
                && counting
            {
                counted += w.reading();
                peak_background = peak_background.max(w.background_ppm.unwrap_or(0.0));
            }
        }
        let e = counted / (rate_hz * in_plume_s);
        let (_, t) = counter.level().unwrap();
        eprintln!(
            "whiffs {rate_hz} /s: counted {:.2} /s, efficiency {e:.2}; background at most {peak_background:.2} ppm, \
             threshold {t:.2} ppm, a whiff {:.2} ppm s",
            counted / in_plume_s,
            counter.whiff_ppm_s().unwrap_or(f64::NAN)
        );
        efficiency.push(e);
        rates.push(counted / in_plume_s);
    }
    // Isolated whiffs are counted by their crossings, overlapping ones by
    // their gas against an isolated one's (1.5 ppm s, 5 ppm for 0.3 s): the
    // count stays within a quarter of the whiffs at every rate
    // (docs/results.md, "A concentration sensor").
    assert!(efficiency.iter().all(|&e| (0.7..1.1).contains(&e)), "{efficiency:?}");
    assert!(rates.windows(2).all(|w| w[1] > w[0]), "{rates:?}");
}
