//! `--trace` output: JSON lines, a header with the model, then every step of
//! every episode and one summary line per episode.

use crate::config::{BeliefConfig, ModelConfig};
use crate::eval::{EpisodeResult, StepRecord};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};

/// One line of a trace file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum TraceRecord {
    /// First line: what produced the trace.
    Header {
        /// The model configuration.
        model: ModelConfig,
        /// Policy name.
        policy: String,
        /// Base seed.
        seed: u64,
        /// The belief the episodes kept, and the cell size it was built
        /// for, metres (absent in traces from before: the paper's).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        belief: Option<Box<(BeliefConfig, f64)>>,
    },
    /// One observation.
    Step(StepRecord),
    /// The end of one episode.
    Episode {
        /// Episode number.
        episode: usize,
        /// True source cell `[i, j]`.
        truth_cell: [usize; 2],
        /// True flux index.
        truth_flux: usize,
        /// Whether the episode succeeded.
        success: bool,
        /// Cumulative entropy, nats.
        cumulative_entropy: f64,
    },
}

/// A trace file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// I/O failure.
    #[error("trace I/O: {0}")]
    Io(#[from] std::io::Error),
    /// A line is not a trace record.
    #[error("trace line {line}: {source}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// The file has no header line.
    #[error("trace has no header line")]
    NoHeader,
}

/// Writes a whole trace: header, then each episode's steps and summary.
pub fn write_trace(
    out: &mut impl Write,
    model: &ModelConfig,
    policy: &str,
    seed: u64,
    belief: Option<(BeliefConfig, f64)>,
    results: &[EpisodeResult],
) -> Result<(), TraceError> {
    let n = model.grid_size;
    let belief = belief.map(Box::new);
    let header = TraceRecord::Header { model: model.clone(), policy: policy.to_string(), seed, belief };
    serde_json::to_writer(&mut *out, &header).map_err(std::io::Error::from)?;
    writeln!(out)?;
    for (episode, r) in results.iter().enumerate() {
        for s in &r.steps {
            serde_json::to_writer(&mut *out, &TraceRecord::Step(s.clone())).map_err(std::io::Error::from)?;
            writeln!(out)?;
        }
        let cell = r.truth % (n * n);
        let rec = TraceRecord::Episode {
            episode,
            truth_cell: [cell / n, cell % n],
            truth_flux: r.truth_flux,
            success: r.success,
            cumulative_entropy: r.cumulative_entropy,
        };
        serde_json::to_writer(&mut *out, &rec).map_err(std::io::Error::from)?;
        writeln!(out)?;
    }
    out.flush()?;
    Ok(())
}

/// A trace read back: the model and the records after the header.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The model that produced it.
    pub model: ModelConfig,
    /// The belief and cell size, metres, where the header names them.
    pub belief: Option<(BeliefConfig, f64)>,
    /// Every record after the header.
    pub records: Vec<TraceRecord>,
}

impl Trace {
    /// Reads a trace from JSON lines.
    pub fn read(input: impl BufRead) -> Result<Self, TraceError> {
        let mut model = None;
        let mut belief = None;
        let mut records = Vec::new();
        for (k, line) in input.lines().enumerate() {
            let line = line?;
            if line.trim().is_empty() {
                continue;
            }
            let rec: TraceRecord =
                serde_json::from_str(&line).map_err(|source| TraceError::Parse { line: k + 1, source })?;
            match rec {
                TraceRecord::Header { model: m, belief: b, .. } => {
                    model = Some(m);
                    belief = b.map(|b| *b);
                }
                other => records.push(other),
            }
        }
        Ok(Trace { model: model.ok_or(TraceError::NoHeader)?, belief, records })
    }

    /// A flight log as a one-episode trace (episode 0), for `plot trace`.
    pub fn from_flight_log(records: &[crate::mission::flightlog::LogRecord]) -> Option<Self> {
        use crate::mission::flightlog::LogRecord;
        let model = records.iter().find_map(|r| match r {
            LogRecord::Start { config, .. } => Some(config.model.clone()),
            _ => None,
        })?;
        let mut prev: Option<crate::grid::Action> = None;
        let mut steps = Vec::new();
        for r in records {
            if let LogRecord::Observation { step, cell, hits, entropy, action, .. } = r {
                steps.push(TraceRecord::Step(StepRecord {
                    episode: 0,
                    step: *step,
                    action: prev,
                    cell: *cell,
                    hits: *hits,
                    entropy: *entropy,
                    origin: None,
                }));
                prev = *action;
            }
            // A fleet member's log: the peers' observations, with their origin.
            if let LogRecord::Peer { observation: o, .. } = r {
                steps.push(TraceRecord::Step(StepRecord {
                    episode: 0,
                    step: o.seq as usize,
                    action: None,
                    cell: o.cell,
                    hits: o.hits,
                    entropy: f64::NAN,
                    origin: Some(o.origin),
                }));
            }
        }
        (!steps.is_empty()).then_some(Trace { model, belief: None, records: steps })
    }

    /// The steps of one episode, in order.
    pub fn episode_steps(&self, episode: usize) -> Vec<&StepRecord> {
        self.records
            .iter()
            .filter_map(|r| match r {
                TraceRecord::Step(s) if s.episode == episode => Some(s),
                _ => None,
            })
            .collect()
    }

    /// The true source `([i, j], flux index)` of one episode, if recorded.
    pub fn episode_truth(&self, episode: usize) -> Option<([usize; 2], usize)> {
        self.records.iter().find_map(|r| match r {
            TraceRecord::Episode { episode: e, truth_cell, truth_flux, .. } if *e == episode => {
                Some((*truth_cell, *truth_flux))
            }
            _ => None,
        })
    }
}
