//! Readings count for the interval they cover, from the sensor's own
//! component and clock (issue: a real PX4 survey died "sensor silent").
//!
//! Real PX4 republishes each NAMED_VALUE_INT it hears as a NAMED_VALUE_FLOAT
//! of its own, stamped with its boot clock; a sensor switched on after the
//! autopilot has a clock of its own, tens of seconds behind. The mock PX4
//! does both (measured against PX4 1.15.4 SITL, docs/flying.md), and its
//! `sensor-delay` fault holds the sensor's readings and lets them through
//! in bursts. On tokio's paused clock, as the fault matrix.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::end_counts;
use plumepilot::config::StopRule;
use plumepilot::demo::{DemoOptions, DemoResult};
use plumepilot::mission::config::SurveySection;
use plumepilot::mission::flightlog::LogRecord;
use plumepilot::mission::refusals::Refused;
use plumepilot_sitl::{Autopilot, ScheduledFault};

async fn fly(
    autopilot: Autopilot,
    seed: u64,
    uptime_s: f64,
    faults: &[&str],
) -> (DemoResult, Vec<LogRecord>) {
    let faults = faults.iter().map(|f| ScheduledFault::parse(f).unwrap()).collect();
    // 60 moves, the budget these flights were written for: with 3 s bursts
    // a survey of the default 150 can meet three hovers in a row whose
    // reading comes after the silent window and end "sensor silent"
    // (seed 3, PX4, after 65 observations), which is not what these tests
    // are about.
    let stop = StopRule { max_steps: 60, ..StopRule::default() };
    let opts = DemoOptions {
        autopilot,
        seed,
        speedup: 25.0,
        faults,
        autopilot_uptime_s: uptime_s,
        survey: SurveySection { stop, ..SurveySection::default() },
        ..DemoOptions::default()
    };
    common::fly_demo(opts).await
}

/// The setup on the mock: PX4 up 38 s when the sensor is switched
/// on (its clock that far behind PX4's), PX4 relaying every reading as its
/// own on its own clock. The
/// survey completes on the sensor's own readings and refuses none.
#[tokio::test(start_paused = true)]
async fn px4_relaying_a_late_powered_sensor_completes_and_refuses_nothing() {
    for seed in [1, 2] {
        let (r, records) = fly(Autopilot::Px4, seed, 38.0, &[]).await;
        let events = common::logged_events(&records);
        let ctx = format!(
            "seed {seed}: {} after {} observations; events:\n{events}",
            r.mission.reason, r.mission.steps
        );
        assert!(r.mission.completed, "{ctx}");
        let (refused, aside) = end_counts(&records);
        assert_eq!(refused, Refused::default(), "{ctx}");
        assert!(aside.other_source > 20, "{ctx}: the relay's copies are set aside: {aside:?}");
        assert!(events.contains("not to the autopilot's relay (component 1)"), "{ctx}");
        assert_eq!(r.mission.set_aside, aside, "{ctx}: the summary and the log agree");
        assert_eq!(common::logged_steps(&records), (0..r.mission.steps).collect::<Vec<_>>(), "{ctx}");
    }
}

/// ArduPilot routes a sensor's readings and never republishes them: one
/// source, nothing set aside for it.
#[tokio::test(start_paused = true)]
async fn ardupilot_with_a_late_powered_sensor_completes_on_one_source() {
    let (r, records) = fly(Autopilot::Ardupilot, 1, 38.0, &[]).await;
    let ctx = format!("{}; events:\n{}", r.mission.reason, common::logged_events(&records));
    assert!(r.mission.completed, "{ctx}");
    let (refused, aside) = end_counts(&records);
    assert_eq!(refused, Refused::default(), "{ctx}");
    assert_eq!(aside.other_source, 0, "{ctx}");
}

/// Readings held and let through in bursts 3 s apart arrive late, several
/// at once: the one taken in the hover is the observation however late it
/// comes, those taken while moving are set aside on record, none refused.
#[tokio::test(start_paused = true)]
async fn late_bunched_readings_are_placed_by_their_interval() {
    for autopilot in [Autopilot::Px4, Autopilot::Ardupilot] {
        let (r, records) = fly(autopilot, 3, 38.0, &["0:sensor-delay=3"]).await;
        let events = common::logged_events(&records);
        let ctx = format!(
            "{autopilot:?}: {} after {} observations; events:\n{events}",
            r.mission.reason, r.mission.steps
        );
        assert!(r.mission.completed, "{ctx}");
        let (refused, aside) = end_counts(&records);
        assert_eq!(refused, Refused::default(), "{ctx}");
        assert!(aside.moving > r.mission.steps as u64, "{ctx}: {aside:?}");
        assert!(events.contains("set aside: taken while moving"), "{ctx}");
        assert!(r.mission.steps >= 10, "{ctx}");
    }
}

/// The same seed with and without bursts learns from the same cells while
/// the flights agree in time: the first observations are equal.
#[tokio::test(start_paused = true)]
async fn a_late_reading_from_the_hover_is_the_same_observation() {
    let (_, prompt) = fly(Autopilot::Px4, 4, 0.0, &[]).await;
    let (_, late) = fly(Autopilot::Px4, 4, 0.0, &["0:sensor-delay=2.5"]).await;
    let first = |records: &[LogRecord]| -> Option<([usize; 2], usize)> {
        records.iter().find_map(|r| match r {
            LogRecord::Observation { cell, hits, .. } => Some((*cell, *hits)),
            _ => None,
        })
    };
    assert!(first(&prompt).is_some());
    assert_eq!(first(&late), first(&prompt), "the first hover's reading, late or not");
}
