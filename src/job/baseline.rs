//! Baselines shown beside every model: what a trivial model does on the same data, so a model
//! that loses to "attitude = its setpoint" says so.
//!
//! Per output, on the data the model is judged on (the held-out data when there is some, else
//! the training data; `mavid validate`: the validated data), over the samples of the model's
//! free-run metrics (from [`crate::ident::Validation::first_sample`] on):
//!
//! - `trivial`: ŷ_k = u_{k−d}, the input that is the output's setpoint by name
//!   ([`paired_input`]), delayed by d samples (ŷ_k = u_0 for k < d); d ∈ 0..=[`max_delay`] is
//!   chosen by the lowest squared error on the *training* data ([`choose_delay`]), never on the
//!   data it is scored on.
//! - `mean`: ŷ = the training mean of the output (VAF 0 % by definition; fit and RMSE say more).
//! - `zero`: ŷ = 0.
//! - `linear`: the best linear model of the same search (a [`Search::Auto`] job: its best
//!   finished one-rule trial, identified as the search would have; a [`Search::Fixed`] job with
//!   rules ≥ 2: the same settings with a linear antecedent); none when the model is linear.
//!
//! [`verdicts`] warns when the model's free run is not above a baseline: by VAF against
//! `trivial` and `linear`, by fit % against `mean` and `zero` (whose VAF is 0 by definition;
//! a VAF ≤ 0 implies a fit ≤ 0, so the fit test is the stricter one).
//!
//! Pure computation on datasets: no files, no printing.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::identify::{Evaluation, Job, Search};
use crate::data::Dataset;
use crate::ident::auto::{self, Trial};
use crate::ident::metrics::output_metrics;
use crate::ident::okid::PooledNormalEquations;
use crate::ident::{self, AntecedentStructure, FuzzyModel, OutputMetrics, Validation};

pub use crate::ident::tracking::{
    choose_delay, delayed, max_delay, paired_input, pairs, setpoint_of, MAX_DELAY,
};

/// Which baseline a row is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Baseline {
    /// ŷ_k = u_{k−d}: the output's setpoint, delayed.
    Trivial,
    /// ŷ = the training mean of the output.
    Mean,
    /// ŷ = 0.
    Zero,
    /// The best linear (one-rule) model of the same search.
    Linear,
}

impl Baseline {
    /// `trivial`, `mean`, `zero` or `linear` (the JSON names).
    pub fn as_str(self) -> &'static str {
        match self {
            Baseline::Trivial => "trivial",
            Baseline::Mean => "mean",
            Baseline::Zero => "zero",
            Baseline::Linear => "linear",
        }
    }
}

/// The data the baselines (and the model they are compared with) are scored on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaselineData {
    /// The job's held-out data.
    HeldOut,
    /// The job's training data (no held-out data was given).
    Training,
    /// The data `mavid validate` was given.
    Validated,
}

impl BaselineData {
    /// `held_out`, `training` or `validated` (the JSON names).
    pub fn as_str(self) -> &'static str {
        match self {
            BaselineData::HeldOut => "held_out",
            BaselineData::Training => "training",
            BaselineData::Validated => "validated",
        }
    }

    /// `the held-out data`, `the training data` or `the validated data`.
    pub fn phrase(self) -> &'static str {
        match self {
            BaselineData::HeldOut => "the held-out data",
            BaselineData::Training => "the training data",
            BaselineData::Validated => "the validated data",
        }
    }
}

/// One baseline of one output, scored like the model's free run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineRow {
    /// Output channel.
    pub output: String,
    /// Which baseline.
    pub baseline: Baseline,
    /// `trivial`: the paired input.
    pub input: Option<String>,
    /// `trivial`: the delay d, samples.
    pub delay_samples: Option<usize>,
    /// `trivial`: the delay d, seconds.
    pub delay_s: Option<f64>,
    /// `linear`: its structure.
    pub structure: Option<String>,
    /// VAF, fit, RMSE and relative error over the model's free-run samples.
    pub metrics: OutputMetrics,
}

impl BaselineRow {
    /// How a warning names it: `the trivial model (pitch_cmd 2 samples later)`.
    pub fn describe(&self) -> String {
        match self.baseline {
            Baseline::Trivial => {
                let input = self.input.as_deref().unwrap_or("its setpoint");
                match self.delay_samples.unwrap_or(0) {
                    0 => format!("the trivial model ({input}, no delay)"),
                    1 => format!("the trivial model ({input} 1 sample later)"),
                    d => format!("the trivial model ({input} {d} samples later)"),
                }
            }
            Baseline::Mean => "the mean of the training data".into(),
            Baseline::Zero => "the zero prediction".into(),
            Baseline::Linear => match &self.structure {
                Some(s) => format!("the best linear model ({s})"),
                None => "the best linear model".into(),
            },
        }
    }

    /// The figure the verdict compares, this baseline's and the model's (`model`: its free-run
    /// metrics of the same output): (`VAF`, …) for `trivial` and `linear`, (`fit`, …) for `mean`
    /// and `zero`, whose VAF is 0 by definition.
    pub fn compared(&self, model: &OutputMetrics) -> (&'static str, f64, f64) {
        match self.baseline {
            Baseline::Trivial | Baseline::Linear => ("VAF", self.metrics.vaf_pct, model.vaf_pct),
            Baseline::Mean | Baseline::Zero => ("fit", self.metrics.fit_pct, model.fit_pct),
        }
    }

    /// True when the model's free run (`model`) is not above this baseline
    /// ([`BaselineRow::compared`]).
    pub fn does_as_well(&self, model: &OutputMetrics) -> bool {
        let (_, theirs, ours) = self.compared(model);
        ours.partial_cmp(&theirs) != Some(std::cmp::Ordering::Greater)
    }

    /// The `trivial` delay as `2 (0.100 s)`, empty for the other baselines.
    pub fn delay_text(&self) -> String {
        match (self.delay_samples, self.delay_s) {
            (Some(d), Some(s)) => format!("{d} ({s:.3} s)"),
            _ => String::new(),
        }
    }
}

/// The baselines of one evaluation, the model's figures they are compared with, and the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baselines {
    /// The data everything here is scored on.
    pub data: BaselineData,
    /// Where the trivial delay and the mean come from: `training`, or for `mavid validate`
    /// `first half of the validated data`.
    pub delay_chosen_on: String,
    /// First sample of the metrics (the model's s).
    pub first_sample: usize,
    /// The model's free-run metrics on the same data (empty when its free run gave none).
    pub model: Vec<OutputMetrics>,
    /// Why the model's free run gave no metrics, if it did not.
    pub model_error: Option<String>,
    /// Every baseline of every output, outputs in the model's order.
    pub rows: Vec<BaselineRow>,
    /// One line per baseline that does at least as well as the model (no `warning:` prefix).
    pub warnings: Vec<String>,
    /// What could not be computed and why (an output without a paired input, a linear model
    /// that failed).
    pub notes: Vec<String>,
}

impl Baselines {
    /// The `baselines` object of `--json` (docs/identification.md, "Baselines").
    pub fn to_json(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = self
            .rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "output": r.output,
                    "baseline": r.baseline.as_str(),
                    "input": r.input,
                    "delay_samples": r.delay_samples,
                    "delay_s": r.delay_s,
                    "structure": r.structure,
                    "vaf_pct": r.metrics.vaf_pct,
                    "fit_pct": r.metrics.fit_pct,
                    "rmse": r.metrics.rmse,
                    "rel_err_pct": r.metrics.rel_err_pct,
                    "bias": r.metrics.bias,
                    "samples": r.metrics.samples,
                })
            })
            .collect();
        serde_json::json!({
            "data": self.data.as_str(),
            "delay_chosen_on": self.delay_chosen_on,
            "first_sample": self.first_sample,
            "rows": rows,
            "warnings": self.warnings,
            "notes": self.notes,
        })
    }
}

/// A baseline's prediction before scoring, with its input and delay for `trivial`.
type Candidate<'a> = (Baseline, Vec<f64>, Option<(&'a str, usize)>);

fn column(data: &Dataset, name: &str) -> Option<Vec<f64>> {
    data.index_of(name)
        .map(|j| data.values.column(j).iter().copied().collect())
}

/// Metrics of `yhat` against `y` from sample `from` on.
fn scored(y: &[f64], yhat: &[f64], from: usize, name: &str) -> ident::Result<OutputMetrics> {
    let from = from.min(y.len());
    output_metrics(&y[from..], &yhat[from..], name)
}

/// The `trivial`, `mean` and `zero` baselines of every output on `eval`, the delay and the mean
/// taken from `train`, scored from sample `first_sample` on; and notes on what was left out.
pub fn simple(
    train: &Dataset,
    eval: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    first_sample: usize,
) -> (Vec<BaselineRow>, Vec<String>) {
    let dt = eval.sample_time;
    // Outputs (and each output's baselines) are independent: all cores, kept in order.
    let per_output: Vec<(Vec<BaselineRow>, Vec<String>)> = outputs
        .par_iter()
        .map(|&out| {
            let mut rows = Vec::new();
            let mut notes = Vec::new();
            let (Some(y_train), Some(y)) = (column(train, out), column(eval, out)) else {
                notes.push(format!("{out}: not in the data, no baselines"));
                return (rows, notes);
            };
            let mut tried: Vec<Candidate> = Vec::new();
            match paired_input(out, inputs) {
                Some(inp) => match (column(train, inp), column(eval, inp)) {
                    (Some(u_train), Some(u)) => {
                        let d = choose_delay(&u_train, &y_train, max_delay(train.sample_time));
                        tried.push((Baseline::Trivial, delayed(&u, d), Some((inp, d))));
                    }
                    _ => notes.push(format!("{out}: its setpoint {inp} is not in the data")),
                },
                None => notes.push(format!(
                    "{out}: no input is its setpoint by name, so there is no trivial baseline"
                )),
            }
            let mean = y_train.iter().sum::<f64>() / y_train.len().max(1) as f64;
            tried.push((Baseline::Mean, vec![mean; y.len()], None));
            tried.push((Baseline::Zero, vec![0.0; y.len()], None));
            let scores: Vec<_> = tried
                .par_iter()
                .map(|(_, yhat, _)| scored(&y, yhat, first_sample, out))
                .collect();
            for ((kind, _, input), score) in tried.into_iter().zip(scores) {
                match score {
                    Ok(metrics) => rows.push(BaselineRow {
                        output: out.to_string(),
                        baseline: kind,
                        input: input.map(|(i, _)| i.to_string()),
                        delay_samples: input.map(|(_, d)| d),
                        delay_s: input.map(|(_, d)| d as f64 * dt),
                        structure: None,
                        metrics,
                    }),
                    Err(e) => notes.push(format!("{out}: no {} baseline: {e}", kind.as_str())),
                }
            }
            (rows, notes)
        })
        .collect();
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    for (r, n) in per_output {
        rows.extend(r);
        notes.extend(n);
    }
    (rows, notes)
}

/// One warning per baseline that does at least as well as the model's free run on an output
/// (`model`: its metrics; empty with `model_error` when it gave none): by VAF against
/// `trivial` and `linear`, by fit % against `mean` and `zero`. On the outputs in `trivial`
/// the model *is* the trivial model ([`trivial_outputs`]), so that baseline is not compared;
/// where it is the trivial model of a setpoint that does not move on these data (`held`, from
/// [`held_setpoints`]) its prediction is that constant, and no baseline is compared: a
/// constant against the mean or zero says nothing about the model (a plan that holds an axis,
/// or a log where its setpoint never moves, says so in the search's notes).
pub fn verdicts(
    data: BaselineData,
    model: &[OutputMetrics],
    model_error: Option<&str>,
    rows: &[BaselineRow],
    (trivial, held): (&[String], &[String]),
) -> Vec<String> {
    let mut out = Vec::new();
    let mut outputs: Vec<&str> = Vec::new();
    for r in rows {
        if !outputs.contains(&r.output.as_str()) {
            outputs.push(&r.output);
        }
    }
    for name in outputs {
        let mine = rows.iter().filter(|r| r.output == name);
        let Some(m) = model.iter().find(|m| m.name == name) else {
            let best = mine
                .clone()
                .max_by(|a, b| a.metrics.vaf_pct.total_cmp(&b.metrics.vaf_pct));
            if let Some(b) = best {
                out.push(format!(
                    "on {name} the model's free run gave no figures on {} ({}); {} has VAF {:.1} %",
                    data.phrase(),
                    model_error.unwrap_or("it diverged"),
                    b.describe(),
                    b.metrics.vaf_pct
                ));
            }
            continue;
        };
        let is_trivial = trivial.iter().any(|t| t == name);
        if is_trivial && held.iter().any(|h| h == name) {
            continue;
        }
        for r in mine.filter(|r| !(is_trivial && r.baseline == Baseline::Trivial)) {
            let (what, theirs, ours) = r.compared(m);
            if r.does_as_well(m) {
                out.push(format!(
                    "on {name} {} does {} the model on {}: {what} {theirs:.1} % against {ours:.1} %",
                    r.describe(),
                    if ours == theirs {
                        "as well as"
                    } else {
                        "better than"
                    },
                    data.phrase()
                ));
            }
        }
    }
    out
}

/// The outputs of `outputs` whose setpoint (by name, among `inputs`) does not vary over `eval`.
pub fn held_setpoints(eval: &Dataset, inputs: &[&str], outputs: &[&str]) -> Vec<String> {
    outputs
        .iter()
        .filter(|o| {
            paired_input(o, inputs)
                .and_then(|i| column(eval, i))
                .is_some_and(|u| crate::ident::auto::constant::is_constant(&u))
        })
        .map(|o| o.to_string())
        .collect()
}

/// The outputs on which `model` is the trivial model (its setpoint, delayed; the `--auto`
/// fallback, `tracking.outputs[j].trivial`).
pub fn trivial_outputs(model: &FuzzyModel) -> Vec<String> {
    let Some(t) = &model.tracking else {
        return Vec::new();
    };
    t.outputs
        .iter()
        .zip(&model.outputs)
        .filter(|(o, _)| o.as_ref().is_some_and(|o| o.trivial))
        .map(|(_, c)| c.name.clone())
        .collect()
}

/// Gather `rows` (outputs in `outputs`' order, baselines in enum order) and the verdict on
/// the free run `v` of `model`.
pub fn assemble(
    data: BaselineData,
    delay_chosen_on: &str,
    (model, v): (&FuzzyModel, &Validation),
    outputs: &[&str],
    mut rows: Vec<BaselineRow>,
    (notes, held): (Vec<String>, &[String]),
) -> Baselines {
    rows.sort_by_key(|r| {
        (
            outputs.iter().position(|o| *o == r.output),
            r.baseline as usize,
        )
    });
    let warnings = verdicts(
        data,
        &v.free_run,
        v.free_run_error.as_deref(),
        &rows,
        (&trivial_outputs(model), held),
    );
    Baselines {
        data,
        delay_chosen_on: delay_chosen_on.to_string(),
        first_sample: v.first_sample,
        model: v.free_run.clone(),
        model_error: v.free_run_error.clone(),
        rows,
        warnings,
        notes,
    }
}

/// The best linear model of `job`'s search on `train`, with its structure; `None` when there is
/// none to compare with (the model is linear, or the search tried no linear structure).
/// `pooled`: the one-rule OKID normal equations the model's own identification left on `train`
/// ([`ident::identify_unsummarised_pooling`]), which a fixed search's baseline is solved from.
pub fn linear_model(
    job: &Job,
    train: &Dataset,
    model: &FuzzyModel,
    trials: Option<&[Trial]>,
    pooled: Option<&PooledNormalEquations>,
) -> Option<ident::Result<(FuzzyModel, String)>> {
    if model.rules.len() <= 1 {
        return None;
    }
    let inputs: Vec<&str> = job.inputs.iter().map(String::as_str).collect();
    let outputs: Vec<&str> = job.outputs.iter().map(String::as_str).collect();
    match &job.search {
        Search::Fixed(s) => {
            if s.rule_count() <= 1 {
                return None;
            }
            let mut lin = s.clone();
            lin.antecedent.structure = AntecedentStructure::Linear;
            lin.local_ridge = None;
            let what = format!(
                "the same settings with one rule: s {}, alpha {}, beta {}",
                lin.s, lin.alpha, lin.beta
            );
            // Only its evaluation on the baselines' data is used: no training summary.
            let lin_model = match pooled {
                Some(p) => ident::identify_unsummarised_pooled(train, &inputs, &outputs, &lin, p),
                None => ident::identify_unsummarised(train, &inputs, &outputs, &lin),
            };
            Some(lin_model.map(|m| {
                let what = format!("{what}, n {}", m.order);
                (m, what)
            }))
        }
        Search::Auto(a) => {
            let best = trials?
                .iter()
                .filter(|t| t.rules == 1)
                .filter_map(|t| t.holdout_error_pct.map(|e| (t, e)))
                .min_by(|x, y| x.1.total_cmp(&y.1))?
                .0;
            // The inputs and least squares of the search the trial came from
            // (auto::with_and_without_affine).
            let mut settings = a.settings.clone();
            let mut ins: Vec<&str> = inputs.clone();
            if a.affine {
                ins.retain(|i| *i != ident::AFFINE_INPUT);
                if best.affine {
                    ins.push(ident::AFFINE_INPUT);
                    settings.base.least_squares = ident::okid::LeastSquares::MinimumNorm;
                }
            }
            // As the search's own winner would be: in its signal structure, decoupled or not,
            // and (with a separate selection file, which has no last fold to start from) a
            // refined one from scratch.
            let warm = a.select.is_none();
            let m = auto::identify_trial(train, &ins, &outputs, &settings, best, warm);
            Some(m.map(|m| (m, best.describe())))
        }
    }
}

/// The linear baseline of a job's model, evaluated on the baselines' data (the held-out data
/// when there is some, else `train`) with the job's initial-state rule: independent of the
/// model's own evaluation, so [`Job::run`] computes the two side by side.
pub enum LinearBaseline {
    /// The model has one rule: it is its own linear baseline.
    OneRule,
    /// No linear model: why (a note for the baselines table).
    Missing(String),
    /// The linear model's evaluation and what it is.
    Evaluated(Box<Validation>, String),
}

impl LinearBaseline {
    /// Identify the linear model of the same search on `train` ([`linear_model`]) and
    /// evaluate it.
    pub fn of_job(
        job: &Job,
        train: &Dataset,
        held_out: Option<&Dataset>,
        model: &FuzzyModel,
        trials: Option<&[Trial]>,
        pooled: Option<&PooledNormalEquations>,
    ) -> Self {
        let eval_data = held_out.unwrap_or(train);
        match linear_model(job, train, model, trials, pooled) {
            None if model.rules.len() <= 1 => Self::OneRule,
            None => {
                Self::Missing("no linear baseline: the search tried no linear structure".into())
            }
            Some(Err(e)) => {
                Self::Missing(format!("no linear baseline: identifying it failed: {e}"))
            }
            // Only its free run is scored.
            Some(Ok((lin, what))) => match lin
                .io_data(eval_data)
                .and_then(|io| ident::evaluate_free_run(&lin, &io, job.x0))
            {
                Ok(v) => Self::Evaluated(Box::new(v), what),
                Err(e) => Self::Missing(format!("no linear baseline: evaluating it failed: {e}")),
            },
        }
    }
}

/// The baselines of a job's model: scored on `eval` (the model's evaluation on the held-out
/// data when there is some, else on `train`), delay and mean from `train`, and the `linear`
/// baseline ([`LinearBaseline::of_job`]).
pub fn of_job(
    job: &Job,
    train: &Dataset,
    held_out: Option<&Dataset>,
    linear: LinearBaseline,
    (model, eval): (&FuzzyModel, &Evaluation),
) -> Baselines {
    let (data, eval_data) = match held_out {
        Some(h) => (BaselineData::HeldOut, h),
        None => (BaselineData::Training, train),
    };
    let inputs: Vec<&str> = job.inputs.iter().map(String::as_str).collect();
    let outputs: Vec<&str> = job.outputs.iter().map(String::as_str).collect();
    let s = eval.validation.first_sample;
    let (mut rows, mut notes) = simple(train, eval_data, &inputs, &outputs, s);
    match linear {
        LinearBaseline::OneRule => {}
        LinearBaseline::Missing(note) => notes.push(note),
        LinearBaseline::Evaluated(v, what) => {
            rows.extend(linear_rows(&v, s, &what, &outputs, &mut notes));
        }
    }
    assemble(
        data,
        "training",
        (model, &eval.validation),
        &outputs,
        rows,
        (notes, &held_setpoints(eval_data, &inputs, &outputs)),
    )
}

/// The `linear` rows of a linear model's validation `v` (outputs `names`), its free run
/// scored from sample `from` on (the model's first sample, so the samples are the model's).
fn linear_rows(
    v: &Validation,
    from: usize,
    what: &str,
    names: &[&str],
    notes: &mut Vec<String>,
) -> Vec<BaselineRow> {
    let Some(p) = &v.free_run_prediction else {
        notes.push(format!(
            "no linear baseline: its free run gave no prediction ({})",
            v.free_run_error.as_deref().unwrap_or("diverged")
        ));
        return Vec::new();
    };
    let names = &names[..names.len().min(p.ncols())];
    let scores: Vec<_> = (0..names.len())
        .into_par_iter()
        .map(|j| {
            let y: Vec<f64> = v.measured.column(j).iter().copied().collect();
            let yhat: Vec<f64> = p.column(j).iter().copied().collect();
            scored(&y, &yhat, from, names[j])
        })
        .collect();
    let mut rows = Vec::new();
    for (name, score) in names.iter().zip(scores) {
        match score {
            Ok(metrics) => rows.push(BaselineRow {
                output: name.to_string(),
                baseline: Baseline::Linear,
                input: None,
                delay_samples: None,
                delay_s: None,
                structure: Some(what.to_string()),
                metrics,
            }),
            Err(e) => notes.push(format!("{name}: no linear baseline: {e}")),
        }
    }
    rows
}

/// The baselines of `mavid validate`: no training data, so the trivial delay and the mean come
/// from the first half of `data` and everything is scored on all of it (`v`: the model's
/// evaluation on `data`). No linear baseline (there is no search to take it from).
pub fn of_validation(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    (model, v): (&FuzzyModel, &Validation),
) -> Baselines {
    let half = Dataset {
        sample_time: data.sample_time,
        start_time: data.start_time,
        channels: data.channels.clone(),
        values: data.values.rows(0, data.len() / 2).into_owned(),
        provenance: format!("{} [first half]", data.provenance),
    };
    let (rows, notes) = simple(&half, data, inputs, outputs, v.first_sample);
    assemble(
        BaselineData::Validated,
        "first half of the validated data",
        (model, v),
        outputs,
        rows,
        (notes, &held_setpoints(data, inputs, outputs)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flight_recorder_names_pair() {
        assert!(pairs("roll_cmd", "roll"));
        assert!(pairs("pitch_cmd", "pitch"));
        assert!(pairs("yaw_cmd", "yaw"));
        assert!(!pairs("thrust_cmd", "roll"));
        assert_eq!(
            paired_input("pitch", &["roll_cmd", "pitch_cmd", "yaw_cmd"]),
            Some("pitch_cmd")
        );
    }

    #[test]
    fn dataflash_preset_pairs() {
        for (i, o) in [
            ("ATT.DesRoll", "ATT.Roll"),
            ("ATT.DesPitch", "ATT.Pitch"),
            ("ATT.DesYaw", "ATT.Yaw"),
        ] {
            assert!(pairs(i, o), "{i} -> {o}");
        }
        assert!(!pairs("ATT.DesRoll", "ATT.Pitch"));
        assert!(!pairs("ATT.DesRoll", "AHR2.Roll"));
    }

    #[test]
    fn ulog_preset_pairs() {
        for f in ["roll", "pitch", "yaw"] {
            let i = format!("vehicle_attitude_setpoint.{f}_body");
            let o = format!("vehicle_attitude.{f}");
            assert!(pairs(&i, &o), "{i} -> {o}");
        }
        assert!(!pairs(
            "vehicle_attitude_setpoint.roll_body",
            "vehicle_attitude.pitch"
        ));
    }

    #[test]
    fn tlog_preset_pairs() {
        for f in ["roll", "pitch", "yaw"] {
            let i = format!("ATTITUDE_TARGET.{f}");
            let o = format!("ATTITUDE.{f}");
            assert!(pairs(&i, &o), "{i} -> {o}");
        }
        assert!(pairs("NAV_CONTROLLER_OUTPUT.nav_roll", "ATTITUDE.roll"));
        assert!(pairs("NAV_CONTROLLER_OUTPUT.nav_pitch", "ATTITUDE.pitch"));
        assert!(pairs("NAV_CONTROLLER_OUTPUT.nav_bearing", "ATTITUDE.yaw"));
        assert!(!pairs(
            "NAV_CONTROLLER_OUTPUT.target_bearing",
            "ATTITUDE.yaw"
        ));
    }

    #[test]
    fn other_markers_pair() {
        assert!(pairs("roll_sp", "roll"));
        assert!(pairs("roll_setpoint", "Roll"));
        assert!(pairs("roll_target", "roll"));
        assert!(pairs("roll_ref", "roll"));
        assert!(pairs("roll_d", "roll"));
        assert!(pairs("des_roll", "roll"));
        assert!(pairs("target_roll", "roll"));
        assert!(pairs("DesRoll", "Roll"));
        assert!(pairs("q_d", "q"));
    }

    #[test]
    fn unrelated_names_do_not_pair() {
        assert!(!pairs("u1", "y1"));
        assert!(!pairs("u", "u"), "a marker must go");
        assert!(
            !pairs("design", "ign"),
            "Des needs an upper-case letter after it"
        );
        assert!(!pairs("roll_cmd", "pitch"));
        assert!(!pairs("ATT.DesRoll", "Roll"), "topics must match");
        assert!(!pairs(ident::AFFINE_INPUT, "1"));
        assert!(!pairs("_cmd", ""));
        assert_eq!(paired_input("y1", &["u1", "u2", "1"]), None);
    }

    #[test]
    fn delay_is_found_and_applied() {
        let u: Vec<f64> = (0..200).map(|k| ((k * 7919) % 101) as f64).collect();
        let y = delayed(&u, 3);
        assert_eq!(y[0], u[0]);
        assert_eq!(y[10], u[7]);
        assert_eq!(choose_delay(&u, &y, 10), 3);
        assert_eq!(choose_delay(&u, &u, 10), 0);
        assert_eq!(max_delay(0.05), 20);
        assert_eq!(max_delay(0.001), MAX_DELAY);
    }

    fn metrics(name: &str, vaf: f64, fit: f64) -> OutputMetrics {
        OutputMetrics {
            name: name.into(),
            vaf_pct: vaf,
            fit_pct: fit,
            rmse: 0.1,
            rel_err_pct: 10.0,
            bias: 0.0,
            samples: 100,
        }
    }

    #[test]
    fn verdict_names_the_output_the_baseline_and_both_figures() {
        let rows = vec![
            BaselineRow {
                output: "pitch".into(),
                baseline: Baseline::Trivial,
                input: Some("pitch_cmd".into()),
                delay_samples: Some(2),
                delay_s: Some(0.1),
                structure: None,
                metrics: metrics("pitch", 84.9, 60.0),
            },
            BaselineRow {
                output: "pitch".into(),
                baseline: Baseline::Mean,
                input: None,
                delay_samples: None,
                delay_s: None,
                structure: None,
                metrics: metrics("pitch", 0.0, 0.0),
            },
        ];
        let w = verdicts(
            BaselineData::HeldOut,
            &[metrics("pitch", 46.7, 20.0)],
            None,
            &rows,
            (&[], &[]),
        );
        assert_eq!(
            w,
            vec!["on pitch the trivial model (pitch_cmd 2 samples later) does better than the model on the held-out data: VAF 84.9 % against 46.7 %"]
        );
        // Where the model is the trivial model, that baseline is not a verdict; the others are.
        let mut same = rows.clone();
        same[0].metrics = metrics("pitch", 46.7, 20.0);
        same[1].metrics = metrics("pitch", 0.0, 30.0);
        let w = verdicts(
            BaselineData::HeldOut,
            &[metrics("pitch", 46.7, 20.0)],
            None,
            &same,
            (&["pitch".to_string()], &[]),
        );
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("the mean"), "{w:?}");
        // The trivial model of a setpoint that does not move there: no verdict at all (a
        // setpoint that does not move elsewhere, or a model that is not trivial: as before).
        let pitch = ["pitch".to_string()];
        let w = verdicts(
            BaselineData::HeldOut,
            &[metrics("pitch", 46.7, 20.0)],
            None,
            &same,
            (&pitch, &pitch),
        );
        assert!(w.is_empty(), "{w:?}");
        let w = verdicts(
            BaselineData::HeldOut,
            &[metrics("pitch", 46.7, 20.0)],
            None,
            &rows,
            (&[], &pitch),
        );
        assert_eq!(w.len(), 1, "{w:?}");
        let w = verdicts(
            BaselineData::Training,
            &[],
            Some("diverged"),
            &rows,
            (&[], &[]),
        );
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("gave no figures on the training data"),
            "{w:?}"
        );
    }
}
