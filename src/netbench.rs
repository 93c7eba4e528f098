//! `plumepilot netbench`: the cost of one value-net decision, on fixed work.
//!
//! The belief is the last check point of the model's metadata (a fixed walk
//! with fixed hits); its successors are every allowed move and hit value.
//! Each measurement is repeated and the median reported; onnxruntime (one
//! thread, `models/plumetrain/ortbench.py`) runs the very same successors.

use crate::cli::NetbenchArgs;
use anyhow::{Context, Result, bail};
use plumepilot::config::ModelConfig;
use plumepilot::grid::{Cell, allowed_moves};
use plumepilot::policy::{DecisionContext, Policy, ValueNetPolicy};
use plumepilot::valuenet::{Batching, Signature, ValueNet};
use plumepilot::{Belief, HitKernel};
use std::sync::Arc;
use std::time::Instant;

fn median_ms(repeats: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut samples = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        f()?;
        samples.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    samples.sort_by(f64::total_cmp);
    Ok(samples[samples.len() / 2])
}

/// Runs the benchmark.
pub fn run(args: &NetbenchArgs) -> Result<()> {
    let cfg = ModelConfig::default();
    let kernel = HitKernel::new(&cfg)?;
    let net = ValueNet::load_for(&args.model, &cfg, &kernel)?;
    let Some(point) = net.meta().check.last().cloned() else {
        bail!("{} has no check points to build the benchmark belief from", args.model.display());
    };
    let mut belief = Belief::uniform(&kernel);
    let mut cell = Cell::new(0, 0);
    for &[i, j, h] in &point.observations {
        cell = Cell::new(i, j);
        belief.update(&kernel, cell, h)?;
    }
    let steps_left = point.steps_left + 1;
    // The successors of one decision, as the depth-1 policy builds them.
    let mut inputs = Vec::new();
    let mut steps = Vec::new();
    let mut ph = vec![0.0; kernel.n_hits()];
    for (_, next) in allowed_moves(cell, cfg.grid_size) {
        belief.predictive(&kernel, next, &mut ph);
        for (h, &p) in ph.iter().enumerate() {
            if p > 1e-9 {
                let (post, _) = belief.updated(&kernel, next, h)?;
                inputs.extend(post.centred_tensor(next).iter().map(|&x| x as f32));
                steps.push((steps_left - 1) as f32);
            }
        }
    }
    let n = steps.len();
    let mut report = serde_json::json!({
        "model": args.model.display().to_string(),
        "arch": net.meta().arch(),
        "successors": n,
        "repeats": args.repeats,
    });
    // The net alone, for each largest plan size.
    let mut by_batch = serde_json::Map::new();
    let signature = Signature::of(&cfg, &kernel);
    let mut best = (f64::INFINITY, Batching::Auto);
    let transforms: Vec<&str> = args.transforms.iter().map(String::as_str).collect();
    report["transforms"] = serde_json::json!(args.transforms);
    let choices = [1usize, 4, 8, 16, 64].map(Batching::PowersOfTwo);
    for batching in choices.into_iter().chain([Batching::Exact(64), Batching::Exact(16)]) {
        let plans = ValueNet::load_with(&args.model, &signature, batching, &transforms)?;
        let mut session = plans.session();
        let mut out = Vec::new();
        let ms = median_ms(args.repeats, || Ok(session.values(&plans, &inputs, &steps, &mut out)?))?;
        if ms < best.0 {
            best = (ms, batching);
        }
        by_batch.insert(batching_name(batching), serde_json::json!(ms));
    }
    report["tract_net_median_ms"] = serde_json::Value::Object(by_batch);
    report["tract_best_batching"] = serde_json::json!(batching_name(best.1));
    report["default_batching"] = serde_json::json!(batching_name(Batching::default_for(net.meta().arch())));
    if args.profile {
        let plans = ValueNet::load_with(&args.model, &signature, best.1, &transforms)?;
        let mut session = plans.session();
        let mut nodes = session.profile(&plans, &inputs, &steps, args.repeats)?;
        for n in &mut nodes {
            n.total_ms /= args.repeats.max(1) as f64;
        }
        report["profile_ms_per_decision"] = serde_json::to_value(&nodes)?;
        if !args.json {
            println!("  per node, ms per batch of {n} successors ({}):", batching_name(best.1));
            for n in &nodes {
                println!("    batch {:>3}  {:>8.4}  {:<28} {}", n.batch, n.total_ms, n.op, n.node);
            }
        }
    }
    // A whole decision (successors, entropies, net, argmin) with the default plans.
    let net = Arc::new(net);
    let ctx = DecisionContext::new(&kernel, &belief, cell, steps_left);
    let time = |mut policy: ValueNetPolicy, repeats: usize| -> Result<(f64, usize)> {
        let ms = median_ms(repeats, || {
            policy.decide(&ctx)?;
            Ok(())
        })?;
        Ok((ms, policy.evaluated()))
    };
    let plain = || ValueNetPolicy::new(net.clone(), 1, 1e-9);
    let (decision, _) = time(plain(), args.repeats)?;
    report["tract_decision_median_ms"] = serde_json::json!(decision);
    let (decision_skip, skip_evaluated) = time(plain().with_skip_mass(args.skip_mass), args.repeats)?;
    report["skip_mass"] = serde_json::json!(args.skip_mass);
    report["tract_decision_skip_median_ms"] = serde_json::json!(decision_skip);
    report["skip_evaluated"] = serde_json::json!(skip_evaluated);
    let (decision_mirror, _) = time(plain().with_mirror(true), args.repeats)?;
    report["tract_decision_mirror_median_ms"] = serde_json::json!(decision_mirror);
    let (decision_mirror_skip, _) =
        time(plain().with_mirror(true).with_skip_mass(args.skip_mass), args.repeats)?;
    report["tract_decision_mirror_skip_median_ms"] = serde_json::json!(decision_mirror_skip);
    let (decision2, _) = time(ValueNetPolicy::new(net.clone(), 2, 1e-9), (args.repeats / 10).max(5))?;
    report["tract_depth2_decision_median_ms"] = serde_json::json!(decision2);
    if let Some(python) = &args.onnxruntime {
        let dir = tempfile_dir()?;
        let xs = ndarray::Array4::from_shape_vec(
            (n, kernel.n_flux(), 2 * cfg.grid_size - 1, 2 * cfg.grid_size - 1),
            inputs,
        )?;
        let ts = ndarray::Array1::from_vec(steps);
        ndarray_npy::write_npy(dir.join("x.npy"), &xs)?;
        ndarray_npy::write_npy(dir.join("t.npy"), &ts)?;
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/plumetrain/ortbench.py");
        let out = std::process::Command::new(python)
            .arg(&script)
            .arg(&args.model)
            .arg(dir.join("x.npy"))
            .arg(dir.join("t.npy"))
            .arg(args.repeats.to_string())
            .output()
            .with_context(|| format!("cannot run {}", python.display()))?;
        if !out.status.success() {
            bail!("onnxruntime benchmark failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        let ort: serde_json::Value =
            serde_json::from_slice(&out.stdout).context("onnxruntime benchmark output")?;
        let ort_ms = ort["one_batch_median_ms"]
            .as_f64()
            .unwrap_or(f64::NAN)
            .min(ort["batch_1_median_ms"].as_f64().unwrap_or(f64::NAN));
        report["tract_over_onnxruntime"] = serde_json::json!(best.0 / ort_ms);
        report["onnxruntime"] = ort;
        let _ = std::fs::remove_dir_all(&dir);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} ({}), {n} successors, medians of {} runs, one thread:",
            args.model.display(),
            report["arch"],
            args.repeats
        );
        println!("  tract, net only, by batch plans (ms): {}", report["tract_net_median_ms"]);
        println!(
            "  best: {}; default for this architecture: {}",
            report["tract_best_batching"], report["default_batching"]
        );
        println!("  tract, one whole decision, depth 1: {decision:.3} ms; depth 2: {decision2:.2} ms");
        println!(
            "  tract, depth 1, skip mass {}: {decision_skip:.3} ms ({} of {n} successors evaluated)",
            args.skip_mass, skip_evaluated
        );
        println!(
            "  tract, depth 1, mirror images too: {decision_mirror:.3} ms; with skip mass {}: {decision_mirror_skip:.3} ms",
            args.skip_mass
        );
        if let Some(r) = report.get("tract_over_onnxruntime") {
            println!("  onnxruntime (ms): {}", report["onnxruntime"]);
            println!("  tract (best plan) / onnxruntime (best) = {:.2}", r.as_f64().unwrap_or(f64::NAN));
        }
    }
    Ok(())
}

fn batching_name(b: Batching) -> String {
    match b {
        Batching::PowersOfTwo(max) => format!("max_batch_{max}"),
        Batching::Exact(max) => format!("exact_up_to_{max}"),
        Batching::Auto => "auto".into(),
    }
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("plumepilot-netbench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
