//! The answer in metres: where the source is and how far around that point
//! its posterior mass lies, from the belief's mass over source positions.
//!
//! Each (cell, sub-cell) hypothesis spreads its mass evenly over its square
//! (the whole cell for the cell-averaged field belief and the paper's; a
//! sub-cell with `belief.source_hypotheses = K > 1`), sampled on a lattice
//! of points. The estimate is the mass-weighted mean of the points within
//! one and a half cells of itself (a mean shift from the densest point); a radius is the smallest
//! distance from it that holds a share of the mass; a region's area is that
//! of the smallest set of points (densest first) that holds its share.

use crate::belief::Belief;
use crate::mission::grid_map::GridMap;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};

/// Lattice points per cell side.
pub const POINTS_PER_CELL: usize = 8;
/// The estimate averages the points within this many cells of itself.
pub const LOCAL_CELLS: f64 = 1.5;
/// Steps of that average (a mean shift from the densest point).
pub const MEAN_SHIFT_STEPS: usize = 8;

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

/// The position answer of `belief` (over `kernel`'s hypotheses) placed by
/// `map`; `global` is the vehicle's latest (lat, lon, local NED) fix.
pub fn answer(
    belief: &Belief,
    kernel: &HitKernel,
    map: &GridMap,
    global: Option<(f64, f64, [f64; 3])>,
) -> PositionAnswer {
    let s = summarise(&lattice(belief, kernel, map), map.cell_m);
    let (lat_deg, lon_deg) = lat_lon(s.ne_m, global);
    PositionAnswer {
        north_m: s.ne_m[0],
        east_m: s.ne_m[1],
        lat_deg,
        lon_deg,
        radius_50_m: s.radius_m[0],
        radius_90_m: s.radius_m[1],
        radius_95_m: s.radius_m[2],
        area_50_m2: s.area_m2[0],
        area_90_m2: s.area_m2[1],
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

/// The geometry of a posterior over positions.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Summary {
    ne_m: [f64; 2],
    /// Radii holding 50, 90 and 95%.
    radius_m: [f64; 3],
    /// Areas of the densest sets holding 50 and 90%.
    area_m2: [f64; 2],
}

fn summarise(points: &[Point], cell_m: f64) -> Summary {
    let (centre, _) = points.iter().fold(([0.0; 2], f64::NEG_INFINITY), |best, p| {
        let density = p.mass / p.area_m2;
        if density > best.1 { (p.ne, density) } else { best }
    });
    let local = LOCAL_CELLS * cell_m;
    let mut est = centre;
    for _ in 0..MEAN_SHIFT_STEPS {
        let (mut w, mut n, mut e) = (0.0, 0.0, 0.0);
        for p in points.iter().filter(|p| dist(p.ne, est) <= local) {
            w += p.mass;
            n += p.mass * p.ne[0];
            e += p.mass * p.ne[1];
        }
        if w > 0.0 {
            est = [n / w, e / w];
        }
    }
    let mut by_distance: Vec<(f64, f64)> = points.iter().map(|p| (dist(p.ne, est), p.mass)).collect();
    by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = by_distance.iter().map(|d| d.1).sum();
    let radius = |q: f64| {
        let mut acc = 0.0;
        for &(d, m) in &by_distance {
            acc += m;
            if acc >= q * total {
                return d;
            }
        }
        by_distance.last().map_or(0.0, |d| d.0)
    };
    let mut by_density: Vec<(f64, f64)> = points.iter().map(|p| (p.mass / p.area_m2, p.area_m2)).collect();
    by_density.sort_by(|a, b| b.0.total_cmp(&a.0));
    let area = |q: f64| {
        let (mut acc, mut a) = (0.0, 0.0);
        for &(density, area) in &by_density {
            if acc >= q * total {
                break;
            }
            acc += density * area;
            a += area;
        }
        a
    };
    Summary { ne_m: est, radius_m: [radius(0.5), radius(0.9), radius(0.95)], area_m2: [area(0.5), area(0.9)] }
}

struct Point {
    ne: [f64; 2],
    mass: f64,
    area_m2: f64,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The posterior over positions as lattice points, each with its mass.
fn lattice(belief: &Belief, kernel: &HitKernel, map: &GridMap) -> Vec<Point> {
    let n = belief.grid_size();
    let n2 = n * n;
    let fluxes = kernel.fluxes().len();
    let atmospheres = kernel.atmospheres();
    // The distinct sub-cell offsets and the mass of each (offset, cell).
    let mut offsets: Vec<[f64; 2]> = Vec::new();
    let mut mass: Vec<Vec<f64>> = Vec::new();
    for (plane, chunk) in belief.probs().chunks_exact(n2).enumerate() {
        let off = atmospheres.get(plane / fluxes).map_or([0.0, 0.0], |a| a.source_offset_cells);
        let k = offsets.iter().position(|o| *o == off).unwrap_or_else(|| {
            offsets.push(off);
            mass.push(vec![0.0; n2]);
            offsets.len() - 1
        });
        for (m, q) in mass[k].iter_mut().zip(chunk) {
            *m += q;
        }
    }
    points(n, &offsets, &mass, map)
}

/// Lattice points of `mass[k][i * n + j]`, the mass of the sub-cell at
/// `offsets[k]` (cells from the centre) of cell `(i, j)`.
fn points(n: usize, offsets: &[[f64; 2]], mass: &[Vec<f64>], map: &GridMap) -> Vec<Point> {
    let side = 1.0 / (offsets.len() as f64).sqrt().round().max(1.0);
    let per_side = (POINTS_PER_CELL as f64 * side).ceil().max(1.0) as usize;
    let step = side / per_side as f64;
    let area_m2 = (step * map.cell_m).powi(2);
    let mut points = Vec::with_capacity(offsets.len() * n * n * per_side * per_side);
    for (off, m) in offsets.iter().zip(mass) {
        for (c, &q) in m.iter().enumerate() {
            let (i, j) = ((c / n) as f64 + off[0], (c % n) as f64 + off[1]);
            let share = q / (per_side * per_side) as f64;
            for a in 0..per_side {
                for b in 0..per_side {
                    let di = -side / 2.0 + step * (a as f64 + 0.5);
                    let dj = -side / 2.0 + step * (b as f64 + 0.5);
                    points.push(Point { ne: map.fractional_ne_m(i + di, j + dj), mass: share, area_m2 });
                }
            }
        }
    }
    points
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
    fn one_cell_sure_is_its_centre_and_a_disk_of_its_area() {
        let mut m = vec![0.0; 121];
        m[3 * 11 + 2] = 1.0;
        let s = summarise(&points(11, &[[0.0, 0.0]], &[m], &map()), 10.0);
        let centre = map().cell_ne_m(Cell::new(3, 2));
        assert!(dist(s.ne_m, centre) < 1e-9, "{s:?}");
        // Half a 10 m square lies within 3.99 m of its centre.
        assert!((s.radius_m[0] - 3.99).abs() < 0.4, "{s:?}");
        assert!(
            s.radius_m[0] < s.radius_m[1] && s.radius_m[1] <= s.radius_m[2] && s.radius_m[2] < 7.1,
            "{s:?}"
        );
        assert!((s.area_m2[0] - 50.0).abs() < 2.0 && (s.area_m2[1] - 90.0).abs() < 2.0, "{s:?}");
    }

    #[test]
    fn two_neighbours_share_the_estimate_and_sub_cells_are_finer() {
        let mut m = vec![0.0; 121];
        m[3 * 11 + 2] = 0.5;
        m[3 * 11 + 3] = 0.5;
        let s = summarise(&points(11, &[[0.0, 0.0]], &[m], &map()), 10.0);
        let mid = map().fractional_ne_m(3.0, 2.5);
        assert!(dist(s.ne_m, mid) < 1e-6, "{s:?}");
        // The same mass in one 2x2 sub-cell: a quarter of the area.
        let offsets = [[-0.25, -0.25], [-0.25, 0.25], [0.25, -0.25], [0.25, 0.25]];
        let mut subs = vec![vec![0.0; 121]; 4];
        subs[3][3 * 11 + 2] = 1.0;
        let s = summarise(&points(11, &offsets, &subs, &map()), 10.0);
        assert!((s.area_m2[0] - 12.5).abs() < 1.0, "{s:?}");
        assert!(dist(s.ne_m, map().fractional_ne_m(3.25, 2.25)) < 1e-6, "{s:?}");
    }

    #[test]
    fn the_flux_interval_holds_ninety_percent() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(flux_interval(&[0.0, 0.0, 1.0, 0.0, 0.0], &v, 0.9), [3.0, 3.0]);
        assert_eq!(flux_interval(&[0.2, 0.2, 0.2, 0.2, 0.2], &v, 0.9), [1.0, 5.0]);
        assert_eq!(flux_interval(&[0.04, 0.9, 0.06, 0.0, 0.0], &v, 0.9), [2.0, 3.0]);
    }
}
