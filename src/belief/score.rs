//! How good a [`Belief`] is against a known truth: the discrete ranked
//! probability score (DRPS) per axis, absolute and relative to the prior's.

use super::{Belief, Drps};

impl Belief {
    /// DRPS per axis against the true hypothesis `truth` (flat index).
    pub fn drps(&self, truth: usize) -> Drps {
        let t = self.hypothesis(truth);
        Drps {
            i: drps(&self.marginal_i(), t.i),
            j: drps(&self.marginal_j(), t.j),
            flux: drps(&self.marginal_flux(), t.flux_index),
        }
    }

    /// DRPS per axis divided by the uniform prior's score for the same truth;
    /// an axis with a single value (nothing to learn) scores 0.
    pub fn drps_relative(&self, truth: usize) -> Drps {
        let t = self.hypothesis(truth);
        let abs = self.drps(truth);
        let rel = |score: f64, len: usize, idx: usize| {
            let prior = drps(&vec![1.0 / len as f64; len], idx);
            if prior > 0.0 { score / prior } else { 0.0 }
        };
        Drps {
            i: rel(abs.i, self.n, t.i),
            j: rel(abs.j, self.n, t.j),
            flux: rel(abs.flux, self.fluxes.len(), t.flux_index),
        }
    }
}

/// `sum_k (CDF_post(k) - CDF_true(k))^2` for a marginal and the true index.
pub fn drps(marginal: &[f64], truth: usize) -> f64 {
    let mut cdf = 0.0;
    marginal
        .iter()
        .enumerate()
        .map(|(k, &q)| {
            cdf += q;
            let step = if k >= truth { 1.0 } else { 0.0 };
            (cdf - step) * (cdf - step)
        })
        .sum()
}
