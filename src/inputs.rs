//! Every inbound path of the daemon as a function of bytes, for the fuzz
//! targets (`tests/fuzz`, `cargo fuzz`) and the seeded fuzz tests
//! (`tests/fuzz_inputs.rs`): MAVLink datagrams into the link and the
//! vehicle's state, fleet TUNNEL frames and payloads, sensor serial lines
//! and readings, configuration files, flight logs as `--resume` and
//! `replay` read them, and ONNX value nets.
//!
//! Each returns `Ok` with what it made of the input or the refusal as the
//! typed error's message; none may panic or hang on any input. An error
//! that starts with [`BROKEN`] is not a refusal but a broken invariant:
//! the fuzzers fail on it.

use crate::link::mavlink_io::{decode_datagram, tunnel};
use crate::mission::config::FileConfig;
use crate::mission::fleet::payload::{Expect, FleetMessage};
use crate::mission::flightlog::{self, LogRecord};
use crate::mission::refusals;
use crate::vehicle::Telemetry;
use std::sync::OnceLock;

/// The prefix of an error that is a bug, not a refusal.
pub const BROKEN: &str = "broken invariant: ";

/// The system id the fuzzed link takes for its autopilot.
pub const FUZZ_SYSTEM_ID: u8 = 1;
/// The key the fuzzed fleet link verifies with.
pub const FUZZ_KEY: [u8; 32] = [7; 32];

/// One datagram through the link (framing, decoding, the sanity check)
/// and into the vehicle's telemetry; how many messages were delivered.
pub fn mavlink_datagram(bytes: &[u8]) -> Result<usize, String> {
    let (_, delivered, _) = decode_datagram(bytes, FUZZ_SYSTEM_ID);
    let mut t = Telemetry::default();
    for m in &delivered {
        t.apply(m.clone());
    }
    // What the mission reads of the state must stay finite once refused.
    if let Some((p, _)) = t.pos_m
        && !p.iter().all(|x| x.is_finite())
    {
        return Err(format!("{BROKEN}a non-finite position reached the vehicle's state: {p:?}"));
    }
    Ok(delivered.len())
}

/// One TUNNEL frame through the fleet's verifier and payload decoder.
pub fn tunnel_frame(bytes: &[u8]) -> Result<usize, String> {
    let mut v = tunnel::TunnelVerifier::new(FUZZ_KEY);
    let frame = v.verify(bytes).map_err(|e| format!("{e:?}"))?;
    fleet_payload_from(&frame.payload, frame.system_id)
}

/// A fleet payload (as a verified TUNNEL carries it) from system 2.
pub fn fleet_payload(bytes: &[u8]) -> Result<usize, String> {
    fleet_payload_from(bytes, 2)
}

fn fleet_payload_from(bytes: &[u8], sender: u8) -> Result<usize, String> {
    let expect = Expect { fingerprint: 0x1234_5678, grid_size: 21, n_hits: 9 };
    FleetMessage::decode(bytes, sender, &expect).map(|_| bytes.len()).map_err(|e| e.to_string())
}

/// Serial sensor lines, each parsed and checked as the mission checks a
/// reading; how many were accepted.
pub fn sensor_lines(bytes: &[u8]) -> Result<usize, String> {
    let text = String::from_utf8_lossy(bytes);
    let mut clock = crate::mission::timing::SensorClock::default();
    let mut ok = 0;
    for (k, line) in text.lines().enumerate() {
        let hits = crate::sensor::parse_line(line);
        let fine = refusals::check_value(hits, 1000.0).is_ok();
        // A stamp of sorts: the line number against a clock that drifts.
        let ahead = clock.stamp(k as f64 * 1.1, hits.abs().min(1e9), 1.0, 1.0).is_err();
        ok += usize::from(fine && !ahead);
    }
    Ok(ok)
}

/// A configuration file.
pub fn config_file(bytes: &[u8]) -> Result<usize, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| e.to_string())?;
    let cfg = FileConfig::from_toml(text, "fuzz.toml").map_err(|e| e.to_string())?;
    Ok(cfg.model.grid_size)
}

struct Replayer {
    cfg: FileConfig,
    kernel: crate::model::HitKernel,
    spec: crate::policy::PolicySpec,
}

fn replayer() -> Result<&'static Replayer, String> {
    static R: OnceLock<Result<Replayer, String>> = OnceLock::new();
    R.get_or_init(|| {
        // The paper's belief: its kernel is small enough to copy per input.
        let mut cfg = FileConfig::default();
        cfg.belief.kind = crate::config::BeliefKind::Paper;
        let kernel = crate::mission::wind::kernel_for(&cfg, None).map_err(|e| e.to_string())?;
        let spec = cfg.survey.policy_spec(&cfg.model, &cfg.belief, &kernel).map_err(|e| e.to_string())?;
        Ok(Replayer { cfg, kernel, spec })
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// A flight log as `--resume` and `replay` read it: parsed, its grid
/// found, its fleet observations gathered, and its observations replayed
/// through the belief and the policy; how many records it had.
pub fn flight_log(bytes: &[u8]) -> Result<usize, String> {
    let text = String::from_utf8_lossy(bytes);
    let records = flightlog::parse_log(&text, "fuzz.jsonl").map_err(|e| e.to_string())?;
    let _ = flightlog::survey_grid(&records);
    let _ = crate::mission::fleet_observations(1, &records);
    let r = replayer()?;
    let start = r.cfg.start_cell();
    let start = crate::grid::Cell::new(start[0], start[1]);
    let plan = r.cfg.plan();
    crate::mission::survey::Survey::replay(r.kernel.clone(), &r.spec, start, plan, 1, &records)
        .map_err(|e| e.to_string())?;
    Ok(records.iter().filter(|r| matches!(r, LogRecord::Observation { .. })).count())
}

/// The paper's configuration (the belief of `models/cnn.onnx`), as the
/// value-net policy checks a model against it.
fn paper_signature() -> Result<&'static crate::valuenet::Signature, String> {
    static S: OnceLock<Result<crate::valuenet::Signature, String>> = OnceLock::new();
    S.get_or_init(|| {
        let mut cfg = FileConfig::default();
        cfg.belief.kind = crate::config::BeliefKind::Paper;
        let kernel = crate::mission::wind::kernel_for(&cfg, None).map_err(|e| e.to_string())?;
        Ok(crate::valuenet::Signature::of(&cfg.model, &kernel))
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// An ONNX file as the value-net policy loads it for the paper's
/// configuration, up to and including building its plans.
pub fn onnx_model(bytes: &[u8]) -> Result<usize, String> {
    let signature = paper_signature()?;
    crate::valuenet::ValueNet::from_bytes(bytes, "fuzz.onnx", signature)
        .map(|n| n.input_len())
        .map_err(|e| e.to_string())
}

/// An ONNX file up to the point where the net would be built: decoding,
/// the metadata and its signature, the inputs' names and shapes. Cheap
/// enough for a hundred thousand inputs a minute.
pub fn onnx_header(bytes: &[u8]) -> Result<usize, String> {
    let signature = paper_signature()?;
    crate::valuenet::ValueNet::check_bytes(bytes, "fuzz.onnx", signature)
        .map(|()| 0)
        .map_err(|e| e.to_string())
}
