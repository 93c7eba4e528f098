//! Where the source is, finer than a cell: the belief's mass over source
//! positions, an estimate and the posterior mass within a radius of it.
//!
//! Each (cell, sub-cell) hypothesis spreads its mass evenly over its square
//! (the whole cell for a cell-averaged belief; a sub-cell of side `1/K`
//! with `belief.source_hypotheses = K`), sampled on a lattice of
//! [`POINTS_PER_CELL`] points per cell side; the paper's belief, whose
//! sources sit at cell centres, keeps each mass at its centre. The estimate starts at the
//! densest sub-cell's centre and moves to the mean of the mass within the
//! radius of itself (a flat-kernel mean shift, which climbs towards the
//! point whose disk holds the most mass); the stated probability is the
//! mass of the lattice points within the radius of the estimate. All in
//! cell units, `i` down the wind axis, `j` across it: the stop rule and
//! the evaluator use this directly, the flying mission converts to metres.

use crate::belief::Belief;
use crate::model::HitKernel;

/// Lattice points per cell side.
pub const POINTS_PER_CELL: usize = 8;
/// Steps of the mean shift.
pub const MEAN_SHIFT_STEPS: usize = 8;

/// The belief's mass per (sub-cell offset, cell), flux and atmosphere
/// summed out.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionMass {
    n: usize,
    /// Sub-cell centres, cells from the cell's centre.
    offsets: Vec<[f64; 2]>,
    /// `mass[k][i * n + j]`: the mass of sub-cell `offsets[k]` of `(i, j)`.
    mass: Vec<Vec<f64>>,
    /// Each hypothesis is a point at its (sub-)cell's centre (the paper's
    /// belief: the source at a cell's centre), not spread over its square.
    points_only: bool,
}

/// A lattice point: where (cells) and the mass it stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Position `[i, j]` in cells (cell centres at integers).
    pub ij: [f64; 2],
    /// Its share of the posterior.
    pub mass: f64,
}

/// The estimate and how much of the posterior lies near it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The estimate `[i, j]`, cells (cell centres at integers).
    pub ij: [f64; 2],
    /// The radius asked about, cells.
    pub radius_cells: f64,
    /// The posterior mass within `radius_cells` of `ij`.
    pub within_p: f64,
}

impl PositionMass {
    /// The position mass of `belief`, whose hypotheses are `kernel`'s.
    pub fn of(belief: &Belief, kernel: &HitKernel) -> Self {
        let n = belief.grid_size();
        let n2 = n * n;
        let fluxes = kernel.fluxes().len();
        let atmospheres = kernel.atmospheres();
        let mut offsets: Vec<[f64; 2]> = Vec::new();
        let mut mass: Vec<Vec<f64>> = Vec::new();
        for (plane, chunk) in belief.probs().chunks_exact(n2).enumerate() {
            let off = atmospheres.get(plane / fluxes).map_or([0.0, 0.0], |a| a.source_offset_cells);
            let k = match offsets.iter().position(|o| *o == off) {
                Some(k) => k,
                None => {
                    offsets.push(off);
                    mass.push(vec![0.0; n2]);
                    offsets.len() - 1
                }
            };
            for (m, q) in mass[k].iter_mut().zip(chunk) {
                *m += q;
            }
        }
        PositionMass { n, offsets, mass, points_only: kernel.is_paper() }
    }

    /// From explicit masses: `mass[k][i * n + j]` of the sub-cell at
    /// `offsets[k]` (cells from the centre) of cell `(i, j)`.
    pub fn from_parts(n: usize, offsets: Vec<[f64; 2]>, mass: Vec<Vec<f64>>) -> Self {
        PositionMass { n, offsets, mass, points_only: false }
    }

    /// The masses back, `mass[k]` on offset `k` (to refill and reuse).
    pub fn into_mass(self) -> Vec<Vec<f64>> {
        self.mass
    }

    /// Grid cells per side.
    pub fn grid_size(&self) -> usize {
        self.n
    }

    /// Side of a sub-cell, cells.
    pub fn sub_side(&self) -> f64 {
        1.0 / (self.offsets.len() as f64).sqrt().round().max(1.0)
    }

    /// Lattice points per sub-cell side (1, its centre, for point sources).
    fn per_side(&self) -> usize {
        if self.points_only {
            return 1;
        }
        (POINTS_PER_CELL as f64 * self.sub_side()).ceil().max(1.0) as usize
    }

    /// Area of one lattice point's square, cells².
    pub fn point_area(&self) -> f64 {
        (self.sub_side() / self.per_side() as f64).powi(2)
    }

    /// Calls `f` with every lattice point of the cells `(i, j)` for which
    /// `keep(i, j)` holds.
    fn for_points(&self, keep: impl Fn(usize, usize) -> bool, mut f: impl FnMut(Point)) {
        let (n, side, per_side) = (self.n, self.sub_side(), self.per_side());
        let step = side / per_side as f64;
        let share = 1.0 / (per_side * per_side) as f64;
        for (off, m) in self.offsets.iter().zip(&self.mass) {
            for (c, &q) in m.iter().enumerate() {
                let (ci, cj) = (c / n, c % n);
                if q <= 0.0 || !keep(ci, cj) {
                    continue;
                }
                let (i, j) = (ci as f64 + off[0], cj as f64 + off[1]);
                for a in 0..per_side {
                    for b in 0..per_side {
                        let di = -side / 2.0 + step * (a as f64 + 0.5);
                        let dj = -side / 2.0 + step * (b as f64 + 0.5);
                        f(Point { ij: [i + di, j + dj], mass: q * share });
                    }
                }
            }
        }
    }

    /// Every lattice point with mass.
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::new();
        self.for_points(|_, _| true, |p| out.push(p));
        out
    }

    /// The densest sub-cell's centre (ties: the first offset, then the
    /// lowest cell index).
    fn densest(&self) -> [f64; 2] {
        let mut best = ([0.0, 0.0], f64::NEG_INFINITY);
        for (off, m) in self.offsets.iter().zip(&self.mass) {
            for (c, &q) in m.iter().enumerate() {
                if q > best.1 {
                    best = ([(c / self.n) as f64 + off[0], (c % self.n) as f64 + off[1]], q);
                }
            }
        }
        best.0
    }

    /// The estimate for a radius of `radius_cells` and the mass within it.
    /// Only the cells near the densest sub-cell take part (those within
    /// `2 radius + 2` cells of it): the mean shift never walks further.
    pub fn locate(&self, radius_cells: f64) -> Located {
        let r = radius_cells.max(1e-9);
        let start = self.densest();
        let window = (2.0 * r).ceil() + 2.0;
        let near = |i: usize, j: usize| {
            (i as f64 - start[0]).abs() <= window && (j as f64 - start[1]).abs() <= window
        };
        let mut local = Vec::new();
        self.for_points(near, |p| local.push(p));
        let within = |at: [f64; 2]| {
            let (mut w, mut si, mut sj) = (0.0, 0.0, 0.0);
            for p in local.iter().filter(|p| dist(p.ij, at) <= r) {
                w += p.mass;
                si += p.mass * p.ij[0];
                sj += p.mass * p.ij[1];
            }
            (w, si, sj)
        };
        let mut est = start;
        for _ in 0..MEAN_SHIFT_STEPS {
            let (w, si, sj) = within(est);
            if w <= 0.0 {
                break;
            }
            let next = [si / w, sj / w];
            let moved = dist(next, est);
            est = next;
            if moved < 1e-6 {
                break;
            }
        }
        let total = self.total();
        let (w, _, _) = within(est);
        Located { ij: est, radius_cells: r, within_p: if total > 0.0 { (w / total).min(1.0) } else { 0.0 } }
    }

    /// Total mass (1 for a normalised belief).
    pub fn total(&self) -> f64 {
        self.mass.iter().map(|m| m.iter().sum::<f64>()).sum()
    }

    /// The smallest distances from `at` (cells) that hold each share of
    /// `levels` of the mass, cells.
    pub fn radii(&self, at: [f64; 2], levels: &[f64]) -> Vec<f64> {
        let mut by_distance: Vec<(f64, f64)> = Vec::new();
        self.for_points(|_, _| true, |p| by_distance.push((dist(p.ij, at), p.mass)));
        by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = by_distance.iter().map(|d| d.1).sum();
        let far = by_distance.last().map_or(0.0, |d| d.0);
        levels
            .iter()
            .map(|&q| {
                let mut acc = 0.0;
                for &(d, m) in &by_distance {
                    acc += m;
                    if acc >= q * total {
                        return d;
                    }
                }
                far
            })
            .collect()
    }

    /// Areas (cells²) of the smallest sets of lattice points, densest
    /// first, that hold each share of `levels` of the mass.
    pub fn areas(&self, levels: &[f64]) -> Vec<f64> {
        let mut masses: Vec<f64> = Vec::new();
        self.for_points(|_, _| true, |p| masses.push(p.mass));
        masses.sort_by(|a, b| b.total_cmp(a));
        let total: f64 = masses.iter().sum();
        let area = self.point_area();
        levels
            .iter()
            .map(|&q| {
                let mut acc = 0.0;
                let taken = masses
                    .iter()
                    .take_while(|&&m| {
                        let before = acc;
                        acc += m;
                        before < q * total
                    })
                    .count();
                taken as f64 * area
            })
            .collect()
    }
}

/// Euclidean distance.
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::grid::Cell;

    fn one_cell(n: usize, c: usize) -> PositionMass {
        let mut m = vec![0.0; n * n];
        m[c] = 1.0;
        PositionMass::from_parts(n, vec![[0.0, 0.0]], vec![m])
    }

    #[test]
    fn a_sure_cell_holds_a_disk_share_of_its_mass() {
        let pm = one_cell(11, 3 * 11 + 2);
        let l = pm.locate(0.5);
        assert!(dist(l.ij, [3.0, 2.0]) < 1e-9, "{l:?}");
        // A disk of radius half a side holds pi/4 of the square.
        assert!((l.within_p - std::f64::consts::FRAC_PI_4).abs() < 0.03, "{l:?}");
        assert!(pm.locate(0.75).within_p > 0.99);
        let r = pm.radii(l.ij, &[0.5, 0.9, 0.95]);
        assert!((r[0] - 0.399).abs() < 0.04 && r[0] < r[1] && r[1] <= r[2] && r[2] < 0.71, "{r:?}");
        let a = pm.areas(&[0.5, 0.9]);
        assert!((a[0] - 0.5).abs() < 0.02 && (a[1] - 0.9).abs() < 0.02, "{a:?}");
    }

    #[test]
    fn the_papers_sources_are_points_at_cell_centres() {
        let cfg = ModelConfig::default();
        let k = HitKernel::new(&cfg).unwrap();
        let (b, _) = Belief::replayed(&k, &[[5, 5, 0], [4, 5, 3], [3, 5, 6], [3, 5, 5], [2, 5, 2]]).unwrap();
        let pm = PositionMass::of(&b, &k);
        let l = pm.locate(0.5);
        // Within half a cell of a cell's centre: that cell's mass alone.
        let best = b.marginal_cell().iter().copied().fold(0.0, f64::max);
        assert!(l.within_p >= best - 1e-12, "{l:?} against {best}");
        assert!((l.ij[0] - l.ij[0].round()).abs() < 0.5 && pm.points().len() <= 121);
    }

    #[test]
    fn two_neighbours_put_the_estimate_between_them() {
        let mut m = vec![0.0; 121];
        m[3 * 11 + 2] = 0.5;
        m[3 * 11 + 3] = 0.5;
        let pm = PositionMass::from_parts(11, vec![[0.0, 0.0]], vec![m]);
        let l = pm.locate(1.5);
        assert!(dist(l.ij, [3.0, 2.5]) < 1e-6, "{l:?}");
        // A sub-cell holding everything: a quarter of the area, found.
        let offsets = vec![[-0.25, -0.25], [-0.25, 0.25], [0.25, -0.25], [0.25, 0.25]];
        let mut subs = vec![vec![0.0; 121]; 4];
        subs[3][3 * 11 + 2] = 1.0;
        let pm = PositionMass::from_parts(11, offsets, subs);
        let l = pm.locate(0.5);
        assert!(dist(l.ij, [3.25, 2.25]) < 1e-6 && l.within_p > 0.999, "{l:?}");
        assert!((pm.areas(&[0.5])[0] - 0.125).abs() < 0.01);
    }

    #[test]
    fn the_belief_mass_is_the_beliefs_and_sharpens_with_readings() {
        let cfg = ModelConfig::default();
        let belief = BeliefConfig { source_hypotheses: 2, ..BeliefConfig::default() };
        let k = HitKernel::for_belief(&cfg, &belief, 10.0).unwrap();
        let mut b = Belief::uniform(&k);
        let pm = PositionMass::of(&b, &k);
        assert_eq!(pm.offsets.len(), 4);
        assert!((pm.total() - 1.0).abs() < 1e-12);
        let before = pm.locate(0.5).within_p;
        for (c, h) in [((5, 5), 0), ((4, 5), 3), ((3, 5), 6), ((3, 5), 5), ((2, 5), 2), ((3, 4), 2)] {
            b.update(&k, Cell::new(c.0, c.1), h).unwrap();
        }
        let after = PositionMass::of(&b, &k).locate(0.5);
        assert!(after.within_p > before, "{before} then {after:?}");
        assert!(after.within_p <= 1.0);
    }
}
