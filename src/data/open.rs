//! The single entry point other modules use: [`open`] a log of any supported format, pick
//! channels (by name or preset), put them on a uniform grid, select a window, and say what was
//! skipped on the way.

use crate::data::dataflash::{is_dataflash, read_dataflash};
use crate::data::log::{split_channel, Format, Log, ReadStats};
use crate::data::resample::{find_gaps, resample, unwrap_angle, Interp};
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

/// Settings of [`open`]. `Default` gives 50 Hz, the whole log, 1 s maximum gap, refuse gaps,
/// yaw unwrapped, format sniffed.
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
    /// Window start, s after the first message of the log.
    pub from: Option<f64>,
    /// Window end, s after the first message of the log.
    pub to: Option<f64>,
    /// Keep only the longest stretch flown in this flight mode (e.g. `STABILIZE`, `OFFBOARD`).
    pub mode: Option<String>,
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
            from: None,
            to: None,
            mode: None,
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
    /// Plain-language notes on what was converted, unwrapped, split or skipped.
    pub notes: Vec<String>,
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
        Format::Csv => Vec::new(),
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
/// the spans of all channels with the window (`from`/`to` in s after the log's first message,
/// and the longest stretch of `mode`); check gaps; sample on the grid `t0 + k/rate` — inputs by
/// zero-order hold, outputs by linear interpolation.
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
        if p != "attitude" {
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
    wanted.push("vehicle_status".into());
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
    let sels = gather_selected(log, &inputs, &outputs, opts, &mut notes)?;
    let log_start = log.start_time();
    let (lo, hi) = common_window(log, &sels, opts, &mut notes)?;
    let (lo, hi) = handle_gaps(&sels, lo, hi, opts, log_start, &mut notes)?;
    let dt = 1.0 / opts.rate;
    let values = sample_on_grid(&sels, lo, hi, dt, opts.min_samples)?;
    let keep = values.nrows();
    let channels = sels
        .iter()
        .map(|s| Channel {
            name: s.name.clone(),
            unit: s.unit.clone(),
        })
        .collect();
    notes.extend(reader_note(&log.stats));
    let window = (lo - log_start, lo - log_start + (keep as f64 - 1.0) * dt);
    Ok(Opened {
        dataset: Dataset {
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
        },
        inputs,
        outputs,
        format: log.format,
        stats: log.stats.clone(),
        window,
        notes,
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

/// The span common to all channels, narrowed to `from`/`to` and to the longest stretch of
/// `mode`, as (lo, hi) on the log clock; an empty window is an error.
fn common_window(
    log: &Log,
    sels: &[Sel],
    opts: &OpenOptions,
    notes: &mut Vec<String>,
) -> Result<(f64, f64), DataError> {
    let log_start = log.start_time();
    let mut lo = sels
        .iter()
        .map(|s| s.times[0])
        .fold(f64::NEG_INFINITY, f64::max);
    let mut hi = sels
        .iter()
        .map(|s| s.times[s.times.len() - 1])
        .fold(f64::INFINITY, f64::min);
    let (span_lo, span_hi) = (lo, hi);
    if let Some(f) = opts.from {
        lo = lo.max(log_start + f);
    }
    if let Some(t) = opts.to {
        hi = hi.min(log_start + t);
    }
    if let Some(mode) = &opts.mode {
        let (a, b) = mode_segment(log, mode)?;
        notes.push(format!(
            "mode {mode}: longest stretch [{:.3} s, {:.3} s]",
            a - log_start,
            b - log_start
        ));
        lo = lo.max(a);
        hi = hi.min(b);
    }
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return Err(DataError::BadWindow {
            from: opts.from.unwrap_or(lo - log_start),
            to: opts.to.unwrap_or(hi - log_start),
            start: span_lo - log_start,
            end: span_hi - log_start,
        });
    }
    Ok((lo, hi))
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

/// Longest stretch (start, end on the log clock) flown in `mode` (case-insensitive).
fn mode_segment(log: &Log, mode: &str) -> Result<(f64, f64), DataError> {
    let end = log.end_time();
    let mut best: Option<(f64, f64)> = None;
    for (i, (t, name)) in log.modes.iter().enumerate() {
        if !name.eq_ignore_ascii_case(mode) {
            continue;
        }
        let stop = log.modes.get(i + 1).map(|m| m.0).unwrap_or(end);
        if best.map(|(a, b)| stop - t > b - a).unwrap_or(true) {
            best = Some((*t, stop));
        }
    }
    best.ok_or_else(|| {
        let mut seen: Vec<&str> = log.modes.iter().map(|m| m.1.as_str()).collect();
        seen.sort();
        seen.dedup();
        DataError::ModeNotFound {
            mode: mode.to_string(),
            seen: if seen.is_empty() {
                "none recorded".into()
            } else {
                seen.join(", ")
            },
        }
    })
}
