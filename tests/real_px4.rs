//! The daemon against real PX4 v1.15.4 SITL with SIH (see
//! `real_sitl/mod.rs`): the whole survey from `docs/px4.toml` with only its
//! log path changed, the daemon on the onboard link (14540), the sensor
//! node on the ground-station link (14550), started as a user does: PX4
//! first until it is ready for take-off, then the sensor, then the daemon.
//! PX4 republishes each reading as a NAMED_VALUE_FLOAT of its own on its
//! own clock; the daemon keeps to the sensor's readings and refuses none.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod real_sitl;

use common::{end_counts, logged_events, logged_steps};
use real_sitl::*;
use std::time::Duration;

/// PX4 ready, then the sensor, then `fly` at `speedup` with `max_steps`;
/// the observations, once the survey ended `reasons`, landed and disarmed,
/// with no reading refused.
fn survey(test: &str, speedup: f64, max_steps: &str, reasons: &[&str], limit: Duration) -> Option<usize> {
    let bench = Bench::new(test, true, false)?;
    let (ns, dir) = (&bench.ns, bench.dir());
    let log = dir.join("flight.jsonl");
    let log_line = format!("path = \"{}\"", log.display());
    let cfg = config_from_docs(
        "px4.toml",
        dir,
        "px4.toml",
        &[("path = \"/var/lib/plumepilot/flight.jsonl\"", log_line.as_str()), ("max_steps = 150", max_steps)],
    );
    let _px4 = start_px4_at(ns, dir, speedup);
    // About 38 simulated seconds after boot.
    wait_log_line(dir, "px4", "Ready for takeoff", Duration::from_secs_f64(10.0 + 60.0 / speedup));
    let _sensor = start_sensor_at(ns, dir, "udpin:127.0.0.1:14550", [30.0, -20.0], speedup);
    wait_log_line(dir, "sensor", "sensor node running", Duration::from_secs(10));
    let mut fly = start_fly_at(ns, dir, &cfg, &[], "fly", speedup);
    let status = wait_exit(&mut fly, limit, dir, "fly");
    assert!(status.success(), "fly failed:\n{}\n{}", tail(dir, "fly", 30), tail(dir, "px4", 10));
    let records = records(&log);
    let events = logged_events(&records);
    let reason = end_reason(&records);
    assert!(reasons.contains(&reason.as_str()), "{reason}: {events}");
    let n = logged_steps(&records).len();
    assert_eq!(logged_steps(&records), (0..n).collect::<Vec<_>>(), "{events}");
    assert!(has_event(&records, "landed and disarmed"), "{events}");
    assert_sure_on_position(&records);
    let (refused, aside) = end_counts(&records);
    assert_eq!(refused.readings.total(), 0, "no reading refused: {refused:?}\n{events}");
    // What was measured against this PX4: it relays every reading.
    assert!(aside.other_source > n as u64, "PX4's relay of the readings is set aside: {aside:?}");
    assert!(has_event(&records, "not to the autopilot's relay (component 1)"), "{events}");
    eprintln!("px4 at {speedup}x: {reason} after {n} observations; set aside {aside:?}");
    Some(n)
}

/// At the suite's speed-up: the stop rule ends it sure, before a budget of
/// 90 moves (the docs' 60 ended sure after 29 to 44 observations in
/// rehearsals: the margin keeps a slow answer from reading as a failure).
#[test]
fn real_px4_whole_survey() {
    let n =
        survey("real_px4_whole_survey", PX4_SPEEDUP, "max_steps = 90", &["sure"], Duration::from_secs(300));
    assert!(n.is_none_or(|n| n <= 91), "{n:?}");
}

/// In real time, as on a vehicle: a short survey (8 moves) to its own end.
#[test]
fn real_px4_survey_in_real_time() {
    let n = survey(
        "real_px4_survey_in_real_time",
        1.0,
        "max_steps = 8",
        &["sure", "budget: steps"],
        Duration::from_secs(240),
    );
    assert!(n.is_none_or(|n| n >= 8), "{n:?}");
}
