//! MAVLink framing: the only module besides the message builders that deals
//! with bytes on the wire.

pub use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, SigningData};

/// Encodes one MAVLink 2 frame.
pub fn encode(system_id: u8, component_id: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
    encode_signed(system_id, component_id, sequence, msg, None)
}

/// Encodes one MAVLink 2 frame, signed when `signing` is given.
pub fn encode_signed(
    system_id: u8,
    component_id: u8,
    sequence: u8,
    msg: &MavMessage,
    signing: Option<&SigningData>,
) -> Vec<u8> {
    let header = MavHeader { system_id: u32::from(system_id), component_id, sequence };
    let mut out = Vec::with_capacity(80);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_versioned_msg_signed(&mut out, MavlinkVersion::V2, header, msg, signing);
    out
}

/// A decoded frame: sender system and component, and the message.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// The message.
    pub msg: MavMessage,
    /// Index of the endpoint (the autopilot's "serial port") it arrived on;
    /// 0 where no endpoint is involved.
    pub port: usize,
}

/// Decodes every valid MAVLink 1 or 2 frame in a datagram; bytes that are
/// not a valid frame (bad CRC, unknown message, junk) are skipped.
pub fn decode_datagram(buf: &[u8]) -> Vec<Frame> {
    decode_datagram_signed(buf, None)
}

/// [`decode_datagram`], keeping only frames whose signature verifies when
/// `signing` is given (unsigned ones too if its configuration allows).
pub fn decode_datagram_signed(buf: &[u8], signing: Option<&SigningData>) -> Vec<Frame> {
    let mut reader = MavlinkReader::new(buf);
    let mut frames = Vec::new();
    // Each iteration consumes at least one byte or ends the datagram.
    for _ in 0..buf.len() {
        match reader.read_any_message_signed::<MavMessage>(signing) {
            Ok((h, msg)) => frames.push(Frame {
                system_id: h.system_id as u8,
                component_id: h.component_id,
                msg,
                port: 0,
            }),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => continue,
        }
    }
    frames
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::HEARTBEAT_DATA;

    #[test]
    fn round_trip_and_junk() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut buf = vec![0x55, 0xFD, 0x00];
        buf.extend(encode(7, 1, 3, &hb));
        buf.extend(encode(7, 1, 4, &hb));
        let frames = decode_datagram(&buf);
        assert_eq!(frames.len(), 2);
        assert_eq!((frames[0].system_id, frames[0].component_id), (7, 1));
    }
}
