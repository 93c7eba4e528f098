//! The vehicle as the mission sees it: typed commands matched to their
//! COMMAND_ACK with timeouts and retries, flight modes per flavour, and the
//! latest telemetry.
//!
//! Times are vehicle seconds; with a `time_scale` above 1 (the simulated
//! survey) they pass faster than wall time.

use crate::link::{AckResult, CommandKind, Flavor, Inbound, Landed, Link, Outbound};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tokio::time::Instant;

/// The flight modes the daemon distinguishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FlightMode {
    /// Following the companion: PX4 OFFBOARD, ArduPilot GUIDED.
    External,
    /// Holding: PX4 AUTO.LOITER, ArduPilot LOITER.
    Hold,
    /// Landing.
    Land,
    /// Returning to launch.
    Rtl,
    /// PX4 AUTO.TAKEOFF.
    Takeoff,
    /// A pilot mode: PX4 POSCTL/ALTCTL/MANUAL, ArduPilot STABILIZE/ALT_HOLD/POSHOLD.
    Pilot,
    /// Anything else (custom_mode word).
    Other(u32),
}

impl FlightMode {
    /// Decodes a heartbeat's `custom_mode`.
    pub fn decode(flavor: Flavor, custom_mode: u32) -> Self {
        match flavor {
            Flavor::Px4 => match ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF) {
                (6, _) => FlightMode::External,
                (4, 3) => FlightMode::Hold,
                (4, 6) => FlightMode::Land,
                (4, 5) => FlightMode::Rtl,
                (4, 2) => FlightMode::Takeoff,
                (1..=3, _) => FlightMode::Pilot,
                _ => FlightMode::Other(custom_mode),
            },
            Flavor::Ardupilot => match custom_mode {
                4 => FlightMode::External,
                5 => FlightMode::Hold,
                9 => FlightMode::Land,
                6 => FlightMode::Rtl,
                0 | 2 | 16 => FlightMode::Pilot,
                other => FlightMode::Other(other),
            },
            Flavor::Other => FlightMode::Other(custom_mode),
        }
    }

    /// DO_SET_MODE `param1..param3` for this mode.
    pub fn set_mode_params(self, flavor: Flavor) -> Option<[f32; 3]> {
        let custom = 1.0; // MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        match flavor {
            Flavor::Px4 => match self {
                FlightMode::External => Some([custom, 6.0, 0.0]),
                FlightMode::Hold => Some([custom, 4.0, 3.0]),
                FlightMode::Land => Some([custom, 4.0, 6.0]),
                FlightMode::Rtl => Some([custom, 4.0, 5.0]),
                FlightMode::Takeoff => Some([custom, 4.0, 2.0]),
                FlightMode::Pilot => Some([custom, 3.0, 0.0]),
                FlightMode::Other(_) => None,
            },
            Flavor::Ardupilot => match self {
                FlightMode::External => Some([custom, 4.0, 0.0]),
                FlightMode::Hold => Some([custom, 5.0, 0.0]),
                FlightMode::Land => Some([custom, 9.0, 0.0]),
                FlightMode::Rtl => Some([custom, 6.0, 0.0]),
                FlightMode::Pilot => Some([custom, 0.0, 0.0]),
                FlightMode::Takeoff | FlightMode::Other(_) => None,
            },
            Flavor::Other => None,
        }
    }
}

/// The typed result of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CommandOutcome {
    /// Accepted.
    Accepted,
    /// Temporarily rejected (retry later).
    TemporarilyRejected,
    /// Denied.
    Denied,
    /// Not supported by the autopilot.
    Unsupported,
    /// Failed.
    Failed,
    /// No ACK after every retry.
    TimedOut,
    /// The mode has no number in this flavour, or the link is closed.
    NotSent,
}

impl CommandOutcome {
    /// Accepted.
    pub fn ok(self) -> bool {
        self == CommandOutcome::Accepted
    }
}

/// The latest telemetry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    /// Flavour from the heartbeat.
    pub flavor: Option<Flavor>,
    /// Decoded flight mode.
    pub mode: Option<FlightMode>,
    /// Armed.
    pub armed: bool,
    /// Last autopilot heartbeat.
    pub heartbeat_at: Option<Instant>,
    /// Last message of any kind from the autopilot (the link watchdog's clock).
    pub heard_at: Option<Instant>,
    /// Local position, NED metres, and when.
    pub pos_m: Option<([f64; 3], Instant)>,
    /// Local velocity, NED m/s.
    pub vel_m_s: [f64; 3],
    /// Latitude and longitude of the vehicle, degrees, when known.
    pub global_deg: Option<(f64, f64, [f64; 3])>,
    /// Battery remaining, percent.
    pub battery_pct: Option<f64>,
    /// Battery voltage, volts.
    pub battery_v: Option<f64>,
    /// Landed state.
    pub landed: Landed,
    /// The autopilot's pre-arm checks pass (SYS_STATUS); None if unreported.
    pub prearm_ok: Option<bool>,
    /// The autopilot's latest wind estimate: where it blows from (degrees),
    /// its speed (m/s), and when it came.
    pub wind: Option<(f64, f64, Instant)>,
    /// COMMAND_ACKs for a command that was not waiting for one (a stray
    /// or duplicate ACK), ignored.
    pub stray_acks: u64,
}

impl Telemetry {
    /// Whether the autopilot says it can arm: its pre-arm bit where it
    /// reports one; PX4, which sets the bit only once its checks pass, is not
    /// armable without it; others that report nothing are taken as armable.
    pub fn armable(&self) -> bool {
        match (self.flavor, self.prearm_ok) {
            (_, Some(ok)) => ok,
            (Some(Flavor::Px4), None) => false,
            (_, None) => true,
        }
    }
}

impl Default for Telemetry {
    fn default() -> Self {
        Telemetry {
            flavor: None,
            mode: None,
            armed: false,
            heartbeat_at: None,
            heard_at: None,
            pos_m: None,
            vel_m_s: [0.0; 3],
            global_deg: None,
            battery_pct: None,
            battery_v: None,
            landed: Landed::Undefined,
            prearm_ok: None,
            wind: None,
            stray_acks: 0,
        }
    }
}

/// Commands and telemetry over a link.
#[derive(Clone)]
pub struct Vehicle {
    link: Arc<Link>,
    telemetry: watch::Receiver<Telemetry>,
    time_scale: f64,
    /// Commands waiting for their ACK, by kind.
    pending: Arc<Pending>,
}

/// Commands waiting for their ACK, by [`CommandKind`]: how many wait, and
/// when the last one finished (its own ACK reaches the telemetry task a
/// moment later, and is not stray).
#[derive(Default)]
struct Pending(std::sync::Mutex<[(u32, Option<Instant>); CommandKind::COUNT]>);

impl Pending {
    fn slots(&self) -> std::sync::MutexGuard<'_, [(u32, Option<Instant>); CommandKind::COUNT]> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether an ACK for `c` now answers nothing: none waits, and none
    /// finished within the last `grace`.
    fn stray(&self, c: CommandKind, grace: Duration) -> bool {
        let (n, done) = self.slots()[c as usize];
        n == 0 && done.is_none_or(|d| d.elapsed() > grace)
    }
}

/// One command waiting for its ACK, for as long as this lives.
struct Waiting<'a>(&'a Pending, CommandKind);

impl<'a> Waiting<'a> {
    fn new(p: &'a Pending, c: CommandKind) -> Self {
        p.slots()[c as usize].0 += 1;
        Waiting(p, c)
    }
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        let slot = &mut self.0.slots()[self.1 as usize];
        slot.0 = slot.0.saturating_sub(1);
        slot.1 = Some(Instant::now());
    }
}

impl Vehicle {
    /// Starts tracking telemetry on `link`.
    pub fn new(link: Arc<Link>, time_scale: f64) -> Self {
        let (tx, rx) = watch::channel(Telemetry::default());
        let mut inbound = link.subscribe();
        let pending = Arc::new(Pending::default());
        let waiting = pending.clone();
        // An ACK within a vehicle second of its command's end is its own.
        let grace = Duration::from_secs_f64(1.0 / time_scale.max(1e-6));
        tokio::spawn(async move {
            loop {
                let msg = match inbound.recv().await {
                    Ok(m) => m,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                };
                if let Inbound::CommandAck { command, .. } = msg
                    && waiting.stray(command, grace)
                {
                    tx.send_modify(|t| t.stray_acks += 1);
                }
                tx.send_modify(|t| t.apply(msg));
                if tx.is_closed() {
                    break;
                }
            }
        });
        Vehicle { link, telemetry: rx, time_scale, pending }
    }

    /// The link.
    pub fn link(&self) -> &Arc<Link> {
        &self.link
    }

    /// Wall duration of `s` vehicle seconds.
    pub fn wall(&self, s: f64) -> Duration {
        Duration::from_secs_f64((s / self.time_scale).max(0.0))
    }

    /// Vehicle seconds since `t`.
    pub fn since_s(&self, t: Instant) -> f64 {
        t.elapsed().as_secs_f64() * self.time_scale
    }

    /// The latest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        *self.telemetry.borrow()
    }

    /// A receiver of telemetry updates.
    pub fn watch(&self) -> watch::Receiver<Telemetry> {
        self.telemetry.clone()
    }

    /// Sends a command and waits for its ACK, resending with `confirmation`
    /// incremented after each `ack_timeout_s` (vehicle seconds) of silence.
    pub async fn command(
        &self,
        command: CommandKind,
        params: [f32; 7],
        tries: u8,
        ack_timeout_s: f64,
    ) -> CommandOutcome {
        let mut acks = self.link.subscribe();
        let _waiting = Waiting::new(&self.pending, command);
        for confirmation in 0..tries.max(1) {
            if !self.link.send(Outbound::Command { command, params, confirmation }).await {
                return CommandOutcome::NotSent;
            }
            let wait = tokio::time::timeout(self.wall(ack_timeout_s), async {
                loop {
                    match acks.recv().await {
                        Ok(Inbound::CommandAck { command: c, result }) if c == command => {
                            return Some(result);
                        }
                        Ok(_) | Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => return None,
                    }
                }
            })
            .await;
            match wait {
                Ok(Some(AckResult::InProgress)) | Err(_) => continue,
                Ok(Some(r)) => {
                    return match r {
                        AckResult::Accepted => CommandOutcome::Accepted,
                        AckResult::TemporarilyRejected => CommandOutcome::TemporarilyRejected,
                        AckResult::Denied => CommandOutcome::Denied,
                        AckResult::Unsupported => CommandOutcome::Unsupported,
                        AckResult::Failed | AckResult::Other | AckResult::InProgress => {
                            CommandOutcome::Failed
                        }
                    };
                }
                Ok(None) => return CommandOutcome::NotSent,
            }
        }
        CommandOutcome::TimedOut
    }

    /// Standard command: 6 tries of 1.5 s (enough for 40% loss each way).
    async fn cmd(&self, command: CommandKind, params: [f32; 7]) -> CommandOutcome {
        self.command(command, params, 6, 1.5).await
    }

    /// Puts the vehicle in `mode` (RTL and LAND through their NAV commands)
    /// and confirms it from the heartbeat; up to `attempts` rounds.
    pub async fn ensure_mode(&self, mode: FlightMode, attempts: usize) -> CommandOutcome {
        let mut last = CommandOutcome::NotSent;
        for _ in 0..attempts.max(1) {
            if self.telemetry().mode == Some(mode) {
                return CommandOutcome::Accepted;
            }
            last = match mode {
                FlightMode::Rtl => self.return_to_launch().await,
                FlightMode::Land => self.land().await,
                _ => self.set_mode(mode).await,
            };
            if last.ok() && self.wait_until(3.0, |t| t.mode == Some(mode)).await {
                return CommandOutcome::Accepted;
            }
        }
        if last.ok() { CommandOutcome::TimedOut } else { last }
    }

    /// DO_SET_MODE.
    pub async fn set_mode(&self, mode: FlightMode) -> CommandOutcome {
        let Some(flavor) = self.telemetry().flavor else { return CommandOutcome::NotSent };
        let Some(p) = mode.set_mode_params(flavor) else { return CommandOutcome::NotSent };
        self.cmd(CommandKind::SetMode, [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0]).await
    }

    /// Arms.
    pub async fn arm(&self) -> CommandOutcome {
        self.cmd(CommandKind::ArmDisarm, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await
    }

    /// NAV_TAKEOFF to `alt_m` above home (ArduPilot: relative in param7).
    pub async fn takeoff(&self, alt_m: f64) -> CommandOutcome {
        self.cmd(CommandKind::Takeoff, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, alt_m as f32]).await
    }

    /// NAV_LAND here.
    pub async fn land(&self) -> CommandOutcome {
        self.cmd(CommandKind::Land, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN]).await
    }

    /// NAV_RETURN_TO_LAUNCH.
    pub async fn return_to_launch(&self) -> CommandOutcome {
        self.cmd(CommandKind::ReturnToLaunch, [0.0; 7]).await
    }

    /// SET_MESSAGE_INTERVAL for message `id` at `hz`.
    pub async fn set_message_rate(&self, id: u32, hz: f64) -> CommandOutcome {
        let us = (1e6 / hz) as f32;
        self.command(CommandKind::SetMessageInterval, [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0], 2, 1.0).await
    }

    /// SET_MESSAGE_INTERVAL for each `(id, hz)`; a refusal is logged.
    pub async fn request_streams(&self, rates: &[(u32, f64)]) {
        for &(id, hz) in rates {
            let r = self.set_message_rate(id, hz).await;
            if !r.ok() {
                tracing::warn!(id, ?r, "message rate not set");
            }
        }
    }

    /// Asks for `rates` again whenever the autopilot is heard but its local
    /// position has not arrived for 2 vehicle seconds (an autopilot that
    /// rebooted, or a port whose rates were reset), at most every 3 s (every
    /// 10 s while no position has ever come), until `cancel` or the link
    /// closes.
    pub fn keep_streams(
        &self,
        rates: &'static [(u32, f64)],
        cancel: tokio_util::sync::CancellationToken,
    ) -> tokio::task::JoinHandle<()> {
        let v = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(v.wall(1.0));
            let mut asked_at = Instant::now();
            loop {
                tokio::select! {
                    _ = cancel.cancelled() => return,
                    _ = tick.tick() => {}
                }
                let t = v.telemetry();
                let heard = t.heartbeat_at.is_some_and(|h| v.since_s(h) < 2.0);
                // Before the EKF has a position ArduPilot sends none however
                // often it is asked: then ask only every 10 s.
                let (stale, every_s) = match t.pos_m {
                    Some((_, at)) => (v.since_s(at) > 2.0, 3.0),
                    None => (true, 10.0),
                };
                if heard && stale && v.since_s(asked_at) > every_s {
                    tracing::info!("no fresh position from the autopilot; asking for its streams again");
                    asked_at = Instant::now();
                    v.request_streams(rates).await;
                }
            }
        })
    }

    /// Waits until `pred` holds on the telemetry, for at most `limit_s`
    /// vehicle seconds; returns whether it did.
    pub async fn wait_until(&self, limit_s: f64, mut pred: impl FnMut(&Telemetry) -> bool) -> bool {
        let mut rx = self.telemetry.clone();
        tokio::time::timeout(self.wall(limit_s), async {
            loop {
                if pred(&rx.borrow_and_update()) {
                    return true;
                }
                if rx.changed().await.is_err() {
                    return false;
                }
            }
        })
        .await
        .unwrap_or(false)
    }
}

impl Telemetry {
    /// Takes in one message from the autopilot.
    pub fn apply(&mut self, msg: Inbound) {
        let t = self;
        let now = Instant::now();
        if !matches!(msg, Inbound::NamedValue { .. }) {
            t.heard_at = Some(now);
        }
        match msg {
            Inbound::Heartbeat { flavor, custom_mode, armed, .. } => {
                t.flavor = Some(flavor);
                t.mode = Some(FlightMode::decode(flavor, custom_mode));
                t.armed = armed;
                t.heartbeat_at = Some(now);
            }
            Inbound::LocalPosition { pos_m, vel_m_s } => {
                t.pos_m = Some((pos_m, now));
                t.vel_m_s = vel_m_s;
            }
            Inbound::GlobalPosition { lat_deg, lon_deg, .. } => {
                if let Some((p, _)) = t.pos_m {
                    t.global_deg = Some((lat_deg, lon_deg, p));
                }
            }
            Inbound::Battery { battery, prearm_ok } => {
                // A refused battery sample leaves the last good one in place.
                if let Some(b) = battery {
                    t.battery_v = b.voltage_v;
                    t.battery_pct = b.remaining_pct;
                }
                t.prearm_ok = prearm_ok;
            }
            Inbound::Landed(l) => t.landed = l,
            Inbound::Wind { from_deg, speed_m_s } => t.wind = Some((from_deg, speed_m_s, now)),
            Inbound::CommandAck { .. } | Inbound::NamedValue { .. } | Inbound::StatusText { .. } => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_per_flavor() {
        for flavor in [Flavor::Px4, Flavor::Ardupilot] {
            for mode in
                [FlightMode::External, FlightMode::Hold, FlightMode::Land, FlightMode::Rtl, FlightMode::Pilot]
            {
                let p = mode.set_mode_params(flavor).unwrap();
                let custom = match flavor {
                    Flavor::Px4 => ((p[1] as u32) << 16) | ((p[2] as u32) << 24),
                    _ => p[1] as u32,
                };
                assert_eq!(FlightMode::decode(flavor, custom), mode, "{flavor:?} {mode:?}");
            }
        }
        assert_eq!(FlightMode::decode(Flavor::Px4, 6 << 16), FlightMode::External);
        assert_eq!(FlightMode::decode(Flavor::Ardupilot, 3), FlightMode::Other(3));
    }
}
