//! The flying subcommands of the binary: `demo`, `fly`, `replay`.

use crate::cli::answers::{answer_lines, position_verdict};
use crate::cli::{DemoArgs, FlightsArgs, FlyArgs, LogArgs, ReplayArgs, SimArgs};
use anyhow::{Context, Result, bail};
use plumepilot::Cell;
use plumepilot::config::BeliefKind;
use plumepilot::demo::{DemoOptions, DemoResult};
use plumepilot::eval::PlumeModel;
use plumepilot::mission::config::{FileConfig, SurveySection};
use plumepilot::mission::flightlog::{LogRecord, read_log};
use plumepilot::mission::survey::Survey;
use plumepilot::mission::{self, StepReport};
use plumepilot::policy::{PolicyKind, PolicySpec};
use plumepilot::valuenet::matching_belief;
use plumepilot_sitl::field::PlumeField;
use std::io::IsTerminal;
use std::io::Write;
use std::sync::Arc;
use tokio_util::sync::CancellationToken;

/// Sets up tracing: text to stderr, or JSON lines; level from RUST_LOG.
pub fn init_logging(args: &LogArgs) {
    init_logging_at(args, "warn,plumepilot=info");
}

/// Logging to stderr at `default` unless `RUST_LOG` says otherwise.
pub fn init_logging_at(args: &LogArgs, default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| default.into());
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    if args.log_json {
        builder.json().init();
    } else {
        builder.init();
    }
}

/// A token cancelled by SIGINT or SIGTERM.
fn shutdown_token() -> CancellationToken {
    let token = CancellationToken::new();
    let t = token.clone();
    tokio::spawn(async move {
        let term = async {
            #[cfg(unix)]
            {
                if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                    s.recv().await;
                    return;
                }
            }
            std::future::pending::<()>().await;
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term => {}
        }
        tracing::warn!("shutdown requested");
        t.cancel();
    });
    token
}

/// The final estimate in one line.
fn estimate_line(e: &plumepilot::mission::flightlog::Estimate) -> String {
    format!(
        "estimate: cell ({}, {}) flux {} p={:.3} entropy {:.3} at N {:.1} m E {:.1} m",
        e.i, e.j, e.flux, e.p, e.entropy, e.north_m, e.east_m
    )
}

fn print_step(s: &StepReport) {
    let (i, j, flux, p) = s.map;
    let action = s.action.map_or("end".to_string(), |a| format!("{a:?}"));
    println!(
        "step {:>2}  cell ({:>2},{:>2})  hits {}  entropy {:6.3}  map ({i},{j}) flux {flux} p={p:.3}  next {action}  ({:.0} µs)",
        s.step, s.cell[0], s.cell[1], s.hits, s.entropy, s.compute_us
    );
}

/// The fault matrix by name, each at a time in the middle of a survey.
fn named_fault(name: &str) -> Result<&'static str> {
    Ok(match name {
        "loss20" => "5:loss=0.2",
        "loss40" => "5:loss=0.4",
        "acks" => "1:acks=0.5",
        "blackout" => "40:blackout/5",
        "reboot" => "40:reboot/4",
        "takeover" => "50:takeover",
        "battery" => "40:battery=0.2",
        "position" => "40:position/60",
        "sensor" => "30:sensor/60",
        "junk" => "1:junk=0.5",
        "geofence" => "40:push=120",
        other => bail!(
            "unknown fault {other:?}: use loss20, loss40, acks, blackout, reboot, takeover, battery, position, sensor, junk or geofence (or --fault-at T:NAME)"
        ),
    })
}

/// The configuration and survey of a simulated flight (`demo`, `flights`):
/// the config file with the command line's policy, model, depth, belief and
/// plume applied.
fn simulated(args: &SimArgs) -> Result<(FileConfig, SurveySection, Option<Arc<PlumeField>>)> {
    let mut base = match &args.config {
        Some(path) => FileConfig::load(path)?,
        None => FileConfig::default(),
    };
    if PolicyKind::parse(&args.policy).is_none() {
        bail!(
            "unknown policy {:?}: use infotaxis, n-step, space-aware, random, lawnmower, stay or value-net",
            args.policy
        );
    }
    if args.policy == "value-net" && args.model.is_none() && base.survey.model.is_none() {
        bail!("--policy value-net needs --model FILE.onnx");
    }
    match args.belief.as_deref() {
        Some(kind) => base.belief.kind = BeliefKind::parse(kind).unwrap_or_default(),
        None if args.policy == "value-net"
            && let Some(model) = args.model.as_ref().or(base.survey.model.as_ref())
            && plumepilot::valuenet::is_stop_net(model) =>
        {
            // A stop-rule net names its whole belief.
            let meta = plumepilot::valuenet::read_stop_meta(model)?;
            if meta.belief != base.belief {
                eprintln!("note: flying {} on the belief it was trained for", model.display());
                base.belief = meta.belief;
            }
        }
        None if args.policy == "value-net" => {
            // The belief the net was trained for (the shipped nets name theirs).
            let model = args.model.as_ref().or(base.survey.model.as_ref()).context("no model")?;
            let meta = plumepilot::valuenet::read_meta(model)?;
            base.belief.kind = BeliefKind::parse(&meta.signature.belief).unwrap_or(BeliefKind::Paper);
            // A field net made for the cell belief flies on it (the start-up
            // check refuses any other mismatch by name).
            let (sig, cell_m) = (&meta.signature, base.survey.cell_m);
            let candidates = [base.belief.clone(), plumepilot::config::BeliefConfig::cell()];
            if base.belief.kind == BeliefKind::Field
                && let Some(b) = matching_belief(&sig.kernel_sha256, &base.model, cell_m, &candidates)
                && b != base.belief
            {
                eprintln!("note: {} was made for the cell belief: flying it on that belief", model.display());
                base.belief = b;
            }
        }
        None => {}
    }
    match args.sensor.as_deref() {
        Some("concentration") => base.sensor.kind = plumepilot::mission::config::SensorKind::Concentration,
        Some(_) => base.sensor.kind = plumepilot::mission::config::SensorKind::Mavlink,
        None => {}
    }
    match args.plume.as_deref() {
        Some("filament") => base.world.plume = PlumeModel::Filament,
        Some(_) => base.world.plume = PlumeModel::Mean,
        None => {}
    }
    let plume_field = match &args.plume_file {
        None => None,
        Some(path) => {
            if args.sensor.as_deref() == Some("hits") {
                bail!(
                    "`--plume-file` holds concentrations: it needs `--sensor concentration` (the default with it)"
                );
            }
            // A field holds ppm: the daemon's concentration front end reads it.
            base.sensor.kind = plumepilot::mission::config::SensorKind::Concentration;
            let field = PlumeField::load(path)?;
            field
                .check_covers_grid(base.model.grid_size, base.survey.cell_m)
                .context("invalid value for `--plume-file`")?;
            Some(Arc::new(field))
        }
    };
    if !(0.0..=0.9).contains(&args.fleet_loss) {
        bail!("invalid value for `--fleet-loss`: {} (must be within 0..=0.9)", args.fleet_loss);
    }
    if let Some(s) = args.fleet_turn_wait_s
        && !(s.is_finite() && s >= 0.0)
    {
        bail!("invalid value for `--fleet-turn-wait-s`: {s} (must be finite and >= 0)");
    }
    let mut survey = SurveySection { policy: args.policy.clone(), ..base.survey.clone() };
    survey.stop = args.stop.apply(survey.stop, survey.stop.enabled)?;
    if let Some(model) = &args.model {
        survey.model = Some(model.clone());
    }
    if let Some(depth) = args.depth {
        survey.depth = Some(depth);
    } else if args.policy == "value-net" {
        survey.depth = Some(1);
    }
    if let Some(f) = args.coarse_plan {
        if !(f.is_finite() && f >= 0.0) {
            bail!("invalid value for `--coarse-plan`: {f} (must be finite and >= 0)");
        }
        survey.coarse_plan = f;
    }
    Ok((base, survey, plume_field))
}

/// `plumepilot flights`.
pub fn flights(args: &FlightsArgs) -> Result<()> {
    let autopilot = plumepilot_sitl::Autopilot::parse(&args.autopilot).with_context(|| {
        format!("invalid value for `--autopilot`: {:?} (px4 or ardupilot)", args.autopilot)
    })?;
    let (first, last) = args
        .seeds
        .split_once("..")
        .and_then(|(a, b)| Some((a.trim().parse::<u64>().ok()?, b.trim().parse::<u64>().ok()?)))
        .filter(|(a, b)| a <= b)
        .with_context(|| {
            format!("invalid value for `--seeds`: {:?} (FIRST..LAST, e.g. 1..200)", args.seeds)
        })?;
    let (base, survey, plume_field) = simulated(&args.sim)?;
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("cannot set the thread count")?;
    }
    let log_dir = args.log_dir.clone().unwrap_or_else(plumepilot::flights::default_log_dir);
    std::fs::create_dir_all(&log_dir).with_context(|| format!("cannot create {}", log_dir.display()))?;
    let kernel = plumepilot::mission::wind::kernel_for(&base, None)?;
    let policy = survey.policy_spec(&base.model, &base.belief, &kernel)?.label();
    let labels = [
        policy,
        base.belief.kind.name().to_string(),
        match &plume_field {
            Some(f) => format!("file {}", f.path().file_name().unwrap_or_default().to_string_lossy()),
            None if base.world.plume == PlumeModel::Filament => "filament".into(),
            None => "mean".into(),
        },
        format!("{autopilot:?}").to_lowercase(),
    ];
    let template = DemoOptions {
        autopilot,
        speedup: 20.0,
        survey,
        base,
        drones: usize::from(args.sim.drones),
        fleet_loss: args.sim.fleet_loss,
        fleet_turn_wait_s: args.sim.fleet_turn_wait_s,
        fleet_slot_spacing_cells: args.sim.fleet_slot_spacing_cells.map(usize::from),
        plume_field,
        ..DemoOptions::default()
    };
    let bar = if std::io::stderr().is_terminal() && !args.quiet {
        indicatif::ProgressBar::new(last - first + 1)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let report = plumepilot::flights::run(&template, first, last, &log_dir, labels, &|| bar.inc(1));
    bar.finish_and_clear();
    if args.log_dir.is_none() {
        let _ = std::fs::remove_dir_all(&log_dir);
    }
    println!(
        "{} flights ({} .. {}), {}, {} belief, {} plume, {}: success {:.1}% (95% CI {:.1}-{:.1}%)  completed {:.1}%  confidently wrong {:.1}%",
        report.flights,
        first,
        last,
        report.policy,
        report.belief,
        report.plume,
        report.autopilot,
        100.0 * report.success,
        100.0 * report.success_ci95[0],
        100.0 * report.success_ci95[1],
        100.0 * report.completed,
        100.0 * report.confidently_wrong
    );
    println!(
        "mean steps {:.1}  location error {:.1} m median, {:.1} m p90  flux error {:.2} mean  ({:.1} s, {:.1} flights/s, {} threads)",
        report.mean_steps,
        report.location_error_m.median,
        report.location_error_m.p90,
        report.flux_error_mean,
        report.wall_s,
        report.flights_per_s,
        report.threads
    );
    for line in report.answers.lines() {
        println!("{line}");
    }
    let ends: Vec<String> = report.reasons.iter().map(|(r, n)| format!("{r}: {n}")).collect();
    println!("ends: {}", ends.join("; "));
    if report.drones > 1 {
        println!(
            "fleet of {}: observations lost {}, beliefs equal in {:.1}% of flights, traffic at most {:.0} B/s per drone",
            report.drones,
            report.lost,
            100.0 * report.beliefs_equal,
            report.fleet_bytes_per_s_max
        );
    }
    if let Some(path) = &args.json {
        let mut text = serde_json::to_string_pretty(&report)?;
        text.push('\n');
        if path.as_os_str() == "-" {
            print!("{text}");
        } else {
            std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(())
}

pub fn demo(args: &DemoArgs) -> Result<()> {
    init_logging(&args.logging);
    let autopilot = plumepilot_sitl::Autopilot::parse(&args.autopilot).with_context(|| {
        format!("invalid value for `--autopilot`: {:?} (px4 or ardupilot)", args.autopilot)
    })?;
    let (mut base, survey, plume_field) = simulated(&args.sim)?;
    if let Some(gcs) = &args.gcs {
        base.link.gcs = Some(gcs.parse().with_context(|| format!("invalid value for `--gcs`: {gcs:?}"))?);
    }
    if !(args.speedup > 0.0 && args.speedup <= 100.0) {
        bail!("invalid value for `--speedup`: {} (must be in (0, 100])", args.speedup);
    }
    let mut specs = Vec::new();
    for name in &args.named_faults {
        specs.push(named_fault(name)?.to_string());
    }
    specs.extend(args.faults.iter().cloned());
    let faults =
        specs.iter().map(|f| plumepilot_sitl::ScheduledFault::parse(f)).collect::<Result<Vec<_>, _>>()?;
    let opts = DemoOptions {
        true_wind_from_deg: args.world_wind_from_deg,
        autopilot,
        seed: args.seed,
        speedup: args.speedup,
        survey,
        log: args.log.clone(),
        base,
        faults,
        drones: usize::from(args.sim.drones),
        fleet_loss: args.sim.fleet_loss,
        fault_member: None,
        fleet_turn_wait_s: args.sim.fleet_turn_wait_s,
        fleet_slot_spacing_cells: args.sim.fleet_slot_spacing_cells.map(usize::from),
        reboot_member: None,
        autopilot_uptime_s: args.autopilot_uptime_s,
        serial_sensor: false,
        plume_field,
    };
    if !(args.autopilot_uptime_s.is_finite() && args.autopilot_uptime_s >= 0.0) {
        bail!("invalid value for `--autopilot-uptime-s`: {} (must be >= 0)", args.autopilot_uptime_s);
    }
    let rt = if args.virtual_clock {
        // A paused clock needs the single-threaded runtime: time advances
        // only when its one thread has nothing to do.
        tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build()
    } else {
        tokio::runtime::Runtime::new()
    }
    .context("cannot start the async runtime")?;
    let json = args.json;
    if opts.drones > 1 {
        return demo_fleet(&rt, &opts, args);
    }
    let result: DemoResult = rt.block_on(async {
        let cancel = shutdown_token();
        if !json {
            println!(
                "simulated {:?} survey, {}; true source hidden until the end",
                opts.autopilot,
                if args.virtual_clock {
                    "virtual clock".to_string()
                } else {
                    format!("{}x real time", opts.speedup)
                }
            );
        }
        plumepilot::demo::run(&opts, cancel, |s| {
            if !json {
                print_step(s);
            }
        })
        .await
    })?;
    let e = &result.mission.estimate;
    let t = &result.truth;
    let right_location = e.cell == [t.i, t.j];
    if json {
        let summary = serde_json::json!({
            "success": result.success,
            "completed": result.mission.completed,
            "reason": result.mission.reason,
            "estimate": {"i": e.i, "j": e.j, "flux": e.flux, "p": e.p, "entropy": e.entropy,
                          "north_m": e.north_m, "east_m": e.east_m, "lat_deg": e.lat_deg, "lon_deg": e.lon_deg},
            "answer": {"cell": e.cell, "p": e.cell_p, "region_50": e.region_50, "region_90": e.region_90},
            "right_location": right_location,
            "flight_s": result.mission.flight_s,
            "truth": {"i": t.i, "j": t.j, "flux": t.flux, "north_m": t.north_m, "east_m": t.east_m},
            "steps": result.mission.steps,
            "log": result.mission.log,
            "position": e.position,
            "position_error_m": e.position.as_ref().map(|p| (p.north_m - t.north_m).hypot(p.east_m - t.east_m)),
            "refused": result.mission.refused,
            "set_aside": result.mission.set_aside,
        });
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("{}", answer_lines(e, &result.mission.map));
        println!(
            "estimate: cell ({}, {}) flux {} p={:.3} at N {:.1} m E {:.1} m{}",
            e.i,
            e.j,
            e.flux,
            e.p,
            e.north_m,
            e.east_m,
            e.lat_deg.zip(e.lon_deg).map_or(String::new(), |(a, b)| format!(" ({a:.6}, {b:.6})"))
        );
        println!(
            "truth:    cell ({}, {}) flux {}          at N {:.1} m E {:.1} m",
            t.i, t.j, t.flux, t.north_m, t.east_m
        );
        let m = &result.mission;
        let how = match m.reason.as_str() {
            "sure" => "SURE".to_string(),
            r if r.starts_with("budget") => format!("NOT SURE, the budget ran out ({r})"),
            r => format!("STOPPED ({r})"),
        };
        println!(
            "{how} after {} steps and {:.0} s of flight: {}; the answer's cell is {}; cell and flux: {} (log {})",
            m.steps.saturating_sub(1),
            m.flight_s,
            position_verdict(e, t),
            if right_location { "RIGHT" } else { "WRONG" },
            if result.success { "SUCCESS" } else { "MISS" },
            m.log.display()
        );
    }
    std::io::stdout().flush()?;
    if !result.mission.completed {
        bail!("mission did not complete: {}", result.mission.reason);
    }
    Ok(())
}

/// `demo --drones N`: each member's steps, then the shared estimate.
fn demo_fleet(rt: &tokio::runtime::Runtime, opts: &DemoOptions, args: &DemoArgs) -> Result<()> {
    let json = args.json;
    if !json {
        println!(
            "simulated fleet of {} {:?} drones sharing one belief; true source hidden until the end",
            opts.drones, opts.autopilot
        );
    }
    let show: plumepilot::demo::OnFleetStep = std::sync::Arc::new(move |k, s| {
        if !json {
            print!("drone {k}  ");
            print_step(s);
        }
    });
    let r = rt.block_on(async { plumepilot::demo::run_fleet(opts, shutdown_token(), show).await })?;
    let t = &r.truth;
    let lead = r.drones.get(r.answer).context("no drone flew")?;
    let e = &lead.mission.estimate;
    let right_location = e.cell == [t.i, t.j];
    if json {
        let drones: Vec<_> = r
            .drones
            .iter()
            .map(|d| {
                serde_json::json!({"reason": d.mission.reason, "steps": d.mission.steps, "flight_s": d.mission.flight_s,
                    "log": d.mission.log, "fleet": d.mission.fleet})
            })
            .collect();
        let summary = serde_json::json!({
            "drones": drones,
            "answer": {"cell": e.cell, "p": e.cell_p, "region_50": e.region_50, "region_90": e.region_90},
            "estimate": {"i": e.i, "j": e.j, "flux": e.flux, "p": e.p},
            "right_location": right_location,
            "success": lead.success,
            "beliefs_equal": r.beliefs_equal,
            "flight_s": r.flight_s,
            "observations": r.observations,
            "lost": r.lost,
            "truth": {"i": t.i, "j": t.j, "flux": t.flux, "north_m": t.north_m, "east_m": t.east_m},
        });
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        for d in &r.drones {
            let f = d.mission.fleet.clone().unwrap_or_default();
            println!(
                "drone {}: {} after {} own and {} shared observations, {:.0} s; fleet traffic {:.0} B/s, {} resent, {} refused (log {})",
                f.system_id,
                d.mission.reason,
                d.mission.steps,
                f.merged,
                d.mission.flight_s,
                f.bytes_per_s,
                f.resent,
                f.refused.values().sum::<u64>(),
                d.mission.log.display()
            );
        }
        println!("{}", answer_lines(e, &lead.mission.map));
        println!(
            "truth:    cell ({}, {}) flux {}          at N {:.1} m E {:.1} m",
            t.i, t.j, t.flux, t.north_m, t.east_m
        );
        let how = match lead.mission.reason.as_str() {
            "sure" => "SURE".to_string(),
            r if r.starts_with("budget") => format!("NOT SURE, the budget ran out ({r})"),
            r => format!("STOPPED ({r})"),
        };
        println!(
            "{how}: {} drones, {} observations in {:.0} s of flight; beliefs {}; {}; the answer's cell is {}; cell and flux: {}",
            r.drones.len(),
            r.observations,
            r.flight_s,
            if r.beliefs_equal { "EQUAL" } else { "DIFFERENT" },
            position_verdict(e, t),
            if right_location { "RIGHT" } else { "WRONG" },
            if lead.success { "SUCCESS" } else { "MISS" },
        );
    }
    std::io::stdout().flush()?;
    if let Some(d) = r.drones.iter().find(|d| !d.mission.completed) {
        bail!("a member's mission did not complete: {}", d.mission.reason);
    }
    Ok(())
}

pub fn fly(args: &FlyArgs) -> Result<()> {
    let cfg = FileConfig::load(&args.config)?;
    if !(args.time_scale > 0.0 && args.time_scale <= 100.0) {
        bail!("invalid value for `--time-scale`: {} (must be in (0, 100])", args.time_scale);
    }
    let resume = match (&args.resume, args.continue_log) {
        (Some(log), _) => Some(log.clone()),
        (None, true) => mission::continue_from(&cfg.log.path)?,
        (None, false) => None,
    };
    let rt = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    let summary = rt.block_on(async {
        let cancel = shutdown_token();
        mission::fly(&cfg, args.time_scale, resume.as_deref(), cancel, print_step).await
    })?;
    let e = &summary.estimate;
    println!("{}", answer_lines(e, &summary.map));
    println!("{} ({}; log {})", estimate_line(e), summary.reason, summary.log.display());
    // A requested stop (SIGINT/SIGTERM) is a clean exit.
    if !summary.completed && summary.reason != "cancelled" {
        bail!("mission did not complete: {}", summary.reason);
    }
    Ok(())
}

pub fn replay(args: &ReplayArgs) -> Result<()> {
    let records = read_log(&args.log)?;
    let Some(LogRecord::Start { config, .. }) = records.first() else {
        bail!("{} has no start record", args.log.display());
    };
    // With "auto" wind the grid (and the field belief's wind prior) are the
    // measured ones, from the log's wind record.
    let (map, wind) = plumepilot::mission::flightlog::survey_grid(&records)
        .with_context(|| format!("{} has no grid", args.log.display()))?;
    let kernel = plumepilot::mission::wind::kernel_for(config, wind.as_ref())?;
    let spec = match config.survey.policy_spec(&config.model, &config.belief, &kernel) {
        Ok(spec) => spec,
        Err(e) => {
            eprintln!("warning: {e}; the logged actions are checked against infotaxis instead");
            PolicySpec::default()
        }
    };
    let start = config.start_cell();
    let (survey, _, mismatches) = Survey::replay(
        kernel.clone(),
        &spec,
        Cell::new(start[0], start[1]),
        config.plan(),
        config.survey.seed,
        &records,
    )?;
    for m in &mismatches {
        eprintln!("warning: {m}");
    }
    let global = records.iter().rev().find_map(|r| match r {
        LogRecord::End { estimate, .. } => estimate
            .lat_deg
            .zip(estimate.lon_deg)
            .map(|(a, b)| (a, b, [estimate.north_m, estimate.east_m, 0.0])),
        _ => None,
    });
    let e = survey.estimate(&map, global);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        println!("{}", answer_lines(&e, &map));
        println!("{} ({} observations)", estimate_line(&e), survey.taken());
    }
    if let Some(out) = &args.plot {
        let trace = plumepilot::trace::Trace::from_flight_log(&records)
            .with_context(|| format!("{} has no observations to draw", args.log.display()))?;
        plumepilot::plot::trace_plot_with(&trace, &kernel, 0, config.survey.stop.radius_m, out)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
