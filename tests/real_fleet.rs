//! Fleets of real autopilots (see `real_sitl/mod.rs`), each vehicle with its
//! own daemon, sharing observations through the real mavlink-router:
//!
//! - two ArduCopter 4.5.7 instances (`-I0 --sysid 1`, `-I1 --sysid 2`): the
//!   router is the ground station on each SERIAL0, each daemon on its
//!   vehicle's SERIAL1 and each sensor node on SERIAL2; fleet messages go
//!   through the autopilots' routing and the router;
//! - two PX4 1.15.4 SIH instances (`-i 0`, `-i 1`, system ids 1 and 2):
//!   each daemon on its onboard link, the sensors through the router on the
//!   ground-station links, fleet messages on a UDP endpoint of the router of
//!   their own (a companion-to-companion IP mesh).
//!
//! Each survey ends with equal beliefs and both vehicles landed and
//! disarmed; with one daemon killed mid-survey the other finishes.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod real_sitl;

use common::logged_events;
use plumepilot::mission::flightlog::LogRecord;
use real_sitl::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The true source, metres north, east of vehicle 1's home.
const SOURCE_NE: [f64; 2] = [30.0, -20.0];
/// Vehicle 2's start slot: one cell crosswind (+j, south with the wind
/// from 270°) of vehicle 1's.
const SLOT_NE: [f64; 2] = [-10.0, 0.0];
/// Wall-clock limit of one fleet survey.
const FLIGHT: Duration = Duration::from_secs(240);
const R_M: f64 = 6_378_137.0;

fn shifted(lat: f64, lon: f64, ne: [f64; 2]) -> (f64, f64) {
    (lat + (ne[0] / R_M).to_degrees(), lon + (ne[1] / (R_M * lat.to_radians().cos())).to_degrees())
}

/// A member's config from `docs/DOC` with its link, log and `[fleet]`.
fn member_config(dir: &Path, doc: &str, k: u8, link: (&str, &str), fleet_endpoint: Option<&str>) -> PathBuf {
    let key = dir.join("fleet.key");
    if !key.exists() {
        plumepilot::mission::fleet::config::write_key(&key, &[0x42; 32]).unwrap();
    }
    let log_line = format!("path = \"{}\"", dir.join(format!("flight-{k}.jsonl")).display());
    let link_line = format!("autopilot = \"{}\"", link.1);
    let cfg = config_from_docs(
        doc,
        dir,
        &format!("member-{k}.toml"),
        &[(link.0, link_line.as_str()), ("path = \"/var/lib/plumepilot/flight.jsonl\"", log_line.as_str())],
    );
    let endpoint = fleet_endpoint.map_or(String::new(), |e| format!("endpoint = \"{e}\"\n"));
    let fleet = format!(
        "\n[fleet]\nsystem_id = {k}\npeers = [{}]\nkey_file = \"{}\"\n{endpoint}",
        3 - k,
        key.display()
    );
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str(&fleet);
    std::fs::write(&cfg, text).unwrap();
    cfg
}

/// The end record's estimate and fleet report of a member's log.
fn fleet_end(
    log: &Path,
) -> (String, plumepilot::mission::flightlog::Estimate, plumepilot::mission::fleet::FleetReport) {
    let records = records(log);
    match records.last() {
        Some(LogRecord::End { reason, estimate, fleet: Some(f), .. }) => {
            (reason.clone(), estimate.clone(), (**f).clone())
        }
        _ => panic!("no fleet end record in {}:\n{}", log.display(), logged_events(&records)),
    }
}

fn peers_logged(log: &Path) -> usize {
    records(log).iter().filter(|r| matches!(r, LogRecord::Peer { .. })).count()
}

fn router_needed(test: &str) -> bool {
    match mavlink_router() {
        Ok(_) => true,
        Err(why) => {
            skip(test, &why);
            false
        }
    }
}

/// Two ArduCopters, their daemons and sensors; `kill_second_after`: end
/// daemon 2 once its log holds that many observations.
fn ardupilot_pair(test: &str, kill_second_after: Option<usize>) {
    if !router_needed(test) {
        return;
    }
    let Some(bench) = Bench::new(test, false, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let home1 = (-35.363_261, 149.165_230);
    let home2 = shifted(home1.0, home1.1, SLOT_NE);
    let mut procs = Vec::new();
    for (k, home) in [(1u8, home1), (2, home2)] {
        let d = dir.join(format!("v{k}"));
        std::fs::create_dir_all(&d).unwrap();
        procs.push(start_arducopter_instance(ns, &d, k - 1, k, [home.0, home.1, 584.0, 0.0]));
    }
    // The ground station's router on both SERIAL0s (opens SERIAL1 and 2).
    let conf = "[General]\nTcpServerPort = 0\n\n[TcpEndpoint v1]\nAddress = 127.0.0.1\nPort = 5760\nRetryTimeout = 1\n\n[TcpEndpoint v2]\nAddress = 127.0.0.1\nPort = 5770\nRetryTimeout = 1\n";
    let _router = start_router(Some(ns), dir, "router", conf);
    let mut flies = Vec::new();
    for k in [1u8, 2] {
        let base = 5760 + 10 * u16::from(k - 1);
        let d = dir.join(format!("v{k}"));
        let source = if k == 1 { SOURCE_NE } else { [SOURCE_NE[0] - SLOT_NE[0], SOURCE_NE[1] - SLOT_NE[1]] };
        procs.push(start_vehicle_sensor(
            ns,
            &d,
            &format!("tcpout:127.0.0.1:{}", base + 3),
            k,
            source,
            ARDUPILOT_SPEEDUP,
        ));
        let link = format!("tcpout:127.0.0.1:{}", base + 2);
        let cfg =
            member_config(dir, "ardupilot.toml", k, ("autopilot = \"udpin:0.0.0.0:14550\"", &link), None);
        flies.push(start_fly(ns, dir, &cfg, &[], &format!("fly-{k}")));
    }
    let (log1, log2) = (dir.join("flight-1.jsonl"), dir.join("flight-2.jsonl"));
    if let Some(n) = kill_second_after {
        wait_observations(&log2, n, FLIGHT, dir, "fly-2");
        let mut second = flies.pop().unwrap();
        second.0.kill().unwrap();
        let _ = second.0.wait();
    }
    for (k, fly) in flies.iter_mut().enumerate() {
        let name = format!("fly-{}", k + 1);
        let status = wait_exit(fly, FLIGHT, dir, &name);
        assert!(
            status.success(),
            "{name} failed:\n{}\n{}",
            tail(dir, &name, 30),
            tail(&dir.join("v1"), "arducopter", 10)
        );
    }
    let (reason1, e1, r1) = fleet_end(&log1);
    let events = logged_events(&records(&log1));
    assert!(["sure", "budget: steps"].contains(&reason1.as_str()), "{reason1}: {events}");
    assert!(has_event(&records(&log1), "landed and disarmed"), "{events}");
    assert!(peers_logged(&log1) > 0, "no observation of drone 2 reached drone 1: {events}");
    assert!(r1.refused.is_empty(), "{r1:?}");
    match kill_second_after {
        None => {
            let (reason2, e2, _) = fleet_end(&log2);
            assert!(["sure", "budget: steps"].contains(&reason2.as_str()), "{reason2}");
            assert!(has_event(&records(&log2), "landed and disarmed"));
            assert!(peers_logged(&log2) > 0);
            assert!(r1.synced && e1.same_belief(&e2), "beliefs differ: {r1:?}");
            eprintln!("ardupilot fleet: {reason1} with {} + {} observations", r1.own, r1.merged);
        }
        Some(_) => {
            assert_eq!(r1.silent_peers, vec![2], "{r1:?}");
            eprintln!("ardupilot fleet, drone 2 killed: drone 1 {reason1} with {} + {}", r1.own, r1.merged);
        }
    }
}

#[test]
fn real_arducopter_fleet_of_two_shares_one_belief() {
    ardupilot_pair("real_arducopter_fleet_of_two_shares_one_belief", None);
}

#[test]
fn real_arducopter_fleet_member_killed_the_other_finishes() {
    ardupilot_pair("real_arducopter_fleet_member_killed_the_other_finishes", Some(6));
}

#[test]
fn real_px4_fleet_of_two_shares_one_belief() {
    let test = "real_px4_fleet_of_two_shares_one_belief";
    if !router_needed(test) {
        return;
    }
    let Some(bench) = Bench::new(test, true, false) else { return };
    let (ns, dir) = (&bench.ns, bench.dir());
    let home1 = (47.397_742, 8.545_594);
    let home2 = shifted(home1.0, home1.1, SLOT_NE);
    let mut procs = Vec::new();
    for (k, home) in [(1u8, home1), (2, home2)] {
        let d = dir.join(format!("v{k}"));
        std::fs::create_dir_all(&d).unwrap();
        procs.push(start_px4_instance(ns, &d, k - 1, [home.0, home.1]));
    }
    // The router: Normal endpoints to each PX4 ground-station link, a
    // Server endpoint per sensor node, and one per daemon's fleet link.
    let conf = "[General]\nTcpServerPort = 0\n\n\
        [UdpEndpoint px4a]\nMode = Normal\nAddress = 127.0.0.1\nPort = 18570\n\n\
        [UdpEndpoint px4b]\nMode = Normal\nAddress = 127.0.0.1\nPort = 18571\n\n\
        [UdpEndpoint sensor1]\nMode = Server\nAddress = 127.0.0.1\nPort = 24551\n\n\
        [UdpEndpoint sensor2]\nMode = Server\nAddress = 127.0.0.1\nPort = 24552\n\n\
        [UdpEndpoint fleet1]\nMode = Server\nAddress = 127.0.0.1\nPort = 24561\n\n\
        [UdpEndpoint fleet2]\nMode = Server\nAddress = 127.0.0.1\nPort = 24562\n";
    let _router = start_router(Some(ns), dir, "router", conf);
    let mut flies = Vec::new();
    for k in [1u8, 2] {
        let d = dir.join(format!("v{k}"));
        let source = if k == 1 { SOURCE_NE } else { [SOURCE_NE[0] - SLOT_NE[0], SOURCE_NE[1] - SLOT_NE[1]] };
        procs.push(start_vehicle_sensor(
            ns,
            &d,
            &format!("udpout:127.0.0.1:{}", 24550 + u16::from(k)),
            k,
            source,
            PX4_SPEEDUP,
        ));
        let link = format!("udpin:127.0.0.1:{}", 14540 + u16::from(k - 1));
        let fleet = format!("udpout:127.0.0.1:{}", 24560 + u16::from(k));
        let cfg =
            member_config(dir, "px4.toml", k, ("autopilot = \"udpin:0.0.0.0:14540\"", &link), Some(&fleet));
        flies.push(start_fly_at(ns, dir, &cfg, &[], &format!("fly-{k}"), PX4_SPEEDUP));
    }
    for (k, fly) in flies.iter_mut().enumerate() {
        let name = format!("fly-{}", k + 1);
        let status = wait_exit(fly, Duration::from_secs(360), dir, &name);
        assert!(
            status.success(),
            "{name} failed:\n{}\n{}",
            tail(dir, &name, 30),
            tail(&dir.join("v1"), "px4", 10)
        );
    }
    let (log1, log2) = (dir.join("flight-1.jsonl"), dir.join("flight-2.jsonl"));
    let (reason1, e1, r1) = fleet_end(&log1);
    let (reason2, e2, _) = fleet_end(&log2);
    let events = logged_events(&records(&log1));
    for (log, reason) in [(&log1, &reason1), (&log2, &reason2)] {
        assert!(["sure", "budget: steps"].contains(&reason.as_str()), "{reason}: {events}");
        assert!(has_event(&records(log), "landed and disarmed"), "{}", logged_events(&records(log)));
        assert!(peers_logged(log) > 0, "{}", logged_events(&records(log)));
    }
    assert!(r1.synced && e1.same_belief(&e2), "beliefs differ: {r1:?}");
    eprintln!("px4 fleet: {reason1} with {} + {} observations", r1.own, r1.merged);
}
