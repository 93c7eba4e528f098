//! The field belief's hit laws: what a hypothesis "source in cell `s` with
//! flux `phi`" predicts when the source sits anywhere in that cell, the
//! sensor hovers off its cell's centre and the atmosphere is one of a set.
//!
//! For each atmosphere (a multiple of the nominal wind speed `V`, `D`
//! fixed, and an intermittency level `z`) the law at an agent-source offset
//! `d` (cells) is
//!
//! `P(h) = (1 - eps) [z 1{h = 0} + (1 - z) sum_q w_q CP(h; mu(d + e_q - u_q))] + eps / Nhits`
//!
//! where `CP` is the Poisson law capped at the flux's cap (the paper's
//! sensor saturates there; a common cap measured worse, see
//! `docs/results.md`), `u_q` runs over `K x K` source positions at the
//! midpoints of the cell's sub-cells, `e_q` over a 3-point Gauss-Hermite
//! rule per axis for the sensor's position error, and `eps` is a floor,
//! spread over every observable value `0..Nhits` (above the flux's cap
//! too), that keeps every reading possible under every hypothesis. The sub-cell
//! position is averaged per reading (a cell-averaged law), which the
//! measurement in the field-belief issue found as good as sub-cell
//! hypotheses at a ninth of the cost. `source_hypotheses = K` keeps `K x K`
//! sub-cell source positions as hypotheses instead (each law then averages
//! only within its sub-cell), which is better calibrated (the position is
//! the same for every reading) at `K²` times the cost; docs/results.md.

use crate::config::{BeliefConfig, ModelConfig};
use crate::model::plume::Plume;
use serde::{Deserialize, Serialize};

/// One atmosphere hypothesis of the field belief.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Atmosphere {
    /// The wind speed as a multiple of the model's `V` (`D` fixed; only
    /// `V/D` matters once the lifetime is long).
    pub wind_factor: f64,
    /// Probability that a whole interval reads zero (intermittency).
    pub zero_p: f64,
    /// Prior probability.
    pub prior: f64,
    /// With sub-cell source hypotheses: the source's offset from its cell's
    /// centre (cells, `i`, `j`) that this hypothesis fixes; zero otherwise.
    #[serde(default)]
    pub source_offset_cells: [f64; 2],
    /// With a meandering plume: the plume axis' turn off the mean wind,
    /// degrees, in this state of the meander (which moves between readings).
    #[serde(default)]
    pub meander_deg: f64,
}

impl Atmosphere {
    /// The model's own atmosphere, certain (the paper's belief).
    pub const NOMINAL: Atmosphere = Atmosphere {
        wind_factor: 1.0,
        zero_p: 0.0,
        prior: 1.0,
        source_offset_cells: [0.0, 0.0],
        meander_deg: 0.0,
    };
}

/// The meander states of `belief` (one, straight, without a meander).
fn meander_states(belief: &BeliefConfig) -> Vec<f64> {
    if belief.meander_deg.is_empty() { vec![0.0] } else { belief.meander_deg.clone() }
}

/// The meander's stationary law over its states (uniform).
pub fn meander_prior(belief: &BeliefConfig) -> Vec<f64> {
    let n = meander_states(belief).len();
    vec![1.0 / n as f64; n]
}

/// The nuisance hypotheses of a field belief: every wind factor with every
/// intermittency level and, with `source_hypotheses = K > 1`, every one of
/// the `K x K` sub-cell source positions and, with `meander_deg`, every
/// meander state, `((wind * n_zero + zero) * K² + sub) * n_meander +
/// meander`; prior the product of the priors (uniform where none is
/// given). The meander states of one hypothesis are consecutive.
pub fn atmospheres(belief: &BeliefConfig) -> Vec<Atmosphere> {
    let norm = |prior: &[f64], len: usize| -> Vec<f64> {
        if prior.is_empty() {
            return vec![1.0 / len as f64; len];
        }
        let total: f64 = prior.iter().sum();
        prior.iter().map(|p| p / total).collect()
    };
    let wp = norm(&belief.wind_prior, belief.wind_factors.len());
    let zp = norm(&belief.zero_prior, belief.zero_p.len());
    let k = belief.source_hypotheses.max(1);
    let mid = |a: usize| (a as f64 + 0.5) / k as f64 - 0.5;
    let meanders = meander_states(belief);
    let mp = meander_prior(belief);
    let mut out = Vec::new();
    for (&w, &pw) in belief.wind_factors.iter().zip(&wp) {
        for (&z, &pz) in belief.zero_p.iter().zip(&zp) {
            for sub in 0..k * k {
                for (&turn, &pm) in meanders.iter().zip(&mp) {
                    out.push(Atmosphere {
                        wind_factor: w,
                        zero_p: z,
                        prior: pw * pz * pm / (k * k) as f64,
                        source_offset_cells: [mid(sub / k), mid(sub % k)],
                        meander_deg: turn,
                    });
                }
            }
        }
    }
    out
}

/// The quadrature of the effective offset `e - u` for a source within the
/// square of side `size` (cells) about `centre`, with weights.
fn offset_points_in(
    centre: [f64; 2],
    size: f64,
    source_points: usize,
    sd_cells: f64,
) -> Vec<([f64; 2], f64)> {
    let k = source_points.max(1);
    let sub: Vec<f64> = (0..k).map(|a| ((a as f64 + 0.5) / k as f64 - 0.5) * size).collect();
    let gh: Vec<(f64, f64)> = if sd_cells > 0.0 {
        let s = 3f64.sqrt() * sd_cells;
        vec![(-s, 1.0 / 6.0), (0.0, 2.0 / 3.0), (s, 1.0 / 6.0)]
    } else {
        vec![(0.0, 1.0)]
    };
    let w_sub = 1.0 / (k * k) as f64;
    let mut pts = Vec::with_capacity(k * k * gh.len() * gh.len());
    for &ui0 in &sub {
        for &uj0 in &sub {
            let (ui, uj) = (ui0 + centre[0], uj0 + centre[1]);
            for &(ei, wi) in &gh {
                for &(ej, wj) in &gh {
                    pts.push(([ei - ui, ej - uj], w_sub * wi * wj));
                }
            }
        }
    }
    pts
}

/// Adds `w` times the hit law of mean `mu` capped at `cap` to `out`: the
/// Poisson law for `dispersion = 0`, else the negative binomial of the same
/// mean and variance `mu + dispersion * mu²` (a Poisson whose mean varies
/// from reading to reading by a gamma factor of squared coefficient of
/// variation `dispersion`: the puffs of a turbulent plume).
fn add_capped_law(mu: f64, cap: usize, w: f64, dispersion: f64, out: &mut [f64]) {
    if !mu.is_finite() {
        out[cap] += w;
        return;
    }
    if dispersion <= 0.0 || mu <= 0.0 {
        return add_capped_poisson(mu, cap, w, out);
    }
    let r = 1.0 / dispersion;
    let q = mu / (r + mu);
    // p(0) = (r / (r + mu))^r, then p(h + 1) = p(h) (h + r) / (h + 1) q.
    let mut p = (r * (-q).ln_1p()).exp();
    let mut below = 0.0;
    for (h, slot) in out.iter_mut().enumerate().take(cap) {
        *slot += w * p;
        below += p;
        p *= (h as f64 + r) / (h + 1) as f64 * q;
    }
    out[cap] += w * (1.0 - below).max(0.0);
}

/// Adds `w` times the Poisson law of mean `mu` capped at `cap` to `out`.
fn add_capped_poisson(mu: f64, cap: usize, w: f64, out: &mut [f64]) {
    if !mu.is_finite() {
        out[cap] += w;
        return;
    }
    // exp(-mu) underflows to 0 past mu ~ 745: then every count below the
    // cap has probability ~0 and the top bin takes it all, as it should.
    let mut p = (-mu).exp();
    let mut below = 0.0;
    for (h, slot) in out.iter_mut().enumerate().take(cap) {
        *slot += w * p;
        below += p;
        p *= mu / (h + 1) as f64;
    }
    out[cap] += w * (1.0 - below).max(0.0);
}

/// The base laws (before intermittency and floor) of every wind factor,
/// flux and offset, and how to finish them per atmosphere.
pub(crate) struct FieldLaws {
    atmospheres: Vec<Atmosphere>,
    n_sub: usize,
    n_meander: usize,
    n_flux: usize,
    n_zero: usize,
    half: f64,
    side: usize,
    /// Entries per law in `base`: the largest cap + 1.
    stride: usize,
    /// Each flux's cap.
    caps: Vec<u32>,
    floor: f64,
    /// `[wind][meander][sub][flux][ei][ej][0..=cap_flux]`, `stride` apart.
    base: Vec<f64>,
}

impl FieldLaws {
    /// Precomputes the cell-averaged laws of `belief` for `cfg`.
    pub(crate) fn new(cfg: &ModelConfig, belief: &BeliefConfig, cell_m: f64, caps: &[u32]) -> Self {
        let stride = caps.iter().copied().max().unwrap_or(1) as usize + 1;
        let n = cfg.grid_size;
        let side = 2 * n - 1;
        let half = (n - 1) as f64;
        let nsub_axis = belief.source_hypotheses.max(1);
        let n_sub = nsub_axis * nsub_axis;
        let nf = cfg.fluxes.len();
        let nw = belief.wind_factors.len();
        let meanders = meander_states(belief);
        let nm = meanders.len();
        let mut base = vec![0.0; nw * nm * n_sub * nf * side * side * stride];
        for (sub, (m, &turn)) in (0..n_sub).flat_map(|s| meanders.iter().enumerate().map(move |t| (s, t))) {
            // The plume axis turned by `turn`: the law at offset x is the
            // straight plume's at x turned back.
            let (sin, cos) = turn.to_radians().sin_cos();
            let centre = [
                ((sub / nsub_axis) as f64 + 0.5) / nsub_axis as f64 - 0.5,
                ((sub % nsub_axis) as f64 + 0.5) / nsub_axis as f64 - 0.5,
            ];
            let k = (belief.source_points as f64 / nsub_axis as f64).round().max(1.0) as usize;
            let pts = offset_points_in(centre, 1.0 / nsub_axis as f64, k, belief.position_sd_m / cell_m);
            let mut shape = vec![0.0; pts.len()];
            for (w, &factor) in belief.wind_factors.iter().enumerate() {
                let model = ModelConfig { wind_speed: cfg.wind_speed * factor, ..cfg.clone() };
                let plume = Plume::new(&model);
                for ei in 0..side {
                    for ej in 0..side {
                        let (di, dj) = (half - ei as f64, half - ej as f64);
                        // Mean hits are linear in the flux: one plume shape per point.
                        for (s, (d, _)) in shape.iter_mut().zip(&pts) {
                            let (x, y) = (di + d[0], dj + d[1]);
                            *s = plume.mean_hits_at_offset(1.0, cos * x + sin * y, cos * y - sin * x);
                        }
                        for (f, (&phi, &cap)) in cfg.fluxes.iter().zip(caps).enumerate() {
                            let cap = cap as usize;
                            let at =
                                (((((w * nm + m) * n_sub + sub) * nf + f) * side + ei) * side + ej) * stride;
                            let out = &mut base[at..at + cap + 1];
                            for (s, (_, wq)) in shape.iter().zip(&pts) {
                                add_capped_law(phi * s, cap, *wq, belief.dispersion, out);
                            }
                        }
                    }
                }
            }
        }
        FieldLaws {
            n_sub,
            n_meander: nm,
            atmospheres: atmospheres(belief),
            n_flux: nf,
            n_zero: belief.zero_p.len(),
            half,
            side,
            stride,
            caps: caps.to_vec(),
            floor: belief.floor,
            base,
        }
    }

    /// The atmospheres, in plane order.
    pub(crate) fn atmospheres(&self) -> &[Atmosphere] {
        &self.atmospheres
    }

    /// Writes plane `plane`'s law at offset `(di, dj)` to `out[..=top]`
    /// (`top` = `Nhits - 1`).
    pub(crate) fn law(&self, plane: usize, di: f64, dj: f64, top: usize, out: &mut [f64]) {
        let (a, f) = (plane / self.n_flux, plane % self.n_flux);
        let (m, rest) = (a % self.n_meander, a / self.n_meander);
        let (sub, w) = (rest % self.n_sub, rest / self.n_sub / self.n_zero);
        let z = self.atmospheres[a].zero_p;
        let (ei, ej) = ((self.half - di) as usize, (self.half - dj) as usize);
        let group = (w * self.n_meander + m) * self.n_sub + sub;
        let at = (((group * self.n_flux + f) * self.side + ei) * self.side + ej) * self.stride;
        let eps = self.floor;
        let cap = self.caps[f] as usize;
        for (h, o) in out.iter_mut().enumerate().take(top + 1) {
            let zero = if h == 0 { z } else { 0.0 };
            let law = if h <= cap { zero + (1.0 - z) * self.base[at + h] } else { 0.0 };
            *o = (1.0 - eps) * law + eps / (top + 1) as f64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BeliefConfig;
    use crate::model::HitKernel;

    #[test]
    fn field_laws_are_distributions_with_no_impossible_reading() {
        let cfg = ModelConfig::default();
        let belief = BeliefConfig::default();
        let k = HitKernel::for_belief(&cfg, &belief, 10.0).unwrap();
        let subs = belief.source_hypotheses * belief.source_hypotheses;
        assert_eq!(k.n_planes(), cfg.fluxes.len() * belief.wind_factors.len() * belief.zero_p.len() * subs);
        let prior: f64 = k.atmospheres().iter().map(|a| a.prior).sum();
        assert!((prior - 1.0).abs() < 1e-12);
        for f in 0..cfg.fluxes.len() {
            for (di, dj) in [(0, 0), (1, 0), (-3, 2), (10, -10)] {
                let s: f64 = (0..k.n_hits()).map(|h| k.prob(h, f, di, dj)).sum();
                assert!((s - 1.0).abs() < 1e-12, "{f} {di} {dj}: {s}");
                assert!((0..k.n_hits()).all(|h| k.prob(h, f, di, dj) > 0.0), "{f} {di} {dj}");
            }
        }
        // In the source's own cell the paper's law is certain of the top
        // value; the field law spreads over every value up to the cap.
        let paper = HitKernel::new(&cfg).unwrap();
        assert_eq!(paper.prob(3, 0, 0, 0), 1.0);
        assert!(k.prob(3, 0, 0, 0) < 0.99 && k.prob(0, 0, 0, 0) > 0.01);
    }

    #[test]
    fn overdispersed_laws_keep_the_mean_and_widen_the_spread() {
        // Far below the cap the capped law is the whole law: its mean is
        // mu and its variance mu + dispersion mu^2.
        let (mu, cap) = (1.5, 60);
        for dispersion in [0.0, 0.4, 1.0] {
            let mut out = vec![0.0; cap + 1];
            add_capped_law(mu, cap, 1.0, dispersion, &mut out);
            let total: f64 = out.iter().sum();
            let mean: f64 = out.iter().enumerate().map(|(h, p)| h as f64 * p).sum();
            let var: f64 = out.iter().enumerate().map(|(h, p)| (h as f64 - mean).powi(2) * p).sum();
            assert!((total - 1.0).abs() < 1e-12, "{dispersion}: {total}");
            assert!((mean - mu).abs() < 1e-9, "{dispersion}: {mean}");
            assert!((var - (mu + dispersion * mu * mu)).abs() < 1e-6, "{dispersion}: {var}");
        }
        // More zeros than the Poisson law: a silent interval says less.
        let (mut nb, mut pois) = (vec![0.0; 9], vec![0.0; 9]);
        add_capped_law(3.0, 8, 1.0, 0.5, &mut nb);
        add_capped_law(3.0, 8, 1.0, 0.0, &mut pois);
        assert!(nb[0] > 2.0 * pois[0], "{} vs {}", nb[0], pois[0]);
        assert!((nb.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn sub_cell_hypotheses_average_back_to_the_cell_averaged_law() {
        let cfg = ModelConfig::default();
        let one = BeliefConfig {
            source_points: 3,
            wind_factors: vec![1.0],
            zero_p: vec![0.0],
            floor: 0.0,
            source_hypotheses: 1,
            ..BeliefConfig::default()
        };
        let subs = BeliefConfig { source_hypotheses: 3, ..one.clone() };
        let averaged = HitKernel::for_belief(&cfg, &one, 10.0).unwrap();
        let split = HitKernel::for_belief(&cfg, &subs, 10.0).unwrap();
        assert_eq!(split.atmospheres().len(), 9);
        assert_eq!(split.n_planes(), 9 * cfg.fluxes.len());
        let offsets: Vec<[f64; 2]> = split.atmospheres().iter().map(|a| a.source_offset_cells).collect();
        let has =
            |o: [f64; 2]| offsets.iter().any(|p| (p[0] - o[0]).abs() < 1e-12 && (p[1] - o[1]).abs() < 1e-12);
        assert!(has([-1.0 / 3.0, 1.0 / 3.0]) && has([0.0, 0.0]), "{offsets:?}");
        // The 9 sub-cell midpoints are the 3 x 3 points the averaged law uses:
        // the prior-weighted mixture of the sub-cell laws is that law.
        for f in 0..cfg.fluxes.len() {
            for (di, dj) in [(0, 0), (1, 0), (-2, 1), (3, -3)] {
                for h in 0..averaged.n_hits() {
                    let (a, b) = (averaged.prob(h, f, di, dj), split.prob(h, f, di, dj));
                    assert!((a - b).abs() < 1e-12, "{h} at ({di}, {dj}): {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn one_nominal_atmosphere_and_a_point_source_is_the_papers_law() {
        let cfg = ModelConfig::default();
        let belief = BeliefConfig {
            source_points: 1,
            position_sd_m: 0.0,
            wind_factors: vec![1.0],
            zero_p: vec![0.0],
            floor: 0.0,
            dispersion: 0.0,
            source_hypotheses: 1,
            ..BeliefConfig::default()
        };
        let k = HitKernel::for_belief(&cfg, &belief, 10.0).unwrap();
        let paper = HitKernel::new(&cfg).unwrap();
        for f in 0..cfg.fluxes.len() {
            for (di, dj) in [(0, 0), (1, 0), (-3, 2), (2, 1)] {
                for h in 0..9 {
                    let (a, b) = (k.prob(h, f, di, dj), paper.prob(h, f, di, dj));
                    assert!((a - b).abs() < 1e-12, "{h} at ({di}, {dj}): {a} vs {b}");
                }
            }
        }
    }
}
