//! Typed errors of the identification core: one variant per way user data or settings can be
//! wrong. Every message says what was wrong and what to do about it.

use thiserror::Error;

/// Everything that can go wrong when identifying or evaluating a fuzzy model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IdentError {
    /// Fewer samples than the settings need.
    #[error(
        "too few samples: {what} needs at least {needed} samples, the data has {got}; \
         record longer data or lower s / alpha / beta / rules"
    )]
    TooFewSamples {
        /// What needs them, e.g. "OKID with s = 10 and 4 rules (252 unknowns per output)".
        what: String,
        /// Minimum number of samples.
        needed: usize,
        /// Samples available.
        got: usize,
    },
    /// A NaN or infinite value in the data.
    #[error(
        "channel `{channel}` has a non-finite value ({value}) at sample {sample}; \
         remove or interpolate the bad samples before identification"
    )]
    NonFinite {
        /// Channel name.
        channel: String,
        /// Sample (row) index, 0-based.
        sample: usize,
        /// The value as printed.
        value: String,
    },
    /// A value so large that the sums of products identification forms would overflow.
    #[error(
        "channel `{channel}` has the value {value} at sample {sample}, beyond ±{limit:e}: the \
         sums of products of such values overflow; rescale the channel (other units) or \
         remove the bad samples before identification"
    )]
    TooLarge {
        /// Channel name.
        channel: String,
        /// Sample (row) index, 0-based.
        sample: usize,
        /// The value as printed.
        value: String,
        /// The largest magnitude accepted ([`super::MAX_MAGNITUDE`]).
        limit: f64,
    },
    /// A channel that does not vary: VAF/fit are undefined and z-scores divide by zero.
    #[error(
        "channel `{channel}` is constant (value {value}) in {context}: {why}; \
         use a channel that varies, leave this one out (with a preset, name the other \
         channels with --inputs and --outputs), or choose a longer or other window"
    )]
    ConstantChannel {
        /// Channel name.
        channel: String,
        /// Its constant value.
        value: f64,
        /// Where it was constant, e.g. "the validation data".
        context: String,
        /// Why that is a problem here.
        why: String,
    },
    /// The least-squares regressor does not have full column rank (or is numerically so).
    #[error(
        "rank-deficient regressor in {what}: reciprocal condition number {rcond:.3e} \
         (limit {limit:.1e}); the data do not excite all {unknowns} unknowns — use a richer \
         input, fewer rules or a smaller s, and check for duplicated or constant channels"
    )]
    RankDeficient {
        /// Which regression.
        what: String,
        /// Estimated reciprocal condition number (1-norm) of the equilibrated normal matrix.
        rcond: f64,
        /// Threshold below which the problem is rejected.
        limit: f64,
        /// Number of unknowns per output.
        unknowns: usize,
    },
    /// Invalid number of clusters/rules.
    #[error("number of clusters/rules must be at least 2 (got {0}) for a fuzzy antecedent; use --rules 2 or more, or --rules 1 without --antecedent (or --antecedent linear) for a linear model")]
    InvalidClusters(usize),
    /// Invalid fuzziness exponent.
    #[error(
        "fuzziness eta must be a finite number greater than 1 (got {0}); 1.25 or 2 are common"
    )]
    InvalidFuzziness(f64),
    /// Requested order larger than the Hankel matrix supports.
    #[error(
        "order n = {order} is larger than rule {rule}'s Hankel matrix allows (numerical rank {rank}, \
         size {rows}x{cols}); choose n <= {rank} or increase alpha/beta"
    )]
    OrderTooLarge {
        /// Requested order.
        order: usize,
        /// Rule index (0-based).
        rule: usize,
        /// Numerical rank of H0.
        rank: usize,
        /// Rows of H0 (alpha·m).
        rows: usize,
        /// Columns of H0 (beta·r).
        cols: usize,
    },
    /// A channel name that is not in the data.
    #[error("unknown channel `{name}` for {role}; the data has: {available}")]
    UnknownChannel {
        /// The requested name.
        name: String,
        /// inputs / outputs / antecedent.
        role: String,
        /// Comma-separated list of the channels that exist.
        available: String,
    },
    /// Any other impossible setting, with the reason.
    #[error("invalid setting: {0}")]
    InvalidSetting(String),
    /// Matrices/data of inconsistent sizes (a model applied to data it does not fit, ...).
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    /// A model file that cannot be parsed or has an unsupported schema.
    #[error("model JSON: {0}")]
    ModelFormat(String),
    /// A free-run simulation (or the free response behind an initial-state estimate) became
    /// non-finite on finite data: the model diverged, not the data.
    /// A candidate's free run on a selection fold left the bounded envelope of the measured
    /// output (its range widened by that range on each side): `--auto` never picks it.
    #[error(
        "the free run of output `{output}` left the envelope {low:.4} .. {high:.4} of the \
         measured output at sample {sample} of a selection fold (value {value:.4e}): the \
         candidate is drifting or diverging"
    )]
    LeftEnvelope {
        /// The output.
        output: String,
        /// Row of the fold's data.
        sample: usize,
        /// The predicted value.
        value: f64,
        /// Lower edge of the envelope.
        low: f64,
        /// Upper edge of the envelope.
        high: f64,
    },
    #[error(
        "the model diverged (the data are fine): its {what} is no longer finite at sample \
         {sample}; the largest spectral radius of a rule's A is {radius}{hint}. Identify again \
         with a lower --order, with --refine (fits the free run) or with --auto (chooses the \
         structure by its free run), and check the `stability:` line of `mavid identify`",
        radius = super::stability::format_radius(*.spectral_radius),
        hint = diverged_hint(*.spectral_radius)
    )]
    Diverged {
        /// What diverged, e.g. "free run of output `roll`" or "free response from the initial
        /// state (initial-state estimate over the first 400 samples)".
        what: String,
        /// Sample (row) index, 0-based, where it was first non-finite.
        sample: usize,
        /// Largest spectral radius of the rules' A matrices (NaN when a matrix is non-finite).
        spectral_radius: f64,
    },
}

/// Why a model with largest per-rule spectral radius `rho` diverges, for [`IdentError::Diverged`].
fn diverged_hint(rho: f64) -> &'static str {
    use super::stability::MARGINAL_TOLERANCE as TOL;
    if !rho.is_finite() {
        " (a non-finite model matrix)"
    } else if rho > 1.0 + TOL {
        " (outside the unit circle: unstable)"
    } else if rho >= 1.0 - TOL {
        " (on the unit circle: marginal, integrator-like)"
    } else {
        " (every rule is stable alone: the blend of the rules diverges)"
    }
}

/// Result alias of the identification core.
pub type Result<T> = std::result::Result<T, IdentError>;
