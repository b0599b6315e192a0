//! PX4 ULog (`.ulg`) reader, written for mavid (see docs/data.md for why no crate was used).
//!
//! Layout (PX4 "ULog file format"): a 16-byte header (`ULog` magic, version, start time µs),
//! then messages of `u16 size, u8 type, payload`. mavid reads the definitions (`F` formats,
//! `A` subscriptions) and the `D` data of every subscription, flattening nested types and
//! arrays the way pyulog names them (`q[0]`, `parent.child`, `parent[0].child`; padding fields
//! are dropped). Times are each message's `timestamp` field (µs since boot) in seconds.
//! Damage is skipped up to the next `S` sync message or plausible message header and counted.

use crate::data::log::{
    add_euler_columns, Column, FlightSignals, Format, Log, ReadStats, StateTrack, Topic,
};
use crate::data::DataError;
use std::collections::HashMap;

const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];

/// True when `data` starts with the ULog magic.
pub fn is_ulog(data: &[u8]) -> bool {
    data.len() >= 7 && data[..7] == MAGIC
}

/// A basic ULog field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Basic {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Basic {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "int8_t" => Basic::I8,
            "uint8_t" => Basic::U8,
            "int16_t" => Basic::I16,
            "uint16_t" => Basic::U16,
            "int32_t" => Basic::I32,
            "uint32_t" => Basic::U32,
            "int64_t" => Basic::I64,
            "uint64_t" => Basic::U64,
            "float" => Basic::F32,
            "double" => Basic::F64,
            "bool" => Basic::Bool,
            "char" => Basic::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Basic::I8 | Basic::U8 | Basic::Bool | Basic::Char => 1,
            Basic::I16 | Basic::U16 => 2,
            Basic::I32 | Basic::U32 | Basic::F32 => 4,
            Basic::I64 | Basic::U64 | Basic::F64 => 8,
        }
    }

    /// Decode at `b` (which holds at least `size()` bytes) as f64.
    fn read(self, b: &[u8]) -> f64 {
        let a2 = || [b[0], b[1]];
        let a4 = || [b[0], b[1], b[2], b[3]];
        let a8 = || [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]];
        match self {
            Basic::I8 => f64::from(b[0] as i8),
            Basic::U8 | Basic::Bool | Basic::Char => f64::from(b[0]),
            Basic::I16 => f64::from(i16::from_le_bytes(a2())),
            Basic::U16 => f64::from(u16::from_le_bytes(a2())),
            Basic::I32 => f64::from(i32::from_le_bytes(a4())),
            Basic::U32 => f64::from(u32::from_le_bytes(a4())),
            Basic::I64 => i64::from_le_bytes(a8()) as f64,
            Basic::U64 => u64::from_le_bytes(a8()) as f64,
            Basic::F32 => f64::from(f32::from_le_bytes(a4())),
            Basic::F64 => f64::from_le_bytes(a8()),
        }
    }
}

/// One field of a format definition: type name, array length (1 if scalar), field name.
#[derive(Debug, Clone)]
struct FieldDef {
    ty: String,
    len: usize,
    name: String,
}

/// A flattened basic field at a byte offset inside a data message.
#[derive(Debug, Clone)]
struct FlatField {
    name: String,
    ty: Basic,
    offset: usize,
}

/// Parse `name:type field;type[n] field;...`.
fn parse_format(s: &str) -> Option<(String, Vec<FieldDef>)> {
    let (name, rest) = s.split_once(':')?;
    let mut fields = Vec::new();
    for part in rest.split(';') {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let (ty, fname) = part.split_once(' ')?;
        let (ty, len) = match ty.split_once('[') {
            Some((t, n)) => (t, n.strip_suffix(']')?.parse::<usize>().ok()?),
            None => (ty, 1),
        };
        if len == 0 || len > 65535 {
            return None;
        }
        fields.push(FieldDef {
            ty: ty.to_string(),
            len,
            name: fname.to_string(),
        });
    }
    Some((name.to_string(), fields))
}

/// Flatten `format` into basic fields; returns the total size. `None` on unknown types or
/// recursion deeper than 8 levels.
fn flatten(
    formats: &HashMap<String, Vec<FieldDef>>,
    format: &str,
    prefix: &str,
    base: usize,
    depth: usize,
    out: &mut Vec<FlatField>,
) -> Option<usize> {
    if depth > 8 {
        return None;
    }
    let fields = formats.get(format)?;
    let mut off = base;
    for f in fields {
        let padding = f.name.starts_with("_padding");
        if let Some(b) = Basic::parse(&f.ty) {
            for i in 0..f.len {
                if !padding && b != Basic::Char {
                    let name = if f.len == 1 {
                        format!("{prefix}{}", f.name)
                    } else {
                        format!("{prefix}{}[{i}]", f.name)
                    };
                    out.push(FlatField {
                        name,
                        ty: b,
                        offset: off,
                    });
                }
                off += b.size();
            }
        } else {
            for i in 0..f.len {
                let p = if f.len == 1 {
                    format!("{prefix}{}.", f.name)
                } else {
                    format!("{prefix}{}[{i}].", f.name)
                };
                let sz = flatten(formats, &f.ty, &p, off, depth + 1, out)?;
                off += sz;
            }
        }
    }
    Some(off - base)
}

#[derive(Debug)]
struct Subscription {
    topic: usize,
    size: usize,
    ts: Option<usize>,
    load: bool,
}

/// Where the data messages of one topic start in the file (each at least `size` bytes).
#[derive(Debug)]
struct RawRows {
    size: usize,
    fields: Vec<FlatField>,
    starts: Vec<usize>,
}

impl RawRows {
    /// Decode every field column by column into `topic` (times from `timestamp`, in s).
    fn decode_into(self, data: &[u8], topic: &mut Topic) {
        let n = self.starts.len();
        let mut cols: Vec<Vec<f64>> = self.fields.iter().map(|_| Vec::with_capacity(n)).collect();
        // blocks of rows, so that each block's bytes stay in cache while every field is read
        for block in self.starts.chunks(256) {
            for (f, col) in self.fields.iter().zip(cols.iter_mut()) {
                extend_column(col, data, block, f.offset, f.ty);
            }
        }
        topic.times = match self
            .fields
            .iter()
            .position(|f| f.name == "timestamp" && f.ty == Basic::U64)
        {
            Some(i) => cols[i].iter().map(|t| t * 1e-6).collect(),
            None => vec![f64::NAN; n],
        };
        topic.columns = self
            .fields
            .iter()
            .zip(cols)
            .map(|(f, values)| Column {
                name: f.name.clone(),
                unit: String::new(),
                values,
                to_si: 1.0,
            })
            .collect();
    }
}

/// Append the values of the field of type `ty` at byte `off` of each row starting at `rows[k]`
/// in `data`, as f64. Every row holds the field (checked when the row was recorded).
fn extend_column(col: &mut Vec<f64>, data: &[u8], rows: &[usize], off: usize, ty: Basic) {
    macro_rules! col {
        ($t:ty, $n:expr) => {
            col.extend(rows.iter().map(|&r| {
                let mut b = [0u8; $n];
                b.copy_from_slice(&data[r + off..r + off + $n]);
                <$t>::from_le_bytes(b) as f64
            }))
        };
    }
    match ty {
        Basic::I8 => col!(i8, 1),
        Basic::U8 | Basic::Bool | Basic::Char => col!(u8, 1),
        Basic::I16 => col!(i16, 2),
        Basic::U16 => col!(u16, 2),
        Basic::I32 => col!(i32, 4),
        Basic::U32 => col!(u32, 4),
        Basic::I64 => col!(i64, 8),
        Basic::U64 => col!(u64, 8),
        Basic::F32 => col!(f32, 4),
        Basic::F64 => col!(f64, 8),
    }
}

const KNOWN_TYPES: &[u8] = b"BFIMPQADRLCSO";

/// Read a ULog into a [`Log`]. Data of every subscription is counted; its fields are decoded
/// only when `want(topic)` is true (topic = message name, with `@<multi_id>` for instances > 0).
/// `vehicle_attitude*` topics gain `roll`, `pitch`, `yaw` (rad) from `q`;
/// `vehicle_attitude_setpoint` gains `roll_body`, `pitch_body`, `yaw_body` from `q_d` when the
/// log does not have them. Flight modes come from `vehicle_status.nav_state`, arming from
/// `vehicle_status.arming_state` and airborne state from `vehicle_land_detected.landed` (both
/// topics are always decoded; their columns are kept only when `want` asks for them).
pub fn read_ulog(data: &[u8], want: &dyn Fn(&str) -> bool) -> Result<Log, DataError> {
    if data.len() < 16 || !is_ulog(data) {
        return Err(DataError::BadHeader {
            format: "ulog",
            reason: "the file does not start with the ULog magic bytes".into(),
        });
    }
    let mut scan = Scan::new(data.len());
    let origin = Basic::U64.read(&data[8..16]) * 1e-6;
    let mut pos = 16;
    let mut aligned = true;
    while pos < data.len() {
        if pos + 3 > data.len() {
            scan.stats.skipped_bytes += (data.len() - pos) as u64;
            scan.stats.truncated = true;
            break;
        }
        let size = u16::from_le_bytes([data[pos], data[pos + 1]]) as usize;
        let ty = data[pos + 2];
        let end = pos + 3 + size;
        if !KNOWN_TYPES.contains(&ty) || (!aligned && ty != b'S') {
            // resynchronise: next sync message, or next plausible header after a skipped byte
            let next = find_resync(data, pos + 1);
            scan.stats.skipped_bytes += (next - pos) as u64;
            aligned = next < data.len() && data[next + 2] == b'S';
            if next >= data.len() {
                scan.stats.truncated = true;
            }
            pos = next;
            continue;
        }
        if end > data.len() {
            scan.stats.skipped_bytes += (data.len() - pos) as u64;
            scan.stats.truncated = true;
            break;
        }
        let body = &data[pos + 3..end];
        pos = end;
        scan.stats.messages += 1;
        match ty {
            b'F' => scan.format(body),
            b'A' => scan.subscribe(body, want),
            b'R' if body.len() >= 2 => scan.unsubscribe(body),
            b'D' => scan.data(body, end - body.len()),
            _ => {}
        }
        aligned = true;
    }
    scan.finish(data, origin)
}

/// What [`read_ulog`] has learnt so far while walking the messages.
struct Scan {
    stats: ReadStats,
    formats: HashMap<String, Vec<FieldDef>>,
    /// By message id; `None` once unsubscribed.
    subs: Vec<Option<Subscription>>,
    topics: Vec<Topic>,
    /// Raw rows of the loaded topics (row size, fields, bytes), decoded column-wise at the end.
    raw: Vec<Option<RawRows>>,
    topic_index: HashMap<String, usize>,
    /// Topics decoded only for the flight signals (columns dropped after use).
    unwanted: Vec<String>,
}

/// Topics always decoded: `vehicle_status` (`arming_state`, `nav_state`) and
/// `vehicle_land_detected` (`landed`).
const FLIGHT_TOPICS: &[&str] = &["vehicle_status", "vehicle_land_detected"];

impl Scan {
    fn new(bytes: usize) -> Self {
        Self {
            stats: ReadStats {
                bytes: bytes as u64,
                ..ReadStats::default()
            },
            formats: HashMap::new(),
            subs: Vec::new(),
            topics: Vec::new(),
            raw: Vec::new(),
            topic_index: HashMap::new(),
            unwanted: Vec::new(),
        }
    }

    /// `F`: a message format definition.
    fn format(&mut self, body: &[u8]) {
        let parsed = std::str::from_utf8(body).ok().and_then(parse_format);
        match parsed {
            Some((name, fields)) => {
                self.formats.insert(name, fields);
            }
            None => self.stats.undecodable += 1,
        }
    }

    /// `A`: a subscription (message id → topic, flattened fields), loaded when `want(topic)`.
    fn subscribe(&mut self, body: &[u8], want: &dyn Fn(&str) -> bool) {
        if body.len() < 3 {
            self.stats.undecodable += 1;
            return;
        }
        let multi = body[0];
        let id = u16::from_le_bytes([body[1], body[2]]);
        let Ok(name) = std::str::from_utf8(&body[3..]) else {
            self.stats.undecodable += 1;
            return;
        };
        let mut fields = Vec::new();
        if flatten(&self.formats, name, "", 0, 0, &mut fields).is_none() {
            self.stats.undecodable += 1;
            return;
        }
        // PX4 does not write trailing padding: a message needs only its last field
        let size = fields
            .iter()
            .map(|f| f.offset + f.ty.size())
            .max()
            .unwrap_or(0);
        let topic_name = if multi == 0 {
            name.to_string()
        } else {
            format!("{name}@{multi}")
        };
        let wanted = want(&topic_name);
        // the arming and landing topics are always decoded (flight modes and the flight
        // window need them); their columns are dropped again in `finish` unless wanted
        let load = wanted || FLIGHT_TOPICS.contains(&topic_name.as_str());
        if !wanted && load {
            self.unwanted.push(topic_name.clone());
        }
        let ti = *self
            .topic_index
            .entry(topic_name.clone())
            .or_insert_with(|| {
                self.topics.push(Topic {
                    name: topic_name.clone(),
                    first_time: f64::NAN,
                    last_time: f64::NAN,
                    ..Topic::default()
                });
                self.topics.len() - 1
            });
        if self.raw.len() <= ti {
            self.raw.resize_with(ti + 1, || None);
        }
        if load && self.raw[ti].is_none() {
            self.raw[ti] = Some(RawRows {
                size,
                fields: fields.clone(),
                starts: Vec::new(),
            });
        }
        let ts = fields
            .iter()
            .find(|f| f.name == "timestamp" && f.ty == Basic::U64)
            .map(|f| f.offset);
        let id = id as usize;
        if self.subs.len() <= id {
            self.subs.resize_with(id + 1, || None);
        }
        self.subs[id] = Some(Subscription {
            topic: ti,
            size,
            ts,
            load,
        });
    }

    /// `R`: the end of a subscription.
    fn unsubscribe(&mut self, body: &[u8]) {
        let id = u16::from_le_bytes([body[0], body[1]]) as usize;
        if let Some(slot) = self.subs.get_mut(id) {
            *slot = None;
        }
    }

    /// `D`: one data message, whose body starts at byte `body_start` of the file: counted in
    /// its topic and, when loaded, its row recorded for decoding.
    fn data(&mut self, body: &[u8], body_start: usize) {
        if body.len() < 2 {
            self.stats.undecodable += 1;
            return;
        }
        let id = u16::from_le_bytes([body[0], body[1]]);
        let payload = &body[2..];
        let Some(Some(sub)) = self.subs.get(id as usize) else {
            self.stats.undecodable += 1;
            return;
        };
        if payload.len() < sub.size {
            self.stats.undecodable += 1;
            return;
        }
        let t = match sub.ts {
            Some(o) => Basic::U64.read(&payload[o..]) * 1e-6,
            None => f64::NAN,
        };
        let topic = &mut self.topics[sub.topic];
        topic.count += 1;
        if t.is_finite() && t > 0.0 {
            if !topic.first_time.is_finite() {
                topic.first_time = t;
            }
            topic.last_time = t;
        }
        if sub.load {
            if let Some(Some(r)) = self.raw.get_mut(sub.topic) {
                if payload.len() >= r.size {
                    r.starts.push(body_start + 2);
                }
            }
        }
    }

    /// Decode the recorded rows, add the derived columns and the flight modes.
    fn finish(self, data: &[u8], origin: f64) -> Result<Log, DataError> {
        let Scan {
            stats,
            mut topics,
            raw,
            unwanted,
            ..
        } = self;
        if topics.is_empty() && stats.messages == 0 {
            return Err(DataError::NoMessages {
                format: "ulog",
                skipped_bytes: stats.skipped_bytes,
            });
        }
        for (ti, r) in raw.into_iter().enumerate() {
            if let (Some(r), Some(t)) = (r, topics.get_mut(ti)) {
                r.decode_into(data, t);
            }
        }
        for t in &mut topics {
            finish_topic(t);
        }
        let modes = modes_from_status(&topics);
        let flight = flight_from_status(&topics);
        for t in topics.iter_mut().filter(|t| unwanted.contains(&t.name)) {
            t.times = Vec::new();
            t.columns = Vec::new();
        }
        Ok(Log {
            format: Format::Ulog,
            topics,
            modes,
            stats,
            clock: "PX4 time since boot (ULog timestamp)",
            origin,
            flight,
        })
    }
}

/// Timestamps at or above 2^63 µs are negative times written unsigned (PX4 writes such a first
/// sample of some topics); they are not used as state changes.
const WRAPPED_TIME_S: f64 = 9.223_372_036_854_776e12;

/// The on/off state `on(value)` of `topic.field` through the log, one change per switch.
fn ulog_track(
    topics: &[Topic],
    topic: &str,
    field: &str,
    on: fn(f64) -> bool,
    what: [&'static str; 2],
) -> Option<StateTrack> {
    let t = topics.iter().find(|t| t.name == topic)?;
    let c = t.columns.iter().find(|c| c.name == field)?;
    let mut track = StateTrack::new(&format!("{topic}.{field}"));
    for (time, v) in t.times.iter().zip(&c.values) {
        if time.is_finite() && *time < WRAPPED_TIME_S && v.is_finite() {
            let s = on(*v);
            track.set(*time, s, what[usize::from(!s)]);
        }
    }
    track.finish();
    (!track.changes.is_empty()).then_some(track)
}

/// Arming from `vehicle_status.arming_state` (2 = ARMED), airborne from
/// `vehicle_land_detected.landed` (0 = airborne).
fn flight_from_status(topics: &[Topic]) -> FlightSignals {
    FlightSignals {
        armed: ulog_track(
            topics,
            "vehicle_status",
            "arming_state",
            |v| v == 2.0,
            [
                "vehicle_status arming_state ARMED",
                "vehicle_status arming_state not ARMED",
            ],
        ),
        airborne: ulog_track(
            topics,
            "vehicle_land_detected",
            "landed",
            |v| v == 0.0,
            [
                "vehicle_land_detected landed false",
                "vehicle_land_detected landed true",
            ],
        ),
        looked_for: "vehicle_status arming_state; vehicle_land_detected landed",
    }
}

/// Offset of the next sync message or, failing that, the next offset where a known message
/// type follows a size that fits the file; `data.len()` when there is none.
fn find_resync(data: &[u8], from: usize) -> usize {
    let mut p = from;
    while p + 3 <= data.len() {
        if p + 3 + 8 <= data.len() && data[p + 2] == b'S' && data[p + 3..p + 11] == SYNC_MAGIC {
            return p;
        }
        p += 1;
    }
    data.len()
}

fn finish_topic(t: &mut Topic) {
    if t.columns.is_empty() {
        return;
    }
    let base = t.name.split('@').next().unwrap_or("").to_string();
    let base = base.as_str();
    if base.starts_with("vehicle_attitude") && base != "vehicle_attitude_setpoint" {
        add_euler_columns(t, "q", ["roll", "pitch", "yaw"]);
    }
    if base == "vehicle_attitude_setpoint" {
        add_euler_columns(t, "q_d", ["roll_body", "pitch_body", "yaw_body"]);
    }
    for c in &mut t.columns {
        let unit = match c.name.as_str() {
            "roll" | "pitch" | "yaw" | "roll_body" | "pitch_body" | "yaw_body" => "rad",
            "rollspeed" | "pitchspeed" | "yawspeed" => "rad/s",
            "timestamp" | "timestamp_sample" => "us",
            _ => continue,
        };
        c.unit = unit.to_string();
    }
}

fn modes_from_status(topics: &[Topic]) -> Vec<(f64, String)> {
    let mut out: Vec<(f64, String)> = Vec::new();
    let Some(t) = topics.iter().find(|t| t.name == "vehicle_status") else {
        return out;
    };
    let Some(c) = t.columns.iter().find(|c| c.name == "nav_state") else {
        return out;
    };
    for (time, v) in t.times.iter().zip(&c.values) {
        let name = px4_nav_state_name(*v as u32);
        if out.last().map(|(_, n)| n != &name).unwrap_or(true) {
            out.push((*time, name));
        }
    }
    out
}

/// PX4 `vehicle_status.nav_state` names.
fn px4_nav_state_name(n: u32) -> String {
    let s = match n {
        0 => "MANUAL",
        1 => "ALTCTL",
        2 => "POSCTL",
        3 => "AUTO_MISSION",
        4 => "AUTO_LOITER",
        5 => "AUTO_RTL",
        10 => "ACRO",
        12 => "DESCEND",
        13 => "TERMINATION",
        14 => "OFFBOARD",
        15 => "STAB",
        17 => "AUTO_TAKEOFF",
        18 => "AUTO_LAND",
        19 => "AUTO_FOLLOW_TARGET",
        20 => "AUTO_PRECLAND",
        21 => "ORBIT",
        22 => "AUTO_VTOL_TAKEOFF",
        _ => return format!("NAV_STATE{n}"),
    };
    s.to_string()
}
