//! Typed errors of the log readers and of [`crate::data::open`]: one variant per way a file or
//! a setting can be wrong, each saying what to do about it.

use std::path::PathBuf;

/// Everything that can go wrong while reading a log or turning it into a [`crate::data::Dataset`].
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be read at all.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Operating-system error.
        source: std::io::Error,
    },
    /// The file's first bytes match none of the formats (tlog, ULog, DataFlash, CSV).
    #[error("{path}: unknown log format (expected a .tlog, .ulg, .bin or .csv file); pass --format to force one")]
    UnknownFormat {
        /// File that was sniffed.
        path: PathBuf,
    },
    /// The file header is not valid for the format it claims to be.
    #[error("{format} header is invalid: {reason}")]
    BadHeader {
        /// Format name (`ulog`, `csv`, ...).
        format: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Nothing decodable was found in the file.
    #[error("no readable messages in the {format} file ({skipped_bytes} bytes skipped); is the file truncated or of another format?")]
    NoMessages {
        /// Format name.
        format: &'static str,
        /// Bytes that did not parse.
        skipped_bytes: u64,
    },
    /// A requested channel is not in the log.
    #[error("channel `{name}` is not in the log; run `mavid inspect` to list the messages and fields (similar: {similar})")]
    ChannelNotFound {
        /// Requested channel, e.g. `ATTITUDE.roll`.
        name: String,
        /// Comma-separated similar names, or `none`.
        similar: String,
    },
    /// A preset's signals are missing in this log.
    #[error("preset `{preset}` needs {missing} which this {format} log does not contain; choose channels with --inputs/--outputs")]
    PresetUnavailable {
        /// Preset name.
        preset: String,
        /// Format of the log.
        format: &'static str,
        /// Missing signal(s).
        missing: String,
    },
    /// An unknown preset name.
    #[error("unknown preset `{0}` (known: attitude)")]
    UnknownPreset(String),
    /// No channels selected.
    #[error("no channels selected: give --preset attitude or --inputs/--outputs")]
    NoChannels,
    /// Bad resampling rate.
    #[error("resampling rate must be a finite number > 0 Hz, got {0}")]
    BadRate(f64),
    /// Bad gap threshold.
    #[error("maximum gap must be a finite number > 0 s, got {0}")]
    BadMaxGap(f64),
    /// The requested window is empty or outside the log.
    #[error("window [{from:.3} s, {to:.3} s] does not overlap the data, which spans [{start:.3} s, {end:.3} s] (times relative to the log start)")]
    BadWindow {
        /// Requested start, s.
        from: f64,
        /// Requested end, s.
        to: f64,
        /// Data start, s.
        start: f64,
        /// Data end, s.
        end: f64,
    },
    /// The default window (`flight`) found no armed and airborne time where the channels
    /// have data.
    #[error("the log shows the vehicle {state} at no time in [{from:.1} s, {to:.1} s], where the selected channels have data ({signals}); pass --window all to keep the whole log, or --window FROM..TO")]
    NotFlown {
        /// The state looked for, e.g. `armed and airborne`.
        state: String,
        /// Start of the channels' common span, s after the log start.
        from: f64,
        /// End of the channels' common span, s after the log start.
        to: f64,
        /// The signals read, e.g. `armed from EV events ...`.
        signals: String,
    },
    /// The flight mode asked for never occurs.
    #[error("flight mode `{mode}` does not occur in the log (modes seen: {seen})")]
    ModeNotFound {
        /// Requested mode.
        mode: String,
        /// Modes present.
        seen: String,
    },
    /// Too few samples remain to make a dataset.
    #[error("only {got} samples after selection and resampling, need at least {need}; widen the window or raise --rate")]
    TooFewSamples {
        /// Samples available.
        got: usize,
        /// Samples required.
        need: usize,
    },
    /// A gap in a channel is longer than allowed.
    #[error("channel `{channel}` has no sample for {length:.3} s from t = {at:.3} s (limit {max_gap:.3} s); choose a window without it (--from/--to), raise --max-gap, or pass --gaps longest")]
    Gap {
        /// Channel with the gap.
        channel: String,
        /// Gap start relative to the log start, s.
        at: f64,
        /// Gap length, s.
        length: f64,
        /// Allowed gap, s.
        max_gap: f64,
    },
    /// A CSV file is malformed.
    #[error("CSV line {line}: {reason}")]
    Csv {
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        reason: String,
    },
}
