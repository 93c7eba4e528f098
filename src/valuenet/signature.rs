//! The identity of a model configuration, as a trained value net records it.
//!
//! A value net is only meaningful for the configuration it was trained on:
//! the grid, the fluxes, the plume constants, the hit caps and the episode
//! length. [`Signature`] collects those, plus a fingerprint of the hit kernel
//! itself, so that `plumepilot kernel` can hand them to the trainer and the
//! planner can refuse a model whose signature differs from the running one.

use crate::config::ModelConfig;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Kernel probabilities are rounded to this many units per 1 before hashing,
/// so that the last bits of `exp`/`K0` on another CPU do not change the
/// fingerprint.
pub const FINGERPRINT_QUANTUM: f64 = 1e9;

/// What a value net was trained for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signature {
    /// Cells per side (`N`).
    pub grid_size: usize,
    /// Flux hypotheses.
    pub fluxes: Vec<f64>,
    /// Wind speed `V`.
    pub wind_speed: f64,
    /// Diffusivity `D`.
    pub diffusivity: f64,
    /// Particle lifetime `tau`.
    pub lifetime: f64,
    /// Agent radius `r`, in cells.
    pub agent_radius: f64,
    /// Resolved hit cap per flux.
    pub caps: Vec<u32>,
    /// Actions per episode (`T`).
    pub steps: usize,
    /// SHA-256 (hex) of the kernel, see [`kernel_sha256`].
    pub kernel_sha256: String,
    /// The belief whose (cell, flux) marginal the net sees: `paper` (every
    /// net before the field belief) or `field`.
    #[serde(default = "paper_belief")]
    pub belief: String,
}

fn paper_belief() -> String {
    "paper".into()
}

impl Signature {
    /// The signature of a running configuration and its kernel.
    pub fn of(cfg: &ModelConfig, kernel: &HitKernel) -> Self {
        Signature {
            grid_size: cfg.grid_size,
            fluxes: cfg.fluxes.clone(),
            wind_speed: cfg.wind_speed,
            diffusivity: cfg.diffusivity,
            lifetime: cfg.lifetime,
            agent_radius: cfg.agent_radius,
            caps: kernel.caps().to_vec(),
            steps: cfg.steps,
            kernel_sha256: kernel_sha256(kernel),
            belief: if kernel.is_paper() { "paper" } else { "field" }.into(),
        }
    }

    /// Every field that differs, as `name: model X, running Y` (empty when
    /// the two agree). Floats agree within 1e-9 relative.
    pub fn differences(&self, running: &Signature) -> Vec<String> {
        let mut out = Vec::new();
        if self.belief != running.belief {
            // Everything else follows from the belief (its caps, its kernel).
            out.push(format!(
                "belief: model {}, running {} (set belief.kind = \"{}\" or use a net trained for the {} belief)",
                self.belief, running.belief, self.belief, running.belief
            ));
            return out;
        }
        let mut check = |name: &str, same: bool, model: String, run: String| {
            if !same {
                out.push(format!("{name}: model {model}, running {run}"));
            }
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
        check(
            "grid_size",
            self.grid_size == running.grid_size,
            self.grid_size.to_string(),
            running.grid_size.to_string(),
        );
        check(
            "fluxes",
            self.fluxes.len() == running.fluxes.len()
                && self.fluxes.iter().zip(&running.fluxes).all(|(a, b)| close(*a, *b)),
            format!("{:?}", self.fluxes),
            format!("{:?}", running.fluxes),
        );
        for (name, a, b) in [
            ("wind_speed", self.wind_speed, running.wind_speed),
            ("diffusivity", self.diffusivity, running.diffusivity),
            ("lifetime", self.lifetime, running.lifetime),
            ("agent_radius", self.agent_radius, running.agent_radius),
        ] {
            check(name, close(a, b), a.to_string(), b.to_string());
        }
        check(
            "hit_caps",
            self.caps == running.caps,
            format!("{:?}", self.caps),
            format!("{:?}", running.caps),
        );
        check("steps", self.steps == running.steps, self.steps.to_string(), running.steps.to_string());
        // The kernel follows from the fields above; report it only when they
        // all agree (then a different kernel means a different plume model).
        if out.is_empty() && self.kernel_sha256 != running.kernel_sha256 {
            out.push(format!(
                "kernel_sha256: model {}, running {} (another field belief: a net made for the cell belief, \
                 like models/fc-field.onnx, needs belief.source_hypotheses = 1 and belief.temper = 0.8)",
                self.kernel_sha256, running.kernel_sha256
            ));
        }
        out
    }
}

/// The kernel as the trainer sees it: `P(h | flux, offset)` laid out
/// `[Nhits][Nflux][2N-1][2N-1]`, entry `(h, f, di + N-1, dj + N-1)` for the
/// offset `di = i_agent - i_source`, `dj = j_agent - j_source`.
pub fn kernel_array(kernel: &HitKernel) -> ndarray::Array4<f64> {
    let n = kernel.grid_size() as isize;
    let m = (2 * n - 1) as usize;
    ndarray::Array4::from_shape_fn((kernel.n_hits(), kernel.n_flux(), m, m), |(h, f, a, b)| {
        kernel.prob(h, f, a as isize - (n - 1), b as isize - (n - 1))
    })
}

/// Every atmosphere's own law, for a trainer that draws its world from
/// them: `[Nhits][Natm][Nflux][2N-1][2N-1]`, entry `(h, a, f, di + N-1,
/// dj + N-1)` as in [`kernel_array`] under atmosphere `a` alone.
pub fn world_array(kernel: &HitKernel) -> ndarray::Array5<f64> {
    let n = kernel.grid_size() as isize;
    let m = (2 * n - 1) as usize;
    let shape = (kernel.n_hits(), kernel.atmospheres().len(), kernel.n_flux(), m, m);
    ndarray::Array5::from_shape_fn(shape, |(h, a, f, i, j)| {
        kernel.prob_in(h, a, f, i as isize - (n - 1), j as isize - (n - 1))
    })
}

/// SHA-256 (lower-case hex) of [`kernel_array`] in C order, each value
/// rounded half-to-even to a multiple of `1 /` [`FINGERPRINT_QUANTUM`] and
/// written as a little-endian `i64` (numpy:
/// `np.rint(k * 1e9).astype('<i8').tobytes()`).
pub fn kernel_sha256(kernel: &HitKernel) -> String {
    let mut hasher = Sha256::new();
    for &p in kernel_array(kernel).iter() {
        hasher.update(((p * FINGERPRINT_QUANTUM).round_ties_even() as i64).to_le_bytes());
    }
    hasher.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The first belief of `candidates` whose kernel on `cfg` (cells of
/// `cell_m`) has the fingerprint `kernel_sha256` of a net: the belief the
/// net was made for, when it is one of them.
pub fn matching_belief(
    kernel_sha256: &str,
    cfg: &ModelConfig,
    cell_m: f64,
    candidates: &[crate::config::BeliefConfig],
) -> Option<crate::config::BeliefConfig> {
    candidates.iter().find_map(|b| {
        let k = HitKernel::for_belief(cfg, b, cell_m).ok()?;
        (self::kernel_sha256(&k) == kernel_sha256).then(|| b.clone())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_the_field() {
        let cfg = ModelConfig::default();
        let k = HitKernel::new(&cfg).unwrap();
        let a = Signature::of(&cfg, &k);
        assert!(a.differences(&a).is_empty());
        let cfg2 = ModelConfig { wind_speed: 1.0, ..ModelConfig::default() };
        let k2 = HitKernel::new(&cfg2).unwrap();
        let b = Signature::of(&cfg2, &k2);
        let d = a.differences(&b);
        assert!(d.iter().any(|s| s.starts_with("wind_speed: model 2, running 1")), "{d:?}");
        assert_ne!(a.kernel_sha256, b.kernel_sha256);
    }

    #[test]
    fn world_array_mixes_back_to_the_kernel() {
        let cfg = ModelConfig::default();
        let belief = crate::config::BeliefConfig::default();
        let k = HitKernel::for_belief(&cfg, &belief, 10.0).unwrap();
        let (world, mixed) = (world_array(&k), kernel_array(&k));
        assert_eq!(world.shape()[1], k.atmospheres().len());
        for &(h, f, i, j) in &[(0, 0, 11, 10), (2, 3, 10, 10), (1, 4, 14, 9)] {
            let mix: f64 =
                k.atmospheres().iter().enumerate().map(|(a, atm)| atm.prior * world[[h, a, f, i, j]]).sum();
            assert!((mix - mixed[[h, f, i, j]]).abs() < 1e-12, "{mix} vs {}", mixed[[h, f, i, j]]);
        }
    }

    #[test]
    fn kernel_array_orientation() {
        let cfg = ModelConfig::default();
        let k = HitKernel::new(&cfg).unwrap();
        let arr = kernel_array(&k);
        // One cell downwind of a flux-1 source: di = +1.
        assert_eq!(arr[[0, 0, 11, 10]], k.prob(0, 0, 1, 0));
        // On the source all mass is in the top bin (cap 3 for flux 1).
        assert_eq!(arr[[3, 0, 10, 10]], 1.0);
    }
}
