//! `plumepilot-sitl`: a mock PX4/ArduPilot vehicle and gas plume on MAVLink.

use anyhow::{Context, Result, bail};
use clap::Parser;
use plumepilot_sitl::config::{BatteryConfig, Home, SensorConfig};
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
#[command(version, about, verbatim_doc_comment)]
struct Args {
    /// Endpoint, repeatable: udpout:HOST:PORT (the vehicle sends first),
    /// udpin:HOST:PORT (answers every peer heard), tcpin:HOST:PORT.
    #[arg(long = "mavlink", required = true, value_name = "ENDPOINT")]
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
    #[arg(long, value_delimiter = ',', num_args = 3, value_name = "LAT,LON,ALT")]
    home: Option<Vec<f64>>,
    /// True source position "NORTH_M,EAST_M" relative to home.
    #[arg(long, value_delimiter = ',', num_args = 2, value_name = "N,E", allow_negative_numbers = true)]
    source_ned: Option<Vec<f64>>,
    /// True source flux.
    #[arg(long, default_value_t = 3.0)]
    flux: f64,
    /// Wind direction, degrees clockwise from north, the direction it comes FROM.
    #[arg(long, default_value_t = 270.0)]
    wind_from_deg: f64,
    /// Wind speed reported in WIND/WIND_COV, m/s.
    #[arg(long, default_value_t = 3.0)]
    wind_speed_m_s: f64,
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
    /// NAMED_VALUE_INT name of the sensor reading (at most 10 characters).
    #[arg(long, default_value = "GAS_HITS")]
    sensor_name: String,
    /// MAVLink component id of the sensor.
    #[arg(long, default_value_t = 158)]
    sensor_component: u8,
    /// Sampling interval of the sensor, simulated seconds.
    #[arg(long, default_value_t = 1.0)]
    sample_s: f64,
    /// Publish no sensor readings.
    #[arg(long)]
    no_sensor: bool,
    /// Also print each reading as a text line on a new pseudo-terminal; its
    /// path is printed at start-up (for the daemon's serial-sensor path).
    #[arg(long)]
    sensor_pty: bool,
    /// Seconds after boot before a position estimate exists (arming refused until then).
    #[arg(long, default_value_t = 3.0)]
    ekf_ready_s: f64,
    /// Battery endurance from full, simulated seconds of flight.
    #[arg(long, default_value_t = 1200.0)]
    battery_s: f64,
    /// PX4 offboard-loss action: hold, land or rtl.
    #[arg(long, default_value = "hold")]
    offboard_loss: String,
    /// Fault at a simulated time, repeatable: T:NAME[=VALUE][/DURATION].
    /// Names: loss, loss-in, loss-out (=P), latency (=S), acks (=P), ack-delay (=S),
    /// deny-arm, drain (=FACTOR), battery (=FRACTION), blackout (/S), reboot (/S),
    /// position (/S), sensor (/S), takeover. Example: --fault-at 30:blackout/5
    #[arg(long = "fault-at", value_name = "T:NAME")]
    faults: Vec<String>,
    /// Write the ground-truth track as JSON lines here on exit.
    #[arg(long, value_name = "FILE")]
    track: Option<PathBuf>,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration_s: Option<f64>,
}

fn config(a: &Args) -> Result<SitlConfig> {
    let autopilot = Autopilot::parse(&a.autopilot)
        .with_context(|| format!("invalid value for `--autopilot`: {:?} (px4 or ardupilot)", a.autopilot))?;
    let endpoints = a.mavlink.iter().map(|s| s.parse::<EndpointSpec>()).collect::<Result<Vec<_>, _>>()?;
    let faults = a.faults.iter().map(|s| ScheduledFault::parse(s)).collect::<Result<Vec<_>, _>>()?;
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
    let defaults = PlumeConfig::default();
    let (source_north_m, source_east_m) = match &a.source_ned {
        Some(s) => (s[0], s[1]),
        None => (defaults.source_north_m, defaults.source_east_m),
    };
    Ok(SitlConfig {
        autopilot,
        endpoints,
        speedup: a.speedup,
        system_id: a.system_id,
        home,
        vehicle: VehicleParams::default(),
        plume: PlumeConfig {
            source_north_m,
            source_east_m,
            flux: a.flux,
            wind_from_deg: a.wind_from_deg,
            cell_m: a.cell_m,
            wind_speed: a.plume_v,
            diffusivity: a.plume_d,
            wind_offset_deg: a.wind_offset_deg,
            zero_probability: a.zero_probability,
            ..defaults
        },
        sensor: SensorConfig {
            enabled: !a.no_sensor,
            name: a.sensor_name.clone(),
            component_id: a.sensor_component,
            interval_s: a.sample_s,
            pty: a.sensor_pty,
        },
        battery: BatteryConfig { capacity_s: a.battery_s, ..BatteryConfig::default() },
        ekf_ready_s: a.ekf_ready_s,
        offboard_loss_mode,
        wind_speed_m_s: a.wind_speed_m_s,
        seed: a.seed,
        faults,
        ..SitlConfig::default()
    })
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cfg = config(&args)?;
    let speedup = cfg.speedup;
    let handle = plumepilot_sitl::start(cfg.clone()).await?;
    // One line per endpoint on stdout, so scripts can find ports chosen with :0.
    let mut stdout = std::io::stdout();
    for (i, spec) in cfg.endpoints.iter().enumerate() {
        if let Some(addr) = handle.local_addr(i) {
            let kind = match spec {
                EndpointSpec::UdpOut(_) => "udpout",
                EndpointSpec::UdpIn(_) => "udpin",
                EndpointSpec::TcpIn(_) => "tcpin",
            };
            writeln!(stdout, "endpoint {kind} {addr}")?;
        }
    }
    if let Some(path) = handle.sensor_pty() {
        writeln!(stdout, "sensor-pty {}", path.display())?;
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
    let track = handle.shutdown().await;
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
