//! The episode simulator and evaluator behind `plumepilot eval`.
//!
//! Episodes run in parallel (rayon). Each episode's randomness (true source,
//! hits, random policies) comes from its own generator seeded by
//! `(seed, episode)`, so results are identical whatever the thread count.

pub mod calibration;
pub mod episode;
pub mod samples;
pub mod stats;
pub mod stop_samples;
pub mod world;

pub use episode::{EpisodeError, EpisodeResult, StepRecord, run_episode, run_episode_in, sample_hits};
pub use world::{PlumeModel, SourcePlacement, World};

use crate::config::{ModelConfig, StopRule};
use crate::grid::Cell;
use crate::model::{Atmosphere, HitKernel};
use crate::policy::PolicySpec;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// SplitMix64 finaliser: decorrelates nearby seeds.
pub fn mix_seed(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The world's generator for `episode` of a run seeded with `seed`.
pub fn episode_rng(seed: u64, episode: usize, stream: u64) -> Pcg64 {
    Pcg64::seed_from_u64(mix_seed(mix_seed(seed) ^ mix_seed(episode as u64) ^ stream))
}

/// Median and 75th percentile of one axis' relative DRPS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 75th percentile.
    pub p75: f64,
}

/// Relative DRPS summary per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrpsSummary {
    /// Source wind-axis index.
    pub i: Spread,
    /// Source crosswind index.
    pub j: Spread,
    /// Flux.
    pub flux: Spread,
}

/// What `plumepilot eval` prints and writes with `--json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Policy name.
    pub policy: String,
    /// Episodes run.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Success fraction.
    pub success: f64,
    /// Wilson 95% interval of the success fraction.
    pub success_ci95: [f64; 2],
    /// Success fraction per true flux, in flux-list order.
    pub success_per_flux: Vec<f64>,
    /// Wilson 95% intervals per true flux.
    pub success_per_flux_ci95: Vec<[f64; 2]>,
    /// Episodes per true flux.
    pub episodes_per_flux: Vec<usize>,
    /// Mean cumulative entropy (sum over the action steps), nats.
    pub cumulative_entropy_mean: f64,
    /// Mean final entropy, nats.
    pub final_entropy_mean: f64,
    /// Relative DRPS median and 75th percentile per axis.
    pub drps_rel: DrpsSummary,
    /// Wall time of the episodes, seconds.
    pub wall_s: f64,
    /// Episodes per second of wall time.
    pub episodes_per_s: f64,
    /// Worker threads used.
    pub threads: usize,
    /// The model configuration evaluated.
    pub model: ModelConfig,
    /// The true world: `paper`, or the knobs that differ from it.
    #[serde(default)]
    pub world_label: String,
    /// The true world's settings.
    #[serde(default)]
    pub world: World,
    /// Fraction of surveys ending confidently wrong (p >= 0.5 on a wrong
    /// hypothesis).
    #[serde(default)]
    pub confidently_wrong: f64,
    /// Fraction of surveys whose true hypothesis ended with probability zero.
    #[serde(default)]
    pub truth_eliminated: f64,
    /// Median and 90th percentile of the distance from the MAP cell's
    /// centre to the true source, metres.
    #[serde(default)]
    pub location_error_m: Quantiles,
    /// Mean |MAP flux - true flux|.
    #[serde(default)]
    pub flux_error_mean: f64,
    /// Success rate per bin of the final MAP probability.
    #[serde(default)]
    pub calibration: Vec<CalibrationBin>,
    /// The belief: `paper` or `field`.
    #[serde(default)]
    pub belief: String,
    /// The belief's atmospheres (one, nominal, for the paper's).
    #[serde(default)]
    pub atmospheres: Vec<Atmosphere>,
    /// The final posterior over the atmospheres, averaged over episodes.
    #[serde(default)]
    pub atmosphere_posterior_mean: Vec<f64>,
    /// The answers under the stop rule: answered, sure and right or wrong,
    /// calibration of the stated probability, coverage of the regions.
    #[serde(default)]
    pub answers: Option<calibration::AnswerReport>,
}

/// A median and a 90th percentile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Quantiles {
    /// Median.
    pub median: f64,
    /// 90th percentile.
    pub p90: f64,
}

/// Surveys whose final MAP probability fell in `[p_lo, p_hi)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationBin {
    /// Lower edge.
    pub p_lo: f64,
    /// Upper edge (the last bin includes 1).
    pub p_hi: f64,
    /// Surveys in the bin.
    pub episodes: usize,
    /// Their success rate (the estimate right and `p >= threshold`) —
    /// for a calibrated belief about the bin's probabilities.
    pub right: f64,
}

/// Edges of the calibration bins.
const CALIBRATION_EDGES: [f64; 6] = [0.0, 0.25, 0.5, 0.75, 0.9, 1.0];

/// Runs `episodes` episodes of `spec` and summarises them. `on_episode` is
/// called once per finished episode (from worker threads) for progress.
/// Returns the report and every episode's result, in episode order.
pub fn evaluate(
    kernel: &HitKernel,
    cfg: &ModelConfig,
    spec: &PolicySpec,
    episodes: usize,
    seed: u64,
    trace: bool,
    on_episode: &(dyn Fn() + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>), EpisodeError> {
    evaluate_in(&World::default(), kernel, cfg, spec, episodes, seed, trace, on_episode)
}

/// [`evaluate`] in `world` (the paper's world gives exactly [`evaluate`]'s
/// results).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_in(
    world: &World,
    kernel: &HitKernel,
    cfg: &ModelConfig,
    spec: &PolicySpec,
    episodes: usize,
    seed: u64,
    trace: bool,
    on_episode: &(dyn Fn() + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>), EpisodeError> {
    evaluate_under(world, &StopRule::paper(), kernel, cfg, spec, episodes, seed, trace, on_episode)
}

/// [`evaluate_in`] with episodes that end as `stop` says (sure, or on its
/// budget); [`StopRule::paper`] gives exactly [`evaluate_in`]'s results.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_under(
    world: &World,
    stop: &StopRule,
    kernel: &HitKernel,
    cfg: &ModelConfig,
    spec: &PolicySpec,
    episodes: usize,
    seed: u64,
    trace: bool,
    on_episode: &(dyn Fn() + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>), EpisodeError> {
    let start = Instant::now();
    let [si, sj] = cfg.start();
    let n_hyp = kernel.n_hypotheses();
    let results = (0..episodes)
        .into_par_iter()
        .map(|ep| {
            let mut rng = episode_rng(seed, ep, 0);
            let truth = rng.random_range(0..n_hyp);
            let policy_seed = mix_seed(seed ^ mix_seed(ep as u64 ^ 0x5EED));
            let mut policy = spec.build(cfg.grid_size, Cell::new(si, sj), policy_seed);
            let r = run_episode_in(world, stop, kernel, cfg, policy.as_mut(), truth, ep, &mut rng, trace);
            on_episode();
            r
        })
        .collect::<Result<Vec<_>, _>>()?;
    let wall_s = start.elapsed().as_secs_f64();
    let report = summarise(&spec.label(), kernel, cfg, world, stop, seed, &results, wall_s);
    Ok((report, results))
}

/// The answer report of episodes flown under `stop`.
fn answers(stop: &StopRule, results: &[EpisodeResult]) -> calibration::AnswerReport {
    let outcomes: Vec<calibration::Outcome> = results
        .iter()
        .map(|r| {
            let a = &r.answer;
            calibration::Outcome {
                sure: stop.counts_as_sure(
                    r.end == crate::stop::SurveyEnd::Sure,
                    [a.position_p, a.cell_p, a.source_p],
                ),
                location_p: a.cell_p,
                right_location: r.right_location,
                source_p: a.source_p,
                right_source: r.right_source,
                in_region_50: r.in_region_50,
                in_region_90: r.in_region_90,
                region_50_cells: a.region_50.len(),
                region_90_cells: a.region_90.len(),
                position: r.position,
                steps: r.steps_taken,
                flight_s: None,
            }
        })
        .collect();
    calibration::AnswerReport::new(*stop, &outcomes)
}

/// Builds the report of a set of episode results flown under `stop`.
#[allow(clippy::too_many_arguments)]
pub fn summarise(
    policy: &str,
    kernel: &HitKernel,
    cfg: &ModelConfig,
    world: &World,
    stop: &StopRule,
    seed: u64,
    results: &[EpisodeResult],
    wall_s: f64,
) -> EvalReport {
    let nf = cfg.fluxes.len();
    let successes = results.iter().filter(|r| r.success).count();
    let mut per_flux_n = vec![0usize; nf];
    let mut per_flux_s = vec![0usize; nf];
    for r in results {
        per_flux_n[r.truth_flux] += 1;
        per_flux_s[r.truth_flux] += usize::from(r.success);
    }
    let spread = |f: fn(&EpisodeResult) -> f64| {
        let mut v: Vec<f64> = results.iter().map(f).collect();
        Spread { median: stats::quantile(&mut v, 0.5), p75: stats::quantile(&mut v, 0.75) }
    };
    let cum: Vec<f64> = results.iter().map(|r| r.cumulative_entropy).collect();
    let fin: Vec<f64> = results.iter().map(|r| r.final_entropy).collect();
    let n = results.len();
    let frac =
        |f: fn(&EpisodeResult) -> bool| results.iter().filter(|r| f(r)).count() as f64 / n.max(1) as f64;
    let mut loc: Vec<f64> = results.iter().map(|r| r.location_error_m).collect();
    let location_error_m =
        Quantiles { median: stats::quantile(&mut loc, 0.5), p90: stats::quantile(&mut loc, 0.9) };
    let flux_err: Vec<f64> = results.iter().map(|r| r.flux_error).collect();
    let calibration = CALIBRATION_EDGES
        .windows(2)
        .map(|e| {
            let last = e[1] >= 1.0;
            let inside: Vec<&EpisodeResult> =
                results.iter().filter(|r| r.map_p >= e[0] && (r.map_p < e[1] || last)).collect();
            let right = inside.iter().filter(|r| r.success).count() as f64 / inside.len().max(1) as f64;
            CalibrationBin { p_lo: e[0], p_hi: e[1], episodes: inside.len(), right }
        })
        .collect();
    let atms = kernel.atmospheres();
    let mut atm_mean = vec![0.0; atms.len()];
    for r in results {
        for (m, q) in atm_mean.iter_mut().zip(&r.atmosphere_posterior) {
            *m += q / n.max(1) as f64;
        }
    }
    EvalReport {
        belief: if kernel.is_paper() { "paper" } else { "field" }.into(),
        atmospheres: atms.to_vec(),
        atmosphere_posterior_mean: atm_mean,
        world_label: world.label(),
        world: *world,
        confidently_wrong: frac(|r| r.confidently_wrong),
        truth_eliminated: frac(|r| r.truth_eliminated),
        location_error_m,
        flux_error_mean: stats::mean(&flux_err),
        calibration,
        policy: policy.to_string(),
        episodes: n,
        seed,
        success: successes as f64 / n.max(1) as f64,
        success_ci95: stats::wilson95(successes, n),
        success_per_flux: per_flux_n
            .iter()
            .zip(&per_flux_s)
            .map(|(&t, &s)| s as f64 / t.max(1) as f64)
            .collect(),
        success_per_flux_ci95: per_flux_n
            .iter()
            .zip(&per_flux_s)
            .map(|(&t, &s)| stats::wilson95(s, t))
            .collect(),
        episodes_per_flux: per_flux_n,
        cumulative_entropy_mean: stats::mean(&cum),
        final_entropy_mean: stats::mean(&fin),
        drps_rel: DrpsSummary {
            i: spread(|r| r.drps_rel.i),
            j: spread(|r| r.drps_rel.j),
            flux: spread(|r| r.drps_rel.flux),
        },
        wall_s,
        episodes_per_s: n as f64 / wall_s.max(1e-9),
        threads: rayon::current_num_threads(),
        model: cfg.clone(),
        answers: Some(answers(stop, results)),
    }
}
