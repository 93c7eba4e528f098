//! Baselines that ignore the belief: random walk, lawnmower sweep, stay.

use super::{DecisionContext, Policy, PolicyError};
use crate::grid::{Action, Cell, allowed_moves};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// Uniformly random allowed action (staying included), seeded.
#[derive(Debug, Clone)]
pub struct RandomWalk {
    rng: Pcg64,
}

impl RandomWalk {
    /// A random walk driven by `seed`.
    pub fn new(seed: u64) -> Self {
        RandomWalk { rng: Pcg64::seed_from_u64(seed) }
    }
}

impl Policy for RandomWalk {
    fn name(&self) -> &'static str {
        "random"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let moves: Vec<Action> = allowed_moves(ctx.cell, ctx.kernel.grid_size()).map(|(a, _)| a).collect();
        if moves.is_empty() {
            return Err(PolicyError::NoAction(ctx.cell.i, ctx.cell.j));
        }
        Ok(moves[self.rng.random_range(0..moves.len())])
    }
}

/// A boustrophedon sweep: crosswind legs one cell in from the grid's edges,
/// `lane_spacing` cells apart, moving downwind from the start row first
/// (plumes stretch downwind, so downwind lanes see more sources) and
/// reflecting at the grid's edge.
#[derive(Debug, Clone)]
pub struct Lawnmower {
    waypoints: Vec<Cell>,
    next: usize,
}

impl Lawnmower {
    /// The sweep for an `n × n` grid from `start`.
    pub fn new(n: usize, start: Cell, lane_spacing: usize) -> Self {
        let spacing = lane_spacing.max(1) as isize;
        let (lo, hi) = if n >= 3 { (1, n - 2) } else { (0, n - 1) };
        let mut waypoints = Vec::new();
        let mut row = start.i as isize;
        let mut dir: isize = 1;
        let mut at_lo = true; // first leg goes towards low j
        // Enough legs for any episode length: each leg is at least one move.
        for _ in 0..(4 * n + 8) {
            let j = if at_lo { lo } else { hi };
            waypoints.push(Cell::new(row as usize, j));
            at_lo = !at_lo;
            let mut next = row + dir * spacing;
            if next < 0 || next >= n as isize {
                dir = -dir;
                next = row + dir * spacing;
            }
            if (0..n as isize).contains(&next) {
                waypoints.push(Cell::new(next as usize, j));
                row = next;
            }
        }
        Lawnmower { waypoints, next: 0 }
    }
}

impl Policy for Lawnmower {
    fn name(&self) -> &'static str {
        "lawnmower"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        while self.next < self.waypoints.len() && self.waypoints[self.next] == ctx.cell {
            self.next += 1;
        }
        let Some(&target) = self.waypoints.get(self.next) else {
            return Ok(Action::Stay);
        };
        let here = ctx.cell;
        let action = if target.i < here.i {
            Action::IMinus
        } else if target.i > here.i {
            Action::IPlus
        } else if target.j < here.j {
            Action::JMinus
        } else {
            Action::JPlus
        };
        // The waypoints lie on the grid, so the move does too.
        Ok(action)
    }
}

/// Never moves.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stay;

impl Policy for Stay {
    fn name(&self) -> &'static str {
        "stay"
    }

    fn decide(&mut self, _ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        Ok(Action::Stay)
    }
}
