//! The Bayesian belief over source hypotheses `(i_s, j_s, flux)`, and with
//! the field belief over the atmosphere as a nuisance.
//!
//! Hypotheses are stored flat, index `plane*N*N + i*N + j` with one plane
//! per (atmosphere, flux), `plane = atmosphere*Nflux + flux`. The paper's
//! belief has one atmosphere, so its index is `flux*N*N + i*N + j` (the
//! tie-break order of the most probable hypothesis). Estimates, marginals,
//! DRPS and the value net's input are on the (cell, flux) marginal; the
//! entropy is the joint one. Next to the probabilities the
//! belief keeps their logarithms, updated by addition, so the entropy after
//! each Bayes update costs one logarithm instead of one per hypothesis.
//!
//! # Errors
//! An update with a hit count outside `0..Nhits`, or one that every
//! hypothesis gives probability zero, is refused with a [`BeliefError`] and
//! leaves the belief unchanged.

use crate::grid::Cell;
use crate::model::HitKernel;
use crate::model::kernel::LN_ZERO;
use serde::{Deserialize, Serialize};
use wide::f64x4;

mod coarse;
mod meander;
mod outcomes;
mod predictive;
mod repeat;
mod score;
mod source;
mod tensor;

pub use coarse::Coarsening;
pub use score::drps;

/// A Bayes update that cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BeliefError {
    /// The hit count is not an observable value of the kernel.
    #[error("hit count {hits} is outside the observable range 0..{n_hits}")]
    HitsOutOfRange {
        /// The observed count.
        hits: usize,
        /// Number of observable values.
        n_hits: usize,
    },
    /// The cell is not on the grid.
    #[error("cell ({i}, {j}) is outside the {n}x{n} grid")]
    CellOutOfRange {
        /// Cell, wind axis.
        i: usize,
        /// Cell, crosswind axis.
        j: usize,
        /// Cells per side.
        n: usize,
    },
    /// Every hypothesis gives this observation probability zero.
    #[error("observation of {hits} hits at cell ({i}, {j}) has probability zero under the belief")]
    Impossible {
        /// The observed count.
        hits: usize,
        /// Cell, wind axis.
        i: usize,
        /// Cell, crosswind axis.
        j: usize,
    },
}

/// One source hypothesis with its posterior probability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    /// Source cell, wind axis.
    pub i: usize,
    /// Source cell, crosswind axis.
    pub j: usize,
    /// Index into the flux list.
    pub flux_index: usize,
    /// The flux value.
    pub flux: f64,
    /// Posterior probability.
    pub p: f64,
}

/// Discrete ranked probability score per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Drps {
    /// Source wind-axis index.
    pub i: f64,
    /// Source crosswind index.
    pub j: f64,
    /// Flux index.
    pub flux: f64,
}

/// Posterior over `(i_s, j_s, flux)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    n: usize,
    fluxes: Vec<f64>,
    planes: usize,
    p: Vec<f64>,
    ln_p: Vec<f64>,
    /// Probability mass of each grid row of each plane (`[plane][i]`).
    row_mass: Vec<f64>,
    entropy: f64,
    /// The cells (`i * N + j`) of every reading so far, in order, for the
    /// kernel's [`HitKernel::repeat_power`].
    visits: Vec<u32>,
}

/// Rows of hypotheses whose total probability is below this are skipped by
/// [`Belief::predictive`]: each predictive probability and the weighted hit
/// entropy then change by less than `SKIP_MASS * ln(Nhits)` in total, far
/// below the tie tolerance of the policies. Updates are always exact.
pub const SKIP_MASS: f64 = 1e-16;

impl Belief {
    /// The uniform prior over every source hypothesis of `kernel`, times the
    /// kernel's prior over atmospheres.
    pub fn uniform(kernel: &HitKernel) -> Self {
        let n = kernel.grid_size();
        let sources = kernel.n_hypotheses();
        let mut p = Vec::with_capacity(sources * kernel.atmospheres().len());
        for atm in kernel.atmospheres() {
            p.extend(std::iter::repeat_n(atm.prior / sources as f64, sources));
        }
        let ln_p: Vec<f64> = p.iter().map(|&q| if q > 0.0 { q.ln() } else { LN_ZERO }).collect();
        let row_mass = p.chunks_exact(n).map(|r| r.iter().sum()).collect();
        Belief {
            n,
            fluxes: kernel.fluxes().to_vec(),
            planes: kernel.n_planes(),
            // The paper's prior is uniform: its entropy is exactly ln(len).
            entropy: if kernel.atmospheres().len() == 1 { (sources as f64).ln() } else { entropy_of(&p) },
            p,
            ln_p,
            row_mass,
            visits: Vec::new(),
        }
    }

    /// Joint probabilities, flat index `plane*N*N + i*N + j`.
    pub fn probs(&self) -> &[f64] {
        &self.p
    }

    /// Grid cells per side.
    pub fn grid_size(&self) -> usize {
        self.n
    }

    /// Entropy in nats.
    pub fn entropy(&self) -> f64 {
        self.entropy
    }

    /// The uniform prior updated with each `[i, j, hits]` observation in
    /// turn, and the cell of the last (`(0, 0)` when there is none).
    pub fn replayed(kernel: &HitKernel, observations: &[[usize; 3]]) -> Result<(Self, Cell), BeliefError> {
        let mut belief = Belief::uniform(kernel);
        let mut cell = Cell::new(0, 0);
        for &[i, j, h] in observations {
            cell = Cell::new(i, j);
            belief.update(kernel, cell, h)?;
        }
        Ok((belief, cell))
    }

    /// Bayes update with `hits` observed from `cell`; returns the predictive
    /// probability `P(hits | belief, cell)` that normalised it (with a
    /// tempered kernel, the normaliser of the tempered likelihood).
    pub fn update(&mut self, kernel: &HitKernel, cell: Cell, hits: usize) -> Result<f64, BeliefError> {
        let n_hits = kernel.n_hits();
        if hits >= n_hits {
            return Err(BeliefError::HitsOutOfRange { hits, n_hits });
        }
        if cell.i >= self.n || cell.j >= self.n {
            return Err(BeliefError::CellOutOfRange { i: cell.i, j: cell.j, n: self.n });
        }
        let visit = (cell.i * self.n + cell.j) as u32;
        let z = match kernel.repeat_power(repeat::earlier_readings(
            &self.visits,
            visit,
            kernel.repeat_window(),
        )) {
            None => {
                let (plane, ln_plane) = kernel.update_planes(hits);
                self.apply(kernel, cell, hits, |_, w0, n| (&plane[w0..w0 + n], &ln_plane[w0..w0 + n]))?
            }
            Some(power) => {
                let (plane, ln_plane) = repeat::powered_rows(kernel, cell, hits, power, self.p.len());
                self.apply(kernel, cell, hits, |b0, _, n| (&plane[b0..b0 + n], &ln_plane[b0..b0 + n]))?
            }
        };
        self.visits.push(visit);
        self.drift(kernel);
        Ok(z)
    }

    /// The two passes of a Bayes update: the normaliser, then the posterior
    /// with its logarithms, row masses and entropy. `rows(b0, w0, n)` gives
    /// the likelihood and its logarithm of the belief row starting at `b0`
    /// (kernel window offset `w0`). The rows are taken as arrays of four,
    /// so that each vector is stored straight from its register (a
    /// `copy_from_slice` of its array went through the stack).
    fn apply<'k>(
        &mut self,
        kernel: &HitKernel,
        cell: Cell,
        hits: usize,
        rows: impl Fn(usize, usize, usize) -> (&'k [f64], &'k [f64]),
    ) -> Result<f64, BeliefError> {
        let n = self.n;
        // Vector partial sums: a single running sum would make each addition
        // wait for the previous one.
        let mut zv = f64x4::ZERO;
        let mut z_tail = 0.0;
        kernel.for_each_row(cell, |b0, w0| {
            let ((bq, b_tail), (kq, k_tail)) =
                (self.p[b0..b0 + n].as_chunks::<4>(), rows(b0, w0, n).0.as_chunks::<4>());
            for (b, k) in bq.iter().zip(kq) {
                zv = f64x4::from(*b).mul_add(f64x4::from(*k), zv);
            }
            z_tail += b_tail.iter().zip(k_tail).map(|(b, k)| b * k).sum::<f64>();
        });
        let z = zv.reduce_add() + z_tail;
        if !(z > 0.0 && z.is_finite()) {
            return Err(BeliefError::Impossible { hits, i: cell.i, j: cell.j });
        }
        let inv_z = 1.0 / z;
        let ln_z = z.ln();
        let (vinv_z, vln_z, vfloor) = (f64x4::splat(inv_z), f64x4::splat(ln_z), f64x4::splat(LN_ZERO));
        let mut cv = f64x4::ZERO; // partial sums of post * ln post
        let mut c_tail = 0.0;
        let (p, ln_p, row_mass) = (&mut self.p, &mut self.ln_p, &mut self.row_mass);
        kernel.for_each_row(cell, |b0, w0| {
            let mut mass = f64x4::ZERO;
            let mut mass_tail = 0.0;
            let (ks, lks) = rows(b0, w0, n);
            let (pq, p_tail) = p[b0..b0 + n].as_chunks_mut::<4>();
            let (lq, l_tail) = ln_p[b0..b0 + n].as_chunks_mut::<4>();
            let ((kq, k_tail), (lkq, lk_tail)) = (ks.as_chunks::<4>(), lks.as_chunks::<4>());
            for ((pb, lb), (k, lk)) in pq.iter_mut().zip(lq.iter_mut()).zip(kq.iter().zip(lkq)) {
                let q = f64x4::from(*pb) * f64x4::from(*k) * vinv_z;
                let l = (f64x4::from(*lb) + f64x4::from(*lk) - vln_z).max(vfloor);
                *pb = q.to_array();
                *lb = l.to_array();
                cv = q.mul_add(l, cv);
                mass += q;
            }
            let tail = p_tail.iter_mut().zip(l_tail.iter_mut()).zip(k_tail.iter().zip(lk_tail));
            for ((pb, lb), (k, lk)) in tail {
                let q = *pb * k * inv_z;
                *pb = q;
                *lb = (*lb + lk - ln_z).max(LN_ZERO);
                c_tail += q * *lb;
                mass_tail += q;
            }
            row_mass[b0 / n] = mass.reduce_add() + mass_tail;
        });
        let cross = cv.reduce_add() + c_tail;
        self.entropy = (-cross).max(0.0);
        Ok(z)
    }

    /// The belief after observing `hits` from `cell`, and its predictive
    /// probability; `self` is unchanged.
    pub fn updated(&self, kernel: &HitKernel, cell: Cell, hits: usize) -> Result<(Belief, f64), BeliefError> {
        let mut next = self.clone();
        let z = next.update(kernel, cell, hits)?;
        Ok((next, z))
    }

    /// Expected posterior entropy after sampling from `cell`:
    /// `E[H'] = H(b) - H(P(h)) + sum_k b_k H(h | theta_k)`.
    pub fn expected_entropy(&self, kernel: &HitKernel, cell: Cell) -> f64 {
        let nh = kernel.n_hits();
        let mut small = [0.0f64; 64];
        let mut big = Vec::new();
        let ph = if nh <= small.len() {
            &mut small[..nh]
        } else {
            big.resize(nh, 0.0);
            &mut big[..]
        };
        let weighted_hit_entropy = self.predictive(kernel, cell, ph);
        (self.entropy - entropy_of(ph) + weighted_hit_entropy).max(0.0)
    }

    /// The probability that this belief meets the success criterion: its
    /// largest probability (that its MAP is the truth) once that reaches
    /// `threshold`, 0 below.
    pub fn expected_success(&self, threshold: f64) -> f64 {
        let best = self.source_probs().iter().copied().fold(0.0, f64::max);
        if best >= threshold { best } else { 0.0 }
    }

    /// The most probable source hypothesis (atmosphere summed out); ties go
    /// to the lowest flat index.
    pub fn map(&self) -> Hypothesis {
        let probs = self.source_probs();
        let (mut best, mut best_p) = (0, f64::NEG_INFINITY);
        for (k, &q) in probs.iter().enumerate() {
            if q > best_p {
                best = k;
                best_p = q;
            }
        }
        self.hypothesis(best)
    }

    /// Source hypothesis `k` (flat index `flux*N*N + i*N + j`) with its
    /// probability, the atmosphere summed out.
    pub fn hypothesis(&self, k: usize) -> Hypothesis {
        let n2 = self.n * self.n;
        let flux_index = k / n2;
        let stride = n2 * self.fluxes.len();
        Hypothesis {
            i: (k % n2) / self.n,
            j: k % self.n,
            flux_index,
            flux: self.fluxes[flux_index],
            p: self.p.iter().skip(k).step_by(stride).sum(),
        }
    }

    /// Marginal over the source's wind-axis index `i_s`.
    pub fn marginal_i(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n];
        // Rows run plane by plane, N rows a plane: row r is i = r % N.
        for (r, row) in self.p.chunks_exact(self.n).enumerate() {
            m[r % self.n] += row.iter().sum::<f64>();
        }
        m
    }

    /// Marginal over the source's crosswind index `j_s`.
    pub fn marginal_j(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n];
        for row in self.p.chunks_exact(self.n) {
            for (a, q) in m.iter_mut().zip(row) {
                *a += q;
            }
        }
        m
    }

    /// Marginal over the flux index.
    pub fn marginal_flux(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.fluxes.len()];
        for (plane, c) in self.p.chunks_exact(self.n * self.n).enumerate() {
            m[plane % self.fluxes.len()] += c.iter().sum::<f64>();
        }
        m
    }

    /// Marginal over the source cell, `[i][j]` flat (flux summed out).
    pub fn marginal_cell(&self) -> Vec<f64> {
        let n2 = self.n * self.n;
        let mut m = vec![0.0; n2];
        for chunk in self.p.chunks_exact(n2) {
            for (a, q) in m.iter_mut().zip(chunk) {
                *a += q;
            }
        }
        m
    }

    /// Expected Manhattan distance, in cells, from `cell` to the source.
    pub fn mean_distance(&self, cell: Cell) -> f64 {
        let n2 = self.n * self.n;
        self.p
            .iter()
            .enumerate()
            .map(|(k, &q)| q * Cell::new((k % n2) / self.n, k % self.n).manhattan(cell) as f64)
            .sum()
    }
}

/// Entropy `-sum p ln p` (nats) of a distribution, `0 ln 0 = 0`; the
/// logarithms are taken four at a time.
pub fn entropy_of(p: &[f64]) -> f64 {
    let tiny = f64x4::splat(f64::MIN_POSITIVE);
    let mut acc = f64x4::ZERO;
    let mut quads = p.chunks_exact(4);
    for q in &mut quads {
        let v = load4(q);
        // max() keeps ln finite; the zero factor then gives 0 ln 0 = 0.
        acc = v.mul_add(v.max(tiny).ln(), acc);
    }
    let tail: f64 = quads.remainder().iter().filter(|&&q| q > 0.0).map(|&q| q * q.ln()).sum();
    -(acc.reduce_add() + tail)
}

/// Four consecutive values as a vector (`s` has at least four).
#[inline(always)]
fn load4(s: &[f64]) -> f64x4 {
    f64x4::from([s[0], s[1], s[2], s[3]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;

    #[test]
    fn uniform_prior_entropy() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        let b = Belief::uniform(&k);
        assert!((b.entropy() - 605f64.ln()).abs() < 1e-12);
        assert_eq!(b.map().i, 0);
    }

    #[test]
    fn refused_updates_leave_belief_unchanged() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        let mut b = Belief::uniform(&k);
        let before = b.clone();
        assert!(matches!(b.update(&k, Cell::new(5, 5), 9), Err(BeliefError::HitsOutOfRange { .. })));
        assert_eq!(b, before);
    }

    #[test]
    fn entropy_matches_direct_sum_after_updates() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        let mut b = Belief::uniform(&k);
        for (c, h) in [((5, 5), 0), ((5, 6), 2), ((4, 6), 8), ((4, 6), 3)] {
            b.update(&k, Cell::new(c.0, c.1), h).unwrap();
            let direct: f64 = b.probs().iter().filter(|&&q| q > 0.0).map(|&q| -q * q.ln()).sum();
            assert!((b.entropy() - direct).abs() < 1e-10, "{} vs {direct}", b.entropy());
            let total: f64 = b.probs().iter().sum();
            assert!((total - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn drps_of_certain_truth_is_zero() {
        assert_eq!(drps(&[0.0, 1.0, 0.0], 1), 0.0);
        assert!((drps(&[1.0, 0.0, 0.0], 2) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn centred_tensor_puts_agent_in_the_middle() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        let b = Belief::uniform(&k);
        let t = b.centred_tensor(Cell::new(0, 10));
        let m = 21;
        // Agent at (0, 10): sources (0..11, 0..11) land at ci 10..21, cj 0..11.
        assert_eq!(t[10 * m], 1.0 / 605.0);
        assert_eq!(t[9 * m], 0.0);
        assert_eq!(t[10 * m + 11], 0.0);
        let total: f64 = t.iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
}
