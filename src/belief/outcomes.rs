//! What each reading from a cell would make of the position marginal,
//! without building the posteriors: the stop-rule value net's lookahead
//! leaves ([`crate::policy::StopNetPolicy`]).

use super::{Belief, SKIP_MASS};
use crate::grid::Cell;
use crate::model::HitKernel;

/// The distinct source offsets of `kernel`'s atmospheres (cells from a
/// cell's centre; one, `[0, 0]`, without sub-cells) and, per atmosphere,
/// the index of its offset.
pub(super) fn position_slots(kernel: &HitKernel) -> (Vec<[f64; 2]>, Vec<usize>) {
    let mut offsets: Vec<[f64; 2]> = Vec::new();
    let slot = kernel
        .atmospheres()
        .iter()
        .map(|a| match offsets.iter().position(|o| *o == a.source_offset_cells) {
            Some(k) => k,
            None => {
                offsets.push(a.source_offset_cells);
                offsets.len() - 1
            }
        })
        .collect();
    (offsets, slot)
}

impl Belief {
    /// For every hit value `h` in `hits` (each below the kernel's
    /// [`HitKernel::n_hits`]), calls
    /// `f(h, offsets, mass, entropy)` with the position mass the Bayes update
    /// would leave: `mass[k * N*N + i*N + j]` on `offsets[k]` of cell
    /// `(i, j)`, unnormalised (its sum is the update's normaliser), and the
    /// updated belief's joint entropy (nats, every hypothesis of source,
    /// flux and atmosphere): `ln Z - sum_k b_k w_k (ln b_k + ln w_k) / Z`
    /// for the likelihood `w` of `h`. The update's own (tempered)
    /// likelihood applies; the repeat-reading power and the meander's drift
    /// do not. The offsets are those of the kernel's atmospheres (cells
    /// from a cell's centre). `scratch` holds the masses (kept by the
    /// caller between calls, so that a decision allocates once).
    pub fn position_outcomes(
        &self,
        kernel: &HitKernel,
        cell: Cell,
        hits: &[usize],
        scratch: &mut Vec<f64>,
        mut f: impl FnMut(usize, &[[f64; 2]], &[f64], f64),
    ) {
        let (n, n2, nf) = (self.n, self.n * self.n, self.fluxes.len());
        let (offsets, slot) = position_slots(kernel);
        let len = offsets.len() * n2;
        let planes: Vec<(&[f64], &[f64])> = hits.iter().map(|&h| kernel.update_planes(h)).collect();
        // One pass over the belief: each row's mass goes to every outcome,
        // and `cross` gathers `sum b w (ln b + ln w)` for its entropy.
        scratch.clear();
        scratch.resize(hits.len() * len, 0.0);
        let m = scratch;
        let mut cross = vec![0.0; hits.len()];
        kernel.for_each_row(cell, |b0, w0| {
            if self.row_mass[b0 / n] < SKIP_MASS {
                return;
            }
            let t = slot.get(b0 / n2 / nf).copied().unwrap_or(0) * n2 + b0 % n2;
            let (bs, lbs) = (&self.p[b0..b0 + n], &self.ln_p[b0..b0 + n]);
            for (at, ((plane, ln_plane), cross)) in planes.iter().zip(cross.iter_mut()).enumerate() {
                let out = &mut m[at * len + t..at * len + t + n];
                let (ks, lks) = (&plane[w0..w0 + n], &ln_plane[w0..w0 + n]);
                let mut c = 0.0;
                for (((o, b), k), (lb, lk)) in out.iter_mut().zip(bs).zip(ks).zip(lbs.iter().zip(lks)) {
                    let q = b * k;
                    *o += q;
                    c = q.mul_add(lb + lk, c);
                }
                *cross += c;
            }
        });
        for ((&h, mass), c) in hits.iter().zip(m.chunks_exact(len)).zip(cross) {
            let z: f64 = mass.iter().sum();
            let entropy = if z > 0.0 { (z.ln() - c / z).max(0.0) } else { 0.0 };
            f(h, &offsets, mass, entropy);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::locate::PositionMass;

    #[test]
    fn each_outcome_is_the_updated_beliefs_position_mass() {
        let cfg = ModelConfig::default();
        let kernel = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let (belief, _) = Belief::replayed(&kernel, &[[5, 5, 1], [4, 5, 0], [4, 6, 2]]).unwrap();
        let next = Cell::new(4, 7);
        let n2 = 121;
        let mut seen = 0;
        let hits: Vec<usize> = (0..kernel.n_hits()).collect();
        belief.position_outcomes(&kernel, next, &hits, &mut Vec::new(), |h, offs, mass, entropy| {
            let Ok((post, _)) = belief.updated(&kernel, next, h) else { return };
            assert!(
                (entropy - post.entropy()).abs() < 1e-9,
                "h {h}: entropy {entropy} against {}",
                post.entropy()
            );
            let z: f64 = mass.iter().sum();
            assert_eq!(offs.len(), 16);
            let planes: Vec<Vec<f64>> =
                mass.chunks_exact(n2).map(|c| c.iter().map(|q| q / z).collect()).collect();
            let got = PositionMass::from_parts(11, offs.to_vec(), planes).locate(0.5);
            let want = PositionMass::of(&post, &kernel).locate(0.5);
            assert!((got.within_p - want.within_p).abs() < 1e-9, "h {h}: {got:?} against {want:?}");
            assert!(crate::locate::dist(got.ij, want.ij) < 1e-9, "h {h}: {got:?} against {want:?}");
            seen += 1;
        });
        assert!(seen >= 3, "{seen} outcomes checked");
    }
}
