//! The fleet: two or more drones, each with its own daemon, sharing every
//! observation over MAVLink so that all of them hold one belief.
//!
//! - [`payload`]: the messages, carried in signed TUNNEL frames.
//! - [`merge`]: the canonical fold that makes the beliefs equal.
//! - this module: the fleet link. Observations go out as they are taken;
//!   every second (and after each decision) a summary says what this
//!   member claims, whether it is sure, and how many observations of each
//!   origin it holds. A member that sees a peer lacking some of its own
//!   observations sends them again (at most [`RESEND_BURST`] a time, at
//!   most twice a second per peer), so a lossy link delays an observation
//!   but does not lose it. Frames that are unsigned, wrongly signed,
//!   replayed or malformed are refused, counted and noted, and never reach
//!   a belief.

pub mod config;
mod flying;
pub mod merge;
pub mod payload;

pub use config::FleetSection;
pub use payload::SharedObservation;

use crate::grid::Cell;
use crate::link::mavlink_io::tunnel::{TunnelSigner, TunnelVerifier};
use crate::link::{Link, Outbound};
use crate::stop::SurveyEnd;
use payload::{Expect, FleetMessage, PAYLOAD_TYPE, Summary};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// Observations resent to a peer at a time.
pub const RESEND_BURST: usize = 8;

/// What a member tells its log and its summary at the end.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FleetReport {
    /// This vehicle's system id.
    pub system_id: u8,
    /// Its peers.
    pub peers: Vec<u8>,
    /// Observations it took.
    pub own: usize,
    /// Peers' observations in its belief.
    pub merged: usize,
    /// Frames refused, by reason.
    pub refused: BTreeMap<String, u64>,
    /// Observations received again (already held).
    pub duplicates: u64,
    /// Own observations sent again for a peer that lacked them.
    pub resent: u64,
    /// Fleet frames sent, and their bytes.
    pub frames_sent: u64,
    /// Bytes of fleet frames sent.
    pub bytes_sent: u64,
    /// Bytes sent per vehicle second since the fleet link started.
    pub bytes_per_s: f64,
    /// At the end, every live peer held this member's observations and it
    /// held theirs.
    pub synced: bool,
    /// Peers not heard within the timeout at the end.
    pub silent_peers: Vec<u8>,
}

#[derive(Debug, Clone, Default)]
struct Peer {
    heard: Option<Instant>,
    taken: u32,
    claim: Option<[usize; 2]>,
    sure: bool,
    leaving: bool,
    spent: bool,
    /// How many of our observations it holds.
    has_ours: u32,
    /// Its silence past the timeout has been noted (until it is heard again).
    silent: bool,
    last_resend: Option<Instant>,
}

struct State {
    me: u8,
    expect: Expect,
    signer: TunnelSigner,
    verifier: TunnelVerifier,
    sent: Vec<SharedObservation>,
    /// When each of `sent` went out (resends wait for the first to arrive).
    sent_at: Vec<Instant>,
    have: BTreeMap<u8, BTreeSet<u32>>,
    inbox: Vec<SharedObservation>,
    peers: BTreeMap<u8, Peer>,
    claim: Option<[usize; 2]>,
    sure: bool,
    leaving: bool,
    spent: bool,
    notes: Vec<String>,
    report: FleetReport,
}

impl State {
    fn have_count(&self, origin: u8) -> u32 {
        let Some(set) = self.have.get(&origin) else { return 0 };
        let mut n = 0u32;
        for &s in set {
            if s != n {
                break;
            }
            n += 1;
        }
        n
    }

    fn summary(&self) -> FleetMessage {
        let have = self.peers.keys().map(|&p| (p, self.have_count(p))).collect();
        FleetMessage::Summary(Summary {
            origin: self.me,
            taken: self.sent.len() as u32,
            claim: self.claim,
            sure: self.sure,
            leaving: self.leaving,
            spent: self.spent,
            have,
        })
    }

    fn frame(&mut self, msg: &FleetMessage) -> Arc<Vec<u8>> {
        let bytes = self.signer.encode(PAYLOAD_TYPE, &msg.encode(self.expect.fingerprint));
        self.report.frames_sent += 1;
        self.report.bytes_sent += bytes.len() as u64;
        Arc::new(bytes)
    }

    fn refuse(&mut self, reason: String, detail: String) {
        let n = self.report.refused.entry(reason.clone()).or_insert(0);
        *n += 1;
        // The first of each kind, then every hundredth, is noted.
        if *n == 1 || n.is_multiple_of(100) {
            self.notes.push(format!("fleet: refused {reason} ({detail}), {n} so far"));
        }
    }

    /// Handles one received frame; returns the frames to send in reply.
    fn receive(&mut self, bytes: &[u8], now: Instant, resend_gap: Duration) -> Vec<Arc<Vec<u8>>> {
        // Other tunnels (the members' live maps, another application's)
        // are not the fleet's to judge.
        if crate::link::mavlink_io::tunnel::raw_payload_type(bytes).is_some_and(|t| t != PAYLOAD_TYPE) {
            return Vec::new();
        }
        let frame = match self.verifier.verify(bytes) {
            Ok(f) => f,
            Err(e) => {
                let sender = bytes.get(5).copied().unwrap_or(0);
                self.refuse(e.to_string(), format!("system {sender}"));
                return Vec::new();
            }
        };
        if frame.payload_type != PAYLOAD_TYPE || frame.system_id == self.me {
            return Vec::new();
        }
        let msg = match FleetMessage::decode(&frame.payload, frame.system_id, &self.expect) {
            Ok(m) => m,
            Err(e) => {
                self.refuse("malformed".into(), format!("system {}: {e}", frame.system_id));
                return Vec::new();
            }
        };
        let Some(peer) = self.peers.get_mut(&frame.system_id) else {
            self.refuse("not a member".into(), format!("system {}", frame.system_id));
            return Vec::new();
        };
        if peer.heard.is_none() {
            self.notes.push(format!("fleet: drone {} heard", frame.system_id));
        }
        if peer.silent {
            peer.silent = false;
            self.notes.push(format!("fleet: drone {} heard again: back in the plan", frame.system_id));
        }
        peer.heard = Some(now);
        match msg {
            FleetMessage::Observation(o) => {
                if self.have.entry(o.origin).or_default().insert(o.seq) {
                    self.inbox.push(o);
                } else {
                    self.report.duplicates += 1;
                }
                Vec::new()
            }
            FleetMessage::Summary(s) => {
                peer.taken = s.taken;
                peer.claim = s.claim;
                peer.sure = s.sure;
                peer.leaving = s.leaving;
                peer.spent = s.spent;
                peer.has_ours = s.have.iter().find(|(o, _)| *o == self.me).map_or(0, |e| e.1);
                let from = peer.has_ours as usize;
                // Lacking one sent long enough ago to have arrived.
                let overdue =
                    self.sent_at.get(from).is_some_and(|t| now.duration_since(*t) >= 2 * resend_gap);
                let due = peer.last_resend.is_none_or(|t| now.duration_since(t) >= resend_gap);
                if !(overdue && due) {
                    return Vec::new();
                }
                peer.last_resend = Some(now);
                let to = (from + RESEND_BURST).min(self.sent.len());
                let again: Vec<SharedObservation> = self.sent[from..to].to_vec();
                self.report.resent += again.len() as u64;
                again.iter().map(|o| self.frame(&FleetMessage::Observation(*o))).collect()
            }
        }
    }
}

/// The fingerprint of the configuration a shared belief needs in common:
/// the model, the belief, the cell size and the wind direction.
pub fn fingerprint(cfg: &crate::mission::config::FileConfig) -> u32 {
    use sha2::Digest;
    let common = serde_json::json!({
        "model": cfg.model,
        "belief": cfg.belief,
        "cell_m": cfg.survey.cell_m,
        "wind_from_deg": cfg.survey.wind_from_deg,
    });
    let digest = sha2::Sha256::digest(common.to_string().as_bytes());
    u32::from_le_bytes([digest[0], digest[1], digest[2], digest[3]])
}

/// A member's fleet link.
pub struct Fleet {
    state: Arc<Mutex<State>>,
    link: Arc<Link>,
    timeout: Duration,
    time_scale: f64,
    started: Instant,
    cancel: CancellationToken,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Fleet {
    /// Starts the fleet link on `link` (the autopilot link or one of its
    /// own) as `section` says, with the signing `key`, for a kernel of
    /// `n_hits` observable values; `resumed` are the
    /// observations a log already holds (this vehicle's and its peers').
    pub fn start(
        cfg: &crate::mission::config::FileConfig,
        section: &FleetSection,
        key: [u8; 32],
        link: Arc<Link>,
        n_hits: usize,
        time_scale: f64,
        resumed: &[SharedObservation],
    ) -> Fleet {
        let me = section.system_id;
        let mut state = State {
            me,
            expect: Expect { fingerprint: fingerprint(cfg), grid_size: cfg.model.grid_size, n_hits },
            signer: TunnelSigner::new(key, 0, me, cfg.link.component_id),
            verifier: TunnelVerifier::new(key),
            sent: Vec::new(),
            sent_at: Vec::new(),
            have: BTreeMap::new(),
            inbox: Vec::new(),
            peers: section.peers.iter().map(|&p| (p, Peer::default())).collect(),
            claim: None,
            sure: false,
            leaving: false,
            spent: false,
            notes: Vec::new(),
            report: FleetReport { system_id: me, peers: section.peers.clone(), ..FleetReport::default() },
        };
        for o in resumed {
            if o.origin == me {
                state.sent.push(*o);
                state.sent_at.push(Instant::now());
            } else {
                state.have.entry(o.origin).or_default().insert(o.seq);
            }
        }
        let state = Arc::new(Mutex::new(state));
        let scale = time_scale.max(1e-6);
        let cancel = CancellationToken::new();
        let resend_gap = Duration::from_secs_f64(0.5 / scale);
        let mut frames = link.subscribe_tunnel();
        let (st, l, stop) = (state.clone(), link.clone(), cancel.clone());
        let receiver = tokio::spawn(async move {
            loop {
                let bytes = tokio::select! {
                    _ = stop.cancelled() => break,
                    f = frames.recv() => match f {
                        Ok(b) => b,
                        Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                    },
                };
                let replies = lock(&st).receive(&bytes, Instant::now(), resend_gap);
                for r in replies {
                    l.send(Outbound::Raw(r)).await;
                }
            }
        });
        let (st, l, stop) = (state.clone(), link.clone(), cancel.clone());
        let summaries = tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / scale));
            loop {
                tokio::select! {
                    _ = stop.cancelled() => break,
                    _ = tick.tick() => {}
                }
                let frame = {
                    let mut s = lock(&st);
                    let m = s.summary();
                    s.frame(&m)
                };
                l.send(Outbound::Raw(frame)).await;
            }
        });
        Fleet {
            state,
            link,
            timeout: Duration::from_secs_f64(section.peer_timeout_s / scale),
            time_scale: scale,
            started: Instant::now(),
            cancel,
            tasks: vec![receiver, summaries],
        }
    }

    fn live(&self, p: &Peer) -> bool {
        p.heard.is_some_and(|t| t.elapsed() < self.timeout) && !p.leaving
    }

    /// Sends one of this vehicle's observations to the fleet.
    pub async fn publish(&self, o: SharedObservation) {
        let frame = {
            let mut s = lock(&self.state);
            s.sent.push(o);
            s.sent_at.push(Instant::now());
            s.frame(&FleetMessage::Observation(o))
        };
        self.link.send(Outbound::Raw(frame)).await;
    }

    /// Sets the cell this vehicle holds or flies to and tells the fleet now.
    pub async fn claim(&self, cell: Cell) {
        let frame = {
            let mut s = lock(&self.state);
            s.claim = Some([cell.i, cell.j]);
            let m = s.summary();
            s.frame(&m)
        };
        self.link.send(Outbound::Raw(frame)).await;
    }

    /// Tells the fleet this vehicle's survey has ended: by its own rule
    /// (`end`: sure, or its budget spent), which ends the others' too, or
    /// otherwise (`None`: a failsafe, a shutdown).
    pub async fn finish(&self, end: Option<SurveyEnd>) {
        let frame = {
            let mut s = lock(&self.state);
            s.sure = end == Some(SurveyEnd::Sure);
            s.spent = matches!(end, Some(SurveyEnd::Steps | SurveyEnd::Time));
            s.leaving = true;
            s.claim = None;
            let m = s.summary();
            s.frame(&m)
        };
        self.link.send(Outbound::Raw(frame)).await;
    }

    /// Peers' observations received since the last call.
    pub fn take_inbox(&self) -> Vec<SharedObservation> {
        std::mem::take(&mut lock(&self.state).inbox)
    }

    /// What the fleet link noted since the last call (refusals, peers
    /// heard, peers gone silent).
    pub fn take_notes(&self) -> Vec<String> {
        let mut s = lock(&self.state);
        let timeout_s = self.timeout.as_secs_f64() * self.time_scale;
        let mut silent = Vec::new();
        for (id, p) in s.peers.iter_mut() {
            if !p.silent && !p.leaving && p.heard.is_some_and(|t| t.elapsed() >= self.timeout) {
                p.silent = true;
                silent.push(format!("fleet: drone {id} silent for {timeout_s:.0} s: dropped from the plan"));
            }
        }
        s.notes.extend(silent);
        std::mem::take(&mut s.notes)
    }

    /// The cells live peers hold or fly to.
    pub fn blocked(&self) -> Vec<Cell> {
        let s = lock(&self.state);
        s.peers
            .values()
            .filter(|p| self.live(p))
            .filter_map(|p| p.claim)
            .map(|c| Cell::new(c[0], c[1]))
            .collect()
    }

    /// A live peer with a lower system id that claims `cell` (it has the
    /// right of way).
    pub fn conflict(&self, cell: Cell) -> Option<u8> {
        let s = lock(&self.state);
        s.peers
            .iter()
            .filter(|(id, p)| **id < s.me && self.live(p) && p.claim == Some([cell.i, cell.j]))
            .map(|(id, _)| *id)
            .next()
    }

    /// Whether a live peer with a lower system id has not yet decided the
    /// move after its observation `seq` (the turn order of the fleet).
    pub fn waiting_on_lower(&self, seq: usize) -> bool {
        let s = lock(&self.state);
        s.peers
            .iter()
            .any(|(id, p)| *id < s.me && self.live(p) && (p.taken as usize) <= seq && !p.sure && !p.spent)
    }

    /// A peer still heard whose survey ended by the stop rule, and how:
    /// sure (first), or its budget spent. Either ends the fleet's survey.
    pub fn peer_end(&self) -> Option<(u8, SurveyEnd)> {
        let s = lock(&self.state);
        let heard = |p: &Peer| p.heard.is_some_and(|t| t.elapsed() < self.timeout);
        let sure = s.peers.iter().find(|(_, p)| p.sure && heard(p)).map(|(id, _)| (*id, SurveyEnd::Sure));
        sure.or_else(|| {
            s.peers.iter().find(|(_, p)| p.spent && heard(p)).map(|(id, _)| (*id, SurveyEnd::Steps))
        })
    }

    /// Every peer still heard has ended its survey and holds all of this
    /// vehicle's observations, and this vehicle holds all of theirs: no
    /// member will take or miss another observation.
    pub fn synced(&self) -> bool {
        let s = lock(&self.state);
        let ours = s.sent.len() as u32;
        s.peers.iter().all(|(id, p)| {
            let heard = p.heard.is_some_and(|t| t.elapsed() < self.timeout);
            !heard || (p.leaving && p.has_ours >= ours && s.have_count(*id) >= p.taken)
        })
    }

    /// The report so far; `merged` is the peers' observations in the belief.
    pub fn report(&self, merged: usize) -> FleetReport {
        let s = lock(&self.state);
        let mut r = s.report.clone();
        r.own = s.sent.len();
        r.merged = merged;
        let elapsed_s = self.started.elapsed().as_secs_f64() * self.time_scale;
        r.bytes_per_s = if elapsed_s > 0.0 { r.bytes_sent as f64 / elapsed_s } else { 0.0 };
        r.silent_peers = s
            .peers
            .iter()
            .filter(|(_, p)| p.heard.is_none_or(|t| t.elapsed() >= self.timeout))
            .map(|(id, _)| *id)
            .collect();
        r
    }

    /// Stops the fleet link's tasks.
    pub async fn close(self) {
        self.cancel.cancel();
        for t in self.tasks {
            let _ = t.await;
        }
    }
}

fn lock(s: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    s.lock().unwrap_or_else(PoisonError::into_inner)
}
