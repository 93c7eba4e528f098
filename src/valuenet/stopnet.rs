//! The stop-rule value net: a net (fully convolutional, or a summary of the
//! belief's entropies, [`STOP_ARCHS`]) that estimates what the rest of a
//! survey will cost under the stop rule (moves still to fly,
//! plus a cost for ending sure and wrong or out of budget), from the
//! position belief as the drone sees it, on any grid size.
//!
//! Its input is `maps [B, 6, S, S]`, `S = 2N - 1` for the running grid's
//! `N`, centred on the cell the drone decided in (window `(a, b)` is cell
//! `(i + a - (N-1), j + b - (N-1))` of a centre `(i, j)`): the belief after
//! the move and its reading, in the window of the cell the move was chosen
//! from, so that the five moves of one decision share one window and differ
//! only in what they would teach and where they lead:
//! 0. the cell's posterior mass (flux, atmosphere and sub-cell summed out)
//!    times [`StopObjective::mass_scale`], 0 off the grid;
//! 1. 1 on the grid, 0 off it;
//! 2. the stop rule's statistic, the mass within `radius_m` of the
//!    estimate, everywhere;
//! 3. the moves left in the budget over [`StopObjective::steps_scale`];
//! 4. 1 at the drone's cell after the move, 0 elsewhere;
//! 5. the belief's joint entropy (source, flux and atmosphere; nats) over
//!    [`StopObjective::entropy_scale`], everywhere: what infotaxis
//!    minimises, which the cell mass alone does not show.
//!
//! Its output is `value [B]`, in moves. The net is checked against the
//! configuration it was trained for at its own grid size (the laws per
//! offset do not depend on the grid's extent), so one file serves 11 x 11,
//! 21 x 21 and 41 x 41 surveys.

use super::layout::{Layout, belief_features_in};
pub use super::layout::{NetState, belief_features, features_into};
use super::net::{META_FORMAT, ValueNetError};
use super::signature::Signature;
use crate::belief::Belief;
use crate::config::{BeliefConfig, ModelConfig};
use crate::grid::Cell;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use tract_onnx::prelude::*;

/// Input channels of a stop-rule net.
pub const STOP_CHANNELS: usize = 6;
/// The architecture names a stop-rule net's metadata may carry: `fcn`
/// (convolutions of the maps) or `summary` (an MLP of belief statistics
/// the graph computes from the maps); both read the same input.
pub const STOP_ARCHS: [&str; 2] = ["fcn", "summary"];
/// Largest batch one plan runs (a depth-1 decision of five moves and
/// their hit values fits).
pub const MAX_BATCH: usize = 64;
/// Relative difference above which tract's check values refuse the file.
pub const STOP_CHECK_TOLERANCE: f64 = 1e-3;
/// Relative difference within which a summary net's values in the grid
/// layout count as its values in the centred one (sums of `f32` in
/// another order).
pub const GRID_LAYOUT_TOLERANCE: f64 = 1e-5;

/// What the net's value counts, and how its inputs are scaled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopObjective {
    /// Cost of one move.
    pub move_cost: f64,
    /// Cost of ending sure and wrong.
    pub wrong_cost: f64,
    /// Cost of running out of budget without a sure answer.
    pub unsure_cost: f64,
    /// Channel 0 is the cell mass times this.
    pub mass_scale: f64,
    /// Channel 3 is the moves left over this.
    pub steps_scale: f64,
    /// The stop rule's radius, metres (channel 2's statistic).
    pub radius_m: f64,
    /// Channel 5 is the joint entropy (nats) over this.
    #[serde(default = "default_entropy_scale")]
    pub entropy_scale: f64,
}

fn default_entropy_scale() -> f64 {
    10.0
}

impl Default for StopObjective {
    fn default() -> Self {
        StopObjective {
            move_cost: 1.0,
            wrong_cost: 300.0,
            unsure_cost: 100.0,
            mass_scale: 100.0,
            steps_scale: 150.0,
            radius_m: 5.0,
            entropy_scale: default_entropy_scale(),
        }
    }
}

impl StopObjective {
    /// The cost of an episode's end: 0 sure and right, [`Self::wrong_cost`]
    /// sure and wrong, [`Self::unsure_cost`] out of budget.
    pub fn end_cost(&self, sure: bool, right: bool) -> f64 {
        match (sure, right) {
            (true, true) => 0.0,
            (true, false) => self.wrong_cost,
            (false, _) => self.unsure_cost,
        }
    }
}

/// One value the trainer computed, on a belief anyone can rebuild.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StopCheck {
    /// `[i, j, hits]` observations from the uniform prior, at the net's
    /// training grid.
    pub observations: Vec<[usize; 3]>,
    /// Moves left in the budget after the last observation.
    pub steps_left: usize,
    /// The trainer's value.
    pub value: f64,
}

/// The metadata a stop-rule net carries (`metadata_props["plumepilot"]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StopMeta {
    /// Metadata format version.
    pub format: u32,
    /// The configuration it was trained for, at its training grid.
    pub signature: Signature,
    /// The belief it was trained on (`[belief]`).
    pub belief: BeliefConfig,
    /// `arch` (one of [`STOP_ARCHS`]), layers, parameters.
    pub architecture: serde_json::Value,
    /// The objective and input scales.
    pub stop_objective: StopObjective,
    /// How it was trained.
    #[serde(default)]
    pub training: serde_json::Value,
    /// Results recorded at export.
    #[serde(default)]
    pub results: serde_json::Value,
    /// Check values for [`StopNet::self_check`].
    #[serde(default)]
    pub check: Vec<StopCheck>,
}

/// The cell a walk's last move was chosen from: its last observation but
/// one (the last itself for a single observation).
pub fn centre_of(observations: &[[usize; 3]]) -> Option<Cell> {
    let k = observations.len().checked_sub(2).or(observations.len().checked_sub(1))?;
    observations.get(k).map(|o| Cell::new(o[0], o[1]))
}

/// The `[belief]` settings in which `model` (the net's) and `running`
/// differ, as `belief.KEY: model X, running Y`; the infotaxis objective
/// is not the net's concern.
fn belief_differences(model: &BeliefConfig, running: &BeliefConfig) -> Vec<String> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(model), serde_json::to_value(running))
    else {
        return vec!["belief: unreadable".into()];
    };
    a.iter()
        .filter(|(k, v)| k.as_str() != "objective" && b.get(k.as_str()) != Some(v))
        .map(|(k, v)| {
            format!(
                "belief.{k}: model {v}, running {}",
                b.get(k.as_str()).unwrap_or(&serde_json::Value::Null)
            )
        })
        .collect()
}

fn proto_and_meta(path: &Path) -> Result<(tract_onnx::pb::ModelProto, StopMeta), ValueNetError> {
    let proto = tract_onnx::onnx()
        .proto_model_for_path(path)
        .map_err(|e| ValueNetError::Load { path: path.into(), message: e.to_string() })?;
    let meta: StopMeta = super::net::meta_of(path, &proto)?;
    if meta.format != META_FORMAT {
        return Err(ValueNetError::Metadata {
            path: path.into(),
            message: format!("metadata format {}, this build reads {META_FORMAT}", meta.format),
        });
    }
    Ok((proto, meta))
}

/// The metadata of the stop-rule net at `path`, without building it (for
/// example to fly it on the belief it names).
pub fn read_stop_meta(path: &Path) -> Result<StopMeta, ValueNetError> {
    proto_and_meta(path).map(|(_, meta)| meta)
}

/// A loaded stop-rule net, with plans for the running grid.
pub struct StopNet {
    meta: StopMeta,
    path: PathBuf,
    model: InferenceModel,
    /// The input's layout, and the running grid's cells per side.
    layout: Layout,
    n: usize,
    plans: Vec<OnceLock<Arc<TypedRunnableModel>>>,
}

impl std::fmt::Debug for StopNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StopNet")
            .field("path", &self.path)
            .field("layout", &self.layout)
            .field("n", &self.n)
            .finish()
    }
}

/// A plan slot for every batch size, none built yet.
fn no_plans() -> Vec<OnceLock<Arc<TypedRunnableModel>>> {
    (0..MAX_BATCH).map(|_| OnceLock::new()).collect()
}

fn run_err(e: impl std::fmt::Display) -> ValueNetError {
    ValueNetError::Run(e.to_string())
}

/// Whether the file at `path` is a stop-rule net (its metadata's
/// architecture is one of [`STOP_ARCHS`]).
pub fn is_stop_net(path: &Path) -> bool {
    super::read_meta(path).is_ok_and(|m| STOP_ARCHS.contains(&m.arch()))
}

impl StopNet {
    /// Loads `path` for the running configuration (`cfg`, `belief` and its
    /// `kernel`): refuses a file whose configuration, rebuilt at the net's
    /// training grid, differs from the one it records, whose inputs are not
    /// `maps [B, 6, S, S]`, or whose values under tract differ from the
    /// trainer's.
    pub fn load_for(
        path: &Path,
        cfg: &ModelConfig,
        belief: &BeliefConfig,
        kernel: &HitKernel,
    ) -> Result<Self, ValueNetError> {
        let meta_err = |m: String| ValueNetError::Metadata { path: path.into(), message: m };
        let (proto, meta) = proto_and_meta(path)?;
        let trained = meta.signature.grid_size;
        let at_trained = ModelConfig { grid_size: trained, start_cell: None, ..cfg.clone() };
        // On the net's own grid the running kernel is the one to check.
        let own;
        let train_kernel = if kernel.grid_size() == trained {
            kernel
        } else {
            own = HitKernel::for_belief(&at_trained, belief, kernel.cell_m()).map_err(|e| {
                meta_err(format!("the running configuration at the net's grid {trained}: {e}"))
            })?;
            &own
        };
        let mut running = Signature::of(&at_trained, train_kernel);
        // The budget is an input: the planners' horizon is not the net's.
        running.steps = meta.signature.steps;
        let mut differences = meta.signature.differences(&running);
        differences.extend(belief_differences(&meta.belief, belief));
        if !differences.is_empty() {
            return Err(ValueNetError::Mismatch { path: path.into(), differences });
        }
        let inputs = proto.graph.as_ref().map(|g| g.input.as_slice()).unwrap_or_default();
        let dims: Vec<Vec<Option<usize>>> = inputs.iter().map(super::net::input_dims).collect();
        let fits = inputs.len() == 1
            && inputs[0].name == "maps"
            && dims[0].len() == 4
            && dims[0][1] == Some(STOP_CHANNELS);
        if !fits {
            let found: Vec<String> =
                inputs.iter().zip(&dims).map(|(i, d)| format!("{} {d:?}", i.name)).collect();
            return Err(ValueNetError::Shape {
                path: path.into(),
                input: found.join(", "),
                found: format!("{} inputs", inputs.len()),
                expected: format!("one input `maps` of [batch, {STOP_CHANNELS}, side, side]"),
            });
        }
        let model = std::panic::catch_unwind(|| tract_onnx::onnx().model_for_proto_model(&proto))
            .map_err(|_| meta_err("tract failed on this graph (a panic, caught)".into()))?
            .map_err(|e| ValueNetError::Load { path: path.into(), message: e.to_string() })?;
        let mut net = StopNet {
            meta,
            path: path.into(),
            model,
            layout: Layout::Centred,
            n: kernel.grid_size(),
            plans: no_plans(),
        };
        let (err, grid_agrees) = net.check(train_kernel, true)?;
        if err > STOP_CHECK_TOLERANCE {
            return Err(meta_err(format!(
                "tract's values differ from the trainer's by {err:.2e} (relative), more than {STOP_CHECK_TOLERANCE:e}"
            )));
        }
        // A summary net plans on the grid layout where its check points
        // prove it reads the same value from it.
        if grid_agrees {
            net.layout = Layout::Grid;
            net.plans = no_plans();
        }
        // The running grid's plan is built now: a graph tract cannot run
        // at this size is refused at start-up, not at the first decision.
        net.plan(1)?;
        Ok(net)
    }

    /// The metadata.
    pub fn meta(&self) -> &StopMeta {
        &self.meta
    }

    /// Whether the net reads the stop statistic (channel 2). A `summary`
    /// net does not (its load proves it on the check points), so its
    /// planner need not compute the statistic of every leaf and leaves the
    /// channel at 0.
    pub fn reads_stop_statistic(&self) -> bool {
        self.meta.architecture.get("arch").and_then(|a| a.as_str()) != Some("summary")
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The objective and input scales.
    pub fn objective(&self) -> &StopObjective {
        &self.meta.stop_objective
    }

    /// Floats per belief state on the running grid.
    pub fn input_len(&self) -> usize {
        STOP_CHANNELS * self.side() * self.side()
    }

    /// The maps' cells per side on the running grid.
    fn side(&self) -> usize {
        self.layout.side(self.n)
    }

    /// The layout [`Self::values`] reads ([`crate::valuenet::layout`]).
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Appends the input of one belief state to `out` in this net's
    /// layout.
    pub fn write_input(&self, x: &NetState<'_>, out: &mut Vec<f32>) {
        self.layout.write(x, self.objective(), out);
    }

    /// The input of `belief` in this net's layout, appended to `out`, as
    /// [`belief_features`] writes it; returns the stop statistic.
    pub fn belief_input(
        &self,
        kernel: &HitKernel,
        belief: &Belief,
        cells: (Cell, Cell),
        steps_left: usize,
        out: &mut Vec<f32>,
    ) -> f64 {
        belief_features_in(self.layout, kernel, belief, cells, steps_left, self.objective(), out)
    }

    /// This net read in `layout` instead (the grid layout only where
    /// [`Self::layout`] is already the grid's: a summary net proved on its
    /// check points; the centred one always).
    pub fn in_layout(mut self, layout: Layout) -> Self {
        if layout == Layout::Centred && self.layout != layout {
            self.layout = layout;
            self.plans = no_plans();
        }
        self
    }

    fn build(&self, batch: usize, side: usize) -> Result<Arc<TypedRunnableModel>, ValueNetError> {
        let fact = f32::fact([batch, STOP_CHANNELS, side, side]);
        let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.model
                .clone()
                .with_input_fact(0, fact.into())?
                .into_typed()?
                .into_optimized()?
                .into_runnable()
        }));
        match built {
            Ok(r) => r.map_err(run_err),
            Err(_) => Err(run_err(format!("tract failed to plan side {side} (a panic, caught)"))),
        }
    }

    fn plan(&self, batch: usize) -> Result<&Arc<TypedRunnableModel>, ValueNetError> {
        let slot = &self.plans[batch - 1];
        if let Some(p) = slot.get() {
            return Ok(p);
        }
        let plan = self.build(batch, self.side())?;
        let _ = slot.set(plan);
        slot.get().ok_or_else(|| run_err("plan was not kept"))
    }

    fn run(
        plan: &Arc<TypedRunnableModel>,
        x: &[f32],
        shape: [usize; 4],
        out: &mut Vec<f32>,
    ) -> Result<(), ValueNetError> {
        let t = Tensor::from_shape(&shape, x).map_err(run_err)?;
        let mut state = plan.spawn().map_err(run_err)?;
        let res = state.run(tvec!(t.into_tvalue())).map_err(run_err)?;
        let view = res[0].try_as_plain_ram().map_err(run_err)?;
        let v = view.as_slice::<f32>().map_err(run_err)?;
        if v.len() != shape[0] {
            return Err(run_err(format!("output of {} values for a batch of {}", v.len(), shape[0])));
        }
        out.extend_from_slice(v);
        Ok(())
    }

    /// The values of the belief states in `maps` (each
    /// [`Self::input_len`] floats, as [`Self::write_input`] lays them out
    /// on the running grid), in moves, written to `out`.
    pub fn values(&self, maps: &[f32], out: &mut Vec<f32>) -> Result<(), ValueNetError> {
        out.clear();
        let len = self.input_len();
        if !maps.len().is_multiple_of(len) {
            return Err(run_err(format!("{} floats are not whole inputs of {len}", maps.len())));
        }
        for chunk in maps.chunks(len * MAX_BATCH) {
            let b = chunk.len() / len;
            let side = self.side();
            Self::run(self.plan(b)?, chunk, [b, STOP_CHANNELS, side, side], out)?;
        }
        Ok(())
    }

    /// Replays the check points on `kernel` (the running configuration at
    /// the net's training grid) and returns the largest relative difference
    /// from the trainer's values.
    pub fn self_check(&self, kernel: &HitKernel) -> Result<f64, ValueNetError> {
        self.check(kernel, false).map(|(worst, _)| worst)
    }

    /// [`Self::self_check`], and with `grid` whether a summary net gives
    /// every check point the same value (within [`GRID_LAYOUT_TOLERANCE`],
    /// relative) from the grid layout as from the centred one (false
    /// without `grid`).
    fn check(&self, kernel: &HitKernel, grid: bool) -> Result<(f64, bool), ValueNetError> {
        if self.meta.check.is_empty() {
            return Ok((0.0, false));
        }
        let n = kernel.grid_size();
        let side = Layout::Centred.side(n);
        // The running grid's own plan when the check is on it.
        let plan = if side == self.side() { Arc::clone(self.plan(1)?) } else { self.build(1, side)? };
        let summary = !self.reads_stop_statistic();
        let grid_plan = if summary && grid { Some(self.build(1, Layout::Grid.side(n))?) } else { None };
        let mut grid_agrees = grid_plan.is_some();
        let mut worst = 0.0f64;
        let (mut x, mut out) = (Vec::new(), Vec::new());
        for c in &self.meta.check {
            let (belief, cell) = Belief::replayed(kernel, &c.observations)
                .map_err(|e| run_err(format!("check point: {e}")))?;
            x.clear();
            out.clear();
            let centre = centre_of(&c.observations).unwrap_or(cell);
            belief_features(kernel, &belief, (centre, cell), c.steps_left, self.objective(), &mut x);
            Self::run(&plan, &x, [1, STOP_CHANNELS, side, side], &mut out)?;
            if summary {
                // The same input without the statistic must give the same value.
                let plane = side * side;
                x.extend_from_within(..);
                x[STOP_CHANNELS * plane + 2 * plane..STOP_CHANNELS * plane + 3 * plane].fill(0.0);
                Self::run(&plan, &x[STOP_CHANNELS * plane..], [1, STOP_CHANNELS, side, side], &mut out)?;
                let (with, without) = (f64::from(out[0]), f64::from(out[1]));
                if (with - without).abs() > STOP_CHECK_TOLERANCE * with.abs().max(1.0) {
                    return Err(ValueNetError::Metadata {
                        path: self.path.clone(),
                        message: format!(
                            "a summary net must not read the stop statistic (channel 2): {with} with it, {without} without"
                        ),
                    });
                }
            }
            let got = f64::from(out[0]);
            worst = worst.max((got - c.value).abs() / c.value.abs().max(1.0));
            if let Some(grid) = grid_plan.as_ref().filter(|_| grid_agrees) {
                x.clear();
                out.clear();
                let obj = self.objective();
                belief_features_in(Layout::Grid, kernel, &belief, (centre, cell), c.steps_left, obj, &mut x);
                Self::run(grid, &x, [1, STOP_CHANNELS, n, n], &mut out)?;
                grid_agrees = (f64::from(out[0]) - got).abs() <= GRID_LAYOUT_TOLERANCE * got.abs().max(1.0);
            }
        }
        Ok((worst, grid_agrees))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_walks_last_move_was_chosen_from_its_last_observation_but_one() {
        assert_eq!(centre_of(&[[5, 5, 0], [4, 5, 1]]), Some(Cell::new(5, 5)));
        assert_eq!(centre_of(&[[5, 5, 0]]), Some(Cell::new(5, 5)));
        assert_eq!(centre_of(&[]), None);
    }
}
