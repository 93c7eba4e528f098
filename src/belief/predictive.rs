//! The predictive hit law `P(h | belief, cell)` and the belief-weighted hit
//! entropy, from one cell or from several in one pass over the belief.
//!
//! A planner weighs the five cells a move can reach. Their kernel windows
//! overlap but for one row or column, so one pass that works out all five
//! plane by plane reads each plane's window from memory once instead of
//! five times: at 41 x 41 the kernel is larger than the cache, and five
//! passes wait on memory.

use super::{Belief, SKIP_MASS};
use crate::grid::Cell;
use crate::model::HitKernel;
use wide::f64x4;

/// Cells worked out together in one pass (a move's five cells).
const CELLS_PER_PASS: usize = 5;

impl Belief {
    /// Predictive hit distribution `P(h | belief, cell)` for every `h`
    /// (written to `out[..Nhits]`), and `sum_k b_k H(h | theta_k, cell)`, the
    /// belief-weighted hit entropy, as the return value.
    pub fn predictive(&self, kernel: &HitKernel, cell: Cell, out: &mut [f64]) -> f64 {
        let mut weighted = [0.0];
        self.predictive_many(kernel, &[cell], out, &mut weighted);
        weighted[0]
    }

    /// [`Self::predictive`] from each of `cells` in turn, in passes of up
    /// to five cells over the belief: `out[c * Nhits..(c + 1) * Nhits]` is
    /// the law from `cells[c]` and `weighted[c]` its weighted hit entropy.
    /// Each cell's values are bit-identical to [`Self::predictive`]'s.
    ///
    /// # Panics
    /// When `out` holds fewer than `cells.len() * Nhits` values or
    /// `weighted` fewer than `cells.len()`.
    pub fn predictive_many(&self, kernel: &HitKernel, cells: &[Cell], out: &mut [f64], weighted: &mut [f64]) {
        debug_assert_eq!(kernel.n_planes(), self.planes);
        let (nh, vecs) = (kernel.n_hits(), kernel.lanes() / 4);
        let mut total = Vec::new();
        for (c, chunk) in cells.chunks(CELLS_PER_PASS).enumerate() {
            let at = c * CELLS_PER_PASS;
            let mut origins = [0; CELLS_PER_PASS];
            for (o, cell) in origins.iter_mut().zip(chunk) {
                *o = kernel.origin(*cell);
            }
            let origins = &origins[..chunk.len()];
            total.clear();
            total.resize(chunk.len() * vecs, f64x4::ZERO);
            for flux in 0..self.planes {
                match kernel.flux_vectors(flux) {
                    1 => self.accumulate_flux::<1>(kernel, origins, flux, &mut total),
                    2 => self.accumulate_flux::<2>(kernel, origins, flux, &mut total),
                    3 => self.accumulate_flux::<3>(kernel, origins, flux, &mut total),
                    4 => self.accumulate_flux::<4>(kernel, origins, flux, &mut total),
                    5 => self.accumulate_flux::<5>(kernel, origins, flux, &mut total),
                    _ => self.accumulate_flux_any(kernel, origins, flux, &mut total),
                }
            }
            // Lane 0 is the weighted hit entropy, lanes 1..=Nhits the law.
            for (k, sums) in total.chunks_exact(vecs).enumerate() {
                let mut lanes = sums.iter().flat_map(|v| v.to_array());
                weighted[at + k] = lanes.next().unwrap_or(0.0);
                for (o, l) in out[(at + k) * nh..(at + k + 1) * nh].iter_mut().zip(lanes) {
                    *o = l;
                }
            }
        }
    }

    /// [`Self::expected_entropy`] from each of `cells`, worked out in one
    /// pass over the belief ([`Self::predictive_many`]); each value is
    /// bit-identical to one cell's.
    pub fn expected_entropies_at(&self, kernel: &HitKernel, cells: &[Cell]) -> Vec<f64> {
        let nh = kernel.n_hits();
        let (mut ph, mut weighted) = (vec![0.0; cells.len() * nh], vec![0.0; cells.len()]);
        self.predictive_many(kernel, cells, &mut ph, &mut weighted);
        ph.chunks_exact(nh)
            .zip(weighted)
            .map(|(p, w)| (self.entropy - super::entropy_of(p) + w).max(0.0))
            .collect()
    }

    /// Adds flux plane `flux`'s share from each window origin in `origins`
    /// to its `total[k * vecs..]`, with the vectors per entry `F` known at
    /// compile time. Four independent accumulator sets break the
    /// loop-carried dependency of the additions (otherwise the loop is
    /// bound by add latency, not throughput). The cells take the plane in
    /// turn: their windows overlap, and one plane's window stays in cache
    /// between them.
    #[inline(always)]
    fn accumulate_flux<const F: usize>(
        &self,
        kernel: &HitKernel,
        origins: &[usize],
        flux: usize,
        total: &mut [f64x4],
    ) {
        let packed = kernel.packed_flux(flux);
        let n = self.n;
        let m = kernel.window_side();
        let vecs = total.len() / origins.len();
        for (&origin, total) in origins.iter().zip(total.chunks_exact_mut(vecs)) {
            let (mut a0, mut a1, mut a2, mut a3) =
                ([f64x4::ZERO; F], [f64x4::ZERO; F], [f64x4::ZERO; F], [f64x4::ZERO; F]);
            for i in 0..n {
                if self.row_mass[flux * n + i] < SKIP_MASS {
                    continue;
                }
                let b0 = (flux * n + i) * n;
                let w0 = origin + i * m;
                let bs = &self.p[b0..b0 + n];
                let ks = &packed[w0 * F..(w0 + n) * F];
                for (b, k) in bs.chunks_exact(4).zip(ks.chunks_exact(4 * F)) {
                    let (s0, s1, s2, s3) =
                        (f64x4::splat(b[0]), f64x4::splat(b[1]), f64x4::splat(b[2]), f64x4::splat(b[3]));
                    for c in 0..F {
                        a0[c] = s0.mul_add(k[c], a0[c]);
                        a1[c] = s1.mul_add(k[F + c], a1[c]);
                        a2[c] = s2.mul_add(k[2 * F + c], a2[c]);
                        a3[c] = s3.mul_add(k[3 * F + c], a3[c]);
                    }
                }
                let done = n - n % 4;
                for (&b, k) in bs[done..].iter().zip(ks[done * F..].chunks_exact(F)) {
                    let s = f64x4::splat(b);
                    for c in 0..F {
                        a0[c] = s.mul_add(k[c], a0[c]);
                    }
                }
            }
            for (c, t) in total.iter_mut().enumerate().take(F) {
                *t += (a0[c] + a1[c]) + (a2[c] + a3[c]);
            }
        }
    }

    /// [`Self::accumulate_flux`] for any number of vectors per entry.
    fn accumulate_flux_any(&self, kernel: &HitKernel, origins: &[usize], flux: usize, total: &mut [f64x4]) {
        let packed = kernel.packed_flux(flux);
        let vecs = kernel.flux_vectors(flux);
        let stride = total.len() / origins.len();
        let (n, m) = (self.n, kernel.window_side());
        for (&origin, total) in origins.iter().zip(total.chunks_exact_mut(stride)) {
            for i in 0..n {
                if self.row_mass[flux * n + i] < SKIP_MASS {
                    continue;
                }
                let b0 = (flux * n + i) * n;
                let w0 = origin + i * m;
                let rows = packed[w0 * vecs..(w0 + n) * vecs].chunks_exact(vecs);
                for (&b, row) in self.p[b0..b0 + n].iter().zip(rows) {
                    let s = f64x4::splat(b);
                    for (t, &k) in total.iter_mut().zip(row) {
                        *t = s.mul_add(k, *t);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};

    #[test]
    fn many_cells_at_once_are_each_cell_alone() {
        for (n, bc) in
            [(11, BeliefConfig::default()), (11, BeliefConfig::paper()), (21, BeliefConfig::cell())]
        {
            let cfg = ModelConfig { grid_size: n, ..ModelConfig::default() };
            let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
            let m = n / 2;
            let obs = [[m, m, 0], [m - 1, m, 1], [m - 1, m + 1, 2], [0, 0, 0]];
            let (belief, _) = Belief::replayed(&k, &obs).unwrap();
            // Seven cells: a pass of five and one of two, corners included.
            let cells: Vec<Cell> =
                [(m, m), (m - 1, m), (m + 1, m), (m, m - 1), (m, m + 1), (0, 0), (n - 1, 3)]
                    .iter()
                    .map(|&(i, j)| Cell::new(i, j))
                    .collect();
            let nh = k.n_hits();
            let (mut out, mut weighted) = (vec![0.0; cells.len() * nh], vec![0.0; cells.len()]);
            belief.predictive_many(&k, &cells, &mut out, &mut weighted);
            let entropies = belief.expected_entropies_at(&k, &cells);
            for (c, &cell) in cells.iter().enumerate() {
                let mut one = vec![0.0; nh];
                let w = belief.predictive(&k, cell, &mut one);
                assert_eq!(w.to_bits(), weighted[c].to_bits(), "n {n} cell {cell:?}");
                let e = entropies[c];
                assert_eq!(e.to_bits(), belief.expected_entropy(&k, cell).to_bits(), "n {n} cell {cell:?}");
                for (a, b) in one.iter().zip(&out[c * nh..(c + 1) * nh]) {
                    assert_eq!(a.to_bits(), b.to_bits(), "n {n} cell {cell:?}");
                }
                // The law is the belief's mixture of the kernel's laws.
                let (nf, n2) = (k.n_flux(), n * n);
                for (h, &got) in one.iter().enumerate() {
                    let mut want = 0.0;
                    for (hyp, &b) in belief.probs().iter().enumerate() {
                        let (plane, i, j) = (hyp / n2, hyp % n2 / n, hyp % n);
                        let (di, dj) = (cell.i as isize - i as isize, cell.j as isize - j as isize);
                        want += b * k.prob_in(h, plane / nf, plane % nf, di, dj);
                    }
                    assert!((got - want).abs() < 1e-12, "n {n} cell {cell:?} h {h}: {got} against {want}");
                }
            }
        }
    }
}
