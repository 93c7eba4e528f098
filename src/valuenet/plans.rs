//! How a value net's batches run through tract: optimised plans of fixed
//! batch sizes, per-thread run states, and a per-node profile.
//!
//! tract optimises a plan for concrete shapes. A plan with a symbolic batch
//! axis runs any batch but resolves its shapes on every run, which made the
//! FC net three times slower than fixed plans here, so every plan has a
//! fixed batch size and a batch is cut into pieces that have one:
//! - [`Batching::PowersOfTwo`]: plans of 1, 2, 4, ... built at load; 45
//!   successors run as 32 + 8 + 4 + 1.
//! - [`Batching::Exact`]: a plan for each batch size up to a largest one,
//!   built on its first use; 45 successors run as one piece (FC, up to 64),
//!   or as 16 + 16 + 13 (CNN, up to 16: its cost grows with tract's im2col
//!   buffers, sonos/tract#570). Fewer runs cost less per-run overhead.

use super::net::{ValueNet, ValueNetError};
use serde::Serialize;
use std::sync::{Arc, OnceLock};
use tract_onnx::prelude::*;

/// Largest plan [`Batching::default_for`] gives a CNN.
pub const DEFAULT_MAX_BATCH: usize = 16;
/// Largest exact plan [`Batching::default_for`] gives an FC net (five moves
/// of nine hit values: a whole depth-1 decision).
pub const DEFAULT_MAX_EXACT: usize = 64;

/// How a batch of beliefs is cut into tract runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Batching {
    /// Plans for fixed batches of 1, 2, 4, ... up to this size (rounded
    /// down to a power of two, at least 1), built at load; a batch runs as
    /// the largest pieces that fit.
    PowersOfTwo(usize),
    /// A plan for every batch size up to this one, each built on its first
    /// use (a few milliseconds); larger batches run in pieces of this size.
    Exact(usize),
    /// [`Batching::default_for`] the model's architecture.
    Auto,
}

impl Batching {
    /// The fastest measured choice for an architecture (`fc` or `cnn`).
    pub fn default_for(arch: &str) -> Self {
        if arch == "fc" { Batching::Exact(DEFAULT_MAX_EXACT) } else { Batching::Exact(DEFAULT_MAX_BATCH) }
    }

    /// The plan sizes, ascending, and how many of them to build at load,
    /// for a model of architecture `arch`.
    fn plan_sizes(self, arch: &str) -> (Vec<usize>, usize) {
        match self {
            Batching::PowersOfTwo(max) => {
                let sizes: Vec<usize> = std::iter::successors(Some(1usize), |b| b.checked_mul(2))
                    .take_while(|b| *b <= max.max(1))
                    .collect();
                let n = sizes.len();
                (sizes, n)
            }
            Batching::Exact(max) => ((1..=max.max(1)).collect(), 1),
            // `default_for` never answers `Auto`.
            Batching::Auto => Self::default_for(arch).plan_sizes(arch),
        }
    }
}

/// A model's plans: the batch sizes it runs at and, for each, the plan once
/// built.
pub(super) struct Plans {
    model: InferenceModel,
    n_flux: usize,
    side: usize,
    transforms: Vec<String>,
    /// Batch sizes, ascending; `sizes[k]` runs through `built[k]`.
    sizes: Vec<usize>,
    built: Vec<OnceLock<Arc<TypedRunnableModel>>>,
}

impl Plans {
    /// Plans for `model` of architecture `arch` (inputs `[B, n_flux, side,
    /// side]` and `[B, 1]`); builds the batch-1 plan and, for powers of
    /// two, every plan now, so a model tract cannot run is refused at load.
    pub(super) fn new(
        model: InferenceModel,
        arch: &str,
        n_flux: usize,
        side: usize,
        batching: Batching,
        transforms: &[&str],
    ) -> TractResult<Self> {
        let (sizes, eager) = batching.plan_sizes(arch);
        let built = sizes.iter().map(|_| OnceLock::new()).collect();
        let transforms = transforms.iter().map(|t| t.to_string()).collect();
        let plans = Plans { model, n_flux, side, transforms, sizes, built };
        for k in 0..eager {
            plans.plan(k)?;
        }
        Ok(plans)
    }

    /// Floats per belief.
    pub(super) fn input_len(&self) -> usize {
        self.n_flux * self.side * self.side
    }

    /// The plan index and size of the next piece of a batch with `left`
    /// beliefs to go (`left >= 1`).
    fn piece(&self, left: usize) -> (usize, usize) {
        let k = self.sizes.iter().rposition(|b| *b <= left).unwrap_or(0);
        (k, self.sizes[k])
    }

    /// Plan `k`, built on first use.
    fn plan(&self, k: usize) -> TractResult<&Arc<TypedRunnableModel>> {
        if let Some(p) = self.built[k].get() {
            return Ok(p);
        }
        let plan = self.build(self.sizes[k])?;
        // Two threads may build the same plan at once; either copy serves.
        let _ = self.built[k].set(plan);
        self.built[k].get().ok_or_else(|| anyhow::anyhow!("plan {k} was not kept"))
    }

    fn build(&self, batch: usize) -> TractResult<Arc<TypedRunnableModel>> {
        let mut m = self
            .model
            .clone()
            .with_input_fact(0, f32::fact([batch, self.n_flux, self.side, self.side]).into())?
            .with_input_fact(1, f32::fact([batch, 1]).into())?
            .into_typed()?
            .into_decluttered()?;
        for name in &self.transforms {
            let t = tract_onnx::tract_core::transform::get_transform(name)?
                .ok_or_else(|| anyhow::anyhow!("tract has no model transform `{name}`"))?;
            t.transform(&mut m)?;
        }
        // Codegen only: a second declutter would fold a layout transform's
        // axis moves straight back.
        m.optimize()?;
        m.into_runnable()
    }
}

/// Run states of one value net's plans, for one thread (tract allocates a
/// state per plain `run`); made by [`ValueNet::session`] and only used with
/// that net.
pub struct Session {
    states: Vec<Option<TypedSimpleState>>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session").field("plans", &self.states.iter().flatten().count()).finish()
    }
}

/// Time one node of a plan took, summed over a profile's runs.
#[derive(Debug, Clone, Serialize)]
pub struct NodeTime {
    /// Batch size of the plan the node belongs to.
    pub batch: usize,
    /// The node's name in the optimised plan.
    pub node: String,
    /// The operator tract runs there.
    pub op: String,
    /// Total wall time over the runs, milliseconds.
    pub total_ms: f64,
}

fn run_err(e: anyhow::Error) -> ValueNetError {
    ValueNetError::Run(e.to_string())
}

impl Session {
    pub(super) fn new(plans: &Plans) -> Self {
        Session { states: plans.sizes.iter().map(|_| None).collect() }
    }

    /// See [`ValueNet::values`]; `net` is the net that made this session.
    pub fn values(
        &mut self,
        net: &ValueNet,
        beliefs: &[f32],
        steps: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<(), ValueNetError> {
        out.clear();
        self.each_piece(net, beliefs, steps, |state, inputs, b| {
            let res = state.run(inputs)?;
            let view = res[0].try_as_plain_ram()?;
            let v = view.as_slice::<f32>()?;
            if v.len() != b {
                anyhow::bail!("output of {} values for a batch of {b}", v.len());
            }
            out.extend(v.iter().map(|x| x.max(0.0)));
            Ok(())
        })
    }

    /// Runs [`Session::values`]' cut of `steps.len()` beliefs `repeats`
    /// times, timing every node of every plan used, in plan order: where
    /// tract spends a decision's time (`plumepilot netbench --profile`).
    pub fn profile(
        &mut self,
        net: &ValueNet,
        beliefs: &[f32],
        steps: &[f32],
        repeats: usize,
    ) -> Result<Vec<NodeTime>, ValueNetError> {
        let mut times: Vec<NodeTime> = Vec::new();
        for _ in 0..repeats.max(1) {
            self.each_piece(net, beliefs, steps, |state, inputs, b| {
                let mut spent = Vec::new();
                state.run_plan_with_eval(inputs, |ctx, op_state, node, inputs| {
                    let t0 = std::time::Instant::now();
                    let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, inputs);
                    spent.push((
                        node.name.clone(),
                        node.op().name().to_string(),
                        t0.elapsed().as_secs_f64() * 1e3,
                    ));
                    out
                })?;
                for (node, op, ms) in spent {
                    match times.iter_mut().find(|t| t.batch == b && t.node == node) {
                        Some(t) => t.total_ms += ms,
                        None => times.push(NodeTime { batch: b, node, op, total_ms: ms }),
                    }
                }
                Ok(())
            })?;
        }
        Ok(times)
    }

    /// Cuts the batch into pieces and hands each piece's inputs, with its
    /// plan's state, to `f`.
    fn each_piece(
        &mut self,
        net: &ValueNet,
        beliefs: &[f32],
        steps: &[f32],
        mut f: impl FnMut(&mut TypedSimpleState, TVec<TValue>, usize) -> TractResult<()>,
    ) -> Result<(), ValueNetError> {
        let plans = net.plans();
        let len = plans.input_len();
        if beliefs.len() != steps.len() * len {
            return Err(ValueNetError::Run(format!(
                "{} floats for {} beliefs of {len}",
                beliefs.len(),
                steps.len()
            )));
        }
        let mut start = 0;
        while start < steps.len() {
            let (k, b) = plans.piece(steps.len() - start);
            let state = match &mut self.states[k] {
                Some(s) => s,
                empty => empty.insert(plans.plan(k).and_then(|p| p.spawn()).map_err(run_err)?),
            };
            let x = Tensor::from_shape(
                &[b, plans.n_flux, plans.side, plans.side],
                &beliefs[start * len..(start + b) * len],
            )
            .map_err(run_err)?;
            let t = Tensor::from_shape(&[b, 1], &steps[start..start + b]).map_err(run_err)?;
            f(state, tvec!(x.into_tvalue(), t.into_tvalue()), b).map_err(run_err)?;
            start += b;
        }
        Ok(())
    }
}
