//! A stop-rule net's input: the belief state as maps, and how the maps lay
//! the grid out.
//!
//! The trainer writes every sample centred ([`Layout::Centred`]: `2N-1` a
//! side, the cell the move was chosen from at the centre), which a
//! convolutional net needs. A `summary` net reads only sums and means of
//! its maps (the cell entropy, the number of cells, the budget and the
//! joint entropy), so the grid as it is ([`Layout::Grid`], `N` a side)
//! gives it the same value from a quarter of the floats: at 41 x 41, 6 x
//! 1,681 floats a leaf instead of 6 x 6,561. [`crate::valuenet::StopNet`]
//! takes the grid layout only for a `summary` net whose check points give
//! the same value both ways.

use super::stopnet::{STOP_CHANNELS, StopObjective};
use crate::belief::Belief;
use crate::grid::Cell;
use crate::locate::PositionMass;
use crate::model::HitKernel;

/// The two layouts of a stop-rule net's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `2N-1` a side, centred on the cell the move was chosen from: what
    /// the trainer writes and every net reads.
    Centred,
    /// `N` a side, cell `(i, j)` at `(i, j)`: for a `summary` net.
    Grid,
}

impl Layout {
    /// Cells per side of the maps on an `n x n` grid.
    pub fn side(self, n: usize) -> usize {
        match self {
            Layout::Centred => 2 * n - 1,
            Layout::Grid => n,
        }
    }

    /// Appends the input of one belief state to `out` in this layout.
    pub fn write(self, x: &NetState<'_>, obj: &StopObjective, out: &mut Vec<f32>) {
        match self {
            Layout::Centred => features_into(x, obj, out),
            Layout::Grid => grid_features_into(x, obj, out),
        }
    }
}

/// One belief state as the net sees it.
#[derive(Debug, Clone, Copy)]
pub struct NetState<'a> {
    /// Posterior mass of each cell (`N*N`, summing to 1).
    pub cell_mass: &'a [f64],
    /// Cells per side.
    pub n: usize,
    /// The window's centre: the cell the move was chosen from.
    pub centre: Cell,
    /// The drone's cell after the move.
    pub drone: Cell,
    /// The stop statistic.
    pub position_p: f64,
    /// Moves left in the budget.
    pub steps_left: usize,
    /// The belief's joint entropy, nats.
    pub entropy: f64,
}

/// Writes the input of one belief state into `out` (appended, `[6][S][S]`).
pub fn features_into(x: &NetState<'_>, obj: &StopObjective, out: &mut Vec<f32>) {
    let (n, c) = (x.n, x.centre);
    let s = 2 * n - 1;
    let base = out.len();
    out.resize(base + STOP_CHANNELS * s * s, 0.0);
    let (mass, rest) = out[base..].split_at_mut(s * s);
    let (inside, rest) = rest.split_at_mut(s * s);
    let (stat, rest) = rest.split_at_mut(s * s);
    let (budget, rest) = rest.split_at_mut(s * s);
    let (drone, entropy) = rest.split_at_mut(s * s);
    stat.fill(x.position_p as f32);
    budget.fill((x.steps_left as f64 / obj.steps_scale) as f32);
    entropy.fill((x.entropy / obj.entropy_scale) as f32);
    let at = |i: usize, j: usize| (i + n - 1 - c.i) * s + (j + n - 1 - c.j);
    for i in 0..n {
        for j in 0..n {
            mass[at(i, j)] = (x.cell_mass[i * n + j] * obj.mass_scale) as f32;
            inside[at(i, j)] = 1.0;
        }
    }
    drone[at(x.drone.i, x.drone.j)] = 1.0;
}

/// The input of `belief`, the drone at `drone` after a move from `centre`,
/// with `steps_left` moves of budget left, appended to `out`; returns the
/// stop statistic.
pub fn belief_features(
    kernel: &HitKernel,
    belief: &Belief,
    cells: (Cell, Cell),
    steps_left: usize,
    obj: &StopObjective,
    out: &mut Vec<f32>,
) -> f64 {
    belief_features_in(Layout::Centred, kernel, belief, cells, steps_left, obj, out)
}

/// [`belief_features`] in `layout`.
pub(super) fn belief_features_in(
    layout: Layout,
    kernel: &HitKernel,
    belief: &Belief,
    (centre, drone): (Cell, Cell),
    steps_left: usize,
    obj: &StopObjective,
    out: &mut Vec<f32>,
) -> f64 {
    let at = PositionMass::of(belief, kernel).locate(obj.radius_m / kernel.cell_m());
    let cells = belief.marginal_cell();
    let x = NetState {
        cell_mass: &cells,
        n: belief.grid_size(),
        centre,
        drone,
        position_p: at.within_p,
        steps_left,
        entropy: belief.entropy(),
    };
    layout.write(&x, obj, out);
    at.within_p
}

/// Writes the input of one belief state in the grid layout into `out`
/// (appended, `[6][N][N]`): the channels of
/// [`crate::valuenet::stopnet::features_into`], with every cell inside.
pub fn grid_features_into(x: &NetState<'_>, obj: &StopObjective, out: &mut Vec<f32>) {
    let n2 = x.n * x.n;
    out.reserve(STOP_CHANNELS * n2);
    out.extend(x.cell_mass.iter().map(|&q| (q * obj.mass_scale) as f32));
    out.extend(std::iter::repeat_n(1.0, n2));
    out.extend(std::iter::repeat_n(x.position_p as f32, n2));
    out.extend(std::iter::repeat_n((x.steps_left as f64 / obj.steps_scale) as f32, n2));
    let drone = x.drone.i * x.n + x.drone.j;
    out.extend((0..n2).map(|k| if k == drone { 1.0 } else { 0.0 }));
    out.extend(std::iter::repeat_n((x.entropy / obj.entropy_scale) as f32, n2));
}

#[cfg(test)]
mod tests {
    use super::*;

    const MASS: [f64; 9] = [0.1, 0.2, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0, 0.3];

    /// A 3 x 3 belief state after a move from (0, 2) to (1, 2).
    fn state() -> NetState<'static> {
        NetState {
            cell_mass: &MASS,
            n: 3,
            centre: Cell::new(0, 2),
            drone: Cell::new(1, 2),
            position_p: 0.25,
            steps_left: 75,
            entropy: 2.5,
        }
    }

    #[test]
    fn the_input_is_centred_on_the_cell_the_move_left() {
        let mut out = Vec::new();
        features_into(&state(), &StopObjective::default(), &mut out);
        let s = 5;
        assert_eq!(out.len(), STOP_CHANNELS * s * s);
        let at = |c: usize, a: usize, b: usize| out[c * s * s + a * s + b];
        // The centre cell sits at the window's centre (2, 2).
        assert_eq!(at(0, 2, 2), 0.0);
        assert!((at(0, 2, 0) - 10.0).abs() < 1e-6, "cell (0, 0) two columns left of the centre");
        assert!((at(0, 4, 2) - 30.0).abs() < 1e-6, "cell (2, 2) two rows below the centre");
        assert_eq!(at(1, 2, 2), 1.0);
        assert_eq!(at(1, 0, 0), 0.0, "above the grid's first row");
        assert_eq!(at(1, 2, 3), 0.0, "right of the grid's last column");
        assert!((at(2, 0, 4) - 0.25).abs() < 1e-7);
        assert!((at(3, 4, 0) - 0.5).abs() < 1e-7);
        // The drone, one row below the centre after its move.
        assert_eq!(at(4, 3, 2), 1.0);
        assert_eq!(out[4 * s * s..5 * s * s].iter().sum::<f32>(), 1.0);
        assert!((at(5, 1, 3) - 0.25).abs() < 1e-7, "the entropy over its scale, everywhere");
    }

    /// Each channel holds what the centred layout holds on the grid's
    /// cells, and the centred layout's other cells hold nothing a sum or
    /// mean of the grid's channels misses (zeros, or the same constant).
    #[test]
    fn the_grid_layout_holds_the_centred_layouts_cells() {
        let (x, n) = (state(), 3);
        let obj = StopObjective::default();
        let (mut grid, mut centred) = (Vec::new(), Vec::new());
        grid_features_into(&x, &obj, &mut grid);
        features_into(&x, &obj, &mut centred);
        let (s, n2) = (Layout::Centred.side(n), n * n);
        assert_eq!(grid.len(), STOP_CHANNELS * n2);
        assert_eq!(Layout::Grid.side(n), n);
        for c in 0..STOP_CHANNELS {
            let g = &grid[c * n2..(c + 1) * n2];
            let w = &centred[c * s * s..(c + 1) * s * s];
            let sum = |v: &[f32]| v.iter().sum::<f32>();
            match c {
                // Mass, inside and drone: the same cells, zeros elsewhere.
                0 | 1 | 4 => assert!((sum(g) - sum(w)).abs() < 1e-5, "channel {c}"),
                // Statistic, budget, entropy: one constant everywhere.
                _ => assert!(g.iter().chain(w).all(|&v| v == w[0]), "channel {c}"),
            }
        }
        assert_eq!(grid[4 * n2 + 5], 1.0, "the drone at (1, 2)");
        assert!((grid[4] - 40.0).abs() < 1e-5, "cell (1, 1)'s mass");
    }
}
