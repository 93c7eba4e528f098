//! The evaluator: determinism, the paper's numbers at a small scale, every
//! policy on generic grids and odd inputs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::config::HitCaps;
use plumepilot::eval::evaluate;
use plumepilot::grid::allowed_moves;
use plumepilot::policy::{DecisionContext, PolicyKind, PolicySpec};
use plumepilot::{Belief, Cell, HitKernel, ModelConfig};

const ALL: [PolicyKind; 6] = [
    PolicyKind::Infotaxis,
    PolicyKind::NStep,
    PolicyKind::SpaceAware,
    PolicyKind::Random,
    PolicyKind::Lawnmower,
    PolicyKind::Stay,
];

fn spec(kind: PolicyKind) -> PolicySpec {
    PolicySpec { kind, ..PolicySpec::default() }
}

fn run(
    cfg: &ModelConfig,
    kind: PolicyKind,
    episodes: usize,
    seed: u64,
    trace: bool,
) -> plumepilot::eval::EvalReport {
    let k = HitKernel::new(cfg).unwrap();
    let (report, results) = evaluate(&k, cfg, &spec(kind), episodes, seed, trace, &|| {}).unwrap();
    assert_eq!(results.len(), episodes);
    if trace {
        for r in &results {
            assert_eq!(r.steps.len(), cfg.steps + 1);
            for w in r.steps.windows(2) {
                let a = w[1].action.unwrap();
                let from = Cell::new(w[0].cell[0], w[0].cell[1]);
                assert_eq!(from.step(a, cfg.grid_size), Some(Cell::new(w[1].cell[0], w[1].cell[1])));
            }
        }
    }
    report
}

#[test]
fn identical_whatever_the_thread_count() {
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let go = |threads: usize, kind: PolicyKind| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| evaluate(&k, &cfg, &spec(kind), 300, 42, true, &|| {}).unwrap())
    };
    for kind in [PolicyKind::Infotaxis, PolicyKind::Random] {
        let (a, ra) = go(1, kind);
        let (b, rb) = go(2, kind);
        assert_eq!(ra, rb, "{kind:?}: per-episode results differ");
        assert_eq!((a.success, a.cumulative_entropy_mean), (b.success, b.cumulative_entropy_mean));
    }
    // A different seed gives a different run.
    let (c, _) = evaluate(&k, &cfg, &spec(PolicyKind::Random), 300, 43, false, &|| {}).unwrap();
    let (a, _) = go(2, PolicyKind::Random);
    assert_ne!(a.cumulative_entropy_mean, c.cumulative_entropy_mean);
}

#[test]
fn infotaxis_reproduces_the_paper_at_small_scale() {
    // 2,000 episodes: the paper's 58% lies well inside +/- 4 points.
    let r = run(&ModelConfig::default(), PolicyKind::Infotaxis, 2000, 7, false);
    assert!((0.54..=0.62).contains(&r.success), "success {}", r.success);
    // Success grows with the flux, as in the paper's Table 1.
    assert!(r.success_per_flux[0] < r.success_per_flux[4]);
    let lawn = run(&ModelConfig::default(), PolicyKind::Lawnmower, 2000, 7, false);
    let random = run(&ModelConfig::default(), PolicyKind::Random, 2000, 7, false);
    assert!(lawn.success < 0.25 && random.success < 0.15, "{} {}", lawn.success, random.success);
    assert!(r.cumulative_entropy_mean < lawn.cumulative_entropy_mean);
    assert!(r.success_ci95[0] < r.success && r.success < r.success_ci95[1]);
}

#[test]
fn every_policy_on_generic_grids() {
    let small = ModelConfig { grid_size: 7, fluxes: vec![1.0, 3.0, 5.0], steps: 12, ..Default::default() };
    let large = ModelConfig { grid_size: 15, steps: 10, ..Default::default() };
    for cfg in [small, large] {
        cfg.validate().unwrap();
        for kind in ALL {
            let episodes = if kind == PolicyKind::NStep || kind == PolicyKind::SpaceAware { 6 } else { 40 };
            let r = run(&cfg, kind, episodes, 3, true);
            assert_eq!(r.success_per_flux.len(), cfg.fluxes.len());
            assert!(r.final_entropy_mean.is_finite() && r.cumulative_entropy_mean.is_finite());
        }
    }
}

#[test]
fn odd_inputs_do_not_panic() {
    let cases = [
        ModelConfig { fluxes: vec![2.0], ..Default::default() },
        ModelConfig { wind_speed: 0.0, ..Default::default() },
        ModelConfig { grid_size: 1, steps: 3, ..Default::default() },
        ModelConfig { grid_size: 2, fluxes: vec![1.0, 50.0], steps: 4, ..Default::default() },
        ModelConfig { hit_caps: HitCaps::Explicit(vec![1, 1, 1, 1, 1]), steps: 5, ..Default::default() },
        ModelConfig { steps: 0, ..Default::default() },
    ];
    for cfg in cases {
        cfg.validate().unwrap();
        for kind in ALL {
            let r = run(&cfg, kind, 5, 1, true);
            assert!(r.final_entropy_mean >= 0.0, "{cfg:?} {kind:?}");
        }
    }
}

#[test]
fn policies_never_leave_the_grid() {
    let cfg = ModelConfig { grid_size: 5, ..Default::default() };
    let k = HitKernel::new(&cfg).unwrap();
    let b = Belief::uniform(&k);
    for kind in ALL {
        for cell in [Cell::new(0, 0), Cell::new(0, 4), Cell::new(4, 0), Cell::new(4, 4), Cell::new(2, 0)] {
            let mut p = spec(kind).build(5, cell, 9);
            for steps_left in [1, 5] {
                let a = p.decide(&DecisionContext::new(&k, &b, cell, steps_left)).unwrap();
                assert!(allowed_moves(cell, 5).any(|(m, _)| m == a), "{kind:?} at {cell:?} chose {a:?}");
            }
        }
    }
}

#[test]
fn lookahead_of_depth_one_is_infotaxis() {
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let one = PolicySpec { kind: PolicyKind::NStep, depth: 1, ..PolicySpec::default() };
    let (_, a) = evaluate(&k, &cfg, &one, 50, 5, true, &|| {}).unwrap();
    let (_, b) = evaluate(&k, &cfg, &spec(PolicyKind::Infotaxis), 50, 5, true, &|| {}).unwrap();
    assert_eq!(a, b);
}
