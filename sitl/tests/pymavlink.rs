//! The PX4 personality checked by a real client: pymavlink flies the
//! standard sequence against the `plumepilot-sitl` binary from outside the
//! Rust code (`sitl/tests/python/px4_sequence.py`).
//!
//! `tests/run-all.sh` installs the pinned packages in a virtual environment
//! and points `PLUMEPILOT_PYTHON` at it. Without that variable the test is
//! skipped with a message, except in CI (`CI` set), where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

#[test]
fn pymavlink_flies_the_px4_personality() {
    let Some(python) = std::env::var_os("PLUMEPILOT_PYTHON") else {
        assert!(std::env::var_os("CI").is_none(), "CI must run the pymavlink test: run tests/run-all.sh");
        eprintln!("skipped: PLUMEPILOT_PYTHON is not set (tests/run-all.sh sets it)");
        return;
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/px4_sequence.py");
    let out = Command::new(python)
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_plumepilot-sitl"))
        .output()
        .expect("cannot run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "pymavlink sequence failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("reached the setpoint") && stdout.contains("landed and disarmed"), "{stdout}");
}
