//! Automatic structure selection by held-out validation in time (issue 7): rules c, s, α = β,
//! order n and the free-run blending are chosen by the free-run error on the last part of the
//! training data (a time-ordered split — never shuffled samples). Candidates run in parallel
//! (rayon).
//!
//! The score of a candidate is the mean over outputs of the DaISy relative error (percent) of
//! the free-run simulation on the hold-out part; the simulation runs from the inputs alone over
//! the whole training range, so the hold-out part starts from the state the inputs before it
//! produced (no measured outputs are used).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    error::Result, metrics, AntecedentStructure, FuzzyModel, IdentError, IdentifySettings, IoData,
    SimulationMode,
};
use crate::data::Dataset;

/// The grid to search and the hold-out fraction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AutoSettings {
    /// Rule counts to try (1 = the linear model).
    pub rules: Vec<usize>,
    /// Observer horizons s.
    pub s: Vec<usize>,
    /// Hankel sizes α = β.
    pub hankel: Vec<usize>,
    /// Orders n.
    pub orders: Vec<usize>,
    /// Free-run blendings.
    pub simulation: Vec<SimulationMode>,
    /// Fraction of the training samples (at its end) held out for scoring.
    pub holdout: f64,
    /// Everything else (fuzziness, antecedent, seed, ...).
    pub base: IdentifySettings,
}

impl Default for AutoSettings {
    fn default() -> Self {
        Self {
            rules: vec![1, 2, 3],
            s: vec![2, 5, 10, 15],
            hankel: vec![15],
            orders: (1..=8).collect(),
            simulation: vec![SimulationMode::SharedState, SimulationMode::ParallelStates],
            holdout: 0.25,
            base: IdentifySettings::default(),
        }
    }
}

/// One tried structure and its result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Rules (1 = linear).
    pub rules: usize,
    /// s.
    pub s: usize,
    /// α = β.
    pub hankel: usize,
    /// Order n.
    pub order: usize,
    /// Blending.
    pub simulation: SimulationMode,
    /// Mean DaISy relative error of the free run on the hold-out, percent (None: failed).
    pub holdout_error_pct: Option<f64>,
    /// Why it failed, if it did.
    pub error: Option<String>,
}

/// Settings of one candidate.
pub fn candidate_settings(base: &IdentifySettings, t: &Trial) -> IdentifySettings {
    let mut s = base.clone();
    if t.rules == 1 {
        s.antecedent.structure = AntecedentStructure::Linear;
    } else {
        if s.antecedent.structure == AntecedentStructure::Linear {
            s.antecedent.structure = AntecedentStructure::Joint;
        }
        s.rules = t.rules;
    }
    s.s = t.s;
    s.alpha = t.hankel;
    s.beta = t.hankel;
    s.order = Some(t.order);
    s.simulation = t.simulation;
    s
}

/// Free-run error (mean DaISy relative error, percent) of `model` simulated over all of `io`
/// from the inputs alone and compared on rows `from..`.
pub fn free_run_error_from(model: &FuzzyModel, io: &IoData, from: usize) -> Result<f64> {
    let sim = model.simulate(&io.u)?;
    let mut ms = Vec::new();
    for j in 0..io.y.ncols() {
        let a: Vec<f64> = io.y.column(j).iter().skip(from).copied().collect();
        let b: Vec<f64> = sim.column(j).iter().skip(from).copied().collect();
        ms.push(metrics::output_metrics(&a, &b, &model.outputs[j].name)?);
    }
    Ok(metrics::daisy_error_pct(&ms))
}

/// Try every candidate of the grid, identified on the first (1 − holdout) of `data` and scored
/// on the rest; then re-identify the best on all of `data`. Returns the model and every trial
/// (sorted best first; failed ones last).
pub fn auto_identify(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    let (fit_part, _) = super::split_dataset(data, 1.0 - auto.holdout)?;
    let from = fit_part.len();
    let mut grid = Vec::new();
    for &rules in &auto.rules {
        for &s in &auto.s {
            for &hankel in &auto.hankel {
                for &order in &auto.orders {
                    for &simulation in &auto.simulation {
                        if rules == 1 && simulation == SimulationMode::ParallelStates {
                            continue; // identical to shared state with one rule
                        }
                        grid.push(Trial {
                            rules,
                            s,
                            hankel,
                            order,
                            simulation,
                            holdout_error_pct: None,
                            error: None,
                        });
                    }
                }
            }
        }
    }
    if grid.is_empty() {
        return Err(IdentError::InvalidSetting(
            "the --auto grid is empty".into(),
        ));
    }
    let full_io = {
        let names_u: Vec<&str> = inputs.to_vec();
        IoData {
            u: super::select_columns(data, &names_u, "inputs")?,
            y: super::select_columns(data, outputs, "outputs")?,
        }
    };
    let mut trials: Vec<Trial> = grid
        .into_par_iter()
        .map(|mut t| {
            let s = candidate_settings(&auto.base, &t);
            match super::identify(&fit_part, inputs, outputs, &s)
                .and_then(|m| free_run_error_from(&m, &full_io, from))
            {
                Ok(e) if e.is_finite() => t.holdout_error_pct = Some(e),
                Ok(e) => t.error = Some(format!("non-finite error {e}")),
                Err(e) => t.error = Some(e.to_string()),
            }
            t
        })
        .collect();
    trials.sort_by(|a, b| match (a.holdout_error_pct, b.holdout_error_pct) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => std::cmp::Ordering::Equal,
    });
    let best = trials
        .iter()
        .find(|t| t.holdout_error_pct.is_some())
        .ok_or_else(|| {
            IdentError::InvalidSetting(format!(
                "no candidate structure could be identified; first failure: {}",
                trials
                    .first()
                    .and_then(|t| t.error.clone())
                    .unwrap_or_default()
            ))
        })?
        .clone();
    let model = super::identify(
        data,
        inputs,
        outputs,
        &candidate_settings(&auto.base, &best),
    )?;
    Ok((model, trials))
}
