//! Real autopilots for the integration tests: ArduCopter 4.5.7 and PX4
//! v1.15.4 SITL (from `../shared/sitl/`, or `$PLUMEPILOT_ARDUCOPTER` and
//! `$PLUMEPILOT_PX4_DIR`), each in its own temporary directory and private
//! network namespace, so their servers on all addresses reach nothing.
//!
//! Without the binaries, or without the right to make a namespace, a test
//! is skipped: it says why on stderr and leaves a marker file in
//! `target/real-sitl-skips/`, which `.ci/run` turns into a failure whenever
//! `../shared/sitl` exists, so CI always flies the real autopilots.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use plumepilot::mission::flightlog::{LogRecord, read_log};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Simulated seconds per wall second of the ArduCopter flights. ArduCopter
/// SITL, the daemon and the sensor took about a third of one core together
/// at 10x (a whole survey: 8.5 s of CPU in 24 s), so 10x keeps pace on a
/// loaded 2-core machine.
pub const ARDUPILOT_SPEEDUP: f64 = 10.0;

/// Simulated seconds per wall second of the PX4 flights. PX4's SIH took
/// nearly a whole core at 10x (22 s of CPU in 25 s), and its offboard
/// setpoint loss is 1 simulated second: 5x keeps that 200 ms of wall time.
pub const PX4_SPEEDUP: f64 = 5.0;

/// One real SITL at a time per test binary: each wants a core to keep pace.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Serialises the real-SITL tests of one binary.
pub fn exclusive() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Records that `test` was skipped and why (see the module docs).
pub fn skip(test: &str, why: &str) {
    eprintln!("real-sitl test {test} SKIPPED: {why}");
    let dir = root().join("target/real-sitl-skips");
    let _ = std::fs::create_dir_all(&dir);
    let _ = std::fs::write(dir.join(test), why);
}

/// The ArduCopter binary and its `copter.parm`.
pub fn arducopter() -> Result<(PathBuf, PathBuf), String> {
    let bin = std::env::var_os("PLUMEPILOT_ARDUCOPTER")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/sitl/ardupilot/arducopter"));
    let parm = bin.with_file_name("copter.parm");
    if bin.is_file() && parm.is_file() {
        Ok((bin, parm))
    } else {
        Err(format!("no ArduCopter SITL at {} (set PLUMEPILOT_ARDUCOPTER)", bin.display()))
    }
}

/// The PX4 SITL folder (with `bin/px4` and `etc/`).
pub fn px4_dir() -> Result<PathBuf, String> {
    let dir = std::env::var_os("PLUMEPILOT_PX4_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/sitl/px4"));
    if dir.join("bin/px4").is_file() && dir.join("etc").is_dir() {
        Ok(dir)
    } else {
        Err(format!("no PX4 SITL at {} (set PLUMEPILOT_PX4_DIR)", dir.display()))
    }
}

/// A child process that is ended (SIGKILL) when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A private network namespace with its loopback up, held by a `sleep`
/// that we started and end.
pub struct Netns {
    holder: Proc,
}

impl Netns {
    /// A new namespace, or why none can be made here.
    pub fn new() -> Result<Netns, String> {
        let ours = std::fs::read_link("/proc/self/ns/net").map_err(|e| format!("no /proc: {e}"))?;
        let child = Command::new("unshare")
            .args(["-n", "--", "sleep", "1800"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot run unshare: {e}"))?;
        let holder = Proc(child);
        let pid = holder.0.id();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let theirs = std::fs::read_link(format!("/proc/{pid}/ns/net")).ok();
            if theirs.as_ref().is_some_and(|t| *t != ours) {
                break;
            }
            if Instant::now() > deadline {
                return Err("unshare -n did not make a network namespace (not root?)".into());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let ns = Netns { holder };
        let up = ns.command("ip").args(["link", "set", "lo", "up"]).status();
        match up {
            Ok(s) if s.success() => Ok(ns),
            other => Err(format!("cannot bring up loopback in the namespace: {other:?}")),
        }
    }

    /// `program` to be run inside the namespace.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new("nsenter");
        c.arg("-t").arg(self.holder.0.id().to_string()).args(["-n", "--"]).arg(program);
        c
    }
}

/// Starts `cmd` in `dir` with stdout and stderr to `dir/NAME.log`.
pub fn spawn_logged(mut cmd: Command, dir: &Path, name: &str) -> Proc {
    let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
    let child = cmd
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
    Proc(child)
}

/// The last `n` lines of `dir/NAME.log`, for failure messages.
pub fn tail(dir: &Path, name: &str, n: usize) -> String {
    let text = std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// ArduCopter SITL in `dir`, inside `ns`: SERIAL0 on 5760, SERIAL1 on 5762,
/// SERIAL2 on 5763 (the latter two open once 5760 has a client).
pub fn start_arducopter(ns: &Netns, dir: &Path) -> Proc {
    let (bin, parm) = arducopter().unwrap();
    let mut c = ns.command(bin);
    c.args(["--model", "+", "--speedup", &ARDUPILOT_SPEEDUP.to_string(), "--defaults"]).arg(parm).arg("-I0");
    spawn_logged(c, dir, "arducopter")
}

/// PX4 SITL with SIH in `dir`, inside `ns`: the onboard link to 14540, the
/// ground-station link to 14550.
pub fn start_px4(ns: &Netns, dir: &Path) -> Proc {
    start_px4_at(ns, dir, PX4_SPEEDUP)
}

/// [`start_px4`] at `speedup` simulated seconds per wall second.
pub fn start_px4_at(ns: &Netns, dir: &Path, speedup: f64) -> Proc {
    let mut c = ns.command(px4_workdir(dir));
    c.arg("-d")
        .env("PX4_SIM_MODEL", "sihsim_quadx")
        .env("PX4_SIMULATOR", "sihsim")
        .env("HEADLESS", "1")
        .env("PX4_SIM_SPEED_FACTOR", speedup.to_string());
    spawn_logged(c, dir, "px4")
}

/// Lays out `dir` as a PX4 working directory (`bin/` with the module
/// clients as real links to px4, whose shared copy has their targets as
/// text; `etc/`) and returns its px4.
fn px4_workdir(dir: &Path) -> PathBuf {
    let px4 = px4_dir().unwrap();
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    std::os::unix::fs::symlink(px4.join("bin/px4"), bin.join("px4")).unwrap();
    for entry in std::fs::read_dir(px4.join("bin")).unwrap() {
        let name = entry.unwrap().file_name();
        let s = name.to_string_lossy();
        if s.starts_with("px4-") {
            let target = if s.ends_with(".sh") { px4.join("bin").join(&name) } else { PathBuf::from("px4") };
            std::os::unix::fs::symlink(target, bin.join(&name)).unwrap();
        }
    }
    std::os::unix::fs::symlink(px4.join("etc"), dir.join("etc")).unwrap();
    bin.join("px4")
}

/// The simulated gas sensor on `endpoint`, source at `source_ne` metres.
pub fn start_sensor(ns: &Netns, dir: &Path, endpoint: &str, source_ne: [f64; 2]) -> Proc {
    start_sensor_at(ns, dir, endpoint, source_ne, ARDUPILOT_SPEEDUP)
}

/// [`start_sensor`] at `speedup`.
pub fn start_sensor_at(ns: &Netns, dir: &Path, endpoint: &str, source_ne: [f64; 2], speedup: f64) -> Proc {
    start_sensor_with(ns, dir, endpoint, source_ne, speedup, &[])
}

/// [`start_sensor_at`] with `extra` arguments (`--concentration`, say).
pub fn start_sensor_with(
    ns: &Netns,
    dir: &Path,
    endpoint: &str,
    source_ne: [f64; 2],
    speedup: f64,
    extra: &[&str],
) -> Proc {
    let bin = Path::new(env!("CARGO_BIN_EXE_plumepilot")).with_file_name("plumepilot-sitl");
    assert!(bin.exists(), "build plumepilot-sitl first (cargo build --workspace)");
    let mut c = ns.command(bin);
    c.args(["sensor", "--mavlink", endpoint, "--speedup", &speedup.to_string()])
        .arg(format!("--source-ned={},{}", source_ne[0], source_ne[1]))
        .args(["--flux", "3"])
        .args(extra);
    spawn_logged(c, dir, "sensor")
}

/// An example config from `docs/` with only `replace` applied (each pair
/// must match), written to `dir/NAME`.
pub fn config_from_docs(doc: &str, dir: &Path, name: &str, replace: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("docs").join(doc)).unwrap();
    for (from, to) in replace {
        assert!(text.contains(from), "{doc} no longer has {from:?}");
        text = text.replacen(from, to, 1);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `plumepilot fly` with `config` (and `extra` arguments) inside `ns`.
pub fn start_fly(ns: &Netns, dir: &Path, config: &Path, extra: &[&str], name: &str) -> Proc {
    start_fly_at(ns, dir, config, extra, name, ARDUPILOT_SPEEDUP)
}

/// [`start_fly`] at time scale `speedup`.
pub fn start_fly_at(ns: &Netns, dir: &Path, config: &Path, extra: &[&str], name: &str, speedup: f64) -> Proc {
    let mut c = ns.command(env!("CARGO_BIN_EXE_plumepilot"));
    c.args(["fly", "--time-scale", &speedup.to_string(), "--config"]).arg(config).args(extra);
    spawn_logged(c, dir, name)
}

/// Waits for `p` to exit, at most `limit`; its exit status.
pub fn wait_exit(p: &mut Proc, limit: Duration, dir: &Path, name: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return s;
        }
        assert!(Instant::now() < deadline, "{name} still running after {limit:?}:\n{}", tail(dir, name, 30));
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits until `dir/NAME.log` has a line containing `what`.
pub fn wait_log_line(dir: &Path, name: &str, what: &str, limit: Duration) {
    let deadline = Instant::now() + limit;
    let path = dir.join(format!("{name}.log"));
    while !std::fs::read_to_string(&path).unwrap_or_default().contains(what) {
        assert!(Instant::now() < deadline, "{name} never said {what:?}:\n{}", tail(dir, name, 30));
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits until the flight log at `log` holds at least `n` observations.
pub fn wait_observations(log: &Path, n: usize, limit: Duration, dir: &Path, name: &str) {
    let deadline = Instant::now() + limit;
    while observations(log) < n {
        assert!(
            Instant::now() < deadline,
            "fewer than {n} observations in {limit:?}:\n{}",
            tail(dir, name, 30)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Observations in the log so far (0 when it does not exist yet).
pub fn observations(log: &Path) -> usize {
    read_log(log).map(|r| crate::common::logged_steps(&r).len()).unwrap_or(0)
}

/// The flight log's records.
pub fn records(log: &Path) -> Vec<LogRecord> {
    read_log(log).unwrap()
}

/// Whether the log's events include one containing `what`.
pub fn has_event(records: &[LogRecord], what: &str) -> bool {
    records.iter().any(|r| matches!(r, LogRecord::Event { what: w, .. } if w.contains(what)))
}

/// The end record's reason.
pub fn end_reason(records: &[LogRecord]) -> String {
    records
        .iter()
        .rev()
        .find_map(|r| match r {
            LogRecord::End { reason, .. } => Some(reason.clone()),
            _ => None,
        })
        .unwrap_or_else(|| "no end record".into())
}

/// A survey that ended sure ended sure on position: the end record's
/// answer holds at least 95% of the posterior within its 5 m radius.
pub fn assert_sure_on_position(records: &[LogRecord]) {
    if end_reason(records) != "sure" {
        return;
    }
    let position = records.iter().rev().find_map(|r| match r {
        LogRecord::End { estimate, .. } => estimate.position.clone(),
        _ => None,
    });
    let p = position.expect("a position answer in the end record");
    assert!(p.radius_m == 5.0 && p.within_radius_p >= 0.95 && p.radius_95_m <= 5.0 + 1e-9, "{p:?}");
    eprintln!(
        "sure on position: N {:.1} E {:.1}, p = {:.3} within {} m",
        p.north_m, p.east_m, p.within_radius_p, p.radius_m
    );
}

/// Runs `sitl/tests/python/NAME` with `args` inside `ns` (the pinned
/// pymavlink of `$PLUMEPILOT_PYTHON`); its stdout, or why it failed.
pub fn python(ns: &Netns, script: &str, args: &[&str]) -> Result<String, String> {
    let python = std::env::var_os("PLUMEPILOT_PYTHON").ok_or("PLUMEPILOT_PYTHON is not set")?;
    let out = ns
        .command(python)
        .arg(root().join("sitl/tests/python").join(script))
        .args(args)
        .output()
        .map_err(|e| e.to_string())?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if out.status.success() {
        Ok(stdout)
    } else {
        Err(format!("{script} failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr)))
    }
}

/// One real-SITL test's bench: this binary's turn, a namespace and a
/// temporary directory (removed at the end).
pub struct Bench {
    /// The private network namespace.
    pub ns: Netns,
    dir: tempfile::TempDir,
    _turn: MutexGuard<'static, ()>,
}

impl Bench {
    /// The bench for `test`, or `None` when it must be skipped (recorded).
    pub fn new(test: &str, needs_px4: bool, needs_python: bool) -> Option<Bench> {
        let turn = exclusive();
        let ns = ready(test, needs_px4, needs_python)?;
        Some(Bench { ns, dir: tempfile::tempdir().unwrap(), _turn: turn })
    }

    /// The temporary directory: SITL's working directory, logs, configs.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for Bench {
    /// With `PLUMEPILOT_KEEP_SITL` set, the directory is kept for a look.
    fn drop(&mut self) {
        if std::env::var_os("PLUMEPILOT_KEEP_SITL").is_some() {
            let dir = std::mem::replace(&mut self.dir, tempfile::tempdir().unwrap());
            eprintln!("kept {}", dir.keep().display());
        }
    }
}

/// What the real-SITL tests need, or why a test must be skipped.
pub fn ready(test: &str, needs_px4: bool, needs_python: bool) -> Option<Netns> {
    let bins = if needs_px4 { px4_dir().map(|_| ()) } else { arducopter().map(|_| ()) };
    let python = if needs_python && std::env::var_os("PLUMEPILOT_PYTHON").is_none() {
        Err("PLUMEPILOT_PYTHON is not set (tests/run-all.sh sets it)".to_string())
    } else {
        Ok(())
    };
    match bins.and(python).and_then(|()| Netns::new()) {
        Ok(ns) => Some(ns),
        Err(why) => {
            skip(test, &why);
            None
        }
    }
}

/// The mavlink-router daemon (`../shared/mavlink-router/mavlink-routerd`, or
/// `$PLUMEPILOT_MAVLINK_ROUTER`).
pub fn mavlink_router() -> Result<PathBuf, String> {
    let bin = std::env::var_os("PLUMEPILOT_MAVLINK_ROUTER")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/mavlink-router/mavlink-routerd"));
    if bin.is_file() {
        Ok(bin)
    } else {
        Err(format!("no mavlink-routerd at {} (set PLUMEPILOT_MAVLINK_ROUTER)", bin.display()))
    }
}

/// mavlink-router with `conf` (INI) in `dir`, inside `ns` (`ns` = None: on
/// the host's loopback); its own empty config directory keeps the host's
/// `/etc/mavlink-router` out, and `TcpServerPort = 0` belongs in `conf`.
pub fn start_router(ns: Option<&Netns>, dir: &Path, name: &str, conf: &str) -> Proc {
    let bin = mavlink_router().unwrap();
    let conf_path = dir.join(format!("{name}.conf"));
    std::fs::write(&conf_path, conf).unwrap();
    let empty = dir.join(format!("{name}.d"));
    std::fs::create_dir_all(&empty).unwrap();
    let mut c = match ns {
        Some(ns) => ns.command(bin),
        None => Command::new(bin),
    };
    c.arg("-c").arg(&conf_path).arg("-d").arg(&empty);
    spawn_logged(c, dir, name)
}

/// ArduCopter SITL instance `instance` (ports 5760 + 10·instance) with
/// system id `sysid`, at `home` (lat, lon, alt, yaw), in `dir`, inside `ns`.
pub fn start_arducopter_instance(ns: &Netns, dir: &Path, instance: u8, sysid: u8, home: [f64; 4]) -> Proc {
    let (bin, parm) = arducopter().unwrap();
    let mut c = ns.command(bin);
    c.args(["--model", "+", "--speedup", &ARDUPILOT_SPEEDUP.to_string(), "--defaults"])
        .arg(parm)
        .arg(format!("-I{instance}"))
        .args(["--sysid", &sysid.to_string()])
        .arg(format!("--home={},{},{},{}", home[0], home[1], home[2], home[3]));
    spawn_logged(c, dir, "arducopter")
}

/// PX4 SITL (SIH) instance `instance` in `dir`, inside `ns`, at `home`
/// (lat, lon): the onboard link to 14540 + instance, the ground-station
/// link bound on 18570 + instance; rcS gives it system id instance + 1.
pub fn start_px4_instance(ns: &Netns, dir: &Path, instance: u8, home: [f64; 2]) -> Proc {
    let mut c = ns.command(px4_workdir(dir));
    c.args(["-d", "-i", &instance.to_string()])
        .env("PX4_SIM_MODEL", "sihsim_quadx")
        .env("PX4_SIMULATOR", "sihsim")
        .env("HEADLESS", "1")
        // PX4 1.15's rc script copies these into SIH_LOC_LAT0/LON0, integer
        // parameters in 1e-7 degrees: "47.39" would become 47 (4.7e-6°).
        .env("PX4_HOME_LAT", format!("{:.0}", home[0] * 1e7))
        .env("PX4_HOME_LON", format!("{:.0}", home[1] * 1e7))
        .env("PX4_SIM_SPEED_FACTOR", PX4_SPEEDUP.to_string());
    spawn_logged(c, dir, "px4")
}

/// The simulated gas sensor of vehicle `sysid` on `endpoint`, source at
/// `source_ne` metres from that vehicle's home, at `speedup`.
pub fn start_vehicle_sensor(
    ns: &Netns,
    dir: &Path,
    endpoint: &str,
    sysid: u8,
    source_ne: [f64; 2],
    speedup: f64,
) -> Proc {
    let bin = Path::new(env!("CARGO_BIN_EXE_plumepilot")).with_file_name("plumepilot-sitl");
    assert!(bin.exists(), "build plumepilot-sitl first (cargo build --workspace)");
    let mut c = ns.command(bin);
    c.args(["sensor", "--mavlink", endpoint, "--speedup", &speedup.to_string()])
        .arg(format!("--source-ned={},{}", source_ne[0], source_ne[1]))
        .args(["--flux", "3", "--system-id", &sysid.to_string(), "--seed", &sysid.to_string()]);
    spawn_logged(c, dir, "sensor")
}
