//! Helpers shared by the integration tests.

#![allow(dead_code)]

use plumepilot::mission::flightlog::LogRecord;

/// The step numbers of a flight log's observation records, in file order.
pub fn logged_steps(records: &[LogRecord]) -> Vec<usize> {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { step, .. } => Some(*step),
            _ => None,
        })
        .collect()
}

/// The flight log's events, one `t_s: what` per line, for failure messages.
pub fn logged_events(records: &[LogRecord]) -> String {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Event { t_s, what } => Some(format!("  {t_s:.1} s: {what}")),
            _ => None,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Replays a flight log as `replay` does (the grid and belief of its wind
/// record, if any) and returns the steps whose logged action differs.
pub fn replay_mismatches(records: &[LogRecord]) -> Vec<String> {
    let Some(LogRecord::Start { config, .. }) = records.first() else { panic!("no start record") };
    let (_, wind) = plumepilot::mission::flightlog::survey_grid(records).expect("a grid");
    let kernel = plumepilot::mission::wind::kernel_for(config, wind.as_ref()).expect("kernel");
    let spec = config.survey.policy_spec(&config.model, &config.belief, &kernel).expect("policy");
    let start = config.start_cell();
    let start = plumepilot::Cell::new(start[0], start[1]);
    let (_, _, mismatches) = plumepilot::mission::survey::Survey::replay(
        kernel,
        &spec,
        start,
        config.plan(),
        config.survey.seed,
        records,
    )
    .expect("replay");
    mismatches
}

/// The trainer's Python (`PLUMEPILOT_PYTHON`, set by tests/run-all.sh), or
/// `None` with a note when it is unset outside CI; CI must have it.
pub fn train_python() -> Option<std::ffi::OsString> {
    let python = std::env::var_os("PLUMEPILOT_PYTHON");
    if python.is_none() {
        assert!(std::env::var_os("CI").is_none(), "CI must run the training test: run tests/run-all.sh");
        eprintln!("skipped: PLUMEPILOT_PYTHON is not set (tests/run-all.sh sets it)");
    }
    python
}

/// Runs `cmd` and returns its stdout and stderr; panics with both if it fails.
pub fn run(cmd: &mut std::process::Command) -> String {
    let out = cmd.output().expect("cannot start");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{cmd:?} failed:\n{text}");
    text
}

/// The end record's refused and set-aside counts.
pub fn end_counts(
    records: &[LogRecord],
) -> (plumepilot::mission::refusals::Refused, plumepilot::mission::refusals::SetAside) {
    records
        .iter()
        .rev()
        .find_map(|r| match r {
            LogRecord::End { refused, set_aside, .. } => Some((**refused.as_ref()?, (*set_aside)?)),
            _ => None,
        })
        .expect("an end record with its counts")
}

/// Flies `opts` on the mock (the paused clock's lockstep) with its flight
/// log in a temporary folder: the result and the log's records.
pub async fn fly_demo(opts: plumepilot::demo::DemoOptions) -> (plumepilot::demo::DemoResult, Vec<LogRecord>) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let opts = plumepilot::demo::DemoOptions { log: log.clone(), ..opts };
    let cancel = tokio_util::sync::CancellationToken::new();
    let flight = plumepilot::demo::run(&opts, cancel, |_| {});
    let result = tokio::time::timeout(std::time::Duration::from_secs(150), flight)
        .await
        .expect("flight ends in time")
        .expect("flight runs");
    (result, plumepilot::mission::flightlog::read_log(&log).unwrap())
}
