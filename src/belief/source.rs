//! The field belief's view of a [`Belief`]: the (cell, flux) marginal with
//! the atmosphere summed out, the atmosphere's posterior, and what the
//! planners need of the marginal (its expected entropy and the chance of
//! success after one more reading).

use super::{Belief, SKIP_MASS, entropy_of};
use crate::grid::Cell;
use crate::model::HitKernel;
use std::borrow::Cow;

impl Belief {
    /// Probabilities of the source hypotheses (the atmosphere summed out),
    /// flat index `flux*N*N + i*N + j`.
    pub fn source_probs(&self) -> Cow<'_, [f64]> {
        let len = self.n * self.n * self.fluxes.len();
        if self.planes == self.fluxes.len() {
            return Cow::Borrowed(&self.p);
        }
        let mut out = vec![0.0; len];
        for chunk in self.p.chunks_exact(len) {
            for (o, q) in out.iter_mut().zip(chunk) {
                *o += q;
            }
        }
        Cow::Owned(out)
    }

    /// Posterior over the kernel's atmospheres, in its order.
    pub fn atmosphere_posterior(&self) -> Vec<f64> {
        let len = self.n * self.n * self.fluxes.len();
        self.p.chunks_exact(len).map(|c| c.iter().sum()).collect()
    }

    /// Expected entropy of the (cell, flux) marginal after sampling from
    /// `cell`: `sum_h P(h) H(marginal | h)`. Equals
    /// [`Self::expected_entropy`] for a belief of one atmosphere.
    pub fn expected_source_entropy(&self, kernel: &HitKernel, cell: Cell) -> f64 {
        if self.planes == self.fluxes.len() {
            return self.expected_entropy(kernel, cell);
        }
        let mut total = 0.0;
        self.for_each_outcome(kernel, cell, |m| {
            // P(h) H(m / P(h)) = -sum m ln m + P(h) ln P(h).
            let z: f64 = m.iter().sum();
            if z > 0.0 {
                total += entropy_of(m) + z * z.ln();
            }
        });
        total.max(0.0)
    }

    /// The probability that sampling from `cell` ends in success at the
    /// next update: `sum_h P(h) max_k P(k | h)` over the outcomes whose
    /// largest source probability reaches `threshold`.
    pub fn expected_source_success(&self, kernel: &HitKernel, cell: Cell, threshold: f64) -> f64 {
        let mut total = 0.0;
        self.for_each_outcome(kernel, cell, |m| {
            let z: f64 = m.iter().sum();
            let best = m.iter().copied().fold(0.0, f64::max);
            if z > 0.0 && best >= threshold * z {
                total += best;
            }
        });
        total
    }

    /// Expected entropy of the position marginal (sub-cell and cell; flux
    /// and the rest of the atmosphere summed out) after sampling from
    /// `cell`: what the position stop rule asks about.
    pub fn expected_position_entropy(&self, kernel: &HitKernel, cell: Cell) -> f64 {
        let n2 = self.n * self.n;
        let nf = self.fluxes.len();
        let (offsets, slot) = super::outcomes::position_slots(kernel);
        let mut total = 0.0;
        let target = |b0: usize| slot.get(b0 / n2 / nf).copied().unwrap_or(0) * n2 + b0 % n2;
        self.for_each_outcome_into(kernel, cell, offsets.len() * n2, target, |m| {
            let z: f64 = m.iter().sum();
            if z > 0.0 {
                total += entropy_of(m) + z * z.ln();
            }
        });
        total.max(0.0)
    }

    /// Calls `f` with `P(k, h | cell)` over the source hypotheses `k`
    /// (atmosphere summed out, unnormalised) for every hit value `h`.
    fn for_each_outcome(&self, kernel: &HitKernel, cell: Cell, f: impl FnMut(&[f64])) {
        let len = self.n * self.n * self.fluxes.len();
        self.for_each_outcome_into(kernel, cell, len, |b0| b0 % len, f);
    }

    /// Calls `f` with `P(k, h | cell)` summed into `len` slots, the row
    /// that starts at hypothesis `b0` into the slots from `target(b0)`,
    /// for every hit value `h`.
    fn for_each_outcome_into(
        &self,
        kernel: &HitKernel,
        cell: Cell,
        len: usize,
        target: impl Fn(usize) -> usize,
        mut f: impl FnMut(&[f64]),
    ) {
        let n = self.n;
        let mut m = vec![0.0; len];
        for h in 0..kernel.n_hits() {
            m.fill(0.0);
            let plane = kernel.prob_plane(h);
            kernel.for_each_row(cell, |b0, w0| {
                if self.row_mass[b0 / n] < SKIP_MASS {
                    return;
                }
                let t = target(b0);
                let (out, bs, ks) = (&mut m[t..t + n], &self.p[b0..b0 + n], &plane[w0..w0 + n]);
                for ((o, b), k) in out.iter_mut().zip(bs).zip(ks) {
                    *o = b.mul_add(*k, *o);
                }
            });
            f(&m);
        }
    }
}
