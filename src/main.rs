//! The `plumepilot` command line: a thin layer over the library.

mod cli;
mod commands;
mod netbench;

use anyhow::{Context, Result};
use clap::Parser;
use cli::{Cli, Command, EvalArgs, KernelArgs, PlotCommand};
use indicatif::{ProgressBar, ProgressStyle};
use plumepilot::eval::{EvalReport, evaluate_under};
use plumepilot::plot::{HitmapSpec, hitmap, trace_plot};
use plumepilot::trace::{Trace, write_trace};
use plumepilot::{Cell, HitKernel};
use std::io::{BufReader, BufWriter, IsTerminal, Write};

fn main() -> Result<()> {
    let cli = Cli::parse();
    match &cli.command {
        Command::Demo(a) => return commands::demo(a),
        Command::Flights(a) => {
            commands::init_logging_at(&a.logging, "warn");
            return commands::flights(a);
        }
        Command::Fly(a) => {
            commands::init_logging(&a.logging);
            return commands::fly(a);
        }
        _ => {}
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Demo(_) | Command::Fly(_) | Command::Flights(_) => Ok(()),
        Command::Replay(a) => commands::replay(&a),
        Command::Eval(args) => run_eval(&args),
        Command::Kernel(args) => write_kernel(&args),
        Command::Netbench(args) => netbench::run(&args),
        Command::Plot(PlotCommand::Hitmap(args)) => {
            let model = args.model.resolve()?;
            let flux_index = match args.flux {
                Some(phi) => model
                    .fluxes
                    .iter()
                    .position(|&f| (f - phi).abs() < 1e-12)
                    .with_context(|| format!("--flux {phi} is not in the flux list {:?}", model.fluxes))?,
                None => model.fluxes.len() - 1,
            };
            let source = match args.source {
                Some(s) => Cell::new(s[0], s[1]),
                None => Cell::new(model.grid_size / 5, model.grid_size / 2),
            };
            let spec = HitmapSpec { model, source, flux_index, upsample: args.upsample, seed: args.seed };
            hitmap(&spec, &args.out)?;
            println!("wrote {}", args.out.display());
            Ok(())
        }
        Command::Plot(PlotCommand::Filament(args)) => {
            let spec = plumepilot::plot::FilamentSpec {
                grid_size: 11,
                source: Cell::new(args.source[0], args.source[1]),
                sensor: Cell::new(args.sensor[0], args.sensor[1]),
                plume: plumepilot_sitl::plume::PlumeConfig { flux: args.flux, ..Default::default() },
                intervals: args.intervals,
                seed: args.seed,
            };
            plumepilot::plot::filament_plot(&spec, &args.out)?;
            println!("wrote {}", args.out.display());
            Ok(())
        }
        Command::Plot(PlotCommand::Trace(args)) => {
            let file = std::fs::File::open(&args.trace)
                .with_context(|| format!("cannot open trace {}", args.trace.display()))?;
            let trace = Trace::read(BufReader::new(file))
                .with_context(|| format!("cannot read trace {}", args.trace.display()))?;
            trace_plot(&trace, args.episode, &args.out)?;
            println!("wrote {}", args.out.display());
            Ok(())
        }
    }
}

fn run_eval(args: &EvalArgs) -> Result<()> {
    let file = args.model.file()?;
    let model = args.model.apply(file.model.clone())?;
    let world = args.world.world(file.world)?;
    if world.plume == plumepilot::eval::PlumeModel::Filament {
        anyhow::bail!(
            "invalid value for `world.plume`: \"filament\" (eval's episodes draw from Eq. 1; fly the filament plume with `plumepilot flights --plume filament`)"
        );
    }
    let belief = args.belief(&file)?;
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("cannot set the thread count")?;
    }
    let kernel = HitKernel::for_belief(&model, &belief, world.cell_m)?;
    let spec = args.policy_spec(&model, &belief, &kernel)?;
    let bar = if std::io::stdout().is_terminal() && !args.quiet {
        let bar = ProgressBar::new(args.episodes as u64);
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {per_sec}  eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let tick = || bar.inc(1);
    let traced = args.trace.is_some() || args.samples.is_some();
    let stop = args.stop.apply(file.survey.stop, false)?;
    let (report, results) =
        evaluate_under(&world, &stop, &kernel, &model, &spec, args.episodes, args.seed, traced, &tick)?;
    bar.finish_and_clear();
    match &args.samples {
        Some(dir) if stop.enabled => {
            let budget = stop.budget_steps(model.steps);
            write_stop_samples(dir, &kernel, &model, &belief, budget, &report, &results)?;
        }
        Some(dir) => write_samples(dir, &kernel, &model, &report, &results)?,
        None => {}
    }
    if let Some(path) = &args.trace {
        let file =
            std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut out = BufWriter::new(file);
        write_trace(
            &mut out,
            &model,
            &report.policy,
            args.seed,
            Some((belief.clone(), world.cell_m)),
            &results,
        )?;
    }
    emit(&report_text(&report))?;
    if let Some(path) = &args.json {
        let mut text = serde_json::to_string_pretty(&report)?;
        text.push('\n');
        if path.as_os_str() == "-" {
            emit(&text)?;
        } else {
            std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(())
}

/// `eval --samples DIR`: the episodes' value-net training samples.
fn write_samples(
    dir: &std::path::Path,
    kernel: &HitKernel,
    model: &plumepilot::ModelConfig,
    report: &EvalReport,
    results: &[plumepilot::eval::EpisodeResult],
) -> Result<()> {
    use plumepilot::eval::samples;
    let samples = samples::collect(kernel, model.steps, results)?;
    let [si, sj] = model.start();
    let walks = samples::check_walks(model.grid_size, Cell::new(si, sj), model.steps);
    let check = samples::check_inputs(kernel, &walks)?;
    let meta = serde_json::json!({
        "signature": plumepilot::valuenet::Signature::of(model, kernel),
        "policy": report.policy,
        "world": report.world,
        "world_label": report.world_label,
        "episodes": report.episodes,
        "seed": report.seed,
        "success": report.success,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    samples::write(dir, &samples, &check, &walks, meta)?;
    eprintln!("wrote {} samples to {}", samples.steps_left.len(), dir.display());
    Ok(())
}

/// `eval --stop --samples DIR`: the episodes' samples for a stop-rule net
/// (the default objective and scales, `models/README.md`).
#[allow(clippy::too_many_arguments)]
fn write_stop_samples(
    dir: &std::path::Path,
    kernel: &HitKernel,
    model: &plumepilot::ModelConfig,
    belief: &plumepilot::config::BeliefConfig,
    budget: usize,
    report: &EvalReport,
    results: &[plumepilot::eval::EpisodeResult],
) -> Result<()> {
    use plumepilot::eval::stop_samples;
    let obj = plumepilot::valuenet::StopObjective::default();
    let samples = stop_samples::collect(kernel, budget, &obj, results)?;
    let [si, sj] = model.start();
    let check = stop_samples::check(kernel, Cell::new(si, sj), budget, &obj)?;
    let meta = serde_json::json!({
        "signature": plumepilot::valuenet::Signature::of(model, kernel),
        "belief": belief,
        "stop_objective": obj,
        "budget": budget,
        "policy": report.policy,
        "world": report.world,
        "world_label": report.world_label,
        "episodes": report.episodes,
        "seed": report.seed,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    stop_samples::write(dir, &samples, &check, meta)?;
    eprintln!("wrote {} samples to {}", samples.steps_left.len(), dir.display());
    Ok(())
}

/// `plumepilot kernel`: the kernel as `.npy` and the signature as JSON.
fn write_kernel(args: &KernelArgs) -> Result<()> {
    let file = args.model.file()?;
    let model = args.model.apply(file.model.clone())?;
    let mut belief = file.belief.clone();
    belief.kind = plumepilot::config::BeliefKind::parse(&args.belief).unwrap_or_default();
    belief.validate()?;
    let kernel = HitKernel::for_belief(&model, &belief, file.world.cell_m)?;
    if args.world {
        return write_world(&args.out, &model, &kernel);
    }
    if kernel.n_planes() != kernel.n_flux() {
        anyhow::bail!(
            "the trainer takes one atmosphere: set belief.wind_factors = [1.0], belief.zero_p = [0.0] and belief.source_hypotheses = 1 ({} atmospheres)",
            kernel.atmospheres().len()
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let npy = args.out.join("kernel.npy");
    ndarray_npy::write_npy(&npy, &plumepilot::valuenet::kernel_array(&kernel))
        .with_context(|| format!("cannot write {}", npy.display()))?;
    let doc = serde_json::json!({
        "signature": plumepilot::valuenet::Signature::of(&model, &kernel),
        "model": model,
        "start_cell": model.start(),
        "n_hits": kernel.n_hits(),
        "kernel_layout": "[h][flux][di + N-1][dj + N-1], di = i_agent - i_source, dj = j_agent - j_source",
        "plumepilot_version": env!("CARGO_PKG_VERSION"),
    });
    let json = args.out.join("signature.json");
    std::fs::write(&json, format!("{}\n", serde_json::to_string_pretty(&doc)?))
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("wrote {} and {}", npy.display(), json.display());
    Ok(())
}

/// `plumepilot kernel --world`: every atmosphere's law and the atmospheres.
fn write_world(out: &std::path::Path, model: &plumepilot::ModelConfig, kernel: &HitKernel) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let npy = out.join("world.npy");
    ndarray_npy::write_npy(&npy, &plumepilot::valuenet::world_array(kernel))
        .with_context(|| format!("cannot write {}", npy.display()))?;
    let doc = serde_json::json!({
        "signature": plumepilot::valuenet::Signature::of(model, kernel),
        "atmospheres": kernel.atmospheres(),
        "n_hits": kernel.n_hits(),
        "world_layout": "[h][atmosphere][flux][di + N-1][dj + N-1], di = i_agent - i_source, dj = j_agent - j_source",
    });
    let json = out.join("world.json");
    std::fs::write(&json, format!("{}\n", serde_json::to_string_pretty(&doc)?))
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("wrote {} and {}", npy.display(), json.display());
    Ok(())
}

/// Writes to stdout; a closed pipe (`| head`) ends quietly.
fn emit(text: &str) -> Result<()> {
    match std::io::stdout().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

fn report_text(r: &EvalReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "policy {}  episodes {}  seed {}  ({:.2} s, {:.0} episodes/s, {} threads)",
        r.policy, r.episodes, r.seed, r.wall_s, r.episodes_per_s, r.threads
    );
    let _ = writeln!(s, "world {}  belief {}", r.world_label, r.belief);
    if r.atmospheres.len() > 1 {
        // Summed over sub-cell source hypotheses, if any.
        let mut by_air: Vec<((f64, f64), f64)> = Vec::new();
        for (a, p) in r.atmospheres.iter().zip(&r.atmosphere_posterior_mean) {
            match by_air.iter_mut().find(|(k, _)| *k == (a.wind_factor, a.zero_p)) {
                Some((_, q)) => *q += p,
                None => by_air.push(((a.wind_factor, a.zero_p), *p)),
            }
        }
        let post: Vec<String> = by_air
            .iter()
            .filter(|(_, p)| *p >= 0.005)
            .map(|((v, z), p)| format!("V x{v} z {z}: {:.0}%", 100.0 * p))
            .collect();
        let _ = writeln!(s, "atmosphere posterior (mean)  {}", post.join("  "));
    }
    let _ = writeln!(
        s,
        "success {:.1}%  (95% CI {:.1}-{:.1}%)  confidently wrong {:.1}%  truth eliminated {:.1}%",
        100.0 * r.success,
        100.0 * r.success_ci95[0],
        100.0 * r.success_ci95[1],
        100.0 * r.confidently_wrong,
        100.0 * r.truth_eliminated
    );
    let _ = writeln!(
        s,
        "location error {:.1} m median, {:.1} m p90  flux error {:.2} mean",
        r.location_error_m.median, r.location_error_m.p90, r.flux_error_mean
    );
    let cal: Vec<String> = r
        .calibration
        .iter()
        .map(|b| format!("[{:.2},{:.2}): {:.0}% of {}", b.p_lo, b.p_hi, 100.0 * b.right, b.episodes))
        .collect();
    let _ = writeln!(s, "calibration (success by final p)  {}", cal.join("  "));
    if let Some(a) = &r.answers {
        for line in a.lines() {
            let _ = writeln!(s, "{line}");
        }
    }
    let per_flux: Vec<String> = r
        .model
        .fluxes
        .iter()
        .zip(&r.success_per_flux)
        .map(|(phi, s)| format!("phi={phi}: {:.1}%", 100.0 * s))
        .collect();
    let _ = writeln!(s, "per flux  {}", per_flux.join("  "));
    let _ = writeln!(
        s,
        "cumulative entropy {:.2} nats  final entropy {:.3} nats",
        r.cumulative_entropy_mean, r.final_entropy_mean
    );
    let d = &r.drps_rel;
    let _ = writeln!(
        s,
        "relative DRPS median/p75  i {:.3}/{:.3}  j {:.3}/{:.3}  flux {:.3}/{:.3}",
        d.i.median, d.i.p75, d.j.median, d.j.p75, d.flux.median, d.flux.p75
    );
    s
}
