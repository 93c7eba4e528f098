//! `plumepilot-sitl`: a mock PX4/ArduPilot vehicle and gas plume on MAVLink.

use anyhow::{Context, Result, bail};
use clap::Parser;
use plumepilot_sitl::concentration::ConcentrationConfig;
use plumepilot_sitl::config::{BatteryConfig, Home, SensorConfig};
use plumepilot_sitl::filament::PlumeKind;
use plumepilot_sitl::plume::PlumeConfig;
use plumepilot_sitl::vehicle::VehicleParams;
use plumepilot_sitl::{Autopilot, EndpointSpec, Mode, ScheduledFault, SitlConfig};
use std::io::Write;
use std::path::PathBuf;

/// A simulated vehicle (PX4 or ArduPilot Copter personality) and gas plume,
/// speaking MAVLink 2 on UDP/TCP, for hardware-free plumepilot missions.
///
/// Example: the PX4 personality sending to a companion on 14540 and serving a
/// ground station on 14550, twenty times faster than real time:
///
///   plumepilot-sitl --mavlink udpout:127.0.0.1:14540 --mavlink udpin:127.0.0.1:14550 --speedup 20
#[derive(Debug, Parser)]
#[command(version, about, verbatim_doc_comment, args_conflicts_with_subcommands = true)]
struct Cli {
    /// `sensor`: only the gas sensor, for a real autopilot or SITL.
    #[command(subcommand)]
    command: Option<Sub>,
    /// The simulated vehicle (when no subcommand is given).
    #[command(flatten)]
    vehicle: Args,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// A synthetic gas sensor for PX4/ArduPilot SITL or a vehicle on a bench:
    /// joins the autopilot's MAVLink endpoint as its own component, follows the
    /// vehicle's position from its telemetry and publishes hit counts.
    Sensor(SensorArgs),
}

/// The plume world and its sensor (shared by the vehicle and `sensor`).
#[derive(Debug, clap::Args)]
struct PlumeArgs {
    /// True source position "NORTH_M,EAST_M" relative to home.
    #[arg(long, value_name = "N,E", allow_hyphen_values = true, value_parser = floats::<2>)]
    source_ned: Option<Nums>,
    /// True source flux.
    #[arg(long, default_value_t = 3.0)]
    flux: f64,
    /// Wind direction, degrees clockwise from north, the direction it comes FROM.
    #[arg(long, default_value_t = 270.0)]
    wind_from_deg: f64,
    /// Model cell size, metres.
    #[arg(long, default_value_t = 10.0)]
    cell_m: f64,
    /// Plume wind speed V (non-dimensional) the world really has.
    #[arg(long, default_value_t = 2.0)]
    plume_v: f64,
    /// Plume diffusivity D (non-dimensional) the world really has.
    #[arg(long, default_value_t = 2.0)]
    plume_d: f64,
    /// Mismatch: offset added to the true wind direction, degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    wind_offset_deg: f64,
    /// Mismatch: probability that an interval reads zero (intermittency).
    #[arg(long, default_value_t = 0.0)]
    zero_probability: f64,
    /// The plume: mean (Eq. 1's rate, Poisson hits) or filament (puffs
    /// that meander with the wind; its long-run mean is Eq. 1).
    #[arg(long, default_value = "mean", value_parser = ["mean", "filament"])]
    plume: String,
    /// NAMED_VALUE_INT name of the sensor reading (at most 10 characters).
    #[arg(long, default_value = "GAS_HITS")]
    sensor_name: String,
    /// MAVLink component id of the sensor.
    #[arg(long, default_value_t = 158)]
    sensor_component: u8,
    /// Sampling interval of the sensor, simulated seconds.
    #[arg(long, default_value_t = 1.0)]
    sample_s: f64,
    /// Also print each reading as a text line on a new pseudo-terminal; its
    /// path is printed at start-up (for the daemon's serial-sensor path).
    #[arg(long)]
    sensor_pty: bool,
    /// The mock PX4 does not republish the readings as its own
    /// NAMED_VALUE_FLOAT (real PX4 does).
    #[arg(long)]
    no_px4_relay: bool,
    /// Report a concentration (NAMED_VALUE_FLOAT, ppm, at --sensor-hz)
    /// instead of hit counts: whiffs at the plume's hit rate through a
    /// lagged, noisy, drifting sensor (docs/sitl.md).
    #[arg(long)]
    concentration: bool,
    /// Concentration sensor: clean-air reading, ppm.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    background_ppm: f64,
    /// Concentration sensor: noise of each sample, ppm.
    #[arg(long, default_value_t = 0.05)]
    noise_ppm: f64,
    /// Concentration sensor: response time constant, seconds.
    #[arg(long, default_value_t = 0.2)]
    response_s: f64,
    /// Concentration sensor: background drift, ppm a minute.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    drift_ppm_per_min: f64,
    /// Concentration sensor: mean height of a whiff, ppm.
    #[arg(long, default_value_t = 5.0)]
    whiff_ppm: f64,
    /// Concentration sensor: samples a second.
    #[arg(long, default_value_t = 10.0)]
    sensor_hz: f64,
    /// A foreign plume world: a field file (`.npz`, docs/sitl.md) laid on
    /// the daemon's survey grid (`--grid-size`, `--cell-m`, the grid's
    /// `+i` axis downwind of `--wind-from-deg`, its middle cell at home);
    /// needs `--concentration`. The source is the file's.
    #[arg(long, value_name = "FILE")]
    plume_file: Option<PathBuf>,
    /// With `--plume-file`: cells a side of the daemon's survey grid
    /// (`model.grid_size`; it starts in the middle cell).
    #[arg(long, default_value_t = 11)]
    grid_size: usize,
}

impl PlumeArgs {
    fn plume(&self) -> Result<PlumeConfig> {
        let defaults = PlumeConfig::default();
        let (mut source_north_m, mut source_east_m) = match &self.source_ned {
            Some(s) => (s[0], s[1]),
            None => (defaults.source_north_m, defaults.source_east_m),
        };
        let field = match &self.plume_file {
            None => None,
            Some(path) => {
                if !self.concentration {
                    bail!("`--plume-file` holds concentrations: add `--concentration`");
                }
                let field = std::sync::Arc::new(plumepilot_sitl::field::PlumeField::load(path)?);
                let start = [self.grid_size / 2, self.grid_size / 2];
                let placement = plumepilot_sitl::plume::FieldPlacement::for_grid(
                    field,
                    self.grid_size,
                    self.cell_m,
                    start,
                    [0.0, 0.0],
                    self.wind_from_deg,
                )?;
                [source_north_m, source_east_m] = placement.to_ne(placement.field.source_m());
                Some(placement)
            }
        };
        Ok(PlumeConfig {
            source_north_m,
            source_east_m,
            flux: self.flux,
            wind_from_deg: self.wind_from_deg,
            cell_m: self.cell_m,
            wind_speed: self.plume_v,
            diffusivity: self.plume_d,
            wind_offset_deg: self.wind_offset_deg,
            zero_probability: self.zero_probability,
            kind: PlumeKind::parse(&self.plume).unwrap_or_default(),
            field,
            ..defaults
        })
    }

    fn sensor(&self, enabled: bool) -> SensorConfig {
        SensorConfig {
            enabled,
            name: self.sensor_name.clone(),
            component_id: self.sensor_component,
            interval_s: self.sample_s,
            pty: self.sensor_pty,
            px4_relay: !self.no_px4_relay,
            concentration: self.concentration.then(|| ConcentrationConfig {
                background_ppm: self.background_ppm,
                drift_ppm_per_min: self.drift_ppm_per_min,
                noise_ppm: self.noise_ppm,
                response_s: self.response_s,
                whiff_ppm: self.whiff_ppm,
                rate_hz: self.sensor_hz,
                ..ConcentrationConfig::default()
            }),
        }
    }
}

/// `plumepilot-sitl sensor`.
#[derive(Debug, clap::Args)]
struct SensorArgs {
    /// The autopilot's endpoint: udpout:HOST:PORT (send first, e.g. to PX4
    /// SITL's 14580 or to mavlink-router), udpin:HOST:PORT, tcpout:HOST:PORT
    /// (ArduPilot SITL's 5760 or 5762), tcpin:HOST:PORT.
    #[arg(long = "mavlink", value_name = "ENDPOINT")]
    mavlink: String,
    /// Position source: local (LOCAL_POSITION_NED) or global (GLOBAL_POSITION_INT
    /// against --origin).
    #[arg(long, default_value = "local")]
    position: String,
    /// Origin "LAT,LON" of the global position source (the local frame's home).
    #[arg(long, value_name = "LAT,LON", allow_hyphen_values = true, value_parser = floats::<2>)]
    origin: Option<Nums>,
    /// Simulated seconds per wall second of the autopilot (1 for real time).
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Seed of the hit draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The system id of the vehicle the sensor rides on (default: the first
    /// autopilot heard); on a network of several vehicles, name it.
    #[arg(long)]
    system_id: Option<u8>,
    /// The plume and its sensor.
    #[command(flatten)]
    plume: PlumeArgs,
}

/// The simulated vehicle's options.
#[derive(Debug, clap::Args)]
struct Args {
    /// Endpoint, repeatable: udpout:HOST:PORT (the vehicle sends first),
    /// udpin:HOST:PORT (answers every peer heard), tcpin:HOST:PORT, tcpout:HOST:PORT.
    #[arg(long = "mavlink", value_name = "ENDPOINT")]
    mavlink: Vec<String>,
    /// Personality: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    autopilot: String,
    /// Simulated seconds per wall-clock second (vehicle clock and sensor together).
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// The vehicle's MAVLink system id.
    #[arg(long, default_value_t = 1)]
    system_id: u8,
    /// Seed of every random draw (hits, hover noise, faults).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Home "LAT,LON,ALT_AMSL_M".
    #[arg(long, value_name = "LAT,LON,ALT", allow_hyphen_values = true, value_parser = floats::<3>)]
    home: Option<Nums>,
    /// Wind speed reported in WIND/WIND_COV, m/s.
    #[arg(long, default_value_t = 3.0)]
    wind_speed_m_s: f64,
    /// The plume and its sensor.
    #[command(flatten)]
    plume: PlumeArgs,
    /// Publish no sensor readings.
    #[arg(long)]
    no_sensor: bool,
    /// Seconds after boot before a position estimate exists (arming refused until then).
    #[arg(long, default_value_t = 3.0)]
    ekf_ready_s: f64,
    /// Battery endurance from full, simulated seconds of flight.
    #[arg(long, default_value_t = 1200.0)]
    battery_s: f64,
    /// PX4 offboard-loss action: hold, land or rtl.
    #[arg(long, default_value = "hold")]
    offboard_loss: String,
    /// Run N vehicles (system ids 1..N) in one world: vehicle K's endpoints
    /// are the `--mavlink` ones with 10·(K-1) added to each port (as
    /// ArduPilot SITL's `-I`), its home is K's fleet start slot (crosswind
    /// offsets 0, +1, -1, +2, ... cells) and the source is the same point
    /// for all; the vehicles forward to each other through a radio mesh, so
    /// a fleet of daemons, one per vehicle, shares its messages.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=16))]
    drones: u8,
    /// With `--drones`: cells between neighbouring vehicles' homes,
    /// crosswind (the daemons' `fleet.slot_spacing_cells`).
    #[arg(long, default_value_t = 1)]
    slot_spacing_cells: u8,
    /// Do not forward frames between peers (forwarding is on, as with
    /// mavlink-router, so a ground station sees the companion's messages).
    #[arg(long)]
    no_forward: bool,
    /// Fault at a simulated time, repeatable: T:NAME[=VALUE][/DURATION].
    /// Names: loss, loss-in, loss-out (=P), latency (=S), acks (=P), ack-delay (=S),
    /// deny-arm, drain (=FACTOR), battery (=FRACTION), blackout (/S), reboot (/S),
    /// position (/S), sensor (/S), takeover, junk (=P), hostile (=P), push (=M).
    /// Example: --fault-at 30:blackout/5
    #[arg(long = "fault-at", value_name = "T:NAME")]
    faults: Vec<String>,
    /// The hostile autopilot: while the companion flies, mix bad telemetry,
    /// bad readings, junk bytes, stray ACKs and other autopilots' heartbeats
    /// into the normal traffic, with this chance per simulation step.
    #[arg(long, value_name = "P", num_args = 0..=1, default_missing_value = "0.05")]
    hostile: Option<f64>,
    /// The autopilot has been up this many simulated seconds at start: its
    /// boot clock runs that far ahead of the sensor's (PX4 SITL is ready
    /// about 38 s after boot, when a sensor is usually switched on).
    #[arg(long, default_value_t = 0.0)]
    uptime_s: f64,
    /// Write the ground-truth track as JSON lines here on exit.
    #[arg(long, value_name = "FILE")]
    track: Option<PathBuf>,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration_s: Option<f64>,
}

/// Comma-separated numbers from the command line.
#[derive(Debug, Clone)]
struct Nums(Vec<f64>);

impl std::ops::Index<usize> for Nums {
    type Output = f64;
    fn index(&self, i: usize) -> &f64 {
        &self.0[i]
    }
}

/// Parses `N` comma-separated numbers ("-10,20").
fn floats<const N: usize>(s: &str) -> Result<Nums, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|_| format!("{x:?} is not a number")))
        .collect::<Result<_, _>>()?;
    if v.len() == N {
        Ok(Nums(v))
    } else {
        Err(format!("expected {N} comma-separated numbers, got {}", v.len()))
    }
}

fn config(a: &Args) -> Result<SitlConfig> {
    let autopilot = Autopilot::parse(&a.autopilot)
        .with_context(|| format!("invalid value for `--autopilot`: {:?} (px4 or ardupilot)", a.autopilot))?;
    let endpoints = a.mavlink.iter().map(|s| s.parse::<EndpointSpec>()).collect::<Result<Vec<_>, _>>()?;
    let mut faults = a.faults.iter().map(|s| ScheduledFault::parse(s)).collect::<Result<Vec<_>, _>>()?;
    if let Some(p) = a.hostile {
        if !(0.0..=1.0).contains(&p) {
            bail!("invalid value for `--hostile`: {p} (a probability, 0 to 1)");
        }
        faults.push(ScheduledFault { at_s: 0.0, event: plumepilot_sitl::FaultEvent::Hostile(p) });
    }
    let offboard_loss_mode = match a.offboard_loss.as_str() {
        "hold" => Mode::Hold,
        "land" => Mode::Land,
        "rtl" => Mode::Rtl,
        other => bail!("invalid value for `--offboard-loss`: {other:?} (hold, land or rtl)"),
    };
    let home = match &a.home {
        Some(h) => Home { lat_deg: h[0], lon_deg: h[1], alt_amsl_m: h[2] },
        None => Home::default(),
    };
    if a.mavlink.is_empty() {
        bail!("at least one --mavlink endpoint is needed");
    }
    Ok(SitlConfig {
        autopilot,
        endpoints,
        speedup: a.speedup,
        system_id: a.system_id,
        home,
        vehicle: VehicleParams::default(),
        plume: a.plume.plume()?,
        sensor: a.plume.sensor(!a.no_sensor),
        battery: BatteryConfig { capacity_s: a.battery_s, ..BatteryConfig::default() },
        ekf_ready_s: a.ekf_ready_s,
        offboard_loss_mode,
        wind_speed_m_s: a.wind_speed_m_s,
        seed: a.seed,
        uptime_s: a.uptime_s,
        faults,
        forward: !a.no_forward,
        ..SitlConfig::default()
    })
}

/// Vehicle `k` of a fleet built from `cfg`: system id `k`, ports moved by
/// 10·(k-1), home at its start slot (`spacing` cells apart), the same
/// source in the world, and a last endpoint on the `mesh` (if any).
fn fleet_member(cfg: &SitlConfig, k: u8, mesh: Option<std::net::SocketAddr>, spacing: f64) -> SitlConfig {
    let mut c = cfg.clone();
    if mesh.is_none() {
        return c;
    }
    let shift = |mut a: std::net::SocketAddr| {
        if a.port() != 0 {
            a.set_port(a.port() + 10 * u16::from(k - 1));
        }
        a
    };
    c.endpoints = cfg
        .endpoints
        .iter()
        .map(|e| match *e {
            EndpointSpec::UdpOut(a) => EndpointSpec::UdpOut(shift(a)),
            EndpointSpec::UdpIn(a) => EndpointSpec::UdpIn(shift(a)),
            EndpointSpec::TcpIn(a) => EndpointSpec::TcpIn(shift(a)),
            EndpointSpec::TcpOut(a) => EndpointSpec::TcpOut(shift(a)),
        })
        .chain(mesh.map(EndpointSpec::UdpOut))
        .collect();
    c.system_id = k;
    c.seed = cfg.seed.wrapping_add(u64::from(k - 1) * 0x9E37_79B9);
    c.plume_seed = Some(cfg.seed);
    // Slot r = k - 1: crosswind offsets 0, +1, -1, +2, ... cells (the
    // daemon's fleet start slots), the grid's +j axis 90° right of downwind.
    let r = usize::from(k - 1);
    let step = r.div_ceil(2) as f64;
    let off = if r % 2 == 1 { step } else { -step } * cfg.plume.cell_m * spacing;
    let to = (cfg.plume.wind_from_deg + 180.0).to_radians();
    let ne = [-to.sin() * off, to.cos() * off];
    let r_m = 6_378_137.0;
    c.home.lat_deg += (ne[0] / r_m).to_degrees();
    c.home.lon_deg += (ne[1] / (r_m * cfg.home.lat_deg.to_radians().cos())).to_degrees();
    c.plume.source_north_m -= ne[0];
    c.plume.source_east_m -= ne[1];
    if let Some(f) = &mut c.plume.field {
        f.origin_ne_m = [f.origin_ne_m[0] - ne[0], f.origin_ne_m[1] - ne[1]];
    }
    c
}

async fn run_sensor(a: &SensorArgs) -> Result<()> {
    use plumepilot_sitl::sensor_node::{self, PositionSource, SensorNodeConfig};
    let endpoint: EndpointSpec = a.mavlink.parse()?;
    let position = match (a.position.as_str(), &a.origin) {
        ("local", _) => PositionSource::Local,
        ("global", Some(o)) => PositionSource::Global { lat_deg: o[0], lon_deg: o[1] },
        ("global", None) => bail!("`--position global` needs `--origin LAT,LON`"),
        (other, _) => bail!("invalid value for `--position`: {other:?} (local or global)"),
    };
    let node = sensor_node::start(SensorNodeConfig {
        endpoint,
        plume: a.plume.plume()?,
        sensor: a.plume.sensor(true),
        position,
        speedup: a.speedup,
        max_position_age_s: 0.5,
        seed: a.seed,
        vehicle_system_id: a.system_id,
    })
    .await?;
    let mut stdout = std::io::stdout();
    writeln!(stdout, "sensor {}", node.local_addr())?;
    if let Some(p) = node.pty_path() {
        writeln!(stdout, "sensor-pty {}", p.display())?;
    }
    stdout.flush()?;
    tracing::info!(endpoint = %a.mavlink, "sensor node running; Ctrl-C to stop");
    tokio::signal::ctrl_c().await.context("cannot wait for Ctrl-C")?;
    node.shutdown().await;
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Some(Sub::Sensor(a)) = &cli.command {
        return run_sensor(a).await;
    }
    let args = cli.vehicle;
    let cfg = config(&args)?;
    let speedup = cfg.speedup;
    let hub =
        if args.drones > 1 { Some(plumepilot_sitl::hub::Hub::start(0.0, cfg.seed).await?) } else { None };
    let mut handles = Vec::new();
    // One line per endpoint on stdout, so scripts can find ports chosen with :0.
    let mut stdout = std::io::stdout();
    for k in 1..=args.drones {
        let spacing = f64::from(args.slot_spacing_cells);
        let member = fleet_member(&cfg, k, hub.as_ref().map(|h| h.local_addr()), spacing);
        let handle = plumepilot_sitl::start(member.clone()).await?;
        for (i, spec) in member.endpoints.iter().enumerate() {
            if let Some(addr) = handle.local_addr(i) {
                let kind = match spec {
                    EndpointSpec::UdpOut(_) => "udpout",
                    EndpointSpec::UdpIn(_) => "udpin",
                    EndpointSpec::TcpIn(_) => "tcpin",
                    EndpointSpec::TcpOut(_) => "tcpout",
                };
                let mesh = hub.is_some() && i + 1 == member.endpoints.len();
                if args.drones > 1 {
                    write!(stdout, "vehicle {k} ")?;
                }
                writeln!(stdout, "endpoint {kind} {addr}{}", if mesh { " (mesh)" } else { "" })?;
            }
        }
        if let Some(path) = handle.sensor_pty() {
            writeln!(stdout, "sensor-pty {}", path.display())?;
        }
        handles.push(handle);
    }
    stdout.flush()?;
    tracing::info!(autopilot = ?cfg.autopilot, speedup, "world running; Ctrl-C to stop");
    match args.duration_s {
        Some(d) => {
            tokio::select! {
                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(d / speedup)) => {}
                _ = tokio::signal::ctrl_c() => {}
            }
        }
        None => {
            tokio::signal::ctrl_c().await.context("cannot wait for Ctrl-C")?;
        }
    }
    let mut track = Vec::new();
    for h in handles {
        track.extend(h.shutdown().await);
    }
    if let Some(h) = hub {
        h.shutdown().await;
    }
    if let Some(path) = &args.track {
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
        );
        for p in &track {
            serde_json::to_writer(&mut out, p)?;
            writeln!(out)?;
        }
        out.flush()?;
    }
    Ok(())
}
