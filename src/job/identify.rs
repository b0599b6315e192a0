//! The identification job: from training data (and optionally held-out and selection data)
//! to a model with its structure, the search's trials, its stability and its figures on the
//! training and held-out data — computed once, so `identify`, `fly`, `bench quality`, the
//! model file and the report show the same numbers.

use crate::data::Dataset;
use crate::ident::auto::{self, AutoSettings, Trial};
use crate::ident::initial::InitialState;
use crate::ident::{self, FuzzyModel, IdentifySettings, Validation};

/// How the model's structure is found.
#[derive(Debug, Clone)]
pub enum Search {
    /// Identify once with these settings.
    Fixed(IdentifySettings),
    /// Search structures ([`crate::ident::auto`]).
    Auto(Box<AutoSearch>),
}

/// A structure search.
#[derive(Debug, Clone)]
pub struct AutoSearch {
    /// The grid and its base settings.
    pub settings: AutoSettings,
    /// Score the candidates on this separate experiment instead of the training data's last
    /// part (every candidate is then identified on all the training data).
    pub select: Option<Dataset>,
    /// Run the search with and without affine consequents and keep the better.
    pub affine: bool,
}

/// An identification job: channels, search and the initial-state rule of every free run it
/// reports.
#[derive(Debug, Clone)]
pub struct Job {
    /// Input channels (may include [`ident::AFFINE_INPUT`]).
    pub inputs: Vec<String>,
    /// Output channels.
    pub outputs: Vec<String>,
    /// How the structure is found.
    pub search: Search,
    /// Initial state of the free runs on the training and held-out data.
    pub x0: InitialState,
}

/// A model evaluated on one dataset.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Samples of the dataset.
    pub samples: usize,
    /// The initial state rule of the free run.
    pub x0: InitialState,
    /// Metrics and predictions ([`ident::Validation`]).
    pub validation: Validation,
}

/// What the job produced.
#[derive(Debug, Clone)]
pub struct Identified {
    /// The model; its `settings` are the structure actually chosen, its training summary holds
    /// [`Identified::training`]'s metrics and its blended stability.
    pub model: FuzzyModel,
    /// Every structure the search tried, best first (None without a search).
    pub trials: Option<Vec<Trial>>,
    /// When the search scored on the training data's last part and the input repeats over
    /// it with this period (samples), that hold-out cannot show overfitting.
    pub holdout_input_period: Option<usize>,
    /// The model on its training data.
    pub training: Evaluation,
    /// The model on the held-out data, when some was given.
    pub held_out: Option<Evaluation>,
    /// Trivial, mean, zero and linear baselines on the held-out data (else the training
    /// data), and a warning per baseline that does at least as well as the model
    /// ([`super::baseline`]).
    pub baselines: super::baseline::Baselines,
    /// Warnings about the training data for the settings used: channels whose operating
    /// point a fixed identification without an affine term must reproduce
    /// ([`operating_point_warnings`]).
    pub data_warnings: Vec<String>,
}

/// How many standard deviations from zero a channel's training mean may sit before a fixed
/// identification without an affine term warns ([`operating_point_warnings`]).
pub const OPERATING_POINT_LIMIT: f64 = 3.0;

/// One warning per input or output of `train` whose mean sits more than
/// [`OPERATING_POINT_LIMIT`] standard deviations from zero. The OKID/ERA consequents model the
/// signals as measured, so such an operating point has to be reproduced by a slow mode (a
/// pseudo-integrator) and the free run goes wrong. The `--auto` search copes (its subspace
/// candidates and initial-state fit carry an offset); an affine term (the pseudo-input
/// [`ident::AFFINE_INPUT`], no warning then) helps a linear model. Measured on a synthetic
/// 3-input 6-output system: an input at 1500 ± 94 took the default fuzzy model's held-out
/// free-run VAF from 69.8–97.1 % to −69.1–55.5 %, an output at 1000 to −17,309 % on it.
pub fn operating_point_warnings(train: &Dataset, inputs: &[&str], outputs: &[&str]) -> Vec<String> {
    if inputs.contains(&ident::AFFINE_INPUT) {
        return Vec::new();
    }
    let mut out = Vec::new();
    for (kind, names) in [("input", inputs), ("output", outputs)] {
        for name in names {
            let Some(j) = train.index_of(name) else {
                continue;
            };
            let (mean, sd) = ident::scale::mean_and_sd(train.values.column(j).as_slice());
            if sd > 0.0 && mean.abs() > OPERATING_POINT_LIMIT * sd {
                out.push(format!(
                    "{kind} `{name}` sits at {mean:.4} ± {sd:.4} (its mean is {:.0} standard \
                     deviations from zero): the consequents model the signals as measured, so \
                     this operating point has to be reproduced by a slow mode and the free run \
                     suffers; use --auto (its subspace candidates and initial-state fit carry \
                     an offset) or remove the channel's mean before identifying (an affine \
                     term, --affine, helps a linear model)",
                    mean.abs() / sd
                ));
            }
        }
    }
    out
}

/// Evaluate `model` on `data`: one-step prediction and the free run from the initial state
/// `x0` chooses. The one function behind every figure `identify`, `validate`, `fly`, `bench`
/// and the report print.
pub fn evaluate(model: &FuzzyModel, data: &Dataset, x0: InitialState) -> ident::Result<Evaluation> {
    let io = model.io_data(data)?;
    Ok(Evaluation {
        samples: data.len(),
        x0,
        validation: ident::evaluate_with(model, &io, x0)?,
    })
}

impl Job {
    /// Identify on `train`; evaluate on `train` and on `held_out`.
    pub fn run(&self, train: &Dataset, held_out: Option<&Dataset>) -> ident::Result<Identified> {
        self.run_with(train, held_out, &auto::Progress::none())
    }

    /// [`Self::run`] reporting the search's progress to `progress`.
    pub fn run_with(
        &self,
        train: &Dataset,
        held_out: Option<&Dataset>,
        progress: &auto::Progress,
    ) -> ident::Result<Identified> {
        let inputs: Vec<&str> = self.inputs.iter().map(String::as_str).collect();
        let outputs: Vec<&str> = self.outputs.iter().map(String::as_str).collect();
        let mut data_warnings = match &self.search {
            Search::Fixed(_) => operating_point_warnings(train, &inputs, &outputs),
            Search::Auto(_) => Vec::new(),
        };
        let (mut model, trials, holdout_input_period, pooled) = match &self.search {
            Search::Fixed(s) => {
                // The training figures come from `evaluate` below; the normal equations
                // kept give the linear baseline's least squares.
                let (m, pooled) =
                    ident::identify_unsummarised_pooling(train, &inputs, &outputs, s)?;
                (m, None, None, pooled)
            }
            Search::Auto(a) => {
                let (m, t, p) = search(train, &inputs, &outputs, a, progress)?;
                data_warnings.extend(progress.take_notes());
                (m, Some(t), p, None)
            }
        };
        ident::annotate_stability(&mut model, train)?;
        // The model's evaluations and the linear baseline are independent: side by side.
        let (evaluations, linear) = rayon::join(
            || -> ident::Result<_> {
                let training = evaluate(&model, train, self.x0)?;
                let held_out = match held_out {
                    Some(h) => Some(evaluate(&model, h, self.x0)?),
                    None => None,
                };
                Ok((training, held_out))
            },
            || {
                super::baseline::LinearBaseline::of_job(
                    self,
                    train,
                    held_out,
                    &model,
                    trials.as_deref(),
                    pooled.as_deref(),
                )
            },
        );
        let (training, held_out_eval) = evaluations?;
        model.training.one_step = training.validation.one_step.clone();
        model.training.free_run = training.validation.free_run.clone();
        model.training.samples = train.len();
        let baselines = super::baseline::of_job(
            self,
            train,
            held_out,
            linear,
            (&model, held_out_eval.as_ref().unwrap_or(&training)),
        );
        let held_out = held_out_eval;
        Ok(Identified {
            model,
            trials,
            holdout_input_period,
            training,
            held_out,
            baselines,
            data_warnings,
        })
    }
}

/// The structure search of [`Search::Auto`]; also the period of a repeating hold-out input.
fn search(
    train: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    a: &AutoSearch,
    progress: &auto::Progress,
) -> ident::Result<(FuzzyModel, Vec<Trial>, Option<usize>)> {
    let (result, period) = match &a.select {
        Some(sel) => {
            let run = |i: &[&str], s: &AutoSettings| {
                auto::auto_identify_selected_with(train, sel, i, outputs, s, progress)
            };
            (either(inputs, a, run)?, None)
        }
        None => {
            let u = ident::select_columns(train, inputs, "inputs")?;
            let period = auto::periodic_input_period(&u, a.settings.holdout);
            let run = |i: &[&str], s: &AutoSettings| {
                auto::auto_identify_with(train, i, outputs, s, progress)
            };
            (either(inputs, a, run)?, period)
        }
    };
    Ok((result.0, result.1, period))
}

/// `run` once, or with and without affine consequents when the search asks for both.
fn either(
    inputs: &[&str],
    a: &AutoSearch,
    run: impl Fn(&[&str], &AutoSettings) -> ident::Result<(FuzzyModel, Vec<Trial>)>,
) -> ident::Result<(FuzzyModel, Vec<Trial>)> {
    if a.affine {
        auto::with_and_without_affine(inputs, &a.settings, run)
    } else {
        run(inputs, &a.settings)
    }
}

impl Identified {
    /// Whether `--auto` warned that its folds barely ranked the candidates: the chosen
    /// structure is no better than a block's own mean on some fold
    /// ([`crate::ident::auto::folds::worse_than_block_mean`]).
    pub fn selection_unranked(&self) -> bool {
        use crate::ident::auto::folds::UNRANKED_NOTE;
        self.data_warnings
            .iter()
            .any(|w| w.starts_with(UNRANKED_NOTE))
    }

    /// [`Self::selection_unranked`] on output `name`.
    pub fn selection_unranked_on(&self, name: &str) -> bool {
        use crate::ident::auto::folds::unranked_on;
        self.data_warnings.iter().any(|w| unranked_on(w, name))
    }

    /// Whether output `name` is the trivial model because its setpoint does not vary where
    /// the search fits ([`crate::ident::auto::constant`]), not by the folds' comparison.
    pub fn trivial_by_constant_setpoint(&self, name: &str) -> bool {
        use crate::ident::auto::constant::left_out_output;
        self.data_warnings.iter().any(|w| left_out_output(w, name))
    }

    /// Per output on which the model is the trivial one (its setpoint, delayed) because no
    /// identified structure beat it on the selection folds: (output, setpoint, delay samples).
    pub fn trivial_outputs(&self) -> Vec<(String, String, usize)> {
        let Some(t) = &self.model.tracking else {
            return Vec::new();
        };
        t.outputs
            .iter()
            .enumerate()
            .filter_map(|(j, o)| {
                let o = o.as_ref().filter(|o| o.trivial)?;
                Some((
                    self.model.outputs[j].name.clone(),
                    self.model.inputs[o.input].name.clone(),
                    o.delay,
                ))
            })
            .collect()
    }
}

impl Evaluation {
    /// Free-run VAF per output, percent (empty when the free run diverged).
    pub fn free_run_vaf_pct(&self) -> Vec<f64> {
        self.validation.free_run.iter().map(|m| m.vaf_pct).collect()
    }

    /// One-step VAF per output, percent.
    pub fn one_step_vaf_pct(&self) -> Vec<f64> {
        self.validation.one_step.iter().map(|m| m.vaf_pct).collect()
    }
}
