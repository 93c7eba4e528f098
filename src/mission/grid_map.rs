//! Grid to world: where each model cell is in local NED.
//!
//! The start cell sits at the origin (the take-off point unless configured).
//! The grid is rotated so that the model's wind axis `+i` points downwind of
//! the configured wind direction (`wind_from_deg`, the meteorological "from"
//! convention, degrees clockwise from north) and `+j` points to the right of
//! downwind (90° clockwise from it). Cell size in metres.

use crate::grid::Cell;
use crate::link::Setpoint;
use serde::{Deserialize, Serialize};

/// The placement of the grid in the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridMap {
    /// North/east of the start cell's centre, metres.
    pub origin_ne_m: [f64; 2],
    /// The start cell.
    pub start: Cell,
    /// Cells per side.
    pub grid_size: usize,
    /// Cell side, metres.
    pub cell_m: f64,
    /// Wind "from" direction, degrees clockwise from north.
    pub wind_from_deg: f64,
    /// Survey altitude above home, metres.
    pub altitude_m: f64,
}

impl GridMap {
    /// Unit vectors (north, east) of the grid's `+i` (downwind) and `+j` axes.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let to = (self.wind_from_deg + 180.0).to_radians();
        let i_axis = [to.cos(), to.sin()];
        let j_axis = [-i_axis[1], i_axis[0]];
        (i_axis, j_axis)
    }

    /// North/east of the centre of `cell`, metres.
    pub fn cell_ne_m(&self, cell: Cell) -> [f64; 2] {
        self.fractional_ne_m(cell.i as f64, cell.j as f64)
    }

    /// North/east of fractional grid coordinates (cell centres at integers).
    pub fn fractional_ne_m(&self, i: f64, j: f64) -> [f64; 2] {
        let (u, v) = self.axes();
        let di = (i - self.start.i as f64) * self.cell_m;
        let dj = (j - self.start.j as f64) * self.cell_m;
        [self.origin_ne_m[0] + di * u[0] + dj * v[0], self.origin_ne_m[1] + di * u[1] + dj * v[1]]
    }

    /// Fractional grid coordinates `(i, j)` of a north/east position.
    pub fn ne_to_grid(&self, ne_m: [f64; 2]) -> (f64, f64) {
        let (u, v) = self.axes();
        let d = [ne_m[0] - self.origin_ne_m[0], ne_m[1] - self.origin_ne_m[1]];
        let i = (d[0] * u[0] + d[1] * u[1]) / self.cell_m + self.start.i as f64;
        let j = (d[0] * v[0] + d[1] * v[1]) / self.cell_m + self.start.j as f64;
        (i, j)
    }

    /// The position setpoint of `cell` at survey altitude.
    pub fn setpoint(&self, cell: Cell) -> Setpoint {
        let ne = self.cell_ne_m(cell);
        Setpoint { north_m: ne[0] as f32, east_m: ne[1] as f32, down_m: -self.altitude_m as f32 }
    }

    /// Whether a north/east position lies within the grid's cells plus
    /// `margin_m` (the geofence).
    pub fn inside(&self, ne_m: [f64; 2], margin_m: f64) -> bool {
        let (i, j) = self.ne_to_grid(ne_m);
        let m = margin_m / self.cell_m + 0.5;
        let hi = self.grid_size as f64 - 1.0;
        (-m..=hi + m).contains(&i) && (-m..=hi + m).contains(&j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(wind_from_deg: f64) -> GridMap {
        GridMap {
            origin_ne_m: [100.0, -50.0],
            start: Cell::new(5, 5),
            grid_size: 11,
            cell_m: 10.0,
            wind_from_deg,
            altitude_m: 12.0,
        }
    }

    #[test]
    fn wind_from_west_puts_downwind_east() {
        let m = map(270.0);
        let ne = m.cell_ne_m(Cell::new(6, 5));
        assert!((ne[0] - 100.0).abs() < 1e-9 && (ne[1] + 40.0).abs() < 1e-9, "{ne:?}");
        // +j is to the right of downwind (east): south.
        let ne = m.cell_ne_m(Cell::new(5, 6));
        assert!((ne[0] - 90.0).abs() < 1e-9 && (ne[1] + 50.0).abs() < 1e-9, "{ne:?}");
        assert_eq!(m.setpoint(Cell::new(5, 5)).down_m, -12.0);
    }

    #[test]
    fn round_trip_and_geofence() {
        let m = map(33.0);
        for c in [Cell::new(0, 0), Cell::new(10, 3), Cell::new(5, 5)] {
            let (i, j) = m.ne_to_grid(m.cell_ne_m(c));
            assert!((i - c.i as f64).abs() < 1e-9 && (j - c.j as f64).abs() < 1e-9);
            assert!(m.inside(m.cell_ne_m(c), 0.0));
        }
        let outside = m.fractional_ne_m(-1.2, 5.0);
        assert!(!m.inside(outside, 5.0) && m.inside(outside, 8.0));
    }
}
