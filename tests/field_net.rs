//! A value net for the field belief, end to end on a tiny grid: the
//! trainer's kernel of the one-atmosphere field belief, a few training
//! iterations in a world of every atmosphere and sub-cell source position, training samples from `eval --samples` in a world that is not
//! the model, and the net retargeted to the belief with the atmosphere as
//! nuisance hypotheses, which loads under tract, reproduces its check
//! values and flies `eval`.
//!
//! Needs `PLUMEPILOT_PYTHON` (set by tests/run-all.sh); skipped with a
//! message without it, except in CI, where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{run, train_python};
use plumepilot::config::{BeliefConfig, ModelConfig};
use plumepilot::valuenet::ValueNet;
use plumepilot::{Belief, Cell, HitKernel};
use std::path::Path;
use std::process::Command;

const TINY: [&str; 6] = ["--grid-size", "5", "--steps", "4", "--fluxes", "1,3"];

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plumepilot"))
}

#[test]
fn the_trainer_takes_one_atmosphere_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = bin().args(["kernel", "--belief", "field", "--out"]).arg(dir.path()).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("belief.wind_factors = [1.0]") && err.contains("240 atmospheres"), "{err}");
}

#[test]
fn a_field_net_is_trained_sampled_retargeted_and_flown() {
    let Some(python) = train_python() else { return };
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one-atmosphere.toml");
    std::fs::write(&one, "[belief]\nwind_factors = [1.0]\nzero_p = [0.0]\nsource_hypotheses = 1\n").unwrap();
    let kernel_dir = dir.path().join("kernel");
    run(bin()
        .args(["kernel", "--belief", "field", "--config"])
        .arg(&one)
        .args(TINY)
        .arg("--out")
        .arg(&kernel_dir));
    // The rollouts' world: every atmosphere of the default field belief
    // with 2 x 2 sub-cell source positions (60 laws).
    let world_dir = dir.path().join("world");
    std::fs::write(dir.path().join("sub2.toml"), "[belief]\nsource_hypotheses = 2\n").unwrap();
    run(bin()
        .args(["kernel", "--belief", "field", "--world", "--config"])
        .arg(dir.path().join("sub2.toml"))
        .args(TINY)
        .arg("--out")
        .arg(&world_dir));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(world_dir.join("world.json")).unwrap()).unwrap();
    assert_eq!(doc["atmospheres"].as_array().unwrap().len(), 60);
    let world: ndarray::ArrayD<f64> = ndarray_npy::read_npy(world_dir.join("world.npy")).unwrap();
    assert_eq!(world.shape(), &[doc["n_hits"].as_u64().unwrap() as usize, 60, 2, 9, 9]);
    let trained = dir.path().join("one.onnx");
    let train = |world: &Path, run_dir: &str| {
        Command::new(&python)
            .current_dir(&models)
            .args(["-m", "plumetrain", "train", "--no-progress", "--kernel"])
            .arg(&kernel_dir)
            .arg("--run")
            .arg(dir.path().join(run_dir))
            .args(["--width", "8", "--iterations", "3", "--episodes-per-iteration", "8", "--memory", "400"])
            .args(["--batch", "32", "--grad-steps", "2", "--eval-every", "3", "--eval-episodes", "20"])
            .args(["--entropy-input", "false", "--terminal-success", "5", "--world-kernel"])
            .arg(world)
            .arg("--export")
            .arg(&trained)
            .output()
            .unwrap()
    };
    let out = train(&world_dir, "run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A world for another grid is refused by name.
    let paper_world = dir.path().join("paper-world");
    run(bin().args(["kernel", "--belief", "field", "--world", "--out"]).arg(&paper_world));
    let out = train(&paper_world, "run-wrong");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("a world for another configuration (grid_size"), "{err}");

    // Samples in a world that is not the model, with the default field belief.
    let samples = dir.path().join("samples");
    let world = ["--belief", "field", "--world-source", "continuous", "--world-position-sd-m", "0.5"];
    let text = run(bin()
        .args(["eval", "-q", "--episodes", "30", "--seed", "4"])
        .args(TINY)
        .args(world)
        .arg("--samples")
        .arg(&samples));
    assert!(text.contains("wrote 90 samples"), "{text}");
    let steps: ndarray::Array1<f32> = ndarray_npy::read_npy(samples.join("steps_left.npy")).unwrap();
    assert_eq!(steps.len(), 90);
    assert!(steps.iter().all(|&t| (1.0..=3.0).contains(&t)));
    let marginal: ndarray::Array4<f32> = ndarray_npy::read_npy(samples.join("marginal.npy")).unwrap();
    assert_eq!(marginal.shape(), &[90, 2, 5, 5]);

    // The running belief: the default field belief on the tiny grid.
    let cfg = ModelConfig { grid_size: 5, steps: 4, fluxes: vec![1.0, 3.0], ..ModelConfig::default() };
    let kernel = HitKernel::for_belief(&cfg, &BeliefConfig::default(), 10.0).unwrap();
    let err = ValueNet::load_for(&trained, &cfg, &kernel).unwrap_err().to_string();
    assert!(err.contains("kernel_sha256"), "{err}");

    let retargeted = dir.path().join("retargeted.onnx");
    run(Command::new(&python)
        .current_dir(&models)
        .args(["-m", "plumetrain", "retarget"])
        .arg(&trained)
        .arg("--samples")
        .arg(&samples)
        .arg("--out")
        .arg(&retargeted));
    let net = ValueNet::load_for(&retargeted, &cfg, &kernel).unwrap_or_else(|e| panic!("{e}"));
    assert!(net.self_check(&kernel).unwrap() < 1e-4);
    let mut belief = Belief::uniform(&kernel);
    belief.update(&kernel, Cell::new(2, 2), 1).unwrap();
    let x: Vec<f32> = belief.centred_tensor(Cell::new(2, 2)).iter().map(|&p| p as f32).collect();
    let mut v = Vec::new();
    net.values(&x, &[2.0], &mut v).unwrap();
    assert!(v[0].is_finite());
    // The same weights: the trained net under its own (one-atmosphere)
    // belief gives the same value on the same input.
    let one_belief = BeliefConfig {
        wind_factors: vec![1.0],
        zero_p: vec![0.0],
        source_hypotheses: 1,
        ..BeliefConfig::default()
    };
    let one_kernel = HitKernel::for_belief(&cfg, &one_belief, 10.0).unwrap();
    let original = ValueNet::load_for(&trained, &cfg, &one_kernel).unwrap();
    let mut w = Vec::new();
    original.values(&x, &[2.0], &mut w).unwrap();
    assert!((v[0] - w[0]).abs() <= 1e-5 * v[0].abs().max(1.0), "{v:?} != {w:?}");
    let text = run(bin()
        .args(["eval", "-q", "--episodes", "6", "--policy", "value-net", "--model"])
        .arg(&retargeted)
        .args(TINY)
        .args(world));
    assert!(text.contains("episodes 6"), "{text}");
    let meta = net.meta();
    assert_eq!(meta.objective.terminal_success_nats, 5.0);
    assert!(meta.training["retargeted"]["trained_for"]["kernel_sha256"].is_string());
}

#[test]
fn a_paper_net_is_not_retargeted() {
    let Some(python) = train_python() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let samples = dir.path().join("samples");
    run(bin().args(["eval", "-q", "--episodes", "2", "--belief", "field", "--samples"]).arg(&samples));
    let out = Command::new(&python)
        .current_dir(root.join("models"))
        .args(["-m", "plumetrain", "retarget", "fc-success.onnx", "--samples"])
        .arg(&samples)
        .arg("--out")
        .arg(dir.path().join("x.onnx"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("belief: model paper, samples field"), "{err}");
}
