//! Typed errors of the frequency-domain analysis: one variant per way the data or the settings
//! can be wrong, each message saying what to do about it.

use thiserror::Error;

/// Everything that can go wrong when estimating a frequency response.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FreqError {
    /// Fewer samples than one analysis window needs.
    #[error(
        "too few samples for a frequency response: {what} needs at least {need} samples, the data has {got}; \
         record a longer excitation or use shorter windows"
    )]
    TooFewSamples {
        /// What needs them, e.g. `a Welch window of 256 samples`.
        what: String,
        /// Samples needed.
        need: usize,
        /// Samples given.
        got: usize,
    },
    /// A NaN or infinite value.
    #[error("`{channel}` has a non-finite value at sample {sample}; remove or interpolate the bad samples first")]
    NonFinite {
        /// Channel name.
        channel: String,
        /// Sample index, 0-based.
        sample: usize,
    },
    /// Two series that must have the same length do not.
    #[error("`{a}` has {a_len} samples but `{b}` has {b_len}")]
    LengthMismatch {
        /// First series.
        a: String,
        /// Its length.
        a_len: usize,
        /// Second series.
        b: String,
        /// Its length.
        b_len: usize,
    },
    /// A setting outside its range.
    #[error("{name} = {value} is invalid: {reason}")]
    BadSetting {
        /// Setting name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// The valid range.
        reason: &'static str,
    },
    /// A channel that is not in the data.
    #[error("channel `{0}` is not in the data")]
    MissingChannel(String),
    /// The model and the data disagree (channels, sample time).
    #[error("model and data do not fit together: {0}")]
    ModelMismatch(String),
}
