//! A coarser belief to plan on: the sub-cell source positions summed out.
//!
//! With `source_hypotheses = K > 1` every cell holds `K x K` source
//! positions, each with its own hit law, and a planner's pass over the
//! belief costs `K²` times the cell-averaged belief's. What a move is worth
//! while the source is still anywhere depends on the cell, not on where in
//! it: a planner can weigh the moves on the belief with the sub-cells
//! summed into their cell, under the cell-averaged laws, at a `K²`-th of the
//! cost. The update itself stays on the fine belief; only the decision is
//! approximated ([`crate::policy::Coarse`] decides when).

use super::Belief;
use crate::config::{BeliefConfig, BeliefKind, ModelConfig};
use crate::model::kernel::{KernelError, LN_ZERO};
use crate::model::{Atmosphere, HitKernel};

/// The cell-averaged kernel of a belief with sub-cell source hypotheses,
/// and which of its planes each fine plane sums into.
#[derive(Debug, Clone)]
pub struct Coarsening {
    kernel: HitKernel,
    /// `plane[fine plane]`: the coarse plane it sums into.
    plane: Vec<usize>,
    /// What it was made from, to refit it to another fine kernel.
    model: ModelConfig,
    belief: BeliefConfig,
    /// The fine kernel's atmospheres (wind factors move with a measured
    /// wind) and cell side.
    fine: Vec<Atmosphere>,
    cell_m: f64,
}

/// The atmosphere less its sub-cell offset and prior: what the coarse
/// belief keeps apart.
fn key(a: &Atmosphere) -> [u64; 3] {
    [a.wind_factor.to_bits(), a.zero_p.to_bits(), a.meander_deg.to_bits()]
}

impl Coarsening {
    /// The coarsening of `fine` (the kernel of `belief` on `cfg`), or `None`
    /// where there is nothing to sum out (a paper belief, or one source
    /// position per cell). The wind factors are `fine`'s own (a kernel
    /// rebuilt for a measured wind scales them).
    pub fn of(
        cfg: &ModelConfig,
        belief: &BeliefConfig,
        fine: &HitKernel,
    ) -> Result<Option<Self>, KernelError> {
        let atm = fine.atmospheres();
        let winds = belief.wind_factors.len();
        if belief.kind != BeliefKind::Field
            || belief.source_hypotheses <= 1
            || winds == 0
            || !atm.len().is_multiple_of(winds)
        {
            return Ok(None);
        }
        let stride = atm.len() / winds;
        let wind_factors = (0..winds).map(|w| atm[w * stride].wind_factor).collect();
        let cells = BeliefConfig { source_hypotheses: 1, wind_factors, ..belief.clone() };
        let kernel = HitKernel::for_belief(cfg, &cells, fine.cell_m())?;
        let keys: Vec<_> = kernel.atmospheres().iter().map(key).collect();
        let nf = fine.n_flux();
        let mut plane = Vec::with_capacity(fine.n_planes());
        for a in fine.atmospheres() {
            let Some(c) = keys.iter().position(|k| *k == key(a)) else { return Ok(None) };
            plane.extend((0..nf).map(|f| c * nf + f));
        }
        Ok(Some(Coarsening {
            kernel,
            plane,
            model: cfg.clone(),
            belief: belief.clone(),
            fine: atm.to_vec(),
            cell_m: fine.cell_m(),
        }))
    }

    /// Whether this coarsening was made for `fine` (the same atmospheres,
    /// grid and cell).
    pub fn fits(&self, fine: &HitKernel) -> bool {
        fine.atmospheres() == self.fine.as_slice()
            && fine.grid_size() == self.kernel.grid_size()
            && fine.cell_m() == self.cell_m
            && fine.n_flux() == self.kernel.n_flux()
    }

    /// The same coarsening made for `fine` (a kernel rebuilt for a measured
    /// wind); `None` where `fine` has nothing to sum out.
    pub fn refit(&self, fine: &HitKernel) -> Result<Option<Self>, KernelError> {
        let model = ModelConfig { grid_size: fine.grid_size(), ..self.model.clone() };
        Coarsening::of(&model, &self.belief, fine)
    }

    /// The entropy of the sub-cell positions while they are uniform
    /// (nats, `ln K²`).
    pub fn sub_cell_nats(&self) -> f64 {
        (self.plane.len() as f64 / self.kernel.n_planes() as f64).ln()
    }

    /// The cell-averaged kernel the coarse belief is planned on.
    pub fn kernel(&self) -> &HitKernel {
        &self.kernel
    }

    /// Writes `fine` with its sub-cells summed into their cells to `out`
    /// (a belief over [`Coarsening::kernel`]'s hypotheses, reused between
    /// calls), and returns the joint entropy the sum left out (nats, the
    /// fine belief's less the coarse one's: the sub-cell positions').
    pub fn coarsen_into(&self, fine: &Belief, out: &mut Belief) -> f64 {
        let n2 = fine.n * fine.n;
        out.n = fine.n;
        out.fluxes.clone_from(&fine.fluxes);
        out.planes = self.kernel.n_planes();
        out.p.clear();
        out.p.resize(out.planes * n2, 0.0);
        for (plane, chunk) in fine.p.chunks_exact(n2).enumerate() {
            let to = self.plane[plane] * n2;
            for (o, q) in out.p[to..to + n2].iter_mut().zip(chunk) {
                *o += q;
            }
        }
        out.ln_p.clear();
        out.ln_p.extend(out.p.iter().map(|&q| if q > 0.0 { q.ln() } else { LN_ZERO }));
        out.row_mass.clear();
        out.row_mass.extend(out.p.chunks_exact(fine.n).map(|r| r.iter().sum::<f64>()));
        // The logarithms are at hand: no second pass of ln.
        out.entropy = (-out.p.iter().zip(&out.ln_p).map(|(q, l)| q * l).sum::<f64>()).max(0.0);
        out.visits.clone_from(&fine.visits);
        (fine.entropy - out.entropy).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    #[test]
    fn the_coarse_belief_keeps_every_cells_mass_and_law() {
        let cfg = ModelConfig::default();
        let bc = BeliefConfig::default();
        let fine = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        let plan = Coarsening::of(&cfg, &bc, &fine).unwrap().unwrap();
        assert_eq!(plan.kernel().n_planes() * 16, fine.n_planes());
        let (belief, _) = Belief::replayed(&fine, &[[5, 5, 0], [4, 5, 1], [4, 6, 0]]).unwrap();
        let mut coarse = Belief::uniform(plan.kernel());
        let left_out = plan.coarsen_into(&belief, &mut coarse);
        let (a, b) = (belief.marginal_cell(), coarse.marginal_cell());
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-12, "{x} against {y}");
        }
        assert!((coarse.probs().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // The sub-cells are still near uniform: they hold about ln 16 nats.
        assert!((left_out - 16f64.ln()).abs() < 0.1, "{left_out}");
        // Far from the readings a cell's sub-cell positions are alike, so
        // the coarse predictive law is the fine one's to a few parts in 1e3.
        let (mut pf, mut pc) = (vec![0.0; fine.n_hits()], vec![0.0; fine.n_hits()]);
        belief.predictive(&fine, Cell::new(4, 7), &mut pf);
        coarse.predictive(plan.kernel(), Cell::new(4, 7), &mut pc);
        for (x, y) in pf.iter().zip(&pc) {
            assert!((x - y).abs() < 5e-3, "{pf:?} against {pc:?}");
        }
    }

    #[test]
    fn a_belief_without_sub_cells_has_no_coarsening() {
        let cfg = ModelConfig::default();
        let bc = BeliefConfig::cell();
        let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        assert!(Coarsening::of(&cfg, &bc, &k).unwrap().is_none());
        let paper = BeliefConfig { kind: BeliefKind::Paper, ..BeliefConfig::default() };
        let k = HitKernel::for_belief(&cfg, &paper, 10.0).unwrap();
        assert!(Coarsening::of(&cfg, &paper, &k).unwrap().is_none());
    }

    #[test]
    fn a_coarsening_refits_to_a_kernel_of_another_wind() {
        let cfg = ModelConfig::default();
        let bc = BeliefConfig::default();
        let fine = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        let plan = Coarsening::of(&cfg, &bc, &fine).unwrap().unwrap();
        assert!(plan.fits(&fine));
        assert!((plan.sub_cell_nats() - 16f64.ln()).abs() < 1e-12);
        let windy = BeliefConfig { wind_factors: bc.wind_factors.iter().map(|w| w * 1.3).collect(), ..bc };
        let other = HitKernel::for_belief(&cfg, &windy, 10.0).unwrap();
        assert!(!plan.fits(&other));
        let refit = plan.refit(&other).unwrap().unwrap();
        assert!(refit.fits(&other));
        let cells =
            HitKernel::for_belief(&cfg, &BeliefConfig { source_hypotheses: 1, ..windy }, 10.0).unwrap();
        assert_eq!(refit.kernel().atmospheres(), cells.atmospheres());
    }
}
