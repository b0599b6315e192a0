//! The fuzzy Takagi-Sugeno model (paper eq. 1–5): antecedent, one discrete state-space model per
//! rule, and its evaluation by one-step prediction (eq. 19) and free-run simulation (eq. 5).

use nalgebra::{Complex, DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::antecedent::Antecedent;
use super::error::{IdentError, Result};
use super::serde_rowmajor;
use super::IdentifySettings;
use crate::data::Channel;

/// Version of the model JSON layout written by this build.
pub const SCHEMA_VERSION: u32 = 1;

/// A discrete-time state-space model x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k (eq. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateSpace {
    /// State matrix A (n × n).
    #[serde(with = "serde_rowmajor")]
    pub a: DMatrix<f64>,
    /// Input matrix B (n × r).
    #[serde(with = "serde_rowmajor")]
    pub b: DMatrix<f64>,
    /// Output matrix C (m × n).
    #[serde(with = "serde_rowmajor")]
    pub c: DMatrix<f64>,
    /// Direct feed-through D (m × r).
    #[serde(with = "serde_rowmajor")]
    pub d: DMatrix<f64>,
}

impl StateSpace {
    /// State dimension n.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Markov parameters (impulse response) M_0 = D, M_k = C A^{k−1} B for k = 1..=count
    /// (eq. 25–26); realization-independent, so two models are compared through them.
    pub fn markov_parameters(&self, count: usize) -> Vec<DMatrix<f64>> {
        let mut out = Vec::with_capacity(count + 1);
        out.push(self.d.clone());
        let mut ak_b = self.b.clone();
        for _ in 1..=count {
            out.push(&self.c * &ak_b);
            ak_b = &self.a * ak_b;
        }
        out
    }

    /// Eigenvalues of A (complex, discrete-time poles).
    pub fn poles(&self) -> Vec<Complex<f64>> {
        if self.a.nrows() == 0 {
            return Vec::new();
        }
        eigenvalues(&self.a)
    }

    /// Spectral radius of A (< 1 ⇔ asymptotically stable).
    pub fn spectral_radius(&self) -> f64 {
        self.poles().iter().map(|p| p.norm()).fold(0.0, f64::max)
    }

    /// The same system in the coordinates x' = T⁻¹ x: {T⁻¹AT, T⁻¹B, CT, D}. `None` when T is
    /// singular. Markov parameters are unchanged.
    pub fn similarity_transform(&self, t: &DMatrix<f64>) -> Option<Self> {
        let ti = t.clone().try_inverse()?;
        Some(Self {
            a: &ti * &self.a * t,
            b: &ti * &self.b,
            c: &self.c * t,
            d: self.d.clone(),
        })
    }
}

/// Eigenvalues of a square matrix, robust where plain shifted QR stalls.
///
/// The matrix is first split into the diagonal blocks of its block-triangular form (the
/// strongly connected components of its sparsity graph, as LAPACK's balancing permutes): the
/// eigenvalues are those of the blocks, a 1 × 1 block gives its diagonal entry exactly. A shift
/// register (an impulse-response model, a delay chain) has only 1 × 1 blocks, and its poles come
/// out as exact zeros instead of a QR iteration that never deflates a nilpotent block. Larger
/// blocks go to a Schur decomposition with an iteration limit; should it not converge, it is
/// retried on the block moved by a real shift (A + sI has eigenvalues λ + s), and as a last
/// resort the block's diagonal is returned with a warning. Non-finite entries give NaN.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = a.nrows();
    if n == 0 {
        return Vec::new();
    }
    if a.iter().any(|v| !v.is_finite()) {
        return vec![Complex::new(f64::NAN, f64::NAN); n];
    }
    let mut out = Vec::with_capacity(n);
    for block in strong_components(a) {
        if let [i] = block[..] {
            out.push(Complex::new(a[(i, i)], 0.0));
            continue;
        }
        let sub = DMatrix::from_fn(block.len(), block.len(), |r, c| a[(block[r], block[c])]);
        out.extend(block_eigenvalues(&sub));
    }
    out
}

fn block_eigenvalues(sub: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let k = sub.nrows();
    let limit = 100 * k.max(10);
    let scale = sub.amax().max(f64::MIN_POSITIVE);
    for shift in [0.0, 0.37 * scale, -0.61 * scale] {
        let moved = sub + DMatrix::identity(k, k) * shift;
        if let Some(schur) = nalgebra::Schur::try_new(moved, f64::EPSILON, limit) {
            return schur
                .complex_eigenvalues()
                .iter()
                .map(|z| Complex::new(z.re - shift, z.im))
                .collect();
        }
    }
    tracing::warn!("eigenvalues of a {k} × {k} block did not converge; using its diagonal");
    sub.diagonal()
        .iter()
        .map(|&d| Complex::new(d, 0.0))
        .collect()
}

/// Strongly connected components of the graph with an edge i → j where a[(i, j)] ≠ 0
/// (Tarjan's algorithm, iterative), each as a list of indices.
fn strong_components(a: &DMatrix<f64>) -> Vec<Vec<usize>> {
    let n = a.nrows();
    let successors: Vec<Vec<usize>> = (0..n)
        .map(|i| (0..n).filter(|&j| j != i && a[(i, j)] != 0.0).collect())
        .collect();
    let mut index = vec![usize::MAX; n];
    let mut low = vec![0; n];
    let mut on_stack = vec![false; n];
    let mut stack = Vec::new();
    let mut components = Vec::new();
    let mut next = 0;
    for root in 0..n {
        if index[root] != usize::MAX {
            continue;
        }
        // (node, position in its successor list)
        let mut call = vec![(root, 0usize)];
        index[root] = next;
        low[root] = next;
        next += 1;
        stack.push(root);
        on_stack[root] = true;
        while let Some(&mut (v, ref mut pos)) = call.last_mut() {
            if let Some(&w) = successors[v].get(*pos) {
                *pos += 1;
                if index[w] == usize::MAX {
                    index[w] = next;
                    low[w] = next;
                    next += 1;
                    stack.push(w);
                    on_stack[w] = true;
                    call.push((w, 0));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
                continue;
            }
            call.pop();
            if let Some(&(parent, _)) = call.last() {
                low[parent] = low[parent].min(low[v]);
            }
            if low[v] == index[v] {
                let mut component = Vec::new();
                while let Some(w) = stack.pop() {
                    on_stack[w] = false;
                    component.push(w);
                    if w == v {
                        break;
                    }
                }
                component.sort_unstable();
                components.push(component);
            }
        }
    }
    components
}

/// One rule's consequent with what was learned on the way to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    /// The local linear model {A^i, B^i, C^i, D^i} (ERA, eq. 38–40, 25).
    pub state_space: StateSpace,
    /// Observer Markov parameters θ^i = [D^i, M̄_1^i, …, M̄_s^i] (m × (r + s(r+m)), eq. 18),
    /// used by the one-step prediction (eq. 19).
    #[serde(with = "serde_rowmajor")]
    pub observer_markov: DMatrix<f64>,
    /// Singular values of this rule's Hankel matrix H_0, descending (eq. 31–33).
    pub hankel_singular_values: Vec<f64>,
    /// Numerical rank of H_0.
    pub hankel_rank: usize,
}

/// How the free-run simulation combines the rules' states (eq. 4–5 admit two readings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SimulationMode {
    /// Each rule keeps its own state x^i_{k+1} = A^i x^i_k + B^i u_k and the outputs are blended,
    /// ỹ_k = Σ γ^i (C^i x^i_k + D^i u_k) — coherent with per-rule ERA coordinates, but an
    /// unstable local model diverges even where its rule is inactive.
    ParallelStates,
    /// One blended state x̃_{k+1} = Σ γ^i (A^i x̃_k + B^i u_k), ỹ_k = Σ γ^i (C^i x̃_k + D^i u_k)
    /// (the TS reading of eq. 5, the default).
    #[default]
    SharedState,
}

/// Where an antecedent variable comes from when the model is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VariableSource {
    /// The i-th input channel.
    Input(usize),
    /// The i-th output channel (measured in one-step prediction, the model's own in free run).
    Output(usize),
    /// A derived variable `a-b`: the difference of two channels (e.g. a tracking error
    /// `yaw_cmd-yaw`, an input minus an output), each an input or an output as above.
    Difference(Operand, Operand),
}

/// One side of a [`VariableSource::Difference`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operand {
    /// The i-th input.
    Input(usize),
    /// The i-th output.
    Output(usize),
}

impl Operand {
    #[inline]
    fn value(self, u: &[f64], y: &[f64]) -> f64 {
        match self {
            Operand::Input(i) => u[i],
            Operand::Output(i) => y[i],
        }
    }
}

impl VariableSource {
    /// The variable's value given the inputs `u` and outputs `y` of one sample.
    #[inline]
    pub fn value(self, u: &[f64], y: &[f64]) -> f64 {
        match self {
            VariableSource::Input(i) => u[i],
            VariableSource::Output(i) => y[i],
            VariableSource::Difference(a, b) => a.value(u, y) - b.value(u, y),
        }
    }
}

/// How an antecedent variable name resolves against the model's channel names: a channel
/// (input first, then output), or `a-b` with both a and b channels (a name that is itself a
/// channel always means that channel). `None` when it is neither.
pub fn resolve_variable(name: &str, inputs: &[&str], outputs: &[&str]) -> Option<VariableSource> {
    let one = |n: &str| -> Option<Operand> {
        if let Some(i) = inputs.iter().position(|c| *c == n) {
            Some(Operand::Input(i))
        } else {
            outputs.iter().position(|c| *c == n).map(Operand::Output)
        }
    };
    match one(name) {
        Some(Operand::Input(i)) => return Some(VariableSource::Input(i)),
        Some(Operand::Output(i)) => return Some(VariableSource::Output(i)),
        None => {}
    }
    // Try every '-' as the split point (channel names may contain '-').
    for (pos, _) in name.match_indices('-') {
        let (a, b) = (name[..pos].trim(), name[pos + 1..].trim());
        if let (Some(x), Some(y)) = (one(a), one(b)) {
            return Some(VariableSource::Difference(x, y));
        }
    }
    None
}

/// Summary of the training run (numbers to judge it by).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Samples in the training data.
    pub samples: usize,
    /// Rows of the OKID least squares (samples − s).
    pub regression_rows: usize,
    /// Unknowns per output of the OKID least squares (R·L).
    pub unknowns_per_output: usize,
    /// Estimated reciprocal condition number of the equilibrated normal matrix.
    pub rcond: f64,
    /// Whether the refinement pass was needed.
    pub refined: bool,
    /// RMS one-step residual of the OKID fit (output units, all outputs pooled).
    pub residual_rms: f64,
    /// Clustering iterations per antecedent group (for GK and PFCM: those after the FCM start).
    pub fcm_iterations: Vec<usize>,
    /// Training metrics, one-step prediction.
    pub one_step: Vec<super::metrics::OutputMetrics>,
    /// Training metrics, free-run simulation (from [`FuzzyModel::initial_state`] when set).
    pub free_run: Vec<super::metrics::OutputMetrics>,
    /// What output-error refinement did, if it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<super::refine::RefineSummary>,
    /// Stability of the blended model (rules ≥ 2): largest frozen-time spectral radius of
    /// Σγ^i A^i on the training data and whether a common Lyapunov function was found
    /// ([`super::stability`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blended: Option<super::stability::BlendedStability>,
}

/// A fuzzy Takagi-Sugeno model (eq. 1–5) as identified by batch fuzzy OKID/ERA.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FuzzyModel {
    /// JSON layout version ([`SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// Sample time in seconds.
    pub sample_time: f64,
    /// Input channels u (in order).
    pub inputs: Vec<Channel>,
    /// Output channels y (in order).
    pub outputs: Vec<Channel>,
    /// The antecedent: how γ^i(z_k) is computed (eq. 2–3, 7).
    pub antecedent: Antecedent,
    /// The rules' consequents (R of them).
    pub rules: Vec<Rule>,
    /// State dimension n of every rule.
    pub order: usize,
    /// True when n was chosen from the Hankel singular values (largest gap).
    pub order_auto: bool,
    /// How free-run simulation blends the rules.
    pub simulation: SimulationMode,
    /// The settings it was identified with (incl. the FCM seed).
    pub settings: IdentifySettings,
    /// Training figures.
    pub training: TrainingSummary,
    /// Estimated state x̃_0 at the first training sample (shared state; set by output-error
    /// refinement, [`super::refine`]); empty when the training data started from rest. Free
    /// runs over other data start from zero.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub initial_state: Vec<f64>,
    /// The closed-loop tracking transform ([`super::tracking`]): the state-space core maps
    /// transformed signals, every prediction is of the measured outputs. `None`: the plain
    /// structure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<super::tracking::Tracking>,
}

/// Inputs and outputs of a dataset arranged for a model (samples are rows).
#[derive(Debug, Clone, PartialEq)]
pub struct IoData {
    /// N × r inputs.
    pub u: DMatrix<f64>,
    /// N × m measured outputs.
    pub y: DMatrix<f64>,
}

impl FuzzyModel {
    /// Number of inputs r.
    pub fn r(&self) -> usize {
        self.inputs.len()
    }
    /// Number of outputs m.
    pub fn m(&self) -> usize {
        self.outputs.len()
    }
    /// Observer horizon s.
    pub fn s(&self) -> usize {
        self.settings.s
    }

    /// Model as pretty JSON (matrices row-major nested arrays).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self).map_err(|e| IdentError::ModelFormat(e.to_string()))
    }

    /// Parse a model from JSON, checking the schema version and the matrix sizes.
    pub fn from_json(text: &str) -> Result<Self> {
        let v: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| IdentError::ModelFormat(format!("not JSON: {e}")))?;
        match v.get("schema_version").and_then(|x| x.as_u64()) {
            Some(x) if x == SCHEMA_VERSION as u64 => {}
            Some(x) => {
                return Err(IdentError::ModelFormat(format!(
                    "schema_version {x} is not supported by this mavid (it reads {SCHEMA_VERSION})"
                )))
            }
            None => {
                return Err(IdentError::ModelFormat(
                    "no schema_version: not a mavid model".into(),
                ))
            }
        }
        let model: Self =
            serde_json::from_value(v).map_err(|e| IdentError::ModelFormat(e.to_string()))?;
        model.check()?;
        Ok(model)
    }

    /// Check that all sizes agree (after loading a file someone may have edited).
    pub fn check(&self) -> Result<()> {
        let (r, m, n) = (self.r(), self.m(), self.order);
        if let Some(t) = &self.tracking {
            t.check(r, m)?;
        }
        let l = super::okid::regressor_len(r, m, self.s());
        if self.rules.len() != self.antecedent.rules || self.rules.is_empty() {
            return Err(IdentError::ModelFormat(format!(
                "{} rule consequents for {} antecedent rules",
                self.rules.len(),
                self.antecedent.rules
            )));
        }
        for (i, rule) in self.rules.iter().enumerate() {
            let ss = &rule.state_space;
            let ok = ss.a.shape() == (n, n)
                && ss.b.shape() == (n, r)
                && ss.c.shape() == (m, n)
                && ss.d.shape() == (m, r)
                && rule.observer_markov.shape() == (m, l);
            if !ok {
                return Err(IdentError::ModelFormat(format!(
                    "rule {i}: matrix sizes do not match n = {n}, r = {r}, m = {m}, s = {}",
                    self.s()
                )));
            }
        }
        for g in &self.antecedent.groups {
            if g.centres.nrows() != self.antecedent.rules
                || g.centres.ncols() != g.variables.len()
                || g.mean.len() != g.variables.len()
                || g.scale.len() != g.variables.len()
            {
                return Err(IdentError::ModelFormat(
                    "antecedent group sizes do not match".into(),
                ));
            }
        }
        self.variable_sources().map(|_| ())
    }

    /// Where each flat antecedent variable comes from (inputs or outputs, by name).
    pub fn variable_sources(&self) -> Result<Vec<VariableSource>> {
        self.antecedent
            .flat_variables()
            .iter()
            .map(|v| {
                let ins: Vec<&str> = self.inputs.iter().map(|c| c.name.as_str()).collect();
                let outs: Vec<&str> = self.outputs.iter().map(|c| c.name.as_str()).collect();
                if let Some(src) = resolve_variable(v, &ins, &outs) {
                    Ok(src)
                } else {
                    Err(IdentError::UnknownChannel {
                        name: v.clone(),
                        role:
                            "the antecedent (must be an input, an output or `a-b` of two of them)"
                                .into(),
                        available: self
                            .inputs
                            .iter()
                            .chain(&self.outputs)
                            .map(|c| c.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })
                }
            })
            .collect()
    }

    /// Pick this model's input and output columns from a dataset (by channel name), checking
    /// for missing channels and non-finite values.
    pub fn io_data(&self, data: &crate::data::Dataset) -> Result<IoData> {
        let names: Vec<&str> = self.inputs.iter().map(|c| c.name.as_str()).collect();
        let u = super::select_columns(data, &names, "inputs")?;
        let names: Vec<&str> = self.outputs.iter().map(|c| c.name.as_str()).collect();
        let y = super::select_columns(data, &names, "outputs")?;
        Ok(IoData { u, y })
    }

    /// [`Self::io_data`] transformed to the signals of the state-space core
    /// ([`super::tracking::Tracking::core_io`]; the same data for a plain model).
    pub fn core_io_data(&self, data: &crate::data::Dataset) -> Result<IoData> {
        let io = self.io_data(data)?;
        Ok(match &self.tracking {
            Some(t) => t.core_io(&io),
            None => io,
        })
    }

    /// Normalised activations Γ_k (R × N, column k) from measured data (eq. 2–3).
    pub fn activations(&self, io: &IoData) -> Result<DMatrix<f64>> {
        let src = self.variable_sources()?;
        let n = io.u.nrows();
        let rules = self.antecedent.rules;
        let mut out = DMatrix::zeros(rules, n);
        // Samples are independent: fixed blocks of columns on all cores (same values for any
        // thread count).
        const BLOCK: usize = 4096;
        out.as_mut_slice()
            .par_chunks_mut(rules * BLOCK)
            .enumerate()
            .for_each(|(b, blk)| {
                let mut ev = self.antecedent.evaluator();
                let mut z = vec![0.0; src.len()];
                let (mut uk, mut yk) = (vec![0.0; io.u.ncols()], vec![0.0; io.y.ncols()]);
                for (t, g) in blk.chunks_exact_mut(rules).enumerate() {
                    let k = b * BLOCK + t;
                    row_into(&io.u, k, &mut uk);
                    row_into(&io.y, k, &mut yk);
                    fill_z(&src, &uk, &yk, &mut z);
                    ev.activations(&z, g);
                }
            });
        Ok(out)
    }

    /// One-step prediction with the fuzzy observer (eq. 19): ŷ_k = Σ_i γ^i(z_k) θ^i φ_k using the
    /// measured inputs and outputs in φ_k and z_k. Returns N × m; rows k < s are NaN (no
    /// regressor yet).
    pub fn predict_one_step(&self, io: &IoData) -> Result<DMatrix<f64>> {
        self.check_io(io)?;
        let (n, r, m, s) = (io.u.nrows(), self.r(), self.m(), self.s());
        // Activations are computed chunk by chunk beside the regressors (as in
        // [`Self::activations`]), so no R × N matrix is held.
        let src = self.variable_sources()?;
        let l = super::okid::regressor_len(r, m, s);
        let rules = self.rules.len();
        // All rules' θ stacked: (R·m) × L, so a chunk of regressors is one matrix product.
        // At least 6 rows (zero-padded): nalgebra hands products with a dimension of 5 or
        // less to a scalar loop instead of its blocked kernel.
        let mut theta = DMatrix::zeros((rules * m).max(6), l);
        for (i, rule) in self.rules.iter().enumerate() {
            theta
                .view_mut((i * m, 0), (m, l))
                .copy_from(&rule.observer_markov);
        }
        // Chunks of samples are independent: all cores, each chunk into its rows of the
        // transposed prediction (m × N, sample-major), same values for any thread count.
        const CH: usize = 512;
        let mut out_t = DMatrix::from_element(m, n, f64::NAN);
        out_t.as_mut_slice()[(s * m).min(n * m)..]
            .par_chunks_mut(CH * m)
            .enumerate()
            .for_each(|(c, blk)| {
                let k0 = s + c * CH;
                let kc = blk.len() / m;
                let mut ev = self.antecedent.evaluator();
                let mut z = vec![0.0; src.len()];
                let mut g = vec![0.0; self.antecedent.rules];
                let (mut uk, mut yk) = (vec![0.0; r], vec![0.0; m]);
                let mut phi = DMatrix::zeros(l, kc);
                let mut gamma = DMatrix::zeros(self.antecedent.rules, kc);
                // w_j = [u_j; y_j] for j in [k0 − s, k0 + kc), contiguous per sample, so each
                // regressor is a copy of s + 1 short runs.
                let q = r + m;
                let mut w = vec![0.0; (kc + s) * q];
                for (j, wj) in w.chunks_exact_mut(q).enumerate() {
                    let k = k0 - s + j;
                    row_into(&io.u, k, &mut wj[..r]);
                    row_into(&io.y, k, &mut wj[r..]);
                }
                for t in 0..kc {
                    let wk = &w[(t + s) * q..(t + s + 1) * q];
                    uk.copy_from_slice(&wk[..r]);
                    yk.copy_from_slice(&wk[r..]);
                    fill_z(&src, &uk, &yk, &mut z);
                    ev.activations(&z, &mut g);
                    gamma.column_mut(t).copy_from_slice(&g);
                    let col = phi.column_mut(t).data.into_slice_mut();
                    col[..r].copy_from_slice(&uk);
                    for lag in 1..=s {
                        let base = r + (lag - 1) * q;
                        col[base..base + q]
                            .copy_from_slice(&w[(t + s - lag) * q..(t + s - lag + 1) * q]);
                    }
                }
                let local = &theta * &phi; // (R·m) × kc
                for (t, yo) in blk.chunks_exact_mut(m).enumerate() {
                    for (o, v) in yo.iter_mut().enumerate() {
                        *v = (0..rules)
                            .map(|i| gamma[(i, t)] * local[(i * m + o, t)])
                            .sum();
                    }
                }
            });
        Ok(out_t.transpose())
    }

    /// Free-run simulation of the TS state-space model (eq. 5) from the inputs alone, from a zero
    /// initial state. Where the antecedent contains outputs, the model's own outputs feed it:
    /// at step k the output is first computed with the activations of step k−1, the activations
    /// of step k are computed from it, and the output is recomputed with them. Returns N × m.
    pub fn simulate(&self, u: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        let x0 = vec![DVector::zeros(self.order); self.rules.len()];
        self.simulate_from(u, &x0)
    }

    /// Free run from the estimated initial state of the training data
    /// ([`Self::initial_state`]; zero when not estimated): for data that starts where the
    /// training data started.
    pub fn simulate_from_training_start(&self, u: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        let x = if self.initial_state.len() == self.order {
            DVector::from_column_slice(&self.initial_state)
        } else {
            DVector::zeros(self.order)
        };
        self.simulate_from(u, &vec![x; self.rules.len()])
    }

    /// [`Self::simulate`] from given initial states (one per rule; in
    /// [`SimulationMode::SharedState`] only the first is used).
    pub fn simulate_from(&self, u: &DMatrix<f64>, x0: &[DVector<f64>]) -> Result<DMatrix<f64>> {
        let run = FreeRun::new(self, u, x0)?;
        // Compiled for the widest vectors the processor has (the same operations in the same
        // order: the same numbers).
        pulp::Arch::new().dispatch(SimulateFrom { run: &run, u, x0 })
    }

    /// The free runs from `x0` and from `reference` side by side, both exactly as
    /// [`Self::simulate_from`] gives them. The run from `reference` is stepped only until the
    /// two runs' states and activations are equal: from that sample on (`same_from`) the runs
    /// are the same. Its outputs are not kept: `on_reference(k, y_k)` sees each of them. A
    /// stable model forgets the difference of its starts within a few time constants, so this
    /// costs little more than one run.
    pub fn simulate_beside(
        &self,
        u: &DMatrix<f64>,
        x0: &[DVector<f64>],
        reference: &[DVector<f64>],
        on_reference: impl FnMut(usize, &[f64]),
    ) -> Result<RunsBeside> {
        let run = FreeRun::new(self, u, x0)?;
        check_states(self, reference)?;
        // Compiled for the widest vectors the processor has, as [`Self::simulate_from`] (the
        // same operations in the same order: the same numbers).
        Ok(pulp::Arch::new().dispatch(SimulateBeside {
            run: &run,
            u,
            x0,
            reference,
            on_reference,
        }))
    }

    fn check_io(&self, io: &IoData) -> Result<()> {
        if io.u.ncols() != self.r() || io.y.ncols() != self.m() || io.u.nrows() != io.y.nrows() {
            return Err(IdentError::DimensionMismatch(format!(
                "the model has {} inputs and {} outputs, the data {} and {}",
                self.r(),
                self.m(),
                io.u.ncols(),
                io.y.ncols()
            )));
        }
        Ok(())
    }
}

/// The free runs of [`FuzzyModel::simulate_beside`].
#[derive(Debug)]
pub struct RunsBeside {
    /// The run from the given initial states (N × m).
    pub main: Result<DMatrix<f64>>,
    /// Whether the run from the reference states ran to the end (its outputs went to the
    /// caller's `on_reference` up to `same_from`; the rest equal `main`'s).
    pub reference: Result<()>,
    /// The first sample from which both runs are the same (N when they never meet).
    pub same_from: usize,
}

/// What every free run of a model shares: every rule's [C D; A B] stacked into one
/// column-major (R·h) × (n + r) matrix (h = m + n), so that one step of all rules is n + r
/// column updates of R·h contiguous values.
struct FreeRun<'a> {
    model: &'a FuzzyModel,
    src: Vec<VariableSource>,
    stack: Vec<f64>,
    r: usize,
    m: usize,
    nx: usize,
    h: usize,
    w: usize,
    rules: usize,
    shared: bool,
}

/// One free run's state: [x^i; u_k] per rule (one shared x in SharedState), the activations
/// of the last step, and the step's stacked [y^i; x^i_{k+1}] and output.
struct Trajectory {
    v: Vec<f64>,
    gamma: Vec<f64>,
    zz: Vec<f64>,
    z: Vec<f64>,
    pre: Vec<f64>,
    y: Vec<f64>,
}

impl<'a> FreeRun<'a> {
    fn new(model: &'a FuzzyModel, u: &DMatrix<f64>, x0: &[DVector<f64>]) -> Result<Self> {
        let (r, m) = (model.r(), model.m());
        if u.ncols() != r {
            return Err(IdentError::DimensionMismatch(format!(
                "the model has {r} inputs, the data {}",
                u.ncols()
            )));
        }
        let rules = model.rules.len();
        check_states(model, x0)?;
        let src = model.variable_sources()?;
        let nx = model.order;
        let (h, w) = (m + nx, nx + r);
        let rh = rules * h;
        let mut stack = vec![0.0; rh * w];
        for (i, rule) in model.rules.iter().enumerate() {
            let ss = &rule.state_space;
            for j in 0..w {
                let col = &mut stack[j * rh + i * h..j * rh + (i + 1) * h];
                for (row, v) in col.iter_mut().enumerate() {
                    *v = match (row < m, j < nx) {
                        (true, true) => ss.c[(row, j)],
                        (true, false) => ss.d[(row, j - nx)],
                        (false, true) => ss.a[(row - m, j)],
                        (false, false) => ss.b[(row - m, j - nx)],
                    };
                }
            }
        }
        Ok(Self {
            model,
            src,
            stack,
            r,
            m,
            nx,
            h,
            w,
            rules,
            shared: model.simulation == SimulationMode::SharedState,
        })
    }

    /// A run from `x0` (checked by [`Self::new`]).
    fn start(&self, x0: &[DVector<f64>]) -> Trajectory {
        let (nx, w) = (self.nx, self.w);
        let nstates = if self.shared { 1 } else { self.rules };
        let mut v = vec![0.0; nstates * w];
        for (i, x) in x0.iter().take(nstates).enumerate() {
            v[i * w..i * w + nx].copy_from_slice(x.as_slice());
        }
        Trajectory {
            v,
            gamma: vec![1.0 / self.rules as f64; self.rules],
            zz: vec![0.0; self.rules * self.h],
            z: vec![0.0; self.src.len()],
            pre: vec![0.0; self.m],
            y: vec![0.0; self.m],
        }
    }

    /// Step `t` with the inputs `uk` of sample `k`: the output into `t.y`, the next states.
    /// Where the antecedent contains outputs, the output is first computed with the
    /// activations of step k−1, the activations of step k are computed from it, and the output
    /// is recomputed with them.
    #[inline(always)]
    fn step(
        &self,
        ev: &mut super::antecedent::ActivationEvaluator,
        t: &mut Trajectory,
        k: usize,
        uk: &[f64],
    ) -> Result<()> {
        let (nx, w, h, m) = (self.nx, self.w, self.h, self.m);
        let rh = self.rules * h;
        let stack = &self.stack;
        let Trajectory {
            v,
            gamma,
            zz,
            z,
            pre,
            y: yk,
        } = t;
        zz.iter_mut().for_each(|v| *v = 0.0);
        if self.shared {
            v[nx..w].copy_from_slice(uk);
            for (j, vj) in v.iter().enumerate() {
                for (o, a) in zz.iter_mut().zip(&stack[j * rh..(j + 1) * rh]) {
                    *o += a * vj;
                }
            }
        } else {
            for i in 0..self.rules {
                let vi = &mut v[i * w..(i + 1) * w];
                vi[nx..].copy_from_slice(uk);
                let zi = &mut zz[i * h..(i + 1) * h];
                for (j, vj) in vi.iter().enumerate() {
                    let col = &stack[j * rh + i * h..j * rh + (i + 1) * h];
                    for (o, a) in zi.iter_mut().zip(col) {
                        *o += a * vj;
                    }
                }
            }
        }
        let blend = |g: &[f64], zz: &[f64], y: &mut [f64]| {
            y.iter_mut().for_each(|v| *v = 0.0);
            for (i, gi) in g.iter().enumerate() {
                for (yo, zo) in y.iter_mut().zip(&zz[i * h..i * h + m]) {
                    *yo += gi * zo;
                }
            }
        };
        // Output with the previous activations, then the activations of this step from it.
        blend(gamma, zz, pre);
        fill_z(&self.src, uk, pre, z);
        ev.activations(z, gamma);
        blend(gamma, zz, yk);
        if let Some(j) = yk.iter().position(|v| !v.is_finite()) {
            // A non-finite input is bad data; anything else is the model diverging.
            if let Some(i) = uk.iter().position(|v| !v.is_finite()) {
                return Err(IdentError::NonFinite {
                    channel: self.model.inputs[i].name.clone(),
                    sample: k,
                    value: format!("{}", uk[i]),
                });
            }
            return Err(IdentError::Diverged {
                what: format!("free run of output `{}`", self.model.outputs[j].name),
                sample: k,
                spectral_radius: super::stability::max_spectral_radius(self.model),
            });
        }
        if self.shared {
            let x = &mut v[..nx];
            x.iter_mut().for_each(|v| *v = 0.0);
            for (i, gi) in gamma.iter().enumerate() {
                for (xo, zo) in x.iter_mut().zip(&zz[i * h + m..(i + 1) * h]) {
                    *xo += gi * zo;
                }
            }
        } else {
            for i in 0..self.rules {
                v[i * w..i * w + nx].copy_from_slice(&zz[i * h + m..(i + 1) * h]);
            }
        }
        Ok(())
    }
}

/// [`FuzzyModel::simulate_from`]'s run under [`pulp::Arch::dispatch`].
struct SimulateFrom<'a> {
    run: &'a FreeRun<'a>,
    u: &'a DMatrix<f64>,
    x0: &'a [DVector<f64>],
}

impl pulp::WithSimd for SimulateFrom<'_> {
    type Output = Result<DMatrix<f64>>;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        let Self { run, u, x0 } = self;
        let mut ev = run.model.antecedent.evaluator();
        let mut t = run.start(x0);
        let mut uk = vec![0.0; run.r];
        let mut out = DMatrix::zeros(u.nrows(), run.m);
        for k in 0..u.nrows() {
            row_into(u, k, &mut uk);
            run.step(&mut ev, &mut t, k, &uk)?;
            for (j, y) in t.y.iter().enumerate() {
                out[(k, j)] = *y;
            }
        }
        Ok(out)
    }
}

struct SimulateBeside<'a, F> {
    run: &'a FreeRun<'a>,
    u: &'a DMatrix<f64>,
    x0: &'a [DVector<f64>],
    reference: &'a [DVector<f64>],
    on_reference: F,
}

impl<F: FnMut(usize, &[f64])> pulp::WithSimd for SimulateBeside<'_, F> {
    type Output = RunsBeside;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        let Self {
            run,
            u,
            x0,
            reference,
            mut on_reference,
        } = self;
        let n = u.nrows();
        let mut ev = run.model.antecedent.evaluator();
        let (mut a, mut b) = (run.start(x0), run.start(reference));
        let mut uk = vec![0.0; run.r];
        let mut out_a = Ok(DMatrix::zeros(n, run.m));
        let mut out_b = Ok(());
        // The reference's last stepped sample + 1; n when it never meets the main run.
        let mut same_from = n;
        let mut beside = true;
        for k in 0..n {
            row_into(u, k, &mut uk);
            if beside && out_a.is_ok() && a.v == b.v && a.gamma == b.gamma {
                same_from = k;
                beside = false;
            }
            if let Ok(o) = &mut out_a {
                match run.step(&mut ev, &mut a, k, &uk) {
                    Ok(()) => a.y.iter().enumerate().for_each(|(j, y)| o[(k, j)] = *y),
                    Err(e) => out_a = Err(e),
                }
            }
            if beside && out_b.is_ok() {
                match run.step(&mut ev, &mut b, k, &uk) {
                    Ok(()) => on_reference(k, &b.y),
                    Err(e) => out_b = Err(e),
                }
            }
            if out_a.is_err() && (!beside || out_b.is_err()) {
                break;
            }
        }
        let reference = match (out_b, &out_a) {
            // Met the main run, which then failed: so would the reference, at the same sample.
            (Ok(_), Err(e)) if same_from < n => Err(e.clone()),
            (Ok(()), _) => Ok(()),
            (Err(e), _) => Err(e),
        };
        RunsBeside {
            main: out_a,
            reference,
            same_from,
        }
    }
}

/// One initial state of the model's order per rule.
fn check_states(model: &FuzzyModel, x0: &[DVector<f64>]) -> Result<()> {
    if x0.len() != model.rules.len() || x0.iter().any(|x| x.len() != model.order) {
        return Err(IdentError::DimensionMismatch(
            "initial states do not match the model".into(),
        ));
    }
    Ok(())
}

/// Row `k` of `a` into `out`.
fn row_into(a: &DMatrix<f64>, k: usize, out: &mut [f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        *o = a[(k, j)];
    }
}

fn fill_z(src: &[VariableSource], u: &[f64], y: &[f64], z: &mut [f64]) {
    for (zi, s) in z.iter_mut().zip(src) {
        *zi = s.value(u, y);
    }
}

#[cfg(test)]
mod variable_tests {
    use super::*;

    #[test]
    fn antecedent_variable_names_resolve_to_channels_and_differences() {
        let ins = ["yaw_cmd", "roll-cmd"];
        let outs = ["yaw", "roll"];
        assert_eq!(
            resolve_variable("yaw", &ins, &outs),
            Some(VariableSource::Output(0))
        );
        // A channel whose name contains '-' is that channel, not a difference.
        assert_eq!(
            resolve_variable("roll-cmd", &ins, &outs),
            Some(VariableSource::Input(1))
        );
        let d = resolve_variable("yaw_cmd-yaw", &ins, &outs).unwrap();
        assert_eq!(
            d,
            VariableSource::Difference(Operand::Input(0), Operand::Output(0))
        );
        assert_eq!(d.value(&[0.5, 9.0], &[0.2, 9.0]), 0.5 - 0.2);
        // Split at the '-' that leaves two channels.
        assert_eq!(
            resolve_variable("roll-cmd-roll", &ins, &outs),
            Some(VariableSource::Difference(
                Operand::Input(1),
                Operand::Output(1)
            ))
        );
        assert_eq!(resolve_variable("yaw_cmd-pitch", &ins, &outs), None);
        assert_eq!(resolve_variable("nothing", &ins, &outs), None);
    }
}

#[cfg(test)]
mod eigenvalue_tests {
    use super::*;

    fn sorted(mut z: Vec<Complex<f64>>) -> Vec<(f64, f64)> {
        z.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        z.iter().map(|z| (z.re, z.im)).collect()
    }

    #[test]
    fn a_long_shift_register_has_exact_zero_poles() {
        // 90 delays: plain shifted QR does not deflate this nilpotent matrix.
        let n = 90;
        let a = DMatrix::from_fn(n, n, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
        let z = eigenvalues(&a);
        assert_eq!(z.len(), n);
        assert!(z.iter().all(|z| z.norm() == 0.0));
    }

    #[test]
    fn blocks_and_couplings_give_the_eigenvalues_of_the_whole() {
        // A rotation block (0.6 ± 0.7i), a delay chain fed by it, and a real pole 0.9.
        let mut a = DMatrix::zeros(6, 6);
        a[(0, 0)] = 0.6;
        a[(0, 1)] = -0.7;
        a[(1, 0)] = 0.7;
        a[(1, 1)] = 0.6;
        a[(2, 0)] = 1.0;
        a[(3, 2)] = 1.0;
        a[(4, 3)] = 1.0;
        a[(5, 5)] = 0.9;
        a[(5, 1)] = 0.3;
        let got = sorted(eigenvalues(&a));
        let want = [
            (0.0, 0.0),
            (0.0, 0.0),
            (0.0, 0.0),
            (0.6, -0.7),
            (0.6, 0.7),
            (0.9, 0.0),
        ];
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g.0 - w.0).abs() < 1e-12 && (g.1 - w.1).abs() < 1e-12,
                "{got:?}"
            );
        }
    }

    #[test]
    fn a_dense_matrix_matches_the_plain_schur_eigenvalues() {
        let a = DMatrix::from_fn(7, 7, |i, j| ((i * 7 + j) as f64 * 0.37).sin());
        let got = sorted(eigenvalues(&a));
        let want = sorted(a.complex_eigenvalues().iter().copied().collect());
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g.0 - w.0).abs() < 1e-9 && (g.1 - w.1).abs() < 1e-9,
                "{got:?} vs {want:?}"
            );
        }
        assert!(eigenvalues(&DMatrix::from_element(2, 2, f64::NAN))[0]
            .re
            .is_nan());
    }
}
