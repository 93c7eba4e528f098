//! End-to-end simulated surveys: the daemon flies the sitl world over UDP
//! loopback, for both personalities.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::Belief;
use plumepilot::config::StopRule;
use plumepilot::demo::{DemoOptions, run};
use plumepilot::mission::config::{FileConfig, SurveySection};
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot::mission::survey::Survey;
use plumepilot::{Cell, HitKernel};
use plumepilot_sitl::Autopilot;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

async fn survey(autopilot: Autopilot, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let opts = DemoOptions { autopilot, seed, speedup: 25.0, log: log.clone(), ..DemoOptions::default() };
    let mut steps = Vec::new();
    let result = tokio::time::timeout(
        Duration::from_secs(120),
        run(&opts, CancellationToken::new(), |s| steps.push(s.clone())),
    )
    .await
    .expect("survey within two minutes")
    .expect("survey runs");
    let m = &result.mission;
    assert!(m.completed, "{autopilot:?}: {}", m.reason);
    // The stop rule's end, within its budget of 600 s and 150 moves.
    assert!(
        ["sure", "budget: steps", "budget: time"].contains(&m.reason.as_str()),
        "{autopilot:?}: {}",
        m.reason
    );
    assert!(m.steps <= 151 && (m.reason != "budget: steps" || m.steps == 151), "{}", m.steps);
    assert!(m.reason != "budget: time" || m.flight_s >= 600.0, "{}", m.flight_s);
    assert_eq!(steps.len(), m.steps);
    let a = &m.estimate;
    let p = a.position.as_ref().expect("a position answer");
    assert!(p.radius_50_m > 0.0 && p.radius_50_m <= p.radius_90_m && p.radius_90_m <= p.radius_95_m, "{p:?}");
    assert!(p.area_50_m2 <= p.area_90_m2 && p.flux_90[0] <= a.flux && a.flux <= p.flux_90[1], "{p:?}");
    if m.reason == "sure" {
        // Sure on position: at least 95% within 5 m of the estimate, so
        // the 95% disk is no wider than 5 m, and the estimate is in the
        // grid's area.
        assert!(p.within_radius_p >= 0.95 && p.radius_95_m <= 5.0 + 1e-9 && steps.len() >= 2, "{p:?}");
        assert!(m.map.inside([p.north_m, p.east_m], 0.0), "{p:?}");
    }

    // The vehicle came home and disarmed.
    let last = result.track.last().unwrap();
    assert!(!last.armed && last.alt_m < 0.2, "{last:?}");
    assert!(last.north_m.hypot(last.east_m) < 2.0, "returned to launch: {last:?}");
    // The ground truth never left the grid (plus one cell of margin).
    let flying: Vec<_> = result.track.iter().filter(|p| p.armed && p.alt_m > 1.0).collect();
    assert!(flying.len() > 100);
    for p in &flying {
        assert!(m.map.inside([p.north_m, p.east_m], opts.survey.cell_m), "left the geofence: {p:?}");
    }

    // The log holds every observation, and replays to the same decisions.
    let records = read_log(&log).unwrap();
    let obs: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { cell, hits, entropy, map, .. } => Some((*cell, *hits, *entropy, *map)),
            _ => None,
        })
        .collect();
    assert_eq!(obs.len(), m.steps);
    assert!(matches!(records.last(), Some(LogRecord::End { reason, .. }) if *reason == m.reason));
    let cfg = FileConfig::default();
    let kernel = HitKernel::for_belief(&cfg.model, &cfg.belief, cfg.survey.cell_m).unwrap();
    let (replayed, _, mismatches) = Survey::replay(
        kernel.clone(),
        &cfg.survey.policy_spec(&cfg.model, &cfg.belief, &kernel).unwrap(),
        Cell::new(5, 5),
        cfg.plan(),
        1,
        &records,
    )
    .unwrap();
    assert_eq!(replayed.end().map(|e| e.reason()), Some(m.reason.as_str()), "replay ends as the flight did");
    assert!(mismatches.is_empty(), "{mismatches:?}");
    let e = replayed.estimate(&m.map, None);
    assert_eq!((e.i, e.j, e.flux), (m.estimate.i, m.estimate.j, m.estimate.flux));
    assert_eq!(
        (e.cell, &e.region_50, &e.region_90),
        (m.estimate.cell, &m.estimate.region_50, &m.estimate.region_90)
    );
    assert!((e.p - m.estimate.p).abs() < 1e-12);
    assert_eq!(
        e.position.as_ref().map(|p| p.radius_95_m),
        m.estimate.position.as_ref().map(|p| p.radius_95_m)
    );
    // ... and a bare belief fed the same hits gives the same posterior.
    let mut b = Belief::uniform(&kernel);
    for (cell, hits, entropy, map) in &obs {
        b.update(&kernel, Cell::new(cell[0], cell[1]), *hits).unwrap();
        assert!((b.entropy() - entropy).abs() < 1e-12);
        let got = b.map();
        assert_eq!((got.i, got.j, got.flux_index), (map.i, map.j, map.flux_index));
        assert!((got.p - map.p).abs() < 1e-12);
    }
    // The estimate sits at the MAP cell's world position.
    let ne = m.map.cell_ne_m(Cell::new(m.estimate.i, m.estimate.j));
    assert!((ne[0] - m.estimate.north_m).abs() < 1e-9 && (ne[1] - m.estimate.east_m).abs() < 1e-9);
    assert!(m.estimate.lat_deg.is_some());
}

#[tokio::test(start_paused = true)]
async fn px4_survey_end_to_end() {
    survey(Autopilot::Px4, 3).await;
}

#[tokio::test(start_paused = true)]
async fn ardupilot_survey_end_to_end() {
    survey(Autopilot::Ardupilot, 4).await;
}

/// What a flight log says was observed: time, cell, position, hits.
fn observations(records: &[LogRecord]) -> Vec<(f64, [usize; 2], [f64; 3], usize)> {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { t_s, cell, pos_m, hits, .. } => Some((*t_s, *cell, *pos_m, *hits)),
            _ => None,
        })
        .collect()
}

fn demo_binary(log: &std::path::Path) -> std::process::Output {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["demo", "--json", "--virtual-clock", "--seed", "7", "--log"])
        .arg(log)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out
}

#[test]
fn demo_json_summary_from_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("d.jsonl");
    let out = demo_binary(&log);
    // On the virtual clock a seed flies the same way every time, to the
    // sample times and positions, however loaded the machine.
    let again = dir.path().join("again.jsonl");
    demo_binary(&again);
    let first = observations(&read_log(&log).unwrap());
    assert!(first.len() >= 3 && first.len() <= 151, "{}", first.len());
    assert_eq!(first, observations(&read_log(&again).unwrap()), "two flights of one seed");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["success", "estimate", "truth", "steps", "log"] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    for k in ["i", "j", "flux", "p"] {
        assert!(v["estimate"][k].is_number(), "estimate.{k}");
    }
    for k in ["i", "j", "flux"] {
        assert!(v["truth"][k].is_number(), "truth.{k}");
    }
    assert_eq!(v["steps"].as_u64(), Some(first.len() as u64));
    assert!(v["reason"] == "sure" || v["reason"] == "budget: steps", "{v}");
    assert!(v["answer"]["p"].is_number() && v["answer"]["region_90"].is_array(), "{v}");
    let replay = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .arg("replay")
        .arg(&log)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&replay.stdout);
    let flux = v["estimate"]["flux"].as_f64().unwrap();
    let want = format!("cell ({}, {}) flux {flux}", v["estimate"]["i"], v["estimate"]["j"]);
    assert!(text.contains(&want), "{text} vs {want}");
}

#[test]
fn example_configs_are_valid() {
    for name in ["px4.toml", "ardupilot.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs").join(name);
        FileConfig::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// A 6 s link blackout mid-survey: the daemon stops commanding, waits, finds
/// the vehicle holding on its own failsafe, retakes control and finishes,
/// with every observation in the log exactly once.
#[tokio::test(start_paused = true)]
async fn survives_a_link_blackout() {
    for autopilot in [Autopilot::Px4, Autopilot::Ardupilot] {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("flight.jsonl");
        let opts = DemoOptions {
            autopilot,
            seed: 2,
            speedup: 25.0,
            log: log.clone(),
            faults: vec![plumepilot_sitl::ScheduledFault::parse("40:blackout/6").unwrap()],
            // The blackout strikes at 40 s: the paper's whole 20-step survey.
            survey: SurveySection { stop: StopRule::paper(), ..SurveySection::default() },
            ..DemoOptions::default()
        };
        let result =
            tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
                .await
                .unwrap()
                .unwrap();
        assert!(result.mission.completed, "{autopilot:?}: {}", result.mission.reason);
        let records = read_log(&log).unwrap();
        let steps = common::logged_steps(&records);
        assert_eq!(steps, (0..21).collect::<Vec<_>>(), "{autopilot:?}: each observation once, in order");
        assert_eq!(result.mission.reason, "budget: steps");
        let events: Vec<&str> = records
            .iter()
            .filter_map(|r| match r {
                LogRecord::Event { what, .. } => Some(what.as_str()),
                _ => None,
            })
            .collect();
        assert!(events.iter().any(|e| e.contains("link lost")), "{autopilot:?}: {events:?}");
        assert!(events.iter().any(|e| e.contains("resuming")), "{autopilot:?}: {events:?}");
        let last = result.track.last().unwrap();
        assert!(!last.armed && last.north_m.hypot(last.east_m) < 2.0, "{autopilot:?}: {last:?}");
    }
}
