//! A fleet on the mock: three vehicles, each with its own daemon, share
//! their observations through the mock autopilots' forwarding and a radio
//! mesh, and end with one belief; a lossy mesh loses nothing; forged,
//! unsigned, replayed and malformed frames never reach a belief; a peer
//! that goes silent is dropped and the others finish.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use plumepilot::demo::{DemoOptions, FleetDemoResult, fleet_key, member_log, run_fleet, run_fleet_on};
use plumepilot::link::mavlink_io::tunnel::TunnelSigner;
use plumepilot::mission::fleet::SharedObservation;
use plumepilot::mission::fleet::payload::{FleetMessage, PAYLOAD_TYPE};
use plumepilot::mission::flightlog::{Estimate, LogRecord, read_log};
use plumepilot::mission::survey::Survey;
use plumepilot::mission::{fleet_observations, grid_map::GridMap};
use plumepilot_sitl::hub::Hub;
use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

fn options(dir: &Path, seed: u64) -> DemoOptions {
    DemoOptions { seed, speedup: 25.0, log: dir.join("demo.jsonl"), drones: 3, ..DemoOptions::default() }
}

/// Three drones with `fault` (T:NAME/DURATION) striking member 3 only.
fn member_3_fault(dir: &Path, seed: u64, fault: &str) -> DemoOptions {
    let faults = vec![plumepilot_sitl::ScheduledFault::parse(fault).unwrap()];
    DemoOptions { faults, fault_member: Some(3), ..options(dir, seed) }
}

fn assert_all_completed(r: &FleetDemoResult) {
    let reasons: Vec<&String> = r.drones.iter().map(|d| &d.mission.reason).collect();
    assert!(r.drones.iter().all(|d| d.mission.completed), "{reasons:?}");
    assert!(r.beliefs_equal && r.lost == 0, "equal {} lost {}: {reasons:?}", r.beliefs_equal, r.lost);
}

async fn fly(opts: &DemoOptions) -> FleetDemoResult {
    tokio::time::timeout(
        Duration::from_secs(300),
        run_fleet(opts, CancellationToken::new(), Arc::new(|_, _| {})),
    )
    .await
    .expect("a fleet survey within five minutes")
    .expect("the fleet flies")
}

async fn fly_on(opts: &DemoOptions, mesh: &[std::net::SocketAddr]) -> FleetDemoResult {
    tokio::time::timeout(
        Duration::from_secs(300),
        run_fleet_on(opts, mesh, CancellationToken::new(), Arc::new(|_, _| {})),
    )
    .await
    .expect("a fleet survey within five minutes")
    .expect("the fleet flies")
}

/// Every observation the members took (from their logs), and each log's
/// records.
fn observations(opts: &DemoOptions) -> (Vec<SharedObservation>, Vec<Vec<LogRecord>>) {
    let mut all = Vec::new();
    let mut logs = Vec::new();
    for k in 1..=opts.drones as u8 {
        let records = read_log(&member_log(&opts.log, k)).unwrap();
        all.extend(fleet_observations(k, &records).into_iter().filter(|o| o.origin == k));
        logs.push(records);
    }
    (all, logs)
}

/// The estimate of the belief over `all`, folded from the prior in the
/// order given, by member `records`' configuration.
fn folded(records: &[LogRecord], all: &[SharedObservation]) -> Estimate {
    let Some(LogRecord::Start { config, map, .. }) = records.first() else { panic!("no start record") };
    let kernel = plumepilot::mission::wind::kernel_for(config, None).unwrap();
    let spec = config.survey.policy_spec(&config.model, &config.belief, &kernel).unwrap();
    let start = config.start_cell();
    let mut survey = Survey::new(kernel, &spec, plumepilot::Cell::new(start[0], start[1]), config.plan(), 1);
    assert!(survey.join_fleet(200));
    for o in all {
        assert!(survey.merge(o).unwrap(), "observation {} of {} twice", o.seq, o.origin);
    }
    let map: GridMap = *map;
    survey.estimate(&map, None)
}

fn end_of(records: &[LogRecord]) -> (String, Estimate, plumepilot::mission::fleet::FleetReport) {
    match records.last() {
        Some(LogRecord::End { reason, estimate, fleet: Some(f), .. }) => {
            (reason.clone(), estimate.clone(), (**f).clone())
        }
        other => panic!("no fleet end record: {other:?}"),
    }
}

#[tokio::test(start_paused = true)]
async fn three_drones_share_one_belief() {
    let dir = tempfile::tempdir().unwrap();
    let opts = options(dir.path(), 1);
    let r = fly(&opts).await;
    assert_eq!(r.drones.len(), 3);
    for d in &r.drones {
        assert!(d.mission.completed, "{}", d.mission.reason);
        assert_eq!(d.mission.reason, "sure");
        // Home, landed and disarmed, by its own autopilot's RTL.
        let last = d.track.last().unwrap();
        assert!(!last.armed && last.alt_m < 0.2 && last.north_m.hypot(last.east_m) < 2.0, "{last:?}");
    }
    assert!(r.beliefs_equal && r.lost == 0, "equal {} lost {}", r.beliefs_equal, r.lost);
    let (mut all, logs) = observations(&opts);
    for (k, records) in logs.iter().enumerate() {
        let me = k as u8 + 1;
        let (_, estimate, report) = end_of(records);
        // Every observation of the fleet is in every log exactly once:
        // its own as observation records, the others' with their origin.
        let held: Vec<(u8, u32)> =
            fleet_observations(me, records).iter().map(|o| (o.origin, o.seq)).collect();
        let unique: BTreeSet<_> = held.iter().copied().collect();
        assert_eq!(held.len(), unique.len(), "drone {me} logged an observation twice");
        assert_eq!(unique.len(), all.len(), "drone {me}");
        let origins: BTreeSet<u8> = records
            .iter()
            .filter_map(|r| match r {
                LogRecord::Peer { observation, .. } => Some(observation.origin),
                _ => None,
            })
            .collect();
        assert_eq!(origins, (1..=3).filter(|&o| o != me).collect());
        // The fleet's traffic fits a telemetry radio beside the rest.
        assert!(report.bytes_per_s < 1000.0, "{report:?}");
        assert!(report.refused.is_empty() && report.synced, "{report:?}");
        // The flight log replays to the fleet's estimate.
        assert_eq!(
            common::replay_mismatches(records),
            Vec::<String>::new(),
            "drone {me}: replay decides otherwise"
        );
        assert!(
            folded(records, &all).same_belief(&estimate),
            "drone {me}: not the fold of every observation"
        );
    }
    // The fold is the same in any order: the beliefs are equal exactly.
    all.reverse();
    let (_, first, _) = end_of(&logs[0]);
    assert!(folded(&logs[0], &all).same_belief(&first));
    // Altitude layers: each member flew 3 m above the one before it.
    for (k, d) in r.drones.iter().enumerate() {
        let mut alts: Vec<f64> =
            d.track.iter().filter(|p| p.armed && p.alt_m > 5.0).map(|p| p.alt_m).collect();
        alts.sort_by(f64::total_cmp);
        let median = alts[alts.len() / 2];
        assert!((median - (10.0 + 3.0 * k as f64)).abs() < 1.0, "drone {}: {median} m", k + 1);
    }
}

#[tokio::test(start_paused = true)]
async fn a_lossy_mesh_loses_no_observation() {
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions { fleet_loss: 0.3, ..options(dir.path(), 2) };
    let r = fly(&opts).await;
    let (relayed, dropped) = r.mesh;
    assert!(
        dropped as f64 > 0.25 * (relayed + dropped) as f64,
        "the mesh dropped {dropped} of {}",
        relayed + dropped
    );
    assert!(r.drones.iter().all(|d| d.mission.completed));
    assert!(r.beliefs_equal && r.lost == 0, "equal {} lost {}", r.beliefs_equal, r.lost);
    let (all, logs) = observations(&opts);
    let mut resent = 0;
    for records in &logs {
        let (_, estimate, report) = end_of(records);
        resent += report.resent;
        // Equal to the loss-free belief over the same readings.
        assert!(folded(records, &all).same_belief(&estimate));
    }
    assert!(resent > 0, "nothing was resent through a 30% lossy mesh");
}

/// Sends, every two simulated seconds, one frame of each kind a member
/// must refuse, and replays a genuine frame it overheard.
async fn intruder(hub: std::net::SocketAddr, key: [u8; 32], stop: CancellationToken) {
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let forged = SharedObservation {
        origin: 2,
        seq: 999,
        cell: [5, 5],
        hits: 5,
        hits_raw: 5.0,
        pos_m: [0.0, 0.0, -10.0],
        t_s: 1.0,
    };
    // The demo's configuration is the default one.
    let fp = plumepilot::mission::fleet::fingerprint(&plumepilot::mission::config::FileConfig::default());
    let payload = FleetMessage::Observation(forged).encode(fp);
    let mut wrong_key = TunnelSigner::new([0x5A; 32], 0, 2, 191);
    let mut right_key = TunnelSigner::new(key, 0, 2, 190);
    let mut stranger = TunnelSigner::new(key, 0, 9, 191);
    let mut nan = FleetMessage::Observation(forged).encode(fp);
    nan[15..19].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut outside = FleetMessage::Observation(forged).encode(fp);
    outside[11] = 200;
    let mut version = payload.clone();
    version[0] = 9;
    let mut overheard: Option<Vec<u8>> = None;
    let mut buf = vec![0u8; 2048];
    let mut tick = tokio::time::interval(Duration::from_secs_f64(2.0 / 25.0));
    loop {
        tokio::select! {
            _ = stop.cancelled() => break,
            r = sock.recv_from(&mut buf) => {
                // A genuine fleet frame of drone 2 (TUNNEL id 385, signed).
                if let Ok((n, _)) = r {
                    let f = &buf[..n];
                    if overheard.is_none() && n > 12 && f[0] == 0xFD && f[2] & 1 == 1 && f[5] == 2
                        && u32::from_le_bytes([f[7], f[8], f[9], 0]) == 385 {
                        overheard = Some(f.to_vec());
                    }
                }
            }
            _ = tick.tick() => {
                let mut frames = vec![
                    wrong_key.encode(PAYLOAD_TYPE, &payload),
                    wrong_key.encode_unsigned(PAYLOAD_TYPE, &payload),
                    right_key.encode(PAYLOAD_TYPE, &nan),
                    right_key.encode(PAYLOAD_TYPE, &outside),
                    right_key.encode(PAYLOAD_TYPE, &version),
                    right_key.encode(PAYLOAD_TYPE, &payload[..30]),
                    stranger.encode(PAYLOAD_TYPE, &FleetMessage::Observation(SharedObservation { origin: 9, ..forged }).encode(fp)),
                ];
                frames.extend(overheard.clone());
                for f in frames {
                    let _ = sock.send_to(&f, hub).await;
                }
            }
        }
    }
}

#[tokio::test(start_paused = true)]
async fn forged_unsigned_replayed_and_malformed_frames_never_reach_a_belief() {
    let dir = tempfile::tempdir().unwrap();
    let opts = options(dir.path(), 3);
    let hub = Hub::start(0.0, 3).await.unwrap();
    let stop = CancellationToken::new();
    let attack = tokio::spawn(intruder(hub.local_addr(), fleet_key(opts.seed), stop.clone()));
    let mesh = vec![hub.local_addr(); 3];
    let r = fly_on(&opts, &mesh).await;
    stop.cancel();
    attack.await.unwrap();
    hub.shutdown().await;
    assert!(r.drones.iter().all(|d| d.mission.completed) && r.beliefs_equal);
    let (all, logs) = observations(&opts);
    assert!(all.iter().all(|o| o.seq < 999));
    for (k, records) in logs.iter().enumerate() {
        let (_, estimate, report) = end_of(records);
        let mut kinds =
            vec!["unsigned", "wrong signature", "replayed (old signature timestamp)", "not a member"];
        // Signed with the key as drone 2: drone 2 takes them for its own
        // frames echoed back and ignores them; the others refuse them.
        if k != 1 {
            kinds.push("malformed");
        }
        for kind in kinds {
            assert!(report.refused.get(kind).is_some_and(|&n| n > 0), "{kind} not refused: {report:?}");
        }
        // No forged observation is in any log or belief.
        assert!(
            records
                .iter()
                .all(|r| !matches!(r, LogRecord::Peer { observation, .. } if observation.seq >= 999))
        );
        assert!(folded(records, &all).same_belief(&estimate));
        // Refusals are on record, each kind at least once.
        let events = common::logged_events(records);
        assert!(events.contains("fleet: refused wrong signature"), "{events}");
    }
}

#[tokio::test(start_paused = true)]
async fn a_silent_peer_is_dropped_and_the_others_finish() {
    let dir = tempfile::tempdir().unwrap();
    // Drone 3's link goes dark for good 40 s into the flight.
    let opts = member_3_fault(dir.path(), 4, "40:blackout/1000");
    let r = fly(&opts).await;
    let [d1, d2, d3] = &r.drones[..] else { panic!("three drones") };
    assert!(d1.mission.completed && d2.mission.completed, "{} / {}", d1.mission.reason, d2.mission.reason);
    assert!(!d3.mission.completed, "drone 3: {}", d3.mission.reason);
    assert!(d1.mission.estimate.same_belief(&d2.mission.estimate));
    let (_, _, report) = end_of(&read_log(&member_log(&opts.log, 1)).unwrap());
    assert_eq!(report.silent_peers, vec![3], "{report:?}");
}

mod real_sitl;

#[tokio::test(start_paused = true)]
async fn three_drones_through_the_real_mavlink_router() {
    let test = "three_drones_through_the_real_mavlink_router";
    if let Err(why) = real_sitl::mavlink_router() {
        real_sitl::skip(test, &why);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // One UDP Server endpoint per vehicle, on loopback, no TCP server.
    let mut ports = Vec::new();
    for _ in 0..3 {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        ports.push(s.local_addr().unwrap().port());
    }
    let mut conf = String::from("[General]\nTcpServerPort = 0\n");
    for (k, p) in ports.iter().enumerate() {
        conf += &format!("\n[UdpEndpoint v{}]\nMode = Server\nAddress = 127.0.0.1\nPort = {p}\n", k + 1);
    }
    let _router = real_sitl::start_router(None, dir.path(), "router", &conf);
    // The router binds its endpoints at start: wait (bounded) until it has.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while ports.iter().any(|p| std::net::UdpSocket::bind(("127.0.0.1", *p)).is_ok()) {
        assert!(std::time::Instant::now() < deadline, "{}", real_sitl::tail(dir.path(), "router", 20));
        std::thread::sleep(Duration::from_millis(20));
    }
    let mesh: Vec<std::net::SocketAddr> = ports.iter().map(|p| ([127, 0, 0, 1], *p).into()).collect();
    let opts = options(dir.path(), 5);
    let r = fly_on(&opts, &mesh).await;
    assert_all_completed(&r);
    let (all, logs) = observations(&opts);
    for records in &logs {
        let (_, estimate, report) = end_of(records);
        assert!(report.merged > 0 && report.refused.is_empty(), "{report:?}");
        assert!(folded(records, &all).same_belief(&estimate));
    }
}

#[tokio::test(start_paused = true)]
async fn a_rebooted_member_resyncs_from_its_log_and_its_peers() {
    let dir = tempfile::tempdir().unwrap();
    // Drone 3's companion dies after its observation 6 and resumes 5 s later.
    let opts = DemoOptions { reboot_member: Some((3, 6)), ..options(dir.path(), 6) };
    let r = fly(&opts).await;
    assert_all_completed(&r);
    let (all, logs) = observations(&opts);
    let third = &logs[2];
    assert!(
        common::logged_events(third).contains("resumed from the log"),
        "{}",
        common::logged_events(third)
    );
    // Still every observation exactly once, and the fold of them all.
    let held: Vec<(u8, u32)> = fleet_observations(3, third).iter().map(|o| (o.origin, o.seq)).collect();
    let unique: BTreeSet<_> = held.iter().copied().collect();
    assert_eq!((held.len(), unique.len()), (all.len(), all.len()));
    let (_, estimate, _) = end_of(third);
    assert!(folded(third, &all).same_belief(&estimate));
}

#[tokio::test(start_paused = true)]
async fn a_silent_peer_rejoins_when_heard_again() {
    let dir = tempfile::tempdir().unwrap();
    // Drone 3's link goes dark for 20 s: past the 10 s peer timeout, within
    // its own daemon's 30 s wait for the link.
    let opts = member_3_fault(dir.path(), 7, "30:blackout/20");
    let r = fly(&opts).await;
    assert_all_completed(&r);
    let first = read_log(&member_log(&opts.log, 1)).unwrap();
    let events = common::logged_events(&first);
    assert!(events.contains("fleet: drone 3 silent for 10 s: dropped from the plan"), "{events}");
    assert!(events.contains("fleet: drone 3 heard again: back in the plan"), "{events}");
}
