//! The autopilot link: endpoint strings, typed messages in and out, and the
//! tasks that own the connection.
//!
//! One reader task owns receiving, one writer task owns sending: sequence
//! numbers, the 1 Hz HEARTBEAT as an onboard controller (component 191), and
//! the re-streaming of the current position setpoint (PX4 leaves OFFBOARD
//! below 2 Hz). The setpoint stream is tied to a planner-health deadline that
//! the mission refreshes: if the mission hangs, the stream stops and PX4's own
//! offboard failsafe takes over. A link that fails (TCP reset, serial error)
//! is reopened; a quiet link is detected by the heartbeat age, never by
//! trusting `recv()`.
//!
//! Only [`mavlink_io`] imports the `mavlink` crate; the rest of the daemon
//! sees [`Inbound`] and [`Outbound`].

pub mod mavlink_io;
pub mod sanity;
pub mod seq;

use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::PathBuf;
use tokio::time::Instant;

/// A connection string as MAVLink tools write them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Endpoint {
    /// `serial:PATH:BAUD`; the baud is after the last colon, so paths with
    /// colons work (or give `serial_path` and `baud` in the config).
    Serial {
        /// Device path.
        path: PathBuf,
        /// Baud rate.
        baud: u32,
    },
    /// `udpin:HOST:PORT`: listen; answer the last peer heard.
    UdpIn(SocketAddr),
    /// `udpout:HOST:PORT`: send to this address first.
    UdpOut(SocketAddr),
    /// `tcpout:HOST:PORT`: connect to a TCP server.
    TcpOut(SocketAddr),
}

/// A connection string that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "invalid endpoint {0:?}: use serial:PATH:BAUD, udpin:HOST:PORT, udpout:HOST:PORT or tcpout:HOST:PORT"
)]
pub struct EndpointError(pub String);

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || EndpointError(s.to_string());
        let (kind, rest) = s.split_once(':').ok_or_else(err)?;
        let addr = || rest.parse::<SocketAddr>().map_err(|_| err());
        match kind {
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(err)?;
                let baud: u32 = baud.parse().map_err(|_| err())?;
                if path.is_empty() || baud == 0 {
                    return Err(err());
                }
                Ok(Endpoint::Serial { path: PathBuf::from(path), baud })
            }
            "udpin" => Ok(Endpoint::UdpIn(addr()?)),
            "udpout" => Ok(Endpoint::UdpOut(addr()?)),
            "tcpout" | "tcp" => Ok(Endpoint::TcpOut(addr()?)),
            _ => Err(err()),
        }
    }
}

impl TryFrom<String> for Endpoint {
    type Error = EndpointError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Endpoint> for String {
    fn from(e: Endpoint) -> String {
        e.to_string()
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::Serial { path, baud } => write!(f, "serial:{}:{baud}", path.display()),
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
            Endpoint::TcpOut(a) => write!(f, "tcpout:{a}"),
        }
    }
}

/// The flight stack behind a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Flavor {
    /// PX4.
    Px4,
    /// ArduPilot.
    Ardupilot,
    /// Anything else (the daemon refuses to fly it).
    Other,
}

/// Landed state from EXTENDED_SYS_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Landed {
    /// Unknown.
    Undefined,
    /// On the ground.
    OnGround,
    /// Flying.
    InAir,
    /// Taking off.
    Takeoff,
    /// Landing.
    Landing,
}

/// Result of a COMMAND_ACK.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AckResult {
    /// Executed.
    Accepted,
    /// Cannot now; retrying later may work.
    TemporarilyRejected,
    /// Refused.
    Denied,
    /// Not supported.
    Unsupported,
    /// Tried and failed.
    Failed,
    /// Still running.
    InProgress,
    /// Cancelled or another result.
    Other,
}

/// The commands the daemon sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CommandKind {
    /// MAV_CMD_COMPONENT_ARM_DISARM.
    ArmDisarm,
    /// MAV_CMD_DO_SET_MODE.
    SetMode,
    /// MAV_CMD_NAV_TAKEOFF.
    Takeoff,
    /// MAV_CMD_NAV_LAND.
    Land,
    /// MAV_CMD_NAV_RETURN_TO_LAUNCH.
    ReturnToLaunch,
    /// MAV_CMD_SET_MESSAGE_INTERVAL.
    SetMessageInterval,
    /// MAV_CMD_REQUEST_MESSAGE.
    RequestMessage,
}

impl CommandKind {
    /// How many kinds there are.
    pub const COUNT: usize = 7;
}

/// A message from the vehicle side, already decoded.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// HEARTBEAT of a flight controller.
    Heartbeat {
        /// Sender system.
        system_id: u8,
        /// Sender component.
        component_id: u8,
        /// Flight stack.
        flavor: Flavor,
        /// `custom_mode` word.
        custom_mode: u32,
        /// Armed bit.
        armed: bool,
    },
    /// LOCAL_POSITION_NED.
    LocalPosition {
        /// Position, NED metres.
        pos_m: [f64; 3],
        /// Velocity, NED m/s.
        vel_m_s: [f64; 3],
    },
    /// GLOBAL_POSITION_INT.
    GlobalPosition {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Altitude above mean sea level, metres.
        alt_amsl_m: f64,
    },
    /// SYS_STATUS: the battery and the pre-arm checks.
    Battery {
        /// The battery, None when SYS_STATUS reports nothing usable about
        /// it (unknown, or refused by [`sanity::check`]).
        battery: Option<BatteryState>,
        /// Whether the autopilot's pre-arm checks pass (the PREARM_CHECK
        /// health bit); None when not reported as present and not healthy
        /// (PX4 reports nothing until they pass).
        prearm_ok: Option<bool>,
    },
    /// EXTENDED_SYS_STATE.
    Landed(Landed),
    /// The autopilot's wind estimate (ArduPilot WIND, PX4 WIND_COV).
    Wind {
        /// Where the wind blows from, degrees clockwise from north.
        from_deg: f64,
        /// Horizontal speed, m/s.
        speed_m_s: f64,
    },
    /// COMMAND_ACK addressed to us.
    CommandAck {
        /// Which command.
        command: CommandKind,
        /// Result.
        result: AckResult,
    },
    /// NAMED_VALUE_INT or NAMED_VALUE_FLOAT (a gas sensor reading, say).
    NamedValue {
        /// Sender system.
        system_id: u8,
        /// Sender component.
        component_id: u8,
        /// Name, trailing NULs removed.
        name: String,
        /// Value.
        value: f64,
        /// Sender's `time_boot_ms`.
        time_boot_ms: u32,
    },
    /// STATUSTEXT.
    StatusText {
        /// MAV_SEVERITY, 0 (emergency) to 7 (debug).
        severity: u8,
        /// Text.
        text: String,
    },
}

/// The battery as SYS_STATUS reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryState {
    /// Voltage, volts (None if unknown).
    pub voltage_v: Option<f64>,
    /// Remaining charge, percent (None if unknown).
    pub remaining_pct: Option<f64>,
}

/// A message the daemon sends (besides heartbeats and setpoints, which the
/// writer produces itself).
#[derive(Debug, Clone)]
pub enum Outbound {
    /// COMMAND_LONG to the vehicle.
    Command {
        /// Which command.
        command: CommandKind,
        /// param1..param7.
        params: [f32; 7],
        /// Resend counter.
        confirmation: u8,
    },
    /// STATUSTEXT to ground stations.
    StatusText {
        /// MAV_SEVERITY.
        severity: u8,
        /// Text, at most 50 characters.
        text: String,
    },
    /// NAMED_VALUE_FLOAT telemetry.
    NamedFloat {
        /// At most 10 characters.
        name: String,
        /// Value.
        value: f32,
    },
    /// A frame already encoded elsewhere, sent unchanged (relaying).
    Raw(std::sync::Arc<Vec<u8>>),
    /// A broadcast TUNNEL (385) with a private `payload_type` (rust-mavlink
    /// cannot encode one), framed by the link with its own sequence and
    /// signing.
    Tunnel {
        /// `payload_type` (32768 and above: private).
        payload_type: u16,
        /// At most 128 bytes.
        payload: std::sync::Arc<Vec<u8>>,
    },
    /// Notified once every message queued before it has been written.
    Flush(std::sync::Arc<tokio::sync::Notify>),
}

/// A position setpoint in LOCAL_NED, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// North, metres.
    pub north_m: f32,
    /// East, metres.
    pub east_m: f32,
    /// Down, metres (negative above home).
    pub down_m: f32,
}

/// What the writer streams, and until when the planner vouches for it.
#[derive(Debug, Clone, Copy)]
pub struct SetpointStream {
    /// The setpoint; `None` streams nothing.
    pub setpoint: Option<Setpoint>,
    /// Streaming stops after this instant unless the planner refreshes it.
    pub healthy_until: Instant,
}

/// Link settings.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Where the autopilot is.
    pub endpoint: Endpoint,
    /// Our component id (191, MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// Target system until the autopilot's heartbeat tells us.
    pub default_system_id: u8,
    /// Only this system's autopilot is ours (a fleet on a routed network);
    /// `None`: the first autopilot heard. Either way the link keeps to the
    /// vehicle it chose and ignores every other autopilot's heartbeat and
    /// state.
    pub vehicle_system_id: Option<u8>,
    /// Setpoint stream rate, Hz of vehicle time.
    pub setpoint_hz: f64,
    /// Vehicle seconds per wall second (1 on a real vehicle).
    pub time_scale: f64,
    /// MAVLink 2 signing: sign what we send, verify what we receive.
    pub signing: Option<Signing>,
    /// A `tcpout:` server that refuses or does not answer yet (an autopilot
    /// or SITL still booting) is retried every second for this long, wall
    /// seconds; other endpoints must open at once.
    pub connect_timeout_s: f64,
}

/// A MAVLink 2 signing key and policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signing {
    /// The 32-byte secret key.
    pub key: [u8; 32],
    /// Our link id in the signature.
    pub link_id: u8,
    /// Accept unsigned frames from the autopilot too.
    pub allow_unsigned: bool,
}

/// The link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Opening the endpoint failed.
    #[error("cannot open {endpoint}: {source}")]
    Open {
        /// The endpoint.
        endpoint: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Shut down while still connecting.
    #[error("shut down while connecting to {0}")]
    Cancelled(String),
}

/// What the link knows about the other side.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkStatus {
    /// When the last autopilot heartbeat arrived.
    pub last_heartbeat: Option<Instant>,
    /// The autopilot's system and component ids and flavour.
    pub vehicle: Option<(u8, u8, Flavor)>,
    /// Frames that failed to decode (CRC, unknown message), for diagnostics.
    pub bad_frames: u64,
    /// Times the transport was reopened.
    pub reconnects: u64,
    /// Heartbeats of autopilots other than ours, ignored.
    pub foreign_heartbeats: u64,
    /// The last of those: system id, component id, flavour.
    pub last_foreign: Option<(u8, u8, Flavor)>,
    /// UDP datagrams that held no valid frame (noise, a frame cut short or
    /// with a broken CRC); on a stream transport such bytes are skipped
    /// uncounted.
    pub junk_datagrams: u64,
    /// Telemetry refused by [`sanity::check`], by kind.
    pub refused: sanity::TelemetryRefusals,
    /// The latest refused sample of each kind ([`sanity::TelemetryKind`] order).
    pub last_refused: [Option<sanity::BadTelemetry>; 4],
    /// Fraction of the vehicle's frames lost recently, from the gaps in
    /// their sequence numbers ([`seq::LossMeter`]).
    pub loss_fraction: f64,
}

pub use mavlink_io::{Link, open};
