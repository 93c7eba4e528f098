//! The flight log: JSON lines, one record per observation, each flushed and
//! synced to disk before the next move, framed by a start record (with the
//! whole configuration) and an end record (with the final estimate).
//!
//! A log cut short by a crash reads back up to its last complete line.

use crate::belief::Hypothesis;
use crate::grid::Action;
use crate::link::Flavor;
use crate::mission::config::FileConfig;
use crate::mission::grid_map::GridMap;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// The final estimate of a survey.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Most probable source cell, wind axis.
    pub i: usize,
    /// Most probable source cell, crosswind.
    pub j: usize,
    /// Its flux.
    pub flux: f64,
    /// Its posterior probability.
    pub p: f64,
    /// Posterior entropy, nats.
    pub entropy: f64,
    /// The cell's centre, local NED north, metres.
    pub north_m: f64,
    /// The cell's centre, local NED east, metres.
    pub east_m: f64,
    /// Latitude of the cell's centre, when the vehicle reported a global position.
    pub lat_deg: Option<f64>,
    /// Longitude of the cell's centre, likewise.
    pub lon_deg: Option<f64>,
    /// Marginal over the source's `i`.
    pub marginal_i: Vec<f64>,
    /// Marginal over the source's `j`.
    pub marginal_j: Vec<f64>,
    /// Marginal over the flux.
    pub marginal_flux: Vec<f64>,
    /// The most probable source cell `[i, j]`, marginal over the flux (the
    /// location answer; `i`, `j` above are the most probable cell and flux).
    #[serde(default)]
    pub cell: [usize; 2],
    /// Its probability.
    #[serde(default)]
    pub cell_p: f64,
    /// The smallest set of cells holding 50% of the location posterior.
    #[serde(default)]
    pub region_50: Vec<[usize; 2]>,
    /// ... 90%.
    #[serde(default)]
    pub region_90: Vec<[usize; 2]>,
    /// The answer in metres: a point, the radii around it that hold 50, 90
    /// and 95% of the posterior over positions, and the flux's 90% interval
    /// (absent in logs written before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<Box<crate::mission::position::PositionAnswer>>,
}

impl Estimate {
    /// Whether `other` comes from the same belief: every field but the
    /// placement in a vehicle's own frame (north, east, latitude, longitude,
    /// the position answer) is equal, bit for bit.
    pub fn same_belief(&self, other: &Estimate) -> bool {
        let placed = |e: &Estimate| Estimate {
            north_m: 0.0,
            east_m: 0.0,
            lat_deg: None,
            lon_deg: None,
            // Derived from the belief and the vehicle's own frame: its
            // metres differ in the last bits between frames.
            position: None,
            ..e.clone()
        };
        placed(self) == placed(other)
    }
}

/// One line of the flight log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LogRecord {
    /// First line.
    Start {
        /// Seconds since the Unix epoch.
        t_unix_s: f64,
        /// plumepilot version.
        version: String,
        /// The whole configuration.
        config: Box<FileConfig>,
        /// The autopilot.
        flavor: Flavor,
        /// Where the grid is.
        map: GridMap,
        /// Vehicle seconds per wall second.
        time_scale: f64,
    },
    /// One observation and what the planner made of it.
    Observation {
        /// Vehicle seconds since the start record.
        t_s: f64,
        /// Step (0 = the start observation).
        step: usize,
        /// The cell `[i, j]` the vehicle sampled from.
        cell: [usize; 2],
        /// Measured position at the sample, NED metres.
        pos_m: [f64; 3],
        /// The hit count used by the belief (rounded and clipped).
        hits: usize,
        /// The reading as the sensor sent it.
        hits_raw: f64,
        /// Posterior entropy after the update, nats.
        entropy: f64,
        /// Most probable hypothesis after the update.
        map: Hypothesis,
        /// The action chosen next (`None` after the last step).
        action: Option<Action>,
        /// Compute time of the update and the decision, microseconds.
        #[serde(default)]
        compute_us: f64,
        /// In a fleet: the cells the peers held or flew to when the action
        /// was chosen (the action never enters one).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        blocked: Vec<[usize; 2]>,
    },
    /// `survey.wind_from_deg = "auto"`: the wind measured after the climb
    /// and the grid turned downwind of it (this map replaces the start
    /// record's for everything after).
    Wind {
        /// Vehicle seconds since the start record.
        t_s: f64,
        /// The measurement.
        estimate: crate::mission::wind::WindEstimate,
        /// The grid from now on.
        map: GridMap,
    },
    /// A fleet peer's observation, folded into the shared belief when this
    /// record was written.
    Peer {
        /// Vehicle seconds since the start record.
        t_s: f64,
        /// The observation, with its origin.
        observation: crate::mission::fleet::SharedObservation,
    },
    /// A concentration sensor's sampling interval: every raw sample, the
    /// level and the hits counted (`sensor.kind = "concentration"`).
    Samples {
        /// Vehicle seconds since the start record, when it arrived.
        t_s: f64,
        /// The MAVLink component that sent the samples (`None`: serial).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        component_id: Option<u8>,
        /// The interval.
        window: crate::sensor::concentration::Window,
    },
    /// Something the operator should know (failsafe, mode change, retry).
    Event {
        /// Vehicle seconds since the start record.
        t_s: f64,
        /// What happened.
        what: String,
    },
    /// Last line.
    End {
        /// Vehicle seconds since the start record.
        t_s: f64,
        /// Why the mission ended.
        reason: String,
        /// Observations taken.
        steps: usize,
        /// The final estimate.
        estimate: Estimate,
        /// In a fleet: what the fleet link did.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fleet: Option<Box<crate::mission::fleet::FleetReport>>,
        /// Every input refused during the mission, by kind.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        refused: Option<Box<crate::mission::refusals::Refused>>,
        /// Good readings that were not observations, by why (not faults).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        set_aside: Option<crate::mission::refusals::SetAside>,
    },
}

/// The grid a log's observations were taken on, and the wind measured for
/// it: the last wind record's, else the start record's map.
pub fn survey_grid(records: &[LogRecord]) -> Option<(GridMap, Option<crate::mission::wind::WindEstimate>)> {
    let measured = records.iter().rev().find_map(|r| match r {
        LogRecord::Wind { estimate, map, .. } => Some((*map, Some(*estimate))),
        _ => None,
    });
    measured.or_else(|| match records.first() {
        Some(LogRecord::Start { map, .. }) => Some((*map, None)),
        _ => None,
    })
}

/// The log cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// I/O failure.
    #[error("flight log {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// A line in the middle of the file is not a record.
    #[error("flight log {path} line {line}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// No start record.
    #[error("flight log {0} has no start record")]
    NoStart(String),
}

/// An open flight log.
pub struct FlightLog {
    path: PathBuf,
    file: File,
}

impl FlightLog {
    /// Creates (or, to resume, appends to) the log at `path`.
    pub fn open(path: &Path, append: bool) -> Result<Self, LogError> {
        let io = |source| LogError::Io { path: path.display().to_string(), source };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(path)
            .map_err(io)?;
        Ok(FlightLog { path: path.to_path_buf(), file })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends a record, flushed and synced to disk before returning.
    pub fn append(&mut self, rec: &LogRecord) -> Result<(), LogError> {
        let io = |source| LogError::Io { path: self.path.display().to_string(), source };
        let mut line = serde_json::to_vec(rec).map_err(|e| io(std::io::Error::other(e)))?;
        line.push(b'\n');
        self.file.write_all(&line).map_err(io)?;
        self.file.flush().map_err(io)?;
        self.file.sync_data().map_err(io)
    }
}

/// Reads a log; a final line cut short (a crash mid-write) is ignored.
pub fn read_log(path: &Path) -> Result<Vec<LogRecord>, LogError> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|source| LogError::Io { path: name.clone(), source })?;
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .map_err(|source| LogError::Io { path: name.clone(), source })?;
    parse_lines(&lines, name)
}

/// Parses a log's text (`name` for errors), as [`read_log`] does a file's.
pub fn parse_log(text: &str, name: &str) -> Result<Vec<LogRecord>, LogError> {
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    parse_lines(&lines, name.to_string())
}

fn parse_lines(lines: &[String], name: String) -> Result<Vec<LogRecord>, LogError> {
    let mut out = Vec::new();
    let last = lines.len().saturating_sub(1);
    for (k, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(LogRecord::Start { t_unix_s, version, mut config, flavor, map, time_scale }) => {
                // A log from before the stop rule flew the paper's protocol:
                // replay and resume must not end it sooner than it was flown.
                if !line.contains("\"stop\":{") {
                    config.survey.stop = crate::config::StopRule::paper();
                }
                out.push(LogRecord::Start { t_unix_s, version, config, flavor, map, time_scale });
            }
            Ok(rec) => out.push(rec),
            Err(_) if k == last => tracing::warn!(path = %name, "ignoring a truncated last line"),
            Err(source) => return Err(LogError::Parse { path: name, line: k + 1, source }),
        }
    }
    if !matches!(out.first(), Some(LogRecord::Start { .. })) {
        return Err(LogError::NoStart(name));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StopRule;
    use crate::grid::Cell;

    #[test]
    fn a_log_from_before_the_stop_rule_replays_the_papers_protocol() {
        let dir = tempfile::tempdir().unwrap();
        let start = LogRecord::Start {
            t_unix_s: 0.0,
            version: "0.1.0".into(),
            config: Box::default(),
            flavor: Flavor::Px4,
            map: GridMap {
                origin_ne_m: [0.0, 0.0],
                start: Cell::new(5, 5),
                grid_size: 11,
                cell_m: 10.0,
                wind_from_deg: 270.0,
                altitude_m: 10.0,
            },
            time_scale: 1.0,
        };
        let line = serde_json::to_string(&start).unwrap();
        assert!(line.contains("\"stop\":{"), "{line}");
        // Today's log keeps its rule; an old one (no `stop`) flew 20 moves.
        let (now, old) = (dir.path().join("now.jsonl"), dir.path().join("old.jsonl"));
        std::fs::write(&now, format!("{line}\n")).unwrap();
        let stripped =
            line.replace(&format!(",\"stop\":{}", serde_json::to_string(&StopRule::default()).unwrap()), "");
        assert!(!stripped.contains("\"stop\""), "{stripped}");
        std::fs::write(&old, format!("{stripped}\n")).unwrap();
        let rule = |p: &Path| match read_log(p).unwrap().remove(0) {
            LogRecord::Start { config, .. } => config.survey.stop,
            other => panic!("{other:?}"),
        };
        assert_eq!(rule(&now), StopRule::default());
        assert_eq!(rule(&old), StopRule::paper());
    }
}
