//! The thin adapter between a flown run and the identification core: the one place where the
//! flight's dataset columns are mapped to the core's inputs and outputs, and where the settings
//! `mavid fly --identify` uses are chosen.

use serde::Serialize;

use crate::data::Dataset;
use crate::ident::{self, AntecedentStructure, IdentifySettings};

/// Inputs of the identified model: the commanded attitude setpoints (rad).
pub const INPUTS: [&str; 3] = ["roll_cmd", "pitch_cmd", "yaw_cmd"];
/// Outputs of the identified model: the measured attitude (rad, yaw unwrapped).
pub const OUTPUTS: [&str; 3] = ["roll", "pitch", "yaw"];
/// Antecedent of the fuzzy candidates `fly` tries: the yaw tracking error (a derived variable,
/// input minus output, so the free run computes it from the model's own yaw).
pub const SCHEDULING: [&str; 1] = ["yaw_cmd-yaw"];

/// Free-run and one-step VAF (paper eq. 44) per output on the validation data, percent.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct VafReport {
    /// Output channel names.
    pub outputs: Vec<String>,
    /// Free-run VAF per output, % (empty when the simulation diverged).
    pub free_run_vaf_pct: Vec<f64>,
    /// One-step VAF per output, %.
    pub one_step_vaf_pct: Vec<f64>,
    /// Samples of the validation data.
    pub validation_samples: usize,
    /// The settings used (as JSON).
    pub settings: serde_json::Value,
}

/// Why identification after a flight failed.
#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    /// The core refused the data or the settings.
    #[error("identification failed: {0}")]
    Ident(#[from] ident::IdentError),
    /// The model could not be written as JSON.
    #[error("model serialisation failed: {0}")]
    Json(String),
}

/// The base settings `mavid fly --identify` uses for attitude data at the setpoint rate (50 Hz):
/// a single rule (linear structure), minimum-norm least squares; s, α = β and the order given
/// here (10, 20, 6) are replaced by the structure [`identify_and_validate`] chooses on the
/// training flight (the OKID regressor of 50 Hz attitude
/// data is sometimes just below the strict conditioning limit). The antecedent here is linear;
/// [`identify_and_validate`] adds the fuzzy candidates scheduled on [`SCHEDULING`].
/// `mavid identify` offers the full choice.
pub fn fly_settings(seed: u64) -> IdentifySettings {
    let mut s = IdentifySettings {
        seed,
        s: 10,
        alpha: 20,
        beta: 20,
        order: Some(6),
        least_squares: ident::okid::LeastSquares::MinimumNorm,
        ..IdentifySettings::default()
    };
    s.antecedent.structure = AntecedentStructure::Linear;
    s
}

/// The dataset as deviations from the operating point: each input and output channel minus its
/// mean over the `settle_before` rows (`phase` = 0; unchanged when there are none, e.g. a
/// later part of a flight that was already referred to its trim). A
/// flight's trim (its yaw in particular) is arbitrary, and a state-space model simulated from a
/// zero state describes deviations, so both flights are put on the same footing.
pub fn deviations_from_trim(data: &Dataset) -> Dataset {
    let mut d = data.clone();
    let phase = data.index_of("phase");
    let rows: Vec<usize> = (0..data.len())
        .filter(|k| phase.is_some_and(|p| data.values[(*k, p)] == 0.0))
        .collect();
    if rows.is_empty() {
        return d;
    }
    for name in INPUTS.iter().chain(OUTPUTS.iter()) {
        if let Some(j) = data.index_of(name) {
            if data.is_empty() {
                continue;
            }
            let trim = rows.iter().map(|k| data.values[(*k, j)]).sum::<f64>() / rows.len() as f64;
            for k in 0..d.len() {
                d.values[(k, j)] -= trim;
            }
        }
    }
    d
}

/// Identify a model from `train` (inputs [`INPUTS`], outputs [`OUTPUTS`], both as
/// [`deviations_from_trim`]) with `settings` and validate it on `validation` (likewise);
/// returns the model as JSON text and the validation metrics. The model's inputs and outputs
/// are deviations from the trim of the flight it is applied to.
pub fn identify_and_validate(
    train: &Dataset,
    validation: &Dataset,
    settings: &IdentifySettings,
) -> Result<(String, VafReport), AdapterError> {
    // The structure (s, α = β, n, and linear or fuzzy) is chosen by free-run error on the last
    // 25 % of the training flight (ident::auto, time-ordered): a fixed structure sometimes gave
    // a model whose free run diverged on a separate flight (the 50 Hz attitude regressor is
    // close to collinear).
    //
    // The fuzzy candidates have three rules scheduled on the yaw tracking error yaw_cmd − yaw
    // ([`SCHEDULING`]). Under yaw steps the attitude loop is not linear: the controller works on
    // the body-frame error of the target attitude, so while yaw lags its target the roll and
    // pitch errors are rotated into each other by the yaw error (a product of yaw error and
    // roll/pitch error), and large yaw errors saturate the yaw torque. A linear model stops at
    // about 95 % roll/pitch on a PRBS flight; rules on the yaw error (negative, near zero,
    // positive) capture most of it (docs/fly.md has the figures).
    let scheduling = ident::AntecedentSpec {
        structure: ident::AntecedentStructure::Joint,
        groups: vec![SCHEDULING.iter().map(|s| s.to_string()).collect()],
        normalise: true,
        clustering: ident::Clustering::Fcm,
    };
    let auto = ident::auto::AutoSettings {
        rules: vec![1, 3],
        s: vec![2, 4, 6, 10],
        hankel: vec![10, 20],
        orders: (2..=8).collect(),
        simulation: vec![ident::SimulationMode::SharedState],
        antecedents: vec![scheduling],
        // The base η only: each further value would add a third to the identify stage's time.
        fuzziness: Vec::new(),
        holdout: 0.25,
        base: settings.clone(),
        // The fuzzy models start from the best refined linear one, with a small ridge toward it
        // (without it a 3-rule model sometimes scored best on the hold-out and then diverged on
        // another flight); the local least squares is not needed with that start.
        refine_fuzzy_top: 1,
        refine_ridges: vec![0.01],
        local_ridges: Vec::new(),
        // 3 rules × n = 8 over a 60 s flight: about 10⁹ multiply-adds per iteration, ~10 s.
        refine_budget: 3e9,
        ..Default::default()
    };
    let train = deviations_from_trim(train);
    let (mut model, _trials) = ident::auto::auto_identify(&train, &INPUTS, &OUTPUTS, &auto)?;
    ident::annotate_stability(&mut model, &train)?;
    let v = ident::validate(&model, &deviations_from_trim(validation))?;
    let json = model.to_json()?;
    Ok((
        json,
        VafReport {
            outputs: OUTPUTS.iter().map(|s| s.to_string()).collect(),
            free_run_vaf_pct: v.free_run.iter().map(|m| m.vaf_pct).collect(),
            one_step_vaf_pct: v.one_step.iter().map(|m| m.vaf_pct).collect(),
            validation_samples: validation.len(),
            settings: serde_json::to_value(settings)
                .map_err(|e| AdapterError::Json(e.to_string()))?,
        },
    ))
}
