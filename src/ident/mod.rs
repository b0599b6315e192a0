//! The pure numeric core: multivariable fuzzy Takagi-Sugeno identification by Fuzzy C-Means
//! antecedents and batch fuzzy OKID/ERA consequents (Silveira Júnior, Costa, Torres,
//! "Multivariable fuzzy identification of unmanned aerial vehicles"; equation numbers refer to
//! it). No tokio, no mavlink, no files, no clock: matrices in, matrices out.
//!
//! # Layout
//! - [`fcm`]: Fuzzy C-Means (eq. 6–10), seeded and deterministic
//! - [`antecedent`]: scheduling variables, normalisation, memberships γ (eq. 2–3)
//! - [`okid`]: batch fuzzy observer Markov parameters (eq. 17–22)
//! - [`markov`]: system Markov parameters from observer ones (eq. 23–24)
//! - [`era`]: fuzzy ERA (eq. 27–40), Hankel singular values for order choice
//! - [`model`]: FuzzyModel / StateSpace, one-step prediction and free-run simulation (eq. 1–5)
//! - [`metrics`]: VAF (eq. 44), fit % (NRMSE), RMSE, DaISy relative error
//! - [`error`]: one error variant per way user data or settings can be wrong
//!
//! # Entry points
//! [`identify`] turns a [`Dataset`] and the names of its input and output channels into a
//! [`FuzzyModel`]; [`validate`] evaluates a model on a dataset (one-step and free-run metrics
//! and the predictions themselves).

pub mod antecedent;
pub mod auto;
pub mod decoupled;
pub mod era;
pub mod error;
pub mod fcm;
pub mod fir;
pub mod gk;
pub mod initial;
pub mod markov;
pub mod metrics;
pub mod model;
pub mod okid;
pub mod pfcm;
pub mod refine;
pub mod scale;
pub mod serde_rowmajor;
pub mod stability;
pub mod subspace;
pub mod tracking;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

pub use antecedent::{Antecedent, AntecedentStructure, Clustering};
pub use error::{IdentError, Result};
pub use fcm::FcmSettings;
pub use metrics::OutputMetrics;
pub use model::{FuzzyModel, IoData, Rule, SimulationMode, StateSpace, TrainingSummary};

use crate::data::Dataset;

/// Which variables form the antecedent and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AntecedentSpec {
    /// Structure: per-variable (paper), joint, or linear (single rule).
    pub structure: AntecedentStructure,
    /// The antecedent vectors z^j as channel names (inputs or outputs). Empty means: one joint
    /// vector of all outputs (the default).
    pub groups: Vec<Vec<String>>,
    /// z-score the antecedent variables before clustering (default true). Without it FCM sees
    /// raw values, so variables with larger spread dominate the distances.
    #[serde(default = "yes")]
    pub normalise: bool,
    /// Clustering that builds the fuzzy sets: the paper's FCM (default) or Gustafson–Kessel.
    #[serde(default)]
    pub clustering: Clustering,
}

fn yes() -> bool {
    true
}

impl Default for AntecedentSpec {
    fn default() -> Self {
        Self {
            structure: AntecedentStructure::Joint,
            groups: Vec::new(),
            normalise: true,
            clustering: Clustering::Fcm,
        }
    }
}

/// How the state-space matrices of a linear model are found: OKID/ERA (the paper's method)
/// or a subspace method ([`subspace`]; block rows i = α). Fuzzy models use it for the linear
/// start of their refinement ([`refine::RefineStart::Linear`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Observer/Kalman filter identification and the eigensystem realization algorithm.
    #[default]
    Okid,
    /// N4SID (unweighted oblique projection).
    N4sid,
    /// PO-MOESP.
    Moesp,
    /// Canonical variate analysis weighting.
    Cva,
    /// A kernel-regularised impulse response of α + β taps ([`fir`]; linear only).
    Fir,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 5] = [
        Method::Okid,
        Method::N4sid,
        Method::Moesp,
        Method::Cva,
        Method::Fir,
    ];

    /// `okid`, `n4sid`, `moesp`, `cva` or `fir`.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Okid => "okid",
            Method::N4sid => "n4sid",
            Method::Moesp => "moesp",
            Method::Cva => "cva",
            Method::Fir => "fir",
        }
    }

    /// The subspace method, `None` for OKID/ERA and the impulse response.
    pub fn subspace(self) -> Option<subspace::SubspaceMethod> {
        match self {
            Method::Okid | Method::Fir => None,
            Method::N4sid => Some(subspace::SubspaceMethod::N4sid),
            Method::Moesp => Some(subspace::SubspaceMethod::Moesp),
            Method::Cva => Some(subspace::SubspaceMethod::Cva),
        }
    }

    fn is_okid(&self) -> bool {
        *self == Method::Okid
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("unknown method {s:?} (okid, n4sid, moesp, cva or fir)"))
    }
}

/// Settings of [`identify`]. Defaults: 2 rules, η = 1.25, ξ = 0.001, 300 FCM iterations, seed 0,
/// s = 1, α = β = 5, order chosen automatically, joint antecedent on the outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentifySettings {
    /// Number of rules R = FCM clusters c (≥ 2; ignored by the linear structure).
    pub rules: usize,
    /// FCM fuzziness η (> 1).
    pub fuzziness: f64,
    /// FCM tolerance ξ (eq. 9–10).
    pub tolerance: f64,
    /// FCM iteration cap.
    pub max_iterations: usize,
    /// FCM initialisation seed.
    pub seed: u64,
    /// Number of observer Markov parameters s (≥ 1).
    pub s: usize,
    /// Hankel block rows α (≥ 1).
    pub alpha: usize,
    /// Hankel block columns β (≥ 1).
    pub beta: usize,
    /// Model order n; `None` chooses it from the Hankel singular values (largest gap).
    pub order: Option<usize>,
    /// Antecedent variables and structure.
    pub antecedent: AntecedentSpec,
    /// How free-run simulation blends the rules.
    pub simulation: SimulationMode,
    /// Rank-deficient OKID regressor: reject (strict, default) or minimum-norm solution.
    #[serde(default)]
    pub least_squares: okid::LeastSquares,
    /// Realize all rules in one common state basis ([`era::era_common_basis`]) instead of one
    /// ERA per rule (eq. 27–40).
    #[serde(default)]
    pub common_basis: bool,
    /// Output-error refinement of the consequents and the initial state after ERA
    /// ([`refine::refine`]; shared-state simulation); `None` is the paper's method.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<refine::RefineSettings>,
    /// Locally weighted least squares per rule with this dimensionless ridge
    /// ([`okid::local_observer_markov_parameters`]) instead of the paper's global least squares
    /// (eq. 21–22, `None`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub local_ridge: Option<f64>,
    /// How a linear model's matrices are found (OKID/ERA or a subspace method with α block
    /// rows); the linear start of a fuzzy refinement uses it too.
    #[serde(default, skip_serializing_if = "Method::is_okid")]
    pub method: Method,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self {
            rules: 2,
            fuzziness: 1.25,
            tolerance: 1e-3,
            max_iterations: 300,
            seed: 0,
            s: 1,
            alpha: 5,
            beta: 5,
            order: None,
            antecedent: AntecedentSpec::default(),
            simulation: SimulationMode::default(),
            least_squares: okid::LeastSquares::Strict,
            common_basis: false,
            refine: None,
            local_ridge: None,
            method: Method::Okid,
        }
    }
}

impl IdentifySettings {
    /// Number of rules actually used (1 for the linear structure).
    pub fn rule_count(&self) -> usize {
        if self.antecedent.structure == AntecedentStructure::Linear {
            1
        } else {
            self.rules
        }
    }

    /// FCM settings derived from these.
    pub fn fcm(&self) -> FcmSettings {
        FcmSettings {
            clusters: self.rules,
            fuzziness: self.fuzziness,
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
            seed: self.seed,
        }
    }

    /// Check the settings that do not depend on data.
    pub fn validate(&self) -> Result<()> {
        if self.antecedent.structure != AntecedentStructure::Linear {
            self.fcm().validate()?;
        }
        if self.s == 0 {
            return Err(IdentError::InvalidSetting(
                "s (observer Markov parameters) must be at least 1".into(),
            ));
        }
        if self.alpha == 0 || self.beta == 0 {
            return Err(IdentError::InvalidSetting(
                "alpha and beta (Hankel block rows and columns) must be at least 1".into(),
            ));
        }
        if self.order == Some(0) {
            return Err(IdentError::InvalidSetting(
                "model order n must be at least 1".into(),
            ));
        }
        if self.method == Method::Fir && (self.rule_count() != 1 || self.refine.is_some()) {
            return Err(IdentError::InvalidSetting(
                "the fir method gives a linear impulse-response model: use it with one rule \
                 and without refinement (or choose okid, n4sid, moesp or cva)"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// The antecedent of `settings` fitted on inputs `u` and outputs `y` (n samples).
fn fit_antecedent_of(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    n: usize,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<Antecedent> {
    // Antecedent.
    let groups: Vec<Vec<String>> = if settings.antecedent.groups.is_empty() {
        vec![outputs.iter().map(|s| s.to_string()).collect()]
    } else {
        settings.antecedent.groups.clone()
    };
    let channel_of = |name: &str| -> Result<DMatrix<f64>> {
        match model::resolve_variable(name, inputs, outputs) {
            Some(model::VariableSource::Input(i)) => Ok(u.columns(i, 1).into_owned()),
            Some(model::VariableSource::Output(i)) => Ok(y.columns(i, 1).into_owned()),
            Some(src @ model::VariableSource::Difference(..)) => {
                let mut col = DMatrix::zeros(n, 1);
                let (mut uk, mut yk) = (vec![0.0; u.ncols()], vec![0.0; y.ncols()]);
                for k in 0..n {
                    uk.iter_mut()
                        .zip(u.row(k).iter())
                        .for_each(|(a, b)| *a = *b);
                    yk.iter_mut()
                        .zip(y.row(k).iter())
                        .for_each(|(a, b)| *a = *b);
                    col[(k, 0)] = src.value(&uk, &yk);
                }
                Ok(col)
            }
            None => Err(IdentError::UnknownChannel {
                name: name.to_string(),
                role: "the antecedent (it must be an input, an output, or `a-b` of two of them, \
                       e.g. a tracking error yaw_cmd-yaw)"
                    .into(),
                available: inputs
                    .iter()
                    .chain(outputs)
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    };
    Ok(match settings.antecedent.structure {
        AntecedentStructure::Linear => Antecedent::linear(),
        structure => {
            if structure == AntecedentStructure::Joint && groups.len() != 1 {
                return Err(IdentError::InvalidSetting(
                    "a joint antecedent takes one list of variables".into(),
                ));
            }
            let mut mats = Vec::with_capacity(groups.len());
            for g in &groups {
                if g.is_empty() {
                    return Err(IdentError::InvalidSetting(
                        "an antecedent group is empty".into(),
                    ));
                }
                let mut mat = DMatrix::zeros(n, g.len());
                for (j, name) in g.iter().enumerate() {
                    mat.column_mut(j).copy_from(&channel_of(name)?.column(0));
                }
                mats.push(mat);
            }
            Antecedent::fit(
                structure,
                &mats,
                &groups,
                &settings.fcm(),
                settings.antecedent.normalise,
                settings.antecedent.clustering,
            )?
        }
    })
}

/// The pseudo-input channel `1`: a column of ones, for any dataset that has no channel of that
/// name. Listed among a model's inputs it gives every rule's consequent an affine term
/// (x_{k+1} = A x_k + B u_k + b, y_k = C x_k + D u_k + d, with b and d the columns of B and D
/// for this input): the usual Takagi–Sugeno form, which the paper's eq. 43 leaves out. Without
/// it every local model passes through the origin, and a nonlinearity away from it is only
/// reached by blending. `mavid identify --affine` adds it.
pub const AFFINE_INPUT: &str = "1";

/// The largest magnitude a data value may have: squares and sums of products of values up
/// to 10¹⁰⁰ over millions of samples stay far from overflow (10³⁰⁸); beyond it they need not.
pub const MAX_MAGNITUDE: f64 = 1e100;

/// Columns of `data` named `names`, as an N × names.len() matrix; errors on unknown names
/// (listing the channels that exist), on non-finite values and on values beyond
/// ±[`MAX_MAGNITUDE`]. Among inputs (`role` starting
/// with `input`), [`AFFINE_INPUT`] is a column of ones when `data` has no channel of that name.
pub fn select_columns(data: &Dataset, names: &[&str], role: &str) -> Result<DMatrix<f64>> {
    let mut idx = Vec::with_capacity(names.len());
    for name in names {
        match data.index_of(name) {
            Some(i) => idx.push(Some(i)),
            None if *name == AFFINE_INPUT && role.starts_with("input") => idx.push(None),
            None => {
                return Err(IdentError::UnknownChannel {
                    name: (*name).to_string(),
                    role: role.to_string(),
                    available: data.channel_names().join(", "),
                })
            }
        }
    }
    let n = data.len();
    let mut out = DMatrix::zeros(n, idx.len());
    for (j, c) in idx.iter().enumerate() {
        let Some(c) = *c else {
            out.column_mut(j).fill(1.0);
            continue;
        };
        let src = data.values.column(c);
        if let Some(k) = first_non_finite(src.as_slice()) {
            return Err(IdentError::NonFinite {
                channel: names[j].to_string(),
                sample: k,
                value: format!("{}", src[k]),
            });
        }
        if let Some(k) = src.iter().position(|x| x.abs() > MAX_MAGNITUDE) {
            return Err(IdentError::TooLarge {
                channel: names[j].to_string(),
                sample: k,
                value: format!("{:e}", src[k]),
                limit: MAX_MAGNITUDE,
            });
        }
        out.column_mut(j).copy_from(&src);
    }
    Ok(out)
}

/// The index of the first NaN or infinity in `v`. Blocks are checked whole (which
/// vectorises) and searched only when one fails.
pub(crate) fn first_non_finite(v: &[f64]) -> Option<usize> {
    const CHECKED: usize = 256;
    v.chunks(CHECKED).enumerate().find_map(|(b, c)| {
        if c.iter().fold(true, |ok, x| ok & x.is_finite()) {
            None
        } else {
            c.iter()
                .position(|x| !x.is_finite())
                .map(|i| b * CHECKED + i)
        }
    })
}

fn check_varies(m: &DMatrix<f64>, names: &[&str], role: &str) -> Result<()> {
    for (j, name) in names.iter().enumerate() {
        if role == "input" && *name == AFFINE_INPUT {
            continue;
        }
        let col = m.column(j);
        let first = col[0];
        if col.iter().all(|v| *v == first) {
            return Err(IdentError::ConstantChannel {
                channel: (*name).to_string(),
                value: first,
                context: "the training data".into(),
                why: format!(
                    "a constant {role} carries no information about the dynamics{}",
                    if role == "output" {
                        " (its VAF is undefined)"
                    } else {
                        " (`identify --auto` leaves such an input out, and gives the output \
                         whose setpoint it is the trivial model)"
                    }
                ),
            });
        }
    }
    Ok(())
}

/// Identify a fuzzy TS model (the paper's whole method): FCM antecedent (eq. 6–10, 2–3), batch
/// fuzzy OKID (eq. 17–22), system Markov parameters (eq. 23–24) and ERA per rule (eq. 25–40).
///
/// `inputs` and `outputs` name channels of `data`. The training summary holds the one-step and
/// free-run metrics on the training data itself.
pub fn identify(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<FuzzyModel> {
    identify_with_antecedent(data, inputs, outputs, settings, None)
}

/// [`identify`] without the training summary's one-step and free-run metrics (left empty), for
/// a caller that evaluates the model on its training data itself (`job::identify`): two
/// predictions over all the training data fewer.
pub fn identify_unsummarised(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<FuzzyModel> {
    let prepared = prepare(data, inputs, outputs, settings, None)?;
    realize(&prepared, data, inputs, outputs, settings, false)
}

/// [`identify_unsummarised`], also returning the one-rule OKID normal equations on the same
/// data where a several-rule identification holds them ([`okid::OkidResult::pooled`]), for
/// [`identify_unsummarised_pooled`].
pub fn identify_unsummarised_pooling(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<(FuzzyModel, Option<Box<okid::PooledNormalEquations>>)> {
    let mut prepared = prepare_from(data, inputs, outputs, settings, None, Pooling::Keep)?;
    let pooled = prepared.okid.pooled.take();
    Ok((
        realize(&prepared, data, inputs, outputs, settings, false)?,
        pooled,
    ))
}

/// [`identify_unsummarised`] of one-rule `settings` whose OKID least squares is solved from
/// `pooled`, the normal equations [`identify_unsummarised_pooling`] returned for the same
/// data, inputs, outputs and s (the same model to rounding, without another pass over the
/// data).
pub fn identify_unsummarised_pooled(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
    pooled: &okid::PooledNormalEquations,
) -> Result<FuzzyModel> {
    let prepared = prepare_from(data, inputs, outputs, settings, None, Pooling::From(pooled))?;
    realize(&prepared, data, inputs, outputs, settings, false)
}

/// The antecedent [`identify`] would fit on `data` with `settings` (FCM or Gustafson–Kessel on
/// the antecedent variables). Fitting it once and passing it to [`identify_with_antecedent`]
/// saves the clustering when many structures share it (`--auto`).
pub fn fit_antecedent(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<Antecedent> {
    settings.validate()?;
    let u = select_columns(data, inputs, "inputs")?;
    let y = select_columns(data, outputs, "outputs")?;
    fit_antecedent_of(&u, &y, data.len(), inputs, outputs, settings)
}

/// [`identify`] with an antecedent fitted beforehand ([`fit_antecedent`] on the same data and
/// antecedent settings); `None` fits it here.
pub fn identify_with_antecedent(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
    antecedent: Option<&Antecedent>,
) -> Result<FuzzyModel> {
    let prepared = prepare(data, inputs, outputs, settings, antecedent)?;
    realize(&prepared, data, inputs, outputs, settings, true)
}

/// An identification up to the OKID least squares (antecedent, activations, observer Markov
/// parameters): what every order, Hankel size and blending with the same data, rules,
/// antecedent, s and least squares share. [`realize`] finishes it; `--auto` prepares once per
/// such group instead of once per candidate.
pub struct Prepared {
    io: IoData,
    /// The channel scales ERA works in ([`scale`]; all ones: the signals as measured).
    scales: scale::ChannelScales,
    skeleton: FuzzyModel,
    okid: okid::OkidResult,
    /// The subspace decompositions of a linear subspace identification (block rows α; one per
    /// method, all from one LQ factor).
    subspace: Vec<subspace::SubspaceDecomposition>,
}

impl Prepared {
    /// Add the decompositions of `methods` (of the same data and block rows) to a prepared
    /// subspace identification, from the LQ factor it has (only the weighted SVD is computed
    /// again), so that [`realize`] with any of them finds its decomposition. A method whose
    /// decomposition fails is left out ([`realize`] then reports the error); without a
    /// decomposition nothing is added.
    pub fn add_subspace_methods(&mut self, methods: &[subspace::SubspaceMethod]) {
        let Some(first) = self.subspace.first() else {
            return;
        };
        let mut added = Vec::new();
        for &m in methods {
            if self.subspace.iter().all(|d| d.method() != m)
                && added
                    .iter()
                    .all(|d: &subspace::SubspaceDecomposition| d.method() != m)
            {
                if let Ok(d) = first.with_method(m) {
                    added.push(d);
                }
            }
        }
        self.subspace.extend(added);
    }
}

/// The shared part of [`identify_with_antecedent`]: checks, antecedent (`None`: fitted here),
/// activations and the OKID solve with `settings` (its order, α, β and blending are not used).
pub fn prepare(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
    antecedent: Option<&Antecedent>,
) -> Result<Prepared> {
    prepare_from(data, inputs, outputs, settings, antecedent, Pooling::Off)
}

/// What [`prepare_from`] does with the one-rule OKID normal equations
/// ([`okid::PooledNormalEquations`]).
enum Pooling<'a> {
    Off,
    /// Keep them in the OKID result of a several-rule identification.
    Keep,
    /// Solve a one-rule identification's OKID from them.
    From(&'a okid::PooledNormalEquations),
}

/// [`prepare`] with `pooling`.
fn prepare_from(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
    antecedent: Option<&Antecedent>,
    pooling: Pooling<'_>,
) -> Result<Prepared> {
    settings.validate()?;
    if inputs.is_empty() || outputs.is_empty() {
        return Err(IdentError::InvalidSetting(
            "at least one input and one output channel are needed".into(),
        ));
    }
    if !(data.sample_time > 0.0 && data.sample_time.is_finite()) {
        return Err(IdentError::InvalidSetting(format!(
            "the sample time must be positive (got {})",
            data.sample_time
        )));
    }
    let u = select_columns(data, inputs, "inputs")?;
    let y = select_columns(data, outputs, "outputs")?;
    let (n, r, m) = (data.len(), inputs.len(), outputs.len());
    let rules = settings.rule_count();
    check_sample_count(n, r, m, rules, settings)?;
    check_varies(&u, inputs, "input")?;
    check_varies(&y, outputs, "output")?;

    let antecedent = match antecedent {
        Some(pre) => {
            if pre.rules != rules
                || (pre.structure == AntecedentStructure::Linear)
                    != (settings.antecedent.structure == AntecedentStructure::Linear)
            {
                return Err(IdentError::InvalidSetting(format!(
                    "the pre-fitted antecedent has {} rule(s) ({:?}); the settings ask for {rules}",
                    pre.rules, pre.structure
                )));
            }
            pre.clone()
        }
        None => fit_antecedent_of(&u, &y, n, inputs, outputs, settings)?,
    };
    let io = IoData { u, y };
    let mut model = FuzzyModel {
        schema_version: model::SCHEMA_VERSION,
        sample_time: data.sample_time,
        inputs: channels(data, inputs),
        outputs: channels(data, outputs),
        antecedent,
        rules: Vec::new(),
        order: 0,
        order_auto: settings.order.is_none(),
        simulation: settings.simulation,
        settings: settings.clone(),
        training: TrainingSummary {
            samples: n,
            ..TrainingSummary::default()
        },
        initial_state: Vec::new(),
        tracking: None,
    };
    model.training.fcm_iterations = model
        .antecedent
        .groups
        .iter()
        .map(|g| g.iterations)
        .collect();
    let gamma = model.activations(&io)?;
    let ok = match (settings.local_ridge, pooling) {
        (Some(ridge), _) if rules > 1 => {
            okid::local_observer_markov_parameters(&io.u, &io.y, &gamma, settings.s, ridge)?
        }
        (_, Pooling::From(p)) if rules == 1 => okid::observer_markov_parameters_pooled(
            &io.u,
            &io.y,
            settings.s,
            settings.least_squares,
            p,
        )?,
        (_, pooling) => okid::observer_markov_parameters_keeping(
            &io.u,
            &io.y,
            &gamma,
            settings.s,
            settings.least_squares,
            matches!(pooling, Pooling::Keep),
        )?,
    };
    let subspace = match (rules, settings.method.subspace()) {
        (1, Some(method)) => vec![subspace::decompose_with_offsets(
            &io.u,
            &io.y,
            method,
            settings.alpha,
            &offset_columns(&model),
        )?],
        _ => Vec::new(),
    };
    Ok(Prepared {
        scales: scale::ChannelScales::where_needed(&io.u, &io.y),
        io,
        skeleton: model,
        okid: ok,
        subspace,
    })
}

/// Enough samples for the OKID regression and for α + β Markov parameters.
fn check_sample_count(
    n: usize,
    r: usize,
    m: usize,
    rules: usize,
    settings: &IdentifySettings,
) -> Result<()> {
    let needed = okid::min_samples(r, m, settings.s, rules).max(settings.alpha + settings.beta);
    if n < needed {
        return Err(IdentError::TooFewSamples {
            what: format!(
                "identification with s = {}, {rules} rule(s), {r} input(s), {m} output(s) ({} unknowns per output)",
                settings.s,
                rules * okid::regressor_len(r, m, settings.s)
            ),
            needed,
            got: n,
        });
    }
    Ok(())
}

/// Finish a [`prepare`]d identification with `settings` (which must agree with the prepared
/// ones in everything but order, α, β, blending, common basis and refinement): system Markov
/// parameters, Hankel singular values, order, ERA, the optional refinement, and — with
/// `summarise` — the training metrics (`--auto` skips them for candidates it only scores).
pub fn realize(
    prepared: &Prepared,
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
    summarise: bool,
) -> Result<FuzzyModel> {
    settings.validate()?;
    let io = &prepared.io;
    let ok = &prepared.okid;
    let (n, r, m) = (io.u.nrows(), io.u.ncols(), io.y.ncols());
    let rules = settings.rule_count();
    check_prepared(prepared, settings, rules)?;
    check_sample_count(n, r, m, rules, settings)?;
    let mut model = prepared.skeleton.clone();
    model.order_auto = settings.order.is_none();
    model.simulation = settings.simulation;
    model.settings = settings.clone();
    let from_linear = rules > 1
        && settings
            .refine
            .as_ref()
            .is_some_and(|rs| rs.start == refine::RefineStart::Linear);
    let (order, realized) = match (rules, settings.method.subspace()) {
        (1, Some(method)) => {
            // The rule's observer Markov parameters (its one-step predictor) come from OKID;
            // its matrices from the subspace method (the ERA of order 1 is only a placeholder).
            let placeholder = IdentifySettings {
                order: Some(1),
                ..settings.clone()
            };
            let (_, mut realized) = realize_rules(ok, &prepared.scales, r, m, &placeholder)?;
            let order = realize_subspace(prepared, settings, method, &mut realized[0], &mut model)?;
            (order, realized)
        }
        (1, None) if settings.method == Method::Fir => {
            // The observer Markov parameters come from OKID (the one-step predictor), the
            // matrices from the impulse response (the ERA of order 1 is only a placeholder).
            let placeholder = IdentifySettings {
                order: Some(1),
                ..settings.clone()
            };
            let (_, mut realized) = realize_rules(ok, &prepared.scales, r, m, &placeholder)?;
            // L taps: n / r + 1 for a given order n (the shift register holds L − 1 past
            // values of every input), else α + β.
            let taps = match settings.order {
                Some(n) if n % r == 0 => n / r + 1,
                Some(n) => {
                    return Err(IdentError::InvalidSetting(format!(
                        "the fir model's order is r · (taps − 1): a multiple of the {r} input(s), \
                         not {n}"
                    )))
                }
                None => settings.alpha + settings.beta,
            };
            let response = fir::estimate(&io.u, &io.y, taps)?;
            let rule = &mut realized[0];
            rule.state_space = fir::state_space(&response.taps)?;
            rule.hankel_rank = rule.state_space.a.nrows();
            // The inputs before the record are taken as its first ones (at rest).
            model.initial_state = {
                let first: Vec<f64> = io.u.row(0).iter().copied().collect();
                fir::steady_state(&response.taps, &first)
            };
            (rule.hankel_rank, realized)
        }
        (_, _) if from_linear => {
            // Every rule's matrices are replaced by the linear model's below
            // (`start_from_linear`), which has its own order: ERA gives placeholders of order 1
            // (its Hankel rank must not limit an order the linear start has).
            let placeholder = IdentifySettings {
                order: Some(1),
                ..settings.clone()
            };
            let (_, realized) = realize_rules(ok, &prepared.scales, r, m, &placeholder)?;
            (0, realized)
        }
        _ => realize_rules(ok, &prepared.scales, r, m, settings)?,
    };
    model.rules.extend(realized);
    model.order = order;
    model.training.regression_rows = ok.rows;
    model.training.unknowns_per_output = ok.unknowns;
    model.training.rcond = ok.rcond;
    model.training.refined = ok.refined;
    model.training.residual_rms = ok.residual_rms;
    if let Some(rs) = &settings.refine {
        if from_linear {
            start_from_linear(&mut model, data, inputs, outputs, settings)?;
        }
        let (refined, summary) = refine::refine(&model, io, rs)?;
        model = refined;
        model.training.refinement = Some(summary);
    }
    if summarise {
        summarise_training(&mut model, io)?;
    }
    Ok(model)
}

/// Replace a linear rule's OKID/ERA matrices by the subspace model of the same data (block rows
/// α; the order given, else the largest gap of the subspace singular values), and take its
/// initial state; the observer Markov parameters stay (the one-step predictor). The order.
fn realize_subspace(
    prepared: &Prepared,
    settings: &IdentifySettings,
    method: subspace::SubspaceMethod,
    rule: &mut Rule,
    model: &mut FuzzyModel,
) -> Result<usize> {
    let fresh;
    let rows = |d: &&subspace::SubspaceDecomposition| d.block_rows() == settings.alpha;
    let dec = match prepared
        .subspace
        .iter()
        .filter(rows)
        .find(|d| d.method() == method)
    {
        Some(d) => d,
        None => {
            // Another method's decomposition of the same block rows has the LQ factor.
            fresh = match prepared.subspace.iter().find(rows) {
                Some(d) => d.with_method(method)?,
                None => subspace::decompose_with_offsets(
                    &prepared.io.u,
                    &prepared.io.y,
                    method,
                    settings.alpha,
                    &offset_columns(&prepared.skeleton),
                )?,
            };
            &fresh
        }
    };
    let sv = dec.singular_values().to_vec();
    let max = dec.max_order();
    let order = match settings.order {
        Some(n) => n,
        None => era::choose_order(std::slice::from_ref(&sv), &[max], max),
    };
    let (ss, x0) = dec.realize_with_initial_state(order)?;
    rule.state_space = ss;
    rule.hankel_singular_values = sv;
    rule.hankel_rank = max;
    model.initial_state = x0.iter().copied().collect();
    Ok(order)
}

/// Refuse settings that disagree with the prepared identification in the rules, s, the local
/// ridge or the least-squares solver.
fn check_prepared(prepared: &Prepared, settings: &IdentifySettings, rules: usize) -> Result<()> {
    let was = &prepared.skeleton.settings;
    if rules != prepared.skeleton.antecedent.rules
        || settings.s != was.s
        || settings.local_ridge != was.local_ridge
        || settings.least_squares != was.least_squares
    {
        return Err(IdentError::InvalidSetting(format!(
            "the prepared identification has {} rule(s), s = {}, local ridge {:?}; the settings \
             ask for {rules} rule(s), s = {}, local ridge {:?} (prepare again)",
            prepared.skeleton.antecedent.rules,
            was.s,
            was.local_ridge,
            settings.s,
            settings.local_ridge
        )));
    }
    Ok(())
}

/// Every rule's system Markov parameters, Hankel singular values and numerical rank, the order
/// (given, or chosen from the singular values) and the ERA realizations (one basis per rule or
/// a common one): (order, rules).
fn realize_rules(
    ok: &okid::OkidResult,
    scales: &scale::ChannelScales,
    r: usize,
    m: usize,
    settings: &IdentifySettings,
) -> Result<(usize, Vec<Rule>)> {
    let count = settings.alpha + settings.beta;
    let rules = ok.theta.len();
    let mut markovs = Vec::with_capacity(rules);
    let mut svs = Vec::with_capacity(rules);
    let mut ranks = Vec::with_capacity(rules);
    for th in &ok.theta {
        // ERA works on the Markov parameters of the scaled signals ([`scale`]).
        let mut mk = markov::system_markov_parameters(th, r, settings.s, count)?;
        if !scales.is_unit() {
            mk.iter_mut().for_each(|m| *m = scales.scaled_markov(m));
        }
        let sv = era::hankel_singular_values(&mk, settings.alpha, settings.beta)?;
        ranks.push(era::numerical_rank(
            &sv,
            settings.alpha * m,
            settings.beta * r,
        ));
        svs.push(sv);
        markovs.push(mk);
    }
    let max_order = (settings.alpha * m).min(settings.beta * r);
    let order = match settings.order {
        Some(n) => n,
        None => era::choose_order(&svs, &ranks, max_order),
    };
    let reals: Vec<era::Realization> = if settings.common_basis {
        era::era_common_basis(&markovs, settings.alpha, settings.beta, order)?
    } else {
        markovs
            .iter()
            .enumerate()
            .map(|(i, mk)| era::era(mk, settings.alpha, settings.beta, order, i))
            .collect::<Result<_>>()?
    };
    let mut out = Vec::with_capacity(rules);
    for ((real, th), sv) in reals.into_iter().zip(&ok.theta).zip(&svs) {
        let real = era::Realization {
            singular_values: sv.clone(),
            ..real
        };
        out.push(Rule {
            state_space: scales.unscale(real.state_space),
            observer_markov: th.clone(),
            hankel_singular_values: real.singular_values,
            hankel_rank: real.rank,
        });
    }
    Ok((order, out))
}

/// Put every rule of `model` at the refined linear model of the same settings (s, α, β,
/// method and order; the linear identification's own order where none is given), and take its
/// order and initial state: the start of [`refine::RefineStart::Linear`].
fn start_from_linear(
    model: &mut FuzzyModel,
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    settings: &IdentifySettings,
) -> Result<()> {
    let mut lin = settings.clone();
    lin.antecedent.structure = AntecedentStructure::Linear;
    let linear = identify_unsummarised(data, inputs, outputs, &lin)?;
    for rule in &mut model.rules {
        rule.state_space = linear.rules[0].state_space.clone();
    }
    model.order = linear.order;
    model.initial_state = linear.initial_state.clone();
    Ok(())
}

/// Record the stability of the blended model on the training data `data`
/// (`training.blended`, [`stability::blended_stability`]; nothing for one rule). Not part of
/// [`identify`] because the Lyapunov search can take a noticeable fraction of a second and
/// `--auto` identifies hundreds of candidates: call it on the model you keep.
pub fn annotate_stability(model: &mut FuzzyModel, data: &Dataset) -> Result<()> {
    model.training.blended = if model.rules.len() > 1 {
        // Activations depend on each sample alone (measured outputs): about 2000 evenly spaced
        // samples are enough for the frozen-time check.
        let io = model.core_io_data(data)?;
        let step = (io.u.nrows() / 2000).max(1);
        let rows: Vec<usize> = (0..io.u.nrows()).step_by(step).collect();
        let sub = IoData {
            u: io.u.select_rows(rows.iter()),
            y: io.y.select_rows(rows.iter()),
        };
        let gamma = model.activations(&sub)?;
        stability::blended_stability(model, &gamma).map(|mut b| {
            b.at_sample *= step;
            b
        })
    } else {
        None
    };
    Ok(())
}

/// Fill the training summary's one-step and free-run metrics of `model` on its training data
/// (the free run from the estimated initial state, when there is one).
pub(crate) fn summarise_training(model: &mut FuzzyModel, io: &IoData) -> Result<()> {
    let v = evaluate(model, io)?;
    model.training.one_step = v.one_step;
    model.training.free_run = v.free_run;
    model.training.samples = io.u.nrows();
    if !model.initial_state.is_empty() {
        // The training data starts in the estimated state, not at rest.
        let sim = model.simulate_from_training_start(&io.u)?;
        model.training.free_run = metrics_of(model, &io.y, &sim, model.s())?;
    }
    Ok(())
}

/// The input columns of `model` that are the affine pseudo-input [`AFFINE_INPUT`].
fn offset_columns(model: &FuzzyModel) -> Vec<usize> {
    model
        .inputs
        .iter()
        .enumerate()
        .filter(|(_, c)| c.name == AFFINE_INPUT)
        .map(|(i, _)| i)
        .collect()
}

fn channels(data: &Dataset, names: &[&str]) -> Vec<crate::data::Channel> {
    names
        .iter()
        .map(|n| {
            data.index_of(n)
                .map(|i| data.channels[i].clone())
                .unwrap_or(crate::data::Channel {
                    name: (*n).to_string(),
                    unit: String::new(),
                })
        })
        .collect()
}

/// Result of [`validate`]: metrics per output and the predictions behind them.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// Metrics of the one-step prediction (eq. 19) per output.
    pub one_step: Vec<OutputMetrics>,
    /// Metrics of the free-run simulation (eq. 5) per output; empty when it diverged.
    pub free_run: Vec<OutputMetrics>,
    /// Why free-run metrics are missing, if they are.
    pub free_run_error: Option<String>,
    /// First sample included in the metrics (= s: the one-step predictor needs s past samples).
    pub first_sample: usize,
    /// Measured outputs (N × m).
    pub measured: DMatrix<f64>,
    /// One-step predictions (N × m; rows < s are NaN).
    pub one_step_prediction: DMatrix<f64>,
    /// Free-run predictions (N × m), if the simulation stayed finite. With the initial state
    /// estimated ([`initial::InitialState::Estimate`], fitted from sample s on) rows < s are
    /// NaN.
    pub free_run_prediction: Option<DMatrix<f64>>,
}

/// Validate `model` on `data`: one-step prediction and free-run simulation with metrics per
/// output over samples k ≥ s (the same samples for both, so the numbers are comparable).
pub fn validate(model: &FuzzyModel, data: &Dataset) -> Result<Validation> {
    let io = model.io_data(data)?;
    evaluate(model, &io)
}

/// [`validate`] on already selected inputs/outputs.
pub fn evaluate(model: &FuzzyModel, io: &IoData) -> Result<Validation> {
    evaluate_with(model, io, initial::InitialState::Zero)
}

/// [`evaluate`] with the free run started from the initial state `x0`
/// ([`initial::InitialState`]: estimated on the first samples of `io`, zero, or the model's
/// training initial state); the one-step prediction is the same. An estimate that fails because
/// the model diverges is reported as the free-run error, like a diverging free run.
pub fn evaluate_with(
    model: &FuzzyModel,
    io: &IoData,
    x0: initial::InitialState,
) -> Result<Validation> {
    evaluate_parts(model, io, x0, true)
}

/// [`evaluate_with`] without the one-step prediction: `one_step` is empty and
/// `one_step_prediction` has no rows. For a comparison that scores only the free run.
pub fn evaluate_free_run(
    model: &FuzzyModel,
    io: &IoData,
    x0: initial::InitialState,
) -> Result<Validation> {
    evaluate_parts(model, io, x0, false)
}

fn evaluate_parts(
    model: &FuzzyModel,
    io: &IoData,
    x0: initial::InitialState,
    one_step: bool,
) -> Result<Validation> {
    let Some(t) = model.tracking.as_ref().filter(|t| !t.is_identity()) else {
        return evaluate_core(model, io, x0, one_step);
    };
    check_io_shape(model, io)?;
    let mut v = evaluate_core(model, &t.core_io(io), x0, one_step)?;
    let s = v.first_sample;
    if one_step {
        v.one_step_prediction = t.measured_from_core(&io.u, &v.one_step_prediction);
        v.one_step = metrics_of(model, &io.y, &v.one_step_prediction, s)?;
    }
    if let Some(p) = v.free_run_prediction.take() {
        let p = t.measured_from_core(&io.u, &p);
        if v.free_run_error.is_none() {
            match metrics_of(model, &io.y, &p, s) {
                Ok(m) => v.free_run = m,
                Err(e) => {
                    v.free_run.clear();
                    v.free_run_error = Some(e.to_string());
                }
            }
        }
        v.free_run_prediction = Some(p);
    }
    v.measured = io.y.clone();
    Ok(v)
}

/// Inputs and outputs of `io` match the model's counts.
fn check_io_shape(model: &FuzzyModel, io: &IoData) -> Result<()> {
    let n = io.u.nrows();
    if io.u.ncols() != model.r() || io.y.ncols() != model.m() || io.y.nrows() != n {
        return Err(IdentError::DimensionMismatch(format!(
            "the model has {} inputs and {} outputs, the data {} and {}",
            model.r(),
            model.m(),
            io.u.ncols(),
            io.y.ncols()
        )));
    }
    Ok(())
}

/// [`evaluate_with`] on the state-space core's own signals (no tracking transform).
fn evaluate_core(
    model: &FuzzyModel,
    io: &IoData,
    x0: initial::InitialState,
    with_one_step: bool,
) -> Result<Validation> {
    let s = model.s();
    let n = io.u.nrows();
    if n < s + 2 {
        return Err(IdentError::TooFewSamples {
            what: format!("validation with s = {s}"),
            needed: s + 2,
            got: n,
        });
    }
    check_io_shape(model, io)?;
    // The two predictions are independent: compute them on both cores. The free run is
    // sequential, so it starts first; the one-step prediction is spread over whatever cores
    // are free.
    let (simulated, one) = rayon::join(
        || -> Result<_> {
            let run = match initial::initial_states(model, &io.u, &io.y, x0) {
                Ok((_, Some(initial::Estimated { run: Some(run), .. }))) => Ok(Ok(run)),
                Ok((states, _)) => Ok(model.simulate_from(&io.u, &states)),
                // On finite data a non-finite estimate is the model's free response overflowing.
                Err(IdentError::NonFinite { sample, .. })
                    if io.u.iter().chain(io.y.iter()).all(|v| v.is_finite()) =>
                {
                    Ok(Err(IdentError::Diverged {
                        what: "free response from a nonzero state (while estimating the initial \
                           state, --x0 estimate)"
                            .into(),
                        sample,
                        spectral_radius: stability::max_spectral_radius(model),
                    }))
                }
                Err(e @ (IdentError::NonFinite { .. } | IdentError::Diverged { .. })) => Ok(Err(e)),
                Err(e) => Err(e),
            }?;
            Ok(match run {
                Ok(mut p) => match metrics_of(model, &io.y, &p, s) {
                    Ok(mt) => {
                        if x0 == initial::InitialState::Estimate {
                            // The estimate fits the run from sample s on; before it the run is
                            // unconstrained (a fast mode can start far away), like the one-step
                            // prediction's first s rows.
                            p.rows_mut(0, s.min(p.nrows())).fill(f64::NAN);
                        }
                        (mt, Some(p), None)
                    }
                    Err(e) => (Vec::new(), Some(p), Some(e.to_string())),
                },
                Err(e) => (Vec::new(), None, Some(e.to_string())),
            })
        },
        || -> Result<_> {
            if !with_one_step {
                return Ok((DMatrix::zeros(0, io.y.ncols()), Ok(Vec::new())));
            }
            let one = model.predict_one_step(io)?;
            let metrics = metrics_of(model, &io.y, &one, s);
            Ok((one, metrics))
        },
    );
    let (one, one_step) = one?;
    let (free_run, free_pred, free_err) = simulated?;
    let one_step = one_step?;
    Ok(Validation {
        one_step,
        free_run,
        free_run_error: free_err,
        first_sample: s,
        measured: io.y.clone(),
        one_step_prediction: one,
        free_run_prediction: free_pred,
    })
}

fn metrics_of(
    model: &FuzzyModel,
    y: &DMatrix<f64>,
    yhat: &DMatrix<f64>,
    from: usize,
) -> Result<Vec<OutputMetrics>> {
    (0..y.ncols())
        .map(|j| {
            let a: Vec<f64> = y.column(j).iter().skip(from).copied().collect();
            let b: Vec<f64> = yhat.column(j).iter().skip(from).copied().collect();
            metrics::output_metrics(&a, &b, &model.outputs[j].name)
        })
        .collect()
}

/// Split a dataset in time: the first `fraction` of the samples and the rest (no shuffling).
pub fn split_dataset(data: &Dataset, fraction: f64) -> Result<(Dataset, Dataset)> {
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(IdentError::InvalidSetting(format!(
            "split fraction must be strictly between 0 and 1 (got {fraction})"
        )));
    }
    let n = data.len();
    let k = ((n as f64) * fraction).round() as usize;
    if k == 0 || k >= n {
        return Err(IdentError::TooFewSamples {
            what: format!("a {fraction} split"),
            needed: 2,
            got: n,
        });
    }
    let part = |r0: usize, len: usize, tag: &str| Dataset {
        sample_time: data.sample_time,
        start_time: data.start_time + r0 as f64 * data.sample_time,
        channels: data.channels.clone(),
        values: data.values.rows(r0, len).into_owned(),
        provenance: format!("{} [{tag} samples {r0}..{}]", data.provenance, r0 + len),
    };
    Ok((part(0, k, "identification"), part(k, n - k, "validation")))
}

#[cfg(test)]
mod finite_tests {
    use super::first_non_finite;

    #[test]
    fn the_first_non_finite_value_is_found_in_any_block() {
        let mut v = vec![1.0; 1000];
        assert_eq!(first_non_finite(&v), None);
        assert_eq!(first_non_finite(&[]), None);
        for (at, bad) in [
            (0, f64::NAN),
            (255, f64::INFINITY),
            (256, f64::NAN),
            (999, -f64::INFINITY),
        ] {
            v[at] = bad;
            v[999.min(at + 300)] = f64::NAN;
            assert_eq!(first_non_finite(&v), Some(at), "at {at}");
            v.fill(1.0);
        }
    }
}
