//! `eval` in worlds that are not the belief's model: the paper's world is
//! unchanged, and a source anywhere in its cell breaks the paper's belief
//! as measured independently (issue: 4% success, 24% confidently wrong, the
//! truth eliminated in 53% of 1,000 episodes).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::eval::{SourcePlacement, World, evaluate, evaluate_in};
use plumepilot::policy::{PolicyKind, PolicySpec};
use plumepilot::{HitKernel, ModelConfig};

fn infotaxis() -> PolicySpec {
    PolicySpec { kind: PolicyKind::Infotaxis, ..PolicySpec::default() }
}

#[test]
fn the_papers_world_gives_exactly_the_old_results() {
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let (a, ra) = evaluate(&k, &cfg, &infotaxis(), 300, 9, false, &|| {}).unwrap();
    let (b, rb) = evaluate_in(&World::default(), &k, &cfg, &infotaxis(), 300, 9, false, &|| {}).unwrap();
    assert_eq!(a.success, b.success);
    assert_eq!(a.cumulative_entropy_mean, b.cumulative_entropy_mean);
    assert_eq!(ra, rb);
    assert_eq!(b.world_label, "paper");
    // Centred sources: a right estimate is at distance 0.
    assert!(rb.iter().filter(|r| r.success).all(|r| r.location_error_m == 0.0));
    assert!(rb.iter().all(|r| !r.truth_eliminated && r.impossible_readings == 0));
    let in_bins: usize = b.calibration.iter().map(|c| c.episodes).sum();
    assert_eq!(in_bins, 300, "every survey in one calibration bin");
}

#[test]
fn a_source_anywhere_in_its_cell_breaks_the_papers_belief() {
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let world = World { source: SourcePlacement::Continuous, position_sd_m: 0.5, ..World::default() };
    let (r, results) = evaluate_in(&world, &k, &cfg, &infotaxis(), 1000, 1, false, &|| {}).unwrap();
    assert_eq!(r.world_label, "continuous source, position sd 0.5 m");
    assert!(r.success < 0.10, "success {}", r.success);
    assert!(
        r.confidently_wrong > 0.15 && r.confidently_wrong < 0.35,
        "confidently wrong {}",
        r.confidently_wrong
    );
    assert!(r.truth_eliminated > 0.4 && r.truth_eliminated < 0.7, "eliminated {}", r.truth_eliminated);
    assert!(r.location_error_m.median > 5.0, "{:?}", r.location_error_m);
    // Eliminated truths end wrong (or with no estimate at all), never right.
    assert!(results.iter().filter(|e| e.truth_eliminated).all(|e| !e.success));
    // Deterministic: the same seed, the same numbers.
    let (again, _) = evaluate_in(&world, &k, &cfg, &infotaxis(), 1000, 1, false, &|| {}).unwrap();
    assert_eq!(
        (again.success, again.confidently_wrong, again.location_error_m),
        (r.success, r.confidently_wrong, r.location_error_m)
    );
}

#[test]
fn the_field_belief_holds_where_the_papers_breaks() {
    use plumepilot::config::BeliefConfig;
    let cfg = ModelConfig::default();
    let world = World { source: SourcePlacement::Continuous, position_sd_m: 0.5, ..World::default() };
    let paper = HitKernel::new(&cfg).unwrap();
    // The field belief of the field table (one hypothesis a cell, Poisson
    // laws, plain Bayes); the calibrated cell belief is checked below.
    let plain =
        BeliefConfig { dispersion: 0.0, temper: 1.0, source_hypotheses: 1, ..BeliefConfig::default() };
    let field = HitKernel::for_belief(&cfg, &plain, world.cell_m).unwrap();
    let (p, _) = evaluate_in(&world, &paper, &cfg, &infotaxis(), 400, 1, false, &|| {}).unwrap();
    let (f, results) = evaluate_in(&world, &field, &cfg, &infotaxis(), 400, 1, false, &|| {}).unwrap();
    assert_eq!((p.belief.as_str(), f.belief.as_str()), ("paper", "field"));
    // No reading can rule the truth out, and the estimate is far better.
    assert!(results.iter().all(|e| !e.truth_eliminated && e.impossible_readings == 0));
    assert!(f.success > p.success + 0.1, "field {} against paper {}", f.success, p.success);
    assert!(
        f.confidently_wrong < p.confidently_wrong / 2.0,
        "{} vs {}",
        f.confidently_wrong,
        p.confidently_wrong
    );
    // The atmosphere's posterior is reported, one value per hypothesis.
    assert_eq!(f.atmospheres.len(), 15);
    let total: f64 = f.atmosphere_posterior_mean.iter().sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    // In the paper's world the field belief reads the paper's law and still
    // finds most sources; the paper's belief keeps its exact results.
    let (fp, _) = evaluate_in(&World::default(), &field, &cfg, &infotaxis(), 400, 1, false, &|| {}).unwrap();
    assert!(fp.success > 0.3, "field belief in the paper's world: {}", fp.success);
    // The calibrated cell belief (negative-binomial laws, 0.8-tempered) is
    // slower to be sure and sure less often wrongly: it never rules the
    // truth out, and ends confidently wrong less often still.
    let cell = BeliefConfig { source_hypotheses: 1, temper: 0.8, ..BeliefConfig::default() };
    let calibrated = HitKernel::for_belief(&cfg, &cell, world.cell_m).unwrap();
    let (d, results) = evaluate_in(&world, &calibrated, &cfg, &infotaxis(), 400, 1, false, &|| {}).unwrap();
    assert!(results.iter().all(|e| !e.truth_eliminated && e.impossible_readings == 0));
    assert!(d.success > p.success, "default {} against paper {}", d.success, p.success);
    assert!(d.confidently_wrong < f.confidently_wrong, "{} vs {}", d.confidently_wrong, f.confidently_wrong);
}

#[test]
fn an_intermittent_world_moves_the_atmosphere_posterior_towards_intermittency() {
    use plumepilot::config::BeliefConfig;
    let cfg = ModelConfig::default();
    // The cell belief: the atmospheres alone, one hypothesis a cell.
    let bc = BeliefConfig { source_hypotheses: 1, ..BeliefConfig::default() };
    let field = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
    let gusty = World { source: SourcePlacement::Continuous, zero_p: 0.4, ..World::default() };
    let (g, _) = evaluate_in(&gusty, &field, &cfg, &infotaxis(), 300, 2, false, &|| {}).unwrap();
    let (c, _) = evaluate_in(&World::default(), &field, &cfg, &infotaxis(), 300, 2, false, &|| {}).unwrap();
    // Posterior mass on the most intermittent level (every third atmosphere).
    let most = |r: &plumepilot::eval::EvalReport| -> f64 {
        r.atmospheres
            .iter()
            .zip(&r.atmosphere_posterior_mean)
            .filter(|(a, _)| a.zero_p == 0.4)
            .map(|(_, p)| p)
            .sum()
    };
    assert!(most(&g) > most(&c) + 0.05, "gusty {} calm {}", most(&g), most(&c));
}
