//! One simulated episode: the world draws hits from the same kernel the
//! belief uses (the paper's evaluation protocol).

use crate::belief::{Belief, BeliefError, Drps};
use crate::config::ModelConfig;
use crate::grid::{Action, Cell};
use crate::model::HitKernel;
use crate::policy::{DecisionContext, Policy, PolicyError};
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
    let n = kernel.grid_size();
    let [si, sj] = cfg.start();
    let mut cell = Cell::new(si, sj);
    let mut belief = Belief::uniform(kernel);
    let mut steps = Vec::new();
    let mut observe = |belief: &mut Belief, cell: Cell, step: usize, action: Option<Action>, rng: &mut _| {
        let hits = sample_hits(kernel.hit_distribution(truth, cell), rng);
        belief.update(kernel, cell, hits)?;
        if trace {
            steps.push(StepRecord {
                episode,
                step,
                action,
                cell: [cell.i, cell.j],
                hits,
                entropy: belief.entropy(),
            });
        }
        Ok::<_, EpisodeError>(())
    };
    observe(&mut belief, cell, 0, None, rng)?;
    let mut cumulative = 0.0;
    for step in 1..=cfg.steps {
        let ctx = DecisionContext { kernel, belief: &belief, cell, steps_left: cfg.steps - step + 1 };
        let action = policy.decide(&ctx)?;
        cell = cell.step(action, n).ok_or(PolicyError::NoAction(cell.i, cell.j))?;
        observe(&mut belief, cell, step, Some(action), rng)?;
        cumulative += belief.entropy();
    }
    let map = belief.map();
    let truth_hyp = belief.hypothesis(truth);
    let success = map.p >= cfg.success_threshold
        && (map.i, map.j, map.flux_index) == (truth_hyp.i, truth_hyp.j, truth_hyp.flux_index);
    Ok(EpisodeResult {
        truth,
        truth_flux: truth_hyp.flux_index,
        success,
        cumulative_entropy: cumulative,
        final_entropy: belief.entropy(),
        drps_rel: belief.drps_relative(truth),
        steps,
    })
}
