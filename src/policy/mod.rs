//! Policies: belief and position in, action out.
//!
//! Every policy implements [`Policy`]. Actions come in the spec's order and
//! ties (values within [`TIE_REL`] relative) go to the lowest action index;
//! moves off the grid are never chosen.

mod baselines;
mod coarse;
mod infotaxis;
mod lookahead;
mod space_aware;
mod stop_net;
mod value_net;

pub use baselines::{Lawnmower, RandomWalk, Stay};
pub use coarse::{COARSE_PLAN, Coarse};
pub use infotaxis::{Infotaxis, expected_entropies};
pub use lookahead::NStepInfotaxis;
pub use space_aware::SpaceAwareInfotaxis;
pub use stop_net::{NET_TIE_REL, StopNetPolicy};
pub use value_net::ValueNetPolicy;

use crate::belief::{Belief, Coarsening};
use crate::config::{BeliefConfig, ModelConfig, Objective};
use crate::grid::{Action, Cell, allowed_moves};
use crate::model::HitKernel;
use crate::model::kernel::KernelError;
use crate::valuenet::{StopNet, ValueNet};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Relative difference under which two action values count as a tie.
pub const TIE_REL: f64 = 1e-12;

/// What a policy sees when it decides.
#[derive(Debug, Clone, Copy)]
pub struct DecisionContext<'a> {
    /// The observation model.
    pub kernel: &'a HitKernel,
    /// The current posterior.
    pub belief: &'a Belief,
    /// The agent's cell.
    pub cell: Cell,
    /// Actions left in the episode, this one included (`>= 1`).
    pub steps_left: usize,
    /// Joint entropy (nats) the survey's belief holds beyond `belief`'s:
    /// what a coarsened belief summed out ([`Coarse`]); 0 otherwise.
    pub entropy_offset_nats: f64,
}

impl<'a> DecisionContext<'a> {
    /// The context of a decision on the survey's own belief (nothing
    /// summed out).
    pub fn new(kernel: &'a HitKernel, belief: &'a Belief, cell: Cell, steps_left: usize) -> Self {
        DecisionContext { kernel, belief, cell, steps_left, entropy_offset_nats: 0.0 }
    }
}

/// A policy failed to decide.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The belief could not be propagated (see [`crate::belief::BeliefError`]).
    #[error(transparent)]
    Belief(#[from] crate::belief::BeliefError),
    /// The value net failed (see [`crate::valuenet::ValueNetError`]).
    #[error(transparent)]
    ValueNet(#[from] crate::valuenet::ValueNetError),
    /// A value-net policy was asked for without a loaded model.
    #[error("the value-net policy needs a model (--model FILE or survey.model)")]
    NoModel,
    /// No action is allowed (cannot happen on a valid grid).
    #[error("no allowed action from cell ({0}, {1})")]
    NoAction(usize, usize),
}

/// A decision rule for the next grid action.
pub trait Policy: Send {
    /// Short name used in reports.
    fn name(&self) -> &'static str;
    /// Chooses the next action; never a move off the grid.
    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError>;
}

/// The policies available from the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    /// One-step infotaxis (the paper's baseline).
    Infotaxis,
    /// Expectimax of the cumulative entropy over `depth` steps.
    NStep,
    /// Space-aware infotaxis (Loisy & Eloy 2022).
    SpaceAware,
    /// Uniformly random allowed action.
    Random,
    /// Fixed crosswind sweep.
    Lawnmower,
    /// Never move.
    Stay,
    /// A trained value net (paper Eq. 13), with optional lookahead.
    ValueNet,
}

impl PolicyKind {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Infotaxis => "infotaxis",
            PolicyKind::NStep => "n-step",
            PolicyKind::SpaceAware => "space-aware",
            PolicyKind::Random => "random",
            PolicyKind::Lawnmower => "lawnmower",
            PolicyKind::Stay => "stay",
            PolicyKind::ValueNet => "value-net",
        }
    }

    /// Parses a command-line name.
    pub fn parse(name: &str) -> Option<Self> {
        [
            PolicyKind::Infotaxis,
            PolicyKind::NStep,
            PolicyKind::SpaceAware,
            PolicyKind::Random,
            PolicyKind::Lawnmower,
            PolicyKind::Stay,
            PolicyKind::ValueNet,
        ]
        .into_iter()
        .find(|k| k.name() == name)
    }
}

/// Everything needed to build a fresh policy for each episode.
#[derive(Debug, Clone)]
pub struct PolicySpec {
    /// Which policy.
    pub kind: PolicyKind,
    /// Lookahead depth of [`PolicyKind::NStep`] and [`PolicyKind::ValueNet`]
    /// (1 = the paper's value policy).
    pub depth: usize,
    /// Branches with a predictive probability below this are skipped by the
    /// lookahead (0 = exact).
    pub prune_p: f64,
    /// Lane spacing of the lawnmower, in cells.
    pub lane_spacing: usize,
    /// The loaded model of [`PolicyKind::ValueNet`], shared by all episodes.
    pub net: Option<Arc<ValueNet>>,
    /// The loaded stop-rule net of [`PolicyKind::ValueNet`] (instead of
    /// `net`: a file whose architecture is `fcn`).
    pub stop_net: Option<Arc<StopNet>>,
    /// [`PolicyKind::ValueNet`]: over this many last actions, maximise the
    /// probability of success instead of the entropy (0 = never).
    pub success_steps: usize,
    /// The success threshold those steps aim at (`model.success_threshold`).
    pub success_threshold: f64,
    /// [`PolicyKind::ValueNet`]: the net skips each move's least likely
    /// outcomes up to this total probability (0 = none; see
    /// [`ValueNetPolicy::with_skip_mass`]).
    pub skip_mass: f64,
    /// [`PolicyKind::ValueNet`]: average the net over each leaf and its
    /// crosswind mirror image (see [`ValueNetPolicy::with_mirror`]).
    pub mirror: bool,
    /// [`PolicyKind::Infotaxis`] with a field belief: which entropy.
    pub objective: Objective,
    /// The belief's coarsening, for planning on cells while the sub-cell
    /// positions do not matter ([`Coarse`]); none = always the survey's
    /// own belief.
    pub coarse: Option<Arc<Coarsening>>,
    /// [`Coarse`]'s switch: plan on cells while the sub-cell positions hold
    /// at least this fraction of `ln K²`.
    pub coarse_plan: f64,
}

impl Default for PolicySpec {
    fn default() -> Self {
        PolicySpec {
            kind: PolicyKind::Infotaxis,
            depth: 2,
            prune_p: 1e-9,
            lane_spacing: 2,
            net: None,
            stop_net: None,
            success_steps: 0,
            success_threshold: 0.5,
            skip_mass: 0.0,
            mirror: false,
            objective: Objective::Joint,
            coarse: None,
            coarse_plan: COARSE_PLAN,
        }
    }
}

impl PolicySpec {
    /// This spec planning on cells while the sub-cell positions are near
    /// uniform (`coarse_plan`, see [`Coarse`]), where `belief` has sub-cell
    /// positions to sum out; `kernel` is the survey's, of `model` and
    /// `belief`.
    pub fn with_coarse(
        mut self,
        model: &ModelConfig,
        belief: &BeliefConfig,
        kernel: &HitKernel,
        coarse_plan: f64,
    ) -> Result<Self, KernelError> {
        self.coarse_plan = coarse_plan;
        self.coarse =
            if coarse_plan <= 1.0 { Coarsening::of(model, belief, kernel)?.map(Arc::new) } else { None };
        Ok(self)
    }

    /// A new policy for one episode starting in `start` on an `n × n` grid;
    /// `seed` drives any randomness it has.
    pub fn build(&self, n: usize, start: Cell, seed: u64) -> Box<dyn Policy> {
        let policy = self.build_fine(n, start, seed);
        // The planners of the belief; a paper-style net was checked against
        // the survey's own kernel and plans on it.
        let plans = match self.kind {
            PolicyKind::Infotaxis | PolicyKind::NStep | PolicyKind::SpaceAware => true,
            PolicyKind::ValueNet => self.stop_net.is_some(),
            PolicyKind::Random | PolicyKind::Lawnmower | PolicyKind::Stay => false,
        };
        match &self.coarse {
            Some(plan) if plans => Box::new(Coarse::new(policy, plan.clone(), self.coarse_plan)),
            _ => policy,
        }
    }

    fn build_fine(&self, n: usize, start: Cell, seed: u64) -> Box<dyn Policy> {
        match self.kind {
            PolicyKind::Infotaxis => Box::new(Infotaxis {
                objective: self.objective,
                success_steps: self.success_steps,
                success_threshold: self.success_threshold,
            }),
            PolicyKind::NStep => Box::new(NStepInfotaxis::new(self.depth, self.prune_p)),
            PolicyKind::SpaceAware => Box::new(SpaceAwareInfotaxis),
            PolicyKind::Random => Box::new(RandomWalk::new(seed)),
            PolicyKind::Lawnmower => Box::new(Lawnmower::new(n, start, self.lane_spacing)),
            PolicyKind::Stay => Box::new(Stay),
            PolicyKind::ValueNet => match (&self.net, &self.stop_net) {
                (_, Some(net)) => {
                    Box::new(StopNetPolicy::new(net.clone(), self.prune_p).with_depth(self.depth))
                }
                (Some(net), None) => Box::new(
                    ValueNetPolicy::new(net.clone(), self.depth, self.prune_p)
                        .with_success_steps(self.success_steps, self.success_threshold)
                        .with_skip_mass(self.skip_mass)
                        .with_mirror(self.mirror),
                ),
                (None, None) => Box::new(NoModel),
            },
        }
    }

    /// The name in reports: the kind, and for a value net its file and depth.
    pub fn label(&self) -> String {
        if let (PolicyKind::ValueNet, Some(net)) = (&self.kind, &self.stop_net) {
            let file = net.path().file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            return match self.depth {
                1 => format!("value-net[{file}, stop rule]"),
                d => format!("value-net[{file}, stop rule, depth {d}]"),
            };
        }
        match (&self.kind, &self.net) {
            (PolicyKind::ValueNet, Some(net)) => {
                let file =
                    net.path().file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
                let mut label = format!("value-net[{file}, depth {}", self.depth);
                if self.success_steps > 0 {
                    label += &format!(", success steps {}", self.success_steps);
                }
                if self.skip_mass > 0.0 {
                    label += &format!(", skip mass {}", self.skip_mass);
                }
                if self.mirror {
                    label += ", mirror";
                }
                label + "]"
            }
            (PolicyKind::NStep, _) => format!("n-step[depth {}]", self.depth),
            (PolicyKind::Infotaxis, _) => {
                let mut parts = Vec::new();
                match self.objective {
                    Objective::Source => parts.push("source entropy".to_string()),
                    Objective::Position => parts.push("position entropy".to_string()),
                    Objective::Joint => {}
                }
                if self.success_steps > 0 {
                    parts.push(format!("success steps {}", self.success_steps));
                }
                if parts.is_empty() { "infotaxis".into() } else { format!("infotaxis[{}]", parts.join(", ")) }
            }
            (kind, _) => kind.name().to_string(),
        }
    }
}

/// Stands in for a value-net policy built without a model: every decision
/// fails with [`PolicyError::NoModel`].
struct NoModel;

impl Policy for NoModel {
    fn name(&self) -> &'static str {
        "value-net"
    }

    fn decide(&mut self, _ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        Err(PolicyError::NoModel)
    }
}

/// The action of least value among `values` (in the spec's order; ties
/// within [`TIE_REL`] to the first, a NaN never over a number).
pub fn least(values: impl IntoIterator<Item = (Action, f64)>) -> Option<Action> {
    least_within(values, TIE_REL)
}

/// [`least`] with ties within `tie_rel` (relative) to the first.
pub fn least_within(values: impl IntoIterator<Item = (Action, f64)>, tie_rel: f64) -> Option<Action> {
    let mut best: Option<(Action, f64)> = None;
    for (a, v) in values {
        let better = match best {
            None => true,
            Some((_, b)) => (b.is_nan() && !v.is_nan()) || v < b - tie_rel * b.abs(),
        };
        if better {
            best = Some((a, v));
        }
    }
    best.map(|(a, _)| a)
}

/// The allowed action of least value (ties to the lowest index), given a
/// value per allowed move.
pub fn argmin_allowed(
    cell: Cell,
    n: usize,
    mut value: impl FnMut(Action, Cell) -> Result<f64, PolicyError>,
) -> Result<Action, PolicyError> {
    let mut values = Vec::with_capacity(5);
    for (a, next) in allowed_moves(cell, n) {
        values.push((a, value(a, next)?));
    }
    least(values).ok_or(PolicyError::NoAction(cell.i, cell.j))
}
