//! Infotaxis: the allowed action of least expected posterior entropy.

use super::{DecisionContext, Policy, PolicyError, argmin_allowed};
use crate::belief::Belief;
use crate::grid::{Action, Cell};
use crate::model::HitKernel;

/// One-step infotaxis (Vergassola et al. 2007, paper Eq. 8).
#[derive(Debug, Clone, Copy, Default)]
pub struct Infotaxis;

/// Expected posterior entropy (nats) of each action in spec order; `None`
/// for a move off the grid.
pub fn expected_entropies(kernel: &HitKernel, belief: &Belief, cell: Cell) -> [Option<f64>; 5] {
    let n = kernel.grid_size();
    Action::ALL.map(|a| cell.step(a, n).map(|c| belief.expected_entropy(kernel, c)))
}

impl Policy for Infotaxis {
    fn name(&self) -> &'static str {
        "infotaxis"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        argmin_allowed(ctx.cell, ctx.kernel.grid_size(), |_, next| {
            Ok(ctx.belief.expected_entropy(ctx.kernel, next))
        })
    }
}
