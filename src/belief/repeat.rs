//! The likelihood of a repeated reading: a cell sampled before enters the
//! update with the kernel's [`HitKernel::repeat_power`] instead of its
//! tempered planes, computed for the rows of this update only.

use crate::grid::Cell;
use crate::model::HitKernel;
use crate::model::kernel::LN_ZERO;
use wide::f64x4;

/// Readings of cell `visit` among the last `window` of `visits` (all of
/// them for a window of 0).
pub(super) fn earlier_readings(visits: &[u32], visit: u32, window: usize) -> usize {
    let from = if window == 0 { 0 } else { visits.len().saturating_sub(window) };
    visits[from..].iter().filter(|&&v| v == visit).count()
}

/// The likelihood of `hits` from `cell` raised to `power`, with its
/// logarithm, laid out as the belief (`len` hypotheses; rows the update
/// does not read stay zero).
pub(super) fn powered_rows(
    kernel: &HitKernel,
    cell: Cell,
    hits: usize,
    power: f64,
    len: usize,
) -> (Vec<f64>, Vec<f64>) {
    let n = kernel.grid_size();
    let ln_raw = kernel.ln_prob_plane(hits);
    let (mut plane, mut ln_plane) = (vec![0.0; len], vec![LN_ZERO; len]);
    let (vpow, vfloor) = (f64x4::splat(power), f64x4::splat(LN_ZERO));
    kernel.for_each_row(cell, |b0, w0| {
        let src = &ln_raw[w0..w0 + n];
        let (ks, lks) = (&mut plane[b0..b0 + n], &mut ln_plane[b0..b0 + n]);
        for ((k, lk), l) in ks.chunks_exact_mut(4).zip(lks.chunks_exact_mut(4)).zip(src.chunks_exact(4)) {
            let lw = (f64x4::from([l[0], l[1], l[2], l[3]]) * vpow).max(vfloor);
            // wide's exp is only asked within its range; the floor is 0.
            k.copy_from_slice(&lw.max(f64x4::splat(-700.0)).exp().to_array());
            lk.copy_from_slice(&lw.to_array());
            for (q, &l) in k.iter_mut().zip(lk.iter()) {
                if l <= LN_ZERO {
                    *q = 0.0;
                }
            }
        }
        let done = n - n % 4;
        for ((k, lk), &l) in ks[done..].iter_mut().zip(&mut lks[done..]).zip(&src[done..]) {
            *lk = (power * l).max(LN_ZERO);
            *k = if *lk <= LN_ZERO { 0.0 } else { lk.exp() };
        }
    });
    (plane, ln_plane)
}

#[cfg(test)]
mod tests {
    use crate::belief::Belief;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::grid::Cell;
    use crate::model::HitKernel;

    #[test]
    fn repeated_readings_add_less_and_different_cells_do_not_interact() {
        let cfg = ModelConfig::default();
        let plain = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let corr = BeliefConfig { repeat_correlation: 0.3, ..BeliefConfig::default() };
        let k = HitKernel::for_belief(&cfg, &corr, 10.0).unwrap();
        assert_eq!(k.repeat_power(0), None);
        assert_eq!(super::earlier_readings(&[1, 2, 1, 3], 1, 0), 2);
        assert_eq!(super::earlier_readings(&[1, 2, 1, 3], 1, 2), 1);
        assert_eq!(super::earlier_readings(&[1, 2, 1, 3], 2, 2), 0);
        let w: Vec<f64> = (1..6).map(|m| k.repeat_power(m).unwrap()).collect();
        assert!(w.windows(2).all(|p| p[1] < p[0]) && w[0] < 0.8, "{w:?}");
        // Readings of distinct cells: exactly the plain update.
        let distinct = [[5, 5, 0], [4, 5, 3], [3, 5, 6], [3, 4, 2]];
        let (a, _) = Belief::replayed(&plain, &distinct).unwrap();
        let (b, _) = Belief::replayed(&k, &distinct).unwrap();
        assert_eq!(a.probs(), b.probs());
        // Five readings of one cell: less sure than independent ones.
        let same = [[3, 5, 6]; 5];
        let (a, _) = Belief::replayed(&plain, &same).unwrap();
        let (b, _) = Belief::replayed(&k, &same).unwrap();
        assert!(b.entropy() > a.entropy() + 0.1, "{} vs {}", b.entropy(), a.entropy());
        let total: f64 = b.probs().iter().sum();
        assert!((total - 1.0).abs() < 1e-9);
        // The power matches raising the plain law: one repeat, by hand.
        let (mut once, _) = Belief::replayed(&k, &[[3, 5, 6]]).unwrap();
        let before = once.clone();
        once.update(&k, Cell::new(3, 5), 6).unwrap();
        let t = k.repeat_power(1).unwrap();
        let lnk = k.ln_prob_plane(6);
        let mut direct: Vec<f64> = before.probs().to_vec();
        k.for_each_row(Cell::new(3, 5), |b0, w0| {
            for x in 0..11 {
                direct[b0 + x] *= (t * lnk[w0 + x]).exp();
            }
        });
        let z: f64 = direct.iter().sum();
        for (d, q) in direct.iter().zip(once.probs()) {
            assert!((d / z - q).abs() < 1e-12);
        }
    }
}
