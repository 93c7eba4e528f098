//! The daemon against real PX4 v1.15.4 SITL with SIH (see
//! `real_sitl/mod.rs`): the whole survey from `docs/px4.toml` with only its
//! log path changed, the daemon on the onboard link (14540), the sensor
//! node on the ground-station link (14550).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod real_sitl;

use common::{logged_events, logged_steps};
use real_sitl::*;
use std::time::Duration;

#[test]
fn real_px4_whole_survey() {
    let test = "real_px4_whole_survey";
    let Some(bench) = Bench::new(test, true, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let log = dir.join("flight.jsonl");
    let log_line = format!("path = \"{}\"", log.display());
    let cfg = config_from_docs(
        "px4.toml",
        dir,
        "px4.toml",
        // A budget of 90 moves (the docs' 60 ended sure after 29 to 44
        // observations in rehearsals: the margin keeps a slow answer from
        // reading as a failure of the rule).
        &[
            ("path = \"/var/lib/plumepilot/flight.jsonl\"", log_line.as_str()),
            ("max_steps = 60", "max_steps = 90"),
        ],
    );
    let _px4 = start_px4(ns, dir);
    let _sensor = start_sensor(ns, dir, "udpin:127.0.0.1:14550", [30.0, -20.0]);
    // Started with PX4: it waits for the pre-arm checks (about 40 simulated s).
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    let status = wait_exit(&mut fly, Duration::from_secs(300), dir, "fly");
    assert!(status.success(), "fly failed:\n{}\n{}", tail(dir, "fly", 30), tail(dir, "px4", 10));
    let records = records(&log);
    let events = logged_events(&records);
    // The stop rule ends it sure, before its budget of 90 moves.
    assert_eq!(end_reason(&records), "sure", "{events}");
    let n = logged_steps(&records).len();
    assert!(n <= 91, "{events}");
    assert_eq!(logged_steps(&records), (0..n).collect::<Vec<_>>(), "{events}");
    assert!(has_event(&records, "survey ended (sure)"), "{events}");
    eprintln!("px4: sure after {n} observations");
    // Started with PX4, so it armed only after PX4 reported its checks passed.
    let out = std::fs::read_to_string(dir.join("fly.log")).unwrap();
    assert!(out.contains("pre-arm checks pass"), "{}", tail(dir, "fly", 30));
    assert!(has_event(&records, "landed and disarmed"), "{events}");
}
