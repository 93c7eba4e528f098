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

/// What `fly --continue` does with the log at `path`: `Some(path)` to
/// resume an unfinished survey; `None` to start afresh, after moving a
/// finished (or unreadable) log aside as `NAME.UNIXSECONDS.jsonl`, so no
/// observation ever taken is overwritten.
pub fn continue_from(path: &std::path::Path) -> Result<Option<PathBuf>, super::flightlog::LogError> {
    let io = |source| super::flightlog::LogError::Io { path: path.display().to_string(), source };
    match std::fs::metadata(path) {
        Ok(m) if m.len() > 0 => {}
        Ok(_) => return Ok(None),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io(e)),
    }
    let unfinished = match super::flightlog::read_log(path) {
        Ok(records) => !matches!(records.last(), Some(LogRecord::End { .. })),
        Err(e) => {
            tracing::warn!(error = %e, "the flight log cannot be continued; keeping it aside");
            false
        }
    };
    if unfinished {
        return Ok(Some(path.to_path_buf()));
    }
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let stem = path.file_stem().map_or_else(|| "flight".into(), |s| s.to_string_lossy().into_owned());
    let aside = path.with_file_name(format!("{stem}.{stamp}.jsonl"));
    std::fs::rename(path, &aside).map_err(io)?;
    tracing::info!(kept = %aside.display(), "the last survey's log is kept; starting a new one");
    Ok(None)
}
