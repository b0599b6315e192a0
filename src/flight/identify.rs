//! The thin adapter between a flown run and the identification core: the one place where the
//! flight's dataset columns are mapped to the core's inputs and outputs.

use serde::Serialize;

use crate::data::Dataset;

/// Inputs of the identified model: the commanded attitude setpoints (rad).
pub const INPUTS: [&str; 3] = ["roll_cmd", "pitch_cmd", "yaw_cmd"];
/// Outputs of the identified model: the measured attitude (rad, yaw unwrapped).
pub const OUTPUTS: [&str; 3] = ["roll", "pitch", "yaw"];

/// Free-run VAF (paper eq. 44) per output, percent.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct VafReport {
    /// Output channel names.
    pub outputs: Vec<String>,
    /// Free-run VAF per output, %.
    pub free_run_vaf_pct: Vec<f64>,
    /// One-step VAF per output, %.
    pub one_step_vaf_pct: Vec<f64>,
}

/// Why identification after a flight failed.
#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    /// The identification core is not part of this build yet.
    #[error("the identification core is not available in this build: {0}")]
    Unavailable(String),
}

/// Identify a model from `train` and validate it on `validation`; returns the model as JSON
/// text and the validation VAF.
pub fn identify_and_validate(
    _train: &Dataset,
    _validation: &Dataset,
    _rules: usize,
    _seed: u64,
) -> Result<(String, VafReport), AdapterError> {
    Err(AdapterError::Unavailable(
        "branch `core` not merged yet".into(),
    ))
}
