//! Grid cells and the five actions.
//!
//! Axis `i` is the wind axis (the mean wind blows towards increasing `i`),
//! axis `j` is crosswind. Actions come in the spec's order, which is also the
//! tie-break order: `0: i-1`, `1: i+1`, `2: j-1`, `3: j+1`, `4: stay`.

use serde::{Deserialize, Serialize};

/// A grid cell `(i, j)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Cell {
    /// Wind-axis index (downwind is increasing `i`).
    pub i: usize,
    /// Crosswind index.
    pub j: usize,
}

impl Cell {
    /// The cell `(i, j)`.
    pub fn new(i: usize, j: usize) -> Self {
        Cell { i, j }
    }

    /// The cell reached by `action` on an `n × n` grid, or `None` when the
    /// move would leave the grid.
    pub fn step(self, action: Action, n: usize) -> Option<Cell> {
        let Cell { i, j } = self;
        match action {
            Action::IMinus => i.checked_sub(1).map(|i| Cell { i, j }),
            Action::IPlus => (i + 1 < n).then_some(Cell { i: i + 1, j }),
            Action::JMinus => j.checked_sub(1).map(|j| Cell { i, j }),
            Action::JPlus => (j + 1 < n).then_some(Cell { i, j: j + 1 }),
            Action::Stay => Some(self),
        }
    }

    /// Manhattan distance to `other`, in cells.
    pub fn manhattan(self, other: Cell) -> usize {
        self.i.abs_diff(other.i) + self.j.abs_diff(other.j)
    }
}

/// One of the five grid actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "u8", try_from = "u8")]
pub enum Action {
    /// Move to `i - 1` (upwind).
    IMinus = 0,
    /// Move to `i + 1` (downwind).
    IPlus = 1,
    /// Move to `j - 1`.
    JMinus = 2,
    /// Move to `j + 1`.
    JPlus = 3,
    /// Stay and sample again.
    Stay = 4,
}

impl Action {
    /// All actions in tie-break order.
    pub const ALL: [Action; 5] = [Action::IMinus, Action::IPlus, Action::JMinus, Action::JPlus, Action::Stay];

    /// The spec's action index.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The action with the spec's index.
    pub fn from_index(index: usize) -> Option<Action> {
        Action::ALL.get(index).copied()
    }
}

impl From<Action> for u8 {
    fn from(a: Action) -> u8 {
        a as u8
    }
}

impl TryFrom<u8> for Action {
    type Error = String;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        Action::from_index(usize::from(v)).ok_or_else(|| format!("action index {v} is not 0..=4"))
    }
}

/// The actions allowed from `cell` (those that stay on the grid), each with
/// the cell it reaches, in tie-break order.
pub fn allowed_moves(cell: Cell, n: usize) -> impl Iterator<Item = (Action, Cell)> {
    Action::ALL.into_iter().filter_map(move |a| cell.step(a, n).map(|c| (a, c)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_forbid_leaving() {
        let moves: Vec<_> = allowed_moves(Cell::new(0, 0), 3).map(|(a, _)| a).collect();
        assert_eq!(moves, vec![Action::IPlus, Action::JPlus, Action::Stay]);
        let moves: Vec<_> = allowed_moves(Cell::new(0, 0), 1).map(|(a, _)| a).collect();
        assert_eq!(moves, vec![Action::Stay]);
    }

    #[test]
    fn action_round_trip() {
        for a in Action::ALL {
            assert_eq!(Action::from_index(a.index()), Some(a));
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(serde_json::from_str::<Action>(&json).unwrap(), a);
        }
        assert!(Action::from_index(5).is_none());
    }
}
