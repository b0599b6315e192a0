//! Closed attitude loops: which input is an output's setpoint, the trivial model
//! "output = its setpoint, delayed", and the tracking structures that build on it.
//!
//! A flying multirotor's attitude follows its setpoint with unity steady-state gain (the
//! controller integrates), and a heading wanders over hundreds of degrees, so a model whose DC
//! gain is a few percent off is many degrees wrong. Besides the plain structure (the model maps
//! the setpoints to the attitudes), [`Tracking`] offers two that respect the loop:
//!
//! - [`Signals::Error`]: the model maps the setpoints u to the tracking errors
//!   e_j = y_j − u_{p(j), k} − ē_j (p(j) the output's setpoint, ē_j the training mean);
//!   ŷ_j = u_{p(j), k} + ē_j + ê_j. The DC gain is estimated, but starts from one instead of
//!   zero.
//!
//! The structures track the undelayed setpoint: the core models the delay and the lag (a
//! best-fit delay longer than the transport delay would have to be undone by the core).
//! - [`Signals::Increments`]: the errors e_j = y_j − u_{p(j), k} (no offset) from the setpoint
//!   increments Δu_k = u_k − u_{k−1}. A constant setpoint gives Δu = 0, so a stable model's ê
//!   decays to zero: the DC gain from setpoint to attitude is exactly one, whatever the
//!   identified matrices.
//!
//! Any output can also be replaced by the trivial model ŷ_j = u_{p(j), k−d_j}
//! ([`TrackedOutput::trivial`]) when no identified structure beats it on the selection folds.
//! The transform is part of the model ([`super::FuzzyModel::tracking`]): the state-space core
//! is identified and simulated on the transformed signals, every figure is computed on the
//! measured ones.

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{error::Result, IdentError, IoData};
use crate::data::Dataset;

/// Largest delay of the trivial model, samples (also at most 1 s of samples).
pub const MAX_DELAY: usize = 50;

pub use crate::data::setpoint::{paired_input, pairs, setpoint_of};

/// The largest delay the trivial baseline tries at sample time `dt`: 1 s of samples, at most
/// [`MAX_DELAY`].
pub fn max_delay(dt: f64) -> usize {
    if !(dt.is_finite() && dt > 0.0) {
        return 0;
    }
    ((1.0 / dt).round() as usize).min(MAX_DELAY)
}

/// `u` delayed by `d` samples: u_{k−d}, and u_0 for k < d.
pub fn delayed(u: &[f64], d: usize) -> Vec<f64> {
    (0..u.len()).map(|k| u[k.saturating_sub(d)]).collect()
}

/// The delay d ∈ 0..=`max` of the lowest Σ (y_k − u_{k−d})² over the samples every delay
/// reaches (k ≥ max, with `max` capped at half the data); the smallest d on a tie.
pub fn choose_delay(u: &[f64], y: &[f64], max: usize) -> usize {
    let n = u.len().min(y.len());
    let max = max.min(n / 2);
    // Each delay's sum on its own core, in sample order; then the first best delay.
    let sums: Vec<f64> = (0..=max)
        .into_par_iter()
        .map(|d| (max..n).map(|k| (y[k] - u[k - d]).powi(2)).sum())
        .collect();
    let mut best = (0, f64::INFINITY);
    for (d, sse) in sums.into_iter().enumerate() {
        if sse < best.1 {
            best = (d, sse);
        }
    }
    best.0
}

/// The signals the state-space core is identified on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Signals {
    /// Inputs to outputs as measured (the paper's structure).
    #[default]
    Plain,
    /// Setpoints to tracking errors y − u_{k−d} − ē.
    Error,
    /// Setpoint increments to tracking errors: unity DC gain.
    Increments,
}

impl Signals {
    /// `plain`, `error` or `increments` (the JSON and command-line names).
    pub fn as_str(self) -> &'static str {
        match self {
            Signals::Plain => "plain",
            Signals::Error => "error",
            Signals::Increments => "increments",
        }
    }

    /// Every structure, simplest first.
    pub const ALL: [Signals; 3] = [Signals::Plain, Signals::Error, Signals::Increments];
}

impl std::fmt::Display for Signals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Signals {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| format!("unknown signal structure {s:?} (plain, error or increments)"))
    }
}

/// How one output relates to its setpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedOutput {
    /// Index of the output's setpoint among the model's inputs.
    pub input: usize,
    /// Delay d, samples.
    pub delay: usize,
    /// Training mean ē of y − u_{k−d} (the error structure; 0 for the others).
    pub offset: f64,
    /// The output is the trivial model u_{k−d} (no offset), not the identified one.
    #[serde(default)]
    pub trivial: bool,
}

/// The tracking transform of a model (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    /// The signals of the state-space core.
    pub signals: Signals,
    /// Per model output: its setpoint pairing (`None`: a plain output without a setpoint).
    pub outputs: Vec<Option<TrackedOutput>>,
}

/// Index of each output's setpoint among `inputs` (by name, [`paired_input`]).
pub fn pairing(inputs: &[&str], outputs: &[&str]) -> Vec<Option<usize>> {
    outputs
        .iter()
        .map(|o| paired_input(o, inputs).and_then(|i| inputs.iter().position(|x| *x == i)))
        .collect()
}

impl Tracking {
    /// The transform with `signals` fitted on training data `io` (sample time `dt`): per output
    /// its setpoint from `pairing`, the delay of the lowest squared error ([`choose_delay`]) and
    /// the mean offset. The error structures need a setpoint for every output.
    pub fn fit(signals: Signals, pairing: &[Option<usize>], io: &IoData, dt: f64) -> Result<Self> {
        if signals != Signals::Plain && pairing.iter().any(Option::is_none) {
            return Err(IdentError::InvalidSetting(format!(
                "the {} structure needs a setpoint input for every output",
                signals.as_str()
            )));
        }
        let max = max_delay(dt);
        let outputs = pairing
            .iter()
            .enumerate()
            .map(|(j, p)| {
                p.map(|i| {
                    let u: Vec<f64> = io.u.column(i).iter().copied().collect();
                    let y: Vec<f64> = io.y.column(j).iter().copied().collect();
                    // The trivial model takes the delay of the best fit; the tracking
                    // structures the undelayed setpoint (the core models delay and lag: a
                    // best-fit delay longer than the transport delay would have to be undone
                    // by the core, which costs states).
                    let delay = if signals == Signals::Plain {
                        choose_delay(&u, &y, max)
                    } else {
                        0
                    };
                    // The increments structure has no offset: its steady state is the
                    // setpoint exactly (the attitude controller integrates).
                    let offset = if signals != Signals::Error {
                        0.0
                    } else {
                        let n = y.len().max(1) as f64;
                        (0..y.len())
                            .map(|k| y[k] - u[k.saturating_sub(delay)])
                            .sum::<f64>()
                            / n
                    };
                    TrackedOutput {
                        input: i,
                        delay,
                        offset,
                        trivial: false,
                    }
                })
            })
            .collect();
        Ok(Self { signals, outputs })
    }

    /// Check the transform against a model with `r` inputs and `m` outputs.
    pub fn check(&self, r: usize, m: usize) -> Result<()> {
        if self.outputs.len() != m {
            return Err(IdentError::ModelFormat(format!(
                "the tracking transform describes {} outputs, the model has {m}",
                self.outputs.len()
            )));
        }
        for (j, t) in self.outputs.iter().enumerate() {
            match t {
                Some(t) if t.input >= r => {
                    return Err(IdentError::ModelFormat(format!(
                        "output {j}'s setpoint is input {} of {r}",
                        t.input
                    )))
                }
                Some(t) if !t.offset.is_finite() => {
                    return Err(IdentError::ModelFormat(format!(
                        "output {j}'s tracking offset is not finite"
                    )))
                }
                None if self.signals != Signals::Plain => {
                    return Err(IdentError::ModelFormat(format!(
                        "output {j} has no setpoint in a {} structure",
                        self.signals.as_str()
                    )))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// True when the transform changes nothing (a plain structure with no trivial output).
    pub fn is_identity(&self) -> bool {
        self.signals == Signals::Plain && self.outputs.iter().flatten().all(|t| !t.trivial)
    }

    /// The core's signals of measured data `io` (inputs and outputs in the model's order).
    pub fn core_io(&self, io: &IoData) -> IoData {
        let mut u = io.u.clone();
        if self.signals == Signals::Increments {
            for k in (1..u.nrows()).rev() {
                for i in 0..u.ncols() {
                    u[(k, i)] -= u[(k - 1, i)];
                }
            }
            u.row_mut(0).fill(0.0);
        }
        let mut y = io.y.clone();
        if self.signals != Signals::Plain {
            for (j, t) in self.outputs.iter().enumerate() {
                if let Some(t) = t {
                    for k in 0..y.nrows() {
                        y[(k, j)] -= io.u[(k.saturating_sub(t.delay), t.input)] + t.offset;
                    }
                }
            }
        }
        IoData { u, y }
    }

    /// Predictions of the measured outputs from the core's predictions `core` (N × m) over the
    /// measured inputs `u` (N × r): the setpoint and offset added back, trivial outputs replaced.
    pub fn measured_from_core(&self, u: &DMatrix<f64>, core: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = core.clone();
        for (j, t) in self.outputs.iter().enumerate() {
            let Some(t) = t else { continue };
            for k in 0..out.nrows() {
                let ud = u[(k.saturating_sub(t.delay), t.input)];
                if t.trivial {
                    out[(k, j)] = ud;
                } else if self.signals != Signals::Plain {
                    out[(k, j)] += ud + t.offset;
                }
            }
        }
        out
    }

    /// `data` with the core's signals in the columns `inputs` and `outputs` (the model's
    /// channel names), everything else as it is: what the core is identified on.
    pub fn core_dataset(
        &self,
        data: &Dataset,
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<Dataset> {
        let io = IoData {
            u: super::select_columns(data, inputs, "inputs")?,
            y: super::select_columns(data, outputs, "outputs")?,
        };
        let core = self.core_io(&io);
        let mut out = data.clone();
        for (names, m) in [(inputs, &core.u), (outputs, &core.y)] {
            for (c, name) in names.iter().enumerate() {
                if let Some(j) = data.index_of(name) {
                    out.values.column_mut(j).copy_from(&m.column(c));
                }
            }
        }
        out.provenance = format!(
            "{} [{} tracking signals]",
            data.provenance,
            self.signals.as_str()
        );
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn io() -> IoData {
        // u: a step at k = 25; y follows it two samples later with an offset 0.1.
        let n = 40;
        let u = DMatrix::from_fn(n, 1, |k, _| if k >= 25 { 1.0 } else { 0.0 });
        let y = DMatrix::from_fn(n, 1, |k, _| if k >= 27 { 1.1 } else { 0.1 });
        IoData { u, y }
    }

    #[test]
    fn fit_finds_delay_and_offset() {
        // The trivial model (plain fit) takes the best-fit delay.
        let t = Tracking::fit(Signals::Plain, &[Some(0)], &io(), 0.02).unwrap();
        assert_eq!(t.outputs[0].as_ref().unwrap().delay, 2);
        // The error structure tracks the undelayed setpoint with the mean offset.
        let t = Tracking::fit(Signals::Error, &[Some(0)], &io(), 0.02).unwrap();
        let o = t.outputs[0].as_ref().unwrap();
        assert_eq!(o.delay, 0);
        let mean: f64 = (0..40)
            .map(|k| io().y[(k, 0)] - io().u[(k, 0)])
            .sum::<f64>()
            / 40.0;
        assert!((o.offset - mean).abs() < 1e-12, "{}", o.offset);
        // A zero core prediction gives back the setpoint plus the offset, and the core's own
        // signals give back the measured outputs exactly.
        let core = t.core_io(&io());
        let back = t.measured_from_core(&io().u, &core.y);
        assert!((back - io().y).abs().max() < 1e-12);
    }

    #[test]
    fn increments_of_a_constant_are_zero() {
        let t = Tracking::fit(Signals::Increments, &[Some(0)], &io(), 0.02).unwrap();
        let core = t.core_io(&io());
        let nonzero: Vec<usize> = (0..40).filter(|&k| core.u[(k, 0)] != 0.0).collect();
        assert_eq!(nonzero, vec![25]);
    }

    #[test]
    fn trivial_output_is_the_delayed_setpoint() {
        let mut t = Tracking::fit(Signals::Plain, &[Some(0)], &io(), 0.02).unwrap();
        t.outputs[0].as_mut().unwrap().trivial = true;
        let y = t.measured_from_core(&io().u, &DMatrix::from_element(40, 1, 5.0));
        assert_eq!(y[(27, 0)], 1.0);
        assert_eq!(y[(26, 0)], 0.0);
        assert!(!t.is_identity());
    }

    #[test]
    fn error_structure_needs_every_setpoint() {
        assert!(Tracking::fit(Signals::Error, &[None], &io(), 0.02).is_err());
        assert!(Tracking::fit(Signals::Plain, &[None], &io(), 0.02).is_ok());
    }
}
