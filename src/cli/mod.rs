//! Command-line arguments.

pub mod answers;
mod eval;

pub use eval::{EvalArgs, StopArgs};

use anyhow::{Result, bail};
use clap::{Args, Parser, Subcommand};
use plumepilot::config::{HitCaps, ModelConfig};
use plumepilot::mission::config::FileConfig;
use std::path::PathBuf;

/// Guide a drone by information gain to find a gas source and its flux.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once at start-up
pub enum Command {
    /// Evaluate a policy over many simulated episodes (the paper's protocol).
    Eval(EvalArgs),
    /// Fly a complete simulated survey against the built-in mock autopilot.
    Demo(DemoArgs),
    /// Fly many simulated surveys (seeds FIRST..LAST) on the virtual clock
    /// and report success, completion and estimate errors.
    Flights(FlightsArgs),
    /// Fly a survey with a real autopilot (PX4 or ArduPilot) over MAVLink.
    Fly(FlyArgs),
    /// Rebuild the belief from a flight log and print the same final estimate.
    Replay(ReplayArgs),
    /// Draw the paper's figures.
    #[command(subcommand)]
    Plot(PlotCommand),
    /// Write the hit kernel and the configuration signature for the trainer
    /// (`kernel.npy`, `signature.json`).
    Kernel(KernelArgs),
    /// Time one value-net decision under tract (fixed work, one thread),
    /// and optionally onnxruntime on the same successors.
    Netbench(NetbenchArgs),
}

/// `plumepilot netbench`.
#[derive(Debug, Args)]
pub struct NetbenchArgs {
    /// The ONNX value net (paper setting).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Timed repetitions of each measurement (the median is reported).
    #[arg(long, default_value_t = 200)]
    pub repeats: usize,
    /// A Python with onnxruntime: also time it on the same successors.
    #[arg(long, value_name = "PYTHON")]
    pub onnxruntime: Option<PathBuf>,
    /// Also time a decision that skips the net on each move's least likely
    /// outcomes up to this total probability (`eval --skip-mass`).
    #[arg(long, default_value_t = 0.01)]
    pub skip_mass: f64,
    /// Also time every node of the plans (with the fastest batching
    /// found) and print where the net's time goes.
    #[arg(long)]
    pub profile: bool,
    /// Apply this tract model transform (for example `conv_nhwc`) to the
    /// plans before they are optimised; repeatable.
    #[arg(long = "transform", value_name = "NAME")]
    pub transforms: Vec<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `plumepilot kernel`.
#[derive(Debug, Args)]
pub struct KernelArgs {
    /// Model constants.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Output folder (created if absent).
    #[arg(long, default_value = "kernel")]
    pub out: PathBuf,
    /// The belief whose kernel to write (field: the config's `[belief]`).
    #[arg(long, default_value = "paper", value_parser = ["paper", "field"])]
    pub belief: String,
    /// Write every atmosphere's law instead (`world.npy`, `world.json`).
    #[arg(long)]
    pub world: bool,
}

/// Logging options shared by the flying commands.
#[derive(Debug, Clone, Args)]
pub struct LogArgs {
    /// Log lines as JSON instead of text (level from RUST_LOG).
    #[arg(long)]
    pub log_json: bool,
}

/// Parses a cell written `i,j`.
fn cell_pair(s: &str) -> Result<[usize; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [i, j] => match (i.parse(), j.parse()) {
            (Ok(i), Ok(j)) => Ok([i, j]),
            _ => Err(format!("{s:?} is not a cell: write it i,j with whole numbers, e.g. 2,5")),
        },
        _ => Err(format!("{s:?} is not a cell: write it i,j, e.g. 2,5")),
    }
}

/// What a simulated flight flies (`demo`, `flights`).
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Policy: infotaxis, n-step, space-aware, random, lawnmower, stay, value-net.
    #[arg(long, default_value = "infotaxis")]
    pub policy: String,
    /// The ONNX value net of `--policy value-net`.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Lookahead depth of the n-step (default 2) and value-net (default 1) policies.
    #[arg(long)]
    pub depth: Option<usize>,
    /// With sub-cell source positions: plan on cells while the sub-cell
    /// positions hold at least this fraction of their uniform entropy (0 =
    /// always, above 1 = never); default: the config's `survey.coarse_plan`.
    #[arg(long)]
    pub coarse_plan: Option<f64>,
    /// The belief: field or paper. Default: the config's `belief.kind`
    /// (field); with `--policy value-net`, the belief the net names.
    #[arg(long, value_parser = ["paper", "field"])]
    pub belief: Option<String>,
    /// The world's plume: mean (Eq. 1, Poisson hits) or filament (puffs
    /// that meander with the wind); default: the config's `world.plume`.
    #[arg(long, value_parser = ["mean", "filament"])]
    pub plume: Option<String>,
    /// The simulated gas sensor: hits (NAMED_VALUE_INT counts) or
    /// concentration (ppm samples at 10 Hz, counted into hits by the
    /// daemon's front end, `[sensor.concentration]`); default: the
    /// config's `sensor.kind`.
    #[arg(long, value_parser = ["hits", "concentration"])]
    pub sensor: Option<String>,
    /// A foreign plume world: a field file (`.npz`: `concentration`
    /// `[T, A, B]` ppm in the survey grid's frame, docs/sitl.md) instead of
    /// the world's own plume, read by a concentration sensor; its source is
    /// the truth.
    #[arg(long, value_name = "FILE")]
    pub plume_file: Option<PathBuf>,
    /// A config file whose [model], [belief], [world], [sensor] and [survey]
    /// sections apply.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The stop rule and budget (default: the config's `[survey.stop]`,
    /// sure at 0.95 on the location within 60 steps).
    #[command(flatten)]
    pub stop: StopArgs,
    /// Fly a fleet of N drones (system ids 1..N, 2 to 16) that share one
    /// belief over MAVLink; 1 flies a single drone.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=16))]
    pub drones: u8,
    /// In a fleet: the chance that the radio mesh between the vehicles
    /// drops each datagram (0 to 0.9).
    #[arg(long, default_value_t = 0.0)]
    pub fleet_loss: f64,
    /// In a fleet: how long a member waits for the lower system ids to
    /// decide the same step (`fleet.turn_wait_s`; 0 = claims only, no turns).
    #[arg(long, value_name = "S")]
    pub fleet_turn_wait_s: Option<f64>,
    /// In a fleet: cells between neighbouring members' start slots
    /// (`fleet.slot_spacing_cells`, 1 to 5).
    #[arg(long, value_name = "CELLS", value_parser = clap::value_parser!(u8).range(1..=5))]
    pub fleet_slot_spacing_cells: Option<u8>,
}

/// `plumepilot flights`.
#[derive(Debug, Args)]
pub struct FlightsArgs {
    /// Seeds to fly, FIRST..LAST (inclusive): one survey each.
    #[arg(long, default_value = "1..200")]
    pub seeds: String,
    /// Mock personality: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    pub autopilot: String,
    /// Policy, belief, plume and config.
    #[command(flatten)]
    pub sim: SimArgs,
    /// Write the report (and every flight) as JSON to FILE ("-" for stdout).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Keep each flight's log in this directory (default: a temporary one,
    /// removed at the end).
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Logging.
    #[command(flatten)]
    pub logging: LogArgs,
}

/// `plumepilot demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Mock personality: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    pub autopilot: String,
    /// Seed of the true source, the sensor and the world.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 20.0)]
    pub speedup: f64,
    /// Fly on a virtual clock instead: the mock and the daemon share one
    /// paused clock that jumps ahead whenever both are idle, so the survey
    /// runs as fast as the CPU allows and a seed always flies the same way
    /// however loaded the machine. A ground station outside the process
    /// would see time jump: watch on the real clock.
    #[arg(long)]
    pub virtual_clock: bool,
    /// Policy, belief, plume and config.
    #[command(flatten)]
    pub sim: SimArgs,
    /// The simulated world's true wind, where it blows from, degrees
    /// (default: the config's `survey.wind_from_deg`, 270 with "auto"); the
    /// mock autopilot reports it as its wind estimate.
    #[arg(long, allow_negative_numbers = true)]
    pub world_wind_from_deg: Option<f64>,
    /// Flight log path.
    #[arg(long, default_value = "plumepilot-demo.jsonl")]
    pub log: PathBuf,
    /// Print a JSON summary instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// Send the daemon's telemetry, and relay the vehicle's, to a ground
    /// station here (e.g. udpout:127.0.0.1:14550 for QGroundControl).
    #[arg(long, value_name = "ENDPOINT")]
    pub gcs: Option<String>,
    /// Inject a named fault mid-survey, repeatable: loss20, loss40, acks,
    /// blackout, reboot, takeover, battery, position, sensor, junk, geofence.
    #[arg(long = "fault", value_name = "NAME")]
    pub named_faults: Vec<String>,
    /// Inject a fault into the world, repeatable: T:NAME[=VALUE][/DURATION]
    /// in simulated seconds (see `plumepilot-sitl --help`), e.g. 40:blackout/5.
    #[arg(long = "fault-at", value_name = "T:NAME")]
    pub faults: Vec<String>,
    /// The mock autopilot has been up this many simulated seconds when the
    /// survey starts (its clock ahead of the sensor's, as when the sensor
    /// is switched on once the autopilot is ready).
    #[arg(long, default_value_t = 0.0)]
    pub autopilot_uptime_s: f64,
    /// Logging.
    #[command(flatten)]
    pub logging: LogArgs,
}

/// `plumepilot fly`.
#[derive(Debug, Args)]
pub struct FlyArgs {
    /// The mission's config file ([model], [link], [sensor], [survey], [log]).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Vehicle seconds per wall second: 1 on a real vehicle; the speed factor
    /// of a SITL that runs faster than real time.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Continue the survey of this flight log after a crash or reboot of the
    /// companion: the belief is rebuilt from it and new observations are
    /// appended to it.
    #[arg(long, value_name = "LOG")]
    pub resume: Option<PathBuf>,
    /// Continue the config's flight log (`log.path`) if it holds an
    /// unfinished survey, else start a new one, keeping a finished log
    /// beside it as NAME.UNIXSECONDS.jsonl (the systemd unit's mode).
    #[arg(long = "continue", conflicts_with = "resume")]
    pub continue_log: bool,
    /// Logging.
    #[command(flatten)]
    pub logging: LogArgs,
}

/// `plumepilot replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A flight log written by `fly` or `demo`.
    pub log: PathBuf,
    /// Draw the flown path over the posterior and the entropy per step.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Figures.
#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once at start-up
pub enum PlotCommand {
    /// Fig. 1: mean hits on one half of the plume, one noisy sample on the other.
    Hitmap(HitmapArgs),
    /// Fig. 2: one episode of an `eval --trace` file: path over the final
    /// posterior, and the entropy per step.
    Trace(TraceArgs),
    /// One turbulent (filament) plume: puffs over the grid, and the hits per
    /// interval at one cell beside the mean plume's.
    Filament(FilamentArgs),
}

/// `plumepilot plot filament`.
#[derive(Debug, Args)]
pub struct FilamentArgs {
    /// Output image, .png or .svg.
    #[arg(long, default_value = "filament.png")]
    pub out: PathBuf,
    /// Source flux.
    #[arg(long, default_value_t = 3.0)]
    pub flux: f64,
    /// Source cell "i,j".
    #[arg(long, value_parser = cell_pair, default_value = "2,5")]
    pub source: [usize; 2],
    /// Cell of the time series "i,j".
    #[arg(long, value_parser = cell_pair, default_value = "5,5")]
    pub sensor: [usize; 2],
    /// Sampling intervals in the time series.
    #[arg(long, default_value_t = 100)]
    pub intervals: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Model constants; each flag overrides the config file, which overrides
/// the paper setting.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// TOML config file with a `[model]` table.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Cells per grid side (N).
    #[arg(long)]
    pub grid_size: Option<usize>,
    /// Flux hypotheses, comma separated (e.g. 1,2,3,4,5).
    #[arg(long, value_delimiter = ',')]
    pub fluxes: Option<Vec<f64>>,
    /// Mean wind speed V (non-dimensional, towards +i).
    #[arg(long, visible_alias = "V")]
    pub wind_speed: Option<f64>,
    /// Effective diffusivity D (non-dimensional).
    #[arg(long, visible_alias = "D")]
    pub diffusivity: Option<f64>,
    /// Particle lifetime tau (non-dimensional).
    #[arg(long, visible_alias = "tau")]
    pub lifetime: Option<f64>,
    /// Agent radius r, in cells.
    #[arg(long)]
    pub agent_radius: Option<f64>,
    /// Actions per episode (T).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Start cell "i,j" (default: the centre).
    #[arg(long, value_parser = cell_pair)]
    pub start_cell: Option<[usize; 2]>,
    /// Hit caps: "auto" or one cap per flux, comma separated.
    #[arg(long)]
    pub hit_caps: Option<String>,
    /// Posterior probability the true hypothesis needs for success.
    #[arg(long)]
    pub success_threshold: Option<f64>,
}

impl ModelArgs {
    /// The config file, or the defaults (the paper setting) without one.
    pub fn file(&self) -> Result<FileConfig> {
        Ok(match &self.config {
            Some(path) => FileConfig::load(path)?,
            None => FileConfig::default(),
        })
    }

    /// The config file's model (or the paper setting) with the flags
    /// applied, validated.
    pub fn resolve(&self) -> Result<ModelConfig> {
        self.apply(self.file()?.model)
    }

    /// `m` with the flags applied, validated.
    pub fn apply(&self, mut m: ModelConfig) -> Result<ModelConfig> {
        if let Some(v) = self.grid_size {
            m.grid_size = v;
        }
        if let Some(v) = &self.fluxes {
            m.fluxes = v.clone();
        }
        if let Some(v) = self.wind_speed {
            m.wind_speed = v;
        }
        if let Some(v) = self.diffusivity {
            m.diffusivity = v;
        }
        if let Some(v) = self.lifetime {
            m.lifetime = v;
        }
        if let Some(v) = self.agent_radius {
            m.agent_radius = v;
        }
        if let Some(v) = self.steps {
            m.steps = v;
        }
        if let Some(v) = self.start_cell {
            m.start_cell = Some(v);
        }
        if let Some(v) = &self.hit_caps {
            m.hit_caps = if v == "auto" {
                HitCaps::default()
            } else {
                let caps: Result<Vec<u32>, _> = v.split(',').map(|c| c.trim().parse::<u32>()).collect();
                match caps {
                    Ok(c) => HitCaps::Explicit(c),
                    Err(_) => {
                        bail!("invalid value for `--hit-caps`: {v:?} (\"auto\" or integers like 3,4,6,7,8)")
                    }
                }
            };
        }
        if let Some(v) = self.success_threshold {
            m.success_threshold = v;
        }
        m.validate()?;
        Ok(m)
    }
}

/// `plumepilot plot hitmap`.
#[derive(Debug, Args)]
pub struct HitmapArgs {
    /// Model constants.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Output image, .png or .svg.
    #[arg(long, default_value = "hitmap.png")]
    pub out: PathBuf,
    /// Source cell "i,j" (default: N/5, N/2).
    #[arg(long, value_parser = cell_pair)]
    pub source: Option<[usize; 2]>,
    /// Source flux (default: the largest of the list).
    #[arg(long)]
    pub flux: Option<f64>,
    /// Pixels per cell side.
    #[arg(long, default_value_t = 8)]
    pub upsample: usize,
    /// Seed of the noisy half.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `plumepilot plot trace`.
#[derive(Debug, Args)]
pub struct TraceArgs {
    /// A trace written by `plumepilot eval --trace`.
    #[arg(long)]
    pub trace: PathBuf,
    /// Episode to draw.
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    /// Output image, .png or .svg.
    #[arg(long, default_value = "trace.png")]
    pub out: PathBuf,
}
