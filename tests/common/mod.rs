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
