//! MAVLink 2 TUNNEL (385) frames with a private `payload_type`, signed and
//! verified with a key of their own (the fleet's).
//!
//! rust-mavlink decodes TUNNEL's `payload_type` into an enum of the
//! registered types, so a private type (32768 and above) does not decode:
//! these frames are built and checked at the byte level here, with the
//! crate's CRC, signing and raw-frame reader.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavlinkReader, MavlinkVersion, Message};
use std::collections::HashMap;

/// TUNNEL's message id.
pub const TUNNEL_ID: u32 = 385;
/// TUNNEL's fields before the payload: `payload_type` (u16),
/// `target_system`, `target_component`, `payload_length`.
const FIXED: usize = 5;
/// The payload's capacity, bytes.
pub const TUNNEL_PAYLOAD_MAX: usize = 128;
/// MAVLink 2's "signed" incompatibility flag.
const IFLAG_SIGNED: u8 = 0x01;
/// A new stream may start at most this long before the newest timestamp
/// seen (MAVLink's rule), in 10 µs units: one minute.
const NEW_STREAM_SLACK: u64 = 60 * 100_000;

/// A verified TUNNEL frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TunnelFrame {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// `payload_type`.
    pub payload_type: u16,
    /// `target_system` (0 = broadcast).
    pub target_system: u8,
    /// The payload's first `payload_length` bytes.
    pub payload: Vec<u8>,
}

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TunnelRefusal {
    /// Not a whole, CRC-valid MAVLink 2 TUNNEL frame.
    #[error("not a valid MAVLink 2 TUNNEL frame")]
    Malformed,
    /// No signature.
    #[error("unsigned")]
    Unsigned,
    /// The signature does not match the key.
    #[error("wrong signature")]
    BadSignature,
    /// The timestamp is not newer than the last one of its stream.
    #[error("replayed (old signature timestamp)")]
    Replayed,
    /// `payload_length` is larger than the payload.
    #[error("payload length {0} above 128")]
    Length(u8),
}

/// Encodes and signs TUNNEL frames as one (system, component).
pub struct TunnelSigner {
    signing: mavlink::SigningData,
    system_id: u8,
    component_id: u8,
    sequence: u8,
}

impl TunnelSigner {
    /// A signer with the 32-byte `key`, signing as `link_id`.
    pub fn new(key: [u8; 32], link_id: u8, system_id: u8, component_id: u8) -> Self {
        let signing =
            mavlink::SigningData::from_config(mavlink::SigningConfig::new(key, link_id, true, false));
        TunnelSigner { signing, system_id, component_id, sequence: 0 }
    }

    /// One signed broadcast TUNNEL frame carrying `payload` (at most 128
    /// bytes; longer is cut).
    pub fn encode(&mut self, payload_type: u16, payload: &[u8]) -> Vec<u8> {
        self.frame(payload_type, payload, true)
    }

    /// The same frame without a signature (what a peer without the key
    /// sends; for tests and tools).
    pub fn encode_unsigned(&mut self, payload_type: u16, payload: &[u8]) -> Vec<u8> {
        self.frame(payload_type, payload, false)
    }

    fn frame(&mut self, payload_type: u16, payload: &[u8], signed: bool) -> Vec<u8> {
        let header = [self.system_id, self.component_id, self.sequence];
        self.sequence = self.sequence.wrapping_add(1);
        tunnel_frame(header, payload_type, payload, signed.then_some(&self.signing))
    }
}

/// The `payload_type` of a raw MAVLink 2 TUNNEL frame, read before any
/// check (to leave other applications' tunnels alone); `None` if `bytes`
/// is not a MAVLink 2 frame long enough to hold one.
pub fn raw_payload_type(bytes: &[u8]) -> Option<u16> {
    const HEADER: usize = 10;
    if bytes.first() != Some(&0xFD) || bytes.len() < HEADER + 1 {
        return None;
    }
    // MAVLink 2 trims trailing zero bytes: a missing high byte is 0.
    let len = usize::from(bytes[1]);
    let hi = if len >= 2 { bytes.get(HEADER + 1).copied().unwrap_or(0) } else { 0 };
    Some(u16::from_le_bytes([bytes[HEADER], hi]))
}

/// One broadcast TUNNEL frame from `[system, component, sequence]`
/// carrying `payload` (at most 128 bytes; longer is cut), signed when
/// `signing` is given.
pub fn tunnel_frame(
    header: [u8; 3],
    payload_type: u16,
    payload: &[u8],
    signing: Option<&mavlink::SigningData>,
) -> Vec<u8> {
    let n = payload.len().min(TUNNEL_PAYLOAD_MAX);
    let mut body = Vec::with_capacity(FIXED + n);
    body.extend_from_slice(&payload_type.to_le_bytes());
    body.extend_from_slice(&[0, 0, n as u8]);
    body.extend_from_slice(&payload[..n]);
    // MAVLink 2 drops trailing zero bytes of a payload (keeping one).
    while body.len() > 1 && body.last() == Some(&0) {
        body.pop();
    }
    let id = TUNNEL_ID.to_le_bytes();
    let flags = if signing.is_some() { IFLAG_SIGNED } else { 0 };
    let mut frame =
        vec![0xFD, body.len() as u8, flags, 0, header[2], header[0], header[1], id[0], id[1], id[2]];
    frame.extend_from_slice(&body);
    let crc = mavlink::calculate_crc(&frame[1..], MavMessage::extra_crc(TUNNEL_ID));
    frame.extend_from_slice(&crc.to_le_bytes());
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..frame.len()].copy_from_slice(&frame);
    if let Some(s) = signing {
        s.sign_message(&mut raw);
    }
    raw.raw_bytes().to_vec()
}

/// Checks TUNNEL frames against the key: the signature, and a timestamp
/// newer than the last accepted of its (link, system, component) stream.
pub struct TunnelVerifier {
    key: [u8; 32],
    streams: HashMap<(u8, u32, u8), u64>,
    newest: u64,
}

impl TunnelVerifier {
    /// A verifier for `key`.
    pub fn new(key: [u8; 32]) -> Self {
        TunnelVerifier { key, streams: HashMap::new(), newest: 0 }
    }

    /// Verifies one frame's bytes.
    pub fn verify(&mut self, bytes: &[u8]) -> Result<TunnelFrame, TunnelRefusal> {
        let mut reader = MavlinkReader::new(bytes);
        let raw = match reader.read_raw_message::<MavMessage>(MavlinkVersion::V2) {
            Ok(MAVLinkMessageRaw::V2(raw)) if raw.message_id() == TUNNEL_ID => raw,
            _ => return Err(TunnelRefusal::Malformed),
        };
        if raw.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Err(TunnelRefusal::Unsigned);
        }
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key, &mut sig);
        if sig != raw.signature_value() {
            return Err(TunnelRefusal::BadSignature);
        }
        let ts = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        let fresh = match self.streams.get(&stream) {
            Some(&last) => ts > last,
            None => ts + NEW_STREAM_SLACK >= self.newest,
        };
        if !fresh {
            return Err(TunnelRefusal::Replayed);
        }
        let mut body = [0u8; FIXED + TUNNEL_PAYLOAD_MAX];
        let p = raw.payload();
        let n = p.len().min(body.len());
        body[..n].copy_from_slice(&p[..n]);
        let len = body[4];
        if usize::from(len) > TUNNEL_PAYLOAD_MAX {
            return Err(TunnelRefusal::Length(len));
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        Ok(TunnelFrame {
            system_id: raw.system_id() as u8,
            component_id: raw.component_id(),
            payload_type: u16::from_le_bytes([body[0], body[1]]),
            target_system: body[2],
            payload: body[FIXED..FIXED + usize::from(len)].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_payload_type_reads_from_the_raw_frame() {
        let map = tunnel_frame([1, 191, 7], 0x8051, &[1, 2, 3], None);
        assert_eq!(raw_payload_type(&map), Some(0x8051));
        // A payload whose type's high byte is zero and trimmed.
        let low = tunnel_frame([1, 191, 8], 0x0005, &[], None);
        assert_eq!(raw_payload_type(&low), Some(5));
        assert_eq!(raw_payload_type(&[0xFE, 9, 0]), None, "MAVLink 1");
        assert_eq!(raw_payload_type(&[]), None);
    }

    #[test]
    fn signed_frames_round_trip_and_forgeries_are_refused() {
        let key = [7u8; 32];
        let mut tx = TunnelSigner::new(key, 0, 2, 191);
        let mut rx = TunnelVerifier::new(key);
        let payload = [1u8, 2, 3, 0, 0];
        let a = tx.encode(32848, &payload);
        let f = rx.verify(&a).unwrap();
        assert_eq!((f.system_id, f.component_id, f.payload_type), (2, 191, 32848));
        assert_eq!(f.payload, payload);
        // The same frame again is a replay.
        assert_eq!(rx.verify(&a), Err(TunnelRefusal::Replayed));
        // Another key's signature is wrong.
        let mut forger = TunnelSigner::new([8u8; 32], 0, 2, 191);
        assert_eq!(rx.verify(&forger.encode(32848, &payload)), Err(TunnelRefusal::BadSignature));
        // A flipped payload bit breaks the CRC.
        let mut b = tx.encode(32848, &payload);
        b[12] ^= 1;
        assert_eq!(rx.verify(&b), Err(TunnelRefusal::Malformed));
        assert_eq!(rx.verify(&[0xFD, 1, 2]), Err(TunnelRefusal::Malformed));
        // The next genuine frame still passes.
        assert!(rx.verify(&tx.encode(32848, &payload)).is_ok());
        assert_eq!(rx.verify(&tx.encode_unsigned(32848, &payload)), Err(TunnelRefusal::Unsigned));
    }
}
