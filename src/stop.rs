//! The survey's answer and when it is sure: what a user acts on.
//!
//! The answer is the source position finer than a cell (the estimate of
//! [`crate::locate`] and the posterior mass within the rule's radius of it),
//! the most probable source cell (marginal over flux and the atmosphere)
//! with its probability, the most probable (cell, flux) with its own, and
//! the smallest sets of cells that hold 50% and 90% of the location
//! posterior (credible regions). [`StopTracker`] applies a
//! [`StopRule`] to the answers of successive updates. Pure: the evaluator,
//! the flying mission and `replay` share it.

use crate::belief::Belief;
use crate::config::{StopOn, StopRule};
use crate::locate::PositionMass;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};

/// Why a survey ended, when it ended on its own terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SurveyEnd {
    /// The answer was sure.
    Sure,
    /// The step budget ran out (or, without a stop rule, every step was flown).
    Steps,
    /// The flight-time budget ran out.
    Time,
}

impl SurveyEnd {
    /// The end reason as logs and reports write it.
    pub fn reason(self) -> &'static str {
        match self {
            SurveyEnd::Sure => "sure",
            SurveyEnd::Steps => "budget: steps",
            SurveyEnd::Time => "budget: time",
        }
    }
}

/// The survey's answer after an update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    /// The position estimate `[i, j]`, cells (cell centres at integers).
    #[serde(default)]
    pub position_ij: [f64; 2],
    /// The radius the position was asked about, cells.
    #[serde(default)]
    pub radius_cells: f64,
    /// The posterior mass within `radius_cells` of `position_ij`.
    #[serde(default)]
    pub position_p: f64,
    /// The most probable source cell `[i, j]`, marginal over the flux.
    pub cell: [usize; 2],
    /// Its probability.
    pub cell_p: f64,
    /// The most probable (cell, flux): the cell.
    pub source_cell: [usize; 2],
    /// ... its flux index.
    pub source_flux_index: usize,
    /// ... its probability.
    pub source_p: f64,
    /// The smallest set of cells holding at least 50% of the location
    /// posterior, most probable first.
    pub region_50: Vec<[usize; 2]>,
    /// ... at least 90%.
    pub region_90: Vec<[usize; 2]>,
}

impl Answer {
    /// The answer of `belief` (over `kernel`'s hypotheses), its position
    /// for a radius of `radius_m`.
    pub fn of(belief: &Belief, kernel: &HitKernel, radius_m: f64) -> Self {
        let at = PositionMass::of(belief, kernel).locate(radius_m / kernel.cell_m());
        let n = belief.grid_size();
        let cells = belief.marginal_cell();
        let order = ranked(&cells);
        let best = order.first().copied().unwrap_or(0);
        let h = belief.map();
        Answer {
            position_ij: at.ij,
            radius_cells: at.radius_cells,
            position_p: at.within_p,
            cell: [best / n, best % n],
            cell_p: cells.get(best).copied().unwrap_or(0.0),
            source_cell: [h.i, h.j],
            source_flux_index: h.flux_index,
            source_p: h.p,
            region_50: region(&cells, &order, 0.5, n),
            region_90: region(&cells, &order, 0.9, n),
        }
    }

    /// The stated probability of the answer `on` asks for.
    pub fn stated_p(&self, on: StopOn) -> f64 {
        match on {
            StopOn::Position => self.position_p,
            StopOn::Location => self.cell_p,
            StopOn::Source => self.source_p,
        }
    }

    /// Whether the answer `on` asks for is the same as `last`'s: the same
    /// cell (and flux), or a position that moved less than the radius.
    fn same_as(&self, last: &Answer, on: StopOn) -> bool {
        match on {
            StopOn::Position => crate::locate::dist(self.position_ij, last.position_ij) < self.radius_cells,
            StopOn::Location => self.cell == last.cell,
            StopOn::Source => {
                (self.source_cell, self.source_flux_index) == (last.source_cell, last.source_flux_index)
            }
        }
    }
}

/// Cell indices by decreasing probability (ties: lower index first).
fn ranked(p: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| p[b].total_cmp(&p[a]).then(a.cmp(&b)));
    order
}

/// The smallest prefix of `order` whose probabilities add up to `mass`.
fn region(p: &[f64], order: &[usize], mass: f64, n: usize) -> Vec<[usize; 2]> {
    let total: f64 = p.iter().sum();
    let mut acc = 0.0;
    let mut out = Vec::new();
    for &k in order {
        out.push([k / n, k % n]);
        acc += p[k];
        // A hair of rounding must not add a cell of zero mass.
        if acc >= mass * total - 1e-12 {
            break;
        }
    }
    out
}

/// Applies a stop rule to the answers of successive updates.
#[derive(Debug, Clone)]
pub struct StopTracker {
    rule: StopRule,
    last: Option<Answer>,
    held: usize,
}

impl StopTracker {
    /// A tracker for `rule`, before any update.
    pub fn new(rule: StopRule) -> Self {
        StopTracker { rule, last: None, held: 0 }
    }

    /// Takes the answer after an update; true once it is sure (always false
    /// when the rule is off).
    pub fn update(&mut self, answer: &Answer) -> bool {
        let on = self.rule.on;
        let confident = answer.stated_p(on) >= self.rule.confidence;
        let same = self.last.as_ref().is_some_and(|last| answer.same_as(last, on));
        self.held = match (confident, same) {
            (false, _) => 0,
            (true, true) => self.held + 1,
            (true, false) => 1,
        };
        self.last = Some(answer.clone());
        self.rule.enabled && self.held >= self.rule.hold_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};
    use crate::grid::Cell;
    use crate::model::HitKernel;

    fn answer(cell: [usize; 2], p: f64, flux: usize, sp: f64) -> Answer {
        Answer {
            position_ij: [cell[0] as f64, cell[1] as f64],
            radius_cells: 0.5,
            position_p: p,
            cell,
            cell_p: p,
            source_cell: cell,
            source_flux_index: flux,
            source_p: sp,
            region_50: vec![cell],
            region_90: vec![cell],
        }
    }

    #[test]
    fn sure_needs_the_same_answer_held_for_hold_steps() {
        let rule = StopRule { hold_steps: 2, on: StopOn::Location, ..StopRule::default() };
        let mut t = StopTracker::new(rule);
        assert!(!t.update(&answer([1, 1], 0.96, 0, 0.5)));
        // Another cell at the same confidence starts the count again.
        assert!(!t.update(&answer([1, 2], 0.97, 0, 0.5)));
        assert!(t.update(&answer([1, 2], 0.98, 0, 0.5)));
        // A dip below the confidence resets it.
        assert!(!t.update(&answer([1, 2], 0.90, 0, 0.5)));
        assert!(!t.update(&answer([1, 2], 0.99, 0, 0.5)));
        assert!(t.update(&answer([1, 2], 0.99, 0, 0.5)));
        // On the source, a change of flux is a change of answer.
        let mut s = StopTracker::new(StopRule { on: StopOn::Source, ..rule });
        assert!(!s.update(&answer([1, 2], 0.99, 0, 0.96)));
        assert!(!s.update(&answer([1, 2], 0.99, 1, 0.96)));
        assert!(s.update(&answer([1, 2], 0.99, 1, 0.97)));
        // Off: never sure.
        let mut off = StopTracker::new(StopRule::paper());
        assert!(!off.update(&answer([0, 0], 1.0, 0, 1.0)) && !off.update(&answer([0, 0], 1.0, 0, 1.0)));
    }

    #[test]
    fn the_position_rule_holds_while_the_estimate_stays_within_the_radius() {
        let rule = StopRule { hold_steps: 2, ..StopRule::default() };
        assert_eq!(rule.on, StopOn::Position);
        let at =
            |ij: [f64; 2], p: f64| Answer { position_ij: ij, position_p: p, ..answer([0, 0], 0.1, 0, 0.1) };
        let mut t = StopTracker::new(rule);
        assert!(!t.update(&at([3.0, 2.0], 0.96)));
        // Moved a whole cell: a new answer, the count starts again.
        assert!(!t.update(&at([4.0, 2.0], 0.97)));
        // Moved a fifth of a cell (2 m of a 5 m radius): the same answer.
        assert!(t.update(&at([4.2, 2.0], 0.97)));
        assert!(!t.update(&at([4.2, 2.0], 0.94)));
        // The cell's probability is not what the position rule reads.
        let mut u = StopTracker::new(rule);
        let sure_cell = Answer { position_p: 0.5, ..answer([1, 1], 0.99, 0, 0.99) };
        assert!(!u.update(&sure_cell) && !u.update(&sure_cell));
    }

    #[test]
    fn regions_are_the_smallest_sets_holding_their_mass() {
        let cfg = ModelConfig::default();
        let k = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let (mut b, _) = Belief::replayed(&k, &[[5, 5, 0], [4, 5, 2], [3, 5, 3]]).unwrap();
        b.update(&k, Cell::new(3, 6), 1).unwrap();
        let a = Answer::of(&b, &k, 5.0);
        let cells = b.marginal_cell();
        let mass = |r: &[[usize; 2]]| r.iter().map(|c| cells[c[0] * 11 + c[1]]).sum::<f64>();
        for (r, m) in [(&a.region_50, 0.5), (&a.region_90, 0.9)] {
            assert!(mass(r) >= m - 1e-12, "{r:?}");
            // One cell fewer (the least probable) would not hold it.
            assert!(mass(&r[..r.len() - 1]) < m, "{r:?}");
        }
        assert_eq!(a.region_50[0], a.cell);
        assert!(a.region_50.len() <= a.region_90.len());
        assert!((a.cell_p - cells[a.cell[0] * 11 + a.cell[1]]).abs() < 1e-15);
        assert!(cells.iter().all(|&q| q <= a.cell_p));
        // The uniform prior's 90% region is 90% of the cells (109 of 121).
        let u = Answer::of(&Belief::uniform(&k), &k, 5.0);
        assert_eq!(u.region_90.len(), 109);
    }
}
