//! The meander's prediction step: between two readings the plume's state
//! moves (a Markov chain over the meander states of each hypothesis), so
//! the belief after an update is mixed forward before the next reading.
//! Readings of a meandering plume are then no longer counted as
//! independent evidence: a miss on the axis is explained by the plume
//! having swung away, and the next reading can find it back.

use super::{Belief, entropy_of};
use crate::model::HitKernel;
use crate::model::kernel::LN_ZERO;

impl Belief {
    /// Applies the meander's chain of `kernel`, if any: in every group of
    /// a hypothesis' meander states, `p'(m) = stay p(m) + (1 - stay)
    /// prior(m) sum_k p(k)`. Marginals over the source are unchanged.
    pub(super) fn drift(&mut self, kernel: &HitKernel) {
        let Some(chain) = kernel.meander() else { return };
        let states = chain.prior.len();
        // One meander state's block: every flux and cell of one atmosphere.
        let block = self.n * self.n * self.fluxes.len();
        let group = block * states;
        let stay = chain.stay;
        for g in self.p.chunks_exact_mut(group) {
            for k in 0..block {
                let total: f64 = (0..states).map(|m| g[m * block + k]).sum();
                for (m, w) in chain.prior.iter().enumerate() {
                    let q = &mut g[m * block + k];
                    *q = stay * *q + (1.0 - stay) * w * total;
                }
            }
        }
        for (l, &q) in self.ln_p.iter_mut().zip(&self.p) {
            *l = if q > 0.0 { q.ln().max(LN_ZERO) } else { LN_ZERO };
        }
        let n = self.n;
        for (m, row) in self.row_mass.iter_mut().zip(self.p.chunks_exact(n)) {
            *m = row.iter().sum();
        }
        self.entropy = entropy_of(&self.p);
    }
}

#[cfg(test)]
mod tests {
    use crate::Belief;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::grid::Cell;
    use crate::model::HitKernel;

    fn kernel(stay: f64) -> HitKernel {
        let belief = BeliefConfig {
            wind_factors: vec![1.0],
            zero_p: vec![0.0],
            meander_deg: vec![-20.0, 0.0, 20.0],
            meander_stay: stay,
            source_hypotheses: 1,
            ..BeliefConfig::default()
        };
        HitKernel::for_belief(&ModelConfig::default(), &belief, 10.0).unwrap()
    }

    #[test]
    fn the_meander_moves_between_readings_and_never_the_source() {
        let k = kernel(0.5);
        assert_eq!(k.atmospheres().len(), 3);
        let obs = [[5, 5, 0], [4, 5, 2], [4, 6, 3], [3, 6, 1]];
        let (b, _) = Belief::replayed(&k, &obs).unwrap();
        let total: f64 = b.probs().iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
        // A fixed turn (stay = 1) learns the turn; a moving one forgets
        // part of it at every step: its posterior over the states is
        // closer to the prior.
        let (fixed, _) = Belief::replayed(&kernel(1.0), &obs).unwrap();
        let spread = |b: &Belief| {
            let post = b.atmosphere_posterior();
            post.iter().map(|p| (p - 1.0 / 3.0).abs()).sum::<f64>()
        };
        assert!(
            spread(&b) < spread(&fixed),
            "{:?} vs {:?}",
            b.atmosphere_posterior(),
            fixed.atmosphere_posterior()
        );
        // The drift mixes meander states only: the source marginal after it
        // is the one before it.
        let mut before = b.clone();
        before.update(&k, Cell::new(3, 5), 2).unwrap();
        let mut undrifted = before.clone();
        let source = before.source_probs().into_owned();
        undrifted.drift(&k);
        for (a, c) in source.iter().zip(undrifted.source_probs().iter()) {
            assert!((a - c).abs() < 1e-12);
        }
        assert!((undrifted.entropy() - super::entropy_of(undrifted.probs())).abs() < 1e-12);
    }
}
