//! The value net's view of a [`Belief`]: the belief re-centred on the agent.

use super::Belief;
use crate::grid::Cell;

impl Belief {
    /// The belief re-centred on the agent in `cell`: `[Nflux][2N-1][2N-1]`
    /// flat, agent at the centre `(N-1, N-1)`, zeros outside the domain.
    /// Entry `(f, ci, cj)` is the source `(ci - (N-1) + i, cj - (N-1) + j)`.
    pub fn centred_tensor(&self, cell: Cell) -> Vec<f64> {
        let mut out = Vec::new();
        self.centred_into(cell, &mut out, |p| p);
        out
    }

    /// [`Self::centred_tensor`] appended to `out`, each probability passed
    /// through `convert` (the value net takes `f32`).
    pub fn centred_into<T: Copy + Default>(&self, cell: Cell, out: &mut Vec<T>, convert: impl Fn(f64) -> T) {
        let n = self.n;
        let m = 2 * n - 1;
        let base = out.len();
        let probs = self.source_probs();
        out.resize(base + self.fluxes.len() * m * m, T::default());
        for f in 0..self.fluxes.len() {
            for i in 0..n {
                let ci = i + (n - 1) - cell.i;
                let src = &probs[(f * n + i) * n..(f * n + i + 1) * n];
                let start = base + (f * m + ci) * m + (n - 1) - cell.j;
                for (o, &x) in out[start..start + n].iter_mut().zip(src) {
                    *o = convert(x);
                }
            }
        }
    }
}
