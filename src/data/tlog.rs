//! MAVLink telemetry logs (`.tlog`): records of an 8-byte big-endian UNIX time in
//! microseconds followed by one raw MAVLink 1 or 2 frame; no file header.

use std::fs::File;
use std::io::{self, Write};
use std::path::Path;

/// Writes a `.tlog` record by record. Each record goes to the operating system in a single
/// `write_all` as soon as it is written (no user-space buffering), so a file cut by a crash or
/// `kill -9` holds every record written before it, at most the last one torn.
#[derive(Debug)]
pub struct TlogWriter {
    file: File,
    records: u64,
    buf: Vec<u8>,
}

impl TlogWriter {
    /// Create a new tlog at `path`; fails if the file already exists (runs are never overwritten).
    pub fn create(path: &Path) -> io::Result<Self> {
        let file = File::options().write(true).create_new(true).open(path)?;
        Ok(Self {
            file,
            records: 0,
            buf: Vec::with_capacity(300),
        })
    }

    /// Append one record: `unix_time_us` (microseconds since 1970-01-01 UTC) and the raw frame
    /// bytes exactly as they crossed the wire (STX through checksum and signature).
    pub fn write_record(&mut self, unix_time_us: u64, frame: &[u8]) -> io::Result<()> {
        self.buf.clear();
        self.buf.extend_from_slice(&unix_time_us.to_be_bytes());
        self.buf.extend_from_slice(frame);
        self.file.write_all(&self.buf)?;
        self.records += 1;
        Ok(())
    }

    /// Number of records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Ask the operating system to put the data on disk (fsync).
    pub fn sync(&mut self) -> io::Result<()> {
        self.file.sync_data()
    }
}

// ---------------------------------------------------------------------------------------------
// Reader
// ---------------------------------------------------------------------------------------------

use crate::data::log::{
    add_euler_columns, FlightSignals, Format, Log, ReadStats, StateTrack, TopicBuilder,
};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use std::collections::HashMap;

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// Length of a MAVLink 2 signature (link id, 6-byte timestamp, 6-byte signature).
const SIGNATURE_LEN: usize = 13;
/// MAVLink 2 incompatibility flag: the frame is signed.
const IFLAG_SIGNED: u8 = 0x01;

/// One decoded tlog record.
#[derive(Debug, Clone, PartialEq)]
pub struct TlogMessage {
    /// Record time: microseconds since 1970-01-01 UTC, as written by the recorder.
    pub unix_time_us: u64,
    /// Byte offset of the record (its timestamp) in the file.
    pub offset: usize,
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// Sequence number, sender system and component.
    pub header: MavHeader,
    /// True for a MAVLink 2 frame carrying a signature (not verified: no key is known).
    pub signed: bool,
    /// The message, parsed by the `mavlink` crate (ardupilotmega dialect).
    pub message: MavMessage,
}

/// A record that framed correctly but could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadFrame {
    /// Record time, µs since 1970-01-01 UTC.
    pub unix_time_us: u64,
    /// Byte offset of the record in the file.
    pub offset: usize,
    /// Message id in the frame header.
    pub message_id: u32,
    /// What was wrong.
    pub kind: BadFrameKind,
}

/// Why a framed record was not decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BadFrameKind {
    /// Checksum (with the dialect's CRC_EXTRA) does not match.
    Crc,
    /// The id is not in the ardupilotmega dialect.
    UnknownMessage,
    /// The `mavlink` crate rejected the payload (e.g. an enum value the dialect does not define).
    Payload(String),
}

/// What the reader yields, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum TlogItem {
    /// A decoded message.
    Message(Box<TlogMessage>),
    /// A framed record that could not be decoded (counted in [`ReadStats`]).
    Bad(BadFrame),
}

/// Reads tlog records from a byte slice: 8-byte big-endian µs time + one MAVLink 1 (0xFE) or
/// MAVLink 2 (0xFD, optionally signed) frame, checksummed with the ardupilotmega CRC_EXTRA.
///
/// Damage is skipped byte by byte until the next record whose frame checks out; skipped bytes,
/// checksum failures and undecodable frames are counted in [`TlogReader::stats`]. A frame whose
/// checksum fails right after a good record and right before the next one, whose frame checks
/// out (the record layout is intact), is skipped whole and yielded as [`TlogItem::Bad`], as pymavlink reports it as
/// `BAD_DATA`.
#[derive(Debug)]
pub struct TlogReader<'a> {
    data: &'a [u8],
    pos: usize,
    aligned: bool,
    stats: ReadStats,
    known: HashMap<u32, bool>,
}

impl<'a> TlogReader<'a> {
    /// A reader over the whole content of a tlog file.
    pub fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            pos: 0,
            aligned: true,
            stats: ReadStats {
                bytes: data.len() as u64,
                ..ReadStats::default()
            },
            known: HashMap::new(),
        }
    }

    /// Counts so far (complete once the iterator returned `None`).
    pub fn stats(&self) -> &ReadStats {
        &self.stats
    }

    fn is_known(&mut self, id: u32) -> bool {
        *self
            .known
            .entry(id)
            .or_insert_with(|| MavMessage::default_message_from_id(id).is_some())
    }

    fn skip_byte(&mut self) {
        self.pos += 1;
        self.stats.skipped_bytes += 1;
        self.aligned = false;
        if self.pos + 8 >= self.data.len() {
            // the rest cannot hold a record
            self.stats.skipped_bytes += (self.data.len() - self.pos) as u64;
            self.stats.truncated = true;
            self.pos = self.data.len();
        }
    }

    /// Frame length and header fields of a candidate frame at `f` (the STX byte), if complete.
    fn frame_at(&self, f: usize) -> Option<FrameLayout> {
        let d = self.data;
        let stx = *d.get(f)?;
        match stx {
            STX_V1 => {
                let len = *d.get(f + 1)? as usize;
                let total = 6 + len + 2;
                (f + total <= d.len()).then(|| FrameLayout {
                    version: MavlinkVersion::V1,
                    total,
                    payload: (f + 6, len),
                    header: MavHeader {
                        sequence: d[f + 2],
                        system_id: u32::from(d[f + 3]),
                        component_id: d[f + 4],
                    },
                    id: d[f + 5] as u32,
                    signed: false,
                })
            }
            STX_V2 => {
                let len = *d.get(f + 1)? as usize;
                let incompat = *d.get(f + 2)?;
                if incompat & !IFLAG_SIGNED != 0 {
                    return None;
                }
                let signed = incompat & IFLAG_SIGNED != 0;
                let total = 10 + len + 2 + if signed { SIGNATURE_LEN } else { 0 };
                (f + total <= d.len()).then(|| FrameLayout {
                    version: MavlinkVersion::V2,
                    total,
                    payload: (f + 10, len),
                    header: MavHeader {
                        sequence: d[f + 4],
                        system_id: u32::from(d[f + 5]),
                        component_id: d[f + 6],
                    },
                    id: u32::from(d[f + 7]) | u32::from(d[f + 8]) << 8 | u32::from(d[f + 9]) << 16,
                    signed,
                })
            }
            _ => None,
        }
    }

    /// True when the checksum of the frame at `f` with `layout` is right.
    fn checks_out(&self, f: usize, layout: &FrameLayout) -> bool {
        let crc_end = f + layout.total - 2 - if layout.signed { SIGNATURE_LEN } else { 0 };
        let extra = MavMessage::extra_crc(layout.id);
        let crc = mavlink::calculate_crc(&self.data[f + 1..crc_end], extra);
        crc == u16::from_le_bytes([self.data[crc_end], self.data[crc_end + 1]])
    }
}

#[derive(Debug, Clone, Copy)]
struct FrameLayout {
    version: MavlinkVersion,
    total: usize,
    payload: (usize, usize),
    header: MavHeader,
    id: u32,
    signed: bool,
}

impl Iterator for TlogReader<'_> {
    type Item = TlogItem;

    fn next(&mut self) -> Option<TlogItem> {
        loop {
            let p = self.pos;
            if p >= self.data.len() {
                return None;
            }
            if p + 9 > self.data.len() {
                self.stats.skipped_bytes += (self.data.len() - p) as u64;
                self.stats.truncated = true;
                self.pos = self.data.len();
                return None;
            }
            let f = p + 8;
            let Some(layout) = self.frame_at(f) else {
                self.skip_byte();
                continue;
            };
            let mut ts = [0u8; 8];
            ts.copy_from_slice(&self.data[p..f]);
            let unix_time_us = u64::from_be_bytes(ts);
            if !self.checks_out(f, &layout) {
                // skip the frame whole only when the record layout is evidently intact (the
                // next record starts right after it and checks out: a byte that only looks
                // like a start of frame, in a timestamp say, is not enough); otherwise its
                // length byte may be the damage, so resynchronise byte by byte
                let next = f + layout.total;
                let next_is_record = next == self.data.len()
                    || self
                        .frame_at(next + 8)
                        .is_some_and(|l| self.checks_out(next + 8, &l));
                if !self.aligned || !next_is_record {
                    self.skip_byte();
                    continue;
                }
                let kind = if self.is_known(layout.id) {
                    self.stats.crc_failures += 1;
                    BadFrameKind::Crc
                } else {
                    self.stats.undecodable += 1;
                    BadFrameKind::UnknownMessage
                };
                self.pos = f + layout.total;
                return Some(TlogItem::Bad(BadFrame {
                    unix_time_us,
                    offset: p,
                    message_id: layout.id,
                    kind,
                }));
            }
            self.pos = f + layout.total;
            self.aligned = true;
            let (start, len) = layout.payload;
            let payload = &self.data[start..start + len];
            return Some(
                match MavMessage::parse(layout.version, layout.id, payload) {
                    Ok(message) => {
                        self.stats.messages += 1;
                        TlogItem::Message(Box::new(TlogMessage {
                            unix_time_us,
                            offset: p,
                            version: layout.version,
                            header: layout.header,
                            signed: layout.signed,
                            message,
                        }))
                    }
                    Err(e) => {
                        self.stats.undecodable += 1;
                        let kind = match e {
                            mavlink::error::ParserError::UnknownMessage { .. } => {
                                BadFrameKind::UnknownMessage
                            }
                            other => BadFrameKind::Payload(other.to_string()),
                        };
                        TlogItem::Bad(BadFrame {
                            unix_time_us,
                            offset: p,
                            message_id: layout.id,
                            kind,
                        })
                    }
                },
            );
        }
    }
}

/// The numeric fields of a message as (name, value) pairs, names as the `mavlink` crate spells
/// them (`mavtype` for MAVLink's `type`), arrays as `name[i]`, booleans as 0/1. Enum and
/// bitmask fields are given by name in [`message_fields_json`] and left out here, except that a
/// bitmask serialised as a number is kept.
pub fn message_numeric_fields(message: &MavMessage) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(message) {
        for (k, v) in map {
            if k == "type" {
                continue;
            }
            match v {
                serde_json::Value::Number(n) => {
                    if let Some(x) = n.as_f64() {
                        out.push((k, x));
                    }
                }
                serde_json::Value::Bool(b) => out.push((k, f64::from(u8::from(b)))),
                serde_json::Value::Array(items) => {
                    for (i, item) in items.iter().enumerate() {
                        if let Some(x) = item.as_f64() {
                            out.push((format!("{k}[{i}]"), x));
                        }
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// All fields of a message as a JSON object (the `mavlink` crate's serde form: enums as
/// `{"type": "NAME"}`, bitmasks as `"A | B"`, character arrays as strings).
pub fn message_fields_json(message: &MavMessage) -> serde_json::Value {
    match serde_json::to_value(message) {
        Ok(serde_json::Value::Object(mut map)) => {
            map.remove("type");
            serde_json::Value::Object(map)
        }
        _ => serde_json::Value::Null,
    }
}

/// SI conversions of tlog fields that MAVLink gives in other units: (message, field, factor, unit).
const TLOG_UNITS: &[(&str, &str, f64, &str)] = &[
    ("ATTITUDE", "roll", 1.0, "rad"),
    ("ATTITUDE", "pitch", 1.0, "rad"),
    ("ATTITUDE", "yaw", 1.0, "rad"),
    ("ATTITUDE", "rollspeed", 1.0, "rad/s"),
    ("ATTITUDE", "pitchspeed", 1.0, "rad/s"),
    ("ATTITUDE", "yawspeed", 1.0, "rad/s"),
    ("ATTITUDE_TARGET", "body_roll_rate", 1.0, "rad/s"),
    ("ATTITUDE_TARGET", "body_pitch_rate", 1.0, "rad/s"),
    ("ATTITUDE_TARGET", "body_yaw_rate", 1.0, "rad/s"),
    ("AHRS2", "roll", 1.0, "rad"),
    ("AHRS2", "pitch", 1.0, "rad"),
    ("AHRS2", "yaw", 1.0, "rad"),
    ("NAV_CONTROLLER_OUTPUT", "nav_roll", DEG, "rad"),
    ("NAV_CONTROLLER_OUTPUT", "nav_pitch", DEG, "rad"),
    ("NAV_CONTROLLER_OUTPUT", "nav_bearing", DEG, "rad"),
    ("NAV_CONTROLLER_OUTPUT", "target_bearing", DEG, "rad"),
    ("VFR_HUD", "heading", DEG, "rad"),
    ("VFR_HUD", "airspeed", 1.0, "m/s"),
    ("VFR_HUD", "groundspeed", 1.0, "m/s"),
    ("VFR_HUD", "alt", 1.0, "m"),
    ("VFR_HUD", "climb", 1.0, "m/s"),
];

/// Degrees to radians.
pub(crate) const DEG: f64 = std::f64::consts::PI / 180.0;

/// ArduCopter flight mode names by `custom_mode` number.
pub(crate) fn arducopter_mode_name(n: u32) -> String {
    let name = match n {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        14 => "FLIP",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        18 => "THROW",
        19 => "AVOID_ADSB",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        22 => "FLOWHOLD",
        23 => "FOLLOW",
        24 => "ZIGZAG",
        25 => "SYSTEMID",
        26 => "AUTOROTATE",
        27 => "AUTO_RTL",
        _ => return format!("MODE{n}"),
    };
    name.to_string()
}

/// Read a whole tlog into a [`Log`]. Every message is counted per topic; the numeric fields are
/// loaded only for topics where `want(name)` is true. Times are in seconds since 1970-01-01 UTC:
/// the record times, except that samples of loaded messages with a `time_boot_ms` field are
/// placed on the vehicle's clock, `time_boot_ms + offset`, with `offset` the median of
/// (record time − boot time) over those samples — this removes link and recording jitter while
/// keeping one clock for all channels; a reboot (boot time going back) starts a new offset.
/// `ATTITUDE_TARGET` gains `roll`, `pitch`, `yaw` (rad) from its
/// quaternion; fields in degrees are converted to radians (see docs/data.md). Flight modes come
/// from the autopilot's HEARTBEAT (`custom_mode`, ArduCopter names); arming and airborne state
/// as [`TlogFlight`] reads them.
pub fn read_tlog(data: &[u8], want: &dyn Fn(&str) -> bool) -> Log {
    let mut reader = TlogReader::new(data);
    let mut topics: Vec<TopicBuilder> = Vec::new();
    let mut index: HashMap<&'static str, (usize, bool)> = HashMap::new();
    let mut modes: Vec<(f64, String)> = Vec::new();
    let mut flight = TlogFlight::default();
    for item in reader.by_ref() {
        let TlogItem::Message(m) = item else { continue };
        let t = m.unix_time_us as f64 * 1e-6;
        let name = m.message.message_name();
        let (i, load) = *index.entry(name).or_insert_with(|| {
            topics.push(TopicBuilder::new(name));
            (topics.len() - 1, want(name))
        });
        topics[i].count(t);
        if load {
            let fields = message_numeric_fields(&m.message);
            topics[i].push(t, fields.iter().map(|(k, v)| (k.as_str(), *v)));
        }
        if let MavMessage::HEARTBEAT(hb) = &m.message {
            use mavlink::dialects::ardupilotmega::MavAutopilot;
            if hb.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA {
                let mode = arducopter_mode_name(hb.custom_mode);
                if modes.last().map(|(_, n)| n != &mode).unwrap_or(true) {
                    modes.push((t, mode));
                }
            }
        }
        flight.message(t, &m.message);
    }
    let mut out: Vec<_> = topics.into_iter().map(|b| b.topic).collect();
    align_to_vehicle_clock(&mut out);
    for topic in &mut out {
        if topic.columns.is_empty() {
            continue;
        }
        if topic.name == "ATTITUDE_TARGET" {
            add_euler_columns(topic, "q", ["roll", "pitch", "yaw"]);
        }
        for &(msg, field, factor, unit) in TLOG_UNITS {
            if msg != topic.name {
                continue;
            }
            if let Some(c) = topic.columns.iter_mut().find(|c| c.name == field) {
                if factor != 1.0 {
                    c.values.iter_mut().for_each(|v| *v *= factor);
                }
                c.to_si = factor;
                c.unit = unit.to_string();
            }
        }
    }
    Log {
        format: Format::Tlog,
        topics: out,
        modes,
        stats: reader.stats().clone(),
        clock: "unix time of the tlog records",
        origin: f64::NAN,
        flight: flight.finish(),
    }
}

/// VFR_HUD throttle (%) above which a vehicle in a failsafe state counts as airborne.
const FAILSAFE_AIRBORNE_THROTTLE_PCT: u16 = 15;

/// Arming and airborne state of the vehicle in a tlog, from the messages of its autopilot:
///
/// - armed: `HEARTBEAT.base_mode` flag `MAV_MODE_FLAG_SAFETY_ARMED` (heartbeats of an
///   autopilot, not of a ground station);
/// - airborne: `EXTENDED_SYS_STATE.landed_state` when the log has it (`ON_GROUND` → on the
///   ground; `IN_AIR`, `TAKEOFF`, `LANDING` → airborne); else an ArduPilot `HEARTBEAT`'s
///   `system_status` (ArduCopter reports `STANDBY` while its land detector says landed and
///   `ACTIVE` in the air); during a failsafe (`CRITICAL`, `EMERGENCY`), which says neither,
///   `VFR_HUD.throttle` above 15 % counts as airborne.
#[derive(Debug, Default)]
pub(crate) struct TlogFlight {
    armed: StateTrack,
    landed_state: StateTrack,
    status: StateTrack,
    /// The last ArduPilot heartbeat reported a failsafe state.
    failsafe: bool,
}

impl TlogFlight {
    /// Take in one message at record time `t`.
    fn message(&mut self, t: f64, message: &MavMessage) {
        use mavlink::dialects::ardupilotmega::{
            MavAutopilot, MavLandedState, MavModeFlag, MavState,
        };
        match message {
            MavMessage::HEARTBEAT(hb) if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID => {
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let what = if armed {
                    "HEARTBEAT armed flag set"
                } else {
                    "HEARTBEAT armed flag clear"
                };
                self.armed.set(t, armed, what);
                if hb.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA {
                    self.failsafe = false;
                    match hb.system_status {
                        MavState::MAV_STATE_ACTIVE => {
                            self.status.set(t, true, "HEARTBEAT system_status ACTIVE")
                        }
                        MavState::MAV_STATE_STANDBY => {
                            self.status.set(t, false, "HEARTBEAT system_status STANDBY")
                        }
                        MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY => {
                            self.failsafe = true
                        }
                        _ => {}
                    }
                }
            }
            MavMessage::EXTENDED_SYS_STATE(e) => match e.landed_state {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND => {
                    self.landed_state
                        .set(t, false, "EXTENDED_SYS_STATE landed_state ON_GROUND")
                }
                MavLandedState::MAV_LANDED_STATE_UNDEFINED => {}
                _ => self
                    .landed_state
                    .set(t, true, "EXTENDED_SYS_STATE landed_state in the air"),
            },
            MavMessage::VFR_HUD(v) if self.failsafe => {
                if v.throttle > FAILSAFE_AIRBORNE_THROTTLE_PCT {
                    self.status
                        .set(t, true, "VFR_HUD throttle above 15 % during a failsafe");
                } else {
                    self.status
                        .set(t, false, "VFR_HUD throttle at most 15 % during a failsafe");
                }
            }
            _ => {}
        }
    }

    fn finish(mut self) -> FlightSignals {
        self.armed.source = "HEARTBEAT base_mode armed flag".into();
        self.landed_state.source = "EXTENDED_SYS_STATE landed_state".into();
        self.status.source =
            "ArduPilot HEARTBEAT system_status (VFR_HUD throttle during a failsafe)".into();
        let some = |mut t: StateTrack| {
            t.finish();
            (!t.changes.is_empty()).then_some(t)
        };
        let airborne = some(self.landed_state).or_else(|| some(self.status));
        FlightSignals {
            armed: some(self.armed),
            airborne,
            looked_for: "HEARTBEAT base_mode armed flag; EXTENDED_SYS_STATE landed_state, ArduPilot HEARTBEAT system_status and VFR_HUD throttle",
        }
    }
}

/// Put samples with `time_boot_ms` on the vehicle clock (see [`read_tlog`]).
///
/// All loaded samples with a boot time, in record order, are split into boot segments wherever
/// the boot time goes back by more than 1 s (a reboot); each segment gets its own offset, the
/// median of (record time − boot time) over its samples.
fn align_to_vehicle_clock(topics: &mut [crate::data::log::Topic]) {
    let boot_col =
        |t: &crate::data::log::Topic| t.columns.iter().position(|c| c.name == "time_boot_ms");
    // (record time, boot time s, topic, sample)
    let mut all: Vec<(f64, f64, usize, usize)> = Vec::new();
    for (ti, t) in topics.iter().enumerate() {
        if let Some(j) = boot_col(t) {
            for (k, (rec, tb)) in t.times.iter().zip(&t.columns[j].values).enumerate() {
                if rec.is_finite() && tb.is_finite() {
                    all.push((*rec, tb * 1e-3, ti, k));
                }
            }
        }
    }
    if all.is_empty() {
        return;
    }
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut start = 0;
    let mut max_boot = f64::NEG_INFINITY;
    let mut segments: Vec<(usize, usize)> = Vec::new();
    for (i, s) in all.iter().enumerate() {
        if s.1 < max_boot - 1.0 {
            segments.push((start, i));
            start = i;
            max_boot = f64::NEG_INFINITY;
        }
        max_boot = max_boot.max(s.1);
    }
    segments.push((start, all.len()));
    let mut changed = vec![false; topics.len()];
    for (a, b) in segments {
        let mut offsets: Vec<f64> = all[a..b].iter().map(|s| s.0 - s.1).collect();
        offsets.sort_by(f64::total_cmp);
        let offset = offsets[offsets.len() / 2];
        for &(_, tb, ti, k) in &all[a..b] {
            topics[ti].times[k] = tb + offset;
            changed[ti] = true;
        }
    }
    for (t, c) in topics.iter_mut().zip(changed) {
        if c {
            t.first_time = t.times.iter().copied().fold(f64::NAN, f64::min);
            t.last_time = t.times.iter().copied().fold(f64::NAN, f64::max);
        }
    }
}
