//! The daemon against real ArduCopter 4.5.7 SITL (see `real_sitl/mod.rs`):
//! the whole survey from `docs/ardupilot.toml` with only its link and log
//! path changed, with infotaxis, with the paper's value net and with the
//! stop-rule net; an operator taking
//! over; a low battery; a kill and `--resume`; the TCP link cut and back.
//!
//! The daemon is on SERIAL0 (5760), the sensor node on SERIAL1 (5762), a
//! pymavlink ground station on SERIAL2 (5763). Stock `copter.parm`: no
//! `SRn_*` rates, so the daemon and the sensor ask for their streams.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod real_sitl;

use common::{end_counts, logged_events, logged_steps};
use real_sitl::*;
use std::path::Path;
use std::time::Duration;

/// The true source: (3, 2) on the 11 x 11 grid from home, flux 3.
const SOURCE_NE: [f64; 2] = [30.0, -20.0];
/// Wall-clock limit of one whole survey at [`ARDUPILOT_SPEEDUP`].
const FLIGHT: Duration = Duration::from_secs(150);

fn ardupilot_config(dir: &Path, link: &str, extra: &[(&str, &str)]) -> std::path::PathBuf {
    let log = dir.join("flight.jsonl");
    let link_line = format!("autopilot = \"{link}\"");
    let log_line = format!("path = \"{}\"", log.display());
    let mut replace = vec![
        ("autopilot = \"udpin:0.0.0.0:14550\"", link_line.as_str()),
        ("path = \"/var/lib/plumepilot/flight.jsonl\"", log_line.as_str()),
    ];
    replace.extend_from_slice(extra);
    config_from_docs("ardupilot.toml", dir, "ardupilot.toml", &replace)
}

/// A survey that ran to its own end (one of `reasons`): every observation
/// in order, RTL, landed and disarmed; the number of observations.
fn assert_complete(dir: &Path, fly: &str, reasons: &[&str]) -> usize {
    let records = records(&dir.join("flight.jsonl"));
    let events = logged_events(&records);
    let reason = end_reason(&records);
    assert!(reasons.contains(&reason.as_str()), "{reason}: {events}\n{}", tail(dir, fly, 20));
    let n = logged_steps(&records).len();
    assert_eq!(logged_steps(&records), (0..n).collect::<Vec<_>>(), "{events}");
    assert!(has_event(&records, "landed and disarmed"), "{events}");
    assert_sure_on_position(&records);
    // ArduPilot routes the sensor's readings unchanged: none refused, and
    // no second source.
    let (refused, aside) = end_counts(&records);
    assert_eq!(refused.readings.total(), 0, "{refused:?}\n{events}");
    assert_eq!(aside.other_source, 0, "{aside:?}");
    eprintln!("{fly}: {reason} after {n} observations; set aside {aside:?}");
    n
}

/// The stop rule's ends.
const OWN_END: &[&str] = &["sure", "budget: steps"];

/// The observations of a whole survey, `None` when skipped.
fn survey(test: &str, extra: &[(&str, &str)], reasons: &[&str]) -> Option<usize> {
    let bench = Bench::new(test, false, false)?;
    let (ns, dir) = (&bench.ns, bench.dir());
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", extra);
    // The daemon first, as systemd would at boot: it retries until SITL listens.
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    wait_log_line(dir, "fly", "retrying every second", Duration::from_secs(20));
    let _ap = start_arducopter(ns, dir);
    let _sensor = start_sensor(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE);
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    assert!(
        status.success(),
        "fly failed ({status}):\n{}\n{}",
        tail(dir, "fly", 30),
        tail(dir, "arducopter", 10)
    );
    Some(assert_complete(dir, "fly", reasons))
}

/// The position stop rule on a real autopilot: the source within 5 m of
/// the estimate at p >= 0.95 before the budget of 150 moves, then home and
/// disarmed.
#[test]
fn real_arducopter_whole_survey_with_infotaxis() {
    let n = survey("real_arducopter_whole_survey_with_infotaxis", &[], &["sure"]);
    assert!(n.is_none_or(|n| n <= 151), "{n:?} observations");
}

#[test]
fn real_arducopter_whole_survey_with_the_value_net() {
    let model = format!("policy = \"value-net\"\nmodel = \"{}/models/fc.onnx\"", env!("CARGO_MANIFEST_DIR"));
    // The shipped nets see the paper's belief.
    // A flight-time budget shorter than any sure answer (the answer must
    // hold longer than the flight): the survey ends on its time budget.
    let edits = [
        ("policy = \"infotaxis\"", model.as_str()),
        ("kind = \"field\"", "kind = \"paper\""),
        ("hold_steps = 2 ", "hold_steps = 100 "),
        ("max_flight_s = 600.0", "max_flight_s = 60.0"),
    ];
    let n = survey("real_arducopter_whole_survey_with_the_value_net", &edits, &["budget: time"]);
    assert!(n.is_none_or(|n| (3..61).contains(&n)), "{n:?} observations");
}

/// The stop-rule net (`models/stop-summary.onnx`, on the position belief
/// its metadata names, the config's own) plans the whole survey on a real
/// autopilot to a sure answer before the budget of 150 moves.
#[test]
fn real_arducopter_whole_survey_with_the_stop_net() {
    let model = format!(
        "policy = \"value-net\"\nmodel = \"{}/models/stop-summary.onnx\"",
        env!("CARGO_MANIFEST_DIR")
    );
    let edits = [("policy = \"infotaxis\"", model.as_str())];
    let n = survey("real_arducopter_whole_survey_with_the_stop_net", &edits, &["sure"]);
    assert!(n.is_none_or(|n| n <= 151), "{n:?} observations");
}

/// A concentration sensor: the sensor node reports ppm at 10 Hz
/// (NAMED_VALUE_FLOAT `GAS_PPM`) on SERIAL1, ArduCopter routes it to the
/// daemon, whose front end counts it into hits; every interval's samples
/// are in the log, none refused. A 150 s budget keeps the test short.
#[test]
fn real_arducopter_survey_with_a_concentration_sensor() {
    let Some(bench) = Bench::new("real_arducopter_survey_with_a_concentration_sensor", false, false) else {
        return;
    };
    let (ns, dir) = (&bench.ns, bench.dir());
    let edits = [
        ("kind = \"mavlink\"", "kind = \"concentration\""),
        ("name = \"GAS_HITS\"", "name = \"GAS_PPM\""),
        ("max_flight_s = 600.0", "max_flight_s = 150.0"),
    ];
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", &edits);
    let _ap = start_arducopter(ns, dir);
    let extra = ["--concentration", "--sensor-name", "GAS_PPM"];
    let _sensor = start_sensor_with(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE, ARDUPILOT_SPEEDUP, &extra);
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    assert!(
        status.success(),
        "fly failed ({status}):\n{}\n{}",
        tail(dir, "fly", 30),
        tail(dir, "sensor", 10)
    );
    let n = assert_complete(dir, "fly", &["sure", "budget: steps", "budget: time"]);
    let records = records(&dir.join("flight.jsonl"));
    let windows: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            plumepilot::mission::flightlog::LogRecord::Samples { window, component_id, .. } => {
                Some((window.clone(), *component_id))
            }
            _ => None,
        })
        .collect();
    assert!(windows.len() > n, "{} intervals for {n} observations", windows.len());
    // The sensor node's component, about 10 samples a second, none refused.
    assert!(
        windows.iter().all(|(_, c)| *c == Some(158)),
        "{:?}",
        windows.iter().map(|w| w.1).collect::<Vec<_>>()
    );
    let samples: usize = windows.iter().map(|(w, _)| w.ppm.len()).sum();
    assert!(samples >= 8 * windows.len(), "{samples} samples in {} intervals", windows.len());
    assert!(windows.iter().all(|(w, _)| w.refused.total() == 0));
    let hits: f64 = windows.iter().map(|(w, _)| w.reading()).filter(|h| h.is_finite()).sum();
    assert!(hits > 0.0, "no whiff counted in {} intervals", windows.len());
}

/// Starts SITL, sensor and daemon; returns them once `n` observations are logged.
fn flying(
    ns: &Netns,
    dir: &Path,
    cfg: &Path,
    n: usize,
) -> (real_sitl::Proc, real_sitl::Proc, real_sitl::Proc) {
    let ap = start_arducopter(ns, dir);
    let sensor = start_sensor(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE);
    let fly = start_fly(ns, dir, cfg, &[], "fly");
    wait_observations(&dir.join("flight.jsonl"), n, FLIGHT, dir, "fly");
    (ap, sensor, fly)
}

#[test]
fn real_arducopter_operator_takeover_is_never_fought() {
    let test = "real_arducopter_operator_takeover_is_never_fought";
    let Some(bench) = Bench::new(test, false, true) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", &[]);
    let (_ap, _sensor, mut fly) = flying(ns, dir, &cfg, 5);
    // The ground station switches to LOITER and watches 20 s that it stays.
    let speed = ARDUPILOT_SPEEDUP.to_string();
    let out = python(ns, "gcs_action.py", &["tcp:127.0.0.1:5763", &speed, "loiter", "20"]).unwrap();
    assert!(out.contains("held LOITER"), "{out}");
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    let records = records(&dir.join("flight.jsonl"));
    let events = logged_events(&records);
    assert!(!status.success(), "an overridden survey is not complete");
    assert!(end_reason(&records).contains("override") || events.contains("override"), "{events}");
    let steps = logged_steps(&records);
    assert!(steps.len() >= 5 && steps.len() < 61, "{steps:?}");
}

#[test]
fn real_arducopter_low_battery_returns() {
    let test = "real_arducopter_low_battery_returns";
    let Some(bench) = Bench::new(test, false, true) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    // SITL's battery sits at 12.6 V: return below 11 V.
    let cfg = ardupilot_config(
        dir,
        "tcpout:127.0.0.1:5760",
        &[("finish = \"rtl\"", "finish = \"rtl\"\nrtl_battery_v = 11.0")],
    );
    let (_ap, _sensor, mut fly) = flying(ns, dir, &cfg, 4);
    let speed = ARDUPILOT_SPEEDUP.to_string();
    let out =
        python(ns, "gcs_action.py", &["tcp:127.0.0.1:5763", &speed, "param", "SIM_BATT_VOLTAGE", "10.5"])
            .unwrap();
    assert!(out.contains("set SIM_BATT_VOLTAGE"), "{out}");
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    let records = records(&dir.join("flight.jsonl"));
    let events = logged_events(&records);
    assert!(!status.success(), "a survey cut short by the battery is not complete");
    assert!(end_reason(&records).contains("battery"), "{events}");
    assert!(events.contains("returning to launch") && events.contains("landed and disarmed"), "{events}");
    assert!(logged_steps(&records).len() < 61, "{events}");
}

#[test]
fn real_arducopter_killed_and_resumed_loses_nothing() {
    let test = "real_arducopter_killed_and_resumed_loses_nothing";
    let Some(bench) = Bench::new(test, false, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", &[]);
    let log = dir.join("flight.jsonl");
    let (_ap, _sensor, fly) = flying(ns, dir, &cfg, 7);
    drop(fly); // SIGKILL mid-survey: no chance to clean up.
    let before = logged_steps(&records(&log));
    let mut again = start_fly(ns, dir, &cfg, &["--resume", log.to_str().unwrap()], "resume");
    let status = wait_exit(&mut again, FLIGHT, dir, "resume");
    assert!(status.success(), "resume failed:\n{}", tail(dir, "resume", 30));
    let records = records(&log);
    let events = logged_events(&records);
    assert!(has_event(&records, "resumed from the log"), "{events}");
    let n = logged_steps(&records).len();
    assert!(n > before.len(), "killed after {before:?}\n{events}");
    assert_eq!(logged_steps(&records), (0..n).collect::<Vec<_>>(), "killed after {before:?}\n{events}");
    assert!(OWN_END.contains(&end_reason(&records).as_str()), "{events}");
}

#[test]
fn real_arducopter_tcp_link_cut_and_back() {
    let test = "real_arducopter_tcp_link_cut_and_back";
    let Some(bench) = Bench::new(test, false, true) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let trigger = dir.join("cut-now");
    let python_bin = std::env::var_os("PLUMEPILOT_PYTHON").unwrap();
    let mut relay = ns.command(python_bin);
    relay
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/tests/python/tcp_cut.py"))
        .args(["6760", "5760"])
        .arg(&trigger);
    let _ap = start_arducopter(ns, dir);
    let _relay = spawn_logged(relay, dir, "relay");
    let _sensor = start_sensor(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE);
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:6760", &[]);
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    let log = dir.join("flight.jsonl");
    wait_observations(&log, 6, FLIGHT, dir, "fly");
    std::fs::write(&trigger, b"").unwrap();
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    assert!(status.success(), "fly failed:\n{}", tail(dir, "fly", 30));
    assert!(tail(dir, "relay", 20).contains("cut"), "the relay cut the link:\n{}", tail(dir, "relay", 20));
    let out = std::fs::read_to_string(dir.join("fly.log")).unwrap();
    assert!(out.contains("link reopened"), "{}", tail(dir, "fly", 30));
    assert_complete(dir, "fly", OWN_END);
}

/// As a user starts things: the autopilot, then the sensor (its own clock,
/// waiting for SERIAL1 to open), then the daemon; a short survey (12 moves)
/// to its own end with no reading refused.
#[test]
fn real_arducopter_sensor_started_before_the_daemon() {
    let test = "real_arducopter_sensor_started_before_the_daemon";
    let Some(bench) = Bench::new(test, false, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let _ap = start_arducopter(ns, dir);
    let _sensor = start_sensor(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE);
    // Up and waiting: SERIAL1 opens once SERIAL0 (the daemon) has a client.
    wait_log_line(dir, "sensor", "retrying every second", Duration::from_secs(10));
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", &[("max_steps = 150", "max_steps = 12")]);
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    assert!(status.success(), "fly failed:\n{}", tail(dir, "fly", 30));
    assert_complete(dir, "fly", OWN_END);
}

/// `survey.wind_from_deg = "auto"` on stock ArduCopter SITL: the daemon
/// asks for WIND, and with no drag fusion configured (`EK3_DRAG_BCOEF_X/Y`
/// are 0 in `copter.parm`) the EKF's wind is nil, so the survey must not
/// start: an event says why, no observation is taken, the vehicle holds.
#[test]
fn real_arducopter_auto_wind_without_an_estimate_holds() {
    let test = "real_arducopter_auto_wind_without_an_estimate_holds";
    let Some(bench) = Bench::new(test, false, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let edits = [("wind_from_deg = 270.0", "wind_from_deg = \"auto\"\nwind_sample_s = 10.0")];
    let cfg = ardupilot_config(dir, "tcpout:127.0.0.1:5760", &edits);
    let mut fly = start_fly(ns, dir, &cfg, &[], "fly");
    let _ap = start_arducopter(ns, dir);
    let _sensor = start_sensor(ns, dir, "tcpout:127.0.0.1:5762", SOURCE_NE);
    let status = wait_exit(&mut fly, FLIGHT, dir, "fly");
    let records = records(&dir.join("flight.jsonl"));
    let events = logged_events(&records);
    assert!(!status.success(), "the survey must not complete:\n{events}");
    let reason = end_reason(&records);
    assert!(
        reason.contains("wind too weak") && reason.contains("0.00 m/s"),
        "{reason}\n{events}\n{}",
        tail(dir, "fly", 20)
    );
    assert!(has_event(&records, "survey not started, holding"), "{events}");
    assert!(has_event(&records, "Hold: Accepted"), "{events}");
    assert!(logged_steps(&records).is_empty(), "{events}");
}
