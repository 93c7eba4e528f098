//! One simulated episode: the world draws hits from the same kernel the
//! belief uses (the paper's evaluation protocol).

use super::world::World;
use crate::belief::{Belief, BeliefError, Drps};
use crate::config::{ModelConfig, StopRule};
use crate::grid::{Action, Cell};
use crate::model::HitKernel;
use crate::policy::{DecisionContext, Policy, PolicyError};
use crate::stop::{Answer, StopTracker, SurveyEnd};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// One observation of an episode (step 0 is the start observation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Episode number.
    pub episode: usize,
    /// Step, 0 for the start observation.
    pub step: usize,
    /// The action that led here (`None` at step 0).
    pub action: Option<Action>,
    /// Cell `[i, j]` of the observation.
    pub cell: [usize; 2],
    /// Hits observed.
    pub hits: usize,
    /// Posterior entropy after the update, nats.
    pub entropy: f64,
    /// A fleet peer's observation (its system id; `step` is its own
    /// index); `None`: the traced agent's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<u8>,
}

/// The outcome of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    /// True hypothesis, flat index.
    pub truth: usize,
    /// True flux index.
    pub truth_flux: usize,
    /// Largest posterior `>= threshold` and on the truth.
    pub success: bool,
    /// Sum of the posterior entropies after each action step, nats.
    pub cumulative_entropy: f64,
    /// Entropy after the last update, nats.
    pub final_entropy: f64,
    /// Relative DRPS per axis after the last update.
    pub drps_rel: Drps,
    /// Every observation, when tracing.
    pub steps: Vec<StepRecord>,
    /// Probability of the final estimate (the MAP hypothesis).
    pub map_p: f64,
    /// Distance from the MAP cell's centre to the true source, metres.
    pub location_error_m: f64,
    /// |MAP flux - true flux|.
    pub flux_error: f64,
    /// The final estimate holds `p >= 0.5` and is wrong.
    pub confidently_wrong: bool,
    /// The true hypothesis has posterior probability zero at the end.
    pub truth_eliminated: bool,
    /// Readings every hypothesis gave probability zero (left out of the
    /// belief; only in worlds that are not the model).
    pub impossible_readings: usize,
    /// The final posterior over the kernel's atmospheres.
    pub atmosphere_posterior: Vec<f64>,
    /// Actions flown after the start observation.
    pub steps_taken: usize,
    /// How the episode ended: sure, or its step budget.
    pub end: SurveyEnd,
    /// The final answer (cell, its probability, credible regions).
    pub answer: Answer,
    /// The answer's cell is the true source's cell.
    pub right_location: bool,
    /// The answer's (cell, flux) is the truth's.
    pub right_source: bool,
    /// The 50% credible region holds the true cell.
    pub in_region_50: bool,
    /// The 90% credible region holds the true cell.
    pub in_region_90: bool,
    /// The position answer against the true source.
    pub position: crate::eval::calibration::PositionOutcome,
}

/// The episode could not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The policy failed.
    #[error("policy failed: {0}")]
    Policy(#[from] PolicyError),
    /// A Bayes update was refused.
    #[error("belief update failed: {0}")]
    Belief(#[from] BeliefError),
}

/// The position answer of `belief` against a source at `src` (cells).
fn position_outcome(
    belief: &Belief,
    kernel: &HitKernel,
    answer: &Answer,
    src: [f64; 2],
    cell_m: f64,
    radius_m: f64,
) -> crate::eval::calibration::PositionOutcome {
    let pm = crate::locate::PositionMass::of(belief, kernel);
    let radii = pm.radii(answer.position_ij, &crate::eval::calibration::RADIUS_LEVELS);
    let error_m = crate::locate::dist(answer.position_ij, src) * cell_m;
    crate::eval::calibration::PositionOutcome {
        p: answer.position_p,
        error_m,
        right: error_m <= radius_m,
        radii_m: [radii[0] * cell_m, radii[1] * cell_m, radii[2] * cell_m],
    }
}

/// Draws a hit count from a hit distribution with one uniform number.
pub fn sample_hits(dist: &[f64], rng: &mut impl Rng) -> usize {
    let u: f64 = rng.random();
    let mut cum = 0.0;
    for (h, &p) in dist.iter().enumerate() {
        cum += p;
        if u < cum {
            return h;
        }
    }
    // Rounding left the sum a hair below u: take the last possible value.
    dist.iter().rposition(|&p| p > 0.0).unwrap_or(0)
}

/// Runs one episode against the true hypothesis `truth`, drawing hits with
/// `rng`; records every step when `trace` is set.
pub fn run_episode(
    kernel: &HitKernel,
    cfg: &ModelConfig,
    policy: &mut dyn Policy,
    truth: usize,
    episode: usize,
    rng: &mut impl Rng,
    trace: bool,
) -> Result<EpisodeResult, EpisodeError> {
    run_episode_in(&World::default(), &StopRule::paper(), kernel, cfg, policy, truth, episode, rng, trace)
}

/// [`run_episode`] in `world`: the true source is in hypothesis `truth`'s
/// cell (where the world puts it) with its flux, and readings come from the
/// world. The paper's world with the paper's belief draws from the belief's
/// own kernel, exactly as [`run_episode`] always has; with a field belief it
/// draws the paper's law. Readings saturate at the true flux's cap in the
/// paper's kernel, as the paper's sensor does. The episode ends as `stop`
/// says: sure, or after its budget of actions ([`StopRule::paper`]: the
/// paper's `cfg.steps`, no stop). Planners see at most `cfg.steps` steps
/// left (a receding horizon once the budget is longer).
#[allow(clippy::too_many_arguments)]
pub fn run_episode_in(
    world: &World,
    stop: &StopRule,
    kernel: &HitKernel,
    cfg: &ModelConfig,
    policy: &mut dyn Policy,
    truth: usize,
    episode: usize,
    rng: &mut impl Rng,
    trace: bool,
) -> Result<EpisodeResult, EpisodeError> {
    let n = kernel.grid_size();
    let [si, sj] = cfg.start();
    let mut cell = Cell::new(si, sj);
    let mut belief = Belief::uniform(kernel);
    let truth_hyp = belief.hypothesis(truth);
    let paper = world.is_paper() && kernel.is_paper();
    let source = world.truth(Cell::new(truth_hyp.i, truth_hyp.j), truth_hyp.flux_index, rng);
    // The paper's sensor saturates at the true flux's cap (where its kernel
    // puts every reading at the source); so do the world's readings.
    let max_hits = kernel.paper_caps()[truth_hyp.flux_index] as usize;
    let plume = world.plume(cfg);
    let mut impossible = 0;
    let mut steps = Vec::new();
    let mut observe = |belief: &mut Belief, cell: Cell, step: usize, action: Option<Action>, rng: &mut _| {
        let hits = if paper {
            sample_hits(kernel.hit_distribution(truth, cell), rng)
        } else {
            world.reading(&plume, cfg, &source, cell, max_hits, rng)
        };
        match belief.update(kernel, cell, hits) {
            Ok(_) => {}
            // The model cannot explain it: the belief stays as it was.
            Err(BeliefError::Impossible { .. }) if !paper => impossible += 1,
            Err(e) => return Err(e.into()),
        }
        if trace {
            steps.push(StepRecord {
                episode,
                step,
                action,
                cell: [cell.i, cell.j],
                hits,
                entropy: belief.entropy(),
                origin: None,
            });
        }
        Ok::<_, EpisodeError>(())
    };
    observe(&mut belief, cell, 0, None, rng)?;
    let budget = stop.budget_steps(cfg.steps);
    let mut tracker = StopTracker::new(*stop);
    let radius_m = stop.radius_m;
    let mut sure = stop.enabled && tracker.update(&Answer::of(&belief, kernel, radius_m));
    let mut cumulative = 0.0;
    let mut taken = 0;
    while !sure && taken < budget {
        let step = taken + 1;
        let steps_left = (budget - taken).min(cfg.steps.max(1));
        let ctx = DecisionContext::new(kernel, &belief, cell, steps_left);
        let action = policy.decide(&ctx)?;
        cell = cell.step(action, n).ok_or(PolicyError::NoAction(cell.i, cell.j))?;
        observe(&mut belief, cell, step, Some(action), rng)?;
        cumulative += belief.entropy();
        taken = step;
        sure = stop.enabled && tracker.update(&Answer::of(&belief, kernel, radius_m));
    }
    let answer = Answer::of(&belief, kernel, radius_m);
    let truth_cell = [truth_hyp.i, truth_hyp.j];
    let map = belief.map();
    let right = (map.i, map.j, map.flux_index) == (truth_hyp.i, truth_hyp.j, truth_hyp.flux_index);
    let success = map.p >= cfg.success_threshold && right;
    let src = source.position();
    let location_error_m = (map.i as f64 - src[0]).hypot(map.j as f64 - src[1]) * world.cell_m;
    let position = position_outcome(&belief, kernel, &answer, src, world.cell_m, radius_m);
    let fluxes = kernel.fluxes();
    Ok(EpisodeResult {
        map_p: map.p,
        location_error_m,
        flux_error: (fluxes[map.flux_index] - fluxes[truth_hyp.flux_index]).abs(),
        confidently_wrong: map.p >= 0.5 && !right,
        steps_taken: taken,
        end: if sure { SurveyEnd::Sure } else { SurveyEnd::Steps },
        right_location: answer.cell == truth_cell,
        right_source: right,
        in_region_50: answer.region_50.contains(&truth_cell),
        in_region_90: answer.region_90.contains(&truth_cell),
        position,
        answer,
        truth_eliminated: belief.hypothesis(truth).p <= 0.0,
        atmosphere_posterior: belief.atmosphere_posterior(),
        impossible_readings: impossible,
        truth,
        truth_flux: truth_hyp.flux_index,
        success,
        cumulative_entropy: cumulative,
        final_entropy: belief.entropy(),
        drps_rel: belief.drps_relative(truth),
        steps,
    })
}
