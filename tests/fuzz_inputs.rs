//! Seeded fuzzing of every inbound path ([`plumepilot::inputs`]) inside the
//! ordinary suite: each handler gets 100,000 inputs (`FUZZ_INPUTS=N` for
//! more), random bytes and mutations of valid ones, from a fixed seed. No
//! input may panic; each must come back as a value or a typed refusal.
//! The long runs are `cargo fuzz` on the same functions (docs/testing.md).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::inputs;
use plumepilot::link::mavlink_io::tunnel::TunnelSigner;
use plumepilot::mission::fleet::payload::{FleetMessage, PAYLOAD_TYPE, SharedObservation, Summary};
use plumepilot_sitl::mavlink::dialects::ardupilotmega as mav;
use plumepilot_sitl::wire::encode;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

fn inputs_per_handler() -> usize {
    std::env::var("FUZZ_INPUTS").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000)
}

const INTERESTING_BYTES: [u8; 8] = [0, 1, 0x7F, 0x80, 0xFD, 0xFE, 0xFF, 0x20];
const INTERESTING_WORDS: [u32; 9] =
    [0, 1, u32::MAX, 0x7FFF_FFFF, 0x8000_0000, 0x7FC0_0000, 0x7F80_0000, 0xFF80_0000, 0xBF80_0000];
const INTERESTING_TEXT: [&str; 14] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "-0",
    "0.5",
    "1e309",
    "-1e309",
    "4294967296",
    "18446744073709551616",
    "255",
    "9999999",
    "\"x\"",
];

/// One mutation of a seed: bit flips, interesting bytes and words, inserts,
/// deletions, duplications, truncation, splices with another seed.
fn mutate_bytes(rng: &mut Pcg64, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut v = seeds[rng.random_range(0..seeds.len())].clone();
    for _ in 0..rng.random_range(1..5) {
        let len = v.len();
        let at = if len == 0 { 0 } else { rng.random_range(0..len) };
        match rng.random_range(0..8) {
            0 if len > 0 => v[at] ^= 1 << rng.random_range(0..8),
            1 if len > 0 => v[at] = INTERESTING_BYTES[rng.random_range(0..INTERESTING_BYTES.len())],
            2 => {
                let n = rng.random_range(1..9);
                let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(at..at, bytes);
            }
            3 if len > 0 => {
                let end = (at + rng.random_range(1..17)).min(len);
                v.drain(at..end);
            }
            4 if len > 0 => {
                let end = (at + rng.random_range(1..33)).min(len);
                let chunk = v[at..end].to_vec();
                v.splice(at..at, chunk);
            }
            5 => v.truncate(at),
            6 => {
                let other = &seeds[rng.random_range(0..seeds.len())];
                let from = if other.is_empty() { 0 } else { rng.random_range(0..other.len()) };
                v.truncate(at);
                v.extend_from_slice(&other[from..]);
            }
            _ if len >= 4 => {
                let at = rng.random_range(0..=len - 4);
                let w = INTERESTING_WORDS[rng.random_range(0..INTERESTING_WORDS.len())];
                v[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
            _ => v.push(rng.random()),
        }
    }
    v
}

/// A text mutation: a number or a word replaced by an interesting token, a
/// line dropped or repeated; else a byte mutation.
fn mutate_text(rng: &mut Pcg64, seeds: &[Vec<u8>]) -> Vec<u8> {
    if rng.random_bool(0.5) {
        return mutate_bytes(rng, seeds);
    }
    let text = String::from_utf8_lossy(&seeds[rng.random_range(0..seeds.len())]).into_owned();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..rng.random_range(1..4) {
        if lines.is_empty() {
            break;
        }
        let k = rng.random_range(0..lines.len());
        match rng.random_range(0..4) {
            0 => {
                lines.remove(k);
            }
            1 => {
                let l = lines[k].clone();
                lines.insert(k, l);
            }
            _ => {
                // Replace one run of digits (a number, an index) with a token.
                let l = &lines[k];
                let starts: Vec<usize> = l
                    .char_indices()
                    .filter(|&(i, c)| c.is_ascii_digit() && (i == 0 || !l.as_bytes()[i - 1].is_ascii_digit()))
                    .map(|(i, _)| i)
                    .collect();
                if starts.is_empty() {
                    continue;
                }
                let s = starts[rng.random_range(0..starts.len())];
                let e = l[s..]
                    .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e'))
                    .map_or(l.len(), |x| s + x);
                let token = INTERESTING_TEXT[rng.random_range(0..INTERESTING_TEXT.len())];
                lines[k] = format!("{}{}{}", &l[..s], token, &l[e..]);
            }
        }
    }
    lines.join("\n").into_bytes()
}

/// Feeds `handler` `n` inputs: a tenth random bytes, the rest mutations of
/// the seeds; the seeds themselves first. Returns how many were accepted.
fn fuzz(
    name: &str,
    n: usize,
    seeds: &[Vec<u8>],
    text: bool,
    handler: fn(&[u8]) -> Result<usize, String>,
) -> usize {
    let mut rng = Pcg64::seed_from_u64(0xF022 ^ name.len() as u64);
    let started = std::time::Instant::now();
    let mut accepted = 0;
    for k in 0..n {
        let input = if k < seeds.len() {
            seeds[k].clone()
        } else if rng.random_bool(0.1) {
            let len = rng.random_range(0..300);
            (0..len).map(|_| rng.random()).collect()
        } else if text {
            mutate_text(&mut rng, seeds)
        } else {
            mutate_bytes(&mut rng, seeds)
        };
        match std::panic::catch_unwind(|| handler(&input)) {
            Ok(Ok(_)) => accepted += 1,
            Ok(Err(e)) if e.starts_with(inputs::BROKEN) => panic!(
                "{name}: input {k}: {e}: {:?}",
                String::from_utf8_lossy(&input).chars().take(2000).collect::<String>()
            ),
            Ok(Err(_refusal)) => {}
            Err(_) => panic!(
                "{name}: input {k} panicked: {:?}",
                String::from_utf8_lossy(&input).chars().take(2000).collect::<String>()
            ),
        }
    }
    eprintln!("{name}: {n} inputs, {accepted} accepted, {:.1} s", started.elapsed().as_secs_f64());
    accepted
}

fn frame(msg: &mav::MavMessage) -> Vec<u8> {
    encode(1, 1, 7, msg)
}

#[test]
fn mavlink_datagrams() {
    use mav::MavMessage as M;
    let msgs = [
        M::HEARTBEAT(mav::HEARTBEAT_DATA {
            autopilot: mav::MavAutopilot::MAV_AUTOPILOT_PX4,
            mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
            custom_mode: 6 << 16,
            ..Default::default()
        }),
        M::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
            x: 1.0,
            y: 2.0,
            z: -10.0,
            ..Default::default()
        }),
        M::GLOBAL_POSITION_INT(mav::GLOBAL_POSITION_INT_DATA {
            lat: 473_977_420,
            lon: 85_455_940,
            alt: 488_000,
            ..Default::default()
        }),
        M::SYS_STATUS(mav::SYS_STATUS_DATA {
            voltage_battery: 16_000,
            battery_remaining: 80,
            ..Default::default()
        }),
        M::WIND(mav::WIND_DATA { direction: 270.0, speed: 3.0, speed_z: 0.0 }),
        M::WIND_COV(mav::WIND_COV_DATA { wind_x: 1.0, wind_y: -2.0, ..Default::default() }),
        M::NAMED_VALUE_INT(mav::NAMED_VALUE_INT_DATA {
            time_boot_ms: 1000,
            value: 3,
            name: "GAS_HITS".into(),
        }),
        M::NAMED_VALUE_FLOAT(mav::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: 1000,
            value: 3.0,
            name: "GAS_HITS".into(),
        }),
        M::COMMAND_ACK(mav::COMMAND_ACK_DATA {
            command: mav::MavCmd::MAV_CMD_NAV_TAKEOFF,
            result: mav::MavResult::MAV_RESULT_ACCEPTED,
            ..Default::default()
        }),
        M::EXTENDED_SYS_STATE(mav::EXTENDED_SYS_STATE_DATA {
            landed_state: mav::MavLandedState::MAV_LANDED_STATE_IN_AIR,
            ..Default::default()
        }),
        M::STATUSTEXT(mav::STATUSTEXT_DATA {
            severity: mav::MavSeverity::MAV_SEVERITY_INFO,
            text: "Takeoff complete".into(),
            ..Default::default()
        }),
    ];
    let mut seeds: Vec<Vec<u8>> = msgs.iter().map(frame).collect();
    // Several frames in one datagram, as routers send them.
    seeds.push(seeds.concat());
    let accepted = fuzz("mavlink datagram", inputs_per_handler(), &seeds, false, inputs::mavlink_datagram);
    assert!(accepted > seeds.len(), "the seeds and some mutations decode");
}

fn observation() -> FleetMessage {
    FleetMessage::Observation(SharedObservation {
        origin: 2,
        seq: 4,
        cell: [10, 3],
        hits: 2,
        hits_raw: 2.0,
        pos_m: [30.0, -10.0, -10.0],
        t_s: 55.5,
    })
}

fn summary() -> FleetMessage {
    FleetMessage::Summary(Summary {
        origin: 2,
        taken: 5,
        claim: Some([10, 4]),
        sure: false,
        leaving: false,
        spent: false,
        have: vec![(2, 5), (3, 4)],
    })
}

#[test]
fn fleet_payloads() {
    let seeds: Vec<Vec<u8>> = [observation(), summary()].iter().map(|m| m.encode(0x1234_5678)).collect();
    let accepted = fuzz("fleet payload", inputs_per_handler(), &seeds, false, inputs::fleet_payload);
    assert!(accepted >= 2, "the seeds decode");
}

#[test]
fn fleet_tunnel_frames() {
    let mut signer = TunnelSigner::new(inputs::FUZZ_KEY, 0, 2, 191);
    let mut seeds: Vec<Vec<u8>> = [observation(), summary()]
        .iter()
        .map(|m| signer.encode(PAYLOAD_TYPE, &m.encode(0x1234_5678)))
        .collect();
    seeds.push(signer.encode_unsigned(PAYLOAD_TYPE, &observation().encode(0x1234_5678)));
    let accepted = fuzz("fleet tunnel frame", inputs_per_handler(), &seeds, false, inputs::tunnel_frame);
    assert!(accepted >= 2, "the signed seeds verify and decode");
}

#[test]
fn sensor_lines() {
    let seeds: Vec<Vec<u8>> = ["3\n", "0\n12\n4\n", "-7\n", "nan\n", "2.5\n", "2147483647\n", "\n\n1\n"]
        .map(|s| s.as_bytes().to_vec())
        .into();
    fuzz("sensor lines", inputs_per_handler(), &seeds, true, inputs::sensor_lines);
}

#[test]
fn config_files() {
    let root = env!("CARGO_MANIFEST_DIR");
    let seeds: Vec<Vec<u8>> = ["docs/px4.toml", "docs/ardupilot.toml"]
        .iter()
        .map(|p| std::fs::read(format!("{root}/{p}")).unwrap())
        .chain(std::iter::once(b"[model]\ngrid_size = 21\n[survey]\npolicy = \"infotaxis\"\n".to_vec()))
        .collect();
    let accepted = fuzz("config file", inputs_per_handler(), &seeds, true, inputs::config_file);
    assert!(accepted >= seeds.len(), "the shipped configs parse");
}

/// A real flight's log, flown on the paused clock on the default belief,
/// cut to 30 moves: every record kind is there, and each fuzzed input parses
/// a fifth of a full survey's log.
fn flown_log() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.jsonl");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build().unwrap();
    rt.block_on(async {
        let opts = plumepilot::demo::DemoOptions {
            seed: 3,
            speedup: 25.0,
            log: log.clone(),
            survey: plumepilot::mission::config::SurveySection {
                stop: plumepilot::config::StopRule {
                    max_steps: 30,
                    ..plumepilot::config::StopRule::default()
                },
                ..plumepilot::mission::config::SurveySection::default()
            },
            ..plumepilot::demo::DemoOptions::default()
        };
        plumepilot::demo::run(&opts, tokio_util::sync::CancellationToken::new(), |_| {}).await.unwrap();
    });
    std::fs::read(&log).unwrap()
}

#[test]
fn flight_logs() {
    let log = flown_log();
    assert!(inputs::flight_log(&log).is_ok(), "the flown log replays");
    // Seeds: the whole log, and its first lines only (a log cut short).
    let text = String::from_utf8(log.clone()).unwrap();
    let head: String = text.lines().take(6).collect::<Vec<_>>().join("\n");
    let seeds = vec![log, head.into_bytes()];
    let accepted = fuzz("flight log", inputs_per_handler(), &seeds, true, inputs::flight_log);
    assert!(accepted >= 1, "{accepted}");
}

#[test]
fn onnx_files() {
    let root = env!("CARGO_MANIFEST_DIR");
    // The smallest shipped net (40 kB) and one cut to its first 2 kB.
    let cnn = std::fs::read(format!("{root}/models/cnn.onnx")).unwrap();
    let seeds = vec![cnn.clone(), cnn[..2048].to_vec()];
    // Up to the build: decoding, metadata, signature, input shapes.
    let accepted = fuzz("onnx header", inputs_per_handler(), &seeds, false, inputs::onnx_header);
    assert!(accepted >= 1, "the shipped model passes its checks");
    // Through tract's analysis and the plans: a few hundred, each a model load.
    let accepted = fuzz("onnx model", 300, &seeds, false, inputs::onnx_model);
    assert!(accepted >= 1, "the shipped model loads");
}

/// Found by `cargo fuzz run onnx_model` (docs/testing.md): a CNN whose
/// StridedSlice has a zero step makes tract-core 0.23.10 divide by zero
/// while it analyses the graph. The file is refused, the daemon lives.
#[test]
fn a_model_that_panics_tract_is_refused() {
    let root = env!("CARGO_MANIFEST_DIR");
    let bytes = std::fs::read(format!("{root}/tests/data/fuzz/onnx-strided-slice-zero-step.onnx")).unwrap();
    let refusal = inputs::onnx_model(&bytes).expect_err("refused");
    assert!(refusal.contains("tract failed on this graph"), "{refusal}");
}
