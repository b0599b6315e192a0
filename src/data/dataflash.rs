//! ArduPilot DataFlash binary log (`.bin`) reader, written for mavid (see docs/data.md for why
//! no crate was used).
//!
//! Layout: messages of `0xA3 0x95 type body`; the `FMT` message (type 128, self-describing)
//! defines each type's length, name, format characters and column labels. Values are scaled as
//! pymavlink's `DFReader` does (`c`/`C`/`e`/`E` × 0.01, `L` × 1e-7), then converted to SI where
//! the unit is known (degrees → rad, deg/s → rad/s; from `FMTU` units when the log has them,
//! otherwise from a table for ATT and RATE). Times are `TimeUS` (µs) or `TimeMS` (ms) since boot,
//! in seconds. Bytes that do not start a known message are skipped one by one and counted, as
//! pymavlink does.

use crate::data::log::{Column, FlightSignals, Format, Log, ReadStats, StateTrack, Topic};
use crate::data::tlog::{arducopter_mode_name, DEG};
use crate::data::DataError;
use std::collections::HashMap;

const HEAD1: u8 = 0xA3;
const HEAD2: u8 = 0x95;
const FMT_TYPE: u8 = 0x80;

/// True when `data` starts like a DataFlash log (a message header).
pub fn is_dataflash(data: &[u8]) -> bool {
    data.len() >= 3 && data[0] == HEAD1 && data[1] == HEAD2
}

/// How one format character is stored and scaled.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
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
    F16,
    /// i16 × 0.01 (`c`), i32 × 0.01 (`e`), i32 × 1e-7 (`L`), u16 × 0.01 (`C`), u32 × 0.01 (`E`).
    Scaled(Base, f64),
    /// Text or array: skipped for numeric columns.
    Skip,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Base {
    I16,
    U16,
    I32,
    U32,
}

fn kind_of(c: u8) -> Option<(Kind, usize)> {
    Some(match c {
        b'b' | b'M' => (Kind::I8, 1),
        b'B' => (Kind::U8, 1),
        b'h' => (Kind::I16, 2),
        b'H' => (Kind::U16, 2),
        b'i' => (Kind::I32, 4),
        b'I' => (Kind::U32, 4),
        b'q' => (Kind::I64, 8),
        b'Q' => (Kind::U64, 8),
        b'f' => (Kind::F32, 4),
        b'd' => (Kind::F64, 8),
        b'g' => (Kind::F16, 2),
        b'c' => (Kind::Scaled(Base::I16, 0.01), 2),
        b'C' => (Kind::Scaled(Base::U16, 0.01), 2),
        b'e' => (Kind::Scaled(Base::I32, 0.01), 4),
        b'E' => (Kind::Scaled(Base::U32, 0.01), 4),
        b'L' => (Kind::Scaled(Base::I32, 1e-7), 4),
        b'n' => (Kind::Skip, 4),
        b'N' => (Kind::Skip, 16),
        b'Z' | b'a' => (Kind::Skip, 64),
        _ => return None,
    })
}

fn read_kind(k: Kind, b: &[u8]) -> f64 {
    let a2 = || [b[0], b[1]];
    let a4 = || [b[0], b[1], b[2], b[3]];
    let a8 = || [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]];
    match k {
        Kind::I8 => f64::from(b[0] as i8),
        Kind::U8 => f64::from(b[0]),
        Kind::I16 => f64::from(i16::from_le_bytes(a2())),
        Kind::U16 => f64::from(u16::from_le_bytes(a2())),
        Kind::I32 => f64::from(i32::from_le_bytes(a4())),
        Kind::U32 => f64::from(u32::from_le_bytes(a4())),
        Kind::I64 => i64::from_le_bytes(a8()) as f64,
        Kind::U64 => u64::from_le_bytes(a8()) as f64,
        Kind::F32 => f64::from(f32::from_le_bytes(a4())),
        Kind::F64 => f64::from_le_bytes(a8()),
        Kind::F16 => half_to_f64(u16::from_le_bytes(a2())),
        Kind::Scaled(base, s) => {
            let raw = match base {
                Base::I16 => f64::from(i16::from_le_bytes(a2())),
                Base::U16 => f64::from(u16::from_le_bytes(a2())),
                Base::I32 => f64::from(i32::from_le_bytes(a4())),
                Base::U32 => f64::from(u32::from_le_bytes(a4())),
            };
            raw * s
        }
        Kind::Skip => f64::NAN,
    }
}

/// IEEE 754 half precision to f64.
fn half_to_f64(h: u16) -> f64 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f64::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f64.powi(-24),
        31 if frac == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f64.powi(exp - 15),
    }
}

#[derive(Debug, Clone)]
struct MsgFormat {
    name: String,
    len: usize,
    /// (label, kind, offset in body)
    fields: Vec<(String, Kind, usize)>,
    time: Option<(usize, Kind, f64)>,
    topic: Option<usize>,
    load: bool,
}

fn text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).trim().to_string()
}

fn make_format(body: &[u8]) -> Option<(u8, MsgFormat)> {
    // FMT body: type u8, length u8, name char[4], format char[16], labels char[64]
    if body.len() < 86 {
        return None;
    }
    let ty = body[0];
    let len = body[1] as usize;
    let name = text(&body[2..6]);
    let fmt = text(&body[6..22]);
    let labels = text(&body[22..86]);
    let labels: Vec<&str> = labels.split(',').collect();
    let mut fields = Vec::new();
    let mut off = 0;
    for (i, c) in fmt.bytes().enumerate() {
        let (k, sz) = kind_of(c)?;
        let label = labels.get(i).copied().unwrap_or("").to_string();
        fields.push((label, k, off));
        off += sz;
    }
    // the declared length must hold the fields
    if off + 3 > len {
        return None;
    }
    let time = fields.iter().find_map(|(l, k, o)| match l.as_str() {
        "TimeUS" => Some((*o, *k, 1e-6)),
        "TimeMS" => Some((*o, *k, 1e-3)),
        _ => None,
    });
    Some((
        ty,
        MsgFormat {
            name,
            len,
            fields,
            time,
            topic: None,
            load: false,
        },
    ))
}

/// SI conversion of fields ArduPilot logs in degrees when the log has no FMTU units.
fn table_unit(msg: &str, field: &str) -> Option<(f64, &'static str)> {
    match (msg, field) {
        ("ATT", "DesRoll" | "Roll" | "DesPitch" | "Pitch" | "DesYaw" | "Yaw") => Some((DEG, "rad")),
        ("ATT", "ErrRP" | "ErrYaw") => None,
        ("RATE", "RDes" | "R" | "PDes" | "P" | "YDes" | "Y") => Some((DEG, "rad/s")),
        ("IMU" | "IMU2" | "IMU3", "GyrX" | "GyrY" | "GyrZ") => Some((1.0, "rad/s")),
        ("IMU" | "IMU2" | "IMU3", "AccX" | "AccY" | "AccZ") => Some((1.0, "m/s/s")),
        ("SIDD", "Gx" | "Gy" | "Gz") => Some((DEG, "rad/s")),
        ("SIDD", "Ax" | "Ay" | "Az") => Some((1.0, "m/s/s")),
        _ => None,
    }
}

/// Read a DataFlash log into a [`Log`]. Every message is counted; numeric fields are decoded
/// only for types where `want(name)` is true (FMT, FMTU, UNIT and MODE are always read).
/// Flight modes come from `MODE` (ArduCopter names by `ModeNum`, or `Mode`).
pub fn read_dataflash(data: &[u8], want: &dyn Fn(&str) -> bool) -> Result<Log, DataError> {
    let mut scan = Scan::new(data.len());
    let mut pos = 0;
    while pos + 3 <= data.len() {
        let ty = data[pos + 2];
        let known = data[pos] == HEAD1
            && data[pos + 1] == HEAD2
            && (ty == FMT_TYPE || scan.formats.contains_key(&ty));
        if !known {
            pos += 1;
            scan.stats.skipped_bytes += 1;
            continue;
        }
        let len = if ty == FMT_TYPE {
            89
        } else {
            scan.formats.get(&ty).map(|f| f.len).unwrap_or(3)
        };
        if pos + len > data.len() {
            scan.stats.skipped_bytes += (data.len() - pos) as u64;
            scan.stats.truncated = true;
            pos = data.len();
            break;
        }
        let body = &data[pos + 3..pos + len];
        pos += len;
        scan.stats.messages += 1;
        if ty == FMT_TYPE {
            scan.define(body);
        } else {
            scan.message(ty, body, want);
        }
    }
    if pos < data.len() {
        // fewer than 3 bytes left
        scan.stats.skipped_bytes += (data.len() - pos) as u64;
    }
    if scan.stats.messages == 0 {
        return Err(DataError::NoMessages {
            format: "dataflash",
            skipped_bytes: scan.stats.skipped_bytes,
        });
    }
    apply_units(&scan.formats, &scan.fmtu, &mut scan.topics);
    let start = scan
        .topics
        .iter()
        .map(|t| t.first_time)
        .filter(|t| t.is_finite())
        .fold(f64::NAN, f64::min);
    Ok(Log {
        format: Format::Dataflash,
        topics: scan.topics,
        modes: scan.modes,
        stats: scan.stats,
        clock: "ArduPilot time since boot (TimeUS/TimeMS)",
        origin: f64::NAN,
        flight: scan.flight.finish(start),
    })
}

/// ArduCopter `EV` ids (AP_Logger `LogEvent`) that tell arming and landing.
const EV_ARMED: u8 = 10;
const EV_DISARMED: u8 = 11;
const EV_LAND_COMPLETE: u8 = 18;
const EV_NOT_LANDED: u8 = 28;
/// CTUN throttle output (fraction of full) above which the vehicle counts as airborne, when
/// the log has no landing events.
const AIRBORNE_THROTTLE: f64 = 0.15;

/// Arming and landing as a DataFlash log records them (times NaN until a message with a time
/// has been seen: they are put at the log start):
///
/// - armed: `ARM.ArmState` when the log has `ARM` messages, else the `EV` events `ARMED` (10)
///   and `DISARMED` (11);
/// - airborne: the `EV` events `NOT_LANDED` (28) and `LAND_COMPLETE` (18) (arming and
///   disarming also mean on the ground); without them, `CTUN` throttle output (`ThO`, 0–1, or
///   `ThrOut`, 0–1000) above 15 %.
#[derive(Debug, Default)]
struct DfFlight {
    /// (time, id) of every EV message.
    events: Vec<(f64, u8)>,
    arm: StateTrack,
    throttle: StateTrack,
}

impl DfFlight {
    /// Take in a message of type `name` at time `t` (EV, ARM and CTUN are read, others ignored).
    fn message(&mut self, f: &MsgFormat, body: &[u8], t: f64) {
        let field = |name: &str| {
            f.fields
                .iter()
                .find(|(l, k, _)| l == name && *k != Kind::Skip)
                .filter(|(_, k, o)| o + kind_size(*k) <= body.len())
                .map(|(_, k, o)| read_kind(*k, &body[*o..]))
        };
        match f.name.as_str() {
            "EV" => {
                if let Some(id) = field("Id") {
                    self.events.push((t, id as u8));
                }
            }
            "ARM" => {
                if let Some(state) = field("ArmState") {
                    let armed = state != 0.0;
                    let what = if armed {
                        "ARM message ArmState 1"
                    } else {
                        "ARM message ArmState 0"
                    };
                    self.arm.changes.push(crate::data::log::Change {
                        time: t,
                        on: armed,
                        what,
                    });
                }
            }
            "CTUN" => {
                let thr = field("ThO").or_else(|| field("ThrOut").map(|v| v / 1000.0));
                if let Some(thr) = thr.filter(|v| v.is_finite()) {
                    if thr > AIRBORNE_THROTTLE {
                        self.throttle.set(t, true, "CTUN throttle above 15 %");
                    } else {
                        self.throttle.set(t, false, "CTUN throttle at most 15 %");
                    }
                }
            }
            _ => {}
        }
    }

    /// The tracks, with times not yet known (NaN) put at `start`.
    fn finish(self, start: f64) -> FlightSignals {
        let at = |t: f64| if t.is_finite() { t } else { start };
        let mut ev_armed = StateTrack::new("EV events ARMED (10) / DISARMED (11)");
        let mut ev_air =
            StateTrack::new("EV events NOT_LANDED (28) / LAND_COMPLETE (18), arming and disarming");
        let has_land_events = self
            .events
            .iter()
            .any(|(_, id)| matches!(*id, EV_NOT_LANDED | EV_LAND_COMPLETE));
        for &(t, id) in &self.events {
            let t = at(t);
            let push = |track: &mut StateTrack, on: bool, what: &'static str| {
                track
                    .changes
                    .push(crate::data::log::Change { time: t, on, what })
            };
            match id {
                EV_ARMED => {
                    push(&mut ev_armed, true, "ARMED event");
                    push(
                        &mut ev_air,
                        false,
                        "ARMED event: arming happens on the ground",
                    );
                }
                EV_DISARMED => {
                    push(&mut ev_armed, false, "DISARMED event");
                    push(&mut ev_air, false, "DISARMED event");
                }
                EV_NOT_LANDED => push(&mut ev_air, true, "NOT_LANDED event"),
                EV_LAND_COMPLETE => push(&mut ev_air, false, "LAND_COMPLETE event"),
                _ => {}
            }
        }
        let mut arm = self.arm;
        arm.source = "ARM messages (ArmState)".into();
        let mut throttle = self.throttle;
        throttle.source = "CTUN throttle output above 15 %".into();
        let done = |mut t: StateTrack| {
            for c in &mut t.changes {
                c.time = at(c.time);
            }
            t.finish();
            (!t.changes.is_empty()).then_some(t)
        };
        let airborne = if has_land_events {
            done(ev_air)
        } else {
            done(throttle)
        };
        FlightSignals {
            armed: done(arm).or_else(|| done(ev_armed)),
            airborne,
            looked_for: "ARM messages and EV ARMED/DISARMED events; EV NOT_LANDED/LAND_COMPLETE events and CTUN throttle",
        }
    }
}

/// Bytes of a field of kind `k`.
fn kind_size(k: Kind) -> usize {
    match k {
        Kind::I8 | Kind::U8 => 1,
        Kind::I16 | Kind::U16 | Kind::F16 => 2,
        Kind::Scaled(Base::I16 | Base::U16, _) => 2,
        Kind::I32 | Kind::U32 | Kind::F32 | Kind::Scaled(_, _) => 4,
        Kind::I64 | Kind::U64 | Kind::F64 => 8,
        Kind::Skip => 0,
    }
}

/// What [`read_dataflash`] has learnt so far while walking the messages.
struct Scan {
    stats: ReadStats,
    formats: HashMap<u8, MsgFormat>,
    topics: Vec<Topic>,
    /// FMTU: type -> unit chars.
    fmtu: HashMap<u8, Vec<u8>>,
    /// UNIT: char -> label.
    units: HashMap<u8, String>,
    modes: Vec<(f64, String)>,
    /// Time of the latest message that had one.
    last_time: f64,
    /// Arming and landing signals seen so far.
    flight: DfFlight,
}

impl Scan {
    fn new(bytes: usize) -> Self {
        Self {
            stats: ReadStats {
                bytes: bytes as u64,
                ..ReadStats::default()
            },
            formats: HashMap::new(),
            topics: Vec::new(),
            fmtu: HashMap::new(),
            units: HashMap::new(),
            modes: Vec::new(),
            last_time: f64::NAN,
            flight: DfFlight::default(),
        }
    }

    /// An FMT message: (re)define a type. A redefinition with the same name and number of
    /// fields keeps the topic it already feeds.
    fn define(&mut self, body: &[u8]) {
        match make_format(body) {
            Some((t, mut f)) => {
                if let Some(old) = self.formats.get(&t) {
                    if old.name == f.name && old.fields.len() == f.fields.len() {
                        f.topic = old.topic;
                        f.load = old.load;
                    }
                }
                self.formats.insert(t, f);
            }
            None => self.stats.undecodable += 1,
        }
    }

    /// A message of a defined type: counted in its topic and, when loaded, its fields stored
    /// (and FMTU, UNIT and MODE interpreted).
    fn message(&mut self, ty: u8, body: &[u8], want: &dyn Fn(&str) -> bool) {
        let Some(f) = self.formats.get_mut(&ty) else {
            return;
        };
        if f.topic.is_none() {
            register_topic(f, &mut self.topics, want);
        }
        let Some(ti) = f.topic else { return };
        // messages without a time of their own take the latest time seen (as pymavlink does)
        let t = match f.time {
            Some((o, k, s)) => {
                let t = read_kind(k, &body[o..]) * s;
                self.last_time = t;
                t
            }
            None => self.last_time,
        };
        if matches!(f.name.as_str(), "EV" | "ARM" | "CTUN") {
            self.flight.message(f, body, t);
        }
        let topic = &mut self.topics[ti];
        topic.count += 1;
        if t.is_finite() {
            if !topic.first_time.is_finite() {
                topic.first_time = t;
            }
            topic.last_time = t;
        }
        if f.load {
            store_fields(topic, f, body, t);
            match f.name.as_str() {
                "FMTU" => read_fmtu(f, body, &mut self.fmtu),
                "UNIT" => read_unit(f, body, &mut self.units),
                "MODE" => read_mode(f, body, t, &mut self.modes),
                _ => {}
            }
        }
    }
}

/// The first message of a type: a new topic, with a column per numeric field when the type
/// is loaded.
fn register_topic(f: &mut MsgFormat, topics: &mut Vec<Topic>, want: &dyn Fn(&str) -> bool) {
    topics.push(Topic {
        name: f.name.clone(),
        first_time: f64::NAN,
        last_time: f64::NAN,
        ..Topic::default()
    });
    f.topic = Some(topics.len() - 1);
    f.load = want(&f.name) || matches!(f.name.as_str(), "MODE" | "FMTU" | "UNIT");
    if f.load {
        let ti = topics.len() - 1;
        topics[ti].columns = f
            .fields
            .iter()
            .filter(|(_, k, _)| *k != Kind::Skip)
            .map(|(l, _, _)| Column {
                name: l.clone(),
                unit: String::new(),
                values: Vec::new(),
                to_si: 1.0,
            })
            .collect();
    }
}

/// Append time `t` and the message's numeric fields to the topic's columns.
fn store_fields(topic: &mut Topic, f: &MsgFormat, body: &[u8], t: f64) {
    topic.times.push(t);
    let mut ci = 0;
    for (_, k, o) in &f.fields {
        if *k == Kind::Skip {
            continue;
        }
        if let Some(c) = topic.columns.get_mut(ci) {
            c.values.push(read_kind(*k, &body[*o..]));
        }
        ci += 1;
    }
}

/// FMTU (TimeUS, FmtType, UnitIds[16], MultIds[16]): the unit characters of a type.
fn read_fmtu(f: &MsgFormat, body: &[u8], fmtu: &mut HashMap<u8, Vec<u8>>) {
    if let Some((_, _, o)) = f.fields.iter().find(|(l, _, _)| l == "UnitIds") {
        if let Some((_, k, fo)) = f.fields.iter().find(|(l, _, _)| l == "FmtType") {
            let ft = read_kind(*k, &body[*fo..]) as u8;
            let ids = body[*o..(*o + 16).min(body.len())].to_vec();
            fmtu.insert(ft, ids);
        }
    }
}

/// UNIT: the label of a unit character.
fn read_unit(f: &MsgFormat, body: &[u8], units: &mut HashMap<u8, String>) {
    let id = f
        .fields
        .iter()
        .find(|(l, _, _)| l == "Id")
        .map(|(_, k, o)| read_kind(*k, &body[*o..]) as u8);
    let label = f
        .fields
        .iter()
        .find(|(l, _, _)| l == "Label")
        .map(|(_, _, o)| text(&body[*o..(*o + 64).min(body.len())]));
    if let (Some(id), Some(label)) = (id, label) {
        units.insert(id, label);
    }
}

/// MODE: a flight mode change at `t` (repeats of the current mode are not recorded).
fn read_mode(f: &MsgFormat, body: &[u8], t: f64, modes: &mut Vec<(f64, String)>) {
    let num = f
        .fields
        .iter()
        .find(|(l, _, _)| l == "ModeNum" || l == "Mode")
        .map(|(_, k, o)| read_kind(*k, &body[*o..]));
    if let Some(n) = num {
        if n >= 0.0 {
            let name = arducopter_mode_name(n as u32);
            if modes.last().map(|(_, m)| m != &name).unwrap_or(true) {
                modes.push((t, name));
            }
        }
    }
}

/// Convert the loaded columns to SI: by the FMTU unit characters when present, else by
/// [`table_unit`].
fn apply_units(
    formats: &HashMap<u8, MsgFormat>,
    fmtu: &HashMap<u8, Vec<u8>>,
    topics: &mut [Topic],
) {
    for f in formats.values() {
        let Some(ti) = f.topic else { continue };
        let topic = &mut topics[ti];
        let unit_ids = fmtu.get(&formats_type_of(formats, &f.name).unwrap_or(0));
        let numeric: Vec<usize> = f
            .fields
            .iter()
            .enumerate()
            .filter(|(_, (_, k, _))| *k != Kind::Skip)
            .map(|(i, _)| i)
            .collect();
        for (ci, &fi) in numeric.iter().enumerate() {
            let Some(col) = topic.columns.get_mut(ci) else {
                continue;
            };
            let conv = match unit_ids.and_then(|u| u.get(fi)) {
                Some(b'd') => Some((DEG, "rad")),
                Some(b'k') => Some((DEG, "rad/s")),
                Some(b'r') => Some((1.0, "rad")),
                Some(b'E') => Some((1.0, "rad/s")),
                Some(b's') => Some((1.0, "s")),
                Some(b'm') => Some((1.0, "m")),
                Some(b'n') => Some((1.0, "m/s")),
                Some(_) => None,
                None => table_unit(&f.name, &col.name),
            };
            if let Some((factor, unit)) = conv {
                if factor != 1.0 {
                    col.values.iter_mut().for_each(|v| *v *= factor);
                }
                col.to_si = factor;
                col.unit = unit.to_string();
            }
        }
    }
}

fn formats_type_of(formats: &HashMap<u8, MsgFormat>, name: &str) -> Option<u8> {
    formats
        .iter()
        .find(|(_, f)| f.name == name)
        .map(|(t, _)| *t)
}
