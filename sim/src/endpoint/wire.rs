//! MAVLink framing for the endpoint, on top of the `mavlink` crate: encode outgoing MAVLink 2
//! frames (optionally signed), split received datagrams into frames and decode them, counting
//! everything that is not a valid frame for us.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkReader, Message as _};
use mavlink::{SigningConfig, SigningData};

/// Counters of received bytes that did not become messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DecodeStats {
    /// Frames decoded into messages.
    pub frames: u64,
    /// Datagrams (or their tails) that held no valid frame: bad CRC, truncated, garbage.
    pub malformed: u64,
    /// Frames with a message id this dialect does not know.
    pub unknown_message: u64,
    /// Frames with a valid CRC whose payload did not decode (e.g. an enum value out of range).
    pub undecodable: u64,
    /// Frames dropped because signing is on and their signature is missing or wrong.
    pub bad_signature: u64,
}

/// Encoder/decoder with the vehicle's ids, sequence counter and optional signing.
pub struct Codec {
    header: MavHeader,
    signing: Option<SigningData>,
    allow_unsigned: bool,
    /// Decode counters.
    pub stats: DecodeStats,
}

impl std::fmt::Debug for Codec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Codec")
            .field("header", &self.header)
            .field("signing", &self.signing.is_some())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Codec {
    /// A codec sending as `system_id`/`component_id`; with `signing`, outgoing frames are
    /// signed and incoming frames are checked.
    pub fn new(
        system_id: u8,
        component_id: u8,
        signing: Option<SigningConfig>,
        allow_unsigned: bool,
    ) -> Self {
        Self {
            header: MavHeader {
                system_id: u32::from(system_id),
                component_id,
                sequence: 0,
            },
            signing: signing.map(SigningData::from_config),
            allow_unsigned,
            stats: DecodeStats::default(),
        }
    }

    /// Encode `msg` as one MAVLink 2 frame; advances the sequence number.
    pub fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(s) => {
                raw.serialize_message_for_signing(self.header, msg);
                s.sign_message(&mut raw);
            }
            None => raw.serialize_message(self.header, msg),
        }
        self.header.sequence = self.header.sequence.wrapping_add(1);
        raw.raw_bytes().to_vec()
    }

    /// Decode every frame of one datagram (MAVLink 1 or 2), counting what is rejected.
    pub fn decode(&mut self, datagram: &[u8]) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let mut reader = MavlinkReader::new(datagram);
        let mut consumed = 0usize;
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
            let (version, len, sig_ok) = match &raw {
                MAVLinkMessageRaw::V1(m) => (
                    mavlink::MavlinkVersion::V1,
                    m.raw_bytes().len(),
                    self.signing.is_none() || self.allow_unsigned,
                ),
                MAVLinkMessageRaw::V2(m) => (
                    mavlink::MavlinkVersion::V2,
                    m.raw_bytes().len(),
                    self.signing.as_ref().is_none_or(|s| s.verify_signature(m)),
                ),
            };
            consumed += len;
            if !sig_ok {
                self.stats.bad_signature += 1;
                continue;
            }
            match MavMessage::parse(version, raw.message_id(), raw.payload()) {
                Ok(msg) => {
                    self.stats.frames += 1;
                    out.push((
                        MavHeader {
                            system_id: raw.system_id(),
                            component_id: raw.component_id(),
                            sequence: raw.sequence(),
                        },
                        msg,
                    ));
                }
                Err(_) => self.stats.undecodable += 1,
            }
        }
        if consumed < datagram.len() {
            if looks_like_unknown_message(datagram) {
                self.stats.unknown_message += 1;
            } else {
                self.stats.malformed += 1;
            }
        }
        out
    }
}

/// A datagram that starts with a well-formed header whose message id the dialect lacks.
fn looks_like_unknown_message(d: &[u8]) -> bool {
    let id = match d.first() {
        Some(0xFD) if d.len() >= 10 && d[2] & !0x03 == 0 => {
            u32::from_le_bytes([d[7], d[8], d[9], 0])
        }
        Some(0xFE) if d.len() >= 6 => u32::from(d[5]),
        _ => return false,
    };
    MavMessage::default_message_from_id(id).is_none()
}
