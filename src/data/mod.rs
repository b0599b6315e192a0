//! Datasets and the readers/writers of the formats mavid takes in and writes out.
//!
//! A [`Dataset`] is a table on a uniform time grid: one row per sample, one column per named
//! channel, each channel with its unit. Readers of asynchronous logs (tlog, ULog, DataFlash)
//! resample onto such a grid.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A named signal with its unit (SI unless the name says otherwise, e.g. `roll_deg`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Channel {
    /// Column name, e.g. `ATTITUDE.roll` or `u1`.
    pub name: String,
    /// Unit, e.g. `rad`, `rad/s`, `m/s`, or empty when dimensionless/unknown.
    pub unit: String,
}

/// Uniformly sampled multichannel data.
///
/// Convention: samples are rows, channels are columns (`values[(k, j)]` is channel `j` at
/// sample `k`, taken at time `start_time + k * sample_time`).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Sample time in seconds (> 0).
    pub sample_time: f64,
    /// Time of the first sample in seconds (on whatever clock the source used).
    pub start_time: f64,
    /// One entry per column of `values`.
    pub channels: Vec<Channel>,
    /// N × channels matrix of samples.
    pub values: DMatrix<f64>,
    /// Where the data came from (file name, window, ...), for reports.
    pub provenance: String,
}

impl Dataset {
    /// Number of samples (rows).
    pub fn len(&self) -> usize {
        self.values.nrows()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.values.nrows() == 0
    }

    /// Column index of the channel called `name`, if any.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.name == name)
    }

    /// Names of all channels, in column order.
    pub fn channel_names(&self) -> Vec<&str> {
        self.channels.iter().map(|c| c.name.as_str()).collect()
    }
}
pub mod csv;
pub mod dataflash;
pub mod error;
pub mod log;
pub mod open;
pub mod resample;
pub mod setpoint;
pub mod sysid;
pub mod table;
pub mod tlog;
pub mod ulog;

pub use error::DataError;
pub use open::{open, OpenOptions, Opened};
