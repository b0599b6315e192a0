//! Errors of the report: one variant per way the input or the file system can be wrong.

use std::path::PathBuf;

/// Everything that can stop a report from being written.
///
/// The messages say what was wrong and what to do; none of them is a panic.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Two series that must have one value per sample have different lengths.
    #[error(
        "report input: {what} has {got} values but {expected} were expected \
         (one per sample of `{reference}`); pass series of equal length"
    )]
    LengthMismatch {
        /// The series that is too long or too short.
        what: String,
        /// The series that sets the length (usually a time axis).
        reference: String,
        /// Length of `reference`.
        expected: usize,
        /// Length of `what`.
        got: usize,
    },
    /// A number that must be finite and positive is not (e.g. the sample time).
    #[error("report input: {what} is {value}, but it must be a finite number > 0")]
    NotPositive {
        /// Which number.
        what: String,
        /// Its value.
        value: f64,
    },
    /// The input declares no output channel, so there is nothing to compare.
    #[error("report input: the model has no outputs; a report needs at least one output channel")]
    NoOutputs,
    /// A rule's chosen order exceeds the number of Hankel singular values given for it.
    #[error(
        "report input: {rule} has order {order} but only {available} Hankel singular values; \
         pass all singular values or an order ≤ {available}"
    )]
    OrderBeyondSingularValues {
        /// Rule label.
        rule: String,
        /// Chosen order n.
        order: usize,
        /// Number of singular values given.
        available: usize,
    },
    /// The model could not be evaluated on a dataset (missing channel, too few samples, ...).
    #[error("cannot evaluate the model for the report: {0}")]
    Model(#[from] crate::ident::IdentError),
    /// plotters could not draw a figure (this is a bug in mavid, not in the data).
    #[error("could not draw the figure `{figure}`: {message} (please report this as a bug)")]
    Plot {
        /// Figure id.
        figure: String,
        /// What plotters said.
        message: String,
    },
    /// A file or directory could not be created or written.
    #[error("cannot write {path}: {source}; check that the directory exists and is writable")]
    Io {
        /// The path being written.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}
