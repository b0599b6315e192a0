//! Frequency-domain analysis of measured data and identified models: what a person who
//! identifies multirotors reads first.
//!
//! # Layout
//! - [`spectra`]: Welch auto/cross spectra, the H1 response and the coherence γ² (the
//!   conventions of `scipy.signal.csd`/`coherence`/`welch`), CIFER-style composite windows,
//!   the excited lines of a periodic input.
//! - [`response`]: a state-space model's H(e^{j2πfT}); each rule's local model; the fuzzy model
//!   frozen at operating points (the rule centres or named points).
//! - [`figures`]: bandwidth, phase crossovers, equivalent delay, resonance, step-response figures,
//!   the band of good coherence.
//! - [`analysis`]: one dataset's analysis ([`analyze`]): every pair, verdicts per axis, coupling,
//!   the model overlaid.
//! - [`gauge`]: the running coherence of a flight in progress and its verdict.
//! - [`error`] — the error type, [`FreqError`].
//!
//! Pure like `ident`: no tokio, no files, no clock. FFTs by `realfft` (on `rustfft`).

pub mod analysis;
pub mod error;
pub mod figures;
pub mod gauge;
pub mod response;
pub mod spectra;

pub use analysis::{analyze, Analysis, AnalyzeSettings, AxisVerdict, Estimator, PairAnalysis};
pub use error::FreqError;
pub use realfft::num_complex::Complex64;
