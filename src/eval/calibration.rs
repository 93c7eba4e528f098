//! What a user needs to trust a stated probability: for surveys grouped by
//! the probability their answer stated, how often that answer was right;
//! how often the credible regions held the truth; how many surveys
//! answered (ended sure), and how many of those were wrong. `eval` and
//! `flights` build the same report from their outcomes.

use crate::config::{StopOn, StopRule};
use serde::{Deserialize, Serialize};

/// One survey's position answer against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PositionOutcome {
    /// The posterior mass within the rule's radius of the estimate.
    pub p: f64,
    /// Distance from the estimate to the true source, metres.
    pub error_m: f64,
    /// The source lies within the rule's radius of the estimate.
    pub right: bool,
    /// The radii around the estimate holding 50, 90 and 95% of the
    /// posterior, metres.
    pub radii_m: [f64; 3],
}

impl PositionOutcome {
    /// Whether each of the 50, 90 and 95% disks holds the source.
    pub fn covered(&self) -> [bool; 3] {
        self.radii_m.map(|r| self.error_m <= r)
    }
}

/// The levels of the position answer's radii.
pub const RADIUS_LEVELS: [f64; 3] = [0.5, 0.9, 0.95];

/// One survey's answer against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Ended sure (with the stop rule off: the final stated probability of
    /// the rule's answer reached its confidence).
    pub sure: bool,
    /// The most probable cell's probability.
    pub location_p: f64,
    /// That cell holds the true source.
    pub right_location: bool,
    /// The most probable (cell, flux)'s probability.
    pub source_p: f64,
    /// That is the true cell and flux.
    pub right_source: bool,
    /// The 50% credible region holds the true cell.
    pub in_region_50: bool,
    /// The 90% credible region holds the true cell.
    pub in_region_90: bool,
    /// Cells in the 50% region.
    pub region_50_cells: usize,
    /// Cells in the 90% region.
    pub region_90_cells: usize,
    /// The position answer.
    pub position: PositionOutcome,
    /// Actions flown.
    pub steps: usize,
    /// Simulated flight seconds from the first observation to the end, in
    /// flight (none in `eval`).
    pub flight_s: Option<f64>,
}

/// Surveys whose answer stated a probability in `[p_lo, p_hi)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StatedBin {
    /// Lower edge.
    pub p_lo: f64,
    /// Upper edge (the last bin includes 1).
    pub p_hi: f64,
    /// Surveys in the bin.
    pub surveys: usize,
    /// Their mean stated probability (NaN for an empty bin).
    pub stated_p: f64,
    /// The fraction whose answer was right: for a calibrated belief, about
    /// `stated_p`.
    pub right: f64,
}

/// The answers of a set of surveys, and how far to trust them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnswerReport {
    /// The stop rule the surveys flew under.
    pub stop: StopRule,
    /// Fraction of surveys that answered (ended sure).
    pub answered: f64,
    /// Fraction of all surveys that were sure and right (on the rule's answer).
    pub sure_right: f64,
    /// Fraction of all surveys that were sure and wrong.
    pub sure_wrong: f64,
    /// Wilson 95% interval of `sure_right`.
    pub sure_right_ci95: [f64; 2],
    /// Wilson 95% interval of `sure_wrong`.
    pub sure_wrong_ci95: [f64; 2],
    /// Right among the answered surveys.
    pub right_among_answered: f64,
    /// Position answers (the mass within the rule's radius) by stated
    /// probability.
    #[serde(default)]
    pub position_calibration: Vec<StatedBin>,
    /// Fractions of surveys whose 50, 90 and 95% disks around the estimate
    /// held the source.
    #[serde(default)]
    pub radius_coverage: [f64; 3],
    /// Mean radii of those disks, metres.
    #[serde(default)]
    pub radius_mean_m: [f64; 3],
    /// Distance from the position estimate to the source at the end, every
    /// survey, metres.
    #[serde(default)]
    pub position_error_m: super::Quantiles,
    /// ... the answered surveys only (at the stop).
    #[serde(default)]
    pub position_error_sure_m: super::Quantiles,
    /// Location answers (the most probable cell) by stated probability.
    pub location_calibration: Vec<StatedBin>,
    /// (cell, flux) answers by stated probability.
    pub source_calibration: Vec<StatedBin>,
    /// Fraction of surveys whose 50% region held the true cell.
    pub coverage_50: f64,
    /// ... whose 90% region did.
    pub coverage_90: f64,
    /// Mean cells in the 50% region.
    pub region_50_cells_mean: f64,
    /// Mean cells in the 90% region.
    pub region_90_cells_mean: f64,
    /// Mean actions to the end.
    pub steps_mean: f64,
    /// Mean simulated flight seconds to the end (flights only).
    pub flight_s_mean: Option<f64>,
}

/// Edges of the stated-probability bins.
pub const STATED_EDGES: [f64; 7] = [0.0, 0.5, 0.75, 0.9, 0.95, 0.99, 1.0];

fn bins(outcomes: &[Outcome], stated: impl Fn(&Outcome) -> (f64, bool)) -> Vec<StatedBin> {
    STATED_EDGES
        .windows(2)
        .map(|e| {
            let last = e[1] >= 1.0;
            let inside: Vec<(f64, bool)> =
                outcomes.iter().map(&stated).filter(|&(p, _)| p >= e[0] && (p < e[1] || last)).collect();
            let k = inside.len();
            StatedBin {
                p_lo: e[0],
                p_hi: e[1],
                surveys: k,
                stated_p: inside.iter().map(|x| x.0).sum::<f64>() / k as f64,
                right: inside.iter().filter(|x| x.1).count() as f64 / k.max(1) as f64,
            }
        })
        .collect()
}

impl AnswerReport {
    /// The report of `outcomes` flown under `stop`.
    pub fn new(stop: StopRule, outcomes: &[Outcome]) -> Self {
        let n = outcomes.len();
        let frac = |k: usize| k as f64 / n.max(1) as f64;
        let right = |o: &Outcome| match stop.on {
            StopOn::Position => o.position.right,
            StopOn::Location => o.right_location,
            StopOn::Source => o.right_source,
        };
        let count = |f: &dyn Fn(&Outcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
        let answered = count(&|o| o.sure);
        let sure_right = count(&|o| o.sure && right(o));
        let sure_wrong = answered - sure_right;
        let mean = |f: &dyn Fn(&Outcome) -> f64| outcomes.iter().map(f).sum::<f64>() / n.max(1) as f64;
        let flights: Vec<f64> = outcomes.iter().filter_map(|o| o.flight_s).collect();
        let quantiles = |sure_only: bool| {
            let mut e: Vec<f64> = outcomes
                .iter()
                .filter(|o| o.sure || !sure_only)
                .map(|o| o.position.error_m)
                .filter(|x| x.is_finite())
                .collect();
            super::Quantiles {
                median: super::stats::quantile(&mut e, 0.5),
                p90: super::stats::quantile(&mut e, 0.9),
            }
        };
        let covered = |k: usize| frac(count(&|o| o.position.covered()[k]));
        let radius = |k: usize| mean(&|o| o.position.radii_m[k]);
        AnswerReport {
            stop,
            answered: frac(answered),
            sure_right: frac(sure_right),
            sure_wrong: frac(sure_wrong),
            sure_right_ci95: super::stats::wilson95(sure_right, n),
            sure_wrong_ci95: super::stats::wilson95(sure_wrong, n),
            right_among_answered: sure_right as f64 / answered.max(1) as f64,
            position_calibration: bins(outcomes, |o| (o.position.p, o.position.right)),
            radius_coverage: [covered(0), covered(1), covered(2)],
            radius_mean_m: [radius(0), radius(1), radius(2)],
            position_error_m: quantiles(false),
            position_error_sure_m: quantiles(true),
            location_calibration: bins(outcomes, |o| (o.location_p, o.right_location)),
            source_calibration: bins(outcomes, |o| (o.source_p, o.right_source)),
            coverage_50: frac(count(&|o| o.in_region_50)),
            coverage_90: frac(count(&|o| o.in_region_90)),
            region_50_cells_mean: mean(&|o| o.region_50_cells as f64),
            region_90_cells_mean: mean(&|o| o.region_90_cells as f64),
            steps_mean: mean(&|o| o.steps as f64),
            flight_s_mean: (!flights.is_empty()).then(|| super::stats::mean(&flights)),
        }
    }

    /// The bins of the rule's answer (location or source).
    pub fn calibration(&self) -> &[StatedBin] {
        match self.stop.on {
            StopOn::Position => &self.position_calibration,
            StopOn::Location => &self.location_calibration,
            StopOn::Source => &self.source_calibration,
        }
    }

    /// Three lines for a terminal: the answered, right and wrong rates,
    /// the calibration bins and the regions' coverage, the position's
    /// error and its disks' coverage.
    pub fn lines(&self) -> [String; 3] {
        let bins: Vec<String> = self
            .calibration()
            .iter()
            .filter(|b| b.surveys > 0)
            .map(|b| {
                format!(
                    "{:.2}-{:.2}: {:.0}% of {} (said {:.0}%)",
                    b.p_lo,
                    b.p_hi,
                    100.0 * b.right,
                    b.surveys,
                    100.0 * b.stated_p
                )
            })
            .collect();
        let s = &self.stop;
        [
            format!(
                "sure ({} at p >= {}, held {}): {:.1}% answered, {:.1}% sure and right, {:.1}% sure and wrong ({:.1}% right among answered); mean steps {:.1}{}",
                s.on.name(),
                s.confidence,
                s.hold_steps,
                100.0 * self.answered,
                100.0 * self.sure_right,
                100.0 * self.sure_wrong,
                100.0 * self.right_among_answered,
                self.steps_mean,
                self.flight_s_mean.map_or(String::new(), |t| format!(", mean flight {t:.0} s")),
            ),
            format!(
                "calibration ({} answers, right / stated): {}; 50% region holds the truth in {:.1}% ({:.1} cells), 90% region in {:.1}% ({:.1} cells)",
                s.on.name(),
                bins.join(", "),
                100.0 * self.coverage_50,
                self.region_50_cells_mean,
                100.0 * self.coverage_90,
                self.region_90_cells_mean,
            ),
            format!(
                "position (within {} m): error median {:.1} m, p90 {:.1} m at the end ({:.1} m, {:.1} m when sure); 50/90/95% disks hold the source in {:.1}/{:.1}/{:.1}% (mean radii {:.1}/{:.1}/{:.1} m)",
                s.radius_m,
                self.position_error_m.median,
                self.position_error_m.p90,
                self.position_error_sure_m.median,
                self.position_error_sure_m.p90,
                100.0 * self.radius_coverage[0],
                100.0 * self.radius_coverage[1],
                100.0 * self.radius_coverage[2],
                self.radius_mean_m[0],
                self.radius_mean_m[1],
                self.radius_mean_m[2],
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(sure: bool, p: f64, right: bool) -> Outcome {
        Outcome {
            sure,
            location_p: p,
            right_location: right,
            source_p: p / 2.0,
            right_source: false,
            in_region_50: right,
            in_region_90: true,
            region_50_cells: 1,
            region_90_cells: 3,
            position: PositionOutcome { p: p * 0.9, error_m: 3.0, right, radii_m: [2.0, 4.0, 5.0] },
            steps: 10,
            flight_s: None,
        }
    }

    #[test]
    fn bins_count_right_answers_at_every_stated_probability() {
        // An under-confident belief: said 0.3, right every time. The bins
        // must show it (they count right answers whatever the threshold).
        let mut v = vec![outcome(false, 0.3, true); 4];
        v.extend([outcome(true, 0.97, true), outcome(true, 0.96, false), outcome(true, 0.995, true)]);
        let r = AnswerReport::new(StopRule { on: StopOn::Location, ..StopRule::default() }, &v);
        let b = &r.location_calibration;
        assert_eq!((b[0].surveys, b[0].right), (4, 1.0));
        assert!((b[0].stated_p - 0.3).abs() < 1e-12);
        assert_eq!((b[4].surveys, b[4].right), (2, 0.5));
        assert_eq!((b[5].surveys, b[5].right), (1, 1.0));
        assert!(b[1].stated_p.is_nan() && b[1].surveys == 0);
        assert!((r.answered - 3.0 / 7.0).abs() < 1e-12);
        assert!((r.sure_right - 2.0 / 7.0).abs() < 1e-12 && (r.sure_wrong - 1.0 / 7.0).abs() < 1e-12);
        assert!((r.right_among_answered - 2.0 / 3.0).abs() < 1e-12);
        assert!((r.coverage_50 - 6.0 / 7.0).abs() < 1e-12 && r.coverage_90 == 1.0);
        // On the source every answer here is wrong.
        let s = AnswerReport::new(StopRule { on: StopOn::Source, ..StopRule::default() }, &v);
        assert_eq!((s.sure_right, s.right_among_answered), (0.0, 0.0));
        assert!(std::ptr::eq(s.calibration(), &s.source_calibration[..]));
        // On the position: the bins read the mass within the radius.
        let p = AnswerReport::new(StopRule::default(), &v);
        assert!(std::ptr::eq(p.calibration(), &p.position_calibration[..]));
        assert_eq!(p.position_calibration[0].surveys, 4);
        assert_eq!(p.position_calibration[2].surveys, 3);
        assert_eq!(p.radius_coverage, [0.0, 1.0, 1.0]);
        assert!((p.position_error_m.median - 3.0).abs() < 1e-12);
    }
}
