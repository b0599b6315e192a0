//! The single entry point other modules use: [`open`] a log of any supported format, pick
//! channels (by name or preset), keep a window (by default the flight: armed, airborne, inputs
//! active), put them on a uniform grid, and say what was kept and skipped (notes) and what may
//! make the data unfit for identification (warnings).

use crate::data::dataflash::{is_dataflash, read_dataflash};
use crate::data::log::{split_channel, Format, Log, ReadStats, StateTrack};
use crate::data::resample::{find_gaps, intersect_intervals, resample, unwrap_angle, Interp};
use crate::data::table::read_csv_log;
use crate::data::tlog::read_tlog;
use crate::data::ulog::{is_ulog, read_ulog};
use crate::data::{Channel, DataError, Dataset};
use nalgebra::DMatrix;
use std::path::Path;

/// What to do when a selected channel has a gap longer than [`OpenOptions::max_gap`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GapPolicy {
    /// Fail with [`DataError::Gap`] naming the channel and the time.
    #[default]
    Refuse,
    /// Keep the longest stretch without gaps in any selected channel.
    Longest,
}

/// Which part of a log [`open`] keeps (`--window`; docs/data.md, "The flight window").
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Window {
    /// Everything the selected channels span (what `open` did before windows existed).
    All,
    /// The armed and airborne stretch (the longest, when the log has several), without the
    /// leading and trailing stretches where every input is constant; the whole log when the
    /// format or the file has no arming or landing signal.
    #[default]
    Flight,
    /// The longest stretch flown in this flight mode (case-insensitive; only while armed and
    /// airborne when the log says so), trimmed like `Flight`.
    Mode(String),
    /// From `from` to `to`, s after the log's first message (either end open), as given.
    Span {
        /// Start, s after the log's first message.
        from: Option<f64>,
        /// End, s after the log's first message.
        to: Option<f64>,
    },
}

impl std::str::FromStr for Window {
    type Err = String;

    /// `all`, `flight`, `mode:NAME` or `FROM..TO` (seconds after the log's first message;
    /// `30..` and `..90` leave an end open).
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(Window::All);
        }
        if s.eq_ignore_ascii_case("flight") {
            return Ok(Window::Flight);
        }
        if let Some(m) = s.strip_prefix("mode:") {
            let m = m.trim();
            if m.is_empty() {
                return Err("`mode:` needs a flight mode name, e.g. mode:STABILIZE".into());
            }
            return Ok(Window::Mode(m.to_string()));
        }
        let bad = || {
            format!(
                "window `{s}`: expected all, flight, mode:NAME or FROM..TO (seconds after the log start, e.g. 30..90, 30.., ..90)"
            )
        };
        let (a, b) = s.split_once("..").ok_or_else(bad)?;
        let end = |x: &str| -> Result<Option<f64>, String> {
            let x = x.trim();
            if x.is_empty() {
                return Ok(None);
            }
            match x.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(bad()),
            }
        };
        let (from, to) = (end(a)?, end(b)?);
        if from.is_none() && to.is_none() {
            return Err(bad());
        }
        if let (Some(f), Some(t)) = (from, to) {
            if t <= f {
                return Err(format!("window `{s}`: the end must come after the start"));
            }
        }
        Ok(Window::Span { from, to })
    }
}

impl std::fmt::Display for Window {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Window::All => write!(f, "all"),
            Window::Flight => write!(f, "flight"),
            Window::Mode(m) => write!(f, "mode:{m}"),
            Window::Span { from, to } => {
                if let Some(a) = from {
                    write!(f, "{a}")?;
                }
                write!(f, "..")?;
                if let Some(b) = to {
                    write!(f, "{b}")?;
                }
                Ok(())
            }
        }
    }
}

/// Settings of [`open`]. `Default` gives 50 Hz, the flight window, 1 s maximum gap, refuse
/// gaps, yaw unwrapped, format sniffed.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenOptions {
    /// Force a format instead of sniffing the file.
    pub format: Option<Format>,
    /// `Some("attitude")`: reference → attitude pairs for roll, pitch, yaw (see docs/data.md).
    pub preset: Option<String>,
    /// Input channels (`TOPIC.FIELD`), carried by zero-order hold; added after the preset's.
    pub inputs: Vec<String>,
    /// Output channels (`TOPIC.FIELD`), linearly interpolated; added after the preset's.
    pub outputs: Vec<String>,
    /// Rate of the uniform grid, Hz (> 0).
    pub rate: f64,
    /// Which part of the log to keep: the flight (default), all, a mode or a time span.
    pub window: Window,
    /// Longest allowed stretch without a sample in any selected channel, s (> 0).
    pub max_gap: f64,
    /// What to do with longer gaps.
    pub gaps: GapPolicy,
    /// Unwrap yaw-like angle channels (name contains `yaw`, `heading` or `bearing`, unit rad).
    pub unwrap_yaw: bool,
    /// CSV only: name of the time column (s) when it is not one of `time`, `t`, `time_s`.
    pub csv_time_column: Option<String>,
    /// CSV only: fixed sample time, s, for files without a time column.
    pub csv_sample_time: Option<f64>,
    /// Fewest samples accepted in the result.
    pub min_samples: usize,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            format: None,
            preset: None,
            inputs: Vec::new(),
            outputs: Vec::new(),
            rate: 50.0,
            window: Window::Flight,
            max_gap: 1.0,
            gaps: GapPolicy::Refuse,
            unwrap_yaw: true,
            csv_time_column: None,
            csv_sample_time: None,
            min_samples: 10,
        }
    }
}

/// The result of [`open`].
#[derive(Debug, Clone, PartialEq)]
pub struct Opened {
    /// The uniform dataset: inputs first, then outputs, names as in the log, SI units.
    pub dataset: Dataset,
    /// Names of the input columns (setpoints).
    pub inputs: Vec<String>,
    /// Names of the output columns (measurements).
    pub outputs: Vec<String>,
    /// Format the file was read as.
    pub format: Format,
    /// What the reader could not read.
    pub stats: ReadStats,
    /// Window kept, s after the first message of the log: (start, end).
    pub window: (f64, f64),
    /// Plain-language notes on what was kept, converted, unwrapped, split or skipped.
    pub notes: Vec<String>,
    /// What may make the dataset unfit for identification, one sentence each: channels
    /// resampled above their recorded rate, inputs constant or with too little variation.
    pub warnings: Vec<String>,
}

/// Guess the format from the first bytes (ULog magic, DataFlash header, a MAVLink frame after
/// an 8-byte time) and, failing that, the extension.
pub fn sniff(path: &Path, data: &[u8]) -> Option<Format> {
    if is_ulog(data) {
        return Some(Format::Ulog);
    }
    if is_dataflash(data) {
        return Some(Format::Dataflash);
    }
    if data.len() > 9 && (data[8] == 0xFE || data[8] == 0xFD) {
        return Some(Format::Tlog);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("tlog") => Some(Format::Tlog),
        Some("ulg") => Some(Format::Ulog),
        Some("bin") => Some(Format::Dataflash),
        Some("csv") => Some(Format::Csv),
        _ => {
            // a text file whose first line has a comma: CSV
            let head = &data[..data.len().min(4096)];
            let line = head.split(|&b| b == b'\n').next().unwrap_or(&[]);
            (std::str::from_utf8(line).is_ok() && line.contains(&b',')).then_some(Format::Csv)
        }
    }
}

/// Read the file at `path` into a [`Log`], loading the fields of the topics for which
/// `want(topic)` is true (all topics are counted). `format` forces a format.
pub fn read_log(
    path: &Path,
    format: Option<Format>,
    want: &dyn Fn(&str) -> bool,
    csv_time_column: Option<&str>,
    csv_sample_time: Option<f64>,
) -> Result<Log, DataError> {
    let data = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let format = format
        .or_else(|| sniff(path, &data))
        .ok_or_else(|| DataError::UnknownFormat {
            path: path.to_path_buf(),
        })?;
    read_bytes(&data, format, want, csv_time_column, csv_sample_time)
}

/// [`read_log`] on bytes already in memory.
pub fn read_bytes(
    data: &[u8],
    format: Format,
    want: &dyn Fn(&str) -> bool,
    csv_time_column: Option<&str>,
    csv_sample_time: Option<f64>,
) -> Result<Log, DataError> {
    let log = match format {
        Format::Tlog => read_tlog(data, want),
        Format::Ulog => read_ulog(data, want)?,
        Format::Dataflash => read_dataflash(data, want)?,
        Format::Csv => read_csv_log(data, csv_time_column, csv_sample_time)?,
    };
    if log.stats.messages == 0 {
        return Err(DataError::NoMessages {
            format: format.name(),
            skipped_bytes: log.stats.skipped_bytes,
        });
    }
    Ok(log)
}

/// Candidate (inputs, outputs) of the attitude preset for a format, in order of preference.
fn attitude_preset(format: Format) -> Vec<([&'static str; 3], [&'static str; 3])> {
    match format {
        Format::Tlog => vec![
            (
                [
                    "ATTITUDE_TARGET.roll",
                    "ATTITUDE_TARGET.pitch",
                    "ATTITUDE_TARGET.yaw",
                ],
                ["ATTITUDE.roll", "ATTITUDE.pitch", "ATTITUDE.yaw"],
            ),
            (
                [
                    "NAV_CONTROLLER_OUTPUT.nav_roll",
                    "NAV_CONTROLLER_OUTPUT.nav_pitch",
                    "NAV_CONTROLLER_OUTPUT.nav_bearing",
                ],
                ["ATTITUDE.roll", "ATTITUDE.pitch", "ATTITUDE.yaw"],
            ),
        ],
        Format::Ulog => vec![(
            [
                "vehicle_attitude_setpoint.roll_body",
                "vehicle_attitude_setpoint.pitch_body",
                "vehicle_attitude_setpoint.yaw_body",
            ],
            [
                "vehicle_attitude.roll",
                "vehicle_attitude.pitch",
                "vehicle_attitude.yaw",
            ],
        )],
        Format::Dataflash => vec![(
            ["ATT.DesRoll", "ATT.DesPitch", "ATT.DesYaw"],
            ["ATT.Roll", "ATT.Pitch", "ATT.Yaw"],
        )],
        // A CSV: the dataset `mavid fly` records, then the names `mavid import --preset
        // attitude` writes from each log format.
        Format::Csv => std::iter::once((
            ["roll_cmd", "pitch_cmd", "yaw_cmd"],
            ["roll", "pitch", "yaw"],
        ))
        .chain(
            [Format::Dataflash, Format::Ulog, Format::Tlog]
                .map(attitude_preset)
                .concat(),
        )
        .collect(),
    }
}

fn is_yaw_like(channel: &str) -> bool {
    let f = split_channel(channel)
        .map(|(_, f)| f)
        .unwrap_or(channel)
        .to_ascii_lowercase();
    f.contains("yaw") && !f.contains("speed") && !f.contains("rate")
        || f.contains("heading")
        || f.contains("bearing")
}

fn similar(log: &Log, name: &str) -> String {
    let lname = name.to_ascii_lowercase();
    let field = split_channel(&lname)
        .map(|(_, f)| f.to_string())
        .unwrap_or(lname.clone());
    let topic = split_channel(&lname)
        .map(|(t, _)| t.to_string())
        .unwrap_or_default();
    let mut out: Vec<String> = log
        .channel_names()
        .into_iter()
        .filter(|c| {
            let l = c.to_ascii_lowercase();
            l.ends_with(&format!(".{field}"))
                || (!topic.is_empty() && l.starts_with(&format!("{topic}.")))
        })
        .take(8)
        .collect();
    if out.is_empty() {
        let topics: Vec<&str> = log
            .topics
            .iter()
            .map(|t| t.name.as_str())
            .filter(|t| !t.is_empty())
            .take(8)
            .collect();
        if topics.is_empty() {
            return "none".into();
        }
        return format!("topics {}", topics.join(", "));
    }
    out.dedup();
    out.join(", ")
}

/// Open a log of any supported format and turn the selected channels into a uniform
/// [`Dataset`] (see docs/data.md, "API for other modules").
///
/// Steps: sniff the format; read it (counting what is skipped); choose channels (the preset's
/// first complete candidate, then `inputs`, then `outputs`); unwrap yaw-like angles; intersect
/// the spans of all channels with the [`Window`] (by default the armed and airborne stretch,
/// trimmed to the inputs' activity); check gaps; sample on the grid `t0 + k/rate` — inputs by
/// zero-order hold, outputs by linear interpolation; warn about channels recorded slower than
/// the grid and inputs that hardly vary.
pub fn open(path: &Path, opts: &OpenOptions) -> Result<Opened, DataError> {
    check_grid_options(opts)?;
    let data = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let format =
        opts.format
            .or_else(|| sniff(path, &data))
            .ok_or_else(|| DataError::UnknownFormat {
                path: path.to_path_buf(),
            })?;
    // topics to load
    let mut wanted: Vec<String> = Vec::new();
    if let Some(p) = &opts.preset {
        if p == "sysid" {
            wanted.extend(crate::data::sysid::TOPICS.iter().map(|t| t.to_string()));
        } else if p != "attitude" {
            return Err(DataError::UnknownPreset(p.clone()));
        }
        for (i, o) in attitude_preset(format) {
            for c in i.iter().chain(o.iter()) {
                if let Some((t, _)) = split_channel(c) {
                    wanted.push(t.to_string());
                }
            }
        }
    }
    for c in opts.inputs.iter().chain(&opts.outputs) {
        if let Some((t, _)) = split_channel(c) {
            wanted.push(t.to_string());
        }
    }
    let want = |t: &str| wanted.iter().any(|w| w == t);
    let log = read_bytes(
        &data,
        format,
        &want,
        opts.csv_time_column.as_deref(),
        opts.csv_sample_time,
    )?;
    let provenance = path.display().to_string();
    dataset_from_log(&log, opts, &provenance)
}

/// The selection, windowing and resampling half of [`open`], on a log already read.
pub fn dataset_from_log(
    log: &Log,
    opts: &OpenOptions,
    provenance: &str,
) -> Result<Opened, DataError> {
    check_grid_options(opts)?;
    let mut notes = Vec::new();
    let (inputs, outputs) = choose_channels(log, opts)?;
    if opts.preset.as_deref() == Some("sysid") {
        notes.extend(crate::data::sysid::channels(log)?.2);
    }
    let sels = gather_selected(log, &inputs, &outputs, opts, &mut notes)?;
    let log_start = log.start_time();
    let (lo, hi) = common_window(log, &sels, opts, &mut notes)?;
    let (lo, hi) = handle_gaps(&sels, lo, hi, opts, log_start, &mut notes)?;
    let dt = 1.0 / opts.rate;
    let mut values = sample_on_grid(&sels, lo, hi, dt, opts.min_samples)?;
    if opts.unwrap_yaw {
        align_heading_turns(&mut values, &sels, inputs.len(), &mut notes);
    }
    let keep = values.nrows();
    let channels = sels
        .iter()
        .map(|s| Channel {
            name: s.name.clone(),
            unit: s.unit.clone(),
        })
        .collect();
    let end = lo + (keep as f64 - 1.0) * dt;
    notes.extend(mode_note(log, lo, end));
    notes.extend(reader_note(&log.stats));
    let window = (lo - log_start, end - log_start);
    let dataset = Dataset {
        sample_time: dt,
        start_time: lo,
        channels,
        values,
        provenance: format!(
            "{provenance} ({}), window [{:.3} s, {:.3} s] after the log start, {} Hz",
            log.format.name(),
            window.0,
            window.1,
            opts.rate
        ),
    };
    let mut warnings = rate_warnings(&sels, lo, end, opts.rate);
    warnings.extend(input_warnings(&dataset, &inputs));
    Ok(Opened {
        dataset,
        inputs,
        outputs,
        format: log.format,
        stats: log.stats.clone(),
        window,
        notes,
        warnings,
    })
}

/// Refuse a grid rate or a maximum gap that is not a positive finite number.
fn check_grid_options(opts: &OpenOptions) -> Result<(), DataError> {
    if !(opts.rate.is_finite() && opts.rate > 0.0) {
        return Err(DataError::BadRate(opts.rate));
    }
    if !(opts.max_gap.is_finite() && opts.max_gap > 0.0) {
        return Err(DataError::BadMaxGap(opts.max_gap));
    }
    Ok(())
}

/// The (inputs, outputs) channel names: the preset's, then `opts.inputs` and `opts.outputs`.
fn choose_channels(log: &Log, opts: &OpenOptions) -> Result<(Vec<String>, Vec<String>), DataError> {
    let (mut inputs, mut outputs) = match &opts.preset {
        Some(p) => preset_channels(log, p)?,
        None => (Vec::new(), Vec::new()),
    };
    inputs.extend(opts.inputs.iter().cloned());
    outputs.extend(opts.outputs.iter().cloned());
    if inputs.is_empty() && outputs.is_empty() {
        return Err(DataError::NoChannels);
    }
    Ok((inputs, outputs))
}

/// The first candidate of preset `p` whose channels are all in the log; the error names the
/// channels of the first candidate that are missing.
fn preset_channels(log: &Log, p: &str) -> Result<(Vec<String>, Vec<String>), DataError> {
    if p == "sysid" {
        let (i, o, _) = crate::data::sysid::channels(log)?;
        return Ok((i, o));
    }
    if p != "attitude" {
        return Err(DataError::UnknownPreset(p.to_string()));
    }
    let cands = attitude_preset(log.format);
    let chosen = cands
        .iter()
        .find(|(i, o)| i.iter().chain(o.iter()).all(|c| log.series(c).is_some()));
    if let Some((i, o)) = chosen {
        return Ok((
            i.iter().map(|s| s.to_string()).collect(),
            o.iter().map(|s| s.to_string()).collect(),
        ));
    }
    if log.format == Format::Csv {
        return Err(DataError::PresetUnavailable {
            preset: p.to_string(),
            format: log.format.name(),
            missing: "setpoint and attitude columns under one of the names it knows (roll_cmd, \
                      pitch_cmd, yaw_cmd and roll, pitch, yaw; or those of a log: \
                      ATT.DesRoll … and ATT.Roll …, see docs/data.md)"
                .into(),
        });
    }
    let missing: Vec<&str> = cands
        .first()
        .map(|(i, o)| {
            i.iter()
                .chain(o.iter())
                .copied()
                .filter(|c| log.series(c).is_none())
                .collect()
        })
        .unwrap_or_default();
    Err(DataError::PresetUnavailable {
        preset: p.to_string(),
        format: log.format.name(),
        missing: if missing.is_empty() {
            "named reference/attitude channels".into()
        } else {
            missing.join(", ")
        },
    })
}

/// One selected channel, cleaned: finite samples in strictly increasing time.
struct Sel {
    name: String,
    unit: String,
    times: Vec<f64>,
    values: Vec<f64>,
    interp: Interp,
}

/// Every selected channel in order, inputs (zero-order hold) then outputs (linear).
fn gather_selected(
    log: &Log,
    inputs: &[String],
    outputs: &[String],
    opts: &OpenOptions,
    notes: &mut Vec<String>,
) -> Result<Vec<Sel>, DataError> {
    let mut sels: Vec<Sel> = Vec::new();
    for (name, interp) in inputs
        .iter()
        .map(|n| (n, Interp::Hold))
        .chain(outputs.iter().map(|n| (n, Interp::Linear)))
    {
        sels.push(gather_channel(log, name, interp, opts, notes)?);
    }
    Ok(sels)
}

/// Channel `name` of the log: non-finite samples dropped, sorted in time, repeated times
/// merged (the last value kept), yaw-like angles unwrapped; each change noted.
fn gather_channel(
    log: &Log,
    name: &str,
    interp: Interp,
    opts: &OpenOptions,
    notes: &mut Vec<String>,
) -> Result<Sel, DataError> {
    let (t, v, u) = log.series(name).ok_or_else(|| DataError::ChannelNotFound {
        name: name.to_string(),
        similar: similar(log, name),
    })?;
    let mut pairs: Vec<(f64, f64)> = t
        .iter()
        .zip(v)
        .filter(|(t, v)| t.is_finite() && v.is_finite())
        .map(|(t, v)| (*t, *v))
        .collect();
    let dropped = v.len() - pairs.len();
    if dropped > 0 {
        notes.push(format!(
            "{name}: {dropped} samples without a finite time or value dropped"
        ));
    }
    // keep time order; drop repeated times (keep the last value)
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let before = pairs.len();
    let mut dedup: Vec<(f64, f64)> = Vec::with_capacity(pairs.len());
    for p in pairs {
        match dedup.last_mut() {
            Some(last) if last.0 == p.0 => *last = p,
            _ => dedup.push(p),
        }
    }
    if dedup.len() < before {
        notes.push(format!(
            "{name}: {} samples with a repeated time merged",
            before - dedup.len()
        ));
    }
    let times: Vec<f64> = dedup.iter().map(|p| p.0).collect();
    let mut values: Vec<f64> = dedup.iter().map(|p| p.1).collect();
    // The sysid preset's waveform is logged in the unit of the axis excited.
    let (scale, u) =
        if opts.preset.as_deref() == Some("sysid") && name == crate::data::sysid::TARGET {
            crate::data::sysid::target_scale(log)
        } else {
            (1.0, u)
        };
    if scale != 1.0 {
        values.iter_mut().for_each(|v| *v *= scale);
    }
    if opts.unwrap_yaw && u == "rad" && is_yaw_like(name) {
        unwrap_angle(&mut values);
        notes.push(format!("{name}: unwrapped (continuous across ±π)"));
    }
    if times.is_empty() {
        return Err(DataError::TooFewSamples {
            got: 0,
            need: opts.min_samples,
        });
    }
    Ok(Sel {
        name: name.to_string(),
        unit: u.to_string(),
        times,
        values,
        interp,
    })
}

/// Seconds of constant inputs kept before the first and after the last input change when the
/// flight or mode window is trimmed to the inputs' activity.
pub const ACTIVITY_MARGIN_S: f64 = 1.0;

/// The span common to all channels, cut to `opts.window` (see [`Window`]), as (lo, hi) on the
/// log clock; an empty window is an error.
fn common_window(
    log: &Log,
    sels: &[Sel],
    opts: &OpenOptions,
    notes: &mut Vec<String>,
) -> Result<(f64, f64), DataError> {
    let log_start = log.start_time();
    let span_lo = sels
        .iter()
        .map(|s| s.times[0])
        .fold(f64::NEG_INFINITY, f64::max);
    let span_hi = sels
        .iter()
        .map(|s| s.times[s.times.len() - 1])
        .fold(f64::INFINITY, f64::min);
    let bad = |from: f64, to: f64| DataError::BadWindow {
        from,
        to,
        start: span_lo - log_start,
        end: span_hi - log_start,
    };
    if span_hi.partial_cmp(&span_lo) != Some(std::cmp::Ordering::Greater) {
        return Err(bad(span_lo - log_start, span_hi - log_start));
    }
    let (lo, hi) = match &opts.window {
        Window::All => return Ok((span_lo, span_hi)),
        Window::Span { from, to } => {
            let lo = from.map_or(span_lo, |f| span_lo.max(log_start + f));
            let hi = to.map_or(span_hi, |t| span_hi.min(log_start + t));
            if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
                return Err(bad(
                    from.unwrap_or(lo - log_start),
                    to.unwrap_or(hi - log_start),
                ));
            }
            return Ok((lo, hi));
        }
        Window::Flight => flight_window(log, span_lo, span_hi, notes)?,
        Window::Mode(mode) => mode_window(log, mode, span_lo, span_hi, notes, &bad)?,
    };
    Ok(trim_to_activity(sels, lo, hi, log_start, notes))
}

/// When a log shows the vehicle flying, within some span.
struct Flying {
    /// The stretches, in time order.
    stretches: Vec<(f64, f64)>,
    /// What they are: `armed and airborne`, `armed` or `airborne`.
    state: &'static str,
    /// Which signal is missing (empty when both are there), for the note.
    missing: String,
}

/// The stretches of [lo, hi] in which the log shows the vehicle flying (armed and airborne,
/// or the one of the two the log has); `None` without either signal.
fn flying(log: &Log, lo: f64, hi: f64) -> Option<Flying> {
    let f = &log.flight;
    let (stretches, state, missing) = match (&f.armed, &f.airborne) {
        (None, None) => return None,
        (Some(a), Some(b)) => (
            intersect_intervals(&a.on_intervals(lo, hi), &b.on_intervals(lo, hi)),
            "armed and airborne",
            String::new(),
        ),
        (Some(a), None) => (
            a.on_intervals(lo, hi),
            "armed",
            format!(
                " (the log has no landed/airborne signal; looked for {})",
                f.looked_for
            ),
        ),
        (None, Some(b)) => (
            b.on_intervals(lo, hi),
            "airborne",
            format!(
                " (the log has no arming signal; looked for {})",
                f.looked_for
            ),
        ),
    };
    Some(Flying {
        stretches,
        state,
        missing,
    })
}

/// The signals [`flying`] read, e.g. `armed from HEARTBEAT base_mode armed flag`.
fn signal_sources(log: &Log) -> String {
    let mut out = Vec::new();
    if let Some(a) = &log.flight.armed {
        out.push(format!("armed from {}", a.source));
    }
    if let Some(b) = &log.flight.airborne {
        out.push(format!("airborne from {}", b.source));
    }
    if out.is_empty() {
        format!("no signal found; looked for {}", log.flight.looked_for)
    } else {
        out.join("; ")
    }
}

/// The armed and airborne stretch of [span_lo, span_hi] (the longest of several), with a note
/// saying what bounds it and what was dropped; the whole span when the log has no signal.
fn flight_window(
    log: &Log,
    span_lo: f64,
    span_hi: f64,
    notes: &mut Vec<String>,
) -> Result<(f64, f64), DataError> {
    let log_start = log.start_time();
    let rel = |t: f64| t - log_start;
    let Some(Flying {
        stretches,
        state,
        missing,
    }) = flying(log, span_lo, span_hi)
    else {
        notes.push(if log.format == Format::Csv {
            "window flight: a CSV log has no arming or landing signal; kept the whole log".into()
        } else {
            format!(
                "window flight: this {} log has no arming or landing signal (looked for {}); kept the whole log",
                log.format.name(),
                log.flight.looked_for
            )
        });
        return Ok((span_lo, span_hi));
    };
    let Some(&(a, b)) = stretches
        .iter()
        .max_by(|x, y| (x.1 - x.0).total_cmp(&(y.1 - y.0)))
    else {
        return Err(DataError::NotFlown {
            state: state.into(),
            from: rel(span_lo),
            to: rel(span_hi),
            signals: signal_sources(log),
        });
    };
    if stretches.len() > 1 {
        let list: Vec<String> = stretches
            .iter()
            .take(12)
            .map(|(x, y)| format!("{:.1}–{:.1} s", rel(*x), rel(*y)))
            .collect();
        notes.push(format!(
            "{} flying stretches ({}{}); kept the longest, {:.1}–{:.1} s",
            stretches.len(),
            list.join(", "),
            if stretches.len() > 12 { ", ..." } else { "" },
            rel(a),
            rel(b)
        ));
    }
    let mut bounds = bounding_changes(log, a, b);
    bounds.sort_by(|x, y| x.0.total_cmp(&y.0));
    let bounds: Vec<String> = bounds
        .into_iter()
        .map(|(t, verb, what)| format!("{verb} at {:.1} s ({what})", rel(t)))
        .collect();
    notes.push(format!(
        "kept {:.1}–{:.1} s: {state}{missing}{}; dropped {:.1} s before it and {:.1} s after it",
        rel(a),
        rel(b),
        if bounds.is_empty() {
            String::new()
        } else {
            format!(" ({})", bounds.join(", "))
        },
        a - span_lo,
        span_hi - b
    ));
    Ok((a, b))
}

/// The changes that bound the stretch [a, b]: per signal, the last switch on at or before `a`
/// and the first switch off at or after `b`, as (time, verb, what the log recorded).
fn bounding_changes(log: &Log, a: f64, b: f64) -> Vec<(f64, &'static str, &'static str)> {
    let eps = 1e-9 * a.abs().max(1.0);
    let mut out = Vec::new();
    let mut add = |track: &Option<StateTrack>, on_verb: &'static str, off_verb: &'static str| {
        let Some(t) = track else { return };
        if let Some(c) = t.changes.iter().rev().find(|c| c.on && c.time <= a + eps) {
            out.push((c.time, on_verb, c.what));
        }
        if let Some(c) = t.changes.iter().find(|c| !c.on && c.time >= b - eps) {
            out.push((c.time, off_verb, c.what));
        }
    };
    add(&log.flight.armed, "armed", "disarmed");
    add(&log.flight.airborne, "airborne", "landed");
    out
}

/// The longest stretch of [span_lo, span_hi] flown in `mode` (while armed and airborne when
/// the log tells), with a note.
fn mode_window(
    log: &Log,
    mode: &str,
    span_lo: f64,
    span_hi: f64,
    notes: &mut Vec<String>,
    bad: &dyn Fn(f64, f64) -> DataError,
) -> Result<(f64, f64), DataError> {
    let log_start = log.start_time();
    let segs = mode_segments(log, mode)?;
    let clipped: Vec<(f64, f64)> = segs
        .iter()
        .map(|&(a, b)| (a.max(span_lo), b.min(span_hi)))
        .filter(|(a, b)| b > a)
        .collect();
    if clipped.is_empty() {
        let (a, b) = segs
            .iter()
            .copied()
            .max_by(|x, y| (x.1 - x.0).total_cmp(&(y.1 - y.0)))
            .unwrap_or((span_lo, span_lo));
        return Err(bad(a - log_start, b - log_start));
    }
    let (stretches, how) = match flying(log, span_lo, span_hi) {
        Some(Flying {
            stretches: fly,
            state,
            ..
        }) => {
            let both = intersect_intervals(&clipped, &fly);
            if both.is_empty() {
                return Err(DataError::NotFlown {
                    state: format!("{state} in mode {mode}"),
                    from: span_lo - log_start,
                    to: span_hi - log_start,
                    signals: signal_sources(log),
                });
            }
            (both, format!(" while {state}"))
        }
        None => (clipped, String::new()),
    };
    let (a, b) = stretches
        .iter()
        .copied()
        .max_by(|x, y| (x.1 - x.0).total_cmp(&(y.1 - y.0)))
        .unwrap_or((span_lo, span_hi));
    notes.push(format!(
        "mode {mode}: longest stretch flown in it{how}, [{:.3} s, {:.3} s] ({} stretch{})",
        a - log_start,
        b - log_start,
        stretches.len(),
        if stretches.len() == 1 { "" } else { "es" }
    ));
    Ok((a, b))
}

/// [lo, hi] without the leading and trailing stretches where every input is constant (see
/// [`ACTIVITY_MARGIN_S`]); a note says what was trimmed. A change is a step larger than
/// max(1e-6 × the input's largest magnitude in the window, 1e-9).
fn trim_to_activity(
    sels: &[Sel],
    lo: f64,
    hi: f64,
    log_start: f64,
    notes: &mut Vec<String>,
) -> (f64, f64) {
    let mut first = f64::INFINITY;
    let mut last = f64::NEG_INFINITY;
    let mut any_input = false;
    for s in sels.iter().filter(|s| s.interp == Interp::Hold) {
        // the sample held at `lo`, then every sample up to `hi`
        let k0 = s.times.partition_point(|t| *t <= lo).saturating_sub(1);
        let k1 = s.times.partition_point(|t| *t <= hi);
        if k1 <= k0 {
            continue;
        }
        any_input = true;
        let v = &s.values[k0..k1];
        let t = &s.times[k0..k1];
        let scale = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let tol = (1e-6 * scale).max(1e-9);
        if let Some(k) = v.iter().position(|x| (x - v[0]).abs() > tol) {
            first = first.min(t[k]);
        }
        let end = v[v.len() - 1];
        if let Some(k) = v.iter().rposition(|x| (x - end).abs() > tol) {
            last = last.max(t[k + 1]);
        }
    }
    if !any_input || !first.is_finite() {
        return (lo, hi);
    }
    let a = lo.max(first - ACTIVITY_MARGIN_S);
    let b = hi.min(last + ACTIVITY_MARGIN_S).max(a);
    if a > lo || b < hi {
        notes.push(format!(
            "trimmed {:.1} s at the start and {:.1} s at the end where every input is constant (first input change at {:.1} s, last at {:.1} s, {ACTIVITY_MARGIN_S} s kept around them)",
            a - lo,
            hi - b,
            first - log_start,
            last - log_start
        ));
    }
    (a, b)
}

/// The flight modes flown in [a, b], as a note (`None` when the log has no modes).
fn mode_note(log: &Log, a: f64, b: f64) -> Option<String> {
    let log_start = log.start_time();
    let end = log.end_time();
    let mut parts: Vec<String> = Vec::new();
    for (i, (t, name)) in log.modes.iter().enumerate() {
        let stop = log.modes.get(i + 1).map(|m| m.0).unwrap_or(end);
        let (x, y) = (t.max(a), stop.min(b));
        if y > x {
            parts.push(format!(
                "{name} {:.1}–{:.1} s",
                x - log_start,
                y - log_start
            ));
        }
    }
    if parts.is_empty() {
        return None;
    }
    let n = parts.len();
    parts.truncate(12);
    Some(format!(
        "flight modes in the kept window: {}{}",
        parts.join(", "),
        if n > 12 { ", ..." } else { "" }
    ))
}

/// Gaps longer than `max_gap` in [lo, hi]: refused (the earliest is the error) or, with
/// [`GapPolicy::Longest`], the window shrunk to the longest stretch without one.
fn handle_gaps(
    sels: &[Sel],
    lo: f64,
    hi: f64,
    opts: &OpenOptions,
    log_start: f64,
    notes: &mut Vec<String>,
) -> Result<(f64, f64), DataError> {
    let mut all_gaps: Vec<(f64, f64, String)> = Vec::new();
    for s in sels {
        for (a, len) in find_gaps(&s.times, &s.values, lo, hi, opts.max_gap) {
            all_gaps.push((a, len, s.name.clone()));
        }
    }
    if all_gaps.is_empty() {
        return Ok((lo, hi));
    }
    match opts.gaps {
        GapPolicy::Refuse => {
            all_gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (a, len, ch) = all_gaps.swap_remove(0);
            Err(DataError::Gap {
                channel: ch,
                at: a - log_start,
                length: len,
                max_gap: opts.max_gap,
            })
        }
        GapPolicy::Longest => {
            let mut cuts: Vec<(f64, f64)> = all_gaps.iter().map(|(a, l, _)| (*a, a + l)).collect();
            cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let best = longest_clear_stretch(&cuts, lo, hi);
            notes.push(format!(
                "{} gaps longer than {:.3} s; kept the longest stretch without one, [{:.3} s, {:.3} s]",
                cuts.len(),
                opts.max_gap,
                best.0 - log_start,
                best.1 - log_start
            ));
            Ok(best)
        }
    }
}

/// The longest part of [lo, hi] that no cut (start, end), sorted by start, overlaps.
fn longest_clear_stretch(cuts: &[(f64, f64)], lo: f64, hi: f64) -> (f64, f64) {
    let mut best = (lo, lo);
    let mut cur = lo;
    for (a, b) in cuts {
        if *a - cur > best.1 - best.0 {
            best = (cur, *a);
        }
        cur = cur.max(*b);
    }
    if hi - cur > best.1 - best.0 {
        best = (cur, hi);
    }
    best
}

/// The channels sampled on the grid `lo + k·dt` within [lo, hi], one column each, without the
/// tail rows that fall a rounding error past a stream's end; too few rows, or a non-finite
/// value inside, is an error.
fn sample_on_grid(
    sels: &[Sel],
    lo: f64,
    hi: f64,
    dt: f64,
    min_samples: usize,
) -> Result<DMatrix<f64>, DataError> {
    let n = if hi > lo {
        ((hi - lo) / dt + 1e-9).floor() as usize + 1
    } else {
        0
    };
    if n < min_samples.max(1) {
        return Err(DataError::TooFewSamples {
            got: n,
            need: min_samples.max(1),
        });
    }
    let mut values = DMatrix::<f64>::zeros(n, sels.len());
    for (j, s) in sels.iter().enumerate() {
        let col = resample(&s.times, &s.values, lo, dt, n, s.interp);
        for (k, v) in col.into_iter().enumerate() {
            values[(k, j)] = v;
        }
    }
    // the last grid point can fall a rounding error past a stream's end: drop NaN tail rows
    let mut keep = n;
    while keep > 0 && (0..sels.len()).any(|j| !values[(keep - 1, j)].is_finite()) {
        keep -= 1;
    }
    if (0..keep).any(|k| (0..sels.len()).any(|j| !values[(k, j)].is_finite()))
        || keep < min_samples.max(1)
    {
        return Err(DataError::TooFewSamples {
            got: keep,
            need: min_samples.max(1),
        });
    }
    Ok(values.rows(0, keep).into_owned())
}

/// Put every unwrapped heading setpoint on the turn of the heading it is the setpoint of
/// ([`crate::data::setpoint::paired_input`]): each series is unwrapped on its own from its
/// first sample, so a setpoint and its attitude can start a turn apart (a DataFlash log that
/// starts at 359° and 1°, a tlog whose NAV_CONTROLLER_OUTPUT.nav_bearing has a history of its
/// own) and then differ by 2π throughout — which no controller sees, as it tracks the
/// shortest angle. The setpoint is shifted by the multiple of 2π that brings the median of
/// setpoint − heading over the window within π; each shift is noted.
fn align_heading_turns(
    values: &mut DMatrix<f64>,
    sels: &[Sel],
    n_inputs: usize,
    notes: &mut Vec<String>,
) {
    let unwrapped = |s: &Sel| s.unit == "rad" && is_yaw_like(&s.name);
    let inputs: Vec<&str> = sels[..n_inputs].iter().map(|s| s.name.as_str()).collect();
    for (j, out) in sels.iter().enumerate().skip(n_inputs) {
        if !unwrapped(out) {
            continue;
        }
        let Some(i) = crate::data::setpoint::paired_input(&out.name, &inputs)
            .and_then(|name| inputs.iter().position(|x| *x == name))
        else {
            continue;
        };
        if !unwrapped(&sels[i]) {
            continue;
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut diff: Vec<f64> = (0..values.nrows())
            .map(|k| values[(k, i)] - values[(k, j)])
            .collect();
        let mid = diff.len() / 2;
        let (_, median, _) = diff.select_nth_unstable_by(mid, f64::total_cmp);
        let turns = (*median / two_pi).round();
        if turns != 0.0 {
            values.column_mut(i).add_scalar_mut(-turns * two_pi);
            notes.push(format!(
                "{}: shifted by {:+.0}° onto the turn of {} (the two were unwrapped from \
                 different turns; the median difference is now {:.1}°)",
                sels[i].name,
                -turns * 360.0,
                out.name,
                (*median - turns * two_pi).to_degrees()
            ));
        }
    }
}

/// A note on what the reader skipped, if it skipped anything.
fn reader_note(s: &ReadStats) -> Option<String> {
    (s.skipped_bytes > 0 || s.crc_failures > 0 || s.undecodable > 0).then(|| {
        format!(
            "reader skipped {} bytes, {} frames with a bad checksum, {} undecodable messages{}",
            s.skipped_bytes,
            s.crc_failures,
            s.undecodable,
            if s.truncated {
                "; the file ends inside a record"
            } else {
                ""
            }
        )
    })
}

/// Every stretch (start, end on the log clock) flown in `mode` (case-insensitive), in log
/// order; the error lists the modes seen.
fn mode_segments(log: &Log, mode: &str) -> Result<Vec<(f64, f64)>, DataError> {
    let end = log.end_time();
    let segs: Vec<(f64, f64)> = log
        .modes
        .iter()
        .enumerate()
        .filter(|(_, (_, name))| name.eq_ignore_ascii_case(mode))
        .map(|(i, (t, _))| (*t, log.modes.get(i + 1).map(|m| m.0).unwrap_or(end)))
        .collect();
    if !segs.is_empty() {
        return Ok(segs);
    }
    let mut seen: Vec<&str> = log.modes.iter().map(|m| m.1.as_str()).collect();
    seen.sort();
    seen.dedup();
    Err(DataError::ModeNotFound {
        mode: mode.to_string(),
        seen: if seen.is_empty() {
            "none recorded".into()
        } else {
            seen.join(", ")
        },
    })
}

/// Relative size of the standard deviation, against the input's largest magnitude, under
/// which an input counts as constant.
pub const CONSTANT_INPUT_REL_STD: f64 = 1e-6;
/// Absolute standard deviation under which an input counts as constant.
pub const CONSTANT_INPUT_ABS_STD: f64 = 1e-9;
/// Standard deviation of an angle setpoint (unit `rad`) under which it varies too little to
/// identify anything: 0.5° = 0.0087 rad.
pub const MIN_ANGLE_SETPOINT_STD_RAD: f64 = 0.0087;
/// Coefficient of variation (std / |mean|) of another setpoint under which it varies too
/// little to identify anything.
pub const MIN_SETPOINT_CV: f64 = 0.01;
/// A channel recorded slower than the grid by more than this factor is warned about.
const RATE_TOLERANCE: f64 = 1.05;

/// Warnings on inputs of `d` (names in `inputs`; others are ignored) that cannot excite
/// anything: constant or nearly so (std at most max([`CONSTANT_INPUT_REL_STD`] × max |u|,
/// [`CONSTANT_INPUT_ABS_STD`])), or with too little variation (angles in rad: std below
/// [`MIN_ANGLE_SETPOINT_STD_RAD`]; others: std / |mean| below [`MIN_SETPOINT_CV`]). Each says
/// the measure and the threshold.
pub fn input_warnings(d: &Dataset, inputs: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    for name in inputs {
        let Some(j) = d.index_of(name) else { continue };
        let col = d.values.column(j);
        let n = col.len();
        if n == 0 {
            continue;
        }
        let unit = &d.channels[j].unit;
        let u = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let mean = col.iter().sum::<f64>() / n as f64;
        let std = (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        let max_abs = col.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let thr = (CONSTANT_INPUT_REL_STD * max_abs).max(CONSTANT_INPUT_ABS_STD);
        if std <= thr {
            out.push(format!(
                "input {name} is constant or nearly so over the dataset: std {std:.3e}{u} <= {thr:.3e}{u} (the larger of 1e-6 × max |{name}| = {max_abs:.4}{u} and 1e-9); it excites nothing, so nothing can be identified from it"
            ));
        } else if unit == "rad" {
            if std < MIN_ANGLE_SETPOINT_STD_RAD {
                out.push(format!(
                    "setpoint {name} varies too little to identify anything: std {std:.4} rad ({:.2}°) < 0.0087 rad (0.5°)",
                    std.to_degrees()
                ));
            }
        } else if mean.abs() > 0.0 && std / mean.abs() < MIN_SETPOINT_CV {
            out.push(format!(
                "setpoint {name} varies too little to identify anything: coefficient of variation std/|mean| = {std:.3e}{u} / {:.4e}{u} = {:.2e} < 0.01",
                mean.abs(),
                std / mean.abs()
            ));
        }
    }
    out
}

/// `r` Hz for a message: one decimal below 10 Hz, whole numbers above.
fn fmt_hz(r: f64) -> String {
    if r < 10.0 {
        format!("{r:.1}")
    } else {
        format!("{r:.0}")
    }
}

/// A grid rate at or below the recorded rate `r`: halves below 10 Hz, whole numbers above.
fn rate_at_most(r: f64) -> f64 {
    if r >= 10.0 {
        r.floor()
    } else if r >= 0.5 {
        (r * 2.0).floor() / 2.0
    } else {
        (r * 100.0).floor() / 100.0
    }
}

/// Warnings on channels whose samples in [lo, hi] come slower than the grid `rate` (by more
/// than 5 %): channels of one topic with the same rate share one warning.
fn rate_warnings(sels: &[Sel], lo: f64, hi: f64, rate: f64) -> Vec<String> {
    // (topic, recorded rate text, held?, recorded rate, channel names)
    let mut groups: Vec<(String, String, bool, f64, Vec<&str>)> = Vec::new();
    for s in sels {
        let k0 = s.times.partition_point(|t| *t < lo);
        let k1 = s.times.partition_point(|t| *t <= hi);
        if k1 < k0 + 2 {
            continue;
        }
        let span = s.times[k1 - 1] - s.times[k0];
        if span <= 0.0 {
            continue;
        }
        let recorded = (k1 - k0 - 1) as f64 / span;
        if rate <= recorded * RATE_TOLERANCE {
            continue;
        }
        let topic = split_channel(&s.name)
            .map(|(t, _)| t.to_string())
            .unwrap_or_default();
        let held = s.interp == Interp::Hold;
        let text = fmt_hz(recorded);
        match groups
            .iter_mut()
            .find(|g| g.0 == topic && g.1 == text && g.2 == held)
        {
            Some(g) => g.4.push(&s.name),
            None => groups.push((topic, text, held, recorded, vec![&s.name])),
        }
    }
    groups
        .into_iter()
        .map(|(_, text, held, recorded, names)| {
            format!(
                "{} recorded at {text} Hz, resampled to {rate} Hz: the dataset {} between samples; use --rate {} or less",
                names.join(", "),
                if held {
                    "holds each value"
                } else {
                    "interpolates"
                },
                rate_at_most(recorded)
            )
        })
        .collect()
}
