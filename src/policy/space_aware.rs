//! Space-aware infotaxis (Loisy & Eloy 2022): minimise the expectation of
//! `J(s') = log2(D(s') + 2^(H(s') - 1) - 1/2)`, with `H` in bits and `D` the
//! expected Manhattan distance from the agent to the source cell.

use super::{DecisionContext, Policy, PolicyError, argmin_allowed};
use crate::grid::Action;
use std::f64::consts::LN_2;

/// Space-aware infotaxis.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpaceAwareInfotaxis;

impl Policy for SpaceAwareInfotaxis {
    fn name(&self) -> &'static str {
        "space-aware"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let nh = ctx.kernel.n_hits();
        let mut ph = vec![0.0; nh];
        argmin_allowed(ctx.cell, ctx.kernel.grid_size(), |_, next| {
            ctx.belief.predictive(ctx.kernel, next, &mut ph);
            let mut value = 0.0;
            for (h, &p) in ph.iter().enumerate() {
                if p > 0.0 {
                    let (post, _) = ctx.belief.updated(ctx.kernel, next, h)?;
                    let bits = post.entropy() / LN_2;
                    let j = (post.mean_distance(next) + (bits - 1.0).exp2() - 0.5).max(1e-300).log2();
                    value += p * j;
                }
            }
            Ok(value)
        })
    }
}
