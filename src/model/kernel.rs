//! The capped-Poisson hit kernel, translation invariant over agent-source
//! offsets.
//!
//! `P(h | theta, x)` depends only on the flux and on the offset between the
//! agent and the source, so it is computed once for every offset of a
//! `(2N-1) × (2N-1)` window and sliced per agent cell. Internally the window
//! is indexed by `e = source - agent + (N-1)` so that the `N` sources of one
//! grid row are contiguous for a fixed agent cell; [`HitKernel::prob`] gives
//! the spec's orientation (`agent - source`).
//!
//! Three layouts are kept: probabilities and their logarithms as
//! `[h][flux][ei][ej]` for Bayes updates, and a packed
//! `[flux][ei][ej][lane]` copy whose lanes hold the hypothesis' hit entropy
//! and `P(0..=cap)` (each flux padded only to its own cap, in vectors of
//! four lanes), so one pass over the belief gives everything an
//! infotaxis decision needs.

use crate::config::{BeliefConfig, BeliefKind, HitCaps, ModelConfig};
use crate::grid::Cell;
use crate::model::field::{Atmosphere, FieldLaws};
use crate::model::plume::Plume;
use statrs::distribution::{Discrete, Poisson};
use wide::f64x4;

/// The logarithm stored for a probability of exactly zero. It is only ever
/// multiplied by a belief that is then exactly zero too, so its size does not
/// matter as long as it stays finite.
pub const LN_ZERO: f64 = -1.0e6;

/// Largest per-flux cap accepted (it sets the number of hit values).
pub const MAX_CAP: u32 = 1000;

/// The kernel cannot be built for this configuration.
#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    /// A flux is so strong that its automatic cap is unreasonably large.
    #[error("flux {phi} gives a hit cap of {cap}, above the limit of {MAX_CAP}")]
    CapTooLarge {
        /// The flux.
        phi: f64,
        /// The cap it gave.
        cap: f64,
    },
}

/// The hit kernel of one belief: the paper's capped-Poisson law, or the
/// field belief's cell-averaged laws over a set of atmospheres.
///
/// The belief's hypotheses are `(plane, i, j)` with one plane per
/// (atmosphere, flux) pair, plane `atmosphere * n_flux + flux`; the paper's
/// kernel has a single atmosphere, so its planes are its fluxes.
#[derive(Debug, Clone)]
pub struct HitKernel {
    n: usize,
    m: usize,
    fluxes: Vec<f64>,
    caps: Vec<u32>,
    paper_caps: Vec<u32>,
    atmospheres: Vec<Atmosphere>,
    paper: bool,
    nhits: usize,
    flux_base: Vec<usize>,
    flux_vecs: Vec<usize>,
    mu: Vec<f64>,
    prob: Vec<f64>,
    ln_prob: Vec<f64>,
    packed: Vec<f64x4>,
    /// With a tempered update: `P^t` and `t ln P`, laid out as `prob`.
    tempered: Option<(Vec<f64>, Vec<f64>)>,
    /// With a meandering plume: how its state moves between readings.
    meander: Option<Meander>,
    /// The cell's side in metres (what a radius in metres is measured in).
    cell_m: f64,
    /// The power every reading's likelihood enters the update with (1 =
    /// plain Bayes).
    temper_t: f64,
    /// The correlation of readings taken at one cell (0 = independent).
    repeat_rho: f64,
    /// Over how many of the latest readings a cell's readings count as
    /// correlated (0 = the whole survey).
    repeat_window: usize,
}

/// The meander's Markov chain: between two readings its state stays with
/// probability `stay`, else it is redrawn from `prior`.
#[derive(Debug, Clone, PartialEq)]
pub struct Meander {
    /// Probability of keeping the state.
    pub stay: f64,
    /// The stationary law over the states (the states of one hypothesis
    /// are consecutive atmospheres).
    pub prior: Vec<f64>,
}

/// The cell side a kernel made without a survey assumes, metres (the
/// survey's default `cell_m`).
pub const DEFAULT_CELL_M: f64 = 10.0;

/// Capped-Poisson probabilities of `0..=cap` hits for mean `mu`, written to
/// `out[..=cap]` (entries above the cap are set to zero). `mu = inf` puts
/// all mass in the top bin, `mu <= 0` all in zero hits.
pub fn capped_poisson(mu: f64, cap: usize, out: &mut [f64]) {
    out.fill(0.0);
    if mu.is_infinite() {
        out[cap] = 1.0;
        return;
    }
    if mu <= 0.0 {
        out[0] = 1.0;
        return;
    }
    let mut below = 0.0;
    if let Ok(pois) = Poisson::new(mu) {
        for (h, slot) in out.iter_mut().enumerate().take(cap) {
            *slot = pois.pmf(h as u64);
            below += *slot;
        }
    }
    out[cap] = (1.0 - below).max(0.0);
}

/// The paper's automatic caps, `ceil(mu1 + sqrt(mu1))` per flux.
pub fn auto_caps(cfg: &ModelConfig) -> Result<Vec<u32>, KernelError> {
    let plume = Plume::new(cfg);
    match &cfg.hit_caps {
        HitCaps::Explicit(c) => Ok(c.clone()),
        HitCaps::Auto(_) => cfg
            .fluxes
            .iter()
            .map(|&phi| {
                let mu1 = plume.mean_hits(phi, 1.0, 1.0);
                let cap = (mu1 + mu1.sqrt()).ceil().max(1.0);
                if cap > f64::from(MAX_CAP) || cap.is_nan() {
                    Err(KernelError::CapTooLarge { phi, cap })
                } else {
                    Ok(cap as u32)
                }
            })
            .collect(),
    }
}

impl HitKernel {
    /// The paper's kernel for a validated configuration.
    pub fn new(cfg: &ModelConfig) -> Result<Self, KernelError> {
        let plume = Plume::new(cfg);
        let caps = auto_caps(cfg)?;
        let law = |plane: usize, di: f64, dj: f64, cap: usize, col: &mut [f64]| {
            capped_poisson(plume.mean_hits_at_offset(cfg.fluxes[plane], di, dj), cap, col);
        };
        Ok(Self::build(cfg, caps.clone(), caps, vec![Atmosphere::NOMINAL], true, law))
    }

    /// The kernel of `belief`: the paper's for [`BeliefKind::Paper`], else
    /// the field belief's with the sensor's position error converted to
    /// cells with `cell_m`, the cell size in metres.
    pub fn for_belief(cfg: &ModelConfig, belief: &BeliefConfig, cell_m: f64) -> Result<Self, KernelError> {
        let mut k = match belief.kind {
            BeliefKind::Paper => Self::new(cfg)?,
            BeliefKind::Field => {
                let caps = auto_caps(cfg)?;
                let field = FieldLaws::new(cfg, belief, cell_m, &caps);
                // Every plane holds every observable value (the floor's).
                let top = caps.iter().copied().max().unwrap_or(1);
                let atmospheres = field.atmospheres().to_vec();
                let law = |p, di, dj, c, col: &mut [f64]| field.law(p, di, dj, c, col);
                let mut k = Self::build(cfg, vec![top; cfg.fluxes.len()], caps, atmospheres, false, law);
                k.temper(belief.temper);
                k.temper_t = belief.temper;
                k.repeat_rho = belief.repeat_correlation;
                k.repeat_window = belief.repeat_window;
                let prior = crate::model::field::meander_prior(belief);
                if prior.len() > 1 && belief.meander_stay < 1.0 {
                    k.meander = Some(Meander { stay: belief.meander_stay, prior });
                }
                k
            }
        };
        k.cell_m = cell_m;
        Ok(k)
    }

    /// Lays out the kernel from `law(plane, di, dj, cap, out)`, which writes
    /// `P(0..=cap)` for the offset `di = i_agent - i_source` (cells).
    fn build(
        cfg: &ModelConfig,
        caps: Vec<u32>,
        paper_caps: Vec<u32>,
        atmospheres: Vec<Atmosphere>,
        paper: bool,
        law: impl Fn(usize, f64, f64, usize, &mut [f64]),
    ) -> Self {
        let plume = Plume::new(cfg);
        let n = cfg.grid_size;
        let m = 2 * n - 1;
        let nf = cfg.fluxes.len();
        let planes = nf * atmospheres.len();
        let nhits = caps.iter().copied().max().unwrap_or(1) as usize + 1;
        // Plane p's entries hold its hit entropy and P(0..=cap): cap + 2
        // lanes, rounded up to whole vectors of four.
        let flux_vecs: Vec<usize> = (0..planes).map(|p| (caps[p % nf] as usize + 2).div_ceil(4)).collect();
        let flux_base: Vec<usize> = flux_vecs
            .iter()
            .scan(0, |acc, &v| {
                let base = *acc;
                *acc += v * m * m;
                Some(base)
            })
            .collect();
        let cells = planes * m * m;
        let mut mu = vec![0.0; nf * m * m];
        let mut prob = vec![0.0; nhits * cells];
        let mut ln_prob = vec![0.0; nhits * cells];
        let mut packed = vec![0.0; 4 * flux_vecs.iter().map(|v| v * m * m).sum::<usize>()];
        let mut col = vec![0.0; nhits];
        let half = (n - 1) as f64;
        for plane in 0..planes {
            let (f, cap) = (plane % nf, caps[plane % nf] as usize);
            for ei in 0..m {
                for ej in 0..m {
                    // e = source - agent + (N-1), so agent - source = (N-1) - e.
                    let (di, dj) = (half - ei as f64, half - ej as f64);
                    let idx = (plane * m + ei) * m + ej;
                    if plane < nf {
                        mu[idx] = plume.mean_hits_at_offset(cfg.fluxes[f], di, dj);
                    }
                    col.fill(0.0);
                    law(plane, di, dj, cap, &mut col);
                    let entry = 4 * (flux_base[plane] + (ei * m + ej) * flux_vecs[plane]);
                    let mut hit_entropy = 0.0;
                    for (h, &p) in col.iter().enumerate() {
                        let lp = if p > 0.0 { p.ln() } else { LN_ZERO };
                        prob[h * cells + idx] = p;
                        ln_prob[h * cells + idx] = lp;
                        if h <= cap {
                            packed[entry + 1 + h] = p;
                        }
                        if p > 0.0 {
                            hit_entropy -= p * lp;
                        }
                    }
                    packed[entry] = hit_entropy;
                }
            }
        }
        let packed = packed.chunks_exact(4).map(|c| f64x4::from([c[0], c[1], c[2], c[3]])).collect();
        HitKernel {
            n,
            m,
            fluxes: cfg.fluxes.clone(),
            caps,
            paper_caps,
            atmospheres,
            paper,
            nhits,
            flux_base,
            flux_vecs,
            mu,
            prob,
            ln_prob,
            packed,
            tempered: None,
            meander: None,
            cell_m: DEFAULT_CELL_M,
            temper_t: 1.0,
            repeat_rho: 0.0,
            repeat_window: 0,
        }
    }

    /// Over how many of the latest readings (every member's, in a fleet)
    /// a cell's earlier readings count for [`Self::repeat_power`]; 0 = the
    /// whole survey.
    pub fn repeat_window(&self) -> usize {
        self.repeat_window
    }

    /// The power the likelihood of a reading at a cell already sampled
    /// `earlier` times (within the window) enters the update with, when it differs from the
    /// first reading's (`temper`): readings at one place share the plume's
    /// puffs and the model's error there, so with correlation `rho` the
    /// `n` readings of a cell count as `n / (1 + (n - 1) rho)` independent
    /// ones and the next adds the difference (an equicorrelated effective
    /// sample size; it never exceeds `1 / rho` per cell).
    pub fn repeat_power(&self, earlier: usize) -> Option<f64> {
        if earlier == 0 || self.repeat_rho <= 0.0 {
            return None;
        }
        let rho = self.repeat_rho;
        let eff = |n: f64| n / (1.0 + (n - 1.0) * rho);
        let m = earlier as f64;
        Some(self.temper_t * (eff(m + 1.0) - eff(m)))
    }

    /// The cell's side in metres: the survey's `cell_m` for a kernel made
    /// by [`Self::for_belief`], [`DEFAULT_CELL_M`] for [`Self::new`].
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// The meander's chain, if the belief has one.
    pub fn meander(&self) -> Option<&Meander> {
        self.meander.as_ref()
    }

    /// Tempers the Bayes update: each reading's likelihood enters raised
    /// to the power `t` in (0, 1] (a reading counts as `t` of an
    /// independent one; the planners' predictive laws are unchanged).
    fn temper(&mut self, t: f64) {
        if t >= 1.0 {
            self.tempered = None;
            return;
        }
        let ln: Vec<f64> = self.ln_prob.iter().map(|&l| (t * l).max(LN_ZERO)).collect();
        let p = ln.iter().map(|&l| if l <= LN_ZERO { 0.0 } else { l.exp() }).collect();
        self.tempered = Some((p, ln));
    }

    /// The likelihood of `h` hits as the Bayes update applies it, over the
    /// window (`[plane][ei][ej]`), with its logarithm: the kernel's law, or
    /// that law tempered.
    pub fn update_planes(&self, h: usize) -> (&[f64], &[f64]) {
        let len = self.window_len();
        let r = h * len..(h + 1) * len;
        match &self.tempered {
            Some((p, ln)) => (&p[r.clone()], &ln[r]),
            None => (&self.prob[r.clone()], &self.ln_prob[r]),
        }
    }

    /// Grid cells per side (`N`).
    pub fn grid_size(&self) -> usize {
        self.n
    }

    /// Number of flux hypotheses.
    pub fn n_flux(&self) -> usize {
        self.fluxes.len()
    }

    /// The flux values.
    pub fn fluxes(&self) -> &[f64] {
        &self.fluxes
    }

    /// Number of source hypotheses (`N * N * Nflux`), atmospheres summed out.
    pub fn n_hypotheses(&self) -> usize {
        self.n * self.n * self.fluxes.len()
    }

    /// The atmospheres (one, nominal, for the paper's kernel).
    pub fn atmospheres(&self) -> &[Atmosphere] {
        &self.atmospheres
    }

    /// Planes of hypotheses: one per (atmosphere, flux).
    pub fn n_planes(&self) -> usize {
        self.fluxes.len() * self.atmospheres.len()
    }

    /// Number of observable hit values (`max cap + 1`).
    pub fn n_hits(&self) -> usize {
        self.nhits
    }

    /// The per-flux caps `hmax(phi)` (the field belief's are all the
    /// largest of the paper's).
    pub fn caps(&self) -> &[u32] {
        &self.caps
    }

    /// The paper's per-flux caps, whichever belief this kernel is for (a
    /// source-centred world's readings saturate there).
    pub fn paper_caps(&self) -> &[u32] {
        &self.paper_caps
    }

    /// Whether this is the paper's kernel (not a field belief's).
    pub fn is_paper(&self) -> bool {
        self.paper
    }

    /// Mean hits in the spec's orientation (`di = i_agent - i_source`,
    /// `-(N-1)..=N-1`) of the nominal plume, source at the cell's centre;
    /// infinite on the source.
    pub fn mean_hits(&self, flux: usize, di: isize, dj: isize) -> f64 {
        self.mu[self.spec_index(flux, di, dj)]
    }

    /// `P(h | flux, offset)` in the spec's orientation, averaged over the
    /// atmospheres with their prior.
    pub fn prob(&self, h: usize, flux: usize, di: isize, dj: isize) -> f64 {
        self.atmospheres.iter().enumerate().map(|(a, atm)| atm.prior * self.prob_in(h, a, flux, di, dj)).sum()
    }

    /// `P(h | flux, offset)` under the atmosphere `atm` alone (an index into
    /// [`Self::atmospheres`]), in the orientation of [`Self::prob`].
    pub fn prob_in(&self, h: usize, atm: usize, flux: usize, di: isize, dj: isize) -> f64 {
        let base = h * self.window_len() + self.spec_index(flux, di, dj);
        self.prob[base + atm * self.fluxes.len() * self.m * self.m]
    }

    fn spec_index(&self, flux: usize, di: isize, dj: isize) -> usize {
        let half = (self.n - 1) as isize;
        let ei = (half - di) as usize;
        let ej = (half - dj) as usize;
        (flux * self.m + ei) * self.m + ej
    }

    fn window_len(&self) -> usize {
        self.n_planes() * self.m * self.m
    }

    /// Side of the offset window (`2N - 1`).
    pub fn window_side(&self) -> usize {
        self.m
    }

    /// Window index of source `(0, 0)` for an agent in `cell`; source
    /// `(i, j)` is at `origin + i*M + j` with `M` = [`Self::window_side`]
    /// (within one plane).
    pub fn origin(&self, cell: Cell) -> usize {
        (self.n - 1 - cell.i) * self.m + (self.n - 1 - cell.j)
    }

    /// For an agent in `cell`, calls `f(belief_row, window_row)` for every
    /// grid row of every plane: `belief_row` is the flat hypothesis index of
    /// the row's first source, `window_row` the matching window index. Both
    /// rows are `N` long.
    #[inline]
    pub fn for_each_row(&self, cell: Cell, mut f: impl FnMut(usize, usize)) {
        let origin = self.origin(cell);
        for plane in 0..self.n_planes() {
            for row in 0..self.n {
                f((plane * self.n + row) * self.n, plane * self.m * self.m + origin + row * self.m);
            }
        }
    }

    /// Probabilities of `h` hits over the whole window, `[plane][ei][ej]`.
    pub fn prob_plane(&self, h: usize) -> &[f64] {
        let len = self.window_len();
        &self.prob[h * len..(h + 1) * len]
    }

    /// Log-probabilities of `h` hits over the window ([`LN_ZERO`] for zero).
    pub fn ln_prob_plane(&self, h: usize) -> &[f64] {
        let len = self.window_len();
        &self.ln_prob[h * len..(h + 1) * len]
    }

    /// Lanes of the widest packed entry (a multiple of 4): the hit entropy,
    /// then `P(0..Nhits)`, then zero padding.
    pub fn lanes(&self) -> usize {
        4 * self.flux_vecs.iter().copied().max().unwrap_or(1)
    }

    /// Vectors of four lanes per packed entry of plane `p`: its hit entropy
    /// and `P(0..=cap)`, zero padded.
    pub fn flux_vectors(&self, p: usize) -> usize {
        self.flux_vecs[p]
    }

    /// Plane `p`'s packed `[ei][ej][vector]` window, [`Self::flux_vectors`]
    /// vectors per entry.
    pub fn packed_flux(&self, p: usize) -> &[f64x4] {
        let len = self.flux_vecs[p] * self.m * self.m;
        &self.packed[self.flux_base[p]..self.flux_base[p] + len]
    }

    /// Hit distribution `P(0..=cap)` for hypothesis `hyp` (flat index
    /// `plane*N*N + i*N + j`) seen from an agent in `cell`; counts above the
    /// cap have probability zero and are left out.
    pub fn hit_distribution(&self, hyp: usize, cell: Cell) -> &[f64] {
        let n2 = self.n * self.n;
        let (plane, rest) = (hyp / n2, hyp % n2);
        let (i, j) = (rest / self.n, rest % self.n);
        let idx = self.origin(cell) + i * self.m + j;
        let entry = 4 * (self.flux_base[plane] + idx * self.flux_vecs[plane]);
        let flat: &[f64] = bytemuck::cast_slice(&self.packed);
        &flat[entry + 1..entry + 2 + self.caps[plane % self.fluxes.len()] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_caps_and_normalisation() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        assert_eq!(k.caps(), &[3, 4, 6, 7, 8]);
        assert_eq!(k.n_hits(), 9);
        for f in 0..5 {
            for di in -10..=10 {
                for dj in -10..=10 {
                    let s: f64 = (0..9).map(|h| k.prob(h, f, di, dj)).sum();
                    assert!((s - 1.0).abs() < 1e-12);
                }
            }
        }
        // On the source all mass is in the flux's top bin.
        assert_eq!(k.prob(3, 0, 0, 0), 1.0);
        assert_eq!(k.prob(8, 4, 0, 0), 1.0);
    }

    #[test]
    fn hit_distribution_matches_spec_orientation() {
        let k = HitKernel::new(&ModelConfig::default()).unwrap();
        let agent = Cell { i: 7, j: 2 };
        let hyp = 2 * 121 + 3 * 11 + 4; // flux index 2, source (3, 4)
        let d = k.hit_distribution(hyp, agent);
        for (h, &p) in d.iter().enumerate() {
            assert_eq!(p, k.prob(h, 2, 7 - 3, 2 - 4));
        }
    }
}
