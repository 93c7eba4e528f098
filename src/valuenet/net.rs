//! A trained value net loaded with tract-onnx: metadata, configuration
//! check, self-check against the trainer's values. How its batches run is
//! in [`super::plans`].

use super::plans::{Batching, Plans, Session};
use super::signature::Signature;
use crate::belief::Belief;
use crate::config::ModelConfig;
use crate::model::HitKernel;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

/// The ONNX metadata key the trainer writes (`metadata_props`).
pub const META_KEY: &str = "plumepilot";
/// The metadata format this build reads.
pub const META_FORMAT: u32 = 1;
/// The metadata a trained model carries.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelMeta {
    /// Metadata format version.
    pub format: u32,
    /// The configuration it was trained for.
    pub signature: Signature,
    /// Architecture description (`arch`: `fc` or `cnn`, sizes, parameters).
    pub architecture: serde_json::Value,
    /// How it was trained (command, iterations, wall time, seed).
    #[serde(default)]
    pub training: serde_json::Value,
    /// Evaluation results recorded at export.
    #[serde(default)]
    pub results: serde_json::Value,
    /// Values the trainer computed, for [`ValueNet::self_check`].
    #[serde(default)]
    pub check: Vec<CheckPoint>,
    /// What the value counts (absent in models of the paper's objective).
    #[serde(default)]
    pub objective: Objective,
}

/// The cost the net's value estimates: the posterior entropies of the
/// remaining steps, plus, beyond the paper, a cost at the horizon for
/// ending without meeting the success criterion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Objective {
    /// The horizon's value is this times `1 - E[success | belief]`, nats
    /// (0: the paper's pure cumulative entropy).
    #[serde(default)]
    pub terminal_success_nats: f64,
    /// The success criterion's threshold on the largest posterior probability.
    #[serde(default = "default_threshold")]
    pub success_threshold: f64,
}

fn default_threshold() -> f64 {
    0.5
}

impl Default for Objective {
    fn default() -> Self {
        Objective { terminal_success_nats: 0.0, success_threshold: default_threshold() }
    }
}

impl Objective {
    /// The horizon's value of `belief` under this objective, nats.
    pub fn terminal_value(&self, belief: &Belief) -> f64 {
        if self.terminal_success_nats <= 0.0 {
            return 0.0;
        }
        self.terminal_success_nats * (1.0 - belief.expected_success(self.success_threshold))
    }
}

/// One value the trainer computed on a belief anyone can rebuild.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckPoint {
    /// `[i, j, hits]` observations from the uniform prior.
    pub observations: Vec<[usize; 3]>,
    /// Actions left after the last observation.
    pub steps_left: usize,
    /// The trainer's value, nats.
    pub value: f64,
}

/// Largest relative disagreement with the trainer's check values that
/// [`ValueNet::load_for`] accepts.
pub const CHECK_TOLERANCE: f64 = 1e-3;

impl ModelMeta {
    /// `fc`, `cnn` or `?`.
    pub fn arch(&self) -> &str {
        self.architecture.get("arch").and_then(|a| a.as_str()).unwrap_or("?")
    }
}

/// A value net cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ValueNetError {
    /// The file is not a readable ONNX model.
    #[error("cannot load value net {path}: {message}")]
    Load {
        /// The model file.
        path: PathBuf,
        /// What tract said.
        message: String,
    },
    /// No `plumepilot` metadata, or metadata this build cannot read.
    #[error("value net {path}: {message}")]
    Metadata {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Trained for another configuration.
    #[error("value net {path} was trained for another configuration: {}", differences.join("; "))]
    Mismatch {
        /// The model file.
        path: PathBuf,
        /// Every field that differs.
        differences: Vec<String>,
    },
    /// An input of the wrong shape.
    #[error("value net {path}: input `{input}` has shape {found}, this configuration needs {expected}")]
    Shape {
        /// The model file.
        path: PathBuf,
        /// Input name.
        input: String,
        /// Shape in the file.
        found: String,
        /// Shape needed.
        expected: String,
    },
    /// Inference failed.
    #[error("value net inference failed: {0}")]
    Run(String),
}

/// A loaded value net: `v(centred belief, steps left) -> nats`.
pub struct ValueNet {
    meta: ModelMeta,
    path: PathBuf,
    plans: Plans,
}

impl std::fmt::Debug for ValueNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ValueNet").field("path", &self.path).field("arch", &self.meta.arch()).finish()
    }
}

impl ValueNet {
    /// Loads `path` for the running configuration `running`; refuses a
    /// model trained for another configuration or with other input shapes.
    /// Its batches run as `batching` says, through plans to which tract's
    /// named model `transforms` (for example `conv_nhwc`) are applied
    /// before they are optimised.
    pub fn load_with(
        path: &Path,
        running: &Signature,
        batching: Batching,
        transforms: &[&str],
    ) -> Result<Self, ValueNetError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ValueNetError::Load { path: path.into(), message: e.to_string() })?;
        Self::from_bytes_with(&bytes, path, running, batching, transforms)
    }

    /// An ONNX file's bytes (`name` for errors) for the running
    /// configuration, with the default batch plans; as [`Self::load_with`].
    pub fn from_bytes(bytes: &[u8], name: &str, running: &Signature) -> Result<Self, ValueNetError> {
        Self::from_bytes_with(bytes, Path::new(name), running, Batching::Auto, &[])
    }

    /// Checks an ONNX file's bytes as far as the net would be built: it
    /// decodes, its metadata is plumetrain's and fits `running`, its inputs
    /// have the expected names and shapes.
    pub fn check_bytes(bytes: &[u8], name: &str, running: &Signature) -> Result<(), ValueNetError> {
        checked_proto(bytes, Path::new(name), running).map(|_| ())
    }

    fn from_bytes_with(
        bytes: &[u8],
        path: &Path,
        running: &Signature,
        batching: Batching,
        transforms: &[&str],
    ) -> Result<Self, ValueNetError> {
        let load_err = |m: String| ValueNetError::Load { path: path.into(), message: m };
        let (proto, meta) = checked_proto(bytes, path, running)?;
        let n_flux = running.fluxes.len();
        let side = 2 * running.grid_size - 1;
        // tract's analysis of a graph it was never meant to see: a panic in
        // there refuses the file, it does not bring the daemon down.
        let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let model = tract_onnx::onnx().model_for_proto_model(&proto).map_err(|e| e.to_string())?;
            Plans::new(model, meta.arch(), n_flux, side, batching, transforms).map_err(|e| e.to_string())
        }));
        let plans = match built {
            Ok(r) => r.map_err(load_err)?,
            Err(_) => return Err(load_err("tract failed on this graph (a panic, caught)".into())),
        };
        Ok(ValueNet { meta, path: path.into(), plans })
    }

    /// Loads `path` for a running configuration and its kernel, with the
    /// default batch plans ([`Batching::default_for`] its architecture), and refuses it unless it
    /// reproduces the trainer's check values ([`Self::self_check`]).
    pub fn load_for(path: &Path, cfg: &ModelConfig, kernel: &HitKernel) -> Result<Self, ValueNetError> {
        let net = Self::load_with(path, &Signature::of(cfg, kernel), Batching::Auto, &[])?;
        let err = net.self_check(kernel)?;
        if err > CHECK_TOLERANCE {
            return Err(ValueNetError::Metadata {
                path: path.into(),
                message: format!(
                    "tract's values differ from the trainer's by {err:.2e} (relative), more than {CHECK_TOLERANCE:e}"
                ),
            });
        }
        Ok(net)
    }

    /// Replays the metadata's check points and returns the largest relative
    /// difference between this runtime's values and the trainer's (0 when
    /// the file has none).
    pub fn self_check(&self, kernel: &HitKernel) -> Result<f64, ValueNetError> {
        let mut worst = 0.0f64;
        let mut out = Vec::new();
        for c in &self.meta.check {
            let (belief, cell) = Belief::replayed(kernel, &c.observations)
                .map_err(|e| ValueNetError::Run(format!("check point: {e}")))?;
            let x: Vec<f32> = belief.centred_tensor(cell).iter().map(|&p| p as f32).collect();
            self.values(&x, &[c.steps_left as f32], &mut out)?;
            let got = f64::from(out[0]);
            worst = worst.max((got - c.value.max(0.0)).abs() / c.value.abs().max(1.0));
        }
        Ok(worst)
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Floats per input belief (`Nflux * (2N-1)^2`).
    pub fn input_len(&self) -> usize {
        self.plans.input_len()
    }

    pub(super) fn plans(&self) -> &Plans {
        &self.plans
    }

    /// Values (nats) of `steps.len()` centred beliefs laid end to end in
    /// `beliefs`, with `steps[k]` actions left after belief `k` (a one-off
    /// [`Session`]; a policy keeps its own).
    pub fn values(&self, beliefs: &[f32], steps: &[f32], out: &mut Vec<f32>) -> Result<(), ValueNetError> {
        self.session().values(self, beliefs, steps, out)
    }

    /// Run states for this net's plans, spawned as they are first used and
    /// reused across calls (a policy keeps one per thread).
    pub fn session(&self) -> Session {
        Session::new(&self.plans)
    }
}

/// Decodes an ONNX file's bytes and checks its metadata and inputs against
/// the running configuration, before anything is built from it.
fn checked_proto(
    bytes: &[u8],
    path: &Path,
    running: &Signature,
) -> Result<(tract_onnx::pb::ModelProto, ModelMeta), ValueNetError> {
    let load_err =
        |e: &dyn std::fmt::Display| ValueNetError::Load { path: path.into(), message: e.to_string() };
    let meta_err = |m: String| ValueNetError::Metadata { path: path.into(), message: m };
    let onnx = tract_onnx::onnx();
    let proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(|e| load_err(&e))?;
    let meta: ModelMeta = meta_of(path, &proto)?;
    if meta.format != META_FORMAT {
        return Err(meta_err(format!("metadata format {}, this build reads {META_FORMAT}", meta.format)));
    }
    let obj = meta.objective;
    let valid = obj.terminal_success_nats.is_finite()
        && obj.terminal_success_nats >= 0.0
        && obj.success_threshold > 0.0
        && obj.success_threshold <= 1.0;
    if !valid {
        return Err(meta_err(format!(
            "objective terminal_success_nats {} / success_threshold {} out of range",
            obj.terminal_success_nats, obj.success_threshold
        )));
    }
    let differences = meta.signature.differences(running);
    if !differences.is_empty() {
        return Err(ValueNetError::Mismatch { path: path.into(), differences });
    }
    let n_flux = running.fluxes.len();
    let side = 2 * running.grid_size - 1;
    let graph = proto.graph.as_ref().ok_or_else(|| meta_err("no graph".into()))?;
    let expected = [vec![None, Some(n_flux), Some(side), Some(side)], vec![None, Some(1)]];
    let names = ["belief", "steps_left"];
    if graph.input.len() != 2 {
        return Err(meta_err(format!("{} inputs, expected 2 (belief, steps_left)", graph.input.len())));
    }
    for (k, input) in graph.input.iter().enumerate() {
        let found = input_dims(input);
        let ok = input.name == names[k]
            && found.len() == expected[k].len()
            && found.iter().zip(&expected[k]).all(|(f, e)| e.is_none() || f == e);
        if !ok {
            let show = |d: &[Option<usize>]| {
                let parts: Vec<String> =
                    d.iter().map(|x| x.map_or("batch".to_string(), |v| v.to_string())).collect();
                format!("[{}]", parts.join(", "))
            };
            return Err(ValueNetError::Shape {
                path: path.into(),
                input: input.name.clone(),
                found: show(&found),
                expected: format!("{} named `{}`", show(&expected[k]), names[k]),
            });
        }
    }
    Ok((proto, meta))
}

/// The metadata of the model at `path`, without building the net (for
/// example to pick the belief it was trained for before loading it).
pub fn read_meta(path: &Path) -> Result<ModelMeta, ValueNetError> {
    let proto = tract_onnx::onnx()
        .proto_model_for_path(path)
        .map_err(|e| ValueNetError::Load { path: path.into(), message: e.to_string() })?;
    meta_of(path, &proto)
}

/// The `plumepilot` metadata of an ONNX model, read as `T` (a paper net's
/// [`ModelMeta`] or a stop-rule net's).
pub(super) fn meta_of<T: serde::de::DeserializeOwned>(
    path: &Path,
    proto: &tract_onnx::pb::ModelProto,
) -> Result<T, ValueNetError> {
    let meta_err = |m: String| ValueNetError::Metadata { path: path.into(), message: m };
    let raw = proto
        .metadata_props
        .iter()
        .find(|p| p.key == META_KEY)
        .ok_or_else(|| meta_err(format!("no `{META_KEY}` metadata (not exported by plumetrain?)")))?;
    serde_json::from_str(&raw.value).map_err(|e| meta_err(format!("unreadable metadata: {e}")))
}

/// The dimensions of an ONNX graph input; `None` for a symbolic one.
pub(super) fn input_dims(input: &tract_onnx::pb::ValueInfoProto) -> Vec<Option<usize>> {
    use tract_onnx::pb::{tensor_shape_proto::dimension::Value, type_proto::Value as Ty};
    let Some(Ty::TensorType(tt)) = input.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
        return Vec::new();
    };
    let Some(shape) = tt.shape.as_ref() else { return Vec::new() };
    shape
        .dim
        .iter()
        .map(|d| match d.value {
            Some(Value::DimValue(v)) if v > 0 => Some(v as usize),
            _ => None,
        })
        .collect()
}
