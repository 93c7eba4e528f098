//! A radio mesh between simulated vehicles: one UDP socket that relays
//! every datagram it receives to every other peer it has heard (never back
//! to the sender), as a mavlink-router UDP endpoint or a telemetry-radio
//! mesh does, dropping each relayed datagram with a seeded chance.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tokio::net::UdpSocket;
use tokio_util::sync::CancellationToken;

/// What the hub relayed.
#[derive(Debug, Default)]
pub struct HubCounts {
    /// Datagrams relayed (one per receiving peer).
    pub relayed: AtomicU64,
    /// Datagrams dropped.
    pub dropped: AtomicU64,
}

/// A running hub.
pub struct Hub {
    addr: SocketAddr,
    counts: Arc<HubCounts>,
    cancel: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl Hub {
    /// Binds 127.0.0.1 on a free port; each relayed datagram is dropped with
    /// chance `loss`, drawn from `seed`.
    pub async fn start(loss: f64, seed: u64) -> std::io::Result<Hub> {
        let sock = UdpSocket::bind("127.0.0.1:0").await?;
        let addr = sock.local_addr()?;
        let counts = Arc::new(HubCounts::default());
        let cancel = CancellationToken::new();
        let (c, stop) = (counts.clone(), cancel.clone());
        let task = tokio::spawn(async move {
            let mut rng = Pcg64::seed_from_u64(seed ^ 0x4855_4221);
            let mut peers: Vec<SocketAddr> = Vec::new();
            let mut buf = vec![0u8; 65_536];
            loop {
                let got = tokio::select! {
                    _ = stop.cancelled() => break,
                    r = sock.recv_from(&mut buf) => r,
                };
                let Ok((len, from)) = got else { continue };
                if !peers.contains(&from) {
                    peers.push(from);
                }
                for p in peers.iter().filter(|p| **p != from) {
                    if loss > 0.0 && rng.random::<f64>() < loss {
                        c.dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    c.relayed.fetch_add(1, Ordering::Relaxed);
                    let _ = sock.send_to(&buf[..len], p).await;
                }
            }
        });
        Ok(Hub { addr, counts, cancel, task })
    }

    /// Where vehicles send.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Datagrams relayed and dropped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.counts.relayed.load(Ordering::Relaxed), self.counts.dropped.load(Ordering::Relaxed))
    }

    /// Stops the hub.
    pub async fn shutdown(self) {
        self.cancel.cancel();
        let _ = self.task.await;
    }
}
