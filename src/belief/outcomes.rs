//! What each reading from a cell would make of the position marginal,
//! without building the posteriors: the stop-rule value net's lookahead
//! leaves ([`crate::policy::StopNetPolicy`]).

use super::{Belief, SKIP_MASS};
use crate::grid::Cell;
use crate::model::HitKernel;
use wide::f64x4;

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
        self.moves_outcomes(kernel, &[(cell, hits)], scratch, |_, h, offsets, mass, entropy| {
            f(h, offsets, mass, entropy)
        });
    }

    /// [`Self::position_outcomes`] from several cells (a decision's moves)
    /// in one pass: `f(move, h, offsets, mass, entropy)` for each
    /// `moves[move] = (cell, hits)` and each `h` of its `hits`, in that
    /// order. The cells' kernel windows overlap, so each window row is read
    /// from memory once for all of them. The values are those of one cell
    /// at a time, bit for bit.
    pub fn moves_outcomes(
        &self,
        kernel: &HitKernel,
        moves: &[(Cell, &[usize])],
        scratch: &mut Vec<f64>,
        mut f: impl FnMut(usize, usize, &[[f64; 2]], &[f64], f64),
    ) {
        let (n, n2, nf) = (self.n, self.n * self.n, self.fluxes.len());
        let (offsets, slot) = position_slots(kernel);
        let len = offsets.len() * n2;
        // Block `b` of the masses is outcome `b` of the moves' hits in
        // turn; `by_hit[h]` lists the blocks of `h` with their window
        // origins.
        let mut by_hit: Vec<Vec<(usize, usize)>> = vec![Vec::new(); kernel.n_hits()];
        let mut blocks = 0;
        for (cell, hits) in moves {
            for &h in *hits {
                by_hit[h].push((blocks, kernel.origin(*cell)));
                blocks += 1;
            }
        }
        scratch.clear();
        scratch.resize(blocks * len, 0.0);
        let mut cross = vec![0.0; blocks];
        // One pass over the belief per hit value, plane by plane and row
        // by row, each move in turn over the row: a pass that read every
        // value's kernel row at once would follow 2 x Nhits streams
        // through a kernel larger than the cache, and wait on memory (five
        // times slower at 41 x 41); the moves' windows overlap but for a
        // row or a column, so the belief's row and the kernel rows the
        // moves read stay in the first-level cache between them (a move's
        // whole plane at a time did not: 1.5x slower at 41 x 41). The
        // moves' masses and sums add up in the same order either way.
        // `cross` gathers `sum b w (ln b + ln w)` for each outcome's
        // entropy; `cs` its share from one plane.
        let m = kernel.window_side();
        let mut cs = Vec::with_capacity(moves.len());
        for (h, blocks) in by_hit.iter().enumerate() {
            if blocks.is_empty() {
                continue;
            }
            let (plane, ln_plane) = kernel.update_planes(h);
            cs.resize(blocks.len(), 0.0);
            for p in 0..self.planes {
                let t0 = slot.get(p / nf).copied().unwrap_or(0) * n2;
                cs.fill(0.0);
                for i in 0..n {
                    let row = p * n + i;
                    if self.row_mass[row] < SKIP_MASS {
                        continue;
                    }
                    let b0 = row * n;
                    let (bs, lbs) = (&self.p[b0..b0 + n], &self.ln_p[b0..b0 + n]);
                    for (&(block, origin), c) in blocks.iter().zip(cs.iter_mut()) {
                        let at = block * len + t0 + i * n;
                        let w0 = p * m * m + origin + i * m;
                        let (ks, lks) = (&plane[w0..w0 + n], &ln_plane[w0..w0 + n]);
                        *c += row_cross(&mut scratch[at..at + n], bs, lbs, ks, lks);
                    }
                }
                for (&(block, _), c) in blocks.iter().zip(&cs) {
                    cross[block] += c;
                }
            }
        }
        let mut block = 0;
        for (k, (_, hits)) in moves.iter().enumerate() {
            for &h in *hits {
                let mass = &scratch[block * len..(block + 1) * len];
                let z: f64 = mass.iter().sum();
                let c = cross[block];
                let entropy = if z > 0.0 { (z.ln() - c / z).max(0.0) } else { 0.0 };
                f(k, h, &offsets, mass, entropy);
                block += 1;
            }
        }
    }
}

/// Adds the row's updated mass `b * k` to `out` and returns its share of
/// `sum b k (ln b + ln k)`, four lanes at a time (one running sum would
/// wait on each addition). The rows are taken as arrays of four, so that
/// each sum is stored straight from its register.
#[inline(always)]
fn row_cross(out: &mut [f64], bs: &[f64], lbs: &[f64], ks: &[f64], lks: &[f64]) -> f64 {
    let (oq, o_tail) = out.as_chunks_mut::<4>();
    let ((bq, b_tail), (kq, k_tail)) = (bs.as_chunks::<4>(), ks.as_chunks::<4>());
    let ((lbq, lb_tail), (lkq, lk_tail)) = (lbs.as_chunks::<4>(), lks.as_chunks::<4>());
    let mut cv = f64x4::ZERO;
    for (((o, b), k), (lb, lk)) in oq.iter_mut().zip(bq).zip(kq).zip(lbq.iter().zip(lkq)) {
        let q = f64x4::from(*b) * f64x4::from(*k);
        *o = (f64x4::from(*o) + q).to_array();
        cv = q.mul_add(f64x4::from(*lb) + f64x4::from(*lk), cv);
    }
    let mut c = cv.reduce_add();
    let tail = o_tail.iter_mut().zip(b_tail).zip(k_tail);
    for (((o, b), k), (lb, lk)) in tail.zip(lb_tail.iter().zip(lk_tail)) {
        let q = b * k;
        *o += q;
        c = q.mul_add(lb + lk, c);
    }
    c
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

    #[test]
    fn several_moves_at_once_are_each_move_alone() {
        let cfg = ModelConfig::default();
        let kernel = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let (belief, _) = Belief::replayed(&kernel, &[[5, 5, 1], [4, 5, 0], [4, 6, 2]]).unwrap();
        let (a, b, c) = (vec![0, 1, 2], vec![1], vec![0, 3, 5, 2]);
        let moves = [(Cell::new(4, 7), &a[..]), (Cell::new(3, 6), &b[..]), (Cell::new(10, 0), &c[..])];
        let mut together = Vec::new();
        belief.moves_outcomes(&kernel, &moves, &mut Vec::new(), |k, h, _, mass, e| {
            together.push((k, h, mass.to_vec(), e));
        });
        let mut alone = Vec::new();
        for (k, (cell, hits)) in moves.iter().enumerate() {
            belief.position_outcomes(&kernel, *cell, hits, &mut Vec::new(), |h, _, mass, e| {
                alone.push((k, h, mass.to_vec(), e));
            });
        }
        assert_eq!(together.len(), 8);
        for (x, y) in together.iter().zip(&alone) {
            assert_eq!((x.0, x.1), (y.0, y.1));
            assert_eq!(x.3.to_bits(), y.3.to_bits(), "move {} h {}", x.0, x.1);
            assert!(x.2.iter().zip(&y.2).all(|(p, q)| p.to_bits() == q.to_bits()), "move {} h {}", x.0, x.1);
        }
    }
}
