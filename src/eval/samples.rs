//! Training samples for a value net, taken from evaluated episodes
//! (`plumepilot eval --samples DIR`).
//!
//! Each traced episode is replayed through the belief it was flown with; every
//! posterior after an action step with actions still left becomes one
//! sample: the belief's (cell, flux) marginal, the agent's cell, the actions
//! left, and what the rest of the episode did from there (the sum of the
//! posterior entropies still to come, and whether the survey ended in
//! success in the true world). A net fitted to these estimates the value of
//! the policy that flew them, in worlds that are not the belief's model,
//! which a planner one step ahead of it then improves on.

use super::EpisodeResult;
use crate::belief::{Belief, BeliefError};
use crate::grid::{Action, Cell};
use crate::model::HitKernel;
use ndarray::{Array1, Array2, Array4};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The walk of the exported net's check points, from the start cell: the
/// moves between observations (`(di, dj)`, cycled) and the hit counts.
/// The trainer's `export.py` uses the same walk for the paper's belief.
pub const CHECK_MOVES: [Action; 5] =
    [Action::IPlus, Action::JPlus, Action::IMinus, Action::JMinus, Action::Stay];
/// Hit counts of the check walk's observations.
pub const CHECK_HITS: [usize; 6] = [0, 1, 0, 2, 1, 0];

/// Samples cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum SamplesError {
    /// An episode carries no trace to replay.
    #[error("episode {0} has no trace (run with tracing on)")]
    Untraced(usize),
    /// Replaying an observation failed in another way than the episode did.
    #[error("replaying episode {episode}: {source}")]
    Replay {
        /// The episode.
        episode: usize,
        /// The belief's refusal.
        source: BeliefError,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// One check point: observations from the uniform prior, and the actions
/// left after the last.
#[derive(Debug, Clone, Serialize)]
pub struct CheckWalk {
    /// `[i, j, hits]` observations.
    pub observations: Vec<[usize; 3]>,
    /// Actions left after the last observation.
    pub steps_left: usize,
}

/// The samples of `results` (traced episodes of `steps` actions), as arrays:
/// marginal `[S, Nflux, N, N]`, cell `[S, 2]`, steps left, entropy to go
/// (nats), success (0/1) and episode number.
pub struct Samples {
    /// The belief's (cell, flux) marginal after the observation.
    pub marginal: Array4<f32>,
    /// The agent's cell `[i, j]`.
    pub cell: Array2<i64>,
    /// Actions left after this belief (`>= 1`).
    pub steps_left: Array1<f32>,
    /// Sum of the posterior entropies after each later action, nats.
    pub entropy_to_go: Array1<f32>,
    /// Whether the episode ended in success (1) or not (0).
    pub success: Array1<f32>,
    /// The episode each sample came from.
    pub episode: Array1<i64>,
}

/// Replays every episode of `results` with `kernel`'s belief and collects
/// its samples (see the module's documentation).
pub fn collect(kernel: &HitKernel, steps: usize, results: &[EpisodeResult]) -> Result<Samples, SamplesError> {
    let n = kernel.grid_size();
    let nf = kernel.n_flux();
    let per = steps.saturating_sub(1);
    let total = results.len() * per;
    let mut marginal = Vec::with_capacity(total * nf * n * n);
    let (mut cell, mut left, mut to_go, mut success, mut episode) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (k, r) in results.iter().enumerate() {
        if r.steps.len() != steps + 1 {
            return Err(SamplesError::Untraced(k));
        }
        let mut belief = Belief::uniform(kernel);
        for s in &r.steps {
            let c = Cell::new(s.cell[0], s.cell[1]);
            match belief.update(kernel, c, s.hits) {
                // The episode left an impossible reading out; so does its replay.
                Ok(_) | Err(BeliefError::Impossible { .. }) => {}
                Err(source) => return Err(SamplesError::Replay { episode: s.episode, source }),
            }
            if s.step >= 1 && s.step < steps {
                marginal.extend(belief.source_probs().iter().map(|&p| p as f32));
                cell.extend([c.i as i64, c.j as i64]);
                left.push((steps - s.step) as f32);
                // The trace holds each posterior's entropy.
                to_go.push(r.steps[s.step + 1..].iter().map(|t| t.entropy).sum::<f64>() as f32);
                success.push(if r.success { 1.0 } else { 0.0 });
                episode.push(s.episode as i64);
            }
        }
    }
    let s = left.len();
    let shape_err =
        |e: ndarray::ShapeError| SamplesError::Write { path: PathBuf::new(), message: e.to_string() };
    Ok(Samples {
        marginal: Array4::from_shape_vec((s, nf, n, n), marginal).map_err(shape_err)?,
        cell: Array2::from_shape_vec((s, 2), cell).map_err(shape_err)?,
        steps_left: Array1::from(left),
        entropy_to_go: Array1::from(to_go),
        success: Array1::from(success),
        episode: Array1::from(episode),
    })
}

/// The check walk for an episode of `steps` actions on an `n`-cell grid
/// starting at `start`: the same moves and hits as the trainer's, each point
/// with the actions left after it.
pub fn check_walks(n: usize, start: Cell, steps: usize) -> Vec<CheckWalk> {
    let mut cell = start;
    let mut obs = Vec::new();
    let mut out = Vec::new();
    for (k, &h) in CHECK_HITS.iter().enumerate() {
        if k > 0 {
            cell = cell.step(CHECK_MOVES[(k - 1) % CHECK_MOVES.len()], n).unwrap_or(cell);
        }
        obs.push([cell.i, cell.j, h]);
        out.push(CheckWalk { observations: obs.clone(), steps_left: steps.saturating_sub(1 + k).max(1) });
    }
    out
}

/// The agent-centred marginal of `kernel`'s belief after each walk, laid
/// out `[W, Nflux, 2N-1, 2N-1]`.
pub fn check_inputs(kernel: &HitKernel, walks: &[CheckWalk]) -> Result<Array4<f32>, SamplesError> {
    let n = kernel.grid_size();
    let m = 2 * n - 1;
    let mut out = Vec::new();
    for (w, walk) in walks.iter().enumerate() {
        let (belief, cell) = Belief::replayed(kernel, &walk.observations)
            .map_err(|source| SamplesError::Replay { episode: w, source })?;
        belief.centred_into(cell, &mut out, |p| p as f32);
    }
    Array4::from_shape_vec((walks.len(), kernel.n_flux(), m, m), out)
        .map_err(|e| SamplesError::Write { path: PathBuf::new(), message: e.to_string() })
}

/// Writes `samples` and the check inputs as `.npy` files into `dir`
/// (created if absent), plus `samples.json` with `meta` and the check walks.
pub fn write(
    dir: &Path,
    samples: &Samples,
    check: &Array4<f32>,
    walks: &[CheckWalk],
    meta: serde_json::Value,
) -> Result<(), SamplesError> {
    let err = |path: &Path, e: &dyn std::fmt::Display| SamplesError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| err(dir, &e))?;
    macro_rules! npy {
        ($name:literal, $array:expr) => {{
            let path = dir.join($name);
            ndarray_npy::write_npy(&path, $array).map_err(|e| err(&path, &e))?;
        }};
    }
    npy!("marginal.npy", &samples.marginal);
    npy!("cell.npy", &samples.cell);
    npy!("steps_left.npy", &samples.steps_left);
    npy!("entropy_to_go.npy", &samples.entropy_to_go);
    npy!("success.npy", &samples.success);
    npy!("episode.npy", &samples.episode);
    npy!("check_inputs.npy", check);
    let doc = serde_json::json!({ "meta": meta, "samples": samples.steps_left.len(), "check": walks });
    let path = dir.join("samples.json");
    let text = serde_json::to_string_pretty(&doc).map_err(|e| err(&path, &e))?;
    std::fs::write(&path, text + "\n").map_err(|e| err(&path, &e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;
    use crate::config::StopRule;
    use crate::eval::{World, run_episode_in};
    use crate::policy::PolicySpec;
    use rand::SeedableRng;

    #[test]
    fn samples_replay_the_episode() {
        let cfg = ModelConfig::default();
        let kernel = HitKernel::new(&cfg).unwrap();
        let spec = PolicySpec::default();
        let mut policy = spec.build(cfg.grid_size, Cell::new(cfg.start()[0], cfg.start()[1]), 3);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let r = run_episode_in(
            &World::default(),
            &StopRule::paper(),
            &kernel,
            &cfg,
            policy.as_mut(),
            40,
            0,
            &mut rng,
            true,
        )
        .unwrap();
        let s = collect(&kernel, cfg.steps, std::slice::from_ref(&r)).unwrap();
        assert_eq!(s.steps_left.len(), cfg.steps - 1);
        assert_eq!(s.steps_left[0], (cfg.steps - 1) as f32);
        assert_eq!(s.steps_left[cfg.steps - 2], 1.0);
        // The first sample's entropy to go is the cumulative entropy less
        // the first action's posterior entropy.
        let want = r.cumulative_entropy - r.steps[1].entropy;
        assert!((f64::from(s.entropy_to_go[0]) - want).abs() < 1e-3, "{} vs {want}", s.entropy_to_go[0]);
        // The last sample's is the final entropy.
        assert!((f64::from(s.entropy_to_go[cfg.steps - 2]) - r.final_entropy).abs() < 1e-4);
        let sum: f32 = s.marginal.index_axis(ndarray::Axis(0), 3).sum();
        assert!((sum - 1.0).abs() < 1e-4);
        assert_eq!(s.cell.row(0).to_vec(), vec![r.steps[1].cell[0] as i64, r.steps[1].cell[1] as i64]);
        // An untraced episode is refused.
        let mut bare = r.clone();
        bare.steps.clear();
        assert!(matches!(collect(&kernel, cfg.steps, &[bare]), Err(SamplesError::Untraced(0))));
    }

    #[test]
    fn check_walk_matches_the_trainer() {
        // export.py: moves +i, +j, -i, -j, stay, clamped at the edges.
        let walks = check_walks(11, Cell::new(5, 10), 20);
        let cells: Vec<[usize; 3]> = walks.last().unwrap().observations.clone();
        assert_eq!(cells, vec![[5, 10, 0], [6, 10, 1], [6, 10, 0], [5, 10, 2], [5, 9, 1], [5, 9, 0]]);
        let left: Vec<usize> = walks.iter().map(|w| w.steps_left).collect();
        assert_eq!(left, vec![19, 18, 17, 16, 15, 14]);
    }
}
