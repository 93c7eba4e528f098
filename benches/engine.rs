//! Criterion benchmarks of the engine's hot paths: kernel build, one Bayes
//! update, one infotaxis decision, one n-step decision, and a whole episode,
//! with the paper's belief; and the kernel build, one update (first and
//! repeated reading of a cell), the answer and one infotaxis decision (each
//! objective) with the default field belief, beside the cell-averaged
//! field belief that was the default before it; the live map's update; and
//! one decision of the stop-rule value net beside one of infotaxis, with a
//! Bayes update, and its parts (the sum into cells, the predictive laws, the
//! outcome passes, the plan alone, the net), on 11 x 11, 21 x 21 and 41 x 41
//! grids.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use plumepilot::config::{BeliefConfig, Objective};
use plumepilot::eval::{episode_rng, run_episode};
use plumepilot::policy::{DecisionContext, Infotaxis, NStepInfotaxis, Policy};
use plumepilot::stop::Answer;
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
    let ctx = DecisionContext::new(&k, &belief, Cell::new(4, 6), 15);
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
    // A cell not sampled before.
    c.bench_function("field_bayes_update", |b| {
        b.iter_batched_ref(
            || belief.clone(),
            |bel| bel.update(&k, black_box(Cell::new(4, 7)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let ctx = DecisionContext::new(&k, &belief, Cell::new(4, 6), 15);
    for (name, objective) in [
        ("field_infotaxis_decision", Objective::Joint),
        ("field_source_infotaxis_decision", Objective::Source),
        ("field_position_infotaxis_decision", Objective::Position),
    ] {
        let mut policy = Infotaxis { objective, ..Infotaxis::default() };
        c.bench_function(name, |b| b.iter(|| policy.decide(black_box(&ctx)).unwrap()));
    }
    // A repeated reading (the belief sampled (4, 6) once): the powered
    // likelihood is computed for the update's rows.
    c.bench_function("field_bayes_update_repeat", |b| {
        b.iter_batched_ref(
            || belief.clone(),
            |bel| bel.update(&k, black_box(Cell::new(4, 6)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    // The answer after each update: the position estimate and its mass
    // within 5 m, the cell answer and its regions.
    c.bench_function("field_answer", |b| b.iter(|| Answer::of(black_box(&belief), &k, 5.0)));
    // The default before the position belief: the cell-averaged field
    // belief (one hypothesis a cell), 0.8-tempered.
    let cell = BeliefConfig {
        source_hypotheses: 1,
        temper: 0.8,
        repeat_correlation: 0.0,
        ..BeliefConfig::default()
    };
    let kc = HitKernel::for_belief(&cfg, &cell, 10.0).unwrap();
    let bcell = mid_episode(&kc);
    c.bench_function("field_cell_bayes_update", |b| {
        b.iter_batched_ref(
            || bcell.clone(),
            |bel| bel.update(&kc, black_box(Cell::new(4, 6)), 3).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let ctx_cell = DecisionContext::new(&kc, &bcell, Cell::new(4, 6), 15);
    let mut policy = Infotaxis::default();
    c.bench_function("field_cell_infotaxis_decision", |b| {
        b.iter(|| policy.decide(black_box(&ctx_cell)).unwrap())
    });
}

/// The live map of one update (docs/telemetry.md): the cell marginal,
/// its 95% radius and the encoded chunks, on the default belief (11 x 11)
/// and on a 41 x 41 marginal.
fn live_map(c: &mut Criterion) {
    use plumepilot::livemap::{LiveMap, MapUpdate, radius_95_cells};
    let cfg = ModelConfig::default();
    let k = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
    let belief = mid_episode(&k);
    let at = Answer::of(&belief, &k, 5.0).position_ij;
    let update = |cells: Vec<f64>, n: usize, at: [f64; 2]| MapUpdate {
        step: 5,
        n,
        radius_95_cells: radius_95_cells(&cells, n, at),
        cells,
        drone: [4, 6],
        hits: 2,
        estimate_ij: at,
        cell_m: 10.0,
        ended: false,
    };
    c.bench_function("live_map_update_11", |b| {
        b.iter(|| {
            let mut m = LiveMap::new(1.0e9);
            m.update(0.0, &update(black_box(&belief).marginal_cell(), 11, at))
        })
    });
    let big: Vec<f64> = (0..41 * 41).map(|k| 1.0 / (1.0 + ((k % 41) as f64 - 20.0).powi(2))).collect();
    c.bench_function("live_map_update_41", |b| {
        b.iter(|| {
            let mut m = LiveMap::new(1.0e9);
            m.update(0.0, &update(black_box(big.clone()), 41, [20.0, 20.0]))
        })
    });
}

fn stop_net(c: &mut Criterion) {
    use plumepilot::belief::Coarsening;
    use plumepilot::policy::{COARSE_PLAN, Coarse, Policy, StopNetPolicy};
    use plumepilot::valuenet::StopNet;
    use std::sync::Arc;
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/stop-summary.onnx");
    let bc = BeliefConfig::default();
    for n in [11, 21, 41] {
        let cfg = ModelConfig { grid_size: n, ..ModelConfig::default() };
        let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        let plan = Arc::new(Coarsening::of(&cfg, &bc, &k).unwrap().unwrap());
        let m = n / 2;
        let mut belief = Belief::uniform(&k);
        for (i, j, h) in [(m, m, 0), (m - 1, m, 0), (m - 2, m, 1), (m - 2, m + 1, 0), (m - 1, m + 1, 2)] {
            belief.update(&k, Cell::new(i, j), h).unwrap();
        }
        let cell = Cell::new(m - 1, m + 1);
        let ctx = DecisionContext::new(&k, &belief, cell, 100);
        let net = Arc::new(StopNet::load_for(&file, &cfg, &bc, &k).unwrap());
        // A decision is the update with the last reading, then the plan:
        // on the survey's belief, and on cells (the default switch, here
        // on cells: the sub-cell positions are near uniform this early).
        let mut planners: Vec<(&str, Box<dyn Policy>)> = vec![
            ("stop_net", Box::new(StopNetPolicy::new(net.clone(), 1e-9))),
            ("infotaxis", Box::new(Infotaxis::default())),
            (
                "stop_net_cells",
                Box::new(Coarse::new(
                    Box::new(StopNetPolicy::new(net.clone(), 1e-9)),
                    plan.clone(),
                    COARSE_PLAN,
                )),
            ),
            (
                "infotaxis_cells",
                Box::new(Coarse::new(Box::new(Infotaxis::default()), plan.clone(), COARSE_PLAN)),
            ),
        ];
        if n == 11 {
            // Two moves ahead, on cells (about 25 one-move decisions).
            let two = StopNetPolicy::new(net.clone(), 1e-9).with_depth(2);
            planners.push((
                "stop_net_cells_depth2",
                Box::new(Coarse::new(Box::new(two), plan.clone(), COARSE_PLAN)),
            ));
        }
        // The two parts of a decision that do not depend on the planner.
        c.bench_function(&format!("bayes_update_{n}"), |b| {
            b.iter_batched_ref(
                || belief.clone(),
                |bel| bel.update(&k, cell, 0).unwrap(),
                criterion::BatchSize::LargeInput,
            )
        });
        let mut coarse = Belief::uniform(plan.kernel());
        c.bench_function(&format!("coarsen_{n}"), |b| {
            b.iter(|| plan.coarsen_into(black_box(&belief), &mut coarse))
        });
        // The stop net's lookahead pass over the coarse belief, one move.
        let hits: Vec<usize> = (0..k.n_hits()).collect();
        let mut scratch = Vec::new();
        c.bench_function(&format!("cell_outcomes_{n}"), |b| {
            b.iter(|| {
                let mut total = 0.0;
                coarse.position_outcomes(plan.kernel(), cell, &hits, &mut scratch, |_, _, _, e| total += e);
                total
            })
        });
        // The same pass for the five moves of a decision, all hit values.
        let cells: Vec<Cell> = plumepilot::grid::allowed_moves(cell, n).map(|(_, c)| c).collect();
        let five: Vec<(Cell, &[usize])> = cells.iter().map(|&c| (c, &hits[..])).collect();
        c.bench_function(&format!("cell_moves_outcomes_{n}"), |b| {
            b.iter(|| {
                let mut total = 0.0;
                coarse.moves_outcomes(plan.kernel(), black_box(&five), &mut scratch, |_, _, _, _, e| {
                    total += e
                });
                total
            })
        });
        // The stop net's plan alone, on the coarse belief (a decision on
        // cells less the update and the sum into cells).
        let mut alone = StopNetPolicy::new(net.clone(), 1e-9);
        c.bench_function(&format!("stop_net_plan_on_cells_{n}"), |b| {
            b.iter(|| {
                alone
                    .decide(&DecisionContext {
                        kernel: plan.kernel(),
                        belief: black_box(&coarse),
                        ..DecisionContext::new(&k, &belief, cell, 100)
                    })
                    .unwrap()
            })
        });
        // The five predictive laws of a decision on cells, and the net on
        // 45 leaves (five moves of nine readings, a decision's batch early
        // in a survey), to split the decision's time.
        let mut ph = vec![0.0; k.n_hits()];
        c.bench_function(&format!("cell_predictive_{n}"), |b| {
            b.iter(|| coarse.predictive(plan.kernel(), black_box(cell), &mut ph))
        });
        // The same laws for the five moves, in one pass.
        let (mut laws, mut weighted) = (vec![0.0; cells.len() * k.n_hits()], vec![0.0; cells.len()]);
        c.bench_function(&format!("cell_move_laws_{n}"), |b| {
            b.iter(|| coarse.predictive_many(plan.kernel(), black_box(&cells), &mut laws, &mut weighted))
        });
        let mut maps = Vec::new();
        net.belief_input(plan.kernel(), &coarse, (cell, cell), 100, &mut maps);
        let one = maps.clone();
        for _ in 1..45 {
            maps.extend_from_slice(&one);
        }
        let mut values = Vec::new();
        c.bench_function(&format!("stop_net_values_45_{n}"), |b| {
            b.iter(|| net.values(black_box(&maps), &mut values).unwrap())
        });
        for (name, mut policy) in planners {
            c.bench_function(&format!("{name}_update_and_decision_{n}"), |b| {
                b.iter_batched_ref(
                    || belief.clone(),
                    |bel| {
                        bel.update(&k, cell, 0).unwrap();
                        policy.decide(&DecisionContext { belief: bel, ..ctx }).unwrap()
                    },
                    criterion::BatchSize::LargeInput,
                )
            });
        }
    }
}

criterion_group!(benches, engine, field, live_map, stop_net);
criterion_main!(benches);
