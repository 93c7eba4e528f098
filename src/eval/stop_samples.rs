//! Training samples for the stop-rule value net
//! ([`crate::valuenet::stopnet`]), taken from episodes evaluated under a
//! stop rule (`plumepilot eval --stop --samples DIR`).
//!
//! Each traced episode is replayed through its belief; every belief a
//! decision was taken on becomes one sample: the cell mass, the drone's
//! cell and the cell its move there was chosen from, the stop statistic,
//! the belief's joint entropy, the moves left in the budget, and what the
//! rest of the episode cost ([`StopObjective`]: the moves flown from there
//! plus the cost of how it ended, sure and right, sure and wrong or out of
//! budget, in the true world). A net fitted to these estimates that policy's
//! cost to go, which a planner one move ahead of it improves on.

use super::EpisodeResult;
use super::samples::{CheckWalk, SamplesError, check_walks};
use crate::belief::{Belief, BeliefError};
use crate::grid::Cell;
use crate::locate::PositionMass;
use crate::model::HitKernel;
use crate::stop::SurveyEnd;
use crate::valuenet::StopObjective;
use crate::valuenet::stopnet::{NetState, centre_of, features_into};
use ndarray::{Array1, Array2, Array3, Array4};
use std::path::{Path, PathBuf};

/// The samples as arrays (`S` samples on an `N x N` grid).
pub struct StopSamples {
    /// Posterior mass of each cell `[S, N, N]`.
    pub cell_mass: Array3<f32>,
    /// The drone's cell `[S, 2]`.
    pub cell: Array2<i64>,
    /// The cell the move there was chosen from `[S, 2]` (the start cell
    /// itself at a survey's first decision): the input window's centre.
    pub centre: Array2<i64>,
    /// The stop statistic (mass within the radius of the estimate).
    pub position_p: Array1<f32>,
    /// The belief's joint entropy, nats.
    pub entropy: Array1<f32>,
    /// Moves left in the budget.
    pub steps_left: Array1<f32>,
    /// What the rest of the episode cost, moves.
    pub cost_to_go: Array1<f32>,
    /// The episode each sample came from.
    pub episode: Array1<i64>,
}

/// One belief state's compact form.
struct Compact {
    cell_mass: Vec<f64>,
    position_p: f64,
    entropy: f64,
}

fn compact(kernel: &HitKernel, belief: &Belief, radius_m: f64) -> Compact {
    let at = PositionMass::of(belief, kernel).locate(radius_m / kernel.cell_m());
    Compact { cell_mass: belief.marginal_cell(), position_p: at.within_p, entropy: belief.entropy() }
}

fn shape_err(e: ndarray::ShapeError) -> SamplesError {
    SamplesError::Write { path: PathBuf::new(), message: e.to_string() }
}

/// Replays every episode of `results` (traced, flown with a budget of
/// `budget` moves) and collects its samples under `obj`.
pub fn collect(
    kernel: &HitKernel,
    budget: usize,
    obj: &StopObjective,
    results: &[EpisodeResult],
) -> Result<StopSamples, SamplesError> {
    let n = kernel.grid_size();
    let (mut mass, mut cell, mut centre, mut stat, mut left, mut cost, mut episode) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut entropy = Vec::new();
    for (k, r) in results.iter().enumerate() {
        if r.steps.len() != r.steps_taken + 1 {
            return Err(SamplesError::Untraced(k));
        }
        let end = obj.end_cost(r.end == SurveyEnd::Sure, r.position.right);
        let mut belief = Belief::uniform(kernel);
        let mut before = r.steps.first().map(|s| s.cell).unwrap_or_default();
        for s in &r.steps {
            let c = Cell::new(s.cell[0], s.cell[1]);
            match belief.update(kernel, c, s.hits) {
                Ok(_) | Err(BeliefError::Impossible { .. }) => {}
                Err(source) => return Err(SamplesError::Replay { episode: s.episode, source }),
            }
            if s.step < r.steps_taken {
                let x = compact(kernel, &belief, obj.radius_m);
                mass.extend(x.cell_mass.iter().map(|&p| p as f32));
                stat.push(x.position_p as f32);
                entropy.push(x.entropy as f32);
                cell.extend([c.i as i64, c.j as i64]);
                centre.extend([before[0] as i64, before[1] as i64]);
                left.push(budget.saturating_sub(s.step) as f32);
                cost.push((obj.move_cost * (r.steps_taken - s.step) as f64 + end) as f32);
                episode.push(s.episode as i64);
            }
            before = s.cell;
        }
    }
    let s = left.len();
    Ok(StopSamples {
        cell_mass: Array3::from_shape_vec((s, n, n), mass).map_err(shape_err)?,
        cell: Array2::from_shape_vec((s, 2), cell).map_err(shape_err)?,
        centre: Array2::from_shape_vec((s, 2), centre).map_err(shape_err)?,
        position_p: Array1::from(stat),
        entropy: Array1::from(entropy),
        steps_left: Array1::from(left),
        cost_to_go: Array1::from(cost),
        episode: Array1::from(episode),
    })
}

/// The check walks of a budget of `budget` moves from `start`, their
/// beliefs' compact forms and the net's inputs as this build lays them out
/// (`[W, 6, 2N-1, 2N-1]`): the trainer checks its own layout against them
/// and records its values on them.
pub fn check(
    kernel: &HitKernel,
    start: Cell,
    budget: usize,
    obj: &StopObjective,
) -> Result<(Vec<CheckWalk>, StopSamples, Array4<f32>), SamplesError> {
    let n = kernel.grid_size();
    let walks = check_walks(n, start, budget);
    let (mut mass, mut cell, mut centre, mut stat, mut left, mut maps) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut entropy = Vec::new();
    for (w, walk) in walks.iter().enumerate() {
        let (belief, c) = Belief::replayed(kernel, &walk.observations)
            .map_err(|source| SamplesError::Replay { episode: w, source })?;
        let x = compact(kernel, &belief, obj.radius_m);
        let from = centre_of(&walk.observations).unwrap_or(c);
        let state = NetState {
            cell_mass: &x.cell_mass,
            n,
            centre: from,
            drone: c,
            position_p: x.position_p,
            steps_left: walk.steps_left,
            entropy: x.entropy,
        };
        features_into(&state, obj, &mut maps);
        mass.extend(x.cell_mass.iter().map(|&p| p as f32));
        stat.push(x.position_p as f32);
        entropy.push(x.entropy as f32);
        cell.extend([c.i as i64, c.j as i64]);
        centre.extend([from.i as i64, from.j as i64]);
        left.push(walk.steps_left as f32);
    }
    let w = walks.len();
    let m = 2 * n - 1;
    let compact = StopSamples {
        cell_mass: Array3::from_shape_vec((w, n, n), mass).map_err(shape_err)?,
        cell: Array2::from_shape_vec((w, 2), cell).map_err(shape_err)?,
        centre: Array2::from_shape_vec((w, 2), centre).map_err(shape_err)?,
        position_p: Array1::from(stat),
        entropy: Array1::from(entropy),
        steps_left: Array1::from(left),
        cost_to_go: Array1::zeros(w),
        episode: Array1::zeros(w),
    };
    let maps = Array4::from_shape_vec((w, crate::valuenet::STOP_CHANNELS, m, m), maps).map_err(shape_err)?;
    Ok((walks, compact, maps))
}

/// Writes the samples, the check walks' compact forms (`check_*.npy`) and
/// inputs (`check_maps.npy`) into `dir`, with `samples.json` holding `meta`.
pub fn write(
    dir: &Path,
    samples: &StopSamples,
    check: &(Vec<CheckWalk>, StopSamples, Array4<f32>),
    meta: serde_json::Value,
) -> Result<(), SamplesError> {
    let err = |path: &Path, e: &dyn std::fmt::Display| SamplesError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| err(dir, &e))?;
    let put = |prefix: &str, s: &StopSamples| -> Result<(), SamplesError> {
        let p = |name: &str| dir.join(format!("{prefix}{name}.npy"));
        let e = |path: PathBuf| move |x: ndarray_npy::WriteNpyError| err(&path, &x);
        ndarray_npy::write_npy(p("cell_mass"), &s.cell_mass).map_err(e(p("cell_mass")))?;
        ndarray_npy::write_npy(p("cell"), &s.cell).map_err(e(p("cell")))?;
        ndarray_npy::write_npy(p("centre"), &s.centre).map_err(e(p("centre")))?;
        ndarray_npy::write_npy(p("position_p"), &s.position_p).map_err(e(p("position_p")))?;
        ndarray_npy::write_npy(p("entropy"), &s.entropy).map_err(e(p("entropy")))?;
        ndarray_npy::write_npy(p("steps_left"), &s.steps_left).map_err(e(p("steps_left")))?;
        ndarray_npy::write_npy(p("cost_to_go"), &s.cost_to_go).map_err(e(p("cost_to_go")))?;
        ndarray_npy::write_npy(p("episode"), &s.episode).map_err(e(p("episode")))
    };
    put("", samples)?;
    put("check_", &check.1)?;
    let path = dir.join("check_maps.npy");
    ndarray_npy::write_npy(&path, &check.2).map_err(|e| err(&path, &e))?;
    let doc = serde_json::json!({ "meta": meta, "samples": samples.steps_left.len(), "check": check.0 });
    let path = dir.join("samples.json");
    let text = serde_json::to_string_pretty(&doc).map_err(|e| err(&path, &e))?;
    std::fs::write(&path, text + "\n").map_err(|e| err(&path, &e))
}
