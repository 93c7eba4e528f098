//! The survey's brain, free of I/O: one observation in, the belief updated,
//! the next action out. The flight daemon, `replay` and `--resume` all run
//! this same code, so a log replays to exactly the estimate that was flown.

use crate::belief::{Belief, BeliefError, Hypothesis};
use crate::config::StopRule;
use crate::grid::{Action, Cell};
use crate::mission::fleet::SharedObservation;
use crate::mission::fleet::merge::{Merge, ObservationSet};
use crate::mission::flightlog::{Estimate, LogRecord};
use crate::mission::grid_map::GridMap;
use crate::model::HitKernel;
use crate::policy::{DecisionContext, Policy, PolicyError, PolicySpec};
use crate::stop::{Answer, StopTracker, SurveyEnd};

/// A reading that cannot be an observation.
#[derive(Debug, thiserror::Error)]
pub enum ObservationError {
    /// Negative, NaN or infinite.
    #[error("sensor reading {0} is not a hit count")]
    NotACount(f64),
    /// The belief refused it.
    #[error(transparent)]
    Belief(#[from] BeliefError),
    /// A peer's observation offered to a survey outside a fleet.
    #[error("a peer's observation, but this survey is not in a fleet")]
    NotInFleet,
}

/// The survey's state.
pub struct Survey {
    kernel: HitKernel,
    belief: Belief,
    policy: Box<dyn Policy>,
    /// The planners' horizon: `[model] steps`.
    horizon: usize,
    /// Actions the survey may take.
    budget: usize,
    tracker: StopTracker,
    /// The position rule's radius, metres (the answer's position is for it).
    radius_m: f64,
    answer: Answer,
    end: Option<SurveyEnd>,
    taken: usize,
    /// In a fleet: this vehicle's system id and every observation in the
    /// shared belief (its own and its peers').
    shared: Option<(u8, ObservationSet)>,
    /// In a fleet: observations arrived since the stop rule last looked.
    unsettled: bool,
}

/// How a survey is flown: the planners' horizon (`[model] steps`) and the
/// stop rule with its budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// The planners see at most this many steps left (`[model] steps`).
    pub horizon_steps: usize,
    /// When the survey ends.
    pub stop: StopRule,
}

/// What one observation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observed {
    /// Hit count used (rounded, clipped to the kernel's range).
    pub hits: usize,
    /// Whether the reading was clipped to the top hit value.
    pub clipped: bool,
    /// Entropy after the update, nats.
    pub entropy: f64,
    /// Most probable hypothesis after the update.
    pub map: Hypothesis,
}

impl Survey {
    /// A fresh survey with a uniform prior, flown as `plan` says.
    pub fn new(kernel: HitKernel, spec: &PolicySpec, start: Cell, plan: Plan, seed: u64) -> Self {
        let belief = Belief::uniform(&kernel);
        let policy = spec.build(kernel.grid_size(), start, seed);
        Survey {
            answer: Answer::of(&belief, &kernel, plan.stop.radius_m),
            radius_m: plan.stop.radius_m,
            kernel,
            belief,
            policy,
            horizon: plan.horizon_steps.max(1),
            budget: plan.stop.budget_steps(plan.horizon_steps),
            tracker: StopTracker::new(plan.stop),
            end: None,
            taken: 0,
            shared: None,
            unsettled: false,
        }
    }

    /// Makes this survey one member's copy of a fleet's shared belief, as
    /// system `me`: observations are folded in canonical order (see
    /// [`crate::mission::fleet::merge`]), the stop rule looks once per
    /// decision, and the step budget counts this vehicle's own moves.
    /// Refused (false) once an observation has been taken.
    pub fn join_fleet(&mut self, me: u8) -> bool {
        if self.taken > 0 {
            return false;
        }
        self.shared = Some((me, ObservationSet::default()));
        true
    }

    /// Observations in the belief: this vehicle's and, in a fleet, its peers'.
    pub fn observations(&self) -> usize {
        self.shared.as_ref().map_or(self.taken, |(_, set)| set.len())
    }

    /// Folds a peer's observation into the shared belief; false if it was
    /// already there. Outside a fleet: refused as not a count.
    pub fn merge(&mut self, o: &SharedObservation) -> Result<bool, ObservationError> {
        let Some((_, set)) = &mut self.shared else {
            return Err(ObservationError::NotInFleet);
        };
        let cell = Cell::new(o.cell[0], o.cell[1]);
        let merged = set.insert(&self.kernel, &mut self.belief, o.origin, o.seq, cell, o.hits)?;
        if merged == Merge::Duplicate {
            return Ok(false);
        }
        self.answer = Answer::of(&self.belief, &self.kernel, self.radius_m);
        self.unsettled = true;
        Ok(true)
    }

    /// Ends the survey because a fleet member's ended by the stop rule
    /// (its copy of the shared belief is sure, or its budget is spent); an
    /// ended survey keeps its reason.
    pub fn end_by_fleet(&mut self, end: SurveyEnd) {
        self.end.get_or_insert(end);
    }

    /// Restarts the belief on `kernel` (the wind measured before the first
    /// observation); refused (false) once an observation has been taken.
    pub fn rebase(&mut self, kernel: HitKernel) -> bool {
        if self.taken > 0 || kernel.grid_size() != self.kernel.grid_size() {
            return false;
        }
        self.belief = Belief::uniform(&kernel);
        self.kernel = kernel;
        self.answer = Answer::of(&self.belief, &self.kernel, self.radius_m);
        true
    }

    /// Observations taken so far.
    pub fn taken(&self) -> usize {
        self.taken
    }

    /// Whether the survey has ended: sure, or its budget spent.
    pub fn done(&self) -> bool {
        self.end.is_some()
    }

    /// Why the survey ended, once it has.
    pub fn end(&self) -> Option<SurveyEnd> {
        self.end
    }

    /// The end reason as logs write it (`budget: steps` until it ends: a
    /// survey flown to its last planned step).
    pub fn end_reason(&self) -> &'static str {
        self.end.map_or(SurveyEnd::Steps.reason(), |e| e.reason())
    }

    /// Ends the survey on its flight-time budget (the mission keeps the
    /// clock); an ended survey keeps its reason.
    pub fn end_on_time(&mut self) {
        self.end.get_or_insert(SurveyEnd::Time);
    }

    /// The answer after the latest update (cell, probabilities, regions).
    pub fn answer(&self) -> &Answer {
        &self.answer
    }

    /// The belief.
    pub fn belief(&self) -> &Belief {
        &self.belief
    }

    /// Updates the belief with a reading taken from `cell`.
    pub fn observe(&mut self, cell: Cell, reading: f64) -> Result<Observed, ObservationError> {
        if !(reading.is_finite() && reading >= 0.0) {
            return Err(ObservationError::NotACount(reading));
        }
        let top = self.kernel.n_hits() - 1;
        let rounded = reading.round() as usize;
        let hits = rounded.min(top);
        if let Some((me, set)) = &mut self.shared {
            set.insert(&self.kernel, &mut self.belief, *me, self.taken as u32, cell, hits)?;
            self.taken += 1;
            self.answer = Answer::of(&self.belief, &self.kernel, self.radius_m);
            self.unsettled = true;
            let (entropy, map) = (self.belief.entropy(), self.belief.map());
            return Ok(Observed { hits, clipped: rounded > top, entropy, map });
        }
        self.belief.update(&self.kernel, cell, hits)?;
        self.taken += 1;
        self.answer = Answer::of(&self.belief, &self.kernel, self.radius_m);
        if self.end.is_none() {
            if self.tracker.update(&self.answer) {
                self.end = Some(SurveyEnd::Sure);
            } else if self.taken > self.budget {
                self.end = Some(SurveyEnd::Steps);
            }
        }
        Ok(Observed { hits, clipped: rounded > top, entropy: self.belief.entropy(), map: self.belief.map() })
    }

    /// The next action from `cell`, or `None` when the survey is complete.
    pub fn decide(&mut self, cell: Cell) -> Result<Option<Action>, PolicyError> {
        self.decide_avoiding(cell, &[])
    }

    /// The next action from `cell` into none of the `blocked` cells (the
    /// cells a fleet's other members hold or fly to), or `None` when the
    /// survey is complete. When the policy's choice is blocked, the
    /// unblocked move of least expected entropy is flown instead; staying
    /// is never blocked.
    pub fn decide_avoiding(&mut self, cell: Cell, blocked: &[Cell]) -> Result<Option<Action>, PolicyError> {
        if self.shared.is_some() && self.unsettled && self.end.is_none() {
            // In a fleet the stop rule looks once per decision, whatever
            // order the observations since the last one arrived in.
            self.unsettled = false;
            if self.tracker.update(&self.answer) {
                self.end = Some(SurveyEnd::Sure);
            } else if self.taken > self.budget {
                self.end = Some(SurveyEnd::Steps);
            }
        }
        if self.done() {
            return Ok(None);
        }
        let steps_left = (self.budget + 1).saturating_sub(self.taken).clamp(1, self.horizon);
        let ctx = DecisionContext::new(&self.kernel, &self.belief, cell, steps_left);
        let n = self.kernel.grid_size();
        let free = |c: Cell| c == cell || !blocked.contains(&c);
        let chosen = self.policy.decide(&ctx)?;
        if cell.step(chosen, n).is_some_and(free) {
            return Ok(Some(chosen));
        }
        let (kernel, belief) = (&self.kernel, &self.belief);
        let mut best = (Action::Stay, f64::INFINITY);
        for (a, next) in crate::grid::allowed_moves(cell, n) {
            if !free(next) {
                continue;
            }
            let h = belief.expected_entropy(kernel, next);
            if h < best.1 {
                best = (a, h);
            }
        }
        Ok(Some(best.0))
    }

    /// The estimate, placed in the world by `map`; `global` is the vehicle's
    /// latest (lat, lon, local NED) fix for converting to latitude/longitude.
    pub fn estimate(&self, map: &GridMap, global: Option<(f64, f64, [f64; 3])>) -> Estimate {
        let h = self.belief.map();
        let a = &self.answer;
        let ne = map.cell_ne_m(Cell::new(h.i, h.j));
        let (lat_deg, lon_deg) = super::position::lat_lon(ne, global);
        Estimate {
            i: h.i,
            j: h.j,
            flux: h.flux,
            p: h.p,
            entropy: self.belief.entropy(),
            north_m: ne[0],
            east_m: ne[1],
            lat_deg,
            lon_deg,
            marginal_i: self.belief.marginal_i(),
            marginal_j: self.belief.marginal_j(),
            marginal_flux: self.belief.marginal_flux(),
            cell: a.cell,
            cell_p: a.cell_p,
            region_50: a.region_50.clone(),
            region_90: a.region_90.clone(),
            position: Some(Box::new(super::position::answer(
                &self.belief,
                &self.kernel,
                map,
                self.radius_m,
                global,
            ))),
        }
    }

    /// Replays the observations of a log, checking that each logged action is
    /// the one this code chooses; returns the survey and the last cell.
    pub fn replay(
        kernel: HitKernel,
        spec: &PolicySpec,
        start: Cell,
        plan: Plan,
        seed: u64,
        records: &[LogRecord],
    ) -> Result<(Self, Cell, Vec<String>), ObservationError> {
        let mut survey = Survey::new(kernel, spec, start, plan, seed);
        if let Some(LogRecord::Start { config, .. }) = records.first()
            && let Some(fleet) = &config.fleet
        {
            survey.join_fleet(fleet.system_id);
        }
        let mut cell = start;
        let mut mismatches = Vec::new();
        for rec in records {
            if let LogRecord::Peer { observation, .. } = rec {
                survey.merge(observation)?;
            }
            if let LogRecord::Observation { step, cell: c, hits, action, blocked, .. } = rec {
                cell = Cell::new(c[0], c[1]);
                survey.observe(cell, *hits as f64)?;
                // A logged end that this code would have flown on is the
                // mission's flight-time budget: end the replay there too.
                let chosen = if action.is_none() && !survey.done() {
                    survey.end_on_time();
                    None
                } else {
                    let blocked: Vec<Cell> = blocked.iter().map(|b| Cell::new(b[0], b[1])).collect();
                    survey.decide_avoiding(cell, &blocked).ok().flatten()
                };
                if chosen != *action {
                    mismatches.push(format!("step {step}: logged {action:?}, replay chose {chosen:?}"));
                }
            }
        }
        Ok((survey, cell, mismatches))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BeliefConfig, ModelConfig};

    /// A rebased survey's answer is the new belief's under the new kernel:
    /// here the paper's belief restarted on the field belief (another
    /// number of hypotheses), as a kernel rebuilt for a measured wind is.
    #[test]
    fn a_rebased_survey_answers_on_its_new_kernel() {
        let cfg = ModelConfig::default();
        let plan = Plan { horizon_steps: 20, stop: StopRule::default() };
        let mut survey =
            Survey::new(HitKernel::new(&cfg).unwrap(), &PolicySpec::default(), Cell::new(5, 5), plan, 1);
        let field = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
        assert!(survey.rebase(field.clone()));
        let fresh = Answer::of(&Belief::uniform(&field), &field, plan.stop.radius_m);
        assert_eq!(survey.answer(), &fresh);
        survey.observe(Cell::new(5, 5), 0.0).unwrap();
        assert!(!survey.rebase(field), "refused once an observation is taken");
    }
}
