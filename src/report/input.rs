//! [`ReportInput`]: everything the report shows, as plain data.
//!
//! The report never runs the identification itself. Whoever has a model (the
//! [`from_model`](super::from_model) adapter, `mavid identify`, `mavid fly`) fills a
//! `ReportInput`, and [`render_html`](super::render_html) turns it into a page. Keeping the
//! input plain (vectors of numbers, names and units) means the report can be tested without the
//! identification core and that the JSON form of the input (it is `serde`) is itself a faithful
//! record of what was drawn.
//!
//! Conventions: times in seconds, values in the unit named next to them (SI unless the channel
//! name says otherwise), eigenvalues of the discrete-time matrices A (so |λ| < 1 is stable).

use serde::{Deserialize, Serialize};

use super::ReportError;

/// Series may hold NaN (a gap, a sample without prediction); JSON has no NaN, so series are
/// written with `null` there and read back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    fn to_opt(v: &[f64]) -> Vec<Option<f64>> {
        v.iter().map(|x| x.is_finite().then_some(*x)).collect()
    }

    fn from_opt(v: Vec<Option<f64>>) -> Vec<f64> {
        v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()
    }

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        to_opt(v).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(from_opt(Vec::<Option<f64>>::deserialize(d)?))
    }

    pub mod option {
        use super::*;

        pub fn serialize<S: Serializer>(v: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
            v.as_deref().map(to_opt).serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
            Ok(Option::<Vec<Option<f64>>>::deserialize(d)?.map(from_opt))
        }
    }

    pub mod nested {
        use super::*;

        pub fn serialize<S: Serializer>(v: &[Vec<f64>], s: S) -> Result<S::Ok, S::Error> {
            v.iter().map(|r| to_opt(r)).collect::<Vec<_>>().serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
            Ok(Vec::<Vec<Option<f64>>>::deserialize(d)?
                .into_iter()
                .map(from_opt)
                .collect())
        }
    }
}

/// A named signal with its unit, e.g. `roll` in `rad`. An empty unit means dimensionless.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// Channel name as in the dataset, e.g. `ATTITUDE.roll` or `y1`.
    pub name: String,
    /// Unit, e.g. `rad`, `rad/s`, `m/s`; empty when dimensionless or unknown.
    pub unit: String,
}

impl Signal {
    /// A signal called `name` measured in `unit`.
    pub fn new(name: impl Into<String>, unit: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            unit: unit.into(),
        }
    }

    /// Axis label: `name [unit]`, or `name [-]` when dimensionless.
    pub fn axis_label(&self) -> String {
        if self.unit.is_empty() {
            format!("{} [-]", self.name)
        } else {
            format!("{} [{}]", self.name, self.unit)
        }
    }
}

/// One row of a key/value table (settings, provenance).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// What the value is, e.g. `rules (c)` or `seed`.
    pub key: String,
    /// The value as it should be printed, units included (`0.01 s`).
    pub value: String,
}

impl KeyValue {
    /// A row `key: value`.
    pub fn new(key: impl Into<String>, value: impl ToString) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
        }
    }
}

/// The model at a glance: its channels, sample time and structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSummary {
    /// Inputs u (column order of B and D).
    pub inputs: Vec<Signal>,
    /// Outputs y (row order of C and D).
    pub outputs: Vec<Signal>,
    /// Sample time Δt in seconds (> 0).
    pub sample_time_s: f64,
    /// Number of rules R (local linear models).
    pub rules: usize,
    /// Human description of the antecedent, e.g. `per-variable: z1 = [y1, y2, u1]; z2 = [...]`.
    pub antecedent: String,
}

/// How membership samples are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CurveStyle {
    /// A smooth curve over a grid of `x` (the membership depends on `x` alone).
    #[default]
    Line,
    /// One dot per data sample: the membership of a multi-dimensional antecedent vector drawn
    /// against one of its components (the paper's Fig. 1 and 6).
    Points,
}

/// Membership functions μ of the fuzzy sets of one antecedent variable (paper eq. 7; Fig. 1, 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MembershipCurves {
    /// The antecedent variable, e.g. `z1 = [y1, y2, u1]`.
    pub variable: String,
    /// The quantity on the x axis (a component of the antecedent vector, in its own unit).
    pub axis: Signal,
    /// x values, in `axis.unit`.
    #[serde(with = "nan_as_null")]
    pub x: Vec<f64>,
    /// `memberships[i][k]` = μ of fuzzy set i at `x[k]`, in [0, 1].
    #[serde(with = "nan_as_null::nested")]
    pub memberships: Vec<Vec<f64>>,
    /// Label of each fuzzy set (legend), e.g. `F1 (rule 1)`; same length as `memberships`.
    pub set_labels: Vec<String>,
    /// Cluster centres projected on the x axis (in `axis.unit`), one per set, or empty.
    pub centres: Vec<f64>,
    /// Line over a grid, or one point per sample.
    #[serde(default)]
    pub style: CurveStyle,
}

/// Normalised rule activations γ^i(z_k) over time (paper eq. 3; Fig. 2, 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActivationSeries {
    /// Dataset the activations were computed on, e.g. `training`.
    pub dataset: String,
    /// Time of each sample in seconds.
    #[serde(with = "nan_as_null")]
    pub time_s: Vec<f64>,
    /// `activations[i][k]` = γ^i at sample k; rows sum to 1 over i.
    #[serde(with = "nan_as_null::nested")]
    pub activations: Vec<Vec<f64>>,
    /// Legend label of each rule, e.g. `rule 1`; same length as `activations`.
    pub rule_labels: Vec<String>,
}

/// A complex number `re + i·im` (an eigenvalue).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Complex {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Complex {
    /// Modulus |λ|.
    pub fn abs(&self) -> f64 {
        self.re.hypot(self.im)
    }
}

/// What the report shows of one rule's local model (the consequent of rule i, paper eq. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleSummary {
    /// Rule label, e.g. `rule 1`.
    pub label: String,
    /// Singular values of the rule's Hankel matrix H^i(0), largest first (paper eq. 32; Fig. 3, 8).
    pub hankel_singular_values: Vec<f64>,
    /// Chosen model order n (number of singular values kept).
    pub order: usize,
    /// Eigenvalues of the rule's discrete-time A^i (n of them).
    pub eigenvalues: Vec<Complex>,
}

/// Which role a dataset played.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetRole {
    /// The model was estimated on it.
    Training,
    /// Not seen during estimation: validation.
    HeldOut,
}

impl DatasetRole {
    /// `training` or `held-out`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Training => "training",
            Self::HeldOut => "held-out",
        }
    }
}

/// Measured and predicted values of one output over one dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputSeries {
    /// The output channel.
    pub signal: Signal,
    /// Measured y, one per sample.
    #[serde(with = "nan_as_null")]
    pub measured: Vec<f64>,
    /// One-step-ahead prediction with the fuzzy observer (paper eq. 19; measured data in the
    /// regressor), or `None`. NaN marks samples without a prediction (e.g. the first s).
    #[serde(with = "nan_as_null::option")]
    pub one_step: Option<Vec<f64>>,
    /// Free-run simulation of the TS model from the inputs alone (paper eq. 5), or `None`.
    #[serde(with = "nan_as_null::option")]
    pub free_run: Option<Vec<f64>>,
}

/// Measured vs. model on one dataset (paper Fig. 4, 9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetComparison {
    /// Dataset name shown in captions, e.g. `training` or `flight 2`.
    pub name: String,
    /// Training or held-out.
    pub role: DatasetRole,
    /// Time of each sample in seconds.
    #[serde(with = "nan_as_null")]
    pub time_s: Vec<f64>,
    /// One entry per output.
    pub outputs: Vec<OutputSeries>,
}

/// Which prediction a metric scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prediction {
    /// One-step-ahead prediction (paper eq. 19).
    OneStep,
    /// Free-run simulation from the inputs (paper eq. 5).
    FreeRun,
}

impl Prediction {
    /// `one-step` or `free-run`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::OneStep => "one-step",
            Self::FreeRun => "free-run",
        }
    }
}

/// One row of the metrics table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRow {
    /// Dataset name (as in [`DatasetComparison::name`]).
    pub dataset: String,
    /// Output channel.
    pub output: Signal,
    /// Which prediction.
    pub prediction: Prediction,
    /// Variance accounted for, % (paper eq. 44): 100·(1 − var(y − ŷ)/var(y)).
    pub vaf_pct: f64,
    /// Fit %, 100·(1 − ‖y − ŷ‖/‖y − ȳ‖) (NRMSE fit).
    pub fit_pct: f64,
    /// Root-mean-square error in the output's unit.
    pub rmse: f64,
    /// DaISy relative error, %: 100·‖y − ŷ‖/‖y‖ (lower is better), when computed.
    #[serde(default)]
    pub rel_err_pct: Option<f64>,
    /// Mean error mean(y − ŷ) in the output's unit, when computed.
    #[serde(default)]
    pub bias: Option<f64>,
}

/// Everything one report shows. Build it by hand or with
/// [`from_model`](super::from_model); check it with [`ReportInput::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportInput {
    /// Page title, e.g. `roll/pitch/yaw model of run 2026-12-14T01:00Z`.
    pub title: String,
    /// When the report was generated (shown as is; e.g. an ISO 8601 UTC time), if known.
    pub generated_at: Option<String>,
    /// Channels, sample time, structure.
    pub model: ModelSummary,
    /// Identification settings (c, η, ξ, s, α, β, n, seed, ...), printed as given.
    pub settings: Vec<KeyValue>,
    /// Where the data came from: file, window, sample rate, seed, mavid version.
    pub provenance: Vec<KeyValue>,
    /// One entry per antecedent variable (or per plotted component of it).
    pub memberships: Vec<MembershipCurves>,
    /// Rule activations over time, one entry per dataset shown.
    pub activations: Vec<ActivationSeries>,
    /// One entry per rule.
    pub rules: Vec<RuleSummary>,
    /// Measured vs. model, one entry per dataset (training first, then held-out).
    pub comparisons: Vec<DatasetComparison>,
    /// VAF, fit and RMSE per dataset, output and prediction.
    pub metrics: Vec<MetricRow>,
    /// For flights: the run summary (`run.json`: phases, aborts, link statistics), shown as a
    /// nested table. `None` for models identified from files.
    pub run_summary: Option<serde_json::Value>,
    /// Remarks the reader should see at the top (e.g. "free-run diverged on held-out data").
    pub notes: Vec<String>,
    /// Trivial models scored like the model's free run on the same data (the setpoint, the
    /// mean, zero, the best linear model), shown beside the metrics; empty when none were
    /// computed.
    #[serde(default)]
    pub baselines: Vec<BaselineRow>,
    /// The frequency-domain section (measured and model responses, coherence, verdicts), when
    /// an analysis was made.
    #[serde(default)]
    pub frequency: Option<super::frequency::FrequencySection>,
    /// How a structure search chose the model's structure, when one did.
    #[serde(default)]
    pub selection: Option<SelectionSummary>,
}

/// How a structure search (`--auto`) chose the structure: the best candidates with their
/// errors on the selection folds, the delivered one marked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionSummary {
    /// What the candidates were scored on, e.g. "3 time-blocked folds of the training data".
    pub scored_on: String,
    /// Structures tried.
    pub tried: usize,
    /// Of them, failed or skipped (not scored).
    pub failed: usize,
    /// The best scored structures, best first, and the delivered one where it is not among them.
    pub rows: Vec<SelectionRow>,
    /// How sharply the folds chose (the delivered structure's fold errors, their standard
    /// error, how many structures lie within it), as `identify` prints it.
    pub statement: Option<String>,
}

/// One candidate of [`SelectionSummary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionRow {
    /// One-line structure, e.g. "1 rule(s), s 2, alpha=beta 20, n 5, shared-state, MOESP".
    pub structure: String,
    /// Mean over outputs of its error on each fold, percent (as delivered for the delivered
    /// structure, else the structure's own).
    pub fold_errors_pct: Vec<f64>,
    /// Its mean fold error, percent (as ranked: as delivered, with the trivial model's errors
    /// on the outputs it leaves to it).
    pub mean_pct: f64,
    /// The structure the search delivered.
    pub delivered: bool,
    /// A remark shown beside it: why it was passed over, or that its mean is as delivered.
    pub note: Option<String>,
}

/// One row of the baselines table: a trivial model of one output, scored like the model's free
/// run on the same data and samples, with the model's figures beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineRow {
    /// Dataset name (as in [`MetricRow::dataset`]), e.g. `held-out`.
    pub dataset: String,
    /// Output channel.
    pub output: Signal,
    /// `trivial`, `mean`, `zero` or `linear`.
    pub baseline: String,
    /// What it predicts, e.g. `pitch_cmd 2 samples (0.100 s) later`.
    pub description: String,
    /// VAF of the baseline, %.
    pub vaf_pct: f64,
    /// Fit of the baseline, %.
    pub fit_pct: f64,
    /// RMSE of the baseline in the output's unit.
    pub rmse: f64,
    /// The model's free-run VAF on the same samples, % (`None`: its free run gave none).
    pub model_vaf_pct: Option<f64>,
    /// The model's free-run fit on the same samples, %.
    pub model_fit_pct: Option<f64>,
    /// The baseline does at least as well as the model (by VAF for `trivial` and `linear`,
    /// by fit for `mean` and `zero`).
    pub as_good_as_model: bool,
}

fn check_len(
    what: impl Into<String>,
    reference: &str,
    expected: usize,
    got: usize,
) -> Result<(), ReportError> {
    if expected == got {
        Ok(())
    } else {
        Err(ReportError::LengthMismatch {
            what: what.into(),
            reference: reference.to_string(),
            expected,
            got,
        })
    }
}

impl ReportInput {
    /// Check that the input can be drawn: lengths agree, the sample time is positive, there is
    /// an output, and each rule's order is covered by its singular values. Non-finite values in
    /// series are allowed (they are drawn as gaps).
    pub fn validate(&self) -> Result<(), ReportError> {
        let dt = self.model.sample_time_s;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ReportError::NotPositive {
                what: "the model's sample time".into(),
                value: dt,
            });
        }
        if self.model.outputs.is_empty() {
            return Err(ReportError::NoOutputs);
        }
        for m in &self.memberships {
            let reference = format!("membership x of {}", m.variable);
            for (i, mu) in m.memberships.iter().enumerate() {
                check_len(
                    format!("membership {} of {}", i + 1, m.variable),
                    &reference,
                    m.x.len(),
                    mu.len(),
                )?;
            }
            check_len(
                format!("set labels of {}", m.variable),
                "its fuzzy sets",
                m.memberships.len(),
                m.set_labels.len(),
            )?;
            if !m.centres.is_empty() {
                check_len(
                    format!("centres of {}", m.variable),
                    "its fuzzy sets",
                    m.memberships.len(),
                    m.centres.len(),
                )?;
            }
        }
        for a in &self.activations {
            let reference = format!("time of {}", a.dataset);
            for (i, g) in a.activations.iter().enumerate() {
                check_len(
                    format!("activation {} on {}", i + 1, a.dataset),
                    &reference,
                    a.time_s.len(),
                    g.len(),
                )?;
            }
            check_len(
                format!("rule labels of the activations on {}", a.dataset),
                "its rules",
                a.activations.len(),
                a.rule_labels.len(),
            )?;
        }
        for r in &self.rules {
            if r.order > r.hankel_singular_values.len() {
                return Err(ReportError::OrderBeyondSingularValues {
                    rule: r.label.clone(),
                    order: r.order,
                    available: r.hankel_singular_values.len(),
                });
            }
        }
        for c in &self.comparisons {
            let reference = format!("time of {}", c.name);
            for o in &c.outputs {
                let n = c.time_s.len();
                check_len(
                    format!("measured {} on {}", o.signal.name, c.name),
                    &reference,
                    n,
                    o.measured.len(),
                )?;
                if let Some(p) = &o.one_step {
                    check_len(
                        format!("one-step {} on {}", o.signal.name, c.name),
                        &reference,
                        n,
                        p.len(),
                    )?;
                }
                if let Some(p) = &o.free_run {
                    check_len(
                        format!("free-run {} on {}", o.signal.name, c.name),
                        &reference,
                        n,
                        p.len(),
                    )?;
                }
            }
        }
        Ok(())
    }
}
