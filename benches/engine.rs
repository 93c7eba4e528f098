//! Criterion benchmarks of the engine's hot paths: kernel build, one Bayes
//! update, one infotaxis decision, one n-step decision, and a whole episode,
//! with the paper's belief; and the kernel build, one update and one
//! infotaxis decision (both objectives) with the default field belief.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use plumepilot::config::{BeliefConfig, Objective};
use plumepilot::eval::{episode_rng, run_episode};
use plumepilot::policy::{DecisionContext, Infotaxis, NStepInfotaxis, Policy};
use plumepilot::{Belief, Cell, HitKernel, ModelConfig};
use std::hint::black_box;

/// A belief after a few informative observations (not the flat prior).
fn mid_episode(k: &HitKernel) -> Belief {
    let mut b = Belief::uniform(k);
    for (i, j, h) in [(5, 5, 0), (4, 5, 0), (3, 5, 1), (3, 6, 0), (4, 6, 2)] {
        b.update(k, Cell::new(i, j), h).unwrap();
    }
    b
}

fn engine(c: &mut Criterion) {
    let cfg = ModelConfig::default();
    c.bench_function("kernel_build_paper", |b| b.iter(|| HitKernel::new(black_box(&cfg)).unwrap()));
    let k = HitKernel::new(&cfg).unwrap();
    let belief = mid_episode(&k);
    c.bench_function("bayes_update", |b| {
        b.iter_batched_ref(
            || belief.clone(),
            |bel| bel.update(&k, black_box(Cell::new(4, 6)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let ctx = DecisionContext { kernel: &k, belief: &belief, cell: Cell::new(4, 6), steps_left: 15 };
    c.bench_function("infotaxis_decision", |b| {
        b.iter(|| Infotaxis::default().decide(black_box(&ctx)).unwrap())
    });
    let mut two = NStepInfotaxis::new(2, 1e-9);
    c.bench_function("nstep2_decision", |b| b.iter(|| two.decide(black_box(&ctx)).unwrap()));
    c.bench_function("infotaxis_episode", |b| {
        let mut ep = 0;
        b.iter(|| {
            ep += 1;
            let mut rng = episode_rng(1, ep, 0);
            run_episode(&k, &cfg, &mut Infotaxis::default(), ep % 605, ep, &mut rng, false).unwrap()
        })
    });
}

fn field(c: &mut Criterion) {
    let cfg = ModelConfig::default();
    let bc = BeliefConfig::default();
    c.bench_function("kernel_build_field", |b| {
        b.iter(|| HitKernel::for_belief(black_box(&cfg), &bc, 10.0).unwrap())
    });
    let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
    let belief = mid_episode(&k);
    c.bench_function("field_bayes_update", |b| {
        b.iter_batched_ref(
            || belief.clone(),
            |bel| bel.update(&k, black_box(Cell::new(4, 6)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let ctx = DecisionContext { kernel: &k, belief: &belief, cell: Cell::new(4, 6), steps_left: 15 };
    for (name, objective) in [
        ("field_infotaxis_decision", Objective::Joint),
        ("field_source_infotaxis_decision", Objective::Source),
    ] {
        let mut policy = Infotaxis { objective, ..Infotaxis::default() };
        c.bench_function(name, |b| b.iter(|| policy.decide(black_box(&ctx)).unwrap()));
    }
    // The field belief before the calibration knobs (Poisson laws, plain
    // Bayes): the default's negative-binomial laws and tempered update
    // should cost the same.
    let plain = BeliefConfig { dispersion: 0.0, temper: 1.0, ..BeliefConfig::default() };
    let kp = HitKernel::for_belief(&cfg, &plain, 10.0).unwrap();
    let bp = mid_episode(&kp);
    c.bench_function("field_plain_bayes_update", |b| {
        b.iter_batched_ref(
            || bp.clone(),
            |bel| bel.update(&kp, black_box(Cell::new(4, 6)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let ctx_plain = DecisionContext { kernel: &kp, belief: &bp, cell: Cell::new(4, 6), steps_left: 15 };
    let mut policy = Infotaxis::default();
    c.bench_function("field_plain_infotaxis_decision", |b| {
        b.iter(|| policy.decide(black_box(&ctx_plain)).unwrap())
    });
    // 3 x 3 sub-cell source hypotheses: 9 times the hypotheses.
    let sub = BeliefConfig { source_hypotheses: 3, ..BeliefConfig::default() };
    let k = HitKernel::for_belief(&cfg, &sub, 10.0).unwrap();
    let belief = mid_episode(&k);
    let ctx = DecisionContext { kernel: &k, belief: &belief, cell: Cell::new(4, 6), steps_left: 15 };
    let mut policy = Infotaxis::default();
    c.bench_function("field_subcell3_infotaxis_decision", |b| {
        b.iter(|| policy.decide(black_box(&ctx)).unwrap())
    });
}

criterion_group!(benches, engine, field);
criterion_main!(benches);
