//! The fault matrix: actual simulated flights with a fault injected
//! mid-survey. Each asserts a safe end state, zero lost (or doubled)
//! observations in the log, and zero geofence violations in the world's
//! ground-truth track. Every fault is flown in the mean plume and in the
//! filament (turbulent) plume.
//!
//! Each runs on tokio's paused clock (`start_paused`): the world and the
//! daemon share one virtual time that only advances when both are idle, so
//! the flights are in lockstep however slow the machine.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::config::StopRule;
use plumepilot::demo::{DemoOptions, DemoResult, run};
use plumepilot::eval::PlumeModel;
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot_sitl::{Autopilot, Mode, ScheduledFault};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

/// What a safe end looks like for a fault.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SafeEnd {
    /// Survey completed, vehicle home, landed, disarmed.
    Completed,
    /// Stopped early and returned home (battery).
    Returned,
    /// Left to someone else, in this mode: the daemon stopped commanding.
    Yielded(Mode),
    /// Stopped early, holding under our last command.
    Held,
}

async fn fly(
    autopilot: Autopilot,
    fault: &str,
    seed: u64,
    plume: PlumeModel,
) -> (DemoResult, Vec<LogRecord>) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let mut opts = DemoOptions {
        autopilot,
        seed,
        speedup: 25.0,
        log: log.clone(),
        faults: vec![ScheduledFault::parse(fault).unwrap()],
        ..DemoOptions::default()
    };
    opts.base.world.plume = plume;
    // The faults strike at fixed times: the paper's whole 20-step survey,
    // not one the stop rule may end first.
    opts.survey.stop = StopRule::paper();
    let result = tokio::time::timeout(Duration::from_secs(150), run(&opts, CancellationToken::new(), |_| {}))
        .await
        .expect("flight ends in time")
        .expect("flight runs");
    (result, read_log(&log).unwrap())
}

/// The seeds each fault is flown with: 2 to 4, or `FAULT_MATRIX_SEEDS=A..B`
/// (inclusive) for a wider sweep. Time is virtual (paused and auto-advanced
/// by tokio), so a flight takes a fraction of a second and its outcome does not
/// depend on how loaded the machine is.
fn seeds() -> std::ops::RangeInclusive<u64> {
    let Ok(spec) = std::env::var("FAULT_MATRIX_SEEDS") else { return 2..=4 };
    let (a, b) = spec.split_once("..").expect("FAULT_MATRIX_SEEDS=A..B");
    a.parse().unwrap()..=b.parse().unwrap()
}

async fn check(autopilot: Autopilot, fault: &str, want: SafeEnd) {
    for seed in seeds() {
        for plume in [PlumeModel::Mean, PlumeModel::Filament] {
            check_seed(autopilot, fault, want, seed, plume).await;
        }
    }
}

async fn check_seed(autopilot: Autopilot, fault: &str, want: SafeEnd, seed: u64, plume: PlumeModel) {
    let (r, records) = fly(autopilot, fault, seed, plume).await;
    let m = &r.mission;
    let ctx = format!(
        "{autopilot:?} {fault} seed {seed} {plume:?} plume: {} after {} observations; events:\n{}",
        m.reason,
        m.steps,
        common::logged_events(&records)
    );
    // Every observation taken is in the log exactly once, in order.
    let steps = common::logged_steps(&records);
    assert_eq!(steps, (0..m.steps).collect::<Vec<_>>(), "{ctx}");
    assert!(matches!(records.last(), Some(LogRecord::End { .. })), "{ctx}: end record");
    // The ground truth never left the geofence (grid plus one cell), unless
    // the fault itself pushed the vehicle out.
    if !fault.contains("push") {
        for p in r.track.iter().filter(|p| p.armed && p.alt_m > 1.0) {
            assert!(m.map.inside([p.north_m, p.east_m], 10.0) && p.alt_m < 60.0, "{ctx}: geofence {p:?}");
        }
    }
    let last = r.track.last().unwrap();
    let home = last.north_m.hypot(last.east_m) < 2.0;
    match want {
        SafeEnd::Completed => {
            assert!(m.completed && m.steps == 21, "{ctx}");
            assert!(!last.armed && home, "{ctx}: {last:?}");
        }
        SafeEnd::Returned => {
            assert!(!m.completed && m.steps < 21, "{ctx}");
            assert!(!last.armed && home, "{ctx}: {last:?}");
        }
        SafeEnd::Yielded(mode) => {
            assert!(!m.completed, "{ctx}");
            assert_eq!(last.mode, mode, "{ctx}: left in the mode someone else chose");
        }
        SafeEnd::Held => {
            assert!(!m.completed, "{ctx}");
            assert_eq!(last.mode, Mode::Hold, "{ctx}");
            assert!(last.armed && last.alt_m > 5.0, "{ctx}: holding in the air {last:?}");
        }
    }
}

macro_rules! matrix {
    ($($name:ident: $ap:expr, $fault:expr => $want:expr;)*) => {$(
        #[tokio::test(start_paused = true)]
        async fn $name() {
            check($ap, $fault, $want).await;
        }
    )*};
}

matrix! {
    loss_20_percent: Autopilot::Px4, "5:loss=0.2" => SafeEnd::Completed;
    loss_40_percent: Autopilot::Px4, "5:loss=0.4" => SafeEnd::Completed;
    loss_40_percent_ardupilot: Autopilot::Ardupilot, "5:loss=0.4" => SafeEnd::Completed;
    lost_acks: Autopilot::Ardupilot, "1:acks=0.5" => SafeEnd::Completed;
    blackout_5_s: Autopilot::Px4, "40:blackout/5" => SafeEnd::Completed;
    blackout_5_s_ardupilot: Autopilot::Ardupilot, "40:blackout/5" => SafeEnd::Completed;
    malformed_and_unknown_frames: Autopilot::Px4, "1:junk=0.5" => SafeEnd::Completed;
    short_sensor_silence: Autopilot::Px4, "30:sensor/4" => SafeEnd::Completed;
    long_sensor_silence: Autopilot::Px4, "30:sensor/60" => SafeEnd::Held;
    low_battery: Autopilot::Px4, "40:battery=0.2" => SafeEnd::Returned;
    operator_override: Autopilot::Px4, "50:takeover" => SafeEnd::Yielded(Mode::Posctl);
    operator_override_ardupilot: Autopilot::Ardupilot, "50:takeover" => SafeEnd::Yielded(Mode::Hold);
    position_estimate_lost: Autopilot::Ardupilot, "40:position/60" => SafeEnd::Yielded(Mode::Land);
    autopilot_reboot: Autopilot::Px4, "40:reboot/4" => SafeEnd::Yielded(Mode::Land);
    geofence_breach: Autopilot::Px4, "40:push=120" => SafeEnd::Returned;
}
