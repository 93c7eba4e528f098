//! The only module that imports `mavlink`: transports, framing, and the
//! conversions between MAVLink messages and the daemon's typed messages.
//!
//! Errors are classified as rust-mavlink cannot do for us: a datagram that
//! does not decode is counted and skipped (transient); a UDP send error is
//! transient; an EOF or I/O error on a TCP or serial stream is fatal for that
//! connection, and the supervisor reopens it after a back-off.

use super::seq::LossMeter;
use super::{Endpoint, Inbound, LinkConfig, LinkError, LinkStatus, Outbound, Setpoint, SetpointStream};
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavFrame, MavMessage, NAMED_VALUE_FLOAT_DATA, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA, STATUSTEXT_DATA,
};
use mavlink::{MavHeader, MavlinkVersion};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

mod convert;
mod datagram;
pub mod tunnel;
use convert::{heartbeat, severity_from, to_inbound, to_mav_cmd};
pub use datagram::{Frames, decode_datagram, frames};

/// A running link: typed messages in and out.
pub struct Link {
    inbound: broadcast::Sender<Inbound>,
    raw: broadcast::Sender<Arc<Vec<u8>>>,
    tunnel: broadcast::Sender<Arc<Vec<u8>>>,
    outbound: mpsc::Sender<Outbound>,
    setpoint: watch::Sender<SetpointStream>,
    status: watch::Receiver<LinkStatus>,
    cancel: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl Link {
    /// A receiver of everything that arrives from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Inbound> {
        self.inbound.subscribe()
    }

    /// A receiver of every frame that arrives, re-encoded with its original
    /// header (for relaying to a ground station).
    pub fn subscribe_raw(&self) -> broadcast::Receiver<Arc<Vec<u8>>> {
        self.raw.subscribe()
    }

    /// A receiver of every MAVLink 2 TUNNEL frame that arrives, exactly as
    /// it arrived (signature included), for [`tunnel::TunnelVerifier`].
    pub fn subscribe_tunnel(&self) -> broadcast::Receiver<Arc<Vec<u8>>> {
        self.tunnel.subscribe()
    }

    /// Waits until every message queued so far has been written (at most
    /// `limit`); false if the link closed or the limit passed.
    pub async fn flush(&self, limit: Duration) -> bool {
        let done = Arc::new(tokio::sync::Notify::new());
        if !self.send(Outbound::Flush(done.clone())).await {
            return false;
        }
        tokio::time::timeout(limit, done.notified()).await.is_ok()
    }

    /// Queues a message; false if the link is closed.
    pub async fn send(&self, msg: Outbound) -> bool {
        self.outbound.send(msg).await.is_ok()
    }

    /// Sets the streamed setpoint (or none) and vouches for it `healthy_for`.
    pub fn set_setpoint(&self, setpoint: Option<Setpoint>, healthy_for: Duration) {
        self.setpoint.send_replace(SetpointStream { setpoint, healthy_until: Instant::now() + healthy_for });
    }

    /// Extends the planner-health deadline of the current setpoint.
    pub fn refresh_health(&self, healthy_for: Duration) {
        self.setpoint.send_modify(|s| s.healthy_until = Instant::now() + healthy_for);
    }

    /// The current setpoint.
    pub fn setpoint(&self) -> Option<Setpoint> {
        self.setpoint.borrow().setpoint
    }

    /// What the link knows now.
    pub fn status(&self) -> LinkStatus {
        *self.status.borrow()
    }

    /// A receiver of status changes.
    pub fn status_watch(&self) -> watch::Receiver<LinkStatus> {
        self.status.clone()
    }

    /// Stops the link's tasks and waits for them.
    pub async fn close(mut self) {
        self.cancel.cancel();
        let _ = (&mut self.task).await;
    }
}

impl Drop for Link {
    /// A dropped link stops its tasks (without waiting for them).
    fn drop(&mut self) {
        self.cancel.cancel();
    }
}

enum Io {
    Udp { sock: Arc<UdpSocket>, peer: watch::Sender<Option<SocketAddr>> },
    Stream { read: Box<dyn AsyncRead + Unpin + Send>, write: Box<dyn AsyncWrite + Unpin + Send> },
}

async fn open_io(endpoint: &Endpoint) -> std::io::Result<Io> {
    match endpoint {
        Endpoint::UdpIn(addr) => {
            let sock = Arc::new(UdpSocket::bind(addr).await?);
            Ok(Io::Udp { sock, peer: watch::channel(None).0 })
        }
        Endpoint::UdpOut(addr) => {
            let bind = if addr.ip().is_loopback() { "127.0.0.1:0" } else { "0.0.0.0:0" };
            let sock = Arc::new(UdpSocket::bind(bind).await?);
            Ok(Io::Udp { sock, peer: watch::channel(Some(*addr)).0 })
        }
        Endpoint::TcpOut(addr) => {
            let stream = tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(addr))
                .await
                .map_err(|_| std::io::Error::new(std::io::ErrorKind::TimedOut, "connect timed out"))??;
            stream.set_nodelay(true)?;
            let (r, w) = stream.into_split();
            Ok(Io::Stream { read: Box::new(r), write: Box::new(w) })
        }
        Endpoint::Serial { path, baud } => {
            use tokio_serial::SerialPortBuilderExt;
            let port = tokio_serial::new(path.to_string_lossy(), *baud)
                .open_native_async()
                .map_err(std::io::Error::other)?;
            let (r, w) = tokio::io::split(port);
            Ok(Io::Stream { read: Box::new(r), write: Box::new(w) })
        }
    }
}

/// The first open: a `tcpout:` server that is not listening yet is retried
/// every second until `connect_timeout_s` (as MAVProxy and MAVSDK do), with
/// a log line per attempt; anything else must open at once.
async fn open_first(cfg: &LinkConfig) -> std::io::Result<Io> {
    let deadline = Instant::now() + Duration::from_secs_f64(cfg.connect_timeout_s.max(0.0));
    let mut attempt = 0u32;
    loop {
        attempt += 1;
        match open_io(&cfg.endpoint).await {
            Ok(io) => {
                if attempt > 1 {
                    tracing::info!(endpoint = %cfg.endpoint, attempt, "connected");
                }
                return Ok(io);
            }
            Err(e) if matches!(cfg.endpoint, Endpoint::TcpOut(_)) && Instant::now() < deadline => {
                let left_s = deadline.saturating_duration_since(Instant::now()).as_secs_f64();
                tracing::info!(
                    endpoint = %cfg.endpoint,
                    error = %e,
                    attempt,
                    left_s = left_s.round(),
                    "autopilot not reachable yet; retrying every second"
                );
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(e) => return Err(e),
        }
    }
}

/// Opens the endpoint and starts the link's tasks. The first open must
/// succeed (a wrong serial path is an error at start-up; a `tcpout:` server
/// gets `connect_timeout_s` to appear); later failures are retried every
/// second until [`Link::close`].
pub async fn open(cfg: LinkConfig) -> Result<Link, LinkError> {
    let io = open_first(&cfg)
        .await
        .map_err(|source| LinkError::Open { endpoint: cfg.endpoint.to_string(), source })?;
    let (inbound, _) = broadcast::channel(1024);
    let (raw, _) = broadcast::channel(1024);
    let (tunnel, _) = broadcast::channel(1024);
    let (out_tx, out_rx) = mpsc::channel(256);
    let (sp_tx, sp_rx) = watch::channel(SetpointStream { setpoint: None, healthy_until: Instant::now() });
    let (status_tx, status_rx) = watch::channel(LinkStatus::default());
    let cancel = CancellationToken::new();
    let signing = cfg.signing.map(|s| {
        Arc::new(mavlink::SigningData::from_config(mavlink::SigningConfig::new(
            s.key,
            s.link_id,
            true,
            s.allow_unsigned,
        )))
    });
    let sup = Supervisor {
        cfg,
        signing,
        inbound: inbound.clone(),
        raw: raw.clone(),
        tunnel: tunnel.clone(),
        status: status_tx,
        setpoint: sp_rx,
        cancel: cancel.clone(),
    };
    let task = tokio::spawn(sup.run(io, out_rx));
    Ok(Link { inbound, raw, tunnel, outbound: out_tx, setpoint: sp_tx, status: status_rx, cancel, task })
}

struct Supervisor {
    cfg: LinkConfig,
    signing: Option<Arc<mavlink::SigningData>>,
    inbound: broadcast::Sender<Inbound>,
    raw: broadcast::Sender<Arc<Vec<u8>>>,
    tunnel: broadcast::Sender<Arc<Vec<u8>>>,
    status: watch::Sender<LinkStatus>,
    setpoint: watch::Receiver<SetpointStream>,
    cancel: CancellationToken,
}

impl Supervisor {
    async fn run(self, first: Io, mut out_rx: mpsc::Receiver<Outbound>) {
        let mut io = Some(first);
        let mut seq = 0u8;
        loop {
            if let Some(current) = io.take() {
                let why = self.serve(current, &mut out_rx, &mut seq).await;
                if self.cancel.is_cancelled() {
                    return;
                }
                tracing::warn!(endpoint = %self.cfg.endpoint, %why, "link failed; reopening");
            }
            tokio::select! {
                _ = self.cancel.cancelled() => return,
                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
            }
            match open_io(&self.cfg.endpoint).await {
                Ok(new) => {
                    self.status.send_modify(|s| s.reconnects += 1);
                    tracing::info!(endpoint = %self.cfg.endpoint, "link reopened");
                    io = Some(new);
                }
                Err(e) => tracing::debug!(endpoint = %self.cfg.endpoint, error = %e, "reopen failed"),
            }
        }
    }

    /// Serves one open connection until it fails fatally or the link closes.
    async fn serve(&self, io: Io, out_rx: &mut mpsc::Receiver<Outbound>, seq: &mut u8) -> String {
        match io {
            Io::Udp { sock, peer } => {
                let reader = self.read_udp(sock.clone(), &peer);
                let writer = self.write_loop(out_rx, seq, |bytes| {
                    let sock = sock.clone();
                    let to = *peer.borrow();
                    async move {
                        if let Some(to) = to {
                            // Datagram errors are transient: the next frame may go through.
                            if let Err(e) = sock.send_to(&bytes, to).await {
                                tracing::debug!(error = %e, "udp send failed");
                            }
                        }
                        Ok(())
                    }
                });
                tokio::select! {
                    _ = self.cancel.cancelled() => "closed".into(),
                    r = reader => r,
                    r = writer => r,
                }
            }
            Io::Stream { read, write } => {
                let write = Arc::new(tokio::sync::Mutex::new(write));
                let reader = self.read_stream(read);
                let writer = self.write_loop(out_rx, seq, |bytes| {
                    let write = write.clone();
                    async move { write.lock().await.write_all(&bytes).await }
                });
                tokio::select! {
                    _ = self.cancel.cancelled() => "closed".into(),
                    r = reader => r,
                    r = writer => r,
                }
            }
        }
    }

    async fn read_udp(&self, sock: Arc<UdpSocket>, peer: &watch::Sender<Option<SocketAddr>>) -> String {
        let mut buf = vec![0u8; 65_536];
        let mut loss = LossMeter::default();
        loop {
            let (len, from) = match sock.recv_from(&mut buf).await {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!(error = %e, "udp receive error");
                    continue;
                }
            };
            if *peer.borrow() != Some(from) {
                peer.send_replace(Some(from));
            }
            let got = frames(&buf[..len], self.signing.as_deref(), |raw| self.deliver_raw(raw, &mut loss));
            if got.bad > 0 || got.junk {
                self.status.send_modify(|s| {
                    s.bad_frames += got.bad;
                    s.junk_datagrams += u64::from(got.junk);
                });
            }
        }
    }

    async fn read_stream(&self, read: Box<dyn AsyncRead + Unpin + Send>) -> String {
        let mut reader = mavlink::AsyncMavlinkReader::new(read);
        let mut loss = LossMeter::default();
        loop {
            match reader.read_any_raw_message_signed::<MavMessage>(self.signing.as_deref()).await {
                Ok(raw) => self.deliver_raw(&raw, &mut loss),
                Err(mavlink::error::MessageReadError::Io(e)) => return format!("read: {e}"),
                Err(_) => self.status.send_modify(|s| s.bad_frames += 1),
            }
        }
    }

    /// Publishes a CRC-valid frame: a TUNNEL as it came, anything else
    /// decoded (a frame that does not decode is counted).
    fn deliver_raw(&self, raw: &mavlink::MAVLinkMessageRaw, loss: &mut LossMeter) {
        if let mavlink::MAVLinkMessageRaw::V2(v2) = raw
            && raw.message_id() == tunnel::TUNNEL_ID
        {
            // Private payload types do not decode in rust-mavlink: the
            // fleet checks these bytes itself.
            let _ = self.tunnel.send(Arc::new(v2.raw_bytes().to_vec()));
            return;
        }
        use mavlink::Message;
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(msg) => {
                let header = MavHeader {
                    system_id: raw.system_id(),
                    component_id: raw.component_id(),
                    sequence: raw.sequence(),
                };
                self.deliver(header, msg, loss);
            }
            Err(_) => self.status.send_modify(|s| s.bad_frames += 1),
        }
    }

    /// Publishes a received frame; `loss` is the reading loop's own meter
    /// (one per connection: a reopened transport starts afresh).
    fn deliver(&self, header: MavHeader, msg: MavMessage, loss: &mut LossMeter) {
        if self.raw.receiver_count() > 0 {
            let mut bytes = Vec::with_capacity(64);
            let _ = mavlink::write_versioned_msg(&mut bytes, MavlinkVersion::V2, header, &msg);
            let _ = self.raw.send(Arc::new(bytes));
        }
        let our_sys = self.our_system_id();
        if header.system_id == u32::from(our_sys) {
            loss.frame(header.component_id, header.sequence);
            let q = loss.loss_fraction();
            self.status.send_modify(|s| s.loss_fraction = q);
        }
        let Some(inbound) = to_inbound(&header, msg, our_sys, self.cfg.component_id) else { return };
        match inbound {
            Inbound::Heartbeat { system_id, component_id, flavor, .. } => {
                // The link keeps to the first autopilot it heard (or the
                // pinned one): on a routed network other vehicles' heartbeats
                // arrive too.
                let locked = self.status.borrow().vehicle;
                let ours = match locked {
                    Some((s, c, f)) => (s, c, f) == (system_id, component_id, flavor),
                    None => self.cfg.vehicle_system_id.is_none_or(|p| p == system_id),
                };
                if !ours {
                    let first = self.status.borrow().foreign_heartbeats == 0;
                    self.status.send_modify(|s| {
                        s.foreign_heartbeats += 1;
                        s.last_foreign = Some((system_id, component_id, flavor));
                    });
                    if first {
                        tracing::warn!(
                            system_id,
                            component_id,
                            ?flavor,
                            "another autopilot on the link; ignored"
                        );
                    }
                    return;
                }
                self.status.send_modify(|s| {
                    s.last_heartbeat = Some(Instant::now());
                    s.vehicle = Some((system_id, component_id, flavor));
                });
            }
            // Another system's sensor readings are the sensor's to filter.
            Inbound::NamedValue { .. } => {}
            // The vehicle's state comes from the vehicle only.
            _ if header.system_id != u32::from(our_sys) => return,
            _ => {}
        }
        let inbound = match super::sanity::check(inbound) {
            Ok(m) => m,
            Err((kept, bad)) => {
                let (mut log, mut n) = (false, 0);
                self.status.send_modify(|s| {
                    log = super::sanity::count(&mut s.refused, bad.kind);
                    n = s.refused.get(bad.kind);
                    s.last_refused[bad.kind as usize] = Some(bad);
                });
                if log {
                    tracing::warn!(refused = n, "telemetry refused: {bad}");
                }
                match kept {
                    Some(m) => m,
                    None => return,
                }
            }
        };
        // No receiver yet is fine: nobody is listening.
        let _ = self.inbound.send(inbound);
    }

    fn our_system_id(&self) -> u8 {
        let pinned = self.cfg.vehicle_system_id.unwrap_or(self.cfg.default_system_id);
        self.status.borrow().vehicle.map_or(pinned, |v| v.0)
    }

    fn target(&self) -> (u8, u8) {
        self.status.borrow().vehicle.map_or((self.cfg.default_system_id, 1), |v| (v.0, v.1))
    }

    fn encode(&self, seq: &mut u8, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: u32::from(self.our_system_id()),
            component_id: self.cfg.component_id,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        let mut out = Vec::with_capacity(64);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_versioned_msg_signed(
            &mut out,
            MavlinkVersion::V2,
            header,
            msg,
            self.signing.as_deref(),
        );
        out
    }

    async fn write_loop<F, Fut>(&self, out_rx: &mut mpsc::Receiver<Outbound>, seq: &mut u8, send: F) -> String
    where
        F: Fn(Vec<u8>) -> Fut,
        Fut: std::future::Future<Output = std::io::Result<()>>,
    {
        let scale = self.cfg.time_scale.max(1e-6);
        let mut hb = tokio::time::interval(Duration::from_secs_f64(1.0 / scale));
        let mut sp = tokio::time::interval(Duration::from_secs_f64(1.0 / (self.cfg.setpoint_hz * scale)));
        hb.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        sp.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let msg = tokio::select! {
                _ = hb.tick() => Some(heartbeat()),
                _ = sp.tick() => {
                    let s = *self.setpoint.borrow();
                    match s.setpoint {
                        // Tied to the planner's health: a hung mission stops the stream.
                        Some(p) if Instant::now() < s.healthy_until => Some(self.setpoint_msg(p)),
                        _ => None,
                    }
                }
                o = out_rx.recv() => match o {
                    Some(Outbound::Raw(bytes)) => {
                        if let Err(e) = send(bytes.as_ref().clone()).await {
                            return format!("write: {e}");
                        }
                        None
                    }
                    Some(Outbound::Tunnel { payload_type, payload }) => {
                        let header = [self.our_system_id(), self.cfg.component_id, *seq];
                        *seq = seq.wrapping_add(1);
                        let bytes = tunnel::tunnel_frame(header, payload_type, &payload, self.signing.as_deref());
                        if let Err(e) = send(bytes).await {
                            return format!("write: {e}");
                        }
                        None
                    }
                    // The queue is in order: everything before this is written.
                    Some(Outbound::Flush(done)) => {
                        done.notify_one();
                        None
                    }
                    Some(o) => self.outbound_msg(o),
                    None => return "outbound queue closed".into(),
                },
            };
            if let Some(m) = msg {
                let bytes = self.encode(seq, &m);
                if let Err(e) = send(bytes).await {
                    return format!("write: {e}");
                }
            }
        }
    }

    fn setpoint_msg(&self, p: Setpoint) -> MavMessage {
        let (ts, tc) = self.target();
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: p.north_m,
            y: p.east_m,
            z: p.down_m,
            // Position only (velocity, acceleration, yaw and yaw rate ignored).
            type_mask: PositionTargetTypemask::from_bits_truncate(0x0DF8),
            target_system: ts,
            target_component: tc,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        })
    }

    /// The MAVLink message of `o`; `None` for what the writer handles itself.
    fn outbound_msg(&self, o: Outbound) -> Option<MavMessage> {
        let (ts, tc) = self.target();
        Some(match o {
            Outbound::Command { command, params: p, confirmation } => {
                MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                    param1: p[0],
                    param2: p[1],
                    param3: p[2],
                    param4: p[3],
                    param5: p[4],
                    param6: p[5],
                    param7: p[6],
                    command: to_mav_cmd(command),
                    target_system: ts,
                    target_component: tc,
                    confirmation,
                })
            }
            Outbound::StatusText { severity, text } => {
                let cut: String = text.chars().take(50).collect();
                MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: severity_from(severity),
                    text: cut.as_str().into(),
                    id: 0,
                    chunk_seq: 0,
                })
            }
            Outbound::NamedFloat { name, value } => {
                let cut: String = name.chars().take(10).collect();
                MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: 0,
                    value,
                    name: cut.as_str().into(),
                })
            }
            Outbound::Raw(_) | Outbound::Tunnel { .. } | Outbound::Flush(_) => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_like_mavlink_tools() {
        assert_eq!(
            "serial:/dev/ttyAMA0:921600".parse::<Endpoint>().unwrap(),
            Endpoint::Serial { path: "/dev/ttyAMA0".into(), baud: 921_600 }
        );
        let odd =
            "serial:/dev/serial/by-id/usb-Hex_ProfiCNC:CubeOrange-if00:57600".parse::<Endpoint>().unwrap();
        assert_eq!(
            odd,
            Endpoint::Serial {
                path: "/dev/serial/by-id/usb-Hex_ProfiCNC:CubeOrange-if00".into(),
                baud: 57_600
            }
        );
        assert!(matches!("udpin:0.0.0.0:14540".parse::<Endpoint>().unwrap(), Endpoint::UdpIn(_)));
        assert!(matches!("tcpout:127.0.0.1:5760".parse::<Endpoint>().unwrap(), Endpoint::TcpOut(_)));
        for bad in ["udp:1.2.3.4:5", "serial:/dev/ttyS0", "udpin:localhost", "serial::0"] {
            assert!(bad.parse::<Endpoint>().is_err(), "{bad}");
        }
        let e: Endpoint = "udpout:127.0.0.1:14550".parse().unwrap();
        assert_eq!(e.to_string(), "udpout:127.0.0.1:14550");
    }
}
