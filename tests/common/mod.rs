//! Helpers shared by the integration tests.

#![allow(dead_code)]

use plumepilot::flightlog::LogRecord;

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
