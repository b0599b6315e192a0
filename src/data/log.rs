//! The common in-memory form of an asynchronous log, whatever file it came from: topics
//! (MAVLink messages, ULog subscriptions, DataFlash message types) with time-stamped numeric
//! columns, flight-mode changes, and counts of what could not be read.

use serde::Serialize;

/// Which file format a log was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// MAVLink telemetry log (`.tlog`).
    Tlog,
    /// PX4 ULog (`.ulg`).
    Ulog,
    /// ArduPilot DataFlash binary log (`.bin`).
    Dataflash,
    /// CSV table with a header.
    Csv,
}

impl Format {
    /// Lower-case name, as used in messages and `--json`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Tlog => "tlog",
            Format::Ulog => "ulog",
            Format::Dataflash => "dataflash",
            Format::Csv => "csv",
        }
    }
}

/// What a reader could not read. All counts are exact.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ReadStats {
    /// Size of the input, bytes.
    pub bytes: u64,
    /// Messages decoded (tlog frames, ULog messages of every kind, DataFlash messages incl. FMT).
    pub messages: u64,
    /// Bytes that belonged to no decodable message (garbage, resynchronisation).
    pub skipped_bytes: u64,
    /// MAVLink frames whose checksum did not match (tlog only); each is skipped whole.
    pub crc_failures: u64,
    /// Frames or messages with a valid envelope that could not be decoded (unknown MAVLink id,
    /// invalid enum value, ULog data for an unknown subscription, short DataFlash body, ...).
    pub undecodable: u64,
    /// True when the file ends inside a record (the torn tail is counted in `skipped_bytes`).
    pub truncated: bool,
}

/// One topic of a log with its samples.
///
/// Convention: `times[k]` (seconds on the log's clock, see [`Log::clock`]) belongs to sample `k`
/// of every column; columns hold the numeric fields of the topic as `f64`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Topic {
    /// Topic name: MAVLink message name (`ATTITUDE`), ULog topic (`vehicle_attitude`, or
    /// `sensor_accel@1` for multi-instance 1), DataFlash type (`ATT`).
    pub name: String,
    /// Number of messages of this topic in the file (also when columns were not loaded).
    pub count: u64,
    /// Time of the first message, s (NaN when the topic carries no time).
    pub first_time: f64,
    /// Time of the last message, s (NaN when the topic carries no time).
    pub last_time: f64,
    /// Sample times, s (empty when the columns were not loaded).
    pub times: Vec<f64>,
    /// Field columns (empty when not loaded).
    pub columns: Vec<Column>,
}

/// One numeric field of a topic.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Field name (`roll`, `q[0]`, `DesRoll`).
    pub name: String,
    /// Unit after conversion to SI (`rad`, `rad/s`), or empty when unknown or dimensionless.
    pub unit: String,
    /// One value per entry of [`Topic::times`].
    pub values: Vec<f64>,
    /// Factor applied to the decoded file value to get `values` (e.g. π/180 for degrees → rad;
    /// 1 when unchanged; NaN for derived columns such as Euler angles from a quaternion).
    pub to_si: f64,
}

/// A log read into memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// Format of the source file.
    pub format: Format,
    /// Topics in order of first appearance.
    pub topics: Vec<Topic>,
    /// Flight-mode changes: (time s, mode name), in time order.
    pub modes: Vec<(f64, String)>,
    /// What could not be read.
    pub stats: ReadStats,
    /// Which clock the times are on, e.g. `unix time of the tlog records`.
    pub clock: &'static str,
    /// Start of the log on that clock when the file states it (ULog header), s; else NaN.
    pub origin: f64,
    /// When the vehicle was armed and airborne, as far as the log says (see [`FlightSignals`]).
    pub flight: FlightSignals,
}

/// One change of an on/off state of the vehicle (armed, airborne).
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    /// Time on the log's clock, s.
    pub time: f64,
    /// The state from this time on.
    pub on: bool,
    /// What the log recorded, e.g. `ARMED event`, `HEARTBEAT armed flag`.
    pub what: &'static str,
}

/// An on/off state of the vehicle through a log, from one signal.
///
/// Convention: `changes` are in time order; the state before the first change is the opposite
/// of the first change's (a log that starts with an `ARMED` event was disarmed before it).
/// Readers of state messages (heartbeats, ULog topics) record the first sample as a change.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StateTrack {
    /// The signal the changes were read from, e.g. `EV events ARMED/DISARMED`.
    pub source: String,
    /// The changes, in time order.
    pub changes: Vec<Change>,
}

impl StateTrack {
    /// A track read from `source`, with no change yet.
    pub fn new(source: &str) -> Self {
        Self {
            source: source.to_string(),
            changes: Vec::new(),
        }
    }

    /// Record that the state is `on` from `time` on, unless it already is.
    pub fn set(&mut self, time: f64, on: bool, what: &'static str) {
        if self.changes.last().map(|c| c.on != on).unwrap_or(true) {
            self.changes.push(Change { time, on, what });
        }
    }

    /// Sort the changes by time (stable). Repeats of the current state are kept (a second
    /// `ARMED` event is the latest arming) and change nothing in [`StateTrack::on_intervals`].
    pub fn finish(&mut self) {
        self.changes.sort_by(|a, b| a.time.total_cmp(&b.time));
    }

    /// The stretches of [lo, hi] in which the state is on, in time order.
    pub fn on_intervals(&self, lo: f64, hi: f64) -> Vec<(f64, f64)> {
        let Some(first) = self.changes.first() else {
            return Vec::new();
        };
        let mut out = Vec::new();
        let mut on = !first.on;
        let mut since = f64::NEG_INFINITY;
        for c in &self.changes {
            if c.on != on {
                if on {
                    push_clipped(&mut out, since, c.time, lo, hi);
                }
                on = c.on;
                since = c.time;
            }
        }
        if on {
            push_clipped(&mut out, since, f64::INFINITY, lo, hi);
        }
        out
    }
}

fn push_clipped(out: &mut Vec<(f64, f64)>, a: f64, b: f64, lo: f64, hi: f64) {
    let (a, b) = (a.max(lo), b.min(hi));
    if b > a {
        out.push((a, b));
    }
}

/// What a log says about when the vehicle flew: arming and landed/airborne state, each from
/// the best signal the format has (docs/data.md, "The flight window"). `None` when the log has
/// no such signal.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlightSignals {
    /// Armed (on) / disarmed (off).
    pub armed: Option<StateTrack>,
    /// Airborne (on) / on the ground (off).
    pub airborne: Option<StateTrack>,
    /// Which signals the reader looked for, for the note when one is missing.
    pub looked_for: &'static str,
}

impl Log {
    /// The topic called `name`, if present.
    pub fn topic(&self, name: &str) -> Option<&Topic> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// Earliest message time in the log, s (NaN if none carries a time).
    /// The ULog header's start time is used when the file has one.
    pub fn start_time(&self) -> f64 {
        if self.origin.is_finite() {
            return self.origin;
        }
        self.topics
            .iter()
            .map(|t| t.first_time)
            .filter(|t| t.is_finite())
            .fold(f64::NAN, f64::min)
    }

    /// Latest message time in the log, s (NaN if none carries a time).
    pub fn end_time(&self) -> f64 {
        self.topics
            .iter()
            .map(|t| t.last_time)
            .filter(|t| t.is_finite())
            .fold(f64::NAN, f64::max)
    }

    /// The samples of channel `TOPIC.FIELD` as (times, values, unit), if loaded.
    /// Channels of a CSV log (topic with an empty name) are found by their full column name.
    pub fn series(&self, channel: &str) -> Option<(&[f64], &[f64], &str)> {
        let found = split_channel(channel).and_then(|(topic, field)| {
            let t = self.topic(topic)?;
            let c = t.columns.iter().find(|c| c.name == field)?;
            Some((t, c))
        });
        let (t, c) = match found {
            Some(x) => x,
            None => {
                let t = self.topic("")?;
                (t, t.columns.iter().find(|c| c.name == channel)?)
            }
        };
        Some((&t.times, &c.values, &c.unit))
    }

    /// All loaded channel names `TOPIC.FIELD`.
    pub fn channel_names(&self) -> Vec<String> {
        let mut out = Vec::new();
        for t in &self.topics {
            for c in &t.columns {
                if t.name.is_empty() {
                    out.push(c.name.clone());
                } else {
                    out.push(format!("{}.{}", t.name, c.name));
                }
            }
        }
        out
    }
}

/// Split `TOPIC.FIELD` at the first dot (field names may contain dots, topic names do not).
pub fn split_channel(channel: &str) -> Option<(&str, &str)> {
    let i = channel.find('.')?;
    Some((&channel[..i], &channel[i + 1..]))
}

/// Collects columns of one topic while a reader walks a file.
#[derive(Debug, Default)]
pub(crate) struct TopicBuilder {
    pub topic: Topic,
    index: std::collections::HashMap<String, usize>,
}

impl TopicBuilder {
    pub fn new(name: &str) -> Self {
        Self {
            topic: Topic {
                name: name.to_string(),
                first_time: f64::NAN,
                last_time: f64::NAN,
                ..Topic::default()
            },
            index: Default::default(),
        }
    }

    /// Count one message at time `t` (s) without storing it.
    pub fn count(&mut self, t: f64) {
        self.topic.count += 1;
        if t.is_finite() {
            if !self.topic.first_time.is_finite() {
                self.topic.first_time = t;
            }
            self.topic.last_time = t;
        }
    }

    /// Store one sample at time `t`; `fields` are (name, value) pairs. Fields missing from a
    /// sample (variable-length messages) are filled with NaN.
    pub fn push<'a>(&mut self, t: f64, fields: impl IntoIterator<Item = (&'a str, f64)>) {
        let k = self.topic.times.len();
        self.topic.times.push(t);
        for (name, v) in fields {
            let j = match self.index.get(name) {
                Some(&j) => j,
                None => {
                    let j = self.topic.columns.len();
                    self.index.insert(name.to_string(), j);
                    self.topic.columns.push(Column {
                        name: name.to_string(),
                        unit: String::new(),
                        values: vec![f64::NAN; k],
                        to_si: 1.0,
                    });
                    j
                }
            };
            let col = &mut self.topic.columns[j].values;
            if col.len() == k {
                col.push(v);
            }
        }
        for c in &mut self.topic.columns {
            if c.values.len() == k {
                c.values.push(f64::NAN);
            }
        }
    }
}

/// Roll, pitch, yaw (rad, ZYX Tait-Bryan, aerospace convention) of the unit quaternion
/// `[w, x, y, z]` rotating body FRD into the local NED frame. The quaternion is normalised
/// first; pitch is clamped to ±π/2 at the singularity.
pub fn euler_from_quaternion(q: [f64; 4]) -> [f64; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n.is_finite() && n > 0.0) {
        return [f64::NAN; 3];
    }
    let [w, x, y, z] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// Add `roll`, `pitch`, `yaw` (or `<prefix>roll<suffix>`...) columns computed from the quaternion
/// columns `q[0..4]` (named `{q}[i]`) of `topic`, unless a column of that name already exists.
pub(crate) fn add_euler_columns(topic: &mut Topic, q: &str, names: [&str; 3]) {
    let idx: Vec<Option<usize>> = (0..4)
        .map(|i| {
            let n = format!("{q}[{i}]");
            topic.columns.iter().position(|c| c.name == n)
        })
        .collect();
    let Some(idx) = idx.into_iter().collect::<Option<Vec<usize>>>() else {
        return;
    };
    let n = topic.times.len();
    let mut out = [
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    ];
    for k in 0..n {
        let qv = [0, 1, 2, 3].map(|i| topic.columns[idx[i]].values[k]);
        let e = euler_from_quaternion(qv);
        for (o, v) in out.iter_mut().zip(e) {
            o.push(v);
        }
    }
    for (a, values) in out.into_iter().enumerate() {
        if topic.columns.iter().any(|c| c.name == names[a]) {
            continue;
        }
        topic.columns.push(Column {
            name: names[a].to_string(),
            unit: "rad".to_string(),
            values,
            to_si: f64::NAN,
        });
    }
}
