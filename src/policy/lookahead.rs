//! N-step infotaxis: exact expectimax of the cumulative posterior entropy
//! over the next `depth` steps (Loisy & Eloy 2022), one-step infotaxis at
//! the leaves.

use super::{DecisionContext, Policy, PolicyError, argmin_allowed};
use crate::belief::Belief;
use crate::grid::{Action, Cell, allowed_moves};
use crate::model::HitKernel;

/// Expectimax over `depth` steps of the expected sum of entropies.
#[derive(Debug, Clone, Copy)]
pub struct NStepInfotaxis {
    depth: usize,
    prune_p: f64,
}

impl NStepInfotaxis {
    /// Lookahead of `depth` steps (at least 1); hit outcomes whose predictive
    /// probability is below `prune_p` are skipped. Skipping outcomes of total
    /// probability `q` changes an action's value by at most `q` times the
    /// largest cumulative entropy (`depth * ln(hypotheses)`).
    pub fn new(depth: usize, prune_p: f64) -> Self {
        NStepInfotaxis { depth: depth.max(1), prune_p: prune_p.max(0.0) }
    }

    /// Expected cumulative entropy of the best `depth`-step plan that first
    /// samples at `cell` (already moved there).
    fn value_at(
        &self,
        kernel: &HitKernel,
        belief: &Belief,
        cell: Cell,
        depth: usize,
    ) -> Result<f64, PolicyError> {
        if depth <= 1 {
            return Ok(belief.expected_entropy(kernel, cell));
        }
        let nh = kernel.n_hits();
        let mut ph = vec![0.0; nh];
        belief.predictive(kernel, cell, &mut ph);
        let mut total = 0.0;
        for (h, &p) in ph.iter().enumerate() {
            if p <= self.prune_p || p == 0.0 {
                continue;
            }
            let (next, _) = belief.updated(kernel, cell, h)?;
            let mut best = f64::INFINITY;
            for (_, c) in allowed_moves(cell, kernel.grid_size()) {
                best = best.min(self.value_at(kernel, &next, c, depth - 1)?);
            }
            total += p * (next.entropy() + best);
        }
        Ok(total)
    }
}

impl Policy for NStepInfotaxis {
    fn name(&self) -> &'static str {
        "n-step"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let depth = self.depth.min(ctx.steps_left.max(1));
        argmin_allowed(ctx.cell, ctx.kernel.grid_size(), |_, next| {
            self.value_at(ctx.kernel, ctx.belief, next, depth)
        })
    }
}
