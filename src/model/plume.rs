//! Mean number of hits per sampling interval (paper Eq. 1, wind along `+i`).

use crate::config::ModelConfig;

/// The plume constants that set the mean hit rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plume {
    /// Wind speed `V`.
    pub wind_speed: f64,
    /// Diffusivity `D`.
    pub diffusivity: f64,
    /// Dispersion length `lambda`, in cells.
    pub lambda: f64,
    /// Agent radius `r`, in cells.
    pub agent_radius: f64,
}

impl Plume {
    /// The plume of a (validated) model configuration.
    pub fn new(cfg: &ModelConfig) -> Self {
        Plume {
            wind_speed: cfg.wind_speed,
            diffusivity: cfg.diffusivity,
            lambda: cfg.lambda(),
            agent_radius: cfg.agent_radius,
        }
    }

    /// Mean hits for flux `phi` at distance `dist_cells` from the source, of
    /// which `down_cells` downwind (`i_agent - i_source`, negative upwind).
    ///
    /// `mu = phi / ln(lambda/r) * exp(down V / 2D) * K0(dist / lambda)`;
    /// infinite at `dist_cells == 0`.
    pub fn mean_hits(&self, phi: f64, dist_cells: f64, down_cells: f64) -> f64 {
        if dist_cells <= 0.0 {
            return f64::INFINITY;
        }
        let k0 = puruspe::Kn(0, dist_cells / self.lambda);
        let advection = (down_cells * self.wind_speed / (2.0 * self.diffusivity)).exp();
        phi / (self.lambda / self.agent_radius).ln() * advection * k0
    }

    /// Mean hits at an agent-source offset in cells (`di = i_agent - i_source`).
    pub fn mean_hits_at_offset(&self, phi: f64, di: f64, dj: f64) -> f64 {
        self.mean_hits(phi, di.hypot(dj), di)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_constants() {
        let p = Plume::new(&ModelConfig::default());
        assert!((p.lambda - 1.999_999_8).abs() < 1e-6);
        assert!(p.mean_hits(1.0, 0.0, 0.0).is_infinite());
        // Downwind is stronger than upwind at the same distance.
        assert!(p.mean_hits(1.0, 1.0, 1.0) > p.mean_hits(1.0, 1.0, -1.0));
    }

    #[test]
    fn no_wind_is_isotropic() {
        let cfg = ModelConfig { wind_speed: 0.0, diffusivity: 1.0, ..Default::default() };
        let p = Plume::new(&cfg);
        let a = p.mean_hits_at_offset(2.0, 2.0, 0.0);
        let b = p.mean_hits_at_offset(2.0, -2.0, 0.0);
        assert!((a - b).abs() < 1e-15 && a.is_finite() && a > 0.0);
    }
}
