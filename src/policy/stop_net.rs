//! The stop-rule value net's planner: the move of least expected cost,
//! one move ahead, with the net at the leaves:
//! `argmin_a sum_h P(h | b, a) [move_cost + V(b'_{a,h})]`, where `V` is the
//! net's estimate of what the rest of the survey costs under the stop rule
//! ([`crate::valuenet::stopnet`]). At `depth` `d > 1` the leaves are the
//! best move's expected cost at depth `d - 1` from each updated belief
//! (an expectimax, the net at depth 1; the survey is not stopped inside
//! the lookahead: the net's values count that).

use super::{DecisionContext, Policy, PolicyError, least_within};
use crate::grid::{Action, allowed_moves};
use crate::locate::PositionMass;
use crate::valuenet::StopNet;
use crate::valuenet::stopnet::NetState;
use std::sync::Arc;

/// Relative difference under which two moves' expected costs count as a
/// tie (to the first in the spec's order). The net's values are `f32`,
/// good to about 1e-6 relative after its layers, so a mirror-image pair of
/// moves differs by rounding alone; a tighter tolerance let that rounding
/// (the order of tract's sums, which the input's layout and the machine's
/// vector width change) pick the move.
pub const NET_TIE_REL: f64 = 1e-5;

/// Plans one move ahead with a stop-rule value net.
pub struct StopNetPolicy {
    net: Arc<StopNet>,
    prune_p: f64,
    depth: usize,
    maps: Vec<f32>,
    values: Vec<f32>,
    /// Per leaf: the move's index in the allowed list and the outcome's
    /// probability.
    leaves: Vec<(usize, f64)>,
    /// The outcomes' masses and one leaf's normalised planes, reused.
    scratch: Vec<f64>,
    planes: Vec<Vec<f64>>,
}

impl StopNetPolicy {
    /// Outcomes of probability at or below `prune_p` are left out of each
    /// move's expectation (which is renormalised over the rest).
    pub fn new(net: Arc<StopNet>, prune_p: f64) -> Self {
        StopNetPolicy {
            net,
            prune_p: prune_p.max(0.0),
            depth: 1,
            maps: Vec::new(),
            values: Vec::new(),
            leaves: Vec::new(),
            scratch: Vec::new(),
            planes: Vec::new(),
        }
    }

    /// Plans `depth` moves ahead (at least 1, the default): each level
    /// costs every move's outcomes one belief update and the level below.
    pub fn with_depth(mut self, depth: usize) -> Self {
        self.depth = depth.max(1);
        self
    }

    /// The net this policy plans with.
    pub fn net(&self) -> &Arc<StopNet> {
        &self.net
    }

    /// Every allowed move's expected cost (moves), in the spec's order, at
    /// this policy's depth.
    pub fn action_values(&mut self, ctx: &DecisionContext<'_>) -> Result<Vec<(Action, f64)>, PolicyError> {
        self.values_at(ctx, self.depth)
    }

    /// [`Self::action_values`] `depth` moves ahead: the expectimax over
    /// each move's outcomes, the net one move ahead at depth 1.
    fn values_at(
        &mut self,
        ctx: &DecisionContext<'_>,
        depth: usize,
    ) -> Result<Vec<(Action, f64)>, PolicyError> {
        if depth <= 1 || ctx.steps_left <= 1 {
            return self.one_ahead(ctx);
        }
        let (kernel, belief) = (ctx.kernel, ctx.belief);
        let move_cost = self.net.objective().move_cost;
        let (moves, laws) = move_laws(ctx);
        let mut values = Vec::with_capacity(5);
        for (&(a, next), ph) in moves.iter().zip(laws.chunks_exact(kernel.n_hits())) {
            let (mut sum, mut mass) = (0.0, 0.0);
            for (h, &p) in ph.iter().enumerate() {
                if p <= self.prune_p {
                    continue;
                }
                let (after, _) = belief.updated(kernel, next, h)?;
                let below =
                    DecisionContext { belief: &after, cell: next, steps_left: ctx.steps_left - 1, ..*ctx };
                let best = self
                    .values_at(&below, depth - 1)?
                    .into_iter()
                    .map(|(_, v)| v)
                    .fold(f64::INFINITY, f64::min);
                sum += p * (move_cost + best);
                mass += p;
            }
            values.push((a, if mass > 0.0 { sum / mass } else { f64::INFINITY }));
        }
        Ok(values)
    }

    /// Every allowed move's expected cost one move ahead, the net at the
    /// leaves.
    fn one_ahead(&mut self, ctx: &DecisionContext<'_>) -> Result<Vec<(Action, f64)>, PolicyError> {
        let (kernel, belief) = (ctx.kernel, ctx.belief);
        let n = kernel.grid_size();
        let obj = *self.net.objective();
        let radius_cells = obj.radius_m / kernel.cell_m();
        let left = ctx.steps_left.saturating_sub(1);
        self.maps.clear();
        self.leaves.clear();
        // Every move's law, then every move's kept outcomes, each in one
        // pass over the belief; the outcomes pruned from the expectation
        // are not worked out.
        let nh = kernel.n_hits();
        let (moves, ph) = move_laws(ctx);
        let cells: Vec<_> = moves.iter().map(|&(_, c)| c).collect();
        let kept: Vec<Vec<usize>> =
            ph.chunks_exact(nh).map(|p| (0..nh).filter(|&h| p[h] > self.prune_p).collect()).collect();
        let outcomes: Vec<_> = cells.iter().zip(&kept).map(|(&c, h)| (c, &h[..])).collect();
        let mut cell_mass = vec![0.0; n * n];
        let centre = ctx.cell;
        let with_stat = self.net.reads_stop_statistic();
        let (maps, leaves, planes, net) = (&mut self.maps, &mut self.leaves, &mut self.planes, &self.net);
        belief.moves_outcomes(kernel, &outcomes, &mut self.scratch, |k, h, offsets, mass, entropy| {
            let z: f64 = mass.iter().sum();
            if z.is_nan() || z <= 0.0 {
                return;
            }
            cell_mass.fill(0.0);
            let position_p = if with_stat {
                planes.resize_with(offsets.len(), Vec::new);
                for (plane, chunk) in planes.iter_mut().zip(mass.chunks_exact(n * n)) {
                    plane.clear();
                    plane.extend(chunk.iter().map(|q| q / z));
                    for (c, q) in cell_mass.iter_mut().zip(plane.iter()) {
                        *c += q;
                    }
                }
                let pm = PositionMass::from_parts(n, offsets.to_vec(), std::mem::take(planes));
                let at = pm.locate(radius_cells);
                *planes = pm.into_mass();
                at.within_p
            } else {
                for chunk in mass.chunks_exact(n * n) {
                    for (c, q) in cell_mass.iter_mut().zip(chunk) {
                        *c += q / z;
                    }
                }
                0.0
            };
            let x = NetState {
                cell_mass: &cell_mass,
                n,
                centre,
                drone: cells[k],
                position_p,
                steps_left: left,
                entropy: entropy + ctx.entropy_offset_nats,
            };
            net.write_input(&x, maps);
            leaves.push((k, ph[k * nh + h]));
        });
        self.net.values(&self.maps, &mut self.values)?;
        let mut sums = vec![(0.0, 0.0); moves.len()];
        for (&(k, p), &v) in self.leaves.iter().zip(&self.values) {
            sums[k].0 += p * (obj.move_cost + f64::from(v));
            sums[k].1 += p;
        }
        Ok(moves
            .iter()
            .zip(sums)
            .map(|(&(a, _), (q, p))| (a, if p > 0.0 { q / p } else { f64::INFINITY }))
            .collect())
    }
}

/// The allowed moves from `ctx.cell` and their predictive hit laws
/// (`Nhits` a move, in the moves' order), in one pass over the belief.
fn move_laws(ctx: &DecisionContext<'_>) -> (Vec<(Action, crate::grid::Cell)>, Vec<f64>) {
    let moves: Vec<_> = allowed_moves(ctx.cell, ctx.kernel.grid_size()).collect();
    let cells: Vec<_> = moves.iter().map(|&(_, c)| c).collect();
    let mut laws = vec![0.0; moves.len() * ctx.kernel.n_hits()];
    ctx.belief.predictive_many(ctx.kernel, &cells, &mut laws, &mut vec![0.0; moves.len()]);
    (moves, laws)
}

impl Policy for StopNetPolicy {
    fn name(&self) -> &'static str {
        "value-net"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        least_within(self.action_values(ctx)?, NET_TIE_REL)
            .ok_or(PolicyError::NoAction(ctx.cell.i, ctx.cell.j))
    }
}
