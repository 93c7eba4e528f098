//! The stop rule and the answers it ends on: in the evaluator (sure means
//! sure, the budget is a budget, the paper's protocol is untouched), in a
//! simulated flight (the end reason in the log, the summary and the
//! STATUSTEXT; the step and time budgets), and in the reports (calibration
//! bins, coverage, the per-flight fields of `flights --json`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::config::{BeliefConfig, ModelConfig, StopOn, StopRule};
use plumepilot::demo::{DemoOptions, run};
use plumepilot::eval::{World, evaluate_in, evaluate_under};
use plumepilot::mission::config::SurveySection;
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot::policy::PolicySpec;
use plumepilot::stop::SurveyEnd;
use plumepilot::{Belief, HitKernel};
use std::process::Command;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

/// The cell field belief: the rule's logic is the same on the default
/// position belief, at a sixteenth of the cost.
fn cell_kernel(cfg: &ModelConfig) -> HitKernel {
    HitKernel::for_belief(cfg, &BeliefConfig::cell(), 10.0).unwrap()
}

#[test]
fn sure_means_the_rule_held_and_the_budget_is_a_budget() {
    let cfg = ModelConfig::default();
    let k = cell_kernel(&cfg);
    // The paper's world: sure answers come within the budget.
    let world = World::default();
    let stop = StopRule { max_steps: 40, on: StopOn::Location, ..StopRule::default() };
    let spec = PolicySpec::default();
    let (report, results) = evaluate_under(&world, &stop, &k, &cfg, &spec, 120, 3, true, &|| {}).unwrap();
    let mut sure = 0;
    for r in &results {
        assert!(r.steps_taken <= 40);
        assert_eq!(r.steps.len(), r.steps_taken + 1, "one observation per move, and the start");
        match r.end {
            SurveyEnd::Sure => {
                sure += 1;
                // The last two updates held p >= 0.95 on the same cell: replay them.
                let obs: Vec<[usize; 3]> = r.steps.iter().map(|s| [s.cell[0], s.cell[1], s.hits]).collect();
                let (before, _) = Belief::replayed(&k, &obs[..obs.len() - 1]).unwrap();
                let a0 = plumepilot::stop::Answer::of(&before, &k, 5.0);
                assert!(a0.cell_p >= 0.95 && a0.cell == r.answer.cell, "{a0:?} then {:?}", r.answer);
                assert!(r.answer.cell_p >= 0.95);
            }
            SurveyEnd::Steps => assert_eq!(r.steps_taken, 40),
            SurveyEnd::Time => panic!("eval has no clock"),
        }
        assert_eq!(r.right_location, r.answer.cell == [r.truth % 121 / 11, r.truth % 11]);
        assert_eq!(r.in_region_90, r.answer.region_90.contains(&[r.truth % 121 / 11, r.truth % 11]));
    }
    assert!((10..120).contains(&sure), "{sure} of 120 sure: the rule must both fire and not always");
    let a = report.answers.as_ref().unwrap();
    assert!((a.answered - sure as f64 / 120.0).abs() < 1e-12);
    assert_eq!(a.location_calibration.iter().map(|b| b.surveys).sum::<usize>(), 120);
    assert!((a.sure_right + a.sure_wrong - a.answered).abs() < 1e-12);
    // Sure on the source needs the flux too: never sooner than on the location.
    let on_source = StopRule { on: StopOn::Source, ..stop };
    let (_, src) = evaluate_under(&world, &on_source, &k, &cfg, &spec, 120, 3, false, &|| {}).unwrap();
    let steps = |v: &[plumepilot::eval::EpisodeResult]| v.iter().map(|r| r.steps_taken).sum::<usize>();
    assert!(steps(&src) >= steps(&results));
}

#[test]
fn the_papers_protocol_is_untouched() {
    // `eval`'s defaults give the paper table's row exactly as published in
    // docs/results/infotaxis.json (5,000 episodes, seed 1) before the stop
    // rule existed.
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let spec = PolicySpec::default();
    let (a, ra) = evaluate_in(&World::default(), &k, &cfg, &spec, 5000, 1, false, &|| {}).unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results/infotaxis.json");
    let published: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(a.success, published["success"].as_f64().unwrap());
    assert_eq!(a.cumulative_entropy_mean, published["cumulative_entropy_mean"].as_f64().unwrap());
    assert!(ra.iter().all(|r| r.steps_taken == 20));
    // The answers are reported without a stop too (sure = the final answer at 0.95).
    let ans = a.answers.unwrap();
    assert!(!ans.stop.enabled && ans.steps_mean == 20.0);
}

async fn fly(stop: StopRule, seed: u64) -> (plumepilot::demo::DemoResult, Vec<LogRecord>, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let opts = DemoOptions {
        seed,
        speedup: 25.0,
        log: log.clone(),
        survey: SurveySection { stop, ..SurveySection::default() },
        ..DemoOptions::default()
    };
    let r = tokio::time::timeout(Duration::from_secs(120), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("within two minutes")
        .expect("the survey runs");
    let records = read_log(&log).unwrap();
    let events = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Event { what, .. } => Some(what.clone()),
            _ => None,
        })
        .collect();
    (r, records, events)
}

#[tokio::test(start_paused = true)]
async fn a_flight_ends_on_its_time_budget_and_says_so() {
    let stop = StopRule { hold_steps: 100, max_flight_s: 45.0, ..StopRule::default() };
    let (r, records, events) = fly(stop, 5).await;
    let m = &r.mission;
    assert!(m.completed, "{}", m.reason);
    assert_eq!(m.reason, "budget: time");
    assert!(m.flight_s >= 45.0 && m.flight_s < 70.0, "{}", m.flight_s);
    assert!(m.steps >= 3 && m.steps < 15, "{}", m.steps);
    assert!(matches!(records.last(), Some(LogRecord::End { reason, .. }) if reason == "budget: time"));
    assert!(events.iter().any(|e| e.starts_with("survey ended (budget: time)")), "{events:?}");
    // Home and disarmed, every observation in the log.
    let last = r.track.last().unwrap();
    assert!(!last.armed && last.north_m.hypot(last.east_m) < 2.0, "{last:?}");
    assert_eq!(common::logged_steps(&records), (0..m.steps).collect::<Vec<_>>());
    // Replay ends where the flight did, on the same answer.
    assert!(common::replay_mismatches(&records).is_empty());
}

#[tokio::test(start_paused = true)]
async fn a_flight_ends_sure_or_on_its_step_budget() {
    // An answer that must hold longer than the budget never does.
    let stop = StopRule { hold_steps: 100, max_steps: 6, ..StopRule::default() };
    let (r, _, events) = fly(stop, 6).await;
    assert_eq!((r.mission.reason.as_str(), r.mission.steps), ("budget: steps", 7), "{events:?}");
    // The default rule, on a source next to the start: sure on position
    // long before the budget, the source within 5 m of the estimate.
    let (r, records, events) = fly(StopRule::default(), 1).await;
    assert_eq!(r.mission.reason, "sure");
    let e = &r.mission.estimate;
    let p = e.position.as_deref().unwrap();
    assert!(p.within_radius_p >= 0.95 && p.radius_m == 5.0 && p.radius_95_m <= 5.0 + 1e-9, "{p:?}");
    let off_m = (p.north_m - r.truth.north_m).hypot(p.east_m - r.truth.east_m);
    assert!(off_m < 5.0, "{off_m} m off: {p:?}");
    assert!(events.iter().any(|e| e.starts_with("survey ended (sure): the source within 5 m")), "{events:?}");
    let obs: Vec<f64> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { map, .. } => Some(map.p),
            _ => None,
        })
        .collect();
    assert_eq!(obs.len(), r.mission.steps);
    assert!(r.mission.steps < 61);
}

#[test]
fn flights_json_carries_each_flights_answer() {
    let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "1..4", "--quiet", "--json", "-"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("sure (position at p >= 0.95, held 2)"), "{stdout}");
    assert!(stdout.contains("position (within 5 m): error median"), "{stdout}");
    let r: serde_json::Value = serde_json::from_str(&stdout[stdout.find('{').unwrap()..]).unwrap();
    for f in r["results"].as_array().unwrap() {
        for key in
            ["reason", "steps", "flight_s", "cell_p", "p", "right_location", "right_source", "position_p"]
        {
            assert!(f.get(key).is_some(), "missing {key} in {f}");
        }
        assert!(f["flight_s"].as_f64().unwrap() > 10.0, "{f}");
        // The position answer against the truth: right means within 5 m.
        let err = f["position_error_m"].as_f64().unwrap();
        assert!(err.is_finite() && err >= 0.0, "{f}");
        assert_eq!(f["right_position"].as_bool().unwrap(), err <= 5.0, "{f}");
        let radii: Vec<f64> =
            f["position_radii_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(radii[0] <= radii[1] && radii[1] <= radii[2], "{f}");
    }
    let a = &r["answers"];
    assert_eq!(
        (a["stop"]["max_steps"].as_u64(), a["stop"]["max_flight_s"].as_f64()),
        (Some(150), Some(600.0))
    );
    assert_eq!(a["stop"]["on"], "position");
    assert_eq!(a["location_calibration"].as_array().unwrap().len(), 6);
    assert_eq!(a["position_calibration"].as_array().unwrap().len(), 6);
    assert!(a["radius_coverage"].as_array().unwrap().len() == 3);
    assert!(a["flight_s_mean"].as_f64().unwrap() > 10.0);
    // --no-stop flies the paper's 20 moves.
    let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["flights", "--seeds", "1..2", "--quiet", "--no-stop", "--json", "-"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let r: serde_json::Value = serde_json::from_str(&stdout[stdout.find('{').unwrap()..]).unwrap();
    assert!(
        r["results"].as_array().unwrap().iter().all(|f| f["steps"] == 21 && f["reason"] == "budget: steps")
    );
    // A bad value names the key.
    let bad = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["eval", "--stop", "--confidence", "1.5", "--episodes", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("survey.stop.confidence") && err.contains("1.5"), "{err}");
}

#[test]
fn eval_prints_and_writes_the_answers() {
    let out = Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["eval", "--stop", "--belief", "field", "--episodes", "40", "--quiet", "--json", "-"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("calibration (position answers, right / stated)"), "{stdout}");
    let r: serde_json::Value = serde_json::from_str(&stdout[stdout.find("{\n").unwrap()..]).unwrap();
    assert_eq!(r["answers"]["stop"]["enabled"], true);
    let n: u64 = r["answers"]["source_calibration"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["surveys"].as_u64().unwrap())
        .sum();
    assert_eq!(n, 40);
}

#[test]
fn a_log_from_before_the_position_belief_replays_to_its_answer() {
    // Written by the cell belief (one hypothesis a cell, 0.8-tempered, the
    // cell stop rule) before the position answer knew its radius: no
    // `radius_m`, `within_radius_p` or `repeat_*` keys anywhere.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let log = root.join("tests/data/logs/cell-belief-before-position.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        !text.contains("\"radius_m\"")
            && !text.contains("within_radius_p")
            && !text.contains("repeat_correlation")
    );
    let records = read_log(&log).unwrap();
    let Some(LogRecord::End { reason, estimate, .. }) = records.last() else { panic!("no end record") };
    assert_eq!(reason, "sure");
    let out =
        Command::new(env!("CARGO_BIN_EXE_plumepilot")).args(["replay", "--json"]).arg(&log).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"), "every logged action is replayed");
    let e: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!((e["i"].as_u64(), e["j"].as_u64()), (Some(estimate.i as u64), Some(estimate.j as u64)));
    assert!((e["p"].as_f64().unwrap() - estimate.p).abs() < 1e-12, "{e}");
    assert!((e["cell_p"].as_f64().unwrap() - estimate.cell_p).abs() < 1e-12, "{e}");
    // On its own (cell) rule and belief, with today's position answer
    // beside it: a cell belief never puts more than pi/4 of a cell within
    // half a cell of a point.
    let p = &e["position"];
    assert_eq!(p["radius_m"], 5.0);
    assert!(p["within_radius_p"].as_f64().unwrap() < std::f64::consts::FRAC_PI_4 + 0.01, "{p}");
}
