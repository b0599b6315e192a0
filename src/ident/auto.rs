//! Automatic structure selection (beyond the paper): the signal structure (plain, or the
//! closed-loop tracking structures of [`super::tracking`]), rules c, s, α = β, order n, the
//! free-run blending and the refinements are chosen by time-blocked cross-validation
//! ([`folds`]): every candidate is identified once per fold on the data before a contiguous
//! block and scored by its free run on that block (never shuffled samples). Candidates run in
//! parallel (rayon).
//!
//! The score of a candidate on a fold is the mean over outputs of the relative error
//! 100 · sqrt(Σ (y − ŷ)² / Σ (y − ȳ)²) of the free run on the block; the simulation runs from
//! the inputs alone from the training start, so the block starts from the state the inputs
//! before it produced (no measured outputs are used). The winner has the lowest mean fold
//! error, a fuzzy one only where it beats the best linear one by more than one standard error
//! of the paired fold differences ([`folds::choose`]); per output the trivial model replaces
//! it where it does not beat that model on every fold and by a margin on their mean
//! ([`folds::trivial_outputs`]).

pub mod constant;
pub mod folds;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use self::folds::Choice;
use self::folds::Fold;
use super::initial::InitialState;
use super::refine::{RefineSettings, RefineStart};
use super::tracking::{self, Signals, Tracking};
use super::{
    error::Result, metrics, AntecedentSpec, AntecedentStructure, FuzzyModel, IdentError,
    IdentifySettings, IoData, SimulationMode,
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
    /// Antecedent variable sets and structures tried for rule counts ≥ 2 (empty: the base
    /// settings' antecedent only).
    #[serde(default)]
    pub antecedents: Vec<AntecedentSpec>,
    /// FCM fuzziness values η tried for rule counts ≥ 2 (empty: the base settings' η only).
    /// The fuzzy refinement stage uses, per rule count and antecedent, the η of the best
    /// unrefined fuzzy trial.
    #[serde(default)]
    pub fuzziness: Vec<f64>,
    /// Fraction of the training samples (at its end) scored, over all folds.
    pub holdout: f64,
    /// Time-blocked folds the hold-out is cut into (1: one hold-out block).
    #[serde(default = "default_folds")]
    pub folds: usize,
    /// How the winner is chosen from the fold scores.
    #[serde(default)]
    pub choice: Choice,
    /// Where each fold's free run starts ([`folds::Fold::score`]): `model` (run on from the
    /// training start through the fold, the default: no state is fitted on the scored rows),
    /// `estimate` (least squares on the fold's first samples, as the reported figures) or
    /// `zero` (at rest at the fold's start).
    #[serde(default = "default_fold_x0")]
    pub x0: InitialState,
    /// Signal structures tried ([`super::tracking`]; the tracking ones only where every output
    /// has its setpoint among the inputs).
    #[serde(default = "default_signals")]
    pub signals: Vec<Signals>,
    /// Replace the model by the trivial one on each output where it does not beat it on the
    /// folds ([`folds::trivial_outputs`]).
    #[serde(default = "default_true")]
    pub trivial_fallback: bool,
    /// Also try linear models decoupled by axis ([`super::decoupled`]) where there are two or
    /// more outputs and every one has its setpoint among the inputs.
    #[serde(default = "default_true")]
    pub decoupled: bool,
    /// Refined linear structures (the best distinct orders of the plain search).
    #[serde(default = "default_refine_linear_top")]
    pub refine_linear_top: usize,
    /// Methods of the linear candidates (OKID/ERA and subspace methods, [`super::Method`]);
    /// a subspace candidate uses the first s (only its one-step predictor depends on s) and
    /// α = β as its block rows.
    #[serde(default = "default_methods")]
    pub methods: Vec<super::Method>,
    /// Block rows i of the subspace candidates (empty: the grid's α = β values).
    #[serde(default = "default_block_rows")]
    pub block_rows: Vec<usize>,
    /// Orders of the subspace candidates (empty: the grid's orders).
    #[serde(default = "default_subspace_orders")]
    pub subspace_orders: Vec<usize>,
    /// Fuzzy candidates only at the s and α = β of the best linear trial (false: every s and
    /// α = β of the grid).
    #[serde(default = "default_true")]
    pub fuzzy_at_linear_s: bool,
    /// Everything else (fuzziness, antecedent, seed, ...).
    pub base: IdentifySettings,
    /// Output-error refinement ([`super::refine`]) tried on the most promising structures
    /// (`None`: never).
    pub refine: Option<RefineSettings>,
    /// Fuzzy structures refined from the linear model: for every rule count ≥ 2 and antecedent,
    /// this many of the best refined linear structures are tried as starting points.
    pub refine_fuzzy_top: usize,
    /// Ridges toward the linear start tried for every fuzzy refinement
    /// ([`RefineSettings::ridge`]).
    #[serde(default)]
    pub refine_ridges: Vec<f64>,
    /// Ridges of the locally weighted least squares per rule tried beside the paper's global
    /// least squares for rule counts ≥ 2 (empty: global only).
    #[serde(default)]
    pub local_ridges: Vec<f64>,
    /// Largest fuzzy refinement tried, in multiply-adds per Levenberg–Marquardt iteration
    /// (parameters² × samples × outputs); larger ones are listed as skipped.
    pub refine_budget: f64,
}

fn default_folds() -> usize {
    3
}
fn default_fold_x0() -> InitialState {
    InitialState::Model
}
fn default_signals() -> Vec<Signals> {
    Signals::ALL.to_vec()
}
fn default_methods() -> Vec<super::Method> {
    super::Method::ALL.to_vec()
}
fn default_block_rows() -> Vec<usize> {
    vec![10, 20]
}
fn default_subspace_orders() -> Vec<usize> {
    Vec::new()
}
fn default_true() -> bool {
    true
}
fn default_refine_linear_top() -> usize {
    3
}

/// The fuzziness values η `--auto` tries by default: the paper's 1.25 (crisp sets), 1.5 and 2
/// (the usual FCM choice, smooth blending).
pub const DEFAULT_FUZZINESS: [f64; 2] = [1.25, 2.0];

impl Default for AutoSettings {
    fn default() -> Self {
        Self {
            rules: vec![1, 2, 3],
            s: vec![2, 5, 10],
            hankel: vec![15],
            orders: (1..=8).collect(),
            simulation: vec![SimulationMode::SharedState, SimulationMode::ParallelStates],
            antecedents: Vec::new(),
            fuzziness: DEFAULT_FUZZINESS.to_vec(),
            holdout: 0.45,
            folds: default_folds(),
            choice: Choice::default(),
            x0: default_fold_x0(),
            signals: default_signals(),
            trivial_fallback: true,
            decoupled: true,
            refine_linear_top: 2,
            fuzzy_at_linear_s: true,
            methods: default_methods(),
            block_rows: default_block_rows(),
            subspace_orders: default_subspace_orders(),
            base: IdentifySettings::default(),
            refine: Some(RefineSettings::default()),
            refine_fuzzy_top: 1,
            refine_ridges: vec![0.01],
            local_ridges: vec![1e-2],
            refine_budget: 1e8,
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
    /// Index into [`AutoSettings::antecedents`] (0 when that list is empty; unused with one rule).
    #[serde(default)]
    pub antecedent: usize,
    /// Output-error refinement after ERA, and where it started (`None`: the OKID/ERA model).
    #[serde(default)]
    pub refined: Option<RefineStart>,
    /// Ridge of the refinement toward its start (0: none).
    #[serde(default)]
    pub ridge: f64,
    /// Locally weighted least squares with this ridge (None: the paper's global one).
    #[serde(default)]
    pub local_ridge: Option<f64>,
    /// FCM fuzziness η of the antecedent (None: the base settings' η; unused with one rule).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fuzziness: Option<f64>,
    /// Affine consequents: the inputs include [`super::AFFINE_INPUT`].
    #[serde(default)]
    pub affine: bool,
    /// Signal structure of the state-space core ([`super::tracking`]).
    #[serde(default)]
    pub signals: Signals,
    /// How the linear model (or the linear start of a refinement) is found.
    #[serde(default)]
    pub method: super::Method,
    /// Mean over the folds of the mean over outputs of the free run's relative error, percent
    /// (None: failed on a fold, or skipped).
    pub holdout_error_pct: Option<f64>,
    /// Relative error per fold and output, percent ([`folds::relative_errors`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fold_errors_pct: Vec<Vec<f64>>,
    /// Per fold and output, the free run's relative error on the fold's fitting part, percent
    /// (in-sample; only where the folds run on from the training start): what
    /// [`folds::Choice::Aic`] and [`folds::Choice::Bic`] weigh.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fit_errors_pct: Vec<Vec<f64>>,
    /// Per fold, the samples behind [`Trial::fit_errors_pct`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fit_samples: Vec<usize>,
    /// The mean fold error of what this trial delivers, percent: with the trivial model's fold
    /// errors on the outputs where the trial does not beat it ([`folds::as_delivered`]).
    /// Present only where the trivial fallback changes an output of this trial; the search
    /// ranks and chooses by it ([`Trial::score`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delivered_error_pct: Option<f64>,
    /// Decoupled by axis ([`super::decoupled`]): the order of each output's single-input model
    /// (its setpoint to it); `order` is their sum. Empty: the coupled model of all channels.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axis_orders: Vec<usize>,
    /// Decoupled by axis with a method per output (`okid`, a subspace method or `fir`, whose
    /// axis order is its taps − 1). Empty: every axis by [`Trial::method`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axis_methods: Vec<super::Method>,
    /// Indices of the outputs on which this trial does not beat the trivial model on the folds
    /// ([`folds::trivial_outputs`]; empty without the fallback).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trivial_outputs: Vec<usize>,
    /// Why it failed or was skipped, if it was.
    pub error: Option<String>,
    /// Why this trial, chosen on the folds, was not delivered: its model on all the training
    /// data leaves the data's envelope (the next choice was taken).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passed_over: Option<String>,
    /// Present on the delivered trial only: how sharply the folds chose it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<Selection>,
}

/// How sharply the folds chose the delivered trial ([`folds::ties`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Its mean error per fold (mean over outputs, as delivered), percent.
    pub fold_means_pct: Vec<f64>,
    /// The standard error of their mean, percent.
    pub standard_error_pct: f64,
    /// Other scored trials it does not beat by one standard error of the paired fold
    /// differences ([`folds::beats`]): the folds cannot rank them below it.
    pub not_beaten: usize,
    /// Other scored trials whose mean fold error is within one standard error of its own.
    pub within_one_se: usize,
    /// Other scored trials.
    pub scored: usize,
}

impl Trial {
    /// What the search ranks by: [`Trial::delivered_error_pct`] where present, else
    /// [`Trial::holdout_error_pct`] (None: failed or skipped).
    pub fn score(&self) -> Option<f64> {
        self.holdout_error_pct
            .map(|e| self.delivered_error_pct.unwrap_or(e))
    }

    /// One line: "2 rule(s), s 5, alpha=beta 15, n 4, shared-state, antecedent 1, refined from linear".
    pub fn describe(&self) -> String {
        format!(
            "{} rule(s), s {}, alpha=beta {}, n {}, {}{}{}{}{}{}{}",
            self.rules,
            self.s,
            self.hankel,
            self.order,
            match self.simulation {
                SimulationMode::SharedState => "shared-state",
                SimulationMode::ParallelStates => "parallel-states",
            },
            if self.rules > 1 {
                format!(", antecedent {}", self.antecedent)
            } else {
                String::new()
            },
            match self.fuzziness {
                Some(eta) if self.rules > 1 => format!(", eta {eta}"),
                _ => String::new(),
            },
            match self.refined {
                None => "",
                Some(RefineStart::Rules) => ", refined",
                Some(RefineStart::Linear) if self.rules > 1 => ", refined from linear",
                Some(RefineStart::Linear) => ", refined",
            },
            if self.ridge > 0.0 {
                format!(", ridge {}", self.ridge)
            } else {
                String::new()
            },
            match self.local_ridge {
                Some(r) if self.rules > 1 => format!(", local LS ridge {r}"),
                _ => String::new(),
            },
            if self.affine { ", affine" } else { "" }
        ) + if self.axis_methods.is_empty() {
            match self.method {
                super::Method::Okid => "",
                super::Method::N4sid => ", N4SID",
                super::Method::Moesp => ", MOESP",
                super::Method::Cva => ", CVA",
                super::Method::Fir => ", impulse response",
            }
        } else {
            ""
        } + match self.signals {
            Signals::Plain => "",
            Signals::Error => ", tracking error",
            Signals::Increments => ", tracking error from increments",
        } + &if self.axis_orders.is_empty() {
            String::new()
        } else {
            let o: Vec<String> = self.axis_orders.iter().map(usize::to_string).collect();
            let m: Vec<&str> = self.axis_methods.iter().map(|m| m.as_str()).collect();
            if m.is_empty() {
                format!(", decoupled per axis (n {})", o.join(" + "))
            } else {
                format!(
                    ", decoupled per axis (n {}; {})",
                    o.join(" + "),
                    m.join(" + ")
                )
            }
        }
    }

    /// The mean over outputs of each fold's errors.
    pub fn fold_means(&self) -> Vec<f64> {
        self.fold_errors_pct
            .iter()
            .map(|e| e.iter().sum::<f64>() / e.len().max(1) as f64)
            .collect()
    }

    /// The method of output `j`'s model: its entry of `axis_methods`, else `method`.
    pub fn axis_method(&self, j: usize) -> super::Method {
        self.axis_methods.get(j).copied().unwrap_or(self.method)
    }

    /// A grid point: no refinement, no ridge, not scored yet.
    fn at(rules: usize, s: usize, hankel: usize, order: usize, simulation: SimulationMode) -> Self {
        Self {
            rules,
            s,
            hankel,
            order,
            simulation,
            antecedent: 0,
            refined: None,
            ridge: 0.0,
            local_ridge: None,
            fuzziness: None,
            affine: false,
            signals: Signals::Plain,
            method: super::Method::Okid,
            holdout_error_pct: None,
            fold_errors_pct: Vec::new(),
            fit_errors_pct: Vec::new(),
            fit_samples: Vec::new(),
            delivered_error_pct: None,
            trivial_outputs: Vec::new(),
            axis_orders: Vec::new(),
            axis_methods: Vec::new(),
            error: None,
            passed_over: None,
            selection: None,
        }
    }

    /// This trial again, unscored.
    fn unscored(&self) -> Self {
        Self {
            holdout_error_pct: None,
            fold_errors_pct: Vec::new(),
            fit_errors_pct: Vec::new(),
            fit_samples: Vec::new(),
            delivered_error_pct: None,
            trivial_outputs: Vec::new(),
            error: None,
            passed_over: None,
            selection: None,
            ..self.clone()
        }
    }
}

/// Settings of one candidate.
pub fn candidate_settings(auto: &AutoSettings, t: &Trial) -> IdentifySettings {
    let mut s = auto.base.clone();
    if t.rules == 1 {
        s.antecedent.structure = AntecedentStructure::Linear;
    } else {
        if let Some(a) = auto.antecedents.get(t.antecedent) {
            s.antecedent = a.clone();
        }
        if s.antecedent.structure == AntecedentStructure::Linear {
            s.antecedent.structure = AntecedentStructure::Joint;
        }
        s.rules = t.rules;
        if let Some(eta) = t.fuzziness {
            s.fuzziness = eta;
        }
    }
    s.s = t.s;
    s.alpha = t.hankel;
    s.beta = t.hankel;
    s.order = Some(t.order);
    s.simulation = t.simulation;
    s.local_ridge = if t.rules > 1 { t.local_ridge } else { None };
    s.method = t.method;
    s.refine = match (t.refined, &auto.refine) {
        (Some(start), Some(r)) => Some(RefineSettings {
            start,
            ridge: t.ridge,
            ..r.clone()
        }),
        _ => None,
    };
    s
}

/// Free-run error (mean DaISy relative error, percent) of `model` simulated over all of `io`
/// from the inputs alone — from the model's estimated initial state of the training data,
/// which must start where `io` starts — and compared on rows `from..`.
pub fn free_run_error_from(model: &FuzzyModel, io: &IoData, from: usize) -> Result<f64> {
    let sim = model.simulate_from_training_start(&io.u)?;
    daisy_error(model, &io.y, &sim, from)
}

/// Mean DaISy relative error (percent) of simulated outputs `sim` against measured `y` on rows
/// `from..`.
fn daisy_error(
    model: &FuzzyModel,
    y: &nalgebra::DMatrix<f64>,
    sim: &nalgebra::DMatrix<f64>,
    from: usize,
) -> Result<f64> {
    let mut ms = Vec::new();
    for j in 0..y.ncols() {
        let a: Vec<f64> = y.column(j).iter().skip(from).copied().collect();
        let b: Vec<f64> = sim.column(j).iter().skip(from).copied().collect();
        ms.push(metrics::output_metrics(&a, &b, &model.outputs[j].name)?);
    }
    Ok(metrics::daisy_error_pct(&ms))
}

/// Progress of a search: trials scored on a fold so far, the total known so far (it grows when
/// a stage's candidates are known) and the best mean fold error of a finished trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressState {
    /// Trial × fold identifications done.
    pub done: usize,
    /// Trial × fold identifications known so far.
    pub total: usize,
    /// Best mean fold error of a trial scored on every fold, percent.
    pub best_pct: Option<f64>,
}

/// Where a search reports its progress (thread-safe; called from the worker threads) and
/// what it notes about the data on the way ([`Progress::take_notes`]).
pub struct Progress<'a> {
    done: AtomicUsize,
    total: AtomicUsize,
    best: Mutex<Option<f64>>,
    notes: Mutex<Vec<String>>,
    sink: Option<&'a (dyn Fn(ProgressState) + Sync)>,
}

impl<'a> Progress<'a> {
    /// Report to `sink`.
    pub fn to(sink: &'a (dyn Fn(ProgressState) + Sync)) -> Self {
        Self {
            sink: Some(sink),
            ..Self::none()
        }
    }

    /// Report nowhere.
    pub fn none() -> Self {
        Self {
            done: AtomicUsize::new(0),
            total: AtomicUsize::new(0),
            best: Mutex::new(None),
            notes: Mutex::new(Vec::new()),
            sink: None,
        }
    }

    /// The notes of the searches reported here since the last call (e.g. a grid capped to
    /// short data), in order, each once (a search with and without affine terms notes the
    /// same data twice).
    pub fn take_notes(&self) -> Vec<String> {
        let all = std::mem::take(&mut *self.notes.lock().unwrap_or_else(|e| e.into_inner()));
        let mut out: Vec<String> = Vec::new();
        for n in all {
            if !out.contains(&n) {
                out.push(n);
            }
        }
        out
    }

    /// Record `note`; where nothing reads this progress ([`Progress::none`]), log it instead.
    fn note(&self, note: String) {
        if self.sink.is_none() {
            tracing::warn!("{note}");
        }
        self.notes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(note);
    }

    fn state(&self) -> ProgressState {
        ProgressState {
            done: self.done.load(Ordering::Relaxed),
            total: self.total.load(Ordering::Relaxed),
            best_pct: *self.best.lock().unwrap_or_else(|e| e.into_inner()),
        }
    }

    fn emit(&self) {
        if let Some(sink) = self.sink {
            sink(self.state());
        }
    }

    fn add_total(&self, n: usize) {
        self.total.fetch_add(n, Ordering::Relaxed);
        self.emit();
    }

    fn step(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
        self.emit();
    }

    fn best_of(&self, trials: &[Trial]) {
        let b = trials
            .iter()
            .filter_map(|t| t.holdout_error_pct)
            .reduce(f64::min);
        let mut best = self.best.lock().unwrap_or_else(|e| e.into_inner());
        *best = match (*best, b) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        };
        drop(best);
        self.emit();
    }
}

/// The structure search scored on time-blocked folds of `data` ([`folds::training_folds`]), in
/// stages:
/// 1. every linear grid point under every offered signal structure, then every fuzzy grid
///    point (rules ≥ 2 × antecedents × η × s × α=β × n × blending × least squares) under the
///    signal structure of the best linear trial;
/// 2. the best `refine_linear_top` linear structures (distinct orders), refined (output error);
/// 3. for every rule count ≥ 2 and antecedent, fuzzy models refined from the best
///    `refine_fuzzy_top` refined linear structures (within `refine_budget`).
///
/// The winner ([`folds::choose`]) is identified on all of `data` ([`finalise`]), with the
/// trivial model on the outputs where it does as well ([`folds::trivial_outputs`]). Returns
/// the model and every trial (best first; failed and skipped ones last).
pub fn auto_identify(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    auto_identify_with(data, inputs, outputs, auto, &Progress::none())
}

/// [`auto_identify`] reporting to `progress`.
pub fn auto_identify_with(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    progress: &Progress,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    let fitted = fitted_len(data, auto, true);
    if let Some(r) = constant::Reduction::of(data, fitted, inputs, outputs)? {
        progress.note(r.note(&format!(
            "the first {:.0} % of the training data, where every selection fold is fitted",
            100.0 * fitted as f64 / data.len().max(1) as f64
        )));
        let (model, trials) = auto_identify_with(data, &r.inputs(), &r.outputs(), auto, progress)?;
        return Ok((r.embed(model, data)?, r.trials(trials)));
    }
    let signals = folds::offered(&auto.signals, inputs, outputs);
    let (f, left_out) = folds::training_folds(
        data,
        inputs,
        outputs,
        auto.folds,
        auto.holdout,
        auto.x0,
        &signals,
    )?;
    for note in left_out {
        progress.note(note);
    }
    let auto = &within_data(auto, &f, inputs.len(), outputs.len(), progress);
    let trials = delivered(search(&f, inputs, outputs, auto, progress)?, &f, auto);
    let (model, winner, passed) = chosen_model(data, inputs, outputs, auto, &trials, &f, true)?;
    Ok((
        model,
        noted(trials, winner, passed, outputs, auto, progress),
    ))
}

/// [`auto_identify`] with a separate selection data set instead of the training folds: every
/// candidate is identified on all of `data` and scored by its free run on `selection` (from the
/// inputs alone, from a zero state; the error counts from the first sample). Use it when a second
/// experiment exists, or when the training input is periodic — then the last part of the
/// training data repeats its first part and a hold-out cannot tell a model that generalises from
/// one that only fits that input ([`periodic_input_period`]).
pub fn auto_identify_selected(
    data: &Dataset,
    selection: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    auto_identify_selected_with(data, selection, inputs, outputs, auto, &Progress::none())
}

/// [`auto_identify_selected`] reporting to `progress`.
pub fn auto_identify_selected_with(
    data: &Dataset,
    selection: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    progress: &Progress,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    if let Some(r) = constant::Reduction::of(data, data.len(), inputs, outputs)? {
        progress.note(r.note("the training data"));
        let (model, trials) = auto_identify_selected_with(
            data,
            selection,
            &r.inputs(),
            &r.outputs(),
            auto,
            progress,
        )?;
        return Ok((r.embed(model, data)?, r.trials(trials)));
    }
    let signals = folds::offered(&auto.signals, inputs, outputs);
    let f = folds::separate_fold(data, selection, inputs, outputs, auto.x0, &signals)?;
    let auto = &within_data(auto, &f, inputs.len(), outputs.len(), progress);
    let trials = delivered(search(&f, inputs, outputs, auto, progress)?, &f, auto);
    let (model, winner, passed) = chosen_model(data, inputs, outputs, auto, &trials, &f, false)?;
    Ok((
        model,
        noted(trials, winner, passed, outputs, auto, progress),
    ))
}

/// `trials` with the choice written on them: the delivered trial's [`Selection`], why earlier
/// choices were passed over; a note to `progress` where the folds could barely rank the winner
/// ([`folds::worse_than_block_mean`]).
fn noted(
    mut trials: Vec<Trial>,
    winner: Option<(usize, Trial, Selection)>,
    passed: Vec<(usize, String)>,
    outputs: &[&str],
    auto: &AutoSettings,
    progress: &Progress,
) -> Vec<Trial> {
    if let Some((i, w, selection)) = winner {
        if let Some(note) = folds::worse_than_block_mean(&w, outputs, auto.x0) {
            progress.note(note);
        }
        trials[i].selection = Some(selection);
    }
    for (i, why) in passed {
        trials[i].passed_over = Some(why);
    }
    trials
}

/// `auto` with its Hankel sizes α = β and subspace block rows i capped to what the shortest
/// fitting part of the folds `f` can identify (`r` inputs, `m` outputs): α + β Markov
/// parameters need α + β ≤ N samples, and i block rows [`subspace_samples_needed`] ≤ N.
/// Values that fit
/// are kept, so only data too short for the grid change it (with a note to `progress`);
/// without the caps every candidate of a short record failed.
fn within_data(
    auto: &AutoSettings,
    f: &[Fold],
    r: usize,
    m: usize,
    progress: &Progress,
) -> AutoSettings {
    let mut out = auto.clone();
    let Some(n) = f
        .iter()
        .flat_map(|fold| fold.cores.iter().map(|c| c.data.len()))
        .min()
    else {
        return out;
    };
    let capped = |values: &[usize], cap: usize| -> Vec<usize> {
        let mut v: Vec<usize> = Vec::new();
        for x in values.iter().map(|&x| x.min(cap).max(1)) {
            if !v.contains(&x) {
                v.push(x);
            }
        }
        v
    };
    let hankel_cap = (n / 2).max(1);
    let rows_cap = block_rows_cap(n, r + m);
    let rows = if auto.block_rows.is_empty() {
        &auto.hankel
    } else {
        &auto.block_rows
    };
    out.hankel = capped(&auto.hankel, hankel_cap);
    if rows_cap >= 2 {
        out.block_rows = capped(rows, rows_cap);
    }
    let mut changed = Vec::new();
    if out.hankel != auto.hankel {
        changed.push(format!(
            "Hankel sizes alpha = beta {:?} instead of {:?}",
            out.hankel, auto.hankel
        ));
    }
    if rows_cap >= 2 && &out.block_rows != rows {
        changed.push(format!(
            "subspace block rows {:?} instead of {rows:?}",
            out.block_rows
        ));
    }
    if !changed.is_empty() {
        progress.note(format!(
            "the shortest fitting part of the --auto folds has {n} samples: {}, so that they \
             can be identified",
            changed.join(" and ")
        ));
    }
    out
}

/// `trials` with [`Trial::delivered_error_pct`] set where the trivial fallback (when on)
/// changes an output, ranked by [`Trial::score`].
fn delivered(mut trials: Vec<Trial>, f: &[Fold], auto: &AutoSettings) -> Vec<Trial> {
    if auto.trivial_fallback {
        for t in trials.iter_mut().filter(|t| folds::scored_on_all(t, f)) {
            let flags = folds::trivial_outputs(t, f);
            t.trivial_outputs = (0..flags.len()).filter(|&j| flags[j]).collect();
            if !t.trivial_outputs.is_empty() {
                t.delivered_error_pct = folds::delivered_with(t, f, &flags).holdout_error_pct;
            }
        }
        sort_trials(&mut trials);
    }
    trials
}

/// The winner of `trials` identified on all of `data` (`warm`: [`finalise`]'s warm start from
/// the last fold; else identified from scratch), with the trivial model on the outputs where
/// it does as well on the folds (when [`AutoSettings::trivial_fallback`]); the winner's trial
/// as delivered (its fold errors the trivial model's where that replaces it; `None` when
/// nothing was scored); and the trials passed over on the way, with why (their model on all
/// the data leaves its envelope).
fn chosen_model(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trials: &[Trial],
    f: &[Fold],
    warm: bool,
) -> Result<Chosen> {
    // With the fallback, each trial is judged as what it would deliver: the trivial model on
    // the outputs where it does not beat it.
    // The flags were set on the trials when they were ranked ([`delivered`]).
    let scored: Vec<Trial> = if auto.trivial_fallback {
        trials
            .iter()
            .map(|t| {
                let m = t.fold_errors_pct.first().map_or(0, Vec::len);
                let flags: Vec<bool> = (0..m).map(|j| t.trivial_outputs.contains(&j)).collect();
                match t.trivial_outputs.is_empty() {
                    true => t.clone(),
                    false => folds::delivered_with(t, f, &flags),
                }
            })
            .collect()
    } else {
        trials.to_vec()
    };
    // The folds' rule, applied to the final fit too: a winner whose model on all the data
    // leaves the envelope of its own training data is passed over for the next choice.
    let mut scored = scored;
    let mut passed: Vec<(usize, String)> = Vec::new();
    let described = |passed: &[(usize, String)]| {
        let each: Vec<String> = passed
            .iter()
            .map(|(i, why)| format!("{}: {why}", trials[*i].describe()))
            .collect();
        each.join("; ")
    };
    while passed.len() < FINAL_ATTEMPTS {
        let Some(i) = folds::choose_index(&scored, auto.choice, inputs.len(), outputs.len()) else {
            break;
        };
        let model = delivered_model(data, inputs, outputs, auto, &trials[i], f, warm)?;
        match final_run_fault(&model, data)? {
            None => {
                if !passed.is_empty() {
                    tracing::warn!(
                        "--auto passed over {} structure(s) whose model on all the training \
                         data leaves its range ({}); delivered: {}",
                        passed.len(),
                        described(&passed),
                        trials[i].describe()
                    );
                }
                let selection = folds::ties(i, &scored);
                return Ok((model, Some((i, scored[i].clone(), selection)), passed));
            }
            Some(why) => {
                passed.push((i, why));
                scored[i].holdout_error_pct = None;
            }
        }
    }
    if passed.is_empty() {
        // Nothing was scored: the first finished trial, as it is.
        let t = first_finished(trials)?;
        return Ok((
            delivered_model(data, inputs, outputs, auto, &t, f, warm)?,
            None,
            passed,
        ));
    }
    Err(IdentError::InvalidSetting(format!(
        "--auto: each of the {} best structures on the folds gives a model on all the \
         training data whose free run leaves the range of that data ({}); give a structure \
         (--rules, --order, --s) and check it with --split, or record more data",
        passed.len(),
        described(&passed)
    )))
}

/// What [`chosen_model`] gives: the model, the winner's trial as delivered, and the trials
/// passed over (index, why).
/// The delivered model, the trial it was chosen as (index into the trials, as scored, and how
/// sharply), and the trials passed over before it.
type Chosen = (
    FuzzyModel,
    Option<(usize, Trial, Selection)>,
    Vec<(usize, String)>,
);

/// How many of the best structures [`chosen_model`] identifies on all the data before it
/// gives up (each one whose free run there leaves its range is passed over).
const FINAL_ATTEMPTS: usize = 8;

/// The model of `trial` on all of `data` ([`identify_trial`]) with the trivial model on the
/// outputs where it does as well on the folds (when [`AutoSettings::trivial_fallback`]).
fn delivered_model(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trial: &Trial,
    f: &[Fold],
    warm: bool,
) -> Result<FuzzyModel> {
    let mut model = identify_trial(data, inputs, outputs, auto, trial, warm)?;
    if auto.trivial_fallback {
        let flags = folds::trivial_outputs(trial, f);
        if flags.iter().any(|&t| t) {
            // The trivial model's delay is the best fit on the training data (the plain fit).
            let plain = tracking_of(data, inputs, outputs, Signals::Plain)?.0;
            let mut tr = model.tracking.take().unwrap_or_else(|| plain.clone());
            for ((o, p), flag) in tr.outputs.iter_mut().zip(&plain.outputs).zip(flags) {
                if let (Some(o), Some(p), true) = (o.as_mut(), p, flag) {
                    o.trivial = true;
                    o.delay = p.delay;
                }
            }
            model.tracking = Some(tr);
        }
    }
    Ok(model)
}

/// Why `model` (identified on all of `data`) is not delivered: a free run over `data` — from
/// the training start, as the folds run, or from the initial state estimated on `data`, as
/// its training figures are reported — is not finite, or leaves the envelope of a measured
/// output from sample s on (the output's range widened by that range on each side, as on the
/// folds); None when both stay inside.
fn final_run_fault(model: &FuzzyModel, data: &Dataset) -> Result<Option<String>> {
    let io = model.io_data(data)?;
    let core = model.core_io_data(data)?;
    let from_start = match model.simulate_from_training_start(&core.u) {
        Ok(s) => s,
        Err(e @ (IdentError::Diverged { .. } | IdentError::NonFinite { .. })) => {
            return Ok(Some(e.to_string()))
        }
        Err(e) => return Err(e),
    };
    let from_start = match &model.tracking {
        Some(t) => t.measured_from_core(&io.u, &from_start),
        None => from_start,
    };
    let estimated = super::evaluate_free_run(model, &io, InitialState::Estimate)?;
    if let Some(e) = estimated.free_run_error {
        return Ok(Some(format!("from the estimated initial state: {e}")));
    }
    let first = model.s().min(io.y.nrows());
    let runs = [
        ("from the training start", Some(from_start)),
        (
            "from the estimated initial state",
            estimated.free_run_prediction,
        ),
    ];
    for (how, run) in runs {
        let Some(yhat) = run else { continue };
        for j in 0..yhat.ncols() {
            let (lo, hi) = folds::envelope(io.y.column(j).iter().copied());
            if let Some(k) =
                (first..yhat.nrows()).find(|&k| !(yhat[(k, j)] >= lo && yhat[(k, j)] <= hi))
            {
                return Ok(Some(format!(
                    "its free run {how} reaches {:.4e} on `{}` at sample {k}, outside \
                     [{lo:.4e}, {hi:.4e}]",
                    yhat[(k, j)],
                    model.outputs[j].name,
                )));
            }
        }
    }
    Ok(None)
}

/// The model of `trial` on all of `data`, in its signal structure: [`finalise`] (a refined
/// trial warm-started from its model of the last fold) with `warm`, else identified from
/// scratch.
pub fn identify_trial(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trial: &Trial,
    warm: bool,
) -> Result<FuzzyModel> {
    // The search's channels: an input constant where it fitted was left out of it.
    if let Some(r) = constant::Reduction::of(data, fitted_len(data, auto, warm), inputs, outputs)? {
        let m = identify_trial(data, &r.inputs(), &r.outputs(), auto, trial, warm)?;
        return r.embed(m, data);
    }
    if warm || trial.refined.is_none() {
        // Unrefined (coupled or decoupled), finalise identifies from scratch.
        return finalise(data, inputs, outputs, auto, trial);
    }
    let (tr, core) = tracking_of(data, inputs, outputs, trial.signals)?;
    let mut m = super::identify(&core, inputs, outputs, &candidate_settings(auto, trial))?;
    m.tracking = (!tr.is_identity()).then_some(tr);
    Ok(m)
}

/// How many of the first rows of `data` every selection fold is fitted on: the fitting part of
/// the last (largest) training fold with `training_folds`, else all of `data` (a separate
/// selection set).
fn fitted_len(data: &Dataset, auto: &AutoSettings, training_folds: bool) -> usize {
    if !training_folds {
        return data.len();
    }
    folds::last_fitted_len(data.len(), auto.folds, auto.holdout).min(data.len())
}

/// The tracking transform of `signals` fitted on all of `data`, and `data` in the core's
/// signals.
pub fn tracking_of(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    signals: Signals,
) -> Result<(Tracking, Dataset)> {
    let io = IoData {
        u: super::select_columns(data, inputs, "inputs")?,
        y: super::select_columns(data, outputs, "outputs")?,
    };
    let pairing = tracking::pairing(inputs, outputs);
    let tr = Tracking::fit(signals, &pairing, &io, data.sample_time)?;
    let core = if signals == Signals::Plain {
        data.clone()
    } else {
        tr.core_dataset(data, inputs, outputs)?
    };
    Ok((tr, core))
}

/// Run a structure search (`run`: [`auto_identify`] or [`auto_identify_selected`] on the
/// caller's data) twice, with linear and with affine consequents (`inputs` plus
/// [`super::AFFINE_INPUT`], minimum-norm least squares: the constant repeats at every lag of the
/// OKID regressor), and keep the model whose best trial scored lower; the trials of both, best
/// first, marked by [`Trial::affine`]. When one search fails the other's result is returned; when
/// both fail, the error of the search without the affine term.
pub fn with_and_without_affine(
    inputs: &[&str],
    auto: &AutoSettings,
    run: impl Fn(&[&str], &AutoSettings) -> Result<(FuzzyModel, Vec<Trial>)>,
) -> Result<(FuzzyModel, Vec<Trial>)> {
    let plain: Vec<&str> = inputs
        .iter()
        .copied()
        .filter(|n| *n != super::AFFINE_INPUT)
        .collect();
    let mut with: Vec<&str> = plain.clone();
    with.push(super::AFFINE_INPUT);
    let mut affine_auto = auto.clone();
    affine_auto.base.least_squares = super::okid::LeastSquares::MinimumNorm;
    let a = run(&plain, auto);
    let b = run(&with, &affine_auto);
    let best = |t: &[Trial]| t.iter().find_map(Trial::score).unwrap_or(f64::INFINITY);
    match (a, b) {
        (Ok((ma, mut ta)), Ok((mb, tb))) => {
            let model = if best(&tb) < best(&ta) { mb } else { ma };
            ta.extend(tb);
            sort_trials(&mut ta);
            Ok((model, ta))
        }
        (Ok(r), Err(_)) | (Err(_), Ok(r)) => Ok(r),
        (Err(e), Err(_)) => Err(e),
    }
}

/// The smallest lag L (samples) with u_k = u_{k−L} for every sample k of the hold-out (the last
/// `holdout` fraction of `u`, N × r), to a relative tolerance of 10⁻⁹ of the input's range —
/// i.e. the hold-out only repeats input the model was fitted on. `None` when there is none.
pub fn periodic_input_period(u: &nalgebra::DMatrix<f64>, holdout: f64) -> Option<usize> {
    let n = u.nrows();
    let from = n - ((n as f64 * holdout).round() as usize).min(n);
    if from == 0 || from == n {
        return None;
    }
    let range = u.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if !(range > 0.0 && range.is_finite()) {
        return None;
    }
    let tol = 1e-9 * range;
    (1..=from).find(|&lag| {
        (from..n).all(|k| (0..u.ncols()).all(|j| (u[(k, j)] - u[(k - lag, j)]).abs() <= tol))
    })
}

/// The antecedents of a set of trials fitted once each: the antecedent depends only on the rule
/// count, the antecedent candidate and η (and the data), so trials that differ in s, α, β, n,
/// the blending or the least squares share it.
pub struct AntecedentCache {
    fitted: Vec<(CacheKey, Option<super::Antecedent>)>,
}

/// (rules, antecedent index, η bits or none): what the clustering depends on.
type CacheKey = (usize, usize, Option<u64>);

fn cache_key(t: &Trial) -> CacheKey {
    (t.rules, t.antecedent, t.fuzziness.map(f64::to_bits))
}

/// What the OKID solve of an unrefined trial depends on: the antecedent (rules, candidate, η),
/// s and the least squares (global, or local with its ridge).
/// A linear subspace trial also depends on its method and block rows (α).
type OkidKey = (CacheKey, usize, Option<u64>, super::Method, usize);

fn okid_key(t: &Trial) -> OkidKey {
    let local = if t.rules > 1 {
        t.local_ridge.map(f64::to_bits)
    } else {
        None
    };
    let (method, rows) = match t.method {
        super::Method::Okid => (super::Method::Okid, 0),
        m if t.rules == 1 => (m, t.hankel),
        _ => (super::Method::Okid, 0),
    };
    (cache_key(t), t.s, local, method, rows)
}

impl AntecedentCache {
    /// Fit (in parallel) the antecedent of every (rules ≥ 2, antecedent) pair in `trials` on
    /// `data`. A pair whose fit fails is left out ([`Self::get`] gives `None` and the trial then
    /// reports the error itself).
    pub fn new(
        data: &Dataset,
        inputs: &[&str],
        outputs: &[&str],
        auto: &AutoSettings,
        trials: &[Trial],
    ) -> Self {
        let mut keys: Vec<CacheKey> = trials
            .iter()
            .filter(|t| t.rules > 1)
            .map(cache_key)
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let fitted = keys
            .into_par_iter()
            .filter_map(|key| {
                let probe = trials.iter().find(|t| cache_key(t) == key)?;
                let s = candidate_settings(auto, probe);
                let a = super::fit_antecedent(data, inputs, outputs, &s).ok();
                Some((key, a))
            })
            .collect();
        Self { fitted }
    }

    /// The fitted antecedent of `t` (`None` for one rule, or when its fit failed).
    pub fn get(&self, t: &Trial) -> Option<&super::Antecedent> {
        if t.rules < 2 {
            return None;
        }
        let key = cache_key(t);
        self.fitted
            .iter()
            .find(|(k, _)| *k == key)
            .and_then(|(_, a)| a.as_ref())
    }
}

/// Identify every trial of `trials` on `data` and score it with `score`; the results are in the
/// order of `trials`. Unrefined trials that differ only in order, α = β and blending have the
/// same observer Markov parameters, so each such group shares one antecedent, activation and
/// OKID solve ([`super::prepare`], [`super::realize`]; the training metrics are skipped);
/// refined trials are identified one by one. `cache` holds the antecedents of `trials` on `data`.
pub fn identify_each<T: Send>(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trials: &[Trial],
    cache: &AntecedentCache,
    score: impl Fn(&FuzzyModel) -> Result<T> + Sync,
) -> Vec<Result<T>> {
    // Trials sharing one OKID solve (and whether they are decoupled), and their indices.
    type Group = (Option<(OkidKey, bool)>, Vec<usize>);
    let mut groups: Vec<Group> = Vec::new();
    for (i, t) in trials.iter().enumerate() {
        let key = t.refined.is_none().then(|| {
            let decoupled = !t.axis_orders.is_empty();
            let mut key = okid_key(t);
            if !decoupled && key.3.subspace().is_some() {
                // The subspace methods of the same data and block rows share the OKID solve and
                // the LQ factor: one group ([`super::Prepared::add_subspace_methods`]).
                key.3 = super::Method::N4sid;
            }
            (key, decoupled)
        });
        match groups.iter_mut().find(|(k, _)| key.is_some() && *k == key) {
            Some((_, g)) => g.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    let mut indexed: Vec<(usize, Result<T>)> = groups
        .into_par_iter()
        .flat_map_iter(|(key, group)| {
            let head = &trials[group[0]];
            let head_settings = candidate_settings(auto, head);
            let prepared = match key {
                Some((_, false)) => {
                    let mut p =
                        super::prepare(data, inputs, outputs, &head_settings, cache.get(head));
                    if let Ok(p) = p.as_mut() {
                        let methods: Vec<_> = group
                            .iter()
                            .filter_map(|&i| trials[i].method.subspace())
                            .collect();
                        p.add_subspace_methods(&methods);
                    }
                    Some(Prepared::Coupled(Box::new(p)))
                }
                Some((_, true)) => Some(Prepared::Axes(Box::new(
                    pairs_of(inputs, outputs).and_then(|pairs| {
                        super::decoupled::prepare(data, inputs, outputs, &pairs, &head_settings)
                    }),
                ))),
                None => None,
            };
            let done: Vec<(usize, Result<T>)> = group
                .into_par_iter()
                .map(|i| {
                    let t = &trials[i];
                    let s = candidate_settings(auto, t);
                    let model = match &prepared {
                        Some(Prepared::Coupled(p)) => match p.as_ref() {
                            Ok(p) => super::realize(p, data, inputs, outputs, &s, false),
                            // The head's subspace method failed: another method stands alone.
                            Err(_) if t.method != head.method => super::identify_with_antecedent(
                                data,
                                inputs,
                                outputs,
                                &s,
                                cache.get(t),
                            ),
                            Err(e) => Err(e.clone()),
                        },
                        Some(Prepared::Axes(p)) => match p.as_ref() {
                            Ok(p) => p.realize(data, &t.axis_orders, &t.axis_methods, &s),
                            Err(e) => Err(e.clone()),
                        },
                        None if !t.axis_orders.is_empty() => {
                            decoupled_model(data, inputs, outputs, &s, t)
                        }
                        None => {
                            super::identify_with_antecedent(data, inputs, outputs, &s, cache.get(t))
                        }
                    };
                    (i, model.and_then(|m| score(&m)))
                })
                .collect();
            done
        })
        .collect();
    indexed.sort_by_key(|(i, _)| *i);
    indexed.into_iter().map(|(_, r)| r).collect()
}

/// A prepared group of [`identify_each`]: coupled trials or decoupled ones.
enum Prepared {
    Coupled(Box<Result<super::Prepared>>),
    Axes(Box<Result<super::decoupled::PreparedAxes>>),
}

/// Every output's setpoint among `inputs` (by name), or an error saying that one has none.
fn pairs_of(inputs: &[&str], outputs: &[&str]) -> Result<Vec<usize>> {
    let pairs: Option<Vec<usize>> = tracking::pairing(inputs, outputs).into_iter().collect();
    pairs.ok_or_else(|| {
        IdentError::InvalidSetting(
            "a decoupled model needs every output's setpoint among the inputs".into(),
        )
    })
}

/// The decoupled model of trial `t` ([`super::decoupled::identify`]; every output paired with
/// its setpoint by name), without the training metrics.
fn decoupled_model(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &super::IdentifySettings,
    t: &Trial,
) -> Result<FuzzyModel> {
    let pairs = pairs_of(inputs, outputs)?;
    super::decoupled::identify(
        data,
        inputs,
        outputs,
        &pairs,
        &t.axis_orders,
        &t.axis_methods,
        settings,
    )
}

fn first_finished(trials: &[Trial]) -> Result<Trial> {
    trials
        .iter()
        .find(|t| t.holdout_error_pct.is_some())
        .cloned()
        .ok_or_else(|| {
            IdentError::InvalidSetting(format!(
                "no candidate structure could be identified; first failure: {}",
                trials
                    .first()
                    .and_then(|t| t.error.clone())
                    .unwrap_or_default()
            ))
        })
}

/// Score `trials` on every fold of `f`: each is identified on the fold's fitting part in the
/// signals of its structure and scored by [`Fold::score`]; a trial that fails on one fold
/// fails. Folds run one after the other, the trials of a fold in parallel. Trials that come
/// with an error (skipped) are passed through.
fn score_on_folds(
    f: &[Fold],
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    mut trials: Vec<Trial>,
    progress: &Progress,
) -> Vec<Trial> {
    let live = trials.iter().filter(|t| t.error.is_none()).count();
    progress.add_total(live * f.len());
    for fold in f {
        let mut structures: Vec<Signals> = Vec::new();
        for t in &trials {
            if !structures.contains(&t.signals) {
                structures.push(t.signals);
            }
        }
        for sig in structures {
            let idx: Vec<usize> = (0..trials.len())
                .filter(|&i| trials[i].signals == sig && trials[i].error.is_none())
                .collect();
            let Some(core) = fold.core(sig) else {
                for i in idx {
                    trials[i].error = Some(format!(
                        "the {} structure is not offered for these channels",
                        sig.as_str()
                    ));
                }
                continue;
            };
            let batch: Vec<Trial> = idx.iter().map(|&i| trials[i].clone()).collect();
            let cache = AntecedentCache::new(&core.data, inputs, outputs, auto, &batch);
            let results = identify_each(&core.data, inputs, outputs, auto, &batch, &cache, |m| {
                let r = fold.score(m, core);
                progress.step();
                r
            });
            for (i, r) in idx.into_iter().zip(results) {
                match r {
                    Ok((e, fit, n)) if e.iter().all(|v| v.is_finite()) => {
                        trials[i].fold_errors_pct.push(e);
                        if n > 0 {
                            trials[i].fit_errors_pct.push(fit);
                            trials[i].fit_samples.push(n);
                        }
                    }
                    Ok(_) => trials[i].error = Some("non-finite fold error".into()),
                    Err(e) => trials[i].error = Some(e.to_string()),
                }
            }
        }
    }
    for t in &mut trials {
        if t.error.is_none() && t.fold_errors_pct.len() == f.len() && !f.is_empty() {
            let means = t.fold_means();
            t.holdout_error_pct = Some(means.iter().sum::<f64>() / means.len() as f64);
        }
    }
    trials
}

/// The decoupled candidates ([`super::decoupled`]), scored on the folds: for every signal
/// structure, with the method, s and α = β (block rows) of its best coupled linear trial,
/// every grid order on all axes alike, and (where the methods include `fir`) the impulse
/// response of 2·α taps for every α = β of the grid on all axes; then, per signal structure,
/// each axis by the method and order of its own lowest mean fold error (the axes of a decoupled
/// model do not interact, so that combination is the group's best, and its fold errors are
/// those of its axes' trials: it is not identified again), where it differs from all of those.
fn decoupled_stage(
    f: &[Fold],
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trials: &[Trial],
    progress: &Progress,
) -> Vec<Trial> {
    let m = outputs.len();
    let mut leads: Vec<&Trial> = Vec::new();
    for t in trials {
        let coupled = t.rules == 1 && t.refined.is_none() && t.axis_orders.is_empty();
        if coupled && t.holdout_error_pct.is_some() && !leads.iter().any(|l| l.signals == t.signals)
        {
            leads.push(t);
        }
    }
    let orders_of = |l: &Trial| {
        if l.method.subspace().is_some() && !auto.subspace_orders.is_empty() {
            &auto.subspace_orders
        } else {
            &auto.orders
        }
    };
    let fir = auto.methods.contains(&super::Method::Fir);
    let grid: Vec<Trial> = leads
        .iter()
        .flat_map(|l| {
            let fixed = orders_of(l).iter().map(move |&n| Trial {
                order: n * m,
                axis_orders: vec![n; m],
                ..l.unscored()
            });
            let responses = auto.hankel.iter().filter(move |_| fir).map(move |&h| {
                let lag = (2 * h).max(2) - 1;
                Trial {
                    order: lag * m,
                    axis_orders: vec![lag; m],
                    hankel: h,
                    method: super::Method::Fir,
                    ..l.unscored()
                }
            });
            fixed.chain(responses)
        })
        .collect();
    let mut scored = score_on_folds(f, inputs, outputs, auto, grid, progress);
    let mut combined: Vec<Trial> = Vec::new();
    for l in &leads {
        let group: Vec<&Trial> = scored
            .iter()
            .filter(|t| t.signals == l.signals && t.holdout_error_pct.is_some())
            .collect();
        // Per axis: the trial of the group whose axis j has the lowest summed fold error.
        let per_axis: Option<Vec<&Trial>> = (0..m)
            .map(|j| {
                group
                    .iter()
                    .map(|t| (*t, t.fold_errors_pct.iter().map(|e| e[j]).sum::<f64>()))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(t, _)| t)
            })
            .collect();
        let axis = |t: &Trial, j: usize| (t.axis_method(j), t.axis_orders[j]);
        let differs = |picks: &Vec<&Trial>| {
            group
                .iter()
                .all(|g| (0..m).any(|j| axis(g, j) != axis(picks[j], j)))
        };
        if let Some(picks) = per_axis.filter(differs) {
            // Output j of a decoupled model is its j-th small model's alone (its initial state
            // too), so its fold errors are those of the trial it was picked from.
            let folds: Vec<Vec<f64>> = (0..f.len())
                .map(|k| (0..m).map(|j| picks[j].fold_errors_pct[k][j]).collect())
                .collect();
            // The in-sample figures the same way, where every pick has them (the axes share
            // the fitted rows unless their s differ: the fewest samples count).
            let fitted = picks.iter().all(|p| p.fit_samples.len() == f.len());
            let (fit_errors, fit_samples) = if fitted {
                let e = (0..f.len())
                    .map(|k| (0..m).map(|j| picks[j].fit_errors_pct[k][j]).collect())
                    .collect();
                let n = (0..f.len())
                    .map(|k| picks.iter().map(|p| p.fit_samples[k]).min().unwrap_or(0))
                    .collect();
                (e, n)
            } else {
                (Vec::new(), Vec::new())
            };
            let o: Vec<usize> = (0..m).map(|j| picks[j].axis_orders[j]).collect();
            let methods: Vec<super::Method> = (0..m).map(|j| picks[j].axis_method(j)).collect();
            let (method, axis_methods) = if methods.iter().all(|&x| x == methods[0]) {
                (methods[0], Vec::new())
            } else {
                (l.method, methods)
            };
            let mut t = Trial {
                order: o.iter().sum(),
                axis_orders: o,
                method,
                axis_methods,
                fold_errors_pct: folds,
                fit_errors_pct: fit_errors,
                fit_samples,
                ..l.unscored()
            };
            let all: Vec<f64> = t.fold_errors_pct.iter().flatten().copied().collect();
            t.holdout_error_pct =
                Some(all.iter().sum::<f64>() / all.len().max(1) as f64).filter(|e| e.is_finite());
            combined.push(t);
        }
    }
    scored.extend(combined);
    scored
}

/// Samples a subspace fit with `i` block rows needs on `channels` = r + m channels: the block
/// Hankel matrix's j = N − 2i + 1 columns at least twice its 2i(r + m) rows.
fn subspace_samples_needed(i: usize, channels: usize) -> usize {
    4 * i * channels + 2 * i - 1
}

/// The largest block-row count i with [`subspace_samples_needed`]`(i, channels)` ≤ `n`.
fn block_rows_cap(n: usize, channels: usize) -> usize {
    (n + 1) / (4 * channels + 2)
}

/// A subspace trial whose block Hankel matrix would have fewer than twice as many columns as
/// rows on the shortest fitting part (`samples`; `channels` = r + m), marked skipped: with
/// j = N − 2i + 1 columns and 2i(r + m) rows, j < 4i(r + m) leaves the projections poorly
/// averaged (high variance), so it is not a candidate.
fn skip_short_subspace(mut t: Trial, samples: usize, channels: usize) -> Trial {
    if t.method.subspace().is_some() {
        let i = t.hankel;
        let need = subspace_samples_needed(i, channels);
        if samples < need {
            t.error = Some(format!(
                "skipped: {i} block rows need at least {need} samples in every fold's fitting \
                 part (the shortest has {samples})"
            ));
        }
    }
    t
}

/// The stages of [`auto_identify`] on the folds `f`: every trial, best first.
fn search(
    f: &[Fold],
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    progress: &Progress,
) -> Result<Vec<Trial>> {
    if let Some(&eta) = auto
        .fuzziness
        .iter()
        .find(|e| !(e.is_finite() && **e > 1.0))
    {
        return Err(IdentError::InvalidFuzziness(eta));
    }
    let affine = inputs.contains(&super::AFFINE_INPUT);
    let grid = structure_grid(auto, affine);
    let Some(first) = f.first().filter(|_| !grid.is_empty()) else {
        return Err(IdentError::InvalidSetting(
            "the --auto grid is empty".into(),
        ));
    };
    let in_sample = first.x0 == InitialState::Model && first.from_training_start;
    if matches!(auto.choice, folds::Choice::Aic | folds::Choice::Bic) && !in_sample {
        return Err(IdentError::InvalidSetting(
            "--auto-choice aic and bic weigh each candidate's free run on the folds' fitting \
             parts, which only folds of the training data run on from its start make: use them \
             with --auto-x0 model (the default) and without --auto-select"
                .into(),
        ));
    }
    let structures: Vec<Signals> = first.cores.iter().map(|c| c.signals).collect();
    let shortest = first.cores.first().map_or(0, |c| c.data.len());
    let grid: Vec<Trial> = grid
        .into_iter()
        .map(|t| skip_short_subspace(t, shortest, inputs.len() + outputs.len()))
        .collect();
    let (linear, fuzzy): (Vec<Trial>, Vec<Trial>) = grid.into_iter().partition(|t| t.rules == 1);
    // Stage 1: the linear grid under every structure, then the fuzzy grid under the structure
    // of the best linear trial.
    let linear: Vec<Trial> = structures
        .iter()
        .flat_map(|&sig| {
            linear.iter().map(move |t| Trial {
                signals: sig,
                ..t.clone()
            })
        })
        .collect();
    let mut trials = score_on_folds(f, inputs, outputs, auto, linear, progress);
    sort_trials(&mut trials);
    progress.best_of(&trials);
    let (signals, lead) = fuzzy_lead(&trials);
    let signals = signals.unwrap_or(structures[0]);
    let lead = lead.cloned();
    let fuzzy: Vec<Trial> = fuzzy
        .into_iter()
        .filter(|t| match &lead {
            Some(l) if auto.fuzzy_at_linear_s => t.s == l.s && t.hankel == l.hankel,
            _ => true,
        })
        .map(|t| Trial { signals, ..t })
        .collect();
    trials.extend(score_on_folds(f, inputs, outputs, auto, fuzzy, progress));
    sort_trials(&mut trials);
    progress.best_of(&trials);
    if auto.decoupled && !affine && outputs.len() > 1 {
        let paired = tracking::pairing(inputs, outputs)
            .iter()
            .all(Option::is_some);
        if paired {
            trials.extend(decoupled_stage(f, inputs, outputs, auto, &trials, progress));
            sort_trials(&mut trials);
            progress.best_of(&trials);
        }
    }
    if auto.refine.is_some() {
        // Stage 2: the best linear structures, refined.
        let picks = refined_linear_picks(&trials, auto.refine_linear_top);
        let mut linear = score_on_folds(f, inputs, outputs, auto, picks, progress);
        sort_trials(&mut linear);
        progress.best_of(&linear);
        // Stage 3: fuzzy models started from the best refined linear ones.
        let fit_len = f
            .last()
            .and_then(|x| x.cores.first())
            .map_or(0, |c| c.data.len());
        let sizes = (fit_len, inputs.len(), outputs.len());
        let fuzzy = refined_fuzzy_trials(auto, &trials, &linear, sizes);
        let fuzzy = score_on_folds(f, inputs, outputs, auto, fuzzy, progress);
        trials.extend(linear);
        trials.extend(fuzzy);
        sort_trials(&mut trials);
        progress.best_of(&trials);
    }
    Ok(trials)
}

/// Where the fuzzy candidates of stage 1 are placed, from the sorted linear trials: the signal
/// structure of the best scored linear trial of any method, and the best scored OKID/ERA trial,
/// whose s and α = β they take (the fuzzy models are OKID/ERA ones; a subspace trial's α = β
/// are block rows, which no fuzzy grid point may share).
fn fuzzy_lead(sorted: &[Trial]) -> (Option<Signals>, Option<&Trial>) {
    let scored = |t: &&Trial| t.holdout_error_pct.is_some();
    let signals = sorted.iter().find(scored).map(|t| t.signals);
    let lead = sorted
        .iter()
        .filter(|t| t.method == super::Method::Okid)
        .find(scored);
    (signals, lead)
}

/// Stage 1's candidates: every combination of rules, antecedent, η, s, α = β, order and
/// blending (one antecedent and η for a linear model, which has no parallel states), then the
/// fuzzy ones again with each local least-squares ridge.
fn structure_grid(auto: &AutoSettings, affine: bool) -> Vec<Trial> {
    let antecedents = auto.antecedents.len().max(1);
    let mut grid = Vec::new();
    for &rules in &auto.rules {
        let etas: Vec<Option<f64>> = if rules == 1 || auto.fuzziness.is_empty() {
            vec![None]
        } else {
            auto.fuzziness.iter().copied().map(Some).collect()
        };
        for antecedent in 0..if rules == 1 { 1 } else { antecedents } {
            for &fuzziness in &etas {
                for &s in &auto.s {
                    for &hankel in &auto.hankel {
                        for &order in &auto.orders {
                            for &simulation in &auto.simulation {
                                if rules == 1 && simulation == SimulationMode::ParallelStates {
                                    continue; // identical to shared state with one rule
                                }
                                grid.push(Trial {
                                    antecedent,
                                    fuzziness,
                                    affine,
                                    ..Trial::at(rules, s, hankel, order, simulation)
                                });
                            }
                        }
                    }
                }
            }
        }
    }
    // Linear subspace candidates: every method at the first s (the free run does not depend
    // on s).
    let rows = if auto.block_rows.is_empty() {
        &auto.hankel
    } else {
        &auto.block_rows
    };
    let orders = if auto.subspace_orders.is_empty() {
        &auto.orders
    } else {
        &auto.subspace_orders
    };
    let s0 = auto.s.first().copied().unwrap_or(1);
    let mut subspace = Vec::new();
    let linear = auto.rules.contains(&1);
    for &method in auto
        .methods
        .iter()
        .filter(|m| m.subspace().is_some() && linear)
    {
        for &i in rows {
            for &n in orders {
                subspace.push(Trial {
                    method,
                    affine,
                    ..Trial::at(1, s0, i, n, SimulationMode::SharedState)
                });
            }
        }
    }
    if !auto.methods.contains(&super::Method::Okid) {
        grid.retain(|t| t.rules > 1);
    }
    grid.extend(subspace);
    let local: Vec<Trial> = grid
        .iter()
        .filter(|t| t.rules > 1)
        .flat_map(|t| {
            auto.local_ridges.iter().map(move |&r| Trial {
                local_ridge: Some(r),
                ..t.clone()
            })
        })
        .collect();
    grid.extend(local);
    grid
}

/// Stage 2's candidates: the best `top` scored linear trials of distinct (order, structure)
/// (`trials` sorted best first), to be refined from the linear start.
fn refined_linear_picks(trials: &[Trial], top: usize) -> Vec<Trial> {
    let mut picks: Vec<Trial> = Vec::new();
    for t in trials
        .iter()
        .filter(|t| t.rules == 1 && t.refined.is_none() && t.holdout_error_pct.is_some())
        // A refinement of a decoupled model would couple its axes.
        .filter(|t| t.axis_orders.is_empty())
    {
        if picks.len() >= top {
            break;
        }
        if !picks
            .iter()
            .any(|p| p.order == t.order && p.signals == t.signals)
        {
            picks.push(Trial {
                refined: Some(RefineStart::Linear),
                ..t.unscored()
            });
        }
    }
    picks
}

/// Stage 3's candidates: for every fuzzy rule count and antecedent, the best
/// `refine_fuzzy_top` refined linear trials as shared-state fuzzy models with each refinement
/// ridge, with the η of the best unrefined fuzzy trial of that rule count and antecedent.
/// A candidate whose refinement would exceed the budget is marked skipped. `sizes` is
/// (samples, inputs, outputs) of the fitting part.
fn refined_fuzzy_trials(
    auto: &AutoSettings,
    trials: &[Trial],
    linear: &[Trial],
    sizes: (usize, usize, usize),
) -> Vec<Trial> {
    let antecedents = auto.antecedents.len().max(1);
    let samples = (sizes.0 * sizes.2) as f64;
    let (r, m) = (sizes.1, sizes.2);
    let mut fuzzy = Vec::new();
    for &rules in auto.rules.iter().filter(|&&c| c > 1) {
        for antecedent in 0..antecedents {
            // η of the best unrefined fuzzy trial with these rules and antecedent.
            let fuzziness = trials
                .iter()
                .find(|t| {
                    t.rules == rules && t.antecedent == antecedent && t.holdout_error_pct.is_some()
                })
                .and_then(|t| t.fuzziness)
                .or_else(|| auto.fuzziness.first().copied());
            for base in linear
                .iter()
                .filter(|t| t.holdout_error_pct.is_some())
                .take(auto.refine_fuzzy_top)
            {
                let n = base.order;
                let p = (rules * (n * n + n * r + m * n + m * r) + n) as f64;
                let ridges: &[f64] = if auto.refine_ridges.is_empty() {
                    &[0.0]
                } else {
                    &auto.refine_ridges
                };
                for &ridge in ridges {
                    let mut t = Trial {
                        rules,
                        antecedent,
                        fuzziness,
                        simulation: SimulationMode::SharedState,
                        ridge,
                        ..base.unscored()
                    };
                    if p * p * samples > auto.refine_budget {
                        t.error = Some(format!(
                            "skipped: refinement of {p} parameters over {samples} residuals exceeds the --auto budget"
                        ));
                    }
                    fuzzy.push(t);
                }
            }
        }
    }
    fuzzy
}

/// A model's training free-run cost Σ_j (1 − VAF_j/100) over its outputs (the objective of the
/// output-error refinement, without its ridge), from `training.free_run`.
pub fn training_cost(model: &FuzzyModel) -> f64 {
    model
        .training
        .free_run
        .iter()
        .map(|o| 1.0 - o.vaf_pct / 100.0)
        .sum()
}

/// Identify `trial`'s structure on all of `data` — the final step of [`auto_identify`]. A
/// refined trial is warm-started: the model that won on the hold-out (its antecedent, OKID/ERA
/// and refined matrices from the first 1 − holdout of `data`) is refined further on all of the
/// data, so the result stays in the basin that was validated instead of a new local minimum.
/// Both parts start at the same sample, so its initial state carries over. A refined linear
/// trial is also identified from scratch on all of `data`, and the one of the two with the
/// lower training free-run cost Σ_j (1 − VAF_j) is returned.
pub fn finalise(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trial: &Trial,
) -> Result<FuzzyModel> {
    let (tr, core) = tracking_of(data, inputs, outputs, trial.signals)?;
    let mut m = finalise_core(&core, inputs, outputs, auto, trial)?;
    m.tracking = (!tr.is_identity()).then_some(tr);
    Ok(m)
}

/// [`finalise`] on data already in the core's signals.
fn finalise_core(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    auto: &AutoSettings,
    trial: &Trial,
) -> Result<FuzzyModel> {
    let settings = candidate_settings(auto, trial);
    if !trial.axis_orders.is_empty() {
        let mut m = decoupled_model(data, inputs, outputs, &settings, trial)?;
        let io = m.io_data(data)?;
        super::summarise_training(&mut m, &io)?;
        return Ok(m);
    }
    let Some(rs) = &settings.refine else {
        return super::identify(data, inputs, outputs, &settings);
    };
    // The warm start is the model of the last fold: fitted on all but the last block.
    let last_block = auto.holdout / auto.folds.max(1) as f64;
    let (fit_part, _) = super::split_dataset(data, 1.0 - last_block)?;
    let full_io = IoData {
        u: super::select_columns(data, inputs, "inputs")?,
        y: super::select_columns(data, outputs, "outputs")?,
    };
    let m = super::identify(&fit_part, inputs, outputs, &settings)?;
    let first = m.training.refinement.clone();
    let (mut refined, summary) = super::refine::refine(&m, &full_io, rs)?;
    refined.training.refinement = Some(super::refine::RefineSummary {
        iterations: summary.iterations + first.map_or(0, |f| f.iterations),
        ..summary
    });
    super::summarise_training(&mut refined, &full_io)?;
    if trial.rules == 1 {
        // A linear structure is also identified from scratch on all of the data (OKID/ERA, then
        // refined): two starts of the same objective, and the lower training free-run cost
        // Σ_j (1 − VAF_j) wins. Fuzzy structures keep the warm start only: re-clustered and
        // refined from scratch they reached lower training costs with worse validation errors
        // on DaISy cd_player (docs/identification.md).
        if let Ok(cold) = super::identify(data, inputs, outputs, &settings) {
            if training_cost(&cold) < training_cost(&refined) {
                return Ok(cold);
            }
        }
    }
    Ok(refined)
}

/// The best hold-out error of each family of trials (the comparison the issue asks for):
/// `linear`, `fuzzy global LS` (the paper), `fuzzy local LS`, `linear refined`,
/// `fuzzy refined from linear`, `fuzzy refined`; families without a finished trial are left out.
pub fn best_by_family(trials: &[Trial]) -> Vec<(String, f64, String)> {
    let family = |t: &Trial| -> &'static str {
        match (t.rules > 1, t.refined, t.local_ridge.is_some()) {
            (false, None, _) if !t.axis_orders.is_empty() => "linear decoupled",
            (false, None, _) => "linear",
            (true, None, false) => "fuzzy global LS",
            (true, None, true) => "fuzzy local LS",
            (false, Some(_), _) => "linear refined",
            (true, Some(RefineStart::Linear), _) => "fuzzy refined from linear",
            (true, Some(RefineStart::Rules), _) => "fuzzy refined",
        }
    };
    let mut out: Vec<(String, f64, String)> = Vec::new();
    for t in trials {
        let Some(e) = t.holdout_error_pct else {
            continue;
        };
        let f = family(t);
        match out.iter_mut().find(|x| x.0 == f) {
            Some(x) if e < x.1 => *x = (f.to_string(), e, t.describe()),
            Some(_) => {}
            None => out.push((f.to_string(), e, t.describe())),
        }
    }
    out.sort_by(|a, b| a.1.total_cmp(&b.1));
    out
}

/// Best first; failed trials last.
fn sort_trials(trials: &mut [Trial]) {
    trials.sort_by(|a, b| match (a.score(), b.score()) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => std::cmp::Ordering::Equal,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn the_block_row_cap_is_the_largest_count_that_fits() {
        for channels in 2..9 {
            for n in 1..600 {
                let cap = block_rows_cap(n, channels);
                assert!(
                    subspace_samples_needed(cap + 1, channels) > n,
                    "{n} {channels}"
                );
                if cap > 0 {
                    assert!(
                        subspace_samples_needed(cap, channels) <= n,
                        "{n} {channels}"
                    );
                }
            }
        }
    }

    fn scored(t: Trial, error: f64) -> Trial {
        Trial {
            holdout_error_pct: Some(error),
            ..t
        }
    }

    #[test]
    fn a_final_model_whose_free_run_leaves_the_data_range_is_not_delivered() {
        let data = super::super::refine::tests::second_order(400, 3);
        let mut s = super::super::IdentifySettings {
            s: 2,
            alpha: 6,
            beta: 6,
            order: Some(2),
            ..Default::default()
        };
        s.antecedent.structure = super::super::AntecedentStructure::Linear;
        let good = super::super::identify(&data, &["u"], &["y"], &s).unwrap();
        assert_eq!(final_run_fault(&good, &data).unwrap(), None);
        // The same model with its poles pushed outside the unit circle (radius ≈ 1.09).
        let mut bad = good.clone();
        bad.rules[0].state_space.a *= 1.3;
        let why = final_run_fault(&bad, &data)
            .unwrap()
            .expect("an unstable model leaves the range");
        assert!(why.contains("outside") || why.contains("diverg"), "{why}");
    }

    #[test]
    fn fuzzy_candidates_follow_the_best_okid_trial_when_a_subspace_one_leads() {
        let subspace = Trial {
            method: super::super::Method::Moesp,
            signals: Signals::Error,
            ..Trial::at(1, 2, 20, 4, SimulationMode::SharedState)
        };
        let failed = Trial::at(1, 2, 15, 3, SimulationMode::SharedState);
        let okid = Trial::at(1, 5, 15, 3, SimulationMode::SharedState);
        let sorted = vec![scored(subspace, 10.0), scored(okid.clone(), 12.0), failed];
        let (signals, lead) = fuzzy_lead(&sorted);
        assert_eq!(signals, Some(Signals::Error));
        let lead = lead.expect("an OKID/ERA trial was scored");
        assert_eq!((lead.method, lead.s, lead.hankel), (okid.method, 5, 15));
        assert_eq!(fuzzy_lead(&sorted[2..]), (None, None));
    }
}
