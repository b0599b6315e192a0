//! Frame-level MAVLink encoding and decoding on byte buffers (one UDP datagram at a time, or a
//! byte stream from TCP or a serial port through [`StreamDecoder`]), so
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
    /// Bytes of a byte stream skipped while looking for the next start byte.
    Skipped {
        /// How many.
        bytes: usize,
    },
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

/// Frames cut out of a byte stream (TCP, serial), which has no datagram boundaries: bytes are
/// buffered until a whole frame is there; bytes before a start byte are skipped (counted in
/// [`Decoded::Skipped`]); after a frame with a bad checksum only its start byte is skipped, so
/// a real frame that began inside the corrupt one is found again (as pymavlink does).
#[derive(Debug, Default)]
pub struct StreamDecoder {
    buf: Vec<u8>,
}

/// Length of the frame starting at `d[0]` (a start byte), `Some(None)` while more bytes are
/// needed to know, `None` when the header cannot be a frame's.
fn frame_len(d: &[u8]) -> Option<Option<usize>> {
    match d[0] {
        STX_V2 => {
            if d.len() < 3 {
                return Some(None);
            }
            if d[2] & !IFLAG_SIGNED != 0 {
                return None;
            }
            let signed = if d[2] & IFLAG_SIGNED != 0 { 13 } else { 0 };
            Some(Some(10 + d[1] as usize + 2 + signed))
        }
        STX_V1 => match d.get(1) {
            None => Some(None),
            Some(len) => Some(Some(6 + *len as usize + 2)),
        },
        _ => None,
    }
}

impl StreamDecoder {
    /// A decoder with nothing buffered.
    pub fn new() -> StreamDecoder {
        StreamDecoder::default()
    }

    /// Bytes waiting for the rest of their frame.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Add `bytes` and decode every whole frame now buffered (`verify` as in
    /// [`decode_datagram`]).
    pub fn push(&mut self, bytes: &[u8], verify: Option<&SigningData>) -> Vec<Decoded> {
        self.buf.extend_from_slice(bytes);
        let mut out = Vec::new();
        let mut i = 0;
        let mut skipped = 0;
        while i < self.buf.len() {
            let d = &self.buf[i..];
            let len = match frame_len(d) {
                None => {
                    skipped += 1;
                    i += 1;
                    continue;
                }
                Some(None) => break,
                Some(Some(n)) if d.len() < n => break,
                Some(Some(n)) => n,
            };
            if skipped > 0 {
                out.push(Decoded::Skipped { bytes: skipped });
                skipped = 0;
            }
            let frame = &d[..len];
            let decoded = if frame[0] == STX_V2 {
                decode_v2(frame, verify)
            } else {
                decode_v1(frame, verify)
            };
            if matches!(decoded, Decoded::BadCrc { .. }) {
                // The length byte may be the corrupt one: look for a frame inside this one.
                i += 1;
                skipped = 1;
                // The start byte is counted with the bytes skipped after it.
                out.push(decoded);
                continue;
            }
            out.push(decoded);
            i += len;
        }
        if skipped > 0 {
            out.push(Decoded::Skipped { bytes: skipped });
        }
        self.buf.drain(..i);
        out
    }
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
    fn a_byte_stream_resynchronises_after_garbage_and_a_corrupt_frame() {
        let mut stream = vec![0x00, 0x42, 0xFD]; // garbage, then a stray start byte
        stream.push(0x01); // (a length byte that cannot complete: the next frame follows)
        let good: Vec<Vec<u8>> = (0..3)
            .map(|s| encode(header(s), &attitude(), None))
            .collect();
        let mut corrupt = good[1].clone();
        corrupt[14] ^= 0x55;
        stream.extend(&good[0]);
        stream.extend(&corrupt);
        stream.extend(&good[2]);
        // Fed in awkward pieces: frames split anywhere still come out whole.
        let mut dec = StreamDecoder::new();
        let mut seqs = Vec::new();
        let (mut crc, mut skipped) = (0, 0);
        for piece in stream.chunks(7) {
            for d in dec.push(piece, None) {
                match d {
                    Decoded::Message { header, bytes, .. } => {
                        assert_eq!(bytes, good[header.sequence as usize]);
                        seqs.push(header.sequence);
                    }
                    Decoded::BadCrc { .. } => crc += 1,
                    Decoded::Skipped { bytes } => skipped += bytes,
                    other => panic!("{other:?}"),
                }
            }
        }
        assert_eq!(dec.pending(), 0);
        // The stray 0xFD is followed by frame 0's start byte as its flags: not a header, skipped.
        assert_eq!(seqs, [0, 2]);
        assert!(
            crc >= 1 && skipped >= 4 + corrupt.len() - 1,
            "{crc} {skipped}"
        );
    }

    #[test]
    fn a_stream_of_whole_frames_decodes_every_one() {
        let mut dec = StreamDecoder::new();
        let mut stream = vec![0x55; 5];
        for s in 0..50 {
            stream.extend(encode(header(s), &attitude(), None));
        }
        let n = stream
            .chunks(33)
            .flat_map(|c| dec.push(c, None))
            .filter(|d| matches!(d, Decoded::Message { .. }))
            .count();
        assert_eq!(n, 50);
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
