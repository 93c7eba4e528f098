//! The hostile autopilot: a normal flight with bad telemetry, bad sensor
//! readings, junk bytes, stray ACKs and other autopilots' heartbeats mixed
//! in (`plumepilot-sitl --hostile`, fault `hostile=P`), for both flight
//! stacks. The survey completes; every bad item the world sent is counted
//! in the end record by kind; and the observations and the estimate are
//! those of the same seed without the bad data.
//!
//! On tokio's paused clock, as the fault matrix: the flights are in lockstep.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::demo::{DemoOptions, DemoResult};
use plumepilot::mission::flightlog::LogRecord;
use plumepilot::mission::refusals::Refused;
use plumepilot_sitl::{Autopilot, HostileCounts, ScheduledFault};

async fn fly(autopilot: Autopilot, seed: u64, hostile: f64) -> (DemoResult, Vec<LogRecord>) {
    let fault = format!("0:hostile={hostile}");
    let faults: &[&str] = if hostile > 0.0 { &[&fault] } else { &[] };
    fly_with(autopilot, seed, faults).await
}

/// What the survey learnt: each observation's cell and hits, and the estimate.
fn learnt(records: &[LogRecord]) -> (Vec<([usize; 2], usize)>, String) {
    let obs = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { cell, hits, .. } => Some((*cell, *hits)),
            _ => None,
        })
        .collect();
    let end = records.iter().rev().find_map(|r| match r {
        LogRecord::End { estimate, .. } => Some(format!("{estimate:?}")),
        _ => None,
    });
    (obs, end.expect("an end record"))
}

fn refused(records: &[LogRecord]) -> Refused {
    records
        .iter()
        .rev()
        .find_map(|r| match r {
            LogRecord::End { refused, .. } => refused.as_deref().copied(),
            _ => None,
        })
        .expect("the end record counts what was refused")
}

/// Every kind the world sent is counted by the daemon, item for item.
fn assert_counted(sent: &HostileCounts, got: &Refused, ctx: &str) {
    let r = &got.readings;
    let t = &got.telemetry;
    let pairs = [
        ("position", sent.position, t.position),
        ("global position", sent.global_position, t.global_position),
        ("battery", sent.battery, t.battery),
        ("wind", sent.wind, t.wind),
        ("negative reading", sent.reading_negative, r.negative),
        ("reading above the maximum", sent.reading_above_max, r.above_max),
        ("NaN reading", sent.reading_not_finite, r.not_finite),
        ("fractional reading", sent.reading_not_integral, r.not_integral),
        ("late reading", sent.reading_late, r.late),
        ("junk datagram", sent.junk_datagrams, got.junk_datagrams),
        ("stray ACK", sent.stray_acks, got.stray_acks),
        ("foreign heartbeat", sent.foreign_heartbeats, got.foreign_heartbeats),
    ];
    for (what, s, g) in pairs {
        assert!(s > 0, "{ctx}: the world sent no {what}");
        assert_eq!(g, s, "{ctx}: {what}: the world sent {s}, the daemon counted {g}");
    }
}

async fn check(autopilot: Autopilot) {
    for seed in [1, 2] {
        let (clean, clean_log) = fly(autopilot, seed, 0.0).await;
        let (bad, bad_log) = fly(autopilot, seed, 0.25).await;
        let ctx = format!(
            "{autopilot:?} seed {seed}: {} after {} observations; events:\n{}",
            bad.mission.reason,
            bad.mission.steps,
            common::logged_events(&bad_log)
        );
        assert!(clean.mission.completed && bad.mission.completed, "{ctx}");
        assert_eq!(refused(&clean_log), Refused::default(), "a clean flight refuses nothing");
        assert_counted(&bad.hostile, &refused(&bad_log), &ctx);
        assert_eq!(bad.mission.refused, refused(&bad_log), "{ctx}: the summary and the log agree");
        assert_eq!(learnt(&bad_log), learnt(&clean_log), "{ctx}: the bad data changed what was learnt");
        // Refused readings are logged one by one, with the value and the reason.
        let events = common::logged_events(&bad_log);
        assert!(events.contains("sensor reading -7 refused: negative"), "{ctx}");
        assert!(events.contains("telemetry refused: 1 LOCAL_POSITION_NED"), "{ctx}");
        assert!(events.contains("another autopilot on the link"), "{ctx}");
        assert!(!events.contains("geofence"), "{ctx}: a NaN position is not a breach");
    }
}

#[tokio::test(start_paused = true)]
async fn hostile_px4_is_refused_item_by_item_and_changes_nothing() {
    check(Autopilot::Px4).await;
}

#[tokio::test(start_paused = true)]
async fn hostile_ardupilot_is_refused_item_by_item_and_changes_nothing() {
    check(Autopilot::Ardupilot).await;
}

async fn fly_with(autopilot: Autopilot, seed: u64, faults: &[&str]) -> (DemoResult, Vec<LogRecord>) {
    let faults = faults.iter().map(|f| ScheduledFault::parse(f).unwrap()).collect();
    common::fly_demo(DemoOptions { autopilot, seed, speedup: 25.0, faults, ..DemoOptions::default() }).await
}

/// An estimator that flies on but reports NaN for 60 s: refused sample by
/// sample, then "position invalid" (hold, return), never a geofence breach.
#[tokio::test(start_paused = true)]
async fn a_position_that_stays_invalid_is_its_own_failsafe() {
    for autopilot in [Autopilot::Px4, Autopilot::Ardupilot] {
        let (r, records) = fly_with(autopilot, 1, &["40:nan-position/60"]).await;
        let events = common::logged_events(&records);
        let ctx = format!("{autopilot:?}: {}; events:\n{events}", r.mission.reason);
        assert_eq!(r.mission.reason, "position invalid", "{ctx}");
        assert!(events.contains("position invalid: no valid local position"), "{ctx}");
        assert!(!events.contains("geofence"), "{ctx}");
        assert!(refused(&records).telemetry.position > 10, "{ctx}");
        assert_eq!(common::logged_steps(&records), (0..r.mission.steps).collect::<Vec<_>>(), "{ctx}");
        let last = r.track.last().unwrap();
        assert!(!last.armed && last.north_m.hypot(last.east_m) < 2.0, "{ctx}: returned home {last:?}");
    }
}

/// A sensor that sends only garbage is silent, as a dead one is, and every
/// piece of its garbage is on record.
#[tokio::test(start_paused = true)]
async fn a_sensor_that_sends_only_garbage_is_silent() {
    let (r, records) = fly_with(Autopilot::Px4, 1, &["0:hostile=0.25", "40:sensor/1000"]).await;
    let events = common::logged_events(&records);
    let ctx = format!("{}; events:\n{events}", r.mission.reason);
    assert_eq!(r.mission.reason, "sensor silent", "{ctx}");
    assert!(events.contains("sensor silent at cell"), "{ctx}");
    let after_silence = records.iter().any(|rec| {
        matches!(rec, LogRecord::Event { t_s, what } if *t_s > 45.0 && what.starts_with("sensor reading"))
    });
    assert!(after_silence, "garbage after the sensor fell silent is refused on record: {ctx}");
}
