//! The DRL value policy (paper Eq. 13) and its expectimax extension: plan
//! `depth` steps ahead over every allowed move and hit value, with the
//! value net at the leaves. Depth 1 is the paper's policy.

use super::{DecisionContext, Policy, PolicyError, least};
use crate::belief::Belief;
use crate::grid::{Action, Cell, allowed_moves};
use crate::model::HitKernel;
use crate::valuenet::{Session, ValueNet};
use std::sync::Arc;

/// One hit outcome of a move: its probability, the posterior's entropy and
/// what follows it.
struct Branch {
    p: f64,
    entropy: f64,
    next: Next,
}

enum Next {
    /// Horizon reached: the objective's terminal value (0 for the paper's).
    End(f64),
    /// Leaf evaluated by the net: index into the batch.
    Leaf(usize),
    /// Leaf too unlikely to evaluate: it takes the value of the nearest
    /// evaluated hit count of the same move.
    Skipped,
    /// Another level of moves.
    Node(Vec<(Action, Vec<Branch>)>),
}

/// `argmin_a sum_h P(h|s,a) [H(s'_h) + V(s'_h)]`, where `V` is the value net
/// (depth 1) or the expectimax over `depth - 1` further steps with the net at
/// the leaves.
pub struct ValueNetPolicy {
    net: Arc<ValueNet>,
    session: Option<Session>,
    depth: usize,
    prune_p: f64,
    success_steps: usize,
    success_threshold: f64,
    skip_mass: f64,
    mirror: bool,
    inputs: Vec<f32>,
    steps: Vec<f32>,
    values: Vec<f32>,
}

impl ValueNetPolicy {
    /// `depth >= 1` levels of lookahead; outcomes whose probability (the
    /// product along the branch) is at or below `prune_p` are skipped (an
    /// error of at most `prune_p` times the largest value, per outcome).
    pub fn new(net: Arc<ValueNet>, depth: usize, prune_p: f64) -> Self {
        ValueNetPolicy {
            net,
            session: None,
            depth: depth.max(1),
            prune_p: prune_p.max(0.0),
            success_steps: 0,
            success_threshold: 0.5,
            skip_mass: 0.0,
            mirror: false,
            inputs: Vec::new(),
            steps: Vec::new(),
            values: Vec::new(),
        }
    }

    /// Over the last `steps` actions, maximise the probability of success
    /// itself (the posterior reaching `threshold` on the true hypothesis,
    /// by exact expectimax over those steps) instead of the entropy.
    pub fn with_success_steps(mut self, steps: usize, threshold: f64) -> Self {
        self.success_steps = steps;
        self.success_threshold = threshold;
        self
    }

    /// Skip the net on each move's least likely outcomes whose probabilities
    /// add up to at most `mass` (clamped to `[0, 0.5]`): their entropy is
    /// still exact, their value is that of the nearest evaluated hit count
    /// of the same move. Each move's value then errs by at most
    /// `mass` times the spread of its successors' values (below
    /// `steps_left * ln K + L` nats, `L` the objective's terminal success
    /// cost); 0 (the default) evaluates every outcome.
    pub fn with_skip_mass(mut self, mass: f64) -> Self {
        self.skip_mass = if mass.is_finite() { mass.clamp(0.0, 0.5) } else { 0.0 };
        self
    }

    /// Value each leaf as the mean of the net's values of the belief and of
    /// its crosswind mirror image (`j -> N-1-j`, under which the model is
    /// symmetric; the net, trained on both images, is not exactly). Twice
    /// the net evaluations per decision.
    pub fn with_mirror(mut self, mirror: bool) -> Self {
        self.mirror = mirror;
        self
    }

    /// Which outcomes of one move the net skips (see [`Self::with_skip_mass`]).
    fn skipped(&self, ph: &[f64], out: &mut Vec<bool>) {
        out.clear();
        out.resize(ph.len(), false);
        if self.skip_mass <= 0.0 {
            return;
        }
        let mut order: Vec<usize> = (0..ph.len()).collect();
        order.sort_by(|&a, &b| ph[a].total_cmp(&ph[b]));
        let mut total = 0.0;
        for h in order {
            total += ph[h];
            if total > self.skip_mass {
                break;
            }
            out[h] = true;
        }
    }

    /// Expected probability of success after `steps_left` more actions from
    /// `belief` at `cell`, playing the best actions (the posterior's mass on
    /// its MAP hypothesis once it reaches the threshold, 0 below).
    fn success_value(
        &self,
        kernel: &HitKernel,
        belief: &Belief,
        cell: Cell,
        steps_left: usize,
    ) -> Result<f64, PolicyError> {
        if steps_left == 0 {
            return Ok(belief.expected_success(self.success_threshold));
        }
        let mut ph = vec![0.0; kernel.n_hits()];
        let mut best = f64::NEG_INFINITY;
        for (_, next) in allowed_moves(cell, kernel.grid_size()) {
            best = best.max(self.move_success(kernel, belief, next, steps_left, &mut ph)?);
        }
        Ok(best)
    }

    fn move_success(
        &self,
        kernel: &HitKernel,
        belief: &Belief,
        next: Cell,
        steps_left: usize,
        ph: &mut [f64],
    ) -> Result<f64, PolicyError> {
        belief.predictive(kernel, next, ph);
        let mut total = 0.0;
        for (h, &p) in ph.iter().enumerate() {
            if p <= 1e-12 {
                continue;
            }
            let (post, _) = belief.updated(kernel, next, h)?;
            total += p * self.success_value(kernel, &post, next, steps_left - 1)?;
        }
        Ok(total)
    }

    /// How many beliefs the last decision evaluated with the net (mirror
    /// images included).
    pub fn evaluated(&self) -> usize {
        self.steps.len()
    }

    /// The value net this policy plans with.
    pub fn net(&self) -> &Arc<ValueNet> {
        &self.net
    }

    /// The moves from `cell` and their outcomes, `depth` levels deep, for a
    /// belief with `steps_left` actions left (this one included).
    fn expand(
        &mut self,
        kernel: &HitKernel,
        belief: &Belief,
        cell: Cell,
        steps_left: usize,
        depth: usize,
        mass: f64,
    ) -> Result<Vec<(Action, Vec<Branch>)>, PolicyError> {
        let mut ph = vec![0.0; kernel.n_hits()];
        let mut skip = Vec::new();
        let mut out = Vec::with_capacity(5);
        for (a, next_cell) in allowed_moves(cell, kernel.grid_size()) {
            belief.predictive(kernel, next_cell, &mut ph);
            self.skipped(&ph, &mut skip);
            let mut branches = Vec::with_capacity(ph.len());
            for (h, &p) in ph.iter().enumerate() {
                if mass * p <= self.prune_p || p == 0.0 {
                    continue;
                }
                let (post, _) = belief.updated(kernel, next_cell, h)?;
                let left = steps_left - 1;
                let next = if left == 0 {
                    Next::End(self.net.meta().objective.terminal_value(&post))
                } else if depth > 1 {
                    Next::Node(self.expand(kernel, &post, next_cell, left, depth - 1, mass * p)?)
                } else if skip[h] {
                    Next::Skipped
                } else {
                    let k = self.steps.len();
                    post.centred_into(next_cell, &mut self.inputs, |p| p as f32);
                    self.steps.push(left as f32);
                    Next::Leaf(k)
                };
                branches.push(Branch { p, entropy: post.entropy(), next });
            }
            out.push((a, branches));
        }
        Ok(out)
    }

    /// Expected value of each move, given the leaf values.
    fn backup(&self, moves: &[(Action, Vec<Branch>)]) -> Vec<(Action, f64)> {
        moves
            .iter()
            .map(|(a, branches)| {
                // A skipped outcome takes the value of the nearest evaluated
                // hit count of the same move (outcomes are in hit order).
                let leaf = |k: usize| match branches[k].next {
                    Next::Leaf(i) => Some(f64::from(self.values[i])),
                    _ => None,
                };
                let nearest = |k: usize| {
                    let above = |d: usize| if k + d < branches.len() { leaf(k + d) } else { None };
                    (1..branches.len())
                        .find_map(|d| k.checked_sub(d).and_then(leaf).or_else(|| above(d)))
                        .unwrap_or(0.0)
                };
                let q = branches
                    .iter()
                    .enumerate()
                    .map(|(k, b)| {
                        let v = match &b.next {
                            Next::End(v) => *v,
                            Next::Leaf(k) => f64::from(self.values[*k]),
                            Next::Skipped => nearest(k),
                            Next::Node(m) => {
                                self.backup(m).iter().map(|(_, q)| *q).fold(f64::INFINITY, f64::min)
                            }
                        };
                        b.p * (b.entropy + v)
                    })
                    .sum();
                (*a, q)
            })
            .collect()
    }

    /// Every allowed action's value (expected cumulative entropy over the
    /// rest of the episode, as the net estimates it), in the spec's order.
    pub fn action_values(&mut self, ctx: &DecisionContext<'_>) -> Result<Vec<(Action, f64)>, PolicyError> {
        self.inputs.clear();
        self.steps.clear();
        let depth = self.depth.min(ctx.steps_left.max(1));
        let tree = self.expand(ctx.kernel, ctx.belief, ctx.cell, ctx.steps_left.max(1), depth, 1.0)?;
        let leaves = self.steps.len();
        if leaves > 0 {
            if self.mirror {
                append_mirrored(&mut self.inputs, &mut self.steps, 2 * ctx.kernel.grid_size() - 1);
            }
            let session = match &mut self.session {
                Some(s) => s,
                None => self.session.insert(self.net.session()),
            };
            session.values(&self.net, &self.inputs, &self.steps, &mut self.values)?;
            if self.mirror {
                let (own, image) = self.values.split_at_mut(leaves);
                for (v, w) in own.iter_mut().zip(image.iter()) {
                    *v = 0.5 * (*v + *w);
                }
                self.values.truncate(leaves);
            }
        }
        Ok(self.backup(&tree))
    }
}

/// Appends the crosswind mirror image of every agent-centred belief in
/// `inputs` (`[Nflux][side][side]` each, side `2N-1`): the agent sits on
/// the centre column, so mirroring the world in `j` reverses each row.
fn append_mirrored(inputs: &mut Vec<f32>, steps: &mut Vec<f32>, side: usize) {
    let len = inputs.len();
    inputs.reserve(len);
    for r in 0..len / side {
        inputs.extend_from_within(r * side..(r + 1) * side);
        let end = inputs.len();
        inputs[end - side..].reverse();
    }
    steps.extend_from_within(..);
}

impl Policy for ValueNetPolicy {
    fn name(&self) -> &'static str {
        "value-net"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let values = if ctx.steps_left <= self.success_steps {
            // Maximising success = minimising its negation.
            let mut ph = vec![0.0; ctx.kernel.n_hits()];
            let mut v = Vec::with_capacity(5);
            for (a, next) in allowed_moves(ctx.cell, ctx.kernel.grid_size()) {
                v.push((a, -self.move_success(ctx.kernel, ctx.belief, next, ctx.steps_left, &mut ph)?));
            }
            v
        } else {
            self.action_values(ctx)?
        };
        least(values).ok_or(PolicyError::NoAction(ctx.cell.i, ctx.cell.j))
    }
}
