//! The arguments of `plumepilot eval`: the run, its true world and the
//! stop rule (shared with `demo` and `flights`).

use super::ModelArgs;
use anyhow::{Result, bail};
use clap::Args;
use plumepilot::HitKernel;
use plumepilot::config::{BeliefConfig, BeliefKind, ModelConfig, Objective, StopOn, StopRule};
use plumepilot::mission::config::FileConfig;
use plumepilot::policy::{PolicyKind, PolicySpec};
use plumepilot::valuenet::{StopNet, ValueNet, is_stop_net};
use std::path::PathBuf;
use std::sync::Arc;

/// `plumepilot eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model constants.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Policy: infotaxis, n-step, space-aware, random, lawnmower, stay, value-net.
    #[arg(long, default_value = "infotaxis")]
    pub policy: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 5000)]
    pub episodes: usize,
    /// Base seed; episode k uses a generator derived from (seed, k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the report as JSON to FILE ("-" for stdout).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write every step of every episode as JSON lines to FILE.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Write value-net samples of every episode into DIR (models/README.md).
    #[arg(long, value_name = "DIR")]
    pub samples: Option<PathBuf>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Lookahead depth of the n-step policy (default 2) and the value-net
    /// policy (default 1, the paper's).
    #[arg(long)]
    pub depth: Option<usize>,
    /// Lookahead branches below this predictive probability are skipped.
    #[arg(long, default_value_t = 1e-9)]
    pub prune_p: f64,
    /// Lane spacing of the lawnmower, in cells.
    #[arg(long, default_value_t = 2)]
    pub lane_spacing: usize,
    /// The ONNX value net of `--policy value-net` (see models/).
    #[arg(long = "model", value_name = "FILE")]
    pub model_file: Option<PathBuf>,
    /// Value net and infotaxis: over this many last actions, maximise the
    /// probability of success instead of the entropy (0 = the paper's
    /// objective throughout).
    #[arg(long, default_value_t = 0)]
    pub success_steps: usize,
    /// Value net: skip the net on each move's least likely outcomes whose
    /// probabilities add up to at most this (0 = evaluate every outcome).
    #[arg(long, default_value_t = 0.0)]
    pub skip_mass: f64,
    /// Value net: value each leaf as the mean over the belief and its
    /// crosswind mirror image (twice the net evaluations).
    #[arg(long)]
    pub mirror: bool,
    /// With sub-cell source positions: plan on cells while the sub-cell
    /// positions hold at least this fraction of their uniform entropy
    /// (`[survey] coarse_plan`; 0 = always, above 1 = never).
    #[arg(long, default_value_t = plumepilot::policy::COARSE_PLAN)]
    pub coarse_plan: f64,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// The belief: paper (the paper's, the default of `eval`) or field
    /// (with the `[belief]` table's settings; see docs/architecture.md).
    #[arg(long, default_value = "paper", value_parser = ["paper", "field"])]
    pub belief: String,
    /// Field belief: what infotaxis minimises, joint (the whole belief's
    /// entropy) or source (the (cell, flux) marginal's); default: the
    /// config's `belief.objective`.
    #[arg(long, value_parser = ["joint", "source", "position"])]
    pub objective: Option<String>,
    /// The true world (default: the config's `[world]`, else the paper's,
    /// the belief's own model).
    #[command(flatten)]
    pub world: WorldArgs,
    /// The stop rule (off by default in `eval`: the paper's protocol).
    #[command(flatten)]
    pub stop: StopArgs,
}

/// The stop rule and the budget (`eval`, `flights`, `demo`); each flag
/// overrides the config's `[survey.stop]`.
#[derive(Debug, Clone, Args)]
pub struct StopArgs {
    /// End each survey when its answer is sure, within the budget (`eval`'s
    /// default is the paper's protocol: `[model] steps`, no stop).
    #[arg(long, conflicts_with = "no_stop")]
    pub stop: bool,
    /// Fly `[model] steps` whatever the evidence says (`demo` and `flights`
    /// stop when sure by default).
    #[arg(long)]
    pub no_stop: bool,
    /// Sure: the answer holds at least this probability ...
    #[arg(long)]
    pub confidence: Option<f64>,
    /// ... for this many consecutive updates.
    #[arg(long)]
    pub hold_steps: Option<usize>,
    /// What must be sure: position (the source within --radius-m of the
    /// estimate), location (the source cell) or source (cell and flux).
    #[arg(long, value_parser = ["position", "location", "source"])]
    pub stop_on: Option<String>,
    /// The position rule's radius, metres (default 5).
    #[arg(long)]
    pub radius_m: Option<f64>,
    /// The budget: at most this many actions.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// The budget in flight: seconds from take-off (0 = none; not in `eval`).
    #[arg(long)]
    pub max_flight_s: Option<f64>,
}

impl StopArgs {
    /// `base` with the flags applied; `enabled` is whether the rule is on
    /// without `--stop` or `--no-stop`. Validated.
    pub fn apply(&self, base: StopRule, enabled: bool) -> Result<StopRule> {
        let mut r = base;
        r.enabled = (enabled || self.stop) && !self.no_stop;
        r.confidence = self.confidence.unwrap_or(r.confidence);
        r.hold_steps = self.hold_steps.unwrap_or(r.hold_steps);
        if let Some(on) = &self.stop_on {
            r.on = StopOn::parse(on).unwrap_or_default();
        }
        r.radius_m = self.radius_m.unwrap_or(r.radius_m);
        r.max_steps = self.max_steps.unwrap_or(r.max_steps);
        r.max_flight_s = self.max_flight_s.unwrap_or(r.max_flight_s);
        r.validate()?;
        Ok(r)
    }
}

/// `eval`'s true world, when it is not the belief's model.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldArgs {
    /// Where the true source sits: centre (of its cell, the paper's) or
    /// continuous (uniform over the grid's area).
    #[arg(long, value_parser = ["centre", "continuous"])]
    pub world_source: Option<String>,
    /// Sensor position error: standard deviation per axis about the cell's
    /// centre, metres.
    #[arg(long)]
    pub world_position_sd_m: Option<f64>,
    /// Cell size, metres (for the position and location errors, and the
    /// field belief's position error); default 10.
    #[arg(long)]
    pub cell_m: Option<f64>,
    /// The world's wind speed V (default: the model's).
    #[arg(long = "world-V")]
    pub world_v: Option<f64>,
    /// The world's diffusivity D (default: the model's).
    #[arg(long = "world-D")]
    pub world_d: Option<f64>,
    /// Probability that a whole interval reads zero (intermittency).
    #[arg(long)]
    pub world_zero_p: Option<f64>,
    /// The true wind's direction off the grid's +i axis, degrees.
    #[arg(long, allow_negative_numbers = true)]
    pub world_wind_offset_deg: Option<f64>,
}

impl WorldArgs {
    /// `base` (the config's `[world]`) with these flags applied, validated.
    pub fn world(&self, base: plumepilot::eval::World) -> Result<plumepilot::eval::World> {
        use plumepilot::eval::SourcePlacement;
        let mut w = base;
        if let Some(s) = &self.world_source {
            w.source = if s == "continuous" { SourcePlacement::Continuous } else { SourcePlacement::Centre };
        }
        w.position_sd_m = self.world_position_sd_m.unwrap_or(w.position_sd_m);
        w.cell_m = self.cell_m.unwrap_or(w.cell_m);
        w.wind_speed = self.world_v.or(w.wind_speed);
        w.diffusivity = self.world_d.or(w.diffusivity);
        w.zero_p = self.world_zero_p.unwrap_or(w.zero_p);
        w.wind_offset_deg = self.world_wind_offset_deg.unwrap_or(w.wind_offset_deg);
        w.validate()?;
        Ok(w)
    }
}

impl EvalArgs {
    /// The policy to build for each episode; a value net is loaded (and
    /// checked against the running configuration) here.
    pub fn policy_spec(
        &self,
        model: &ModelConfig,
        belief: &BeliefConfig,
        kernel: &HitKernel,
    ) -> Result<PolicySpec> {
        let Some(kind) = PolicyKind::parse(&self.policy) else {
            bail!(
                "unknown policy {:?}: use infotaxis, n-step, space-aware, random, lawnmower, stay or value-net",
                self.policy
            );
        };
        let depth = self.depth.unwrap_or(if kind == PolicyKind::ValueNet { 1 } else { 2 });
        if depth == 0 {
            bail!("invalid value for `--depth`: 0 (must be at least 1)");
        }
        if !(self.coarse_plan.is_finite() && self.coarse_plan >= 0.0) {
            bail!("invalid value for `--coarse-plan`: {} (must be finite and >= 0)", self.coarse_plan);
        }
        if !(self.skip_mass.is_finite() && (0.0..=0.5).contains(&self.skip_mass)) {
            bail!("invalid value for `--skip-mass`: {} (must be within 0..=0.5)", self.skip_mass);
        }
        let stop_net = match (kind, &self.model_file) {
            (PolicyKind::ValueNet, Some(path)) if is_stop_net(path) => {
                Some(Arc::new(StopNet::load_for(path, model, belief, kernel)?))
            }
            _ => None,
        };
        let net = match (kind, &self.model_file) {
            _ if stop_net.is_some() => None,
            (PolicyKind::ValueNet, Some(path)) => Some(Arc::new(ValueNet::load_for(path, model, kernel)?)),
            (PolicyKind::ValueNet, None) => bail!("--policy value-net needs --model FILE.onnx"),
            (_, Some(_)) => bail!("--model is only used by --policy value-net"),
            (_, None) => None,
        };
        Ok(PolicySpec {
            kind,
            depth,
            prune_p: self.prune_p,
            lane_spacing: self.lane_spacing,
            net,
            stop_net,
            success_steps: self.success_steps,
            success_threshold: model.success_threshold,
            skip_mass: self.skip_mass,
            mirror: self.mirror,
            objective: belief.objective,
            ..PolicySpec::default()
        }
        .with_coarse(model, belief, kernel, self.coarse_plan)?)
    }

    /// The belief: `--belief` with the file's `[belief]` settings and
    /// `--objective` applied, validated.
    pub fn belief(&self, file: &FileConfig) -> Result<BeliefConfig> {
        let mut b = file.belief.clone();
        b.kind = BeliefKind::parse(&self.belief).unwrap_or(BeliefKind::Paper);
        if let Some(o) = &self.objective {
            b.objective = match o.as_str() {
                "source" => Objective::Source,
                "position" => Objective::Position,
                _ => Objective::Joint,
            };
        }
        b.validate()?;
        Ok(b)
    }
}
