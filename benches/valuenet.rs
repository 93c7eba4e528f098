//! Criterion benchmarks of the value-net policy under tract: one decision of
//! each shipped model (45 successors from a mid-episode belief), at depth 1
//! (the paper's policy), at depth 1 skipping the net on each move's least
//! likely outcomes up to 1% of its probability, and, for the FC net, depth 2;
//! and `fc-field.onnx` at depth 1 on the cell field belief it was made for.
//!
//! Run in the dev profile, which optimises dependencies fully, so tract is
//! not built a second time: `cargo bench --profile dev --bench valuenet`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use plumepilot::config::BeliefConfig;
use plumepilot::policy::{DecisionContext, Policy, ValueNetPolicy};
use plumepilot::valuenet::ValueNet;
use plumepilot::{Belief, Cell, HitKernel, ModelConfig};
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

fn valuenet(c: &mut Criterion) {
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let mut belief = Belief::uniform(&k);
    for (i, j, h) in [(5, 5, 0), (4, 5, 0), (3, 5, 1), (3, 6, 0), (4, 6, 2)] {
        belief.update(&k, Cell::new(i, j), h).unwrap();
    }
    let ctx = DecisionContext::new(&k, &belief, Cell::new(4, 6), 15);
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    for name in ["fc", "cnn"] {
        let net = Arc::new(ValueNet::load_for(&models.join(format!("{name}.onnx")), &cfg, &k).unwrap());
        let mut one = ValueNetPolicy::new(net.clone(), 1, 1e-9);
        c.bench_function(&format!("valuenet_{name}_decision"), |b| {
            b.iter(|| one.decide(black_box(&ctx)).unwrap())
        });
        let mut skipping = ValueNetPolicy::new(net.clone(), 1, 1e-9).with_skip_mass(0.01);
        c.bench_function(&format!("valuenet_{name}_decision_skip_mass_0.01"), |b| {
            b.iter(|| skipping.decide(black_box(&ctx)).unwrap())
        });
        if name == "fc" {
            let mut two = ValueNetPolicy::new(net, 2, 1e-9);
            c.bench_function("valuenet_fc_depth2_decision", |b| {
                b.iter(|| two.decide(black_box(&ctx)).unwrap())
            });
        }
    }
    // The field belief's net on the cell field belief it was trained on
    // (9,075 hypotheses; the default position belief has 16 times more).
    let field = HitKernel::for_belief(&cfg, &BeliefConfig::cell(), 10.0).unwrap();
    let mut belief = Belief::uniform(&field);
    for (i, j, h) in [(5, 5, 0), (4, 5, 0), (3, 5, 1), (3, 6, 0), (4, 6, 2)] {
        belief.update(&field, Cell::new(i, j), h).unwrap();
    }
    let ctx = DecisionContext::new(&field, &belief, Cell::new(4, 6), 15);
    let net = Arc::new(ValueNet::load_for(&models.join("fc-field.onnx"), &cfg, &field).unwrap());
    let mut one = ValueNetPolicy::new(net, 1, 1e-9);
    c.bench_function("valuenet_fc_field_decision", |b| b.iter(|| one.decide(black_box(&ctx)).unwrap()));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = valuenet
}
criterion_main!(benches);
