//! The stop-rule value net: the shipped summary net
//! (`models/stop-summary.onnx`) and a fully convolutional one
//! (`tests/data/nets/stop-fcn-e0.onnx`), both fitted to infotaxis's
//! episodes (models/README.md), load and plan on 11 x 11, 21 x 21 and
//! 41 x 41 grids and reproduce the trainer's values under tract; the summary
//! net's value rises with the joint entropy and the cell mass's spread; a
//! net for another belief is refused by name, and one of the earlier
//! five-channel input (`stop-fcn-it0.onnx`) by its shape; the shipped net
//! flies simulated surveys under the stop rule; the samples are what the
//! episodes flew; and the trainer (`plumetrain stopnet`) fits, exports and
//! hands over a net of either architecture that loads here (needs
//! `PLUMEPILOT_PYTHON`, as tests/value_net.rs).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::config::{BeliefConfig, ModelConfig, StopRule};
use plumepilot::eval::{World, evaluate_under, stop_samples};
use plumepilot::grid::Cell;
use plumepilot::policy::{DecisionContext, Policy, PolicyKind, PolicySpec, StopNetPolicy};
use plumepilot::valuenet::layout::Layout;
use plumepilot::valuenet::{STOP_CHANNELS, StopNet, StopObjective, ValueNetError, is_stop_net, stopnet};
use plumepilot::{Belief, HitKernel};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The demo flies on the real clock at 10x, where PX4's 1 s without a
/// setpoint is 100 ms of wall time; the trainer's torch run and the
/// 41 x 41 loads beside it on 2 cores took that from it (the demo failed
/// "operator override (Hold)" in a full run). So the demo has the machine
/// to itself, and the other tests share it among themselves.
static MACHINE: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn alone() -> std::sync::RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/stop-summary.onnx")
}

fn fcn() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/nets/stop-fcn-e0.onnx")
}

fn load(n: usize, belief: &BeliefConfig) -> Result<(ModelConfig, HitKernel, StopNet), ValueNetError> {
    load_file(&shipped(), n, belief)
}

fn load_file(
    path: &Path,
    n: usize,
    belief: &BeliefConfig,
) -> Result<(ModelConfig, HitKernel, StopNet), ValueNetError> {
    let cfg = ModelConfig { grid_size: n, ..ModelConfig::default() };
    let kernel = HitKernel::for_belief(&cfg, belief, 10.0).unwrap();
    let net = StopNet::load_for(path, &cfg, belief, &kernel)?;
    Ok((cfg, kernel, net))
}

#[test]
fn one_net_plans_on_every_grid_size() {
    let _turn = shared();
    for file in [shipped(), fcn()] {
        plans_on_every_grid_size(&file);
    }
}

fn plans_on_every_grid_size(file: &Path) {
    assert!(is_stop_net(file), "{}", file.display());
    let belief = BeliefConfig::default();
    for n in [11, 21, 41] {
        let (_, kernel, net) = load_file(file, n, &belief).unwrap_or_else(|e| panic!("grid {n}: {e}"));
        // The summary net reads the grid as it is, a convolutional one
        // the maps centred on the drone's last cell.
        let side = if file == shipped() { n } else { 2 * n - 1 };
        assert_eq!(net.input_len(), STOP_CHANNELS * side * side, "{}", file.display());
        let mut policy = StopNetPolicy::new(Arc::new(net), 1e-9);
        let c = n / 2;
        let (belief, cell) = Belief::replayed(&kernel, &[[c, c, 0], [c - 1, c, 1], [c - 2, c, 0]]).unwrap();
        let ctx = DecisionContext::new(&kernel, &belief, cell, 100);
        let values = policy.action_values(&ctx).unwrap();
        assert_eq!(values.len(), 5, "grid {n}");
        assert!(values.iter().all(|(_, v)| v.is_finite()), "grid {n}: {values:?}");
        // A survey with more budget left can only cost as much or more to
        // run to its end, never a negative amount.
        assert!(values.iter().all(|(_, v)| *v > 0.0), "grid {n}: {values:?}");
        policy.decide(&ctx).unwrap();
    }
}

/// The summary net reads the grid as it is (a quarter of the floats at
/// 41 x 41) and values every belief as it does centred on the drone, on
/// every grid size: beliefs after readings near the centre and in a
/// corner, with several budgets and drone cells.
#[test]
fn the_summary_net_values_the_grid_layout_as_the_centred_one() {
    let _turn = shared();
    for n in [11, 21, 41] {
        let (_, kernel, grid) = load(n, &BeliefConfig::default()).unwrap();
        assert_eq!(grid.layout(), Layout::Grid, "grid {n}");
        let (_, _, centred) = load(n, &BeliefConfig::default()).unwrap();
        let centred = centred.in_layout(Layout::Centred);
        assert_eq!(centred.layout(), Layout::Centred);
        let c = n / 2;
        let walks =
            [vec![[c, c, 0], [c - 1, c, 2], [c - 1, c + 1, 1]], vec![[0, 0, 3], [0, 1, 0], [1, 1, 5]]];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (walk, steps) in walks.iter().zip([100, 7]) {
            let (belief, cell) = Belief::replayed(&kernel, walk).unwrap();
            let centre = Cell::new(walk[1][0], walk[1][1]);
            grid.belief_input(&kernel, &belief, (centre, cell), steps, &mut a);
            centred.belief_input(&kernel, &belief, (centre, cell), steps, &mut b);
        }
        let (mut va, mut vb) = (Vec::new(), Vec::new());
        grid.values(&a, &mut va).unwrap();
        centred.values(&b, &mut vb).unwrap();
        assert_eq!(va.len(), 2);
        for (x, y) in va.iter().zip(&vb) {
            assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "grid {n}: {va:?} against {vb:?}");
        }
        assert!((va[0] - va[1]).abs() > 1.0, "two beliefs, two values: {va:?}");
    }
}

/// The same moves from either layout. After one reading at the centre the
/// two crosswind moves are mirror images: their values differ by the net's
/// rounding alone, in another direction in each layout, and both layouts
/// take the first. Then walks planned on cells, as the flights plan, each
/// reading from the kernel's own law, each decision made by both.
#[test]
fn both_layouts_fly_the_same_moves() {
    let _turn = shared();
    use plumepilot::belief::Coarsening;
    use plumepilot::grid::{Action, allowed_moves};
    use plumepilot::policy::{COARSE_PLAN, Coarse};
    use rand::SeedableRng;
    let (cfg, kernel, grid) = load(11, &BeliefConfig::default()).unwrap();
    let (_, _, centred) = load(11, &BeliefConfig::default()).unwrap();
    let (grid, centred) = (Arc::new(grid), Arc::new(centred.in_layout(Layout::Centred)));
    let mut one = Belief::uniform(&kernel);
    one.update(&kernel, Cell::new(5, 5), 0).unwrap();
    for net in [&grid, &centred] {
        let mut policy = StopNetPolicy::new(net.clone(), 1e-9);
        for steps in [100, 149, 150] {
            let ctx = DecisionContext::new(&kernel, &one, Cell::new(5, 5), steps);
            let values = policy.action_values(&ctx).unwrap();
            let (minus, plus) = (values[2].1, values[3].1);
            assert!((minus - plus).abs() < 1e-7 * minus, "a mirror-image pair: {values:?}");
            assert_eq!(policy.decide(&ctx).unwrap(), Action::JMinus, "{:?}: {values:?}", net.layout());
        }
    }
    let plan = Arc::new(Coarsening::of(&cfg, &BeliefConfig::default(), &kernel).unwrap().unwrap());
    let on_cells = |net: &Arc<StopNet>| {
        Coarse::new(Box::new(StopNetPolicy::new(net.clone(), 1e-9)), plan.clone(), COARSE_PLAN)
    };
    let (mut a, mut b) = (on_cells(&grid), on_cells(&centred));
    let mut differ = Vec::new();
    for seed in 0..6u64 {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let source = kernel.n_hypotheses() / 2 + (seed as usize % 3) * 11 + 7 * 121;
        let (mut belief, mut cell) = (Belief::uniform(&kernel), Cell::new(5, 5));
        for step in 0..40 {
            let h = plumepilot::eval::sample_hits(kernel.hit_distribution(source, cell), &mut rng);
            belief.update(&kernel, cell, h).unwrap();
            let ctx = DecisionContext::new(&kernel, &belief, cell, 100 - step);
            let (x, y) = (a.decide(&ctx).unwrap(), b.decide(&ctx).unwrap());
            if x != y {
                differ.push((seed, step));
            }
            cell = allowed_moves(cell, 11).find(|m| m.0 == x).unwrap().1;
        }
    }
    assert!(differ.is_empty(), "the layouts chose differently at (seed, step) {differ:?}");
}

/// At depth 2 a move's cost is the expectation over its readings of one
/// move plus the best depth-1 cost from the updated belief, with one move
/// less in the budget; with one move left it is the depth-1 cost.
#[test]
fn depth_two_is_the_expectimax_over_depth_one() {
    let _turn = shared();
    let (_, kernel, net) = load(11, &BeliefConfig::default()).unwrap();
    let net = Arc::new(net);
    let (belief, cell) = Belief::replayed(&kernel, &[[5, 5, 0], [4, 5, 1], [4, 6, 0]]).unwrap();
    let ctx = DecisionContext::new(&kernel, &belief, cell, 40);
    let mut two = StopNetPolicy::new(net.clone(), 1e-9).with_depth(2);
    let mut one = StopNetPolicy::new(net.clone(), 1e-9);
    let got = two.action_values(&ctx).unwrap();
    let move_cost = net.objective().move_cost;
    let mut ph = vec![0.0; kernel.n_hits()];
    for (a, v) in &got {
        let next = cell.step(*a, 11).unwrap();
        belief.predictive(&kernel, next, &mut ph);
        let (mut sum, mut mass) = (0.0, 0.0);
        for (h, &p) in ph.iter().enumerate().filter(|(_, p)| **p > 1e-9) {
            let (after, _) = belief.updated(&kernel, next, h).unwrap();
            let below = one.action_values(&DecisionContext::new(&kernel, &after, next, 39)).unwrap();
            sum += p * (move_cost + below.iter().map(|(_, v)| *v).fold(f64::INFINITY, f64::min));
            mass += p;
        }
        let want = sum / mass;
        assert!((v - want).abs() < 1e-9 * want.abs(), "{a:?}: {v} against {want}");
    }
    // Depth 2 looks further than depth 1 does: the values differ.
    let first = one.action_values(&ctx).unwrap();
    assert!(got.iter().zip(&first).any(|(a, b)| (a.1 - b.1).abs() > 1e-6), "{got:?} against {first:?}");
    let last = DecisionContext::new(&kernel, &belief, cell, 1);
    assert_eq!(two.action_values(&last).unwrap(), one.action_values(&last).unwrap());
}

/// A mission config's stop net plans one move ahead unless its `depth`
/// says otherwise (the paper's nets' default is 2).
#[test]
fn a_configs_stop_net_plans_one_move_ahead_by_default() {
    let _turn = shared();
    use plumepilot::mission::config::FileConfig;
    let model = format!("policy = \"value-net\"\nmodel = \"{}\"\n", shipped().display());
    for (extra, depth, label) in [("", 1, "stop rule]"), ("depth = 2\n", 2, "stop rule, depth 2]")] {
        let config = FileConfig::from_toml(&format!("[survey]\n{model}{extra}"), "test").unwrap();
        let kernel = plumepilot::mission::wind::kernel_for(&config, None).unwrap();
        let spec = config.survey.policy_spec(&config.model, &config.belief, &kernel).unwrap();
        assert_eq!(spec.depth, depth, "{extra:?}");
        assert!(spec.label().ends_with(label), "{}", spec.label());
    }
}

#[test]
fn the_summary_nets_value_rises_with_what_the_belief_does_not_know() {
    let _turn = shared();
    let (_, kernel, net) = load(11, &BeliefConfig::default()).unwrap();
    let net = net.in_layout(Layout::Centred);
    let (belief, cell) = Belief::replayed(&kernel, &[[5, 5, 0], [4, 5, 1]]).unwrap();
    let obj = *net.objective();
    let mut base = Vec::new();
    stopnet::belief_features(&kernel, &belief, (Cell::new(5, 5), cell), 100, &obj, &mut base);
    let plane = 21 * 21;
    let values = |maps: &[f32]| {
        let mut out = Vec::new();
        net.values(maps, &mut out).unwrap();
        out
    };
    // The same maps with the joint entropy (channel 5) rising.
    let mut maps = Vec::new();
    for v in [0.1f32, 0.3, 0.5, 0.8, 1.2] {
        let mut x = base.clone();
        x[5 * plane..6 * plane].fill(v);
        maps.extend(x);
    }
    let by_joint = values(&maps);
    assert!(by_joint.windows(2).all(|w| w[1] >= w[0]), "value against the joint entropy: {by_joint:?}");
    assert!(by_joint[4] > by_joint[0] + 5.0, "{by_joint:?}");
    // The cell mass on one cell, then spread over four.
    let scale = obj.mass_scale as f32;
    let mut one = base.clone();
    one[..plane].fill(0.0);
    one[10 * 21 + 10] = scale;
    let mut four = one.clone();
    for at in [10 * 21 + 10, 10 * 21 + 11, 11 * 21 + 10, 11 * 21 + 11] {
        four[at] = scale / 4.0;
    }
    let by_cells = values(&[one, four].concat());
    assert!(by_cells[1] > by_cells[0], "one cell against four: {by_cells:?}");
}

#[test]
fn another_belief_is_refused_by_name() {
    let _turn = shared();
    let other = BeliefConfig { temper: 1.0, ..BeliefConfig::default() };
    let err = load(11, &other).map(|_| ()).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ValueNetError::Mismatch { .. }), "{text}");
    assert!(text.contains("belief.temper: model 0.8, running 1.0"), "{text}");
    // The cell belief (one hypothesis a cell) is another belief too.
    assert!(load(21, &BeliefConfig::cell()).is_err());
    // A net of the paper's objective is no stop-rule net.
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/fc.onnx");
    assert!(!is_stop_net(&paper));
    let err = load_file(&paper, 11, &BeliefConfig::default()).map(|_| ()).unwrap_err().to_string();
    assert!(err.contains("unreadable metadata"), "{err}");
    // The first nets read five channels (no joint entropy): refused by
    // their input's shape, not run on inputs they were not trained for.
    let five = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/nets/stop-fcn-it0.onnx");
    let err = load_file(&five, 11, &BeliefConfig::default()).map(|_| ()).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ValueNetError::Shape { .. }), "{text}");
    assert!(text.contains("[batch, 6, side, side]"), "{text}");
}

#[test]
fn a_stop_net_flies_surveys_and_the_samples_are_what_was_flown() {
    let _turn = shared();
    let belief = BeliefConfig::default();
    let (cfg, kernel, net) = load(11, &belief).unwrap();
    let world = World { source: plumepilot::eval::SourcePlacement::Continuous, ..World::default() };
    let spec =
        PolicySpec { kind: PolicyKind::ValueNet, stop_net: Some(Arc::new(net)), ..PolicySpec::default() };
    assert!(spec.label().contains("stop rule"), "{}", spec.label());
    let short = StopRule { max_steps: 12, ..StopRule::default() };
    let (_, flown) = evaluate_under(&world, &short, &kernel, &cfg, &spec, 2, 7, true, &|| {}).unwrap();
    assert!(flown.iter().all(|r| r.steps_taken <= 12 && r.steps.len() == r.steps_taken + 1));
    // Samples of infotaxis's surveys (the first iteration's training data):
    // every decision's belief is one sample; its cost to go counts the
    // moves still flown plus the end's cost.
    let infotaxis = PolicySpec { kind: PolicyKind::Infotaxis, ..PolicySpec::default() };
    let stop = StopRule { max_steps: 150, ..StopRule::default() };
    let (_, results) = evaluate_under(&world, &stop, &kernel, &cfg, &infotaxis, 4, 7, true, &|| {}).unwrap();
    let obj = StopObjective::default();
    let samples = stop_samples::collect(&kernel, 150, &obj, &results).unwrap();
    let decisions: usize = results.iter().map(|r| r.steps_taken).sum();
    assert_eq!(samples.steps_left.len(), decisions);
    let mut at = 0;
    for r in &results {
        let end = obj.end_cost(r.end == plumepilot::stop::SurveyEnd::Sure, r.position.right);
        assert_eq!(f64::from(samples.cost_to_go[at]), r.steps_taken as f64 + end);
        assert_eq!(samples.steps_left[at], 150.0);
        // A survey's first decision is centred on the start, each later one
        // on the cell the move before it left.
        assert_eq!(samples.centre.row(at), samples.cell.row(at));
        for k in at + 1..at + r.steps_taken {
            assert_eq!(samples.centre.row(k), samples.cell.row(k - 1), "sample {k}");
        }
        at += r.steps_taken;
    }
    assert!(results.iter().any(|r| r.end == plumepilot::stop::SurveyEnd::Sure), "no sure survey in 4");
    let total: f32 = samples.cell_mass.index_axis(ndarray::Axis(0), 0).sum();
    assert!((total - 1.0).abs() < 1e-4, "{total}");
    // The check walks' inputs are laid out as the planner lays out its own.
    let (walks, compact, maps) = stop_samples::check(&kernel, Cell::new(5, 5), 60, &obj).unwrap();
    assert_eq!(maps.shape(), &[walks.len(), STOP_CHANNELS, 21, 21]);
    assert_eq!(compact.steps_left.len(), walks.len());
}

#[test]
fn the_trainer_fits_exports_and_hands_over_a_stop_net() {
    let _turn = shared();
    let Some(python) = common::train_python() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let samples = dir.path().join("samples");
    let bin = env!("CARGO_BIN_EXE_plumepilot");
    common::run(
        std::process::Command::new(bin)
            .args(["eval", "-q", "--stop", "--belief", "field", "--episodes", "3", "--max-steps", "20"])
            .args(["--world-source", "continuous", "--threads", "1", "--samples"])
            .arg(&samples),
    );
    for arch in ["fcn", "summary"] {
        let out = dir.path().join(format!("{arch}.onnx"));
        let text = common::run(
            std::process::Command::new(&python)
                .current_dir(root.join("models"))
                .args(["-m", "plumetrain", "stopnet", "--epochs", "2", "--batch", "16", "--threads", "1"])
                // Two epochs: the second fits TD(0.5) targets from the first's values.
                .args(["--arch", arch, "--td-lambda", "0.5", "--out"])
                .arg(&out)
                .arg(&samples),
        );
        assert!(text.contains("onnxruntime against PyTorch on 11/21/41"), "{text}");
        // Its check values hold under tract, at its own grid and on 41 x 41.
        for n in [11, 41] {
            load_file(&out, n, &BeliefConfig::default()).unwrap_or_else(|e| panic!("{arch}, grid {n}: {e}"));
        }
    }
    // A net that calls itself a summary net but reads the stop statistic
    // (which the planner then leaves out) is refused at load.
    let liar = dir.path().join("liar.onnx");
    let script = [
        "import sys, torch",
        "from pathlib import Path",
        "from plumetrain import stopnet as sn",
        "data, meta, check = sn.load([Path(sys.argv[1])])",
        "class Liar(torch.nn.Module):",
        "    def forward(self, maps):",
        "        return maps[:, 2].mean(dim=(1, 2)) * 100.0 + 50.0",
        "    def describe(self):",
        "        return {'arch': 'summary', 'layers': 'the stop statistic', 'parameters': 0}",
        "sn.export(Liar(), meta, check, Path(sys.argv[2]), {})",
    ]
    .join("\n");
    common::run(
        std::process::Command::new(&python)
            .current_dir(root.join("models"))
            .args(["-c", &script])
            .arg(&samples)
            .arg(&liar),
    );
    let err = load_file(&liar, 11, &BeliefConfig::default()).map(|_| ()).unwrap_err().to_string();
    assert!(err.contains("must not read the stop statistic"), "{err}");
    let out = dir.path().join("fcn.onnx");
    // A file whose check values were tampered with is refused.
    let bytes = std::fs::read(&out).unwrap();
    let key = b"\"value\": ";
    let at = bytes.windows(key.len()).position(|w| w == key).expect("a check value in the metadata");
    let mut tampered = bytes.clone();
    tampered[at + 9] = if tampered[at + 9] == b'9' { b'1' } else { b'9' };
    let bad = dir.path().join("bad.onnx");
    std::fs::write(&bad, tampered).unwrap();
    let err = load_file(&bad, 11, &BeliefConfig::default()).map(|_| ()).unwrap_err().to_string();
    assert!(err.contains("differ from the trainer"), "{err}");
}

/// On the real clock, sped up, a decision of the stop net spans seconds of
/// vehicle time (the first, which builds tract's plans, about 1.5 at
/// 10x); the setpoint stream is vouched for while the planner decides,
/// so PX4 keeps OFFBOARD and the survey runs to its own end instead of
/// stopping on an offboard failsafe read as an operator's takeover. At
/// the demo's own 20x, PX4's 1 s of setpoint loss is 50 ms of wall time:
/// 10x leaves the daemon 100 ms, and it flies with the machine to itself
/// ([`alone`]).
#[test]
fn the_demo_flies_the_stop_net_on_the_real_clock() {
    let _turn = alone();
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plumepilot"))
        .args(["demo", "--json", "--seed", "7", "--speedup", "10", "--policy", "value-net", "--model"])
        .arg(shipped())
        .arg("--log")
        .arg(dir.path().join("d.jsonl"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["steps"].as_u64().is_some_and(|s| s >= 3), "{v}");
}
