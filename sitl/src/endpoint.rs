//! The world's MAVLink endpoints on real sockets: `udpout:` (the vehicle
//! sends first, as PX4 SITL does to a companion on 14540), `udpin:` (answers
//! every peer it has heard) and `tcpin:` (any number of clients).
//!
//! Each endpoint applies the link faults (loss either way, latency,
//! blackout) to every frame, with its own seeded generator.

use crate::faults::LinkFaults;
use crate::wire::{Frame, decode_datagram_signed};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{broadcast, mpsc, watch};
use tokio_util::sync::CancellationToken;

/// Where an endpoint listens or sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndpointSpec {
    /// Send to this address first (and answer it).
    UdpOut(SocketAddr),
    /// Listen here and answer every peer heard.
    UdpIn(SocketAddr),
    /// Accept TCP clients here.
    TcpIn(SocketAddr),
    /// Connect to a TCP server here (reconnecting), e.g. ArduPilot SITL's 5760.
    TcpOut(SocketAddr),
}

/// An endpoint string that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid endpoint {0:?}: use udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT or tcpout:HOST:PORT")]
pub struct EndpointParseError(pub String);

impl std::str::FromStr for EndpointSpec {
    type Err = EndpointParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || EndpointParseError(s.to_string());
        let (kind, addr) = s.split_once(':').ok_or_else(err)?;
        let addr: SocketAddr = addr.parse().map_err(|_| err())?;
        match kind {
            "udpout" => Ok(EndpointSpec::UdpOut(addr)),
            "udpin" => Ok(EndpointSpec::UdpIn(addr)),
            "tcpin" => Ok(EndpointSpec::TcpIn(addr)),
            "tcpout" => Ok(EndpointSpec::TcpOut(addr)),
            _ => Err(err()),
        }
    }
}

/// Who sent a frame that is being forwarded (it is not sent back there).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A UDP peer of endpoint `.0`.
    Udp(usize, SocketAddr),
    /// TCP client `.1` of endpoint `.0`.
    Tcp(usize, u64),
}

/// A frame to send, already encoded.
#[derive(Debug, Clone)]
pub struct Outgoing {
    /// The frame's bytes.
    pub bytes: Arc<Vec<u8>>,
    /// For a forwarded frame, where it came from.
    pub origin: Option<Origin>,
    /// Only to the clients of this endpoint (a reply, or a stream one port
    /// asked for); `None` to every endpoint.
    pub port: Option<usize>,
}

/// What endpoints share with the world.
#[derive(Clone)]
pub struct EndpointCtx {
    /// Decoded frames towards the world.
    pub incoming: mpsc::Sender<Frame>,
    /// Encoded frames from the world.
    pub outgoing: broadcast::Sender<Outgoing>,
    /// Current link faults.
    pub faults: watch::Receiver<LinkFaults>,
    /// Simulated seconds per wall second.
    pub speedup: f64,
    /// Stops every task.
    pub cancel: CancellationToken,
    /// Base seed of the fault generators.
    pub seed: u64,
    /// Forward frames between peers, as mavlink-router or PX4's forwarding does.
    pub forward: bool,
    /// MAVLink 2 signing: incoming frames must verify.
    pub signing: Option<Arc<mavlink::SigningData>>,
}

/// Binds `spec` and starts its tasks; returns the bound local address.
pub async fn start(spec: EndpointSpec, index: usize, ctx: EndpointCtx) -> std::io::Result<SocketAddr> {
    match spec {
        EndpointSpec::UdpOut(target) => {
            let bind: SocketAddr = if target.ip().is_loopback() { "127.0.0.1:0" } else { "0.0.0.0:0" }
                .parse()
                .map_err(std::io::Error::other)?;
            let sock = Arc::new(UdpSocket::bind(bind).await?);
            let local = sock.local_addr()?;
            spawn_udp(sock, Some(target), index, ctx);
            Ok(local)
        }
        EndpointSpec::UdpIn(addr) => {
            let sock = Arc::new(UdpSocket::bind(addr).await?);
            let local = sock.local_addr()?;
            spawn_udp(sock, None, index, ctx);
            Ok(local)
        }
        EndpointSpec::TcpIn(addr) => {
            let listener = TcpListener::bind(addr).await?;
            let local = listener.local_addr()?;
            tokio::spawn(accept_tcp(listener, index, ctx));
            Ok(local)
        }
        EndpointSpec::TcpOut(addr) => {
            // The server may not listen yet (ArduPilot SITL opens SERIAL1 and
            // SERIAL2 only once SERIAL0 has a client): retry for a minute;
            // later drops reconnect.
            let mut tries = 0;
            let stream = loop {
                match tokio::net::TcpStream::connect(addr).await {
                    Ok(s) => break s,
                    Err(e) if tries < 60 => {
                        tries += 1;
                        tracing::info!(%addr, error = %e, "not listening yet; retrying every second");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                    }
                    Err(e) => return Err(e),
                }
            };
            let local = stream.local_addr()?;
            tokio::spawn(async move {
                let mut stream = Some(stream);
                let mut client = 0u64;
                loop {
                    if let Some(s) = stream.take() {
                        client += 1;
                        serve_tcp(s, index, client, ctx.clone()).await;
                    }
                    tokio::select! {
                        _ = ctx.cancel.cancelled() => break,
                        _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    }
                    stream = tokio::net::TcpStream::connect(addr).await.ok();
                }
            });
            Ok(local)
        }
    }
}

fn rng_for(ctx: &EndpointCtx, index: usize, direction: u64) -> Pcg64 {
    Pcg64::seed_from_u64(ctx.seed ^ ((index as u64 + 1) << 32) ^ direction)
}

/// Whether to drop a frame arriving at the vehicle.
fn drop_in(faults: &LinkFaults, rng: &mut Pcg64) -> bool {
    faults.blackout || (faults.loss_in > 0.0 && rng.random::<f64>() < faults.loss_in)
}

/// Whether to drop a frame leaving the vehicle.
fn drop_out(faults: &LinkFaults, rng: &mut Pcg64) -> bool {
    faults.blackout || (faults.loss_out > 0.0 && rng.random::<f64>() < faults.loss_out)
}

fn spawn_udp(sock: Arc<UdpSocket>, target: Option<SocketAddr>, index: usize, ctx: EndpointCtx) {
    let (peers_tx, peers_rx) = watch::channel::<Vec<SocketAddr>>(target.into_iter().collect());
    // Reader: learn peers, drop per faults, decode, forward.
    let rx_sock = sock.clone();
    let rctx = ctx.clone();
    tokio::spawn(async move {
        let mut rng = rng_for(&rctx, index, 1);
        let mut buf = vec![0u8; 65_536];
        loop {
            let got = tokio::select! {
                _ = rctx.cancel.cancelled() => break,
                r = rx_sock.recv_from(&mut buf) => r,
            };
            let Ok((len, from)) = got else { continue };
            if !peers_tx.borrow().contains(&from) {
                peers_tx.send_modify(|p| {
                    p.push(from);
                    if p.len() > 8 {
                        p.remove(0);
                    }
                });
            }
            if drop_in(&rctx.faults.borrow(), &mut rng) {
                continue;
            }
            if rctx.forward {
                let origin = Some(Origin::Udp(index, from));
                let _ =
                    rctx.outgoing.send(Outgoing { bytes: Arc::new(buf[..len].to_vec()), origin, port: None });
            }
            for mut frame in decode_datagram_signed(&buf[..len], rctx.signing.as_deref()) {
                frame.port = index;
                // A full queue means the world is behind: drop, as a radio would.
                let _ = rctx.incoming.try_send(frame);
            }
        }
    });
    // Writer: every world frame to every peer, through the faults.
    let mut out_rx = ctx.outgoing.subscribe();
    tokio::spawn(async move {
        let mut rng = rng_for(&ctx, index, 2);
        loop {
            let next = tokio::select! {
                _ = ctx.cancel.cancelled() => break,
                r = out_rx.recv() => r,
            };
            let frame = match next {
                Ok(f) => f,
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => break,
            };
            if frame.port.is_some_and(|p| p != index) {
                continue;
            }
            let faults = *ctx.faults.borrow();
            if drop_out(&faults, &mut rng) {
                continue;
            }
            let mut peers = peers_rx.borrow().clone();
            if let Some(Origin::Udp(i, from)) = frame.origin
                && i == index
            {
                peers.retain(|p| *p != from);
            }
            if faults.latency_s > 0.0 {
                let delay = Duration::from_secs_f64(faults.latency_s / ctx.speedup);
                let sock = sock.clone();
                tokio::spawn(async move {
                    tokio::time::sleep(delay).await;
                    for p in peers {
                        let _ = sock.send_to(&frame.bytes, p).await;
                    }
                });
            } else {
                for p in peers {
                    // A peer that went away just misses frames, as over a radio.
                    let _ = sock.send_to(&frame.bytes, p).await;
                }
            }
        }
    });
}

async fn accept_tcp(listener: TcpListener, index: usize, ctx: EndpointCtx) {
    let mut client = 0u64;
    loop {
        let accepted = tokio::select! {
            _ = ctx.cancel.cancelled() => break,
            r = listener.accept() => r,
        };
        let Ok((stream, _)) = accepted else { continue };
        client += 1;
        tokio::spawn(serve_tcp(stream, index, client, ctx.clone()));
    }
}

/// Serves one TCP connection until it closes or the world stops.
async fn serve_tcp(stream: tokio::net::TcpStream, index: usize, client: u64, ctx: EndpointCtx) {
    let (read, mut write) = stream.into_split();
    let rctx = ctx.clone();
    let cancel = ctx.cancel.clone();
    let client_seed = client << 8;
    let reader = async move {
        let mut rng = rng_for(&rctx, index, 1 ^ client_seed);
        let mut reader = mavlink::AsyncMavlinkReader::new(read);
        loop {
            match reader.read_any_message_signed::<crate::wire::MavMessage>(rctx.signing.as_deref()).await {
                Ok((h, msg)) => {
                    if drop_in(&rctx.faults.borrow(), &mut rng) {
                        continue;
                    }
                    let (sys, comp) = (h.system_id as u8, h.component_id);
                    if rctx.forward {
                        let bytes = crate::wire::encode(sys, comp, h.sequence, &msg);
                        let origin = Some(Origin::Tcp(index, client));
                        let _ = rctx.outgoing.send(Outgoing { bytes: Arc::new(bytes), origin, port: None });
                    }
                    let _ = rctx.incoming.try_send(Frame {
                        system_id: sys,
                        component_id: comp,
                        msg,
                        port: index,
                    });
                }
                Err(mavlink::error::MessageReadError::Io(_)) => break,
                Err(_) => continue,
            }
        }
    };
    let mut out_rx = ctx.outgoing.subscribe();
    let writer = async move {
        let mut rng = rng_for(&ctx, index, 2 ^ client_seed);
        loop {
            let frame = match out_rx.recv().await {
                Ok(f) => f,
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => break,
            };
            if frame.origin == Some(Origin::Tcp(index, client))
                || frame.port.is_some_and(|p| p != index)
                || drop_out(&ctx.faults.borrow(), &mut rng)
            {
                continue;
            }
            if write.write_all(&frame.bytes).await.is_err() {
                break;
            }
        }
    };
    tokio::select! {
        _ = cancel.cancelled() => {}
        _ = reader => {}
        _ = writer => {}
    }
}
