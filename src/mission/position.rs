//! The answer in metres: where the source is and how far around that point
//! its posterior mass lies, from the belief's mass over source positions
//! ([`crate::locate`]: the estimate, the mass within the stop rule's
//! radius, the radii and the credible regions' areas), placed in the world
//! by the survey's grid.

use crate::belief::Belief;
use crate::locate::PositionMass;
use crate::mission::grid_map::GridMap;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};

/// Where the source is, in metres, and how sure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositionAnswer {
    /// The estimate, local NED north of home, metres.
    pub north_m: f64,
    /// The estimate, local NED east of home, metres.
    pub east_m: f64,
    /// Latitude of the estimate, when the vehicle reported a global position.
    pub lat_deg: Option<f64>,
    /// Longitude of the estimate, likewise.
    pub lon_deg: Option<f64>,
    /// The radius the estimate was made for (the stop rule's `radius_m`),
    /// metres; 0 in logs written before it was recorded.
    #[serde(default)]
    pub radius_m: f64,
    /// The posterior mass within `radius_m` of the estimate: what the
    /// position stop rule states.
    #[serde(default)]
    pub within_radius_p: f64,
    /// The radius around the estimate that holds 50% of the posterior, m.
    pub radius_50_m: f64,
    /// ... 90%.
    pub radius_90_m: f64,
    /// ... 95%.
    pub radius_95_m: f64,
    /// Area of the smallest set of positions holding 50%, m².
    pub area_50_m2: f64,
    /// ... 90%.
    pub area_90_m2: f64,
    /// The flux's 90% interval (marginal over position and atmosphere):
    /// the 5% and 95% quantiles of the flux marginal.
    pub flux_90: [f64; 2],
}

/// The position answer of `belief` (over `kernel`'s hypotheses) for a
/// radius of `radius_m`, placed by `map`; `global` is the vehicle's latest
/// (lat, lon, local NED) fix.
pub fn answer(
    belief: &Belief,
    kernel: &HitKernel,
    map: &GridMap,
    radius_m: f64,
    global: Option<(f64, f64, [f64; 3])>,
) -> PositionAnswer {
    let pm = PositionMass::of(belief, kernel);
    let at = pm.locate(radius_m / map.cell_m);
    let ne_m = map.fractional_ne_m(at.ij[0], at.ij[1]);
    let radii = pm.radii(at.ij, &[0.5, 0.9, 0.95]);
    let areas = pm.areas(&[0.5, 0.9]);
    let (lat_deg, lon_deg) = lat_lon(ne_m, global);
    let m2 = map.cell_m * map.cell_m;
    PositionAnswer {
        north_m: ne_m[0],
        east_m: ne_m[1],
        lat_deg,
        lon_deg,
        radius_m,
        within_radius_p: at.within_p,
        radius_50_m: radii[0] * map.cell_m,
        radius_90_m: radii[1] * map.cell_m,
        radius_95_m: radii[2] * map.cell_m,
        area_50_m2: areas[0] * m2,
        area_90_m2: areas[1] * m2,
        flux_90: flux_interval(&belief.marginal_flux(), kernel.fluxes(), 0.9),
    }
}

/// Latitude and longitude of the local NED point `ne_m`, from the vehicle's
/// latest (lat, lon, local NED) fix (a flat earth over the survey's extent).
pub fn lat_lon(ne_m: [f64; 2], global: Option<(f64, f64, [f64; 3])>) -> (Option<f64>, Option<f64>) {
    let Some((lat, lon, pos)) = global else { return (None, None) };
    let r = 6_378_137.0;
    let lat2 = lat + ((ne_m[0] - pos[0]) / r).to_degrees();
    let lon2 = lon + ((ne_m[1] - pos[1]) / (r * lat.to_radians().cos())).to_degrees();
    (Some(lat2), Some(lon2))
}

/// The central interval of `level` of a discrete marginal over `values`.
pub fn flux_interval(marginal: &[f64], values: &[f64], level: f64) -> [f64; 2] {
    let total: f64 = marginal.iter().sum();
    let tail = (1.0 - level) / 2.0 * total;
    let (mut acc, mut lo) = (0.0, values.first().copied().unwrap_or(0.0));
    for (m, v) in marginal.iter().zip(values) {
        acc += m;
        if acc > tail {
            lo = *v;
            break;
        }
    }
    let (mut acc, mut hi) = (0.0, values.last().copied().unwrap_or(0.0));
    for (m, v) in marginal.iter().zip(values).rev() {
        acc += m;
        if acc > tail {
            hi = *v;
            break;
        }
    }
    [lo, hi]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    fn map() -> GridMap {
        GridMap {
            origin_ne_m: [0.0, 0.0],
            start: Cell::new(5, 5),
            grid_size: 11,
            cell_m: 10.0,
            wind_from_deg: 270.0,
            altitude_m: 10.0,
        }
    }

    #[test]
    fn the_answer_is_the_estimate_in_metres_with_its_radii() {
        let cfg = crate::config::ModelConfig::default();
        let belief = crate::config::BeliefConfig { source_hypotheses: 2, ..Default::default() };
        let k = HitKernel::for_belief(&cfg, &belief, 10.0).unwrap();
        let (b, _) = Belief::replayed(&k, &[[5, 5, 0], [4, 5, 3], [3, 5, 6], [3, 5, 5], [2, 5, 2]]).unwrap();
        let a = answer(&b, &k, &map(), 5.0, None);
        let at = PositionMass::of(&b, &k).locate(0.5);
        let ne = map().fractional_ne_m(at.ij[0], at.ij[1]);
        assert!((a.north_m - ne[0]).abs() < 1e-9 && (a.east_m - ne[1]).abs() < 1e-9, "{a:?}");
        assert!((a.within_radius_p - at.within_p).abs() < 1e-12 && a.radius_m == 5.0);
        assert!(a.radius_50_m <= a.radius_90_m && a.radius_90_m <= a.radius_95_m, "{a:?}");
        assert!(a.area_50_m2 <= a.area_90_m2 && a.area_90_m2 <= 121.0 * 100.0, "{a:?}");
        assert!(a.lat_deg.is_none());
    }

    #[test]
    fn the_flux_interval_holds_ninety_percent() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(flux_interval(&[0.0, 0.0, 1.0, 0.0, 0.0], &v, 0.9), [3.0, 3.0]);
        assert_eq!(flux_interval(&[0.2, 0.2, 0.2, 0.2, 0.2], &v, 0.9), [1.0, 5.0]);
        assert_eq!(flux_interval(&[0.04, 0.9, 0.06, 0.0, 0.0], &v, 0.9), [2.0, 3.0]);
    }
}
