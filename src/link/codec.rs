//! Frame-level MAVLink encoding and decoding on byte buffers (one UDP datagram at a time), so
//! every frame mavid sends or receives is available byte-exact for the tlog, and every bad
//! frame is counted instead of vanishing.
//!
//! Serialisation, CRC and signatures are the `mavlink` crate's (`MAVLinkV2MessageRaw`,
//! `SigningData`); this module only finds frame boundaries in a datagram and classifies what
//! it finds.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningData};

/// MAVLink 1 start byte.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 start byte.
const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: frame is signed.
const IFLAG_SIGNED: u8 = 0x01;

/// Serialise `msg` as one MAVLink 2 frame, signed when `signing` is given.
pub fn encode(header: MavHeader, msg: &MavMessage, signing: Option<&SigningData>) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    match signing {
        Some(s) => {
            raw.serialize_message_for_signing(header, msg);
            s.sign_message(&mut raw);
        }
        None => raw.serialize_message(header, msg),
    }
    raw.raw_bytes().to_vec()
}

/// What one frame found in a datagram turned out to be.
#[derive(Debug)]
pub enum Decoded {
    /// A frame with a valid checksum (and signature, when required) that parsed.
    Message {
        /// Sender ids and sequence.
        header: MavHeader,
        /// The message (boxed: messages are up to 255 bytes, the other variants a few).
        msg: Box<MavMessage>,
        /// Protocol version of the frame.
        version: MavlinkVersion,
        /// Whether the frame carried a (valid) signature.
        signed: bool,
        /// The frame bytes exactly as received.
        bytes: Vec<u8>,
    },
    /// Checksum mismatch (corrupt frame or a message definition that differs).
    BadCrc {
        /// Message id in the frame header.
        message_id: u32,
    },
    /// A message id this dialect does not know (checksum could not be checked).
    UnknownMessage {
        /// Message id in the frame header.
        message_id: u32,
        /// The frame bytes.
        bytes: Vec<u8>,
    },
    /// Checksum fine but the payload did not parse (e.g. an enum value out of range).
    BadPayload {
        /// Message id.
        message_id: u32,
        /// The parser's words.
        reason: String,
    },
    /// Signing is on and the frame was unsigned (or MAVLink 1).
    Unsigned {
        /// Sender system.
        system_id: u32,
    },
    /// Signing is on and the signature or timestamp was wrong.
    BadSignature {
        /// Sender system.
        system_id: u32,
    },
    /// The datagram ended in the middle of a frame, or held bytes that are not a frame.
    Truncated,
}

fn known(id: u32) -> bool {
    MavMessage::default_message_from_id(id).is_some()
}

/// Split a datagram into frames and decode each. `verify`: when given, only frames with a valid
/// signature under that key are accepted (see [`Decoded::Unsigned`], [`Decoded::BadSignature`]).
pub fn decode_datagram(data: &[u8], verify: Option<&SigningData>) -> Vec<Decoded> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        match data[i] {
            STX_V2 => {
                if data.len() < i + 12 {
                    out.push(Decoded::Truncated);
                    break;
                }
                let len = data[i + 1] as usize;
                let iflags = data[i + 2];
                if iflags & !IFLAG_SIGNED != 0 {
                    // 32-bit system ids or unknown flags: not something a vehicle sends us.
                    out.push(Decoded::Truncated);
                    break;
                }
                let total = 10 + len + 2 + if iflags & IFLAG_SIGNED != 0 { 13 } else { 0 };
                if data.len() < i + total {
                    out.push(Decoded::Truncated);
                    break;
                }
                let frame = &data[i..i + total];
                out.push(decode_v2(frame, verify));
                i += total;
            }
            STX_V1 => {
                if data.len() < i + 8 {
                    out.push(Decoded::Truncated);
                    break;
                }
                let len = data[i + 1] as usize;
                let total = 6 + len + 2;
                if data.len() < i + total {
                    out.push(Decoded::Truncated);
                    break;
                }
                let frame = &data[i..i + total];
                out.push(decode_v1(frame, verify));
                i += total;
            }
            _ => {
                // Garbage before a start byte: skip to the next one.
                match data[i..].iter().position(|b| *b == STX_V1 || *b == STX_V2) {
                    Some(p) => {
                        out.push(Decoded::Truncated);
                        i += p;
                    }
                    None => {
                        out.push(Decoded::Truncated);
                        break;
                    }
                }
            }
        }
    }
    out
}

fn decode_v2(frame: &[u8], verify: Option<&SigningData>) -> Decoded {
    let len = frame[1] as usize;
    let signed = frame[2] & IFLAG_SIGNED != 0;
    let system_id = u32::from(frame[5]);
    let message_id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    if !known(message_id) {
        return Decoded::UnknownMessage {
            message_id,
            bytes: frame.to_vec(),
        };
    }
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
    if !raw.has_valid_crc::<MavMessage>() {
        return Decoded::BadCrc { message_id };
    }
    if let Some(v) = verify {
        if !signed {
            return Decoded::Unsigned { system_id };
        }
        if !v.verify_signature(&raw) {
            return Decoded::BadSignature { system_id };
        }
    }
    let payload = &frame[10..10 + len];
    match MavMessage::parse(MavlinkVersion::V2, message_id, payload) {
        Ok(msg) => Decoded::Message {
            header: MavHeader {
                system_id,
                component_id: frame[6],
                sequence: frame[4],
            },
            msg: Box::new(msg),
            version: MavlinkVersion::V2,
            signed,
            bytes: frame.to_vec(),
        },
        Err(e) => Decoded::BadPayload {
            message_id,
            reason: e.to_string(),
        },
    }
}

fn decode_v1(frame: &[u8], verify: Option<&SigningData>) -> Decoded {
    let len = frame[1] as usize;
    let system_id = u32::from(frame[3]);
    let message_id = u32::from(frame[5]);
    if !known(message_id) {
        return Decoded::UnknownMessage {
            message_id,
            bytes: frame.to_vec(),
        };
    }
    let crc = u16::from_le_bytes([frame[6 + len], frame[7 + len]]);
    if crc != mavlink::calculate_crc(&frame[1..6 + len], MavMessage::extra_crc(message_id)) {
        return Decoded::BadCrc { message_id };
    }
    if verify.is_some() {
        return Decoded::Unsigned { system_id };
    }
    match MavMessage::parse(MavlinkVersion::V1, message_id, &frame[6..6 + len]) {
        Ok(msg) => Decoded::Message {
            header: MavHeader {
                system_id,
                component_id: frame[4],
                sequence: frame[2],
            },
            msg: Box::new(msg),
            version: MavlinkVersion::V1,
            signed: false,
            bytes: frame.to_vec(),
        },
        Err(e) => Decoded::BadPayload {
            message_id,
            reason: e.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::ATTITUDE_DATA;
    use mavlink::SigningConfig;

    fn attitude() -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1234,
            roll: 0.1,
            pitch: -0.2,
            yaw: 3.0,
            ..Default::default()
        })
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        }
    }

    #[test]
    fn round_trip_and_corruption_is_counted() {
        let mut bytes = encode(header(7), &attitude(), None);
        bytes.extend(encode(header(8), &attitude(), None));
        let d = decode_datagram(&bytes, None);
        assert_eq!(d.len(), 2);
        match &d[1] {
            Decoded::Message { header, msg, .. } => {
                assert_eq!(header.sequence, 8);
                assert!(matches!(**msg, MavMessage::ATTITUDE(ref a) if a.time_boot_ms == 1234));
            }
            other => panic!("{other:?}"),
        }
        let mut bad = encode(header(1), &attitude(), None);
        bad[14] ^= 0x55;
        assert!(matches!(
            decode_datagram(&bad, None)[0],
            Decoded::BadCrc { message_id: 30 }
        ));
        assert!(matches!(
            decode_datagram(&bad[..bad.len() - 3], None)[0],
            Decoded::Truncated
        ));
    }

    #[test]
    fn signing_accepts_only_the_right_key() {
        let key = [7u8; 32];
        let tx = SigningData::from_config(SigningConfig::new(key, 0, true, false));
        let rx = SigningData::from_config(SigningConfig::new(key, 0, false, false));
        let wrong = SigningData::from_config(SigningConfig::new([8u8; 32], 0, false, false));
        let signed = encode(header(1), &attitude(), Some(&tx));
        assert!(matches!(
            decode_datagram(&signed, Some(&rx))[0],
            Decoded::Message { signed: true, .. }
        ));
        let signed2 = encode(header(2), &attitude(), Some(&tx));
        assert!(matches!(
            decode_datagram(&signed2, Some(&wrong))[0],
            Decoded::BadSignature { .. }
        ));
        let plain = encode(header(3), &attitude(), None);
        assert!(matches!(
            decode_datagram(&plain, Some(&rx))[0],
            Decoded::Unsigned { .. }
        ));
    }
}
