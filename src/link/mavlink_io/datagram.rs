//! One UDP datagram's frames, and the whole inbound path of one datagram
//! as a pure function (for the fuzz targets and the seeded fuzz tests).

use super::super::{Inbound, sanity};
use super::convert::to_inbound;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;

/// What one datagram held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Frames {
    /// CRC-valid frames handed over.
    pub good: u64,
    /// Frames with a valid CRC that were refused (signature, length).
    pub bad: u64,
    /// The datagram held bytes but no valid frame (noise, a frame cut
    /// short or with a broken CRC: the reader skips those to the next
    /// start byte).
    pub junk: bool,
}

/// Reads every MAVLink frame in one datagram, handing each CRC-valid one
/// (signed where `signing` asks) to `each`.
pub fn frames(
    datagram: &[u8],
    signing: Option<&mavlink::SigningData>,
    mut each: impl FnMut(&mavlink::MAVLinkMessageRaw),
) -> Frames {
    let mut got = Frames::default();
    let mut reader = mavlink::MavlinkReader::new(datagram);
    for _ in 0..datagram.len() {
        match reader.read_any_raw_message_signed::<MavMessage>(signing) {
            Ok(raw) => {
                got.good += 1;
                each(&raw);
            }
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => got.bad += 1,
        }
    }
    // Nothing usable in a non-empty datagram: noise or a truncated frame.
    got.junk = !datagram.is_empty() && got.good == 0 && got.bad == 0;
    got
}

/// What the link makes of one datagram from the autopilot `our_sys`:
/// the frames' tally, the messages it would deliver (after the sanity
/// check), and the telemetry samples it would refuse.
pub fn decode_datagram(datagram: &[u8], our_sys: u8) -> (Frames, Vec<Inbound>, Vec<sanity::BadTelemetry>) {
    let (mut delivered, mut refused) = (Vec::new(), Vec::new());
    let mut undecodable = 0;
    let mut got = frames(datagram, None, |raw| {
        use mavlink::Message;
        let Ok(msg) = MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) else {
            undecodable += 1;
            return;
        };
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        let Some(inbound) = to_inbound(&header, msg, our_sys, 191) else { return };
        match sanity::check(inbound) {
            Ok(m) => delivered.push(m),
            Err((kept, bad)) => {
                refused.push(bad);
                delivered.extend(kept);
            }
        }
    });
    got.bad += undecodable;
    (got, delivered, refused)
}
