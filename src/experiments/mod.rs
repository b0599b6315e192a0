//! Experiments: the benchmark plants, data protocols and simulator flights that `mavid bench`
//! and the tests run, as library code with typed rows. The command line only renders them.
//!
//! # Layout
//! - [`narendra`]: the Narendra–Parthasarathy MIMO plant (paper eq. 41–42), the paper's §3.1
//!   settings, and the free-run experiments (paper settings, automatic structure, richer
//!   training data checked on inputs it never saw).
//! - [`daisy`]: the DaISy benchmark protocol (Favoreel et al. 1998, Table 4) on the sets
//!   under `../shared/data/daisy`.
//! - [`generalise`]: the default `--auto` on every DaISy set and on real ArduCopter flight
//!   logs, against the best published errors and the trivial model.
//! - [`simulator`]: a plan flown against an in-process bundled simulator on loopback UDP, and
//!   the simulator flight pairs (trained on one flight, validated on another).

pub mod daisy;
pub mod generalise;
pub mod narendra;
pub mod simulator;

use std::path::{Path, PathBuf};

use crate::data::DataError;
use crate::flight::FlightError;
use crate::ident::IdentError;

/// Why an experiment could not be run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The identification core refused the data or the settings.
    #[error(transparent)]
    Ident(#[from] IdentError),
    /// A data file could not be read.
    #[error(transparent)]
    Data(#[from] DataError),
    /// A data set is not a valid CSV.
    #[error(transparent)]
    Csv(#[from] crate::data::csv::CsvError),
    /// The bundled simulator could not be started or stopped.
    #[error(transparent)]
    Simulator(#[from] mavid_sim::endpoint::EndpointError),
    /// A built-in plan did not parse or check.
    #[error("built-in plan: {0}")]
    Plan(#[from] mavid_excitation::PlanError),
    /// A simulator flight failed.
    #[error(transparent)]
    Flight(#[from] FlightError),
    /// The simulator or the async runtime could not be started or stopped.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// An experiment step failed; `what` says which.
    #[error("{what}: {source}")]
    Step {
        /// The step.
        what: String,
        /// What went wrong.
        source: Box<ExperimentError>,
    },
    /// The experiment produced nothing to report.
    #[error("{0}")]
    Empty(String),
}

/// Name the step an error comes from (`.during("reading the set")?`).
pub(crate) trait During<T> {
    /// Wrap the error with the step that failed.
    fn during(self, what: impl Into<String>) -> Result<T>;
}

impl<T, E: Into<ExperimentError>> During<T> for std::result::Result<T, E> {
    fn during(self, what: impl Into<String>) -> Result<T> {
        self.map_err(|e| ExperimentError::Step {
            what: what.into(),
            source: Box::new(e.into()),
        })
    }
}

/// Result of an experiment.
pub type Result<T> = std::result::Result<T, ExperimentError>;

/// The first folder holding what `holds` looks for among `given`, `$MAVID_SHARED_DATA/<sub>`
/// and `../shared/data/<sub>` (from the working directory, then from the crate): where the
/// real data of ../shared is found when it is there.
pub fn shared_data_dir(
    sub: &str,
    given: Option<&Path>,
    holds: impl Fn(&Path) -> bool,
) -> Option<PathBuf> {
    let mut c: Vec<PathBuf> = given.into_iter().map(Path::to_path_buf).collect();
    if let Ok(s) = std::env::var("MAVID_SHARED_DATA") {
        c.push(PathBuf::from(s).join(sub));
    }
    c.push(PathBuf::from("../shared/data").join(sub));
    c.push(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")).join(sub));
    c.into_iter().find(|p| holds(p))
}
