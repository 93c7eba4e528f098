//! Planning on the coarse belief ([`crate::belief::Coarsening`]): the
//! survey's belief with its sub-cell source positions summed out, while
//! they do not yet matter to where the drone should go.

use super::{DecisionContext, Policy, PolicyError};
use crate::belief::{Belief, Coarsening};
use crate::grid::Action;
use std::sync::Arc;

/// The default of [`Coarse`]'s switch (`[survey] coarse_plan`): plan on
/// the coarse belief while its sub-cell positions hold at least this
/// fraction of their uniform entropy `ln K²`. Measured on recorded 11 x 11
/// and 41 x 41 flights (docs/results.md, "Planning on cells").
pub const COARSE_PLAN: f64 = 0.94;

/// Decides with `inner` on the coarse belief while the sub-cell positions
/// are near uniform (their entropy at least `above * ln K²`), and on the
/// survey's own belief after.
pub struct Coarse {
    inner: Box<dyn Policy>,
    plan: Option<Arc<Coarsening>>,
    above: f64,
    belief: Option<Belief>,
    /// Decisions made on cells so far.
    on_cells: usize,
}

impl Coarse {
    /// `inner`, planning on `plan`'s coarse belief while the sub-cell
    /// positions hold at least `above * ln K²` nats (0 = always; above 1 =
    /// never).
    pub fn new(inner: Box<dyn Policy>, plan: Arc<Coarsening>, above: f64) -> Self {
        Coarse { inner, plan: Some(plan), above, belief: None, on_cells: 0 }
    }

    /// The coarsening for `ctx`'s kernel: the one held, refitted once to a
    /// kernel of another wind (after the wind is measured), or none.
    fn plan_for(&mut self, ctx: &DecisionContext<'_>) -> Option<Arc<Coarsening>> {
        let plan = self.plan.as_ref()?;
        if !plan.fits(ctx.kernel) {
            self.plan = match plan.refit(ctx.kernel) {
                Ok(refit) => refit.map(Arc::new),
                Err(e) => {
                    tracing::warn!("planning on the whole belief: no cell kernel for this wind ({e})");
                    None
                }
            };
            self.belief = None;
        }
        self.plan.clone()
    }
}

impl Policy for Coarse {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Result<Action, PolicyError> {
        let Some(plan) = self.plan_for(ctx) else { return self.inner.decide(ctx) };
        let coarse = self.belief.get_or_insert_with(|| Belief::uniform(plan.kernel()));
        let left_out = plan.coarsen_into(ctx.belief, coarse);
        if left_out < self.above * plan.sub_cell_nats() {
            return self.inner.decide(ctx);
        }
        self.on_cells += 1;
        self.inner.decide(&DecisionContext {
            kernel: plan.kernel(),
            belief: coarse,
            entropy_offset_nats: ctx.entropy_offset_nats + left_out,
            ..*ctx
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::grid::Cell;
    use crate::model::HitKernel;
    use crate::policy::{Infotaxis, StopNetPolicy, expected_entropies};
    use crate::valuenet::StopNet;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    /// The values of each allowed move under the survey's whole belief.
    type Judge<'j> = &'j mut dyn FnMut(&DecisionContext<'_>) -> Vec<(Action, f64)>;

    /// Flies `fine` for `steps` readings drawn from the kernel's own law
    /// (source in `src`, flux index 2); returns the largest regret of the
    /// moves `coarse` makes on the way (`judge`'s value of its move less
    /// the best) and how many of its decisions were on cells.
    fn fly(
        n: usize,
        steps: usize,
        fine: &mut dyn Policy,
        coarse: &mut Coarse,
        src: Cell,
        judge: Judge<'_>,
    ) -> (f64, usize) {
        let cfg = ModelConfig { grid_size: n, ..ModelConfig::default() };
        let k = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let mut rng = Pcg64::seed_from_u64(11);
        let mut belief = Belief::uniform(&k);
        let mut cell = Cell::new(n / 2, n / 2);
        let mut worst: f64 = 0.0;
        for t in 0..steps {
            let (di, dj) = (cell.i as isize - src.i as isize, cell.j as isize - src.j as isize);
            let u: f64 = rng.random();
            let (mut h, mut acc) = (0, 0.0);
            while h + 1 < k.n_hits() && {
                acc += k.prob(h, 2, di, dj);
                acc < u
            } {
                h += 1;
            }
            belief.update(&k, cell, h).unwrap();
            let ctx = DecisionContext::new(&k, &belief, cell, 100 - t);
            let c = coarse.decide(&ctx).unwrap();
            let values = judge(&ctx);
            let best = values.iter().map(|v| v.1).fold(f64::INFINITY, f64::min);
            let got = values.iter().find(|v| v.0 == c).map_or(f64::INFINITY, |v| v.1);
            worst = worst.max(got - best);
            let a = fine.decide(&ctx).unwrap();
            cell = cell.step(a, n).unwrap_or(cell);
        }
        (worst, coarse.on_cells)
    }

    fn plan(n: usize) -> Arc<Coarsening> {
        let cfg = ModelConfig { grid_size: n, ..ModelConfig::default() };
        let bc = BeliefConfig::default();
        let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        Arc::new(Coarsening::of(&cfg, &bc, &k).unwrap().unwrap())
    }

    #[test]
    fn infotaxis_on_cells_moves_as_on_the_whole_belief() {
        let mut coarse = Coarse::new(Box::new(Infotaxis::default()), plan(11), COARSE_PLAN);
        let mut judge = |ctx: &DecisionContext<'_>| {
            let e = expected_entropies(ctx.kernel, ctx.belief, ctx.cell);
            Action::ALL.iter().zip(e).filter_map(|(a, v)| v.map(|v| (*a, v))).collect()
        };
        let (worst, on_cells) =
            fly(11, 60, &mut Infotaxis::default(), &mut coarse, Cell::new(3, 8), &mut judge);
        assert!(worst < 0.01, "a move on cells {worst} nats worse than the best");
        // Early on cells; once the readings place the source within its
        // cell, on the whole belief.
        assert!((5..55).contains(&on_cells), "{on_cells} of 60 decisions on cells");
    }

    #[test]
    fn the_stop_net_on_cells_moves_as_on_the_whole_belief() {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/stop-summary.onnx");
        let cfg = ModelConfig::default();
        let bc = BeliefConfig::default();
        let k = HitKernel::for_belief(&cfg, &bc, 10.0).unwrap();
        let net = Arc::new(StopNet::load_for(&file, &cfg, &bc, &k).unwrap());
        let mut coarse = Coarse::new(Box::new(StopNetPolicy::new(net.clone(), 1e-9)), plan(11), COARSE_PLAN);
        let mut whole = StopNetPolicy::new(net.clone(), 1e-9);
        let mut judge = |ctx: &DecisionContext<'_>| whole.action_values(ctx).unwrap();
        let (worst, on_cells) =
            fly(11, 40, &mut StopNetPolicy::new(net, 1e-9), &mut coarse, Cell::new(3, 8), &mut judge);
        assert!(worst < 0.05, "a move on cells {worst} moves worse than the best");
        assert!(on_cells >= 5, "{on_cells} of 40 decisions on cells");
    }

    #[test]
    fn always_on_cells_is_the_policy_on_the_coarse_belief() {
        let p = plan(11);
        let fine = HitKernel::for_belief(&ModelConfig::default(), &BeliefConfig::default(), 10.0).unwrap();
        let (belief, cell) = Belief::replayed(&fine, &[[5, 5, 0], [4, 5, 2], [4, 6, 1]]).unwrap();
        let mut coarse = Belief::uniform(p.kernel());
        p.coarsen_into(&belief, &mut coarse);
        let want = Infotaxis::default().decide(&DecisionContext::new(p.kernel(), &coarse, cell, 9)).unwrap();
        let mut always = Coarse::new(Box::new(Infotaxis::default()), p, 0.0);
        let ctx = DecisionContext::new(&fine, &belief, cell, 9);
        assert_eq!(always.decide(&ctx).unwrap(), want);
        assert_eq!(always.on_cells, 1);
    }
}
