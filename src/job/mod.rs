//! The identification job, from a data source description to a model and its figures.
//! `mavid identify`, `mavid fly` (through [`crate::flight::identify`]) and `mavid bench
//! quality` all run it, so the numbers they print, the model file and the report agree.
//!
//! # Layout
//! - [`source`]: [`Source`] — a data file and the channels, window and grid to read from it.
//! - [`identify`]: [`Job`] — the search or fixed settings, the initial-state rule, and
//!   [`Identified`]: the model, the structure chosen, the trials, training and held-out
//!   [`Evaluation`]s; [`evaluate`], the one evaluation behind every printed figure.
//! - [`baseline`]: the trivial, mean, zero and linear models beside the model.
//! - [`report`]: the job's HTML report (the model's report with its baselines).
//! - [`baseline`]: [`Baselines`] — the trivial (setpoint), mean, zero and linear models scored
//!   like the model, and a warning when one does at least as well.

pub mod baseline;
pub mod identify;
pub mod report;
pub mod source;

pub use baseline::{BaselineRow, Baselines};
pub use identify::{evaluate, AutoSearch, Evaluation, Identified, Job, Search};
pub use source::{Loaded, Source, SourceError};
