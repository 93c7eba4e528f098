//! MAVSDK-Python 3.17.4, an off-the-shelf PX4 client, flies the PX4
//! personality with its documented offboard sequence: `set_position_ned`
//! then `offboard.start()` with no pause, after waiting for `is_armable`
//! (`sitl/tests/python/mavsdk_offboard.py`, against the `plumepilot-sitl`
//! binary). Skipped without `PLUMEPILOT_PYTHON`, except in CI.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn mavsdk_offboard_sequence_flies_the_px4_personality() {
    let Some(python) = std::env::var_os("PLUMEPILOT_PYTHON") else {
        assert!(std::env::var_os("CI").is_none(), "CI must run the MAVSDK test: run tests/run-all.sh");
        eprintln!("skipped: PLUMEPILOT_PYTHON is not set (tests/run-all.sh sets it)");
        return;
    };
    let mut mock = Command::new(env!("CARGO_BIN_EXE_plumepilot-sitl"))
        .args(["--autopilot", "px4", "--mavlink", "udpin:127.0.0.1:0", "--speedup", "2", "--no-sensor"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(mock.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let port = line.trim().rsplit(':').next().unwrap().to_string();
    // mavsdk_server's gRPC port: a free one, so parallel runs do not collide.
    let grpc = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port().to_string();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/mavsdk_offboard.py");
    let out = Command::new(python).arg(script).args([&port, &grpc]).output().expect("cannot run python");
    let _ = mock.kill();
    let _ = mock.wait();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "MAVSDK sequence failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for stage in ["armable", "offboard started", "reached the setpoint", "landed and disarmed"] {
        assert!(stdout.contains(stage), "{stage}: {stdout}");
    }
}
