//! The Debian package: `cargo deb` builds it from the tested (dev-profile)
//! binaries; unpacked into a temporary root it holds the daemon and the
//! mock, a verified systemd unit, the config as a conffile, the value nets
//! and the docs; and the packaged binary flies a complete simulated survey
//! with the packaged config and a packaged model.
//!
//! cargo-deb comes from `tests/run-all.sh` (pinned, in `target/tools`); run
//! alone without it, the test says so on stderr and stops.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The directory holding `cargo-deb`: the suite's pinned copy, else PATH.
fn cargo_deb_dir() -> Option<PathBuf> {
    let pinned = root().join("target/tools/bin");
    if pinned.join("cargo-deb").is_file() {
        return Some(pinned);
    }
    std::env::var_os("PATH")?.to_str()?.split(':').map(PathBuf::from).find(|d| d.join("cargo-deb").is_file())
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{cmd:?} failed:\n{text}");
    text
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn the_debian_package_installs_a_daemon_that_flies() {
    let Some(deb_dir) = cargo_deb_dir() else {
        eprintln!("package test SKIPPED: cargo-deb is not installed (tests/run-all.sh installs it)");
        return;
    };
    let cargo = env!("CARGO");
    let path = format!("{}:{}", deb_dir.display(), std::env::var("PATH").unwrap_or_default());
    // The binaries the package holds are the ones the suite tests (its
    // `cargo test --workspace` builds both; cargo is not run again in here).
    for bin in ["plumepilot", "plumepilot-sitl"] {
        assert!(root().join("target/debug").join(bin).is_file(), "target/debug/{bin} is built");
    }
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("deb");
    run(Command::new(cargo)
        .args(["deb", "--profile", "dev", "--no-build", "--output"])
        .arg(&out_dir)
        .current_dir(root())
        .env("PATH", &path));
    let debs: Vec<PathBuf> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "deb"))
        .collect();
    assert_eq!(debs.len(), 1, "{debs:?}");
    let deb = &debs[0];
    let name = deb.file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with(&format!("plumepilot_{}", env!("CARGO_PKG_VERSION"))), "{name}");

    // The control files: the conffile, the user, systemd's steps.
    let ctrl = tmp.path().join("ctrl");
    run(Command::new("dpkg-deb").arg("-e").arg(deb).arg(&ctrl));
    assert!(read(&ctrl.join("conffiles")).lines().any(|l| l == "/etc/plumepilot/plumepilot.toml"));
    let postinst = read(&ctrl.join("postinst"));
    assert!(postinst.contains("adduser --system"), "{postinst}");
    assert!(postinst.contains("deb-systemd-helper"), "systemd's fragments are in: {postinst}");
    let control = read(&ctrl.join("control"));
    assert!(control.contains("Package: plumepilot") && control.contains("Depends:"), "{control}");

    // The files.
    let fs = tmp.path().join("root");
    run(Command::new("dpkg-deb").arg("-x").arg(deb).arg(&fs));
    let unit = ["lib/systemd/system/plumepilot.service", "usr/lib/systemd/system/plumepilot.service"]
        .iter()
        .map(|p| fs.join(p))
        .find(|p| p.is_file())
        .expect("the systemd unit is packaged");
    for f in [
        "usr/bin/plumepilot",
        "usr/bin/plumepilot-sitl",
        "etc/plumepilot/plumepilot.toml",
        "usr/share/plumepilot/models/fc-field.onnx",
        "usr/share/plumepilot/models/fc.onnx",
        "usr/share/plumepilot/models/cnn.onnx",
        "usr/share/plumepilot/models/stop-summary.onnx",
        "usr/share/doc/plumepilot/README.md",
        "usr/share/doc/plumepilot/operations.md",
    ] {
        assert!(fs.join(f).is_file(), "{f} is packaged");
    }
    let u = read(&unit);
    for key in ["User=plumepilot", "StateDirectory=plumepilot", "Restart=on-failure", "ProtectSystem=strict"]
    {
        assert!(u.contains(key), "the unit has {key}");
    }
    let exec = u.lines().find_map(|l| l.strip_prefix("ExecStart=")).expect("ExecStart");
    assert!(exec.starts_with("/usr/bin/plumepilot fly --config /etc/plumepilot/plumepilot.toml"), "{exec}");

    // systemd's own check of the unit (its binary at the unpacked path):
    // it prints every unknown key and unparsable value, and exits 0 anyway.
    if Command::new("systemd-analyze").arg("--version").output().is_ok_and(|o| o.status.success()) {
        let checked = tmp.path().join("plumepilot.service");
        let bin = fs.join("usr/bin/plumepilot");
        std::fs::write(
            &checked,
            u.replace("ExecStart=/usr/bin/plumepilot", &format!("ExecStart={}", bin.display())),
        )
        .unwrap();
        let out = Command::new("systemd-analyze").arg("verify").arg(&checked).output().unwrap();
        let text =
            format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success() && text.trim().is_empty(), "systemd-analyze verify:\n{text}");
    } else {
        eprintln!("systemd-analyze is not installed: the unit was checked by its keys only");
    }

    // The packaged daemon flies a survey with the packaged config and model.
    let log = tmp.path().join("demo.jsonl");
    let json = run(Command::new(fs.join("usr/bin/plumepilot"))
        .args(["demo", "--virtual-clock", "--json", "--policy", "value-net", "--config"])
        .arg(fs.join("etc/plumepilot/plumepilot.toml"))
        .arg("--model")
        .arg(fs.join("usr/share/plumepilot/models/fc-field.onnx"))
        .arg("--log")
        .arg(&log));
    let start = json.find('{').expect("a JSON summary");
    let v = serde_json::Deserializer::from_str(&json[start..])
        .into_iter::<serde_json::Value>()
        .filter_map(Result::ok)
        .find(|v| v.get("completed").is_some())
        .unwrap_or_else(|| panic!("no summary: {json}"));
    assert_eq!(v["completed"], true, "{json}");
    assert!(log.is_file(), "the flight log is written");
}
