//! The mock's ArduPilot personality against real ArduCopter 4.5.7 SITL:
//! `sitl/tests/python/conformance.py` plays the same scripted exchanges
//! (the ACK of each command the daemon uses in each state, the mode
//! numbers, take-off with and without a setpoint stream, which streams
//! arrive unasked on which port, the arming refusal before the EKF is
//! ready, LAND and RTL to disarmed) against both, and every observation
//! must agree. `docs/sitl.md` keeps the table.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod real_sitl;

use real_sitl::*;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

/// Simulated seconds per wall second of both runs.
const SPEED: &str = "10";

fn observations(stdout: &str) -> BTreeMap<String, serde_json::Value> {
    // pymavlink prints its connection retries on stdout: the JSON is the last line.
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("no JSON from the script ({e}):\n{stdout}"))
}

fn against_mock() -> BTreeMap<String, serde_json::Value> {
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_plumepilot")).with_file_name("plumepilot-sitl");
    let mut mock = Command::new(bin)
        .args([
            "--autopilot",
            "ardupilot",
            "--mavlink",
            "tcpin:127.0.0.1:0",
            "--mavlink",
            "tcpin:127.0.0.1:0",
        ])
        // ArduCopter SITL needs about 20 simulated seconds for its EKF.
        .args(["--speedup", SPEED, "--ekf-ready-s", "20", "--no-sensor"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(mock.stdout.take().unwrap()).lines();
    let mut port = || format!("tcp:{}", lines.next().unwrap().unwrap().rsplit(' ').next().unwrap());
    let (a, b) = (port(), port());
    let _mock = Proc(mock);
    let python = std::env::var_os("PLUMEPILOT_PYTHON").unwrap();
    let out = Command::new(python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/tests/python/conformance.py"))
        .args([&a, &b, SPEED])
        .output()
        .unwrap();
    assert!(out.status.success(), "against the mock:\n{}", String::from_utf8_lossy(&out.stderr));
    observations(&String::from_utf8_lossy(&out.stdout))
}

#[test]
fn the_mock_ardupilot_answers_as_real_arducopter_does() {
    let test = "the_mock_ardupilot_answers_as_real_arducopter_does";
    let Some(bench) = Bench::new(test, false, true) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let (bin, parm) = arducopter().unwrap();
    let mut sitl = ns.command(bin);
    sitl.args(["--model", "+", "--speedup", SPEED, "--defaults"]).arg(parm).arg("-I0");
    let _ap = spawn_logged(sitl, dir, "arducopter");
    let real = observations(
        &python(ns, "conformance.py", &["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5762", SPEED]).unwrap(),
    );
    let mock = against_mock();
    let mut table = String::from("| observation | ArduCopter 4.5.7 SITL | mock |\n|---|---|---|\n");
    let mut differ = Vec::new();
    for key in real.keys().chain(mock.keys().filter(|k| !real.contains_key(*k))) {
        let (r, m) = (&real.get(key), &mock.get(key));
        table += &format!("| {key} | {} | {} |\n", show(r), show(m));
        if r != m {
            differ.push(key.clone());
        }
    }
    eprintln!("{table}");
    assert!(differ.is_empty(), "the mock differs from ArduCopter on {differ:?}:\n{table}");
}

fn show(v: &Option<&serde_json::Value>) -> String {
    v.map_or("(missing)".into(), |v| v.to_string())
}
