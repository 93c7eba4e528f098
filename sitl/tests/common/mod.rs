//! A minimal MAVLink ground-station client for the world's tests.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use plumepilot_sitl::mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavModeFlag, MavResult, MavState,
    MavType, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use plumepilot_sitl::wire::{Frame, MavMessage, decode_datagram, encode};
use plumepilot_sitl::{EndpointSpec, SitlConfig, SitlHandle};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::time::{Instant, timeout};

/// Wall-clock limit of any single wait in these tests.
pub const WAIT: Duration = Duration::from_secs(20);

pub struct Client {
    pub sock: Arc<UdpSocket>,
    pub peer: SocketAddr,
    seq: u8,
    queue: VecDeque<Frame>,
}

/// Starts a world with one `udpin` endpoint on a free loopback port.
pub async fn world(cfg: SitlConfig) -> (SitlHandle, Client) {
    let cfg = SitlConfig { endpoints: vec![EndpointSpec::UdpIn("127.0.0.1:0".parse().unwrap())], ..cfg };
    let handle = plumepilot_sitl::start(cfg).await.unwrap();
    let peer = handle.local_addr(0).unwrap();
    let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    let mut c = Client { sock, peer, seq: 0, queue: VecDeque::new() };
    c.heartbeat().await;
    c.request_streams().await;
    (handle, c)
}

pub fn fast(autopilot: plumepilot_sitl::Autopilot) -> SitlConfig {
    SitlConfig { autopilot, speedup: 20.0, ..SitlConfig::default() }
}

impl Client {
    pub async fn send(&mut self, msg: &MavMessage) {
        let bytes = encode(255, 190, self.seq, msg);
        self.seq = self.seq.wrapping_add(1);
        self.sock.send_to(&bytes, self.peer).await.unwrap();
    }

    pub async fn heartbeat(&mut self) {
        let hb = HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        };
        self.send(&MavMessage::HEARTBEAT(hb)).await;
    }

    /// Asks for the telemetry a ground station uses, as a real client of
    /// ArduPilot must (it streams nothing unasked); PX4 streams it anyway.
    pub async fn request_streams(&mut self) {
        for (id, interval_us) in
            [(1, 500_000.0), (30, 100_000.0), (32, 100_000.0), (33, 200_000.0), (245, 1e6)]
        {
            let cmd = COMMAND_LONG_DATA {
                param1: id as f32,
                param2: interval_us,
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            };
            self.send(&MavMessage::COMMAND_LONG(cmd)).await;
        }
    }

    /// The next frame, or None when nothing arrives within `limit`.
    pub async fn next(&mut self, limit: Duration) -> Option<Frame> {
        if let Some(f) = self.queue.pop_front() {
            return Some(f);
        }
        let mut buf = vec![0u8; 4096];
        let (len, _) = timeout(limit, self.sock.recv_from(&mut buf)).await.ok()?.ok()?;
        self.queue.extend(decode_datagram(&buf[..len]));
        self.queue.pop_front()
    }

    /// Discards what has already arrived (bounded, never waits).
    pub async fn drain(&mut self) {
        self.queue.clear();
        for _ in 0..10_000 {
            if self.next(Duration::ZERO).await.is_none() {
                break;
            }
        }
        self.queue.clear();
    }

    /// Waits for a frame matching `pred`, failing the test after [`WAIT`].
    pub async fn wait_for(&mut self, what: &str, mut pred: impl FnMut(&Frame) -> bool) -> Frame {
        let deadline = Instant::now() + WAIT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next(left).await {
                Some(f) if pred(&f) => return f,
                Some(_) => {}
                None => panic!("timed out waiting for {what}"),
            }
        }
    }

    /// Whether any frame matching `pred` arrives within `limit`.
    pub async fn sees_within(&mut self, limit: Duration, mut pred: impl FnMut(&Frame) -> bool) -> bool {
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            match self.next(left).await {
                Some(f) if pred(&f) => return true,
                Some(_) => {}
                None => return false,
            }
        }
    }

    /// Sends a COMMAND_LONG and returns the ACK's result, resending with the
    /// confirmation counter incremented every `retry` until `tries` run out.
    /// Frames other than the ACK stay queued for later waits.
    pub async fn command_retry(
        &mut self,
        command: MavCmd,
        p: [f32; 7],
        tries: u8,
        retry: Duration,
    ) -> Option<MavResult> {
        let mut others = VecDeque::new();
        let result = self.command_inner(command, p, tries, retry, &mut others).await;
        others.extend(self.queue.drain(..));
        self.queue = others;
        result
    }

    async fn command_inner(
        &mut self,
        command: MavCmd,
        p: [f32; 7],
        tries: u8,
        retry: Duration,
        others: &mut VecDeque<Frame>,
    ) -> Option<MavResult> {
        for confirmation in 0..tries {
            let cmd = COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command,
                target_system: 1,
                target_component: 1,
                confirmation,
            };
            self.send(&MavMessage::COMMAND_LONG(cmd)).await;
            let deadline = Instant::now() + retry;
            loop {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                match self.next(left).await {
                    Some(Frame { msg: MavMessage::COMMAND_ACK(ack), .. }) if ack.command == command => {
                        return Some(ack.result);
                    }
                    Some(f) => others.push_back(f),
                    None => break,
                }
            }
        }
        None
    }

    pub async fn command(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        self.command_retry(command, p, 5, Duration::from_millis(500)).await.expect("no COMMAND_ACK")
    }

    pub async fn setpoint(&mut self, n: f32, e: f32, d: f32) {
        let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: n,
            y: e,
            z: d,
            type_mask: PositionTargetTypemask::from_bits_truncate(0x0DF8),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        };
        self.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp)).await;
    }

    pub async fn wait_heartbeat(&mut self, mut pred: impl FnMut(&HEARTBEAT_DATA) -> bool) -> HEARTBEAT_DATA {
        let f = self
            .wait_for(
                "heartbeat",
                |f| matches!(&f.msg, MavMessage::HEARTBEAT(h) if f.component_id == 1 && pred(h)),
            )
            .await;
        match f.msg {
            MavMessage::HEARTBEAT(h) => h,
            _ => unreachable!(),
        }
    }

    /// Waits until LOCAL_POSITION_NED satisfies `pred` on (n, e, d).
    pub async fn wait_position(&mut self, what: &str, mut pred: impl FnMut(f32, f32, f32) -> bool) {
        self.wait_for(what, |f| matches!(&f.msg, MavMessage::LOCAL_POSITION_NED(p) if pred(p.x, p.y, p.z)))
            .await;
    }
}

pub fn armed(h: &HEARTBEAT_DATA) -> bool {
    h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
}

/// PX4 custom_mode word.
pub fn px4_mode(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}
