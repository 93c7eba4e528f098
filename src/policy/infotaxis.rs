//! Infotaxis: the allowed action of least expected posterior entropy.
//!
//! With a field belief the entropy can be the whole belief's (the paper's
//! objective, atmosphere included), the (cell, flux) marginal's
//! ([`Objective::Source`]) or the position marginal's
//! ([`Objective::Position`]).

use super::{DecisionContext, Policy, PolicyError, argmin_allowed, least};
use crate::belief::Belief;
use crate::config::Objective;
use crate::grid::{Action, Cell};
use crate::model::HitKernel;

/// One-step infotaxis (Vergassola et al. 2007, paper Eq. 8).
#[derive(Debug, Clone, Copy, Default)]
pub struct Infotaxis {
    /// Which entropy it minimises.
    pub objective: Objective,
    /// Over this many last actions, maximise the probability of success at
    /// the next update instead (0 = the paper's infotaxis throughout).
    pub success_steps: usize,
    /// The success threshold those steps aim at.
    pub success_threshold: f64,
}

/// Expected posterior entropy (nats) of each action in spec order; `None`
/// for a move off the grid.
pub fn expected_entropies(kernel: &HitKernel, belief: &Belief, cell: Cell) -> [Option<f64>; 5] {
    let n = kernel.grid_size();
    let steps = Action::ALL.map(|a| cell.step(a, n));
    let cells: Vec<Cell> = steps.iter().flatten().copied().collect();
    let mut values = belief.expected_entropies_at(kernel, &cells).into_iter();
    steps.map(|s| s.and_then(|_| values.next()))
}

impl Policy for Infotaxis {
    fn name(&self) -> &'static str {
        "infotaxis"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let (kernel, belief) = (ctx.kernel, ctx.belief);
        if ctx.steps_left <= self.success_steps {
            return argmin_allowed(ctx.cell, kernel.grid_size(), |_, next| {
                Ok(-belief.expected_source_success(kernel, next, self.success_threshold))
            });
        }
        let n = kernel.grid_size();
        match self.objective {
            Objective::Joint => {
                // The five moves' laws in one pass over the belief.
                let values = expected_entropies(kernel, belief, ctx.cell);
                let moves = Action::ALL.iter().zip(values).filter_map(|(a, v)| v.map(|v| (*a, v)));
                least(moves).ok_or(PolicyError::NoAction(ctx.cell.i, ctx.cell.j))
            }
            Objective::Source => {
                argmin_allowed(ctx.cell, n, |_, next| Ok(belief.expected_source_entropy(kernel, next)))
            }
            Objective::Position => {
                argmin_allowed(ctx.cell, n, |_, next| Ok(belief.expected_position_entropy(kernel, next)))
            }
        }
    }
}
