//! The fleet's messages, as the payload of a MAVLink 2 TUNNEL (385) with the
//! private `payload_type` [`PAYLOAD_TYPE`]; the layout is documented like a
//! dialect message in `docs/fleet.md`. All integers and floats are
//! little-endian.
//!
//! Decoding refuses anything that is not exactly a message of this version
//! (length, kind, a cell outside the grid, a hit count out of range, NaN or
//! negative values, an origin that is not the frame's sender, another
//! model's fingerprint): such a message never reaches a belief.

use serde::{Deserialize, Serialize};

/// TUNNEL `payload_type` of plumepilot's fleet messages (private range).
pub const PAYLOAD_TYPE: u16 = 0x8050;
/// Payload version.
pub const VERSION: u8 = 1;
/// Bytes of an observation.
pub const OBSERVATION_LEN: usize = 40;
/// Bytes of a summary before its `have` entries.
const SUMMARY_FIXED: usize = 15;
/// At most this many `have` entries in a summary (the fleet is at most 16).
pub const MAX_MEMBERS: usize = 16;

const KIND_OBSERVATION: u8 = 1;
const KIND_SUMMARY: u8 = 2;
const NO_CELL: u8 = 255;

/// One observation as the fleet shares it: who took it, its place in the
/// origin's sequence, and what the belief uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SharedObservation {
    /// System id of the vehicle that took it.
    pub origin: u8,
    /// The origin's observation index (0 = its start observation).
    pub seq: u32,
    /// The cell `[i, j]` it was taken from.
    pub cell: [usize; 2],
    /// The hit count the belief uses (rounded and clipped).
    pub hits: usize,
    /// The reading as the sensor sent it (f32 on the wire).
    pub hits_raw: f64,
    /// Measured position at the sample, the origin's local NED metres (f32).
    pub pos_m: [f64; 3],
    /// The origin's mission seconds at the sample.
    pub t_s: f64,
}

/// A member's state, sent every second and after every decision: its
/// claim, whether it is done, and which observations it has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    /// Sender system id.
    pub origin: u8,
    /// Observations the sender has taken itself.
    pub taken: u32,
    /// The cell it is at or flying to.
    pub claim: Option<[usize; 2]>,
    /// Its copy of the shared belief is sure: the survey ends.
    pub sure: bool,
    /// It has ended its survey and is leaving (returning or landing).
    pub leaving: bool,
    /// Its budget (moves or flight time) is spent: the survey ends.
    pub spent: bool,
    /// For each origin, how many of its observations (from 0, without a
    /// gap) the sender holds.
    pub have: Vec<(u8, u32)>,
}

/// A fleet message.
#[derive(Debug, Clone, PartialEq)]
pub enum FleetMessage {
    /// An observation.
    Observation(SharedObservation),
    /// A member's state.
    Summary(Summary),
}

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PayloadError {
    /// Another payload version.
    #[error("unknown payload version {0}")]
    Version(u8),
    /// Another message kind.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// The wrong length for its kind.
    #[error("wrong length {len} (expected {expected})")]
    Length {
        /// Bytes received.
        len: usize,
        /// Bytes the kind has.
        expected: usize,
    },
    /// Built for another model, belief or grid.
    #[error("fingerprint {0:08x} is another configuration's")]
    Fingerprint(u32),
    /// The origin field is not the frame's sender.
    #[error("origin {origin} sent by system {sender}")]
    Origin {
        /// The field.
        origin: u8,
        /// The frame's system id.
        sender: u8,
    },
    /// A cell outside the grid.
    #[error("cell ({0}, {1}) outside the grid")]
    Cell(usize, usize),
    /// A hit count the belief cannot take.
    #[error("hit count {0} out of range")]
    Hits(usize),
    /// NaN, infinite or negative where that cannot be.
    #[error("{0} is not a finite, non-negative value")]
    Value(&'static str),
}

/// What decoding checks against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expect {
    /// The fingerprint of this configuration ([`super::fingerprint`]).
    pub fingerprint: u32,
    /// Cells per side.
    pub grid_size: usize,
    /// Observable hit values.
    pub n_hits: usize,
}

impl FleetMessage {
    /// The payload bytes.
    pub fn encode(&self, fingerprint: u32) -> Vec<u8> {
        let mut b = vec![VERSION];
        match self {
            FleetMessage::Observation(o) => {
                b.extend_from_slice(&[KIND_OBSERVATION, o.origin]);
                b.extend_from_slice(&o.seq.to_le_bytes());
                b.extend_from_slice(&fingerprint.to_le_bytes());
                b.extend_from_slice(&[o.cell[0] as u8, o.cell[1] as u8]);
                b.extend_from_slice(&(o.hits.min(u16::MAX as usize) as u16).to_le_bytes());
                b.extend_from_slice(&(o.hits_raw as f32).to_le_bytes());
                for x in o.pos_m {
                    b.extend_from_slice(&(x as f32).to_le_bytes());
                }
                b.extend_from_slice(&o.t_s.to_le_bytes());
                b.push(0);
            }
            FleetMessage::Summary(s) => {
                b.extend_from_slice(&[KIND_SUMMARY, s.origin]);
                b.extend_from_slice(&s.taken.to_le_bytes());
                b.extend_from_slice(&fingerprint.to_le_bytes());
                let (i, j) = s.claim.map_or((NO_CELL, NO_CELL), |c| (c[0] as u8, c[1] as u8));
                let flags = u8::from(s.sure) | (u8::from(s.leaving) << 1) | (u8::from(s.spent) << 2);
                b.extend_from_slice(&[i, j, flags]);
                let have = &s.have[..s.have.len().min(MAX_MEMBERS)];
                b.push(have.len() as u8);
                for (sys, n) in have {
                    b.push(*sys);
                    b.extend_from_slice(&n.to_le_bytes());
                }
            }
        }
        b
    }

    /// Decodes and checks a payload sent by system `sender`.
    pub fn decode(b: &[u8], sender: u8, expect: &Expect) -> Result<Self, PayloadError> {
        if b.len() < 2 {
            return Err(PayloadError::Length { len: b.len(), expected: OBSERVATION_LEN });
        }
        if b[0] != VERSION {
            return Err(PayloadError::Version(b[0]));
        }
        let expected = match b[1] {
            KIND_OBSERVATION => OBSERVATION_LEN,
            KIND_SUMMARY => SUMMARY_FIXED + 5 * usize::from(*b.get(14).unwrap_or(&0)),
            k => return Err(PayloadError::Kind(k)),
        };
        if b.len() != expected || (b[1] == KIND_SUMMARY && usize::from(b[14]) > MAX_MEMBERS) {
            return Err(PayloadError::Length { len: b.len(), expected });
        }
        let u32_at = |k: usize| u32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]);
        let f32_at = |k: usize| f64::from(f32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]));
        let origin = b[2];
        if origin != sender {
            return Err(PayloadError::Origin { origin, sender });
        }
        let fp = u32_at(7);
        if fp != expect.fingerprint {
            return Err(PayloadError::Fingerprint(fp));
        }
        let n = expect.grid_size;
        let cell_ok = |i: u8, j: u8| usize::from(i) < n && usize::from(j) < n;
        if b[1] == KIND_SUMMARY {
            let claim = match (b[11], b[12]) {
                (NO_CELL, NO_CELL) => None,
                (i, j) if cell_ok(i, j) => Some([usize::from(i), usize::from(j)]),
                (i, j) => return Err(PayloadError::Cell(usize::from(i), usize::from(j))),
            };
            let have = (0..usize::from(b[14])).map(|e| (b[15 + 5 * e], u32_at(16 + 5 * e))).collect();
            return Ok(FleetMessage::Summary(Summary {
                origin,
                taken: u32_at(3),
                claim,
                sure: b[13] & 1 != 0,
                leaving: b[13] & 2 != 0,
                spent: b[13] & 4 != 0,
                have,
            }));
        }
        let (i, j) = (b[11], b[12]);
        if !cell_ok(i, j) {
            return Err(PayloadError::Cell(usize::from(i), usize::from(j)));
        }
        let hits = usize::from(u16::from_le_bytes([b[13], b[14]]));
        if hits >= expect.n_hits {
            return Err(PayloadError::Hits(hits));
        }
        let hits_raw = f32_at(15);
        if !(hits_raw.is_finite() && hits_raw >= 0.0) {
            return Err(PayloadError::Value("hits_raw"));
        }
        let pos_m = [f32_at(19), f32_at(23), f32_at(27)];
        if pos_m.iter().any(|x| !x.is_finite()) {
            return Err(PayloadError::Value("pos_m"));
        }
        let t_s = f64::from_le_bytes([b[31], b[32], b[33], b[34], b[35], b[36], b[37], b[38]]);
        if !(t_s.is_finite() && t_s >= 0.0) {
            return Err(PayloadError::Value("t_s"));
        }
        Ok(FleetMessage::Observation(SharedObservation {
            origin,
            seq: u32_at(3),
            cell: [usize::from(i), usize::from(j)],
            hits,
            hits_raw,
            pos_m,
            t_s,
        }))
    }
}

impl SharedObservation {
    /// The observation as the wire carries it (positions and the raw
    /// reading in f32), so a local copy equals every peer's.
    pub fn quantised(mut self) -> Self {
        self.hits_raw = f64::from(self.hits_raw as f32);
        self.pos_m = self.pos_m.map(|x| f64::from(x as f32));
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXPECT: Expect = Expect { fingerprint: 0xABCD_0123, grid_size: 21, n_hits: 6 };

    fn obs() -> SharedObservation {
        SharedObservation {
            origin: 2,
            seq: 7,
            cell: [3, 20],
            hits: 5,
            hits_raw: 5.0,
            pos_m: [1.5, -2.25, -10.0],
            t_s: 12.5,
        }
    }

    #[test]
    fn messages_round_trip() {
        let o = FleetMessage::Observation(obs());
        let b = o.encode(EXPECT.fingerprint);
        assert_eq!(b.len(), OBSERVATION_LEN);
        assert_eq!(FleetMessage::decode(&b, 2, &EXPECT), Ok(o));
        let s = FleetMessage::Summary(Summary {
            origin: 2,
            taken: 9,
            claim: Some([4, 5]),
            sure: true,
            leaving: false,
            spent: true,
            have: vec![(1, 3), (3, 0)],
        });
        assert_eq!(FleetMessage::decode(&s.encode(EXPECT.fingerprint), 2, &EXPECT), Ok(s));
    }

    #[test]
    fn malformed_payloads_are_refused() {
        let good = FleetMessage::Observation(obs()).encode(EXPECT.fingerprint);
        let bad = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            FleetMessage::decode(&b, 2, &EXPECT)
        };
        assert_eq!(bad(&|b| b[0] = 9), Err(PayloadError::Version(9)));
        assert_eq!(bad(&|b| b[1] = 7), Err(PayloadError::Kind(7)));
        assert!(matches!(bad(&|b| b.truncate(39)), Err(PayloadError::Length { .. })));
        assert!(matches!(bad(&|b| b.push(0)), Err(PayloadError::Length { .. })));
        assert_eq!(bad(&|b| b[11] = 21), Err(PayloadError::Cell(21, 20)));
        assert_eq!(bad(&|b| b[13] = 6), Err(PayloadError::Hits(6)));
        assert_eq!(
            bad(&|b| b[15..19].copy_from_slice(&f32::NAN.to_le_bytes())),
            Err(PayloadError::Value("hits_raw"))
        );
        assert_eq!(
            bad(&|b| b[15..19].copy_from_slice(&(-1f32).to_le_bytes())),
            Err(PayloadError::Value("hits_raw"))
        );
        assert_eq!(
            bad(&|b| b[23..27].copy_from_slice(&f32::INFINITY.to_le_bytes())),
            Err(PayloadError::Value("pos_m"))
        );
        assert_eq!(
            bad(&|b| b[31..39].copy_from_slice(&f64::NAN.to_le_bytes())),
            Err(PayloadError::Value("t_s"))
        );
        assert_eq!(bad(&|b| b[7] ^= 1), Err(PayloadError::Fingerprint(0xABCD_0122)));
        assert_eq!(
            FleetMessage::decode(&good, 3, &EXPECT),
            Err(PayloadError::Origin { origin: 2, sender: 3 })
        );
        assert!(FleetMessage::decode(&[], 2, &EXPECT).is_err());
    }
}
