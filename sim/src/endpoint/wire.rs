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

/// A COMMAND_LONG / COMMAND_INT whose command number the dialect does not know (its frame is
/// valid, only the enum does not decode). A real autopilot answers it with UNSUPPORTED.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCommand {
    /// Sender.
    pub header: MavHeader,
    /// The raw command number.
    pub command: u16,
    /// Addressed system.
    pub target_system: u8,
    /// Addressed component.
    pub target_component: u8,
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

    /// Take back the sequence number of the frame just encoded (it was not sent).
    pub fn unsend(&mut self) {
        self.header.sequence = self.header.sequence.wrapping_sub(1);
    }

    /// Encode a COMMAND_ACK for a command number the dialect lacks: `ack` is serialised and
    /// its `command` field (payload bytes 0..2) patched to `command`, the CRC recomputed, then
    /// signed if signing is on.
    pub fn encode_ack_for_raw_command(&mut self, ack: &MavMessage, command: u16) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let signed = self.signing.is_some();
        if signed {
            raw.serialize_message_for_signing(self.header, ack);
        } else {
            raw.serialize_message(self.header, ack);
        }
        let len = usize::from(raw.payload_length());
        let buf = raw.as_mut_slice();
        // MAVLink 2 header: STX, len, incompat, compat, seq, sys, comp, msgid[3].
        const PAYLOAD: usize = 10;
        if len >= 2 {
            buf[PAYLOAD..PAYLOAD + 2].copy_from_slice(&command.to_le_bytes());
            let crc = mavlink::calculate_crc(
                &buf[1..PAYLOAD + len],
                MavMessage::extra_crc(ack.message_id()),
            );
            buf[PAYLOAD + len..PAYLOAD + len + 2].copy_from_slice(&crc.to_le_bytes());
        }
        if let Some(s) = &self.signing {
            s.sign_message(&mut raw);
        }
        self.header.sequence = self.header.sequence.wrapping_add(1);
        raw.raw_bytes().to_vec()
    }

    /// Decode every frame of one datagram (MAVLink 1 or 2), counting what is rejected.
    /// COMMAND_LONG/COMMAND_INT frames with a command number the dialect lacks are returned
    /// in `unknown_commands`.
    pub fn decode(
        &mut self,
        datagram: &[u8],
        unknown_commands: &mut Vec<UnknownCommand>,
    ) -> Vec<(MavHeader, MavMessage)> {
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
            let header = MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            };
            match MavMessage::parse(version, raw.message_id(), raw.payload()) {
                Ok(msg) => {
                    self.stats.frames += 1;
                    out.push((header, msg));
                }
                Err(_) if matches!(raw.message_id(), 75 | 76) => {
                    // COMMAND_INT / COMMAND_LONG: command u16 at 28, targets at 30, 31.
                    self.stats.frames += 1;
                    let mut p = [0u8; 32];
                    let pl = raw.payload();
                    let n = pl.len().min(32);
                    p[..n].copy_from_slice(&pl[..n]);
                    unknown_commands.push(UnknownCommand {
                        header,
                        command: u16::from_le_bytes([p[28], p[29]]),
                        target_system: p[30],
                        target_component: p[31],
                    });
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
