//! Time-blocked selection folds and the rules that pick a winner from them.
//!
//! The last `holdout` fraction of the training data is cut into `folds` contiguous blocks (in
//! time, never shuffled). For fold f every candidate is identified on everything before block
//! f and scored by its free run — from the inputs alone, from the training start — on block f:
//! a rolling origin, so no candidate ever sees the future of the block it is scored on. The
//! score of an output is its relative error 100 · sqrt(Σ (y − ŷ)² / Σ (y − ȳ)²) over the block
//! (ȳ the block mean; 100 is the error of the constant ȳ). A free run that is non-finite or
//! leaves the envelope of the measured output (its range over the fitted and scored samples,
//! widened by that range on each side) disqualifies the candidate.
//!
//! [`choose`] takes the lowest mean (a fuzzy candidate only where it beats the best linear one,
//! [`beats`]), or with `--auto-choice one-se` the simplest candidate within one standard error
//! of the best mean (the one-standard-error rule of Breiman et al.).
//! [`trivial_outputs`] then keeps the identified model on an output only where it beats the
//! trivial model "output = its setpoint, delayed" on every fold and by a margin on their mean
//! ([`keeps_trivial`]); elsewhere the result is the trivial model.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::super::initial::{self, InitialState};
use super::super::tracking::{self, Signals, Tracking};
use super::super::{error::Result, FuzzyModel, IdentError, IoData};
use super::Trial;
use crate::data::Dataset;

/// How the winner is chosen among the scored trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Choice {
    /// The lowest mean fold error — but a fuzzy trial only where it beats the best linear one
    /// by more than one standard error of their paired fold differences ([`beats`]).
    #[default]
    Best,
    /// The fewest parameters within one standard error of the lowest mean fold error.
    OneSe,
    /// The lowest Akaike information criterion of the fit: per fold, N·Σ_j ln σ̂_j² + 2p from
    /// the free run's in-sample errors on the fold's fitting part ([`Trial::fit_errors_pct`];
    /// p = [`parameters`]), averaged over the folds. A comparison for the cross-validated
    /// choices, not the default (docs/identification.md says which generalised better).
    Aic,
    /// As [`Choice::Aic`] with the Bayesian penalty p·ln N.
    Bic,
}

/// How much lower than the trivial model's an output's mean fold error must be for the
/// identified model to replace it there: 5 % of the trivial model's error (about 10 % less
/// residual variance), and lower on every fold ([`keeps_trivial`]).
pub const TRIVIAL_MARGIN: f64 = 0.05;

/// True when `a` beats `b` on the folds: the mean of the paired differences of their fold
/// errors (mean over outputs) is positive and above its standard error.
pub fn beats(a: &Trial, b: &Trial) -> bool {
    let d: Vec<f64> = b
        .fold_means()
        .iter()
        .zip(a.fold_means())
        .map(|(x, y)| x - y)
        .collect();
    let (mean, se) = mean_se(&d);
    !d.is_empty() && mean > 0.0 && mean > se
}

/// How sharply the folds chose `trials[winner]` (trials as scored, as delivered where the
/// trivial fallback is on): its mean error per fold and their standard error (how much the
/// error level varies from block to block), how many of the other scored trials it does not
/// [`beats`] (paired fold differences: the folds cannot rank them below it), and how many have
/// a mean fold error within one standard error of its own (the band of [`Choice::OneSe`]).
pub fn ties(winner: usize, trials: &[Trial]) -> super::Selection {
    let w = &trials[winner];
    let fold_means = w.fold_means();
    let (mean, se) = mean_se(&fold_means);
    let others: Vec<(&Trial, f64)> = trials
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != winner)
        .filter_map(|(_, t)| t.score().map(|e| (t, e)))
        .collect();
    super::Selection {
        not_beaten: others.iter().filter(|(t, _)| !beats(w, t)).count(),
        within_one_se: others.iter().filter(|(_, e)| *e <= mean + se).count(),
        scored: others.len(),
        standard_error_pct: se,
        fold_means_pct: fold_means,
    }
}

impl std::str::FromStr for Choice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "best" => Ok(Choice::Best),
            "one-se" | "one_se" | "1se" => Ok(Choice::OneSe),
            "aic" => Ok(Choice::Aic),
            "bic" => Ok(Choice::Bic),
            _ => Err(format!("unknown choice {s:?} (best, one-se, aic or bic)")),
        }
    }
}

/// The state-space core's data of one signal structure on one fold.
pub struct Core {
    /// The signal structure.
    pub signals: Signals,
    /// Its transform, fitted on the fold's fitting part.
    pub tracking: Tracking,
    /// The fitting part in the core's signals.
    pub data: Dataset,
}

/// One selection fold.
pub struct Fold {
    /// Measured inputs and outputs the free run covers (rows 0.. of the scored data).
    pub score: IoData,
    /// First scored row of `score`.
    pub from: usize,
    /// The scored data starts where the fitting part starts (it can run on from the training
    /// start); else it is a separate experiment.
    pub from_training_start: bool,
    /// Where the scored free run starts ([`Fold::score`]).
    pub x0: InitialState,
    /// One core per offered signal structure.
    pub cores: Vec<Core>,
    /// Error of the trivial model per output on the scored rows (`None`: no setpoint).
    pub trivial: Vec<Option<f64>>,
    /// Envelope (low, high) of each output's free run.
    pub envelope: Vec<(f64, f64)>,
}

/// Inputs and outputs of `data` by name.
fn io_of(data: &Dataset, inputs: &[&str], outputs: &[&str]) -> Result<IoData> {
    Ok(IoData {
        u: super::super::select_columns(data, inputs, "inputs")?,
        y: super::super::select_columns(data, outputs, "outputs")?,
    })
}

/// The signal structures offered for these channels: always the plain one; the tracking
/// structures when every output has its setpoint among the inputs (and there is no affine
/// pseudo-input).
pub fn offered(signals: &[Signals], inputs: &[&str], outputs: &[&str]) -> Vec<Signals> {
    let paired = tracking::pairing(inputs, outputs)
        .iter()
        .all(Option::is_some)
        && !inputs.contains(&super::super::AFFINE_INPUT);
    let mut out: Vec<Signals> = signals
        .iter()
        .copied()
        .filter(|s| *s == Signals::Plain || paired)
        .collect();
    out.dedup();
    if out.is_empty() {
        out.push(Signals::Plain);
    }
    out
}

impl Fold {
    /// A fold fitted on `fit` and scored on rows `from..` of `score` (raw data).
    #[allow(clippy::too_many_arguments)] // private; the callers name every argument
    fn new(
        fit: &Dataset,
        score: IoData,
        from: usize,
        from_training_start: bool,
        x0: InitialState,
        inputs: &[&str],
        outputs: &[&str],
        signals: &[Signals],
    ) -> Result<Self> {
        let fit_io = io_of(fit, inputs, outputs)?;
        let pairing = tracking::pairing(inputs, outputs);
        let cores = signals
            .iter()
            .map(|&s| {
                let tracking = Tracking::fit(s, &pairing, &fit_io, fit.sample_time)?;
                let data = if s == Signals::Plain {
                    fit.clone()
                } else {
                    tracking.core_dataset(fit, inputs, outputs)?
                };
                Ok(Core {
                    signals: s,
                    tracking,
                    data,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let plain = Tracking::fit(Signals::Plain, &pairing, &fit_io, fit.sample_time)?;
        let mut trivial_model = plain.clone();
        trivial_model
            .outputs
            .iter_mut()
            .flatten()
            .for_each(|t| t.trivial = true);
        let zeros = DMatrix::zeros(score.u.nrows(), score.y.ncols());
        let yhat = trivial_model.measured_from_core(&score.u, &zeros);
        let errs = relative_errors(&score.y, &yhat, from);
        let trivial = (0..score.y.ncols())
            .map(|j| plain.outputs[j].as_ref().map(|_| errs[j]))
            .collect();
        let envelope = (0..score.y.ncols())
            .map(|j| {
                let (fit_col, score_col) = (fit_io.y.column(j), score.y.column(j));
                envelope(fit_col.iter().chain(score_col.iter().skip(from)).copied())
            })
            .collect();
        Ok(Self {
            score,
            from,
            from_training_start,
            x0,
            cores,
            trivial,
            envelope,
        })
    }

    /// The core of signal structure `s`.
    pub fn core(&self, s: Signals) -> Option<&Core> {
        self.cores.iter().find(|c| c.signals == s)
    }

    /// Per-output relative errors (percent) of `model` (identified on `core`'s data) on the
    /// scored rows; an error when its free run is not finite or leaves the envelope. The free
    /// run starts as [`Fold::x0`] says: [`InitialState::Estimate`] fits the initial state on
    /// the scored rows' first samples ([`initial::estimate`], as the reported figures do);
    /// [`InitialState::Model`] runs on from the training start through the fold (from zero on
    /// a separate experiment); [`InitialState::Zero`] starts at rest on the first scored row.
    ///
    /// Also the free run's per-output relative errors on the fitting part (rows s.. before
    /// the fold) with their sample count where the run starts at the training start
    /// ([`InitialState::Model`]; else empty and 0): the in-sample figures of [`Choice::Aic`]
    /// and [`Choice::Bic`].
    pub fn score(&self, model: &FuzzyModel, core: &Core) -> Result<(Vec<f64>, Vec<f64>, usize)> {
        let core_io = core.tracking.core_io(&self.score);
        let rows = core_io.u.nrows() - self.from;
        let from_scored_rows = |which: InitialState| -> Result<DMatrix<f64>> {
            let u = core_io.u.rows(self.from, rows).into_owned();
            let y = core_io.y.rows(self.from, rows).into_owned();
            let (x, _) = initial::initial_states(model, &u, &y, which)?;
            let block = model.simulate_from(&u, &x)?;
            let mut sim = DMatrix::zeros(core_io.u.nrows(), block.ncols());
            sim.rows_mut(self.from, rows).copy_from(&block);
            Ok(sim)
        };
        // A run started on the scored rows is scored from their sample s on, as every reported
        // figure is (the initial-state estimate fits from there).
        let (sim, first) = match self.x0 {
            InitialState::Model if self.from_training_start => {
                (model.simulate_from_training_start(&core_io.u)?, self.from)
            }
            InitialState::Model if self.from == 0 => (model.simulate(&core_io.u)?, 0),
            InitialState::Model | InitialState::Zero => (
                from_scored_rows(InitialState::Zero)?,
                self.from + model.s().min(rows.saturating_sub(2)),
            ),
            InitialState::Estimate => (
                from_scored_rows(InitialState::Estimate)?,
                self.from + model.s().min(rows.saturating_sub(2)),
            ),
        };
        let yhat = core.tracking.measured_from_core(&self.score.u, &sim);
        for j in 0..yhat.ncols() {
            let (lo, hi) = self.envelope[j];
            if let Some(k) =
                (first..yhat.nrows()).find(|&k| !(yhat[(k, j)] >= lo && yhat[(k, j)] <= hi))
            {
                return Err(IdentError::LeftEnvelope {
                    output: model.outputs[j].name.clone(),
                    sample: k,
                    value: yhat[(k, j)],
                    low: lo,
                    high: hi,
                });
            }
        }
        let errors = relative_errors(&self.score.y, &yhat, first);
        let s = model.s();
        if self.x0 == InitialState::Model && self.from_training_start && self.from > s + 1 {
            let head = self.score.y.rows(0, self.from).into_owned();
            let fitted = yhat.rows(0, self.from).into_owned();
            let fit = relative_errors(&head, &fitted, s);
            Ok((errors, fit, self.from - s))
        } else {
            Ok((errors, Vec::new(), 0))
        }
    }
}

/// The envelope a free run of an output must stay in: the range (low, high) of its measured
/// `values`, widened by that range on each side.
pub fn envelope(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let w = (hi - lo).max(1e-9 * hi.abs().max(lo.abs()).max(1.0));
    (lo - w, hi + w)
}

/// 100 · sqrt(Σ (y − ŷ)² / Σ (y − ȳ)²) per output over rows `from..` (ȳ the mean over those
/// rows); a constant output scores 0 when matched exactly and 100 otherwise.
pub fn relative_errors(y: &DMatrix<f64>, yhat: &DMatrix<f64>, from: usize) -> Vec<f64> {
    (0..y.ncols())
        .map(|j| {
            let rows = from..y.nrows();
            let n = rows.len().max(1) as f64;
            let mean = rows.clone().map(|k| y[(k, j)]).sum::<f64>() / n;
            let sse: f64 = rows
                .clone()
                .map(|k| (y[(k, j)] - yhat[(k, j)]).powi(2))
                .sum();
            let sst: f64 = rows.map(|k| (y[(k, j)] - mean).powi(2)).sum();
            if sst > 0.0 {
                100.0 * (sse / sst).sqrt()
            } else if sse == 0.0 {
                0.0
            } else {
                100.0
            }
        })
        .collect()
}

/// The first sample of the hold-out and the length of each of its `folds` blocks in `n`
/// samples (the last block also takes the remainder).
fn blocks(n: usize, folds: usize, holdout: f64) -> (usize, usize) {
    let start = ((n as f64) * (1.0 - holdout)).round() as usize;
    (start, (n - start.min(n)) / folds.max(1))
}

/// How many of `n` samples the last training fold is fitted on: every fold is fitted on a
/// prefix of them ([`training_folds`]).
pub fn last_fitted_len(n: usize, folds: usize, holdout: f64) -> usize {
    let (start, block) = blocks(n, folds, holdout);
    start + folds.saturating_sub(1) * block
}

/// The first channel of `names` that is constant over the rows of `data` (not the affine
/// input), with its value.
fn constant_channel<'a>(data: &Dataset, names: &[&'a str]) -> Option<(&'a str, f64)> {
    names.iter().find_map(|name| {
        let col = data.values.column(data.index_of(name)?);
        let col = col.as_slice();
        super::constant::is_constant(col).then_some((*name, col[0]))
    })
}

/// The folds of a training set: the last `holdout` of `data` in `folds` contiguous blocks,
/// fold f fitted on everything before block f. A fold whose fitting part has a constant
/// input or output (a setpoint that starts moving only later) is left out — nothing can be
/// identified there — with a note (the second value); when that leaves none, the constant
/// channel's error.
pub fn training_folds(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    folds: usize,
    holdout: f64,
    x0: InitialState,
    signals: &[Signals],
) -> Result<(Vec<Fold>, Vec<String>)> {
    if folds == 0 || !(holdout > 0.0 && holdout < 1.0) {
        return Err(IdentError::InvalidSetting(format!(
            "--auto needs at least one fold and a hold-out fraction strictly between 0 and 1 \
             (got {folds} folds, {holdout})"
        )));
    }
    let n = data.len();
    let (start, block) = blocks(n, folds, holdout);
    if start < 2 || block < 2 {
        return Err(IdentError::TooFewSamples {
            what: format!("{folds} selection folds over the last {holdout} of the data"),
            needed: 4 * folds.max(1) + 2,
            got: n,
        });
    }
    let io = io_of(data, inputs, outputs)?;
    let channels: Vec<&str> = inputs
        .iter()
        .chain(outputs)
        .copied()
        .filter(|c| *c != super::super::AFFINE_INPUT)
        .collect();
    let mut kept = Vec::with_capacity(folds);
    let mut left_out = Vec::new();
    let mut constant = None;
    for f in 0..folds {
        let from = start + f * block;
        let to = if f + 1 == folds { n } else { from + block };
        let fit = rows(data, 0, from);
        if let Some((name, value)) = constant_channel(&fit, &channels) {
            left_out.push(format!(
                "selection fold {} of {folds} is left out: `{name}` does not vary over the \
                 {from} samples it would be fitted on (value {})",
                f + 1,
                super::constant::short(value)
            ));
            constant = Some((name, value));
            continue;
        }
        let score = IoData {
            u: io.u.rows(0, to).into_owned(),
            y: io.y.rows(0, to).into_owned(),
        };
        kept.push(Fold::new(
            &fit, score, from, true, x0, inputs, outputs, signals,
        )?);
    }
    match constant {
        Some((name, value)) if kept.is_empty() => Err(IdentError::ConstantChannel {
            channel: name.to_string(),
            value,
            context: "the fitting part of every selection fold".into(),
            why: "no fold can identify a model there".into(),
        }),
        _ => Ok((kept, left_out)),
    }
}

/// One fold: candidates fitted on all of `data`, scored on all of `selection` (a separate
/// experiment; its free run starts as `x0` says, from zero for `model`).
pub fn separate_fold(
    data: &Dataset,
    selection: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    x0: InitialState,
    signals: &[Signals],
) -> Result<Vec<Fold>> {
    let score = IoData {
        u: super::super::select_columns(selection, inputs, "inputs of the selection data")?,
        y: super::super::select_columns(selection, outputs, "outputs of the selection data")?,
    };
    Ok(vec![Fold::new(
        data, score, 0, false, x0, inputs, outputs, signals,
    )?])
}

/// Rows `r0..r0 + len` of `data`.
pub fn rows(data: &Dataset, r0: usize, len: usize) -> Dataset {
    Dataset {
        sample_time: data.sample_time,
        start_time: data.start_time + r0 as f64 * data.sample_time,
        channels: data.channels.clone(),
        values: data.values.rows(r0, len).into_owned(),
        provenance: format!("{} [samples {r0}..{}]", data.provenance, r0 + len),
    }
}

/// Mean and standard error of the mean of `x`.
pub fn mean_se(x: &[f64]) -> (f64, f64) {
    let k = x.len().max(1) as f64;
    let mean = x.iter().sum::<f64>() / k;
    if x.len() < 2 {
        return (mean, 0.0);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (k - 1.0);
    (mean, (var / k).sqrt())
}

/// Free parameters of a trial's consequents with `r` inputs and `m` outputs:
/// rules · (n² + n·r + m·n + m·r); the simplicity order of [`choose`].
pub fn parameters(t: &Trial, r: usize, m: usize) -> usize {
    if !t.axis_orders.is_empty() {
        let methods: Vec<_> = (0..t.axis_orders.len()).map(|j| t.axis_method(j)).collect();
        return super::super::decoupled::parameters(&t.axis_orders, &methods);
    }
    let n = t.order;
    t.rules * (n * n + n * r + m * n + m * r)
}

/// The winner among finished `trials` (`r`, `m`: inputs and outputs of the core).
pub fn choose(trials: &[Trial], choice: Choice, r: usize, m: usize) -> Option<Trial> {
    choose_index(trials, choice, r, m).map(|i| trials[i].clone())
}

/// The index in `trials` of [`choose`]'s winner.
pub fn choose_index(trials: &[Trial], choice: Choice, r: usize, m: usize) -> Option<usize> {
    let done: Vec<(usize, &Trial)> = trials
        .iter()
        .enumerate()
        .filter(|(_, t)| t.holdout_error_pct.is_some())
        .collect();
    let error = |t: &(usize, &Trial)| t.1.holdout_error_pct.unwrap();
    let best = done.iter().min_by(|a, b| error(a).total_cmp(&error(b)))?;
    if choice == Choice::Best {
        let best_of = |fuzzy: bool| {
            done.iter()
                .filter(|t| (t.1.rules > 1) == fuzzy)
                .min_by(|a, b| error(a).total_cmp(&error(b)))
        };
        return match (best_of(false), best_of(true)) {
            (Some(l), Some(f)) if !beats(f.1, l.1) => Some(l.0),
            _ => Some(best.0),
        };
    }
    if let Choice::Aic | Choice::Bic = choice {
        let criterion = |t: &Trial| information_criterion(t, choice, r, m);
        let fitted = done
            .iter()
            .filter_map(|t| criterion(t.1).map(|c| (t.0, c)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        return Some(fitted.map_or(best.0, |(i, _)| i));
    }
    let (mean, se) = mean_se(&best.1.fold_means());
    let within = mean + se;
    done.iter()
        .filter(|t| error(t) <= within)
        .min_by(|a, b| {
            parameters(a.1, r, m)
                .cmp(&parameters(b.1, r, m))
                .then(error(a).total_cmp(&error(b)))
        })
        .map(|t| t.0)
}

/// [`Choice::Aic`] / [`Choice::Bic`] of `t`: the mean over folds of N·Σ_j ln e_j² + penalty·p,
/// e_j the in-sample relative error of output j (the ln of the residual variance up to a
/// constant shared by every trial on the same rows), N the fitted samples, p [`parameters`];
/// None without in-sample figures on every fold.
pub fn information_criterion(t: &Trial, choice: Choice, r: usize, m: usize) -> Option<f64> {
    let folds = t.fold_errors_pct.len();
    if folds == 0 || t.fit_errors_pct.len() != folds || t.fit_samples.len() != folds {
        return None;
    }
    let p = parameters(t, r, m) as f64;
    let per_fold = t.fit_errors_pct.iter().zip(&t.fit_samples).map(|(e, &n)| {
        let n = n as f64;
        let penalty = match choice {
            Choice::Bic => n.ln(),
            _ => 2.0,
        };
        let nll: f64 = e.iter().map(|v| 2.0 * (v.max(1e-12) / 100.0).ln()).sum();
        n * nll + penalty * p
    });
    let c = per_fold.sum::<f64>() / folds as f64;
    c.is_finite().then_some(c)
}

/// Per output: true when `trial` (scored on every fold) does not replace the trivial model
/// there ([`keeps_trivial`]). Outputs without a setpoint are never trivial.
pub fn trivial_outputs(trial: &Trial, folds: &[Fold]) -> Vec<bool> {
    let m = folds.first().map_or(0, |f| f.trivial.len());
    (0..m)
        .map(|j| {
            let pairs: Option<Vec<(f64, f64)>> = folds
                .iter()
                .zip(&trial.fold_errors_pct)
                .map(|(f, e)| Some((f.trivial[j]?, *e.get(j)?)))
                .collect();
            match pairs {
                Some(p) if p.len() == folds.len() => {
                    let (trivial, model): (Vec<f64>, Vec<f64>) = p.into_iter().unzip();
                    keeps_trivial(&trivial, &model)
                }
                _ => false,
            }
        })
        .collect()
}

/// True when a model with fold errors `model` does not replace the trivial model with fold
/// errors `trivial` (one output, paired by fold). The model replaces it only when it is lower
/// on every fold and its mean is lower by more than [`TRIVIAL_MARGIN`] of the trivial model's
/// mean error. Positive paired differences always have a mean of at least their standard
/// error, so this is stricter than "more than one standard error". The trivial model is the
/// safe default: a model that is worse on any stretch of the folds' time is not trusted to be
/// better on the next one.
pub fn keeps_trivial(trivial: &[f64], model: &[f64]) -> bool {
    let d: Vec<f64> = trivial.iter().zip(model).map(|(t, m)| t - m).collect();
    d.is_empty()
        || !d.iter().all(|&x| x > 0.0)
        || mean_se(&d).0 <= TRIVIAL_MARGIN * mean_se(trivial).0
}

/// `trials` scored as what the search delivers for each: on every output where a trial does
/// not replace the trivial model ([`trivial_outputs`]) its fold errors are the trivial
/// model's. Trials not scored on every fold are returned unchanged.
pub fn as_delivered(trials: &[Trial], folds: &[Fold]) -> Vec<Trial> {
    trials
        .iter()
        .map(|t| match scored_on_all(t, folds) {
            true => delivered_with(t, folds, &trivial_outputs(t, folds)),
            false => t.clone(),
        })
        .collect()
}

/// True when `t` has a score and fold errors for every one of `folds`.
pub fn scored_on_all(t: &Trial, folds: &[Fold]) -> bool {
    t.holdout_error_pct.is_some() && t.fold_errors_pct.len() == folds.len()
}

/// `t` (scored on every fold) with the trivial model's fold errors on the outputs flagged in
/// `trivial` ([`trivial_outputs`]), and its mean fold error recomputed.
pub fn delivered_with(t: &Trial, folds: &[Fold], trivial: &[bool]) -> Trial {
    let mut t = t.clone();
    for (e, f) in t.fold_errors_pct.iter_mut().zip(folds) {
        for ((v, tr), &flag) in e.iter_mut().zip(&f.trivial).zip(trivial) {
            if let (Some(tr), true) = (tr, flag) {
                *v = *tr;
            }
        }
    }
    let all: Vec<f64> = t.fold_errors_pct.iter().flatten().copied().collect();
    t.holdout_error_pct = Some(mean_se(&all).0);
    t
}

/// How [`worse_than_block_mean`]'s note begins.
pub const UNRANKED_NOTE: &str =
    "the chosen structure's free run is no better than the block's own mean";

/// A note when the delivered winner `t` predicts an output it models (not one left to the
/// trivial model) worse on some fold than the constant mean of that block would (a relative
/// error of at least 100 %, [`relative_errors`]): there the folds could barely rank the
/// candidates, and the result should be checked on other data. `None` otherwise. `x0` is how
/// the folds' free runs started (the note suggests `estimate` unless they already did).
pub fn worse_than_block_mean(t: &Trial, outputs: &[&str], x0: InitialState) -> Option<String> {
    let folds = t.fold_errors_pct.len();
    let each: Vec<String> = (0..outputs.len())
        .filter(|j| !t.trivial_outputs.contains(j))
        .filter_map(|j| {
            let worst = (0..folds)
                .filter_map(|f| t.fold_errors_pct[f].get(j).map(|&e| (f, e)))
                .filter(|&(_, e)| e >= 100.0)
                .max_by(|a, b| a.1.total_cmp(&b.1))?;
            Some(format!(
                "{} {} of {folds} (relative error {:.1} %)",
                output_on_fold(outputs[j]),
                worst.0 + 1,
                worst.1
            ))
        })
        .collect();
    let hint = match x0 {
        InitialState::Estimate => "",
        _ => {
            "; where free runs drift (an integrating or slowly drifting plant), --auto-x0 \
             estimate scores each block from a state fitted on it, as the validation figures are"
        }
    };
    (!each.is_empty()).then(|| {
        format!(
            "{UNRANKED_NOTE} on {}: the selection folds barely rank the candidates there, so \
             check the model on other data (--validate-on){hint}",
            each.join(", ")
        )
    })
}

/// Whether `note` is a [`worse_than_block_mean`] note that names output `output`.
pub fn unranked_on(note: &str, output: &str) -> bool {
    note.starts_with(UNRANKED_NOTE) && note.contains(&output_on_fold(output))
}

/// How [`worse_than_block_mean`] names an output.
fn output_on_fold(output: &str) -> String {
    format!("`{output}` on fold")
}

/// The trivial model's mean fold error per output (`None`: no setpoint).
pub fn trivial_means(folds: &[Fold]) -> Vec<Option<f64>> {
    let m = folds.first().map_or(0, |f| f.trivial.len());
    (0..m)
        .map(|j| {
            let v: Option<Vec<f64>> = folds.iter().map(|f| f.trivial[j]).collect();
            v.map(|v| mean_se(&v).0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_error_of_the_mean_is_100() {
        let y = DMatrix::from_column_slice(4, 1, &[1.0, 2.0, 3.0, 4.0]);
        let mean = DMatrix::from_element(4, 1, 2.5);
        assert!((relative_errors(&y, &mean, 0)[0] - 100.0).abs() < 1e-12);
        assert_eq!(relative_errors(&y, &y, 0)[0], 0.0);
    }

    #[test]
    fn the_trivial_model_is_replaced_only_by_a_model_better_on_every_fold() {
        // Clearly better on every fold: replaced.
        assert!(!keeps_trivial(&[50.0, 40.0, 45.0], &[30.0, 25.0, 28.0]));
        // Far better on one fold, slightly worse on another: kept, although the mean
        // difference is above the margin and above one standard error.
        let (t, m) = ([30.0, 10.0, 9.2], [12.5, 6.0, 9.5]);
        let d: Vec<f64> = t.iter().zip(&m).map(|(a, b)| a - b).collect();
        let (mean, se) = mean_se(&d);
        assert!(mean > se && mean > TRIVIAL_MARGIN * mean_se(&t).0);
        assert!(keeps_trivial(&t, &m));
        // Better everywhere, but by less than the margin: kept.
        assert!(keeps_trivial(&[50.0, 50.0, 50.0], &[49.0, 48.5, 49.5]));
        // One fold: the margin alone.
        assert!(!keeps_trivial(&[40.0], &[30.0]));
        assert!(keeps_trivial(&[40.0], &[39.0]));
        // A non-finite or missing comparison never replaces it.
        assert!(keeps_trivial(&[40.0, 30.0], &[f64::NAN, 20.0]));
        assert!(keeps_trivial(&[], &[]));
    }

    fn fold(trivial: [f64; 2]) -> Fold {
        Fold {
            score: IoData {
                u: DMatrix::zeros(4, 2),
                y: DMatrix::zeros(4, 2),
            },
            from: 0,
            from_training_start: true,
            x0: InitialState::Model,
            cores: Vec::new(),
            trivial: trivial.iter().map(|&t| Some(t)).collect(),
            envelope: vec![(-1.0, 1.0); 2],
        }
    }

    fn trial(order: usize, errors: [f64; 2]) -> Trial {
        let mut t = Trial::at(1, 2, 10, order, crate::ident::SimulationMode::SharedState);
        t.fold_errors_pct = vec![errors.to_vec(); 3];
        t.holdout_error_pct = Some((errors[0] + errors[1]) / 2.0);
        t
    }

    #[test]
    fn a_winner_worse_than_a_block_mean_on_a_modelled_output_is_noted() {
        let outputs = ["roll", "pitch"];
        let mut t = trial(2, [40.0, 60.0]);
        assert_eq!(
            worse_than_block_mean(&t, &outputs, InitialState::Model),
            None
        );
        // Pitch worse than its block mean on the second fold: named, with the hint.
        t.fold_errors_pct[1][1] = 130.0;
        t.fold_errors_pct[2][1] = 100.0;
        let note = worse_than_block_mean(&t, &outputs, InitialState::Model).unwrap();
        assert!(
            note.contains("`pitch` on fold 2 of 3 (relative error 130.0 %)"),
            "{note}"
        );
        assert!(
            !note.contains("`roll`") && note.contains("--auto-x0 estimate"),
            "{note}"
        );
        // The bench's per-axis mark reads the note back.
        assert!(unranked_on(&note, "pitch") && !unranked_on(&note, "roll"));
        assert!(!unranked_on(
            "output `pitch` on fold 2 sits at 49.9",
            "pitch"
        ));
        // Folds that already start from a fitted state get no hint to do so.
        let note = worse_than_block_mean(&t, &outputs, InitialState::Estimate).unwrap();
        assert!(!note.contains("--auto-x0"), "{note}");
        // An output left to the trivial model is the trivial model's concern, not noted.
        t.trivial_outputs = vec![1];
        assert_eq!(
            worse_than_block_mean(&t, &outputs, InitialState::Model),
            None
        );
    }

    #[test]
    fn information_criteria_trade_the_in_sample_fit_against_the_parameters() {
        let fitted = |order: usize, folds: [f64; 2], fit: f64| {
            let mut t = trial(order, folds);
            t.fit_errors_pct = vec![vec![fit, fit]; 3];
            t.fit_samples = vec![100; 3];
            t
        };
        // a: 16 parameters, better on the folds; b: 64 parameters, a closer in-sample fit.
        let a = fitted(2, [10.0, 10.0], 10.0);
        let b = fitted(6, [12.0, 12.0], 7.5);
        // Without in-sample figures a trial has no criterion and is not chosen by one.
        let mut c = trial(1, [11.0, 11.0]);
        c.fit_errors_pct.clear();
        let trials = vec![a, b, c];
        assert_eq!(information_criterion(&trials[2], Choice::Aic, 2, 2), None);
        // AIC: 100·4·ln 0.075 + 2·64 = −908.1 beats 100·4·ln 0.1 + 2·16 = −889.0.
        let aic = |t: &Trial| information_criterion(t, Choice::Aic, 2, 2).unwrap();
        assert!((aic(&trials[0]) - (400.0 * 0.1f64.ln() + 32.0)).abs() < 1e-9);
        assert!(aic(&trials[1]) < aic(&trials[0]));
        assert_eq!(choose_index(&trials, Choice::Aic, 2, 2), Some(1));
        // BIC's penalty ln 100 per parameter keeps the smaller model; the folds prefer it too.
        assert_eq!(choose_index(&trials, Choice::Bic, 2, 2), Some(0));
        assert_eq!(choose_index(&trials, Choice::Best, 2, 2), Some(0));
        assert_eq!("aic".parse::<Choice>(), Ok(Choice::Aic));
        assert_eq!("bic".parse::<Choice>(), Ok(Choice::Bic));
    }

    #[test]
    fn trials_are_chosen_as_delivered_with_the_trivial_model_where_they_do_not_beat_it() {
        let folds: Vec<Fold> = (0..3).map(|_| fold([50.0, 10.0])).collect();
        // a: far better than the trivial model on output 0, worse on output 1 (raw 25);
        // b: better on both, by more than the margin (raw 19.5).
        let (a, b) = (trial(2, [20.0, 30.0]), trial(3, [30.0, 9.0]));
        let trials = vec![a, b];
        assert_eq!(choose_index(&trials, Choice::Best, 2, 2), Some(1));
        assert_eq!(trivial_outputs(&trials[0], &folds), vec![false, true]);
        assert_eq!(trivial_outputs(&trials[1], &folds), vec![false, false]);
        let delivered = as_delivered(&trials, &folds);
        // a delivers output 0 from the model and output 1 from the trivial model: (20 + 10) / 2.
        assert_eq!(delivered[0].holdout_error_pct, Some(15.0));
        assert_eq!(delivered[0].fold_errors_pct[2], vec![20.0, 10.0]);
        assert_eq!(delivered[1], trials[1]);
        assert_eq!(choose_index(&delivered, Choice::Best, 2, 2), Some(0));
    }

    #[test]
    fn the_selection_counts_the_trials_within_one_standard_error_of_the_winner() {
        // Winner: fold means 8, 10, 12 (mean 10, standard error 2/√3 ≈ 1.155).
        let mut w = trial(2, [0.0, 0.0]);
        w.fold_errors_pct = vec![vec![8.0, 8.0], vec![10.0, 10.0], vec![12.0, 12.0]];
        w.holdout_error_pct = Some(10.0);
        let mut failed = trial(4, [0.0, 0.0]);
        failed.holdout_error_pct = None;
        // 11.1 is inside the band, 11.2 outside; a trial as delivered counts by that error.
        let mut delivered = trial(5, [30.0, 30.0]);
        delivered.delivered_error_pct = Some(10.5);
        let trials = vec![
            trial(1, [11.1, 11.1]),
            w,
            trial(3, [11.2, 11.2]),
            failed,
            delivered,
        ];
        let s = ties(1, &trials);
        assert_eq!(s.fold_means_pct, vec![8.0, 10.0, 12.0]);
        assert!((s.standard_error_pct - 2.0 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.within_one_se, s.scored), (2, 3));
        // Paired: against the constant 11.1 the differences 3.1, 1.1, −0.9 have mean 1.1, below
        // their standard error 2/√3 ≈ 1.155 (not beaten); against 11.2 the mean is 1.2 (beaten),
        // against the delivered one (its own errors 30) 20.
        assert_eq!(s.not_beaten, 1);
        // Folds that agree leave no band: only an equal error ties.
        let sharp = vec![
            trial(1, [10.0, 10.0]),
            trial(2, [10.0, 10.0]),
            trial(3, [10.01, 10.0]),
        ];
        let s = ties(0, &sharp);
        assert_eq!(
            (s.standard_error_pct, s.within_one_se, s.scored),
            (0.0, 1, 2)
        );
        // paired: the equal trial is not beaten, the one worse on every fold is
        assert_eq!(s.not_beaten, 1);
    }

    #[test]
    fn mean_and_standard_error() {
        let (m, se) = mean_se(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12);
        assert!((se - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_se(&[5.0]), (5.0, 0.0));
    }
}
