//! `plumepilot flights`: many simulated surveys on the virtual clock, the
//! benchmark a user runs before trusting a configuration in the field.
//!
//! Each seed flies one complete [`crate::demo`] survey (the in-process mock
//! autopilot and world, the true source drawn anywhere in the area, the
//! real mission over UDP loopback) on its own single-threaded tokio runtime
//! with a paused clock, so a flight takes a fraction of a second and gives
//! the same result whatever the machine's load. Flights run in parallel
//! (rayon), one per worker thread at a time.

use crate::config::StopRule;
use crate::demo::{self, DemoOptions};
use crate::eval::calibration::{AnswerReport, Outcome, PositionOutcome};
use crate::eval::stats;
use crate::stop::SurveyEnd;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;
use tokio_util::sync::CancellationToken;

/// One flight's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightResult {
    /// The seed (true source, sensor, world).
    pub seed: u64,
    /// Every step flown.
    pub completed: bool,
    /// The estimate is the true cell and flux with at least the success
    /// probability.
    pub success: bool,
    /// The estimate holds `p >= 0.5` and is wrong.
    pub confidently_wrong: bool,
    /// `completed`, or why the mission stopped (or could not run).
    pub reason: String,
    /// Observations taken.
    pub steps: usize,
    /// Distance from the estimated cell's centre to the true source, metres.
    pub location_error_m: f64,
    /// |estimated flux - true flux|.
    pub flux_error: f64,
    /// The estimate's probability (its cell and flux).
    pub p: f64,
    /// Simulated seconds from take-off to the end of the survey.
    pub flight_s: f64,
    /// The answer's cell `[i, j]` (marginal over flux).
    pub cell: [usize; 2],
    /// The probability the answer stated for its cell.
    pub cell_p: f64,
    /// The answer's cell holds the true source.
    pub right_location: bool,
    /// The answer's cell and flux are the truth's.
    pub right_source: bool,
    /// Distance from the position estimate to the true source, metres
    /// (NaN when the flight gave no answer).
    #[serde(default = "nan")]
    pub position_error_m: f64,
    /// The source lies within the stop rule's `radius_m` of the estimate.
    #[serde(default)]
    pub right_position: bool,
    /// The posterior mass within `radius_m` of the estimate.
    #[serde(default)]
    pub position_p: f64,
    /// Radii around the estimate holding 50, 90 and 95%, metres.
    #[serde(default)]
    pub position_radii_m: [f64; 3],
    /// Cells in the 50% credible region, and whether it held the truth.
    pub region_50: (usize, bool),
    /// Cells in the 90% credible region, and whether it held the truth.
    pub region_90: (usize, bool),
    /// Drones in the fleet (1: a single drone); `steps` counts every
    /// member's observations, `flight_s` is the longest member's.
    #[serde(default = "one")]
    pub drones: usize,
    /// Observations the members took that the answering member's belief
    /// lacks at the end.
    #[serde(default)]
    pub lost: usize,
    /// Every member that ran to its end held the same belief.
    #[serde(default = "yes")]
    pub beliefs_equal: bool,
    /// Fleet traffic, bytes per second per drone (mean over the members).
    #[serde(default)]
    pub fleet_bytes_per_s: f64,
}

fn one() -> usize {
    1
}
fn nan() -> f64 {
    f64::NAN
}
fn yes() -> bool {
    true
}

/// What `plumepilot flights` prints and writes with `--json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightsReport {
    /// The policy (and its model).
    pub policy: String,
    /// The belief: `paper` or `field`.
    pub belief: String,
    /// The world's plume: `mean` or `filament`.
    pub plume: String,
    /// The mock autopilot's personality.
    pub autopilot: String,
    /// First and last seed.
    pub seeds: [u64; 2],
    /// Flights flown.
    pub flights: usize,
    /// Success fraction.
    pub success: f64,
    /// Wilson 95% interval of the success fraction.
    pub success_ci95: [f64; 2],
    /// Fraction of flights that flew every step.
    pub completed: f64,
    /// Fraction ending confidently wrong (p >= 0.5 on a wrong estimate).
    pub confidently_wrong: f64,
    /// Mean observations per flight.
    pub mean_steps: f64,
    /// Median and 90th percentile of the location error, metres.
    pub location_error_m: crate::eval::Quantiles,
    /// Mean flux error.
    pub flux_error_mean: f64,
    /// How flights ended, with counts.
    pub reasons: BTreeMap<String, usize>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Flights per second of wall time.
    pub flights_per_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// The answers under the stop rule: answered, sure and right or wrong,
    /// calibration of the stated probability, coverage of the regions
    /// (flights that did not run to their end count as unanswered).
    pub answers: AnswerReport,
    /// Drones per flight (1: single drones).
    #[serde(default = "one")]
    pub drones: usize,
    /// Observations lost over all flights (taken, but not in the answering
    /// member's belief at the end).
    #[serde(default)]
    pub lost: usize,
    /// Fraction of flights whose members ended with equal beliefs.
    #[serde(default = "one_f")]
    pub beliefs_equal: f64,
    /// The largest fleet traffic of a flight, bytes per second per drone.
    #[serde(default)]
    pub fleet_bytes_per_s_max: f64,
    /// Every flight.
    pub results: Vec<FlightResult>,
}

fn one_f() -> f64 {
    1.0
}

/// Flies one survey of `template` with `seed`, its log in `log_dir`.
pub fn fly_one(template: &DemoOptions, seed: u64, log_dir: &std::path::Path) -> FlightResult {
    let mut opts = template.clone();
    opts.seed = seed;
    let radius_m = opts.survey.stop.radius_m;
    opts.log = log_dir.join(format!("flight-{seed}.jsonl"));
    let failed = |reason: String| FlightResult {
        seed,
        completed: false,
        success: false,
        confidently_wrong: false,
        reason,
        steps: 0,
        location_error_m: f64::NAN,
        flux_error: f64::NAN,
        p: 0.0,
        flight_s: 0.0,
        cell: [0, 0],
        cell_p: 0.0,
        right_location: false,
        right_source: false,
        position_error_m: f64::NAN,
        right_position: false,
        position_p: 0.0,
        position_radii_m: [f64::NAN; 3],
        region_50: (0, false),
        region_90: (0, false),
        drones: opts.drones.max(1),
        lost: 0,
        beliefs_equal: true,
        fleet_bytes_per_s: 0.0,
    };
    let rt = match tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build() {
        Ok(rt) => rt,
        Err(e) => return failed(format!("error: cannot start a runtime: {e}")),
    };
    if opts.drones > 1 {
        let quiet: demo::OnFleetStep = std::sync::Arc::new(|_, _| {});
        return match rt.block_on(demo::run_fleet(&opts, CancellationToken::new(), quiet)) {
            Err(e) => failed(format!("error: {e}")),
            Ok(f) => match f.drones.get(f.answer) {
                None => failed("error: no drone flew".into()),
                Some(lead) => {
                    let members = f.drones.len();
                    let bytes =
                        f.drones.iter().filter_map(|d| d.mission.fleet.as_ref()).map(|r| r.bytes_per_s);
                    FlightResult {
                        completed: f.drones.iter().all(|d| d.mission.completed),
                        steps: f.observations,
                        flight_s: f.flight_s,
                        drones: members,
                        lost: f.lost,
                        beliefs_equal: f.beliefs_equal,
                        fleet_bytes_per_s: bytes.sum::<f64>() / members as f64,
                        ..result_of(seed, lead, radius_m)
                    }
                }
            },
        };
    }
    let result = rt.block_on(demo::run(&opts, CancellationToken::new(), |_| {}));
    match result {
        Err(e) => failed(format!("error: {e}")),
        Ok(r) => result_of(seed, &r, radius_m),
    }
}

/// One survey's result against its truth, the position judged within
/// `radius_m`.
fn result_of(seed: u64, r: &demo::DemoResult, radius_m: f64) -> FlightResult {
    let (e, t) = (&r.mission.estimate, &r.truth);
    let pos = e.position.as_deref();
    let position_error_m = pos.map_or(f64::NAN, |p| (p.north_m - t.north_m).hypot(p.east_m - t.east_m));
    let right = e.i == t.i && e.j == t.j && (e.flux - t.flux).abs() < 1e-12;
    let truth_cell = [t.i, t.j];
    FlightResult {
        flight_s: r.mission.flight_s,
        cell: e.cell,
        cell_p: e.cell_p,
        right_location: e.cell == truth_cell,
        right_source: right,
        position_error_m,
        right_position: position_error_m <= radius_m,
        position_p: pos.map_or(0.0, |p| p.within_radius_p),
        position_radii_m: pos.map_or([f64::NAN; 3], |p| [p.radius_50_m, p.radius_90_m, p.radius_95_m]),
        region_50: (e.region_50.len(), e.region_50.contains(&truth_cell)),
        region_90: (e.region_90.len(), e.region_90.contains(&truth_cell)),
        seed,
        completed: r.mission.completed,
        success: r.success,
        confidently_wrong: e.p >= 0.5 && !right,
        reason: r.mission.reason.clone(),
        steps: r.mission.steps,
        location_error_m: (e.north_m - t.north_m).hypot(e.east_m - t.east_m),
        flux_error: (e.flux - t.flux).abs(),
        p: e.p,
        drones: 1,
        lost: 0,
        beliefs_equal: true,
        fleet_bytes_per_s: 0.0,
    }
}

/// Flies seeds `first..=last` of `template` in parallel; `on_flight` is
/// called after each (from worker threads). Logs go to `log_dir`.
pub fn run(
    template: &DemoOptions,
    first: u64,
    last: u64,
    log_dir: &std::path::Path,
    labels: [String; 4],
    on_flight: &(dyn Fn() + Sync),
) -> FlightsReport {
    let start = Instant::now();
    let results: Vec<FlightResult> = (first..=last)
        .into_par_iter()
        .map(|seed| {
            let r = fly_one(template, seed, log_dir);
            on_flight();
            r
        })
        .collect();
    let wall_s = start.elapsed().as_secs_f64();
    summarise(&results, &template.survey.stop, [first, last], labels, wall_s)
}

/// The report of a set of flights flown under `stop`; `labels` are the
/// policy, belief, plume and autopilot names.
pub fn summarise(
    results: &[FlightResult],
    stop: &StopRule,
    seeds: [u64; 2],
    labels: [String; 4],
    wall_s: f64,
) -> FlightsReport {
    let n = results.len();
    let count = |f: fn(&FlightResult) -> bool| results.iter().filter(|r| f(r)).count();
    let successes = count(|r| r.success);
    let mut loc: Vec<f64> = results.iter().map(|r| r.location_error_m).filter(|x| x.is_finite()).collect();
    let flux: Vec<f64> = results.iter().map(|r| r.flux_error).filter(|x| x.is_finite()).collect();
    let mut reasons = BTreeMap::new();
    for r in results {
        *reasons.entry(r.reason.clone()).or_insert(0) += 1;
    }
    let outcomes: Vec<Outcome> = results
        .iter()
        .map(|r| Outcome {
            sure: r.completed
                && stop.counts_as_sure(r.reason == SurveyEnd::Sure.reason(), [r.position_p, r.cell_p, r.p]),
            location_p: r.cell_p,
            right_location: r.right_location,
            source_p: r.p,
            right_source: r.right_source,
            in_region_50: r.region_50.1,
            in_region_90: r.region_90.1,
            region_50_cells: r.region_50.0,
            region_90_cells: r.region_90.0,
            position: PositionOutcome {
                p: r.position_p,
                error_m: r.position_error_m,
                right: r.right_position,
                radii_m: r.position_radii_m,
            },
            steps: r.steps.saturating_sub(r.drones),
            flight_s: Some(r.flight_s),
        })
        .collect();
    let [policy, belief, plume, autopilot] = labels;
    FlightsReport {
        policy,
        belief,
        plume,
        autopilot,
        seeds,
        flights: n,
        success: successes as f64 / n.max(1) as f64,
        success_ci95: stats::wilson95(successes, n),
        completed: count(|r| r.completed) as f64 / n.max(1) as f64,
        confidently_wrong: count(|r| r.confidently_wrong) as f64 / n.max(1) as f64,
        mean_steps: results.iter().map(|r| r.steps as f64).sum::<f64>() / n.max(1) as f64,
        location_error_m: crate::eval::Quantiles {
            median: stats::quantile(&mut loc, 0.5),
            p90: stats::quantile(&mut loc, 0.9),
        },
        flux_error_mean: stats::mean(&flux),
        reasons,
        wall_s,
        flights_per_s: n as f64 / wall_s.max(1e-9),
        threads: rayon::current_num_threads(),
        answers: AnswerReport::new(*stop, &outcomes),
        drones: results.first().map_or(1, |r| r.drones),
        lost: results.iter().map(|r| r.lost).sum(),
        beliefs_equal: count(|r| r.beliefs_equal) as f64 / n.max(1) as f64,
        fleet_bytes_per_s_max: results.iter().map(|r| r.fleet_bytes_per_s).fold(0.0, f64::max),
        results: results.to_vec(),
    }
}

/// A fresh directory for the logs of one `flights` run.
pub fn default_log_dir() -> PathBuf {
    std::env::temp_dir().join(format!("plumepilot-flights-{}", std::process::id()))
}
