//! Value nets under tract: the shipped models load, reproduce the trainer's
//! values and play; a model for another configuration or of another shape
//! is refused with an error that says what differs; and the trainer itself
//! (`models/plumetrain`) trains, exports and hands over a model on a tiny
//! grid, with its physics checked against the shared trajectory vectors.
//!
//! The training test needs the pinned PyTorch that `tests/run-all.sh`
//! installs (it sets `PLUMEPILOT_PYTHON`); without it the test is skipped
//! with a message, except in CI, where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{run, train_python};
use plumepilot::config::{BeliefConfig, ModelConfig};
use plumepilot::eval::evaluate;
use plumepilot::grid::{Action, Cell};
use plumepilot::policy::{DecisionContext, Policy, PolicyKind, PolicySpec, ValueNetPolicy};
use plumepilot::valuenet::{Batching, Signature, ValueNet, ValueNetError, read_meta};
use plumepilot::{Belief, HitKernel};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

fn shipped_models() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut models: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "onnx"))
        // The stop-rule net is tests/stop_net.rs's.
        .filter(|p| !plumepilot::valuenet::is_stop_net(p))
        .collect();
    models.sort();
    assert!(models.len() >= 2, "models/ should ship the FC and CNN value nets, found {models:?}");
    models
}

#[test]
fn shipped_models_load_match_the_trainer_and_play() {
    let cfg = ModelConfig::default();
    let paper = HitKernel::new(&cfg).unwrap();
    // `fc-field.onnx` was made for the cell belief (one hypothesis a cell).
    let field = HitKernel::for_belief(&cfg, &BeliefConfig::cell(), 10.0).unwrap();
    for path in shipped_models() {
        // Each net plans on the belief it names (`fc-field.onnx`: the field belief).
        let kernel = match read_meta(&path).unwrap().signature.belief.as_str() {
            "field" => &field,
            _ => &paper,
        };
        let net = ValueNet::load_for(&path, &cfg, kernel).unwrap_or_else(|e| panic!("{e}"));
        assert!(!net.meta().check.is_empty(), "{} has no check values", path.display());
        let err = net.self_check(kernel).unwrap();
        assert!(err < 1e-4, "{}: tract differs from the trainer by {err}", path.display());
        assert!(net.meta().arch() == "fc" || net.meta().arch() == "cnn");
        // Batch plans give the same values whatever the cut of the batch.
        let belief = Belief::uniform(kernel);
        let x: Vec<f32> = belief.centred_tensor(Cell::new(5, 5)).iter().map(|&p| p as f32).collect();
        let batch: Vec<f32> = x.iter().copied().cycle().take(x.len() * 7).collect();
        let steps = [19.0f32; 7];
        let mut one = Vec::new();
        let mut seven = Vec::new();
        net.values(&x, &steps[..1], &mut one).unwrap();
        net.values(&batch, &steps, &mut seven).unwrap();
        for v in &seven {
            assert!((v - one[0]).abs() <= 1e-4 * one[0].abs().max(1.0), "{v} vs {}", one[0]);
        }
        // Every way of cutting a batch of distinct beliefs into tract runs
        // gives each belief its own value, in order.
        let (mut xs, mut ts) = (Vec::new(), Vec::new());
        for k in 0..11usize {
            let cell = Cell::new(k % 11, (3 * k) % 11);
            let mut b = Belief::uniform(kernel);
            b.update(kernel, cell, k % 3).unwrap();
            xs.extend(b.centred_tensor(cell).iter().map(|&p| p as f32));
            ts.push((k % 19) as f32 + 1.0);
        }
        let signature = Signature::of(&cfg, kernel);
        let mut want = Vec::new();
        ValueNet::load_with(&path, &signature, Batching::PowersOfTwo(1), &[])
            .unwrap()
            .values(&xs, &ts, &mut want)
            .unwrap();
        assert!(want.windows(2).any(|w| (w[0] - w[1]).abs() > 1e-3), "{want:?}");
        let err =
            ValueNet::load_with(&path, &signature, Batching::Exact(2), &["no_such_transform"]).unwrap_err();
        assert!(err.to_string().contains("tract has no model transform `no_such_transform`"), "{err}");
        for batching in [Batching::PowersOfTwo(4), Batching::Exact(64), Batching::Exact(3)] {
            let cut = ValueNet::load_with(&path, &signature, batching, &[]).unwrap();
            let mut session = cut.session();
            let mut got = Vec::new();
            for _ in 0..2 {
                session.values(&cut, &xs, &ts, &mut got).unwrap();
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() <= 1e-4 * w.abs().max(1.0), "{batching:?}: {got:?} vs {want:?}");
                }
                assert_eq!(got.len(), want.len());
            }
        }
        // Skipping the net on each move's least likely outcomes (1% of its
        // probability) halves the evaluations and moves each action's value
        // by far less than the bound `mass * (steps_left * ln K + L)` (about
        // a tenth of it here; a fifth is asserted).
        let net = Arc::new(net);
        let mut b = Belief::uniform(kernel);
        for (i, j, h) in [(5, 5, 0), (4, 5, 0), (3, 5, 1), (3, 6, 0), (4, 6, 2)] {
            b.update(kernel, Cell::new(i, j), h).unwrap();
        }
        let ctx = DecisionContext::new(kernel, &b, Cell::new(4, 6), 15);
        let mut exact = ValueNetPolicy::new(net.clone(), 1, 1e-9);
        let mut skipping = ValueNetPolicy::new(net.clone(), 1, 1e-9).with_skip_mass(0.01);
        let (qe, qs) = (exact.action_values(&ctx).unwrap(), skipping.action_values(&ctx).unwrap());
        // The field belief's negative-binomial laws spread each move's
        // outcomes wider: fewer fall under 1% of its probability.
        let share = if kernel.is_paper() { 2 } else { 5 };
        assert!(
            skipping.evaluated() * (share + 1) < exact.evaluated() * share,
            "{} of {}",
            skipping.evaluated(),
            exact.evaluated()
        );
        let terminal = net.meta().objective.terminal_success_nats;
        let bound = 0.01 * (15.0 * (kernel.n_hypotheses() as f64).ln() + terminal);
        for ((a, e), (_, s)) in qe.iter().zip(&qs) {
            assert!((e - s).abs() < bound / 5.0, "{}: {a:?} {e} vs {s} (bound {bound})", path.display());
        }
        // The model is symmetric under the crosswind mirror j -> N-1-j; with
        // `with_mirror` each leaf averages the net over both images, so the
        // mirrored belief's action values are this one's with j-moves swapped.
        let mut m = Belief::uniform(kernel);
        for (i, j, h) in [(5, 5, 0), (4, 5, 0), (3, 5, 1), (3, 4, 0), (4, 4, 2)] {
            m.update(kernel, Cell::new(i, j), h).unwrap();
        }
        let mctx = DecisionContext::new(kernel, &m, Cell::new(4, 4), 15);
        let swap = |a: Action| match a {
            Action::JMinus => Action::JPlus,
            Action::JPlus => Action::JMinus,
            a => a,
        };
        let asymmetry = |mirror: bool| {
            let mut p = ValueNetPolicy::new(net.clone(), 1, 1e-9).with_mirror(mirror);
            let (q, qm) = (p.action_values(&ctx).unwrap(), p.action_values(&mctx).unwrap());
            let value = |qs: &[(Action, f64)], a: Action| qs.iter().find(|(b, _)| *b == a).unwrap().1;
            q.iter().map(|(a, v)| (v - value(&qm, swap(*a))).abs() / v.abs().max(1.0)).fold(0.0, f64::max)
        };
        let (plain, mirrored) = (asymmetry(false), asymmetry(true));
        assert!(mirrored < 1e-5, "{}: mirrored values differ by {mirrored}", path.display());
        assert!(plain > 10.0 * mirrored, "{}: the net alone is already symmetric ({plain})", path.display());
        // A short evaluation runs, deterministically.
        let spec =
            PolicySpec { kind: PolicyKind::ValueNet, depth: 1, net: Some(net), ..PolicySpec::default() };
        let (a, _) = evaluate(kernel, &cfg, &spec, 24, 5, false, &|| {}).unwrap();
        let (b, _) = evaluate(kernel, &cfg, &spec, 24, 5, false, &|| {}).unwrap();
        assert_eq!(a.success, b.success);
        assert_eq!(a.cumulative_entropy_mean, b.cumulative_entropy_mean);
        // Well below 20 steps at the uniform prior's entropy (90 nats of
        // 128 for the paper's belief; 85% of it for the field's 9,075
        // hypotheses, whose tempered update learns more slowly).
        let prior = Belief::uniform(kernel).entropy();
        let cap = if kernel.is_paper() { 90.0 } else { 0.85 * 20.0 * prior };
        assert!(a.cumulative_entropy_mean < cap, "{}: {}", path.display(), a.cumulative_entropy_mean);
    }
}

#[test]
fn a_model_for_another_configuration_is_refused() {
    let path = &shipped_models()[0];
    let cfg = ModelConfig { wind_speed: 1.0, ..ModelConfig::default() };
    let kernel = HitKernel::new(&cfg).unwrap();
    let err = ValueNet::load_for(path, &cfg, &kernel).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ValueNetError::Mismatch { .. }), "{text}");
    assert!(text.contains("wind_speed: model 2, running 1"), "{text}");
    assert!(text.contains("hit_caps"), "{text}");

    let cfg = ModelConfig { steps: 30, ..ModelConfig::default() };
    let kernel = HitKernel::new(&cfg).unwrap();
    let text = ValueNet::load_for(path, &cfg, &kernel).unwrap_err().to_string();
    assert!(text.contains("steps: model 20, running 30"), "{text}");
}

#[test]
fn files_that_are_not_value_nets_are_refused() {
    let cfg = ModelConfig::default();
    let kernel = HitKernel::new(&cfg).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let err = ValueNet::load_for(&junk, &cfg, &kernel).unwrap_err();
    assert!(matches!(err, ValueNetError::Load { .. }), "{err}");
    let missing = dir.path().join("absent.onnx");
    assert!(ValueNet::load_for(&missing, &cfg, &kernel).unwrap_err().to_string().contains("absent.onnx"));
}

#[test]
fn the_trainer_trains_exports_and_hands_over_a_model() {
    let Some(python) = train_python() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_plumepilot");

    // Parity of the trainer's physics with the shared trajectory vectors.
    let paper = dir.path().join("paper");
    run(Command::new(bin).args(["kernel", "--out"]).arg(&paper));
    let text = run(Command::new(&python)
        .current_dir(root.join("models"))
        .args(["-m", "plumetrain", "parity", "--kernel"])
        .arg(&paper)
        .arg("--trajectory")
        .arg(root.join("tests/data/spec/trajectory_V2_D2.json")));
    assert!(text.contains("worst |diff|"), "{text}");

    // A tiny grid: a few iterations of each architecture, export, load here.
    let tiny = dir.path().join("tiny");
    run(Command::new(bin)
        .args(["kernel", "--grid-size", "5", "--steps", "4", "--fluxes", "1,3", "--out"])
        .arg(&tiny));
    let cfg = ModelConfig { grid_size: 5, steps: 4, fluxes: vec![1.0, 3.0], ..ModelConfig::default() };
    let kernel = HitKernel::new(&cfg).unwrap();
    for arch in ["fc", "cnn"] {
        let model = dir.path().join(format!("{arch}.onnx"));
        let run_dir = dir.path().join(format!("run-{arch}"));
        let train = |iterations: &str| {
            run(Command::new(&python)
                .current_dir(root.join("models"))
                .args(["-m", "plumetrain", "train", "--no-progress", "--resume", "--kernel"])
                .arg(&tiny)
                .arg("--run")
                .arg(&run_dir)
                .args([
                    "--arch",
                    arch,
                    "--width",
                    "8",
                    "--iterations",
                    iterations,
                    "--episodes-per-iteration",
                    "8",
                ])
                .args(["--memory", "400", "--batch", "32", "--grad-steps", "2", "--eval-every", "3"])
                .args(["--eval-episodes", "50"])
                // The FC run also learns the horizon's success cost.
                .args(["--terminal-success", if arch == "fc" { "5" } else { "0" }])
                .arg("--export")
                .arg(&model))
        };
        // Stopped after 3 iterations, resumed to 6: the log goes on.
        train("3");
        let text = train("6");
        assert!(text.contains("it 6:"), "{text}");
        let log = std::fs::read_to_string(run_dir.join("train_log.jsonl")).unwrap();
        let records: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let evals: Vec<u64> = records
            .iter()
            .filter(|r| r.get("eval").is_some())
            .map(|r| r["iteration"].as_u64().unwrap())
            .collect();
        assert_eq!(evals, vec![3, 6], "{log}");
        let commands: Vec<u64> = records
            .iter()
            .filter(|r| r.get("command").is_some())
            .map(|r| r["iteration"].as_u64().unwrap())
            .collect();
        assert_eq!(commands, vec![0, 3], "{log}");
        assert_eq!(records.iter().filter(|r| r.get("infotaxis").is_some()).count(), 1, "{log}");

        let net = ValueNet::load_for(&model, &cfg, &kernel).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(net.meta().arch(), arch);
        assert!(net.self_check(&kernel).unwrap() < 1e-4);
        let mut policy = ValueNetPolicy::new(Arc::new(net), 2, 1e-9);
        let belief = Belief::uniform(&kernel);
        let ctx = DecisionContext::new(&kernel, &belief, Cell::new(2, 2), 4);
        let values = policy.action_values(&ctx).unwrap();
        assert_eq!(values.len(), 5);
        assert!(values.iter().all(|(_, v)| v.is_finite() && *v > 0.0), "{values:?}");
        policy.decide(&ctx).unwrap();

        // The objective in the metadata reaches the planner: on the last
        // action each move's value is E[H] + lambda * (1 - E[success]).
        let lambda = if arch == "fc" { 5.0 } else { 0.0 };
        assert_eq!(policy.net().meta().objective.terminal_success_nats, lambda);
        let mut belief = Belief::uniform(&kernel);
        for (i, j, h) in [(2, 2, 1), (2, 1, 2), (1, 1, 0)] {
            belief.update(&kernel, Cell::new(i, j), h).unwrap();
        }
        let ctx = DecisionContext::new(&kernel, &belief, Cell::new(1, 1), 1);
        let mut ph = vec![0.0; kernel.n_hits()];
        let mut reached = false;
        for (a, v) in policy.action_values(&ctx).unwrap() {
            let next = Cell::new(1, 1).step(a, 5).unwrap();
            belief.predictive(&kernel, next, &mut ph);
            let mut want = 0.0;
            for (h, &p) in ph.iter().enumerate().filter(|(_, p)| **p > 1e-9) {
                let (post, _) = belief.updated(&kernel, next, h).unwrap();
                let best = post.probs().iter().copied().fold(0.0, f64::max);
                reached |= best >= 0.5;
                want += p * (post.entropy() + lambda * (1.0 - if best >= 0.5 { best } else { 0.0 }));
            }
            assert!((v - want).abs() < 1e-9, "{arch} {a:?}: {v} != {want}");
        }
        assert!(reached, "the check belief never reaches the success threshold");

        // The paper's configuration refuses the tiny model.
        let paper_cfg = ModelConfig::default();
        let paper_kernel = HitKernel::new(&paper_cfg).unwrap();
        let text = ValueNet::load_for(&model, &paper_cfg, &paper_kernel).unwrap_err().to_string();
        assert!(text.contains("grid_size: model 5, running 11"), "{text}");
    }

    // A fresh run started from an exported model's weights (no iterations)
    // exports the same function; another architecture is refused by name.
    let fc = dir.path().join("fc.onnx");
    let again = dir.path().join("fc-again.onnx");
    let start_from = |arch: &str, out: &Path| {
        Command::new(&python)
            .current_dir(root.join("models"))
            .args(["-m", "plumetrain", "train", "--no-progress", "--kernel"])
            .arg(&tiny)
            .arg("--run")
            .arg(dir.path().join(format!("run-init-{arch}")))
            .args(["--arch", arch, "--width", "8", "--iterations", "0", "--eval-episodes", "20"])
            .args(["--terminal-success", "5", "--init-from"])
            .arg(&fc)
            .arg("--export")
            .arg(out)
            .output()
            .unwrap()
    };
    let out = start_from("fc", &again);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let a = ValueNet::load_for(&fc, &cfg, &kernel).unwrap();
    let b = ValueNet::load_for(&again, &cfg, &kernel).unwrap();
    let mut belief = Belief::uniform(&kernel);
    belief.update(&kernel, Cell::new(2, 2), 1).unwrap();
    let x: Vec<f32> = belief.centred_tensor(Cell::new(2, 2)).iter().map(|&p| p as f32).collect();
    let (mut va, mut vb) = (Vec::new(), Vec::new());
    a.values(&x, &[3.0], &mut va).unwrap();
    b.values(&x, &[3.0], &mut vb).unwrap();
    assert!((va[0] - vb[0]).abs() <= 1e-5 * va[0].abs().max(1.0), "{va:?} != {vb:?}");
    let out = start_from("cnn", &dir.path().join("cnn-from-fc.onnx"));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("does not hold this architecture's parameters"), "{err}");
}

/// The first record (the start) of a flight log.
fn start_record(log: &Path) -> serde_json::Value {
    serde_json::from_str(std::fs::read_to_string(log).unwrap().lines().next().unwrap()).unwrap()
}

#[test]
fn the_command_line_flies_and_evaluates_a_value_net() {
    let bin = env!("CARGO_BIN_EXE_plumepilot");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/fc.onnx");
    let dir = tempfile::tempdir().unwrap();
    let demo = |config: Option<&Path>, log: &Path| {
        let mut cmd = Command::new(bin);
        cmd.args(["demo", "--json", "--virtual-clock", "--policy", "value-net", "--model"])
            .arg(&model)
            .arg("--log")
            .arg(log);
        if let Some(config) = config {
            cmd.arg("--config").arg(config);
        }
        cmd.output().unwrap()
    };
    let log = dir.path().join("demo.jsonl");
    let out = demo(None, &log);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("{e}: {stdout}\n{}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(summary["completed"], serde_json::json!(true), "{summary}");
    let steps = summary["steps"].as_u64().unwrap_or(0);
    assert!((2..=151).contains(&steps), "{summary}");
    assert_eq!(start_record(&log)["config"]["belief"]["kind"], serde_json::json!("paper"));
    // The shipped nets saw the paper's belief: a field belief is refused at
    // start-up, naming why.
    let out = Command::new(bin)
        .args(["demo", "--virtual-clock", "--policy", "value-net", "--belief", "field", "--model"])
        .arg(&model)
        .arg("--log")
        .arg(dir.path().join("refused.jsonl"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("belief: model paper, running field"), "{err}");
    // The log records the policy and its model, so replay can check the actions.
    let text = run(Command::new(bin).arg("replay").arg(&log));
    assert!(!text.contains("warning"), "{text}");
    // Without --belief the demo takes the belief the net names: the field
    // belief's net flies on the field belief.
    let field_log = dir.path().join("field.jsonl");
    let field_net = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/fc-field.onnx");
    run(Command::new(bin)
        .args(["demo", "--json", "--virtual-clock", "--policy", "value-net", "--model"])
        .arg(&field_net)
        .arg("--log")
        .arg(&field_log));
    assert_eq!(start_record(&field_log)["config"]["belief"]["kind"], serde_json::json!("field"));
    let text = run(Command::new(bin).arg("replay").arg(&field_log));
    assert!(!text.contains("warning"), "{text}");
    // `survey.mirror` from a config file reaches the policy, the log and replay.
    let config = dir.path().join("mirror.toml");
    std::fs::write(&config, "[survey]\nmirror = true\n").unwrap();
    let mirrored = dir.path().join("mirror.jsonl");
    let out = demo(Some(&config), &mirrored);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let start = start_record(&mirrored);
    assert_eq!(start["config"]["survey"]["mirror"], serde_json::json!(true), "{start}");
    let out = Command::new(bin).arg("replay").arg(&mirrored).output().unwrap();
    assert!(out.status.success() && out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));

    let out = run(Command::new(bin)
        .args([
            "eval",
            "--policy",
            "value-net",
            "--episodes",
            "8",
            "--threads",
            "1",
            "--json",
            "-",
            "--model",
        ])
        .arg(&model));
    assert!(out.contains("value-net[fc.onnx, depth 1]"), "{out}");

    let out = Command::new(bin).args(["eval", "--policy", "value-net", "--episodes", "8"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs --model"));
    let out = Command::new(bin)
        .args(["eval", "--policy", "value-net", "--episodes", "8", "--V", "1", "--model"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("wind_speed: model 2, running 1"), "{err}");
}
