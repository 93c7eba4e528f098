//! The survey's answer and when it is sure: what a user acts on.
//!
//! The answer is the most probable source cell (marginal over flux and the
//! atmosphere) with its probability, the most probable (cell, flux) with
//! its own, and the smallest sets of cells that hold 50% and 90% of the
//! location posterior (credible regions). [`StopTracker`] applies a
//! [`StopRule`] to the answers of successive updates. Pure: the evaluator,
//! the flying mission and `replay` share it.

use crate::belief::Belief;
use crate::config::{StopOn, StopRule};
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
    /// The answer of `belief`.
    pub fn of(belief: &Belief) -> Self {
        let n = belief.grid_size();
        let cells = belief.marginal_cell();
        let order = ranked(&cells);
        let best = order.first().copied().unwrap_or(0);
        let h = belief.map();
        Answer {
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
            StopOn::Location => self.cell_p,
            StopOn::Source => self.source_p,
        }
    }

    /// The answer `on` asks for as a key that changes when the answer does.
    fn key(&self, on: StopOn) -> (usize, usize, usize) {
        match on {
            StopOn::Location => (self.cell[0], self.cell[1], usize::MAX),
            StopOn::Source => (self.source_cell[0], self.source_cell[1], self.source_flux_index),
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
    last: Option<(usize, usize, usize)>,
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
        let key = answer.key(self.rule.on);
        let confident = answer.stated_p(self.rule.on) >= self.rule.confidence;
        self.held = match (confident, self.last == Some(key)) {
            (false, _) => 0,
            (true, true) => self.held + 1,
            (true, false) => 1,
        };
        self.last = Some(key);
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
        let rule = StopRule { hold_steps: 2, ..StopRule::default() };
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
    fn regions_are_the_smallest_sets_holding_their_mass() {
        let cfg = ModelConfig::default();
        let k = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        let (mut b, _) = Belief::replayed(&k, &[[5, 5, 0], [4, 5, 2], [3, 5, 3]]).unwrap();
        b.update(&k, Cell::new(3, 6), 1).unwrap();
        let a = Answer::of(&b);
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
        let u = Answer::of(&Belief::uniform(&k));
        assert_eq!(u.region_90.len(), 109);
    }
}
