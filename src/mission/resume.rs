//! What `--resume` continues from: the flight log's records, its grid and
//! wind, and the observations a fleet member shares again.

use super::config::FileConfig;
use super::fleet;
use super::flightlog::LogRecord;
use super::grid_map::GridMap;
use super::{MissionError, wind};
use std::path::PathBuf;

/// The observations of a log as its fleet shares them: this vehicle's
/// (`me`) and its peers'.
pub fn fleet_observations(me: u8, records: &[LogRecord]) -> Vec<fleet::SharedObservation> {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Observation { t_s, step, cell, pos_m, hits, hits_raw, .. } => Some(
                fleet::SharedObservation {
                    origin: me,
                    seq: *step as u32,
                    cell: *cell,
                    hits: *hits,
                    hits_raw: *hits_raw,
                    pos_m: *pos_m,
                    t_s: *t_s,
                }
                .quantised(),
            ),
            LogRecord::Peer { observation, .. } => Some(*observation),
            _ => None,
        })
        .collect()
}

/// What `--resume` continues from.
pub(super) struct Resume {
    pub(super) path: PathBuf,
    pub(super) records: Vec<LogRecord>,
    pub(super) map: GridMap,
    /// The wind measured for the grid, if it was.
    pub(super) wind: Option<wind::WindEstimate>,
}

impl Resume {
    pub(super) fn load(cfg: &FileConfig, path: &std::path::Path) -> Result<Self, MissionError> {
        let records = crate::mission::flightlog::read_log(path)?;
        let Some(LogRecord::Start { config, .. }) = records.first() else {
            return Err(MissionError::Resume(format!("{} has no start record", path.display())));
        };
        let Some((map, wind)) = crate::mission::flightlog::survey_grid(&records) else {
            return Err(MissionError::Resume(format!("{} has no grid", path.display())));
        };
        if config.model != cfg.model {
            return Err(MissionError::Resume(format!("{} was flown with another [model]", path.display())));
        }
        if config.survey.policy != cfg.survey.policy || config.survey.seed != cfg.survey.seed {
            return Err(MissionError::Resume(format!(
                "{} was flown with another policy or seed",
                path.display()
            )));
        }
        Ok(Resume { path: path.to_path_buf(), map, wind, records })
    }
}
