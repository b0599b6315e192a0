//! Output-error refinement (beyond the paper): starting from the OKID/ERA model, every
//! consequent matrix (A^i, B^i, C^i, D^i of every rule) and the initial state x̃_0 are adjusted by
//! Levenberg–Marquardt to minimise the **free-run** simulation error (eq. 5, shared state) on the
//! training data, each output weighted by 1/std(y_j) so that all outputs count alike (the sum of
//! the squared residuals is then Σ_j (1 − VAF_j) · N).
//!
//! OKID/ERA minimises a one-step (observer) error and takes the state-space model from the
//! observer's Markov parameters; the model a user simulates is then not the one that simulates
//! best. This is the prediction-error / output-error step of classical system identification
//! (Ljung, *System Identification*, 2nd ed., ch. 10; MATLAB `ssest`/`pem` refine a subspace
//! initial model the same way), applied to the TS model with its antecedent kept fixed.
//!
//! - A linear model with x̃_0 estimated is refined as a separable problem ([`Separable`]):
//!   B, D and x̃_0 are solved by least squares at every point, the search runs over A and C.
//! - The Jacobian is taken by forward differences, one simulation per parameter, in parallel.
//! - Steps solve (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr (Marquardt scaling: the similarity-transform
//!   directions of a full state-space parametrisation, where JᵀJ is singular, are damped).
//! - A step is accepted only if it lowers the cost and keeps every rule's spectral radius below
//!   1 (or, for a rule that started at or above 1, not above where it started): refinement never
//!   turns a stable model unstable.
//! - The antecedent (FCM memberships) and the observer Markov parameters (one-step prediction,
//!   eq. 19) are not changed.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{IdentError, Result};
use super::model::{FuzzyModel, IoData, SimulationMode, VariableSource};

/// Settings of [`refine`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineSettings {
    /// Levenberg–Marquardt iterations (Jacobian evaluations) at most.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub tolerance: f64,
    /// Estimate the initial state x̃_0 of the training data with the matrices (otherwise zero).
    pub estimate_initial_state: bool,
    /// Where a fuzzy model's refinement starts (a linear model ignores it).
    #[serde(default)]
    pub start: RefineStart,
    /// Ridge toward the starting matrices: the cost gains ridge · N · ‖θ − θ_start‖² over the
    /// rule matrices (N samples), so rules refined from the linear model stay near it unless
    /// the data pay for the difference. 0 = none; chosen by hold-out in `--auto`.
    #[serde(default)]
    pub ridge: f64,
}

/// Starting point of a fuzzy model's refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RefineStart {
    /// The rules' own OKID/ERA models (each in its ERA basis).
    #[default]
    Rules,
    /// Every rule starts as the refined linear (one-rule) OKID/ERA model with the same s, α, β
    /// and n: the blended model starts exactly at the best linear model (stable when it is, and
    /// all rules in one state basis) and the refinement lets the rules differ where the
    /// antecedent separates them.
    Linear,
}

impl Default for RefineSettings {
    fn default() -> Self {
        Self {
            max_iterations: 25,
            tolerance: 1e-4,
            estimate_initial_state: true,
            start: RefineStart::Rules,
            ridge: 0.0,
        }
    }
}

/// What a refinement did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineSummary {
    /// Parameters adjusted.
    pub parameters: usize,
    /// Jacobian evaluations made.
    pub iterations: usize,
    /// Σ_j (1 − VAF_j/100) of the free run on the training data before refinement (with the
    /// initial state it started from).
    pub initial_cost: f64,
    /// The same after refinement.
    pub final_cost: f64,
    /// Why it stopped: "converged", "iteration limit" or "no further decrease".
    pub stopped: String,
}

/// Largest Jacobian held in memory (bytes); larger problems are refused with a clear error.
const MAX_JACOBIAN_BYTES: usize = 768 << 20;

/// The output-error problem of one model on one dataset.
struct Problem<'a> {
    model: &'a FuzzyModel,
    src: Vec<VariableSource>,
    /// N × r inputs, row-major.
    u: Vec<f64>,
    /// N × m outputs, row-major.
    y: Vec<f64>,
    /// Weight of each output (1 / std).
    w: Vec<f64>,
    samples: usize,
    n: usize,
    r: usize,
    m: usize,
    rules: usize,
    estimate_x0: bool,
}

/// One row of [x; u] ↦ [M_x M_u] [x; u] in every lane: Σ_l M_x[l]·x[l] then Σ_q M_u[q]·u[q],
/// from zero, in that order (the order of [`Problem::residuals`]).
#[inline(always)]
fn lanes_row(
    mx: &[[f64; LANES]],
    x: &[[f64; LANES]],
    mu: &[[f64; LANES]],
    u: &[f64],
) -> [f64; LANES] {
    let mut v = [0.0; LANES];
    for (ml, xl) in mx.iter().zip(x) {
        for t in 0..LANES {
            v[t] += ml[t] * xl[t];
        }
    }
    for (mq, uq) in mu.iter().zip(u) {
        for t in 0..LANES {
            v[t] += mq[t] * uq;
        }
    }
    v
}

/// [`Problem::lanes_kernel`] under [`pulp::Arch::dispatch`].
struct LaneSim<'a, 'b> {
    prob: &'a Problem<'b>,
    th: &'a [[f64; LANES]],
    outs: &'a mut [f64],
}

impl pulp::WithSimd for LaneSim<'_, '_> {
    type Output = [bool; LANES];

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        self.prob.lanes_kernel(self.th, self.outs)
    }
}

impl<'a> Problem<'a> {
    fn new(model: &'a FuzzyModel, io: &IoData, estimate_x0: bool) -> Result<Self> {
        let (samples, r, m) = (io.u.nrows(), io.u.ncols(), io.y.ncols());
        if io.y.nrows() != samples || r != model.inputs.len() || m != model.outputs.len() {
            return Err(IdentError::DimensionMismatch(format!(
                "the model has {} inputs and {} outputs, the data {r} and {m}",
                model.inputs.len(),
                model.outputs.len()
            )));
        }
        let mut u = Vec::with_capacity(samples * r);
        let mut y = Vec::with_capacity(samples * m);
        for k in 0..samples {
            u.extend(io.u.row(k).iter());
            y.extend(io.y.row(k).iter());
        }
        let w = (0..m)
            .map(|j| {
                let col = io.y.column(j);
                let mean = col.mean();
                let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / samples as f64;
                if var > 0.0 && var.is_finite() {
                    1.0 / var.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        Ok(Self {
            model,
            src: model.variable_sources()?,
            u,
            y,
            w,
            samples,
            n: model.order,
            r,
            m,
            rules: model.rules.len(),
            estimate_x0,
        })
    }

    fn per_rule(&self) -> usize {
        let (n, r, m) = (self.n, self.r, self.m);
        n * n + n * r + m * n + m * r
    }

    fn len(&self) -> usize {
        self.rules * self.per_rule() + if self.estimate_x0 { self.n } else { 0 }
    }

    /// θ from the model's matrices (row-major A, B, C, D per rule) and x̃_0.
    fn pack(&self, x0: &[f64]) -> Vec<f64> {
        let mut t = Vec::with_capacity(self.len());
        for rule in &self.model.rules {
            let ss = &rule.state_space;
            for mat in [&ss.a, &ss.b, &ss.c, &ss.d] {
                for i in 0..mat.nrows() {
                    t.extend(mat.row(i).iter());
                }
            }
        }
        if self.estimate_x0 {
            t.extend_from_slice(x0);
        }
        t
    }

    /// Write θ into a copy of the model; returns the model and x̃_0.
    fn unpack(&self, theta: &[f64]) -> (FuzzyModel, Vec<f64>) {
        let mut model = self.model.clone();
        let mut p = 0;
        for rule in &mut model.rules {
            let ss = &mut rule.state_space;
            for mat in [&mut ss.a, &mut ss.b, &mut ss.c, &mut ss.d] {
                let (rows, cols) = mat.shape();
                for i in 0..rows {
                    for j in 0..cols {
                        mat[(i, j)] = theta[p];
                        p += 1;
                    }
                }
            }
        }
        let x0 = if self.estimate_x0 {
            theta[p..p + self.n].to_vec()
        } else {
            vec![0.0; self.n]
        };
        (model, x0)
    }

    /// Weighted free-run residuals w_j (y_kj − ŷ_kj) into `out` (N·m, sample-major). Mirrors
    /// [`FuzzyModel::simulate_from`] in shared-state mode step for step. False if the
    /// simulation left the finite numbers.
    fn residuals(&self, theta: &[f64], x0_fixed: &[f64], out: &mut [f64]) -> bool {
        let (n, r, m, rules) = (self.n, self.r, self.m, self.rules);
        let pr = self.per_rule();
        let (oa, ob, oc, od) = (0, n * n, n * n + n * r, n * n + n * r + m * n);
        let mut x: Vec<f64> = if self.estimate_x0 {
            theta[rules * pr..rules * pr + n].to_vec()
        } else {
            x0_fixed.to_vec()
        };
        let mut next = vec![0.0; n];
        let mut local = vec![0.0; rules * m];
        let mut gamma = vec![1.0 / rules as f64; rules];
        let mut pre = vec![0.0; m];
        let mut z = vec![0.0; self.src.len()];
        let mut ev = self.model.antecedent.evaluator();
        for k in 0..self.samples {
            let uk = &self.u[k * r..(k + 1) * r];
            for i in 0..rules {
                let t = &theta[i * pr..(i + 1) * pr];
                for o in 0..m {
                    let c = &t[oc + o * n..oc + (o + 1) * n];
                    let d = &t[od + o * r..od + (o + 1) * r];
                    let mut v = 0.0;
                    for l in 0..n {
                        v += c[l] * x[l];
                    }
                    for q in 0..r {
                        v += d[q] * uk[q];
                    }
                    local[i * m + o] = v;
                }
            }
            if rules > 1 {
                pre.fill(0.0);
                for i in 0..rules {
                    for o in 0..m {
                        pre[o] += gamma[i] * local[i * m + o];
                    }
                }
                for (zi, s) in z.iter_mut().zip(&self.src) {
                    *zi = s.value(uk, &pre);
                }
                ev.activations(&z, &mut gamma);
            }
            let res = &mut out[k * m..(k + 1) * m];
            for o in 0..m {
                let mut v = 0.0;
                for i in 0..rules {
                    v += gamma[i] * local[i * m + o];
                }
                let e = self.w[o] * (self.y[k * m + o] - v);
                if !e.is_finite() {
                    return false;
                }
                res[o] = e;
            }
            next.fill(0.0);
            for i in 0..rules {
                let t = &theta[i * pr..(i + 1) * pr];
                let g = gamma[i];
                for row in 0..n {
                    let a = &t[oa + row * n..oa + (row + 1) * n];
                    let b = &t[ob + row * r..ob + (row + 1) * r];
                    let mut v = 0.0;
                    for l in 0..n {
                        v += a[l] * x[l];
                    }
                    for q in 0..r {
                        v += b[q] * uk[q];
                    }
                    next[row] += g * v;
                }
            }
            std::mem::swap(&mut x, &mut next);
        }
        true
    }

    /// [`Problem::residuals`] of a linear model (one rule) for [`LANES`] parameter vectors at
    /// once: `outs` (N·m per lane, lane after lane, as many lanes as fit) gets the residuals of
    /// `thetas[t]` in lane t, computed with exactly the operations of [`Problem::residuals`]
    /// (so the same numbers); the lanes are laid out side by side so the compiler can vectorise
    /// across them. Returns per lane whether the simulation stayed finite.
    fn residuals_lanes(&self, thetas: &[Vec<f64>; LANES], outs: &mut [f64]) -> [bool; LANES] {
        debug_assert!(self.rules == 1 && self.estimate_x0);
        let p = self.len();
        let th: Vec<[f64; LANES]> = (0..p)
            .map(|j| std::array::from_fn(|t| thetas[t][j]))
            .collect();
        // Compiled once more for the widest vectors the processor has (found at run time);
        // separate multiplies and adds, as the scalar code, so the same numbers.
        pulp::Arch::new().dispatch(LaneSim {
            prob: self,
            th: &th,
            outs,
        })
    }

    /// The loop of [`Problem::residuals_lanes`] (inlined into [`LaneSim`]'s dispatch).
    #[inline(always)]
    fn lanes_kernel(&self, th: &[[f64; LANES]], outs: &mut [f64]) -> [bool; LANES] {
        let (n, r, m) = (self.n, self.r, self.m);
        let (ob, oc, od) = (n * n, n * n + n * r, n * n + n * r + m * n);
        let (a, b, c, d) = (&th[..ob], &th[ob..oc], &th[oc..od], &th[od..od + m * r]);
        let mut x: Vec<[f64; LANES]> = th[self.per_rule()..self.per_rule() + n].to_vec();
        let mut next = vec![[0.0; LANES]; n];
        let mut ok = [true; LANES];
        let rows = self.samples * m;
        let used = (outs.len() / rows).min(LANES);
        for k in 0..self.samples {
            let uk = &self.u[k * r..(k + 1) * r];
            for o in 0..m {
                let v = lanes_row(&c[o * n..(o + 1) * n], &x, &d[o * r..(o + 1) * r], uk);
                let (w, y) = (self.w[o], self.y[k * m + o]);
                for t in 0..LANES {
                    let e = w * (y - v[t]);
                    ok[t] &= e.is_finite();
                    if t < used {
                        outs[t * rows + k * m + o] = e;
                    }
                }
            }
            for (row, nx) in next.iter_mut().enumerate() {
                *nx = lanes_row(
                    &a[row * n..(row + 1) * n],
                    &x,
                    &b[row * r..(row + 1) * r],
                    uk,
                );
            }
            std::mem::swap(&mut x, &mut next);
        }
        ok
    }

    /// Orthonormal basis (p × (p − n²)) of the parameter directions orthogonal to the tangent of
    /// the similarity orbit at θ: for T = I + εE, δA^i = EA^i − A^iE, δB^i = EB^i,
    /// δC^i = −C^iE, δD^i = 0, δx̃_0 = E x̃_0 (one E for all rules: the shared state).
    fn output_directions(&self, theta: &[f64]) -> DMatrix<f64> {
        let (n, r, m, pr) = (self.n, self.r, self.m, self.per_rule());
        let p = self.len();
        let k = n * n;
        if k >= p {
            return DMatrix::identity(p, p);
        }
        let (oa, ob, oc) = (0, n * n, n * n + n * r);
        let mut wide = DMatrix::zeros(p, k + p);
        for i in 0..n {
            for j in 0..n {
                let col = i * n + j;
                for rule in 0..self.rules {
                    let t = &theta[rule * pr..(rule + 1) * pr];
                    let base = rule * pr;
                    // (EA)_{ib} = A_{jb}; (AE)_{aj} = A_{ai}.
                    for b in 0..n {
                        wide[(base + oa + i * n + b, col)] += t[oa + j * n + b];
                    }
                    for a in 0..n {
                        wide[(base + oa + a * n + j, col)] -= t[oa + a * n + i];
                    }
                    for q in 0..r {
                        wide[(base + ob + i * r + q, col)] += t[ob + j * r + q];
                    }
                    for o in 0..m {
                        wide[(base + oc + o * n + j, col)] -= t[oc + o * n + i];
                    }
                }
                if self.estimate_x0 {
                    let x0 = self.rules * pr;
                    wide[(x0 + i, col)] += theta[x0 + j];
                }
            }
        }
        for i in 0..p {
            wide[(i, k + i)] = 1.0;
        }
        // Householder QR of [tangent | I]: the first n² columns of Q span the tangent (when it
        // has full rank), the rest is an orthonormal complement.
        let q = wide.qr().q();
        q.columns(k, p - k).into_owned()
    }

    /// Spectral radius of each rule's A in θ.
    fn radii(&self, theta: &[f64]) -> Vec<f64> {
        let (n, pr) = (self.n, self.per_rule());
        (0..self.rules)
            .map(|i| {
                let a = DMatrix::from_row_slice(n, n, &theta[i * pr..i * pr + n * n]);
                crate::ident::model::eigenvalues(&a)
                    .iter()
                    .map(|c| c.norm())
                    .fold(0.0, f64::max)
            })
            .collect()
    }
}

fn sum_sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

/// Refine `model` on `io` (see the module documentation). The returned model has the refined
/// matrices and, when estimated, `initial_state` set to x̃_0 of `io`'s first sample; its
/// training summary is left to the caller.
pub fn refine(
    model: &FuzzyModel,
    io: &IoData,
    settings: &RefineSettings,
) -> Result<(FuzzyModel, RefineSummary)> {
    check_settings(model, settings)?;
    let started = std::time::Instant::now();
    let prob = Problem::new(model, io, settings.estimate_initial_state)?;
    check_jacobian_size(&prob)?;
    let x0_start: Vec<f64> = if model.initial_state.len() == prob.n {
        model.initial_state.clone()
    } else {
        vec![0.0; prob.n]
    };
    let start = starting_iterate(&prob, &x0_start)?;
    let ridge = Ridge::new(&prob, &start.theta, settings.ridge);
    let initial_cost = start.fit;
    let separable = (prob.rules == 1 && prob.estimate_x0 && settings.ridge == 0.0)
        .then(|| Separable::new(&prob))
        .and_then(|sep| sep.project(&prob, &start.theta, false).map(|it| (sep, it)))
        // a least squares that cannot improve on the start's own B, D, x̃_0: the full one
        .filter(|(_, projected)| projected.cost <= start.cost);
    let (last, iterations, stopped) = match separable {
        Some((sep, projected)) => minimise_separable(&prob, &sep, projected, settings),
        None => minimise(&prob, start, &ridge, &x0_start, settings),
    };
    let p = prob.len();
    let per_sample = |c: f64| c / prob.samples as f64;
    tracing::debug!(
        parameters = p,
        samples = prob.samples,
        rules = prob.rules,
        order = prob.n,
        iterations,
        initial = per_sample(initial_cost),
        final_cost = per_sample(last.fit),
        seconds = started.elapsed().as_secs_f64(),
        "output-error refinement: {stopped}"
    );
    let (mut refined, x0) = prob.unpack(&last.theta);
    refined.initial_state = if settings.estimate_initial_state {
        x0
    } else {
        x0_start
    };
    Ok((
        refined,
        RefineSummary {
            parameters: p,
            iterations,
            initial_cost: per_sample(initial_cost),
            final_cost: per_sample(last.fit),
            stopped,
        },
    ))
}

/// Refuse a blended (non-shared-state) fuzzy model and a negative or non-finite ridge or
/// tolerance.
fn check_settings(model: &FuzzyModel, settings: &RefineSettings) -> Result<()> {
    if model.simulation != SimulationMode::SharedState && model.rules.len() > 1 {
        return Err(IdentError::InvalidSetting(
            "output-error refinement works on the shared-state simulation (eq. 5); use --simulation shared-state".into(),
        ));
    }
    if !(settings.ridge >= 0.0 && settings.ridge.is_finite()) {
        return Err(IdentError::InvalidSetting(format!(
            "the refinement ridge must be a non-negative number (got {})",
            settings.ridge
        )));
    }
    if !(settings.tolerance >= 0.0 && settings.tolerance.is_finite()) {
        return Err(IdentError::InvalidSetting(format!(
            "the refinement tolerance must be a non-negative number (got {})",
            settings.tolerance
        )));
    }
    Ok(())
}

/// Refuse a problem whose Jacobian would exceed [`MAX_JACOBIAN_BYTES`].
fn check_jacobian_size(prob: &Problem) -> Result<()> {
    let p = prob.len();
    let rows = prob.samples * prob.m;
    let bytes = rows.saturating_mul(p).saturating_mul(8);
    if bytes > MAX_JACOBIAN_BYTES {
        return Err(IdentError::InvalidSetting(format!(
            "output-error refinement would hold a {} MiB Jacobian ({} samples × {} outputs × {p} parameters); use fewer samples (a lower --rate or a shorter window), a lower order, or turn refinement off",
            bytes >> 20,
            prob.samples,
            prob.m
        )));
    }
    Ok(())
}

/// A point of the iteration: parameters θ, their weighted residuals, the data term Σ r² and
/// the cost (data term plus ridge penalty).
struct Iterate {
    theta: Vec<f64>,
    residuals: Vec<f64>,
    fit: f64,
    cost: f64,
    /// ΦᵀΦ of the separable least squares at θ's (A, C) ([`Separable::project`]).
    gram: Option<DMatrix<f64>>,
}

/// The model's own parameters as the first iterate (cost = data term: the penalty is zero
/// there); an error if its free run does not stay finite.
fn starting_iterate(prob: &Problem, x0_start: &[f64]) -> Result<Iterate> {
    let theta = prob.pack(x0_start);
    let mut r0 = vec![0.0; prob.samples * prob.m];
    if !prob.residuals(&theta, x0_start, &mut r0) {
        return Err(IdentError::InvalidSetting(
            "output-error refinement needs a model whose free run stays finite on the training data; lower the order or change s".into(),
        ));
    }
    let fit = sum_sq(&r0);
    Ok(Iterate {
        theta,
        residuals: r0,
        fit,
        cost: fit,
        gram: None,
    })
}

/// The ridge ρ‖θ − θ_0‖² over the rule matrices (the first `ridged` parameters; x̃_0 is not
/// ridged), ρ = ridge · N.
struct Ridge {
    theta0: Vec<f64>,
    rho: f64,
    ridged: usize,
}

impl Ridge {
    fn new(prob: &Problem, theta0: &[f64], ridge: f64) -> Self {
        Self {
            theta0: theta0.to_vec(),
            rho: ridge * prob.samples as f64,
            ridged: prob.rules * prob.per_rule(),
        }
    }

    /// The penalty at `t`.
    fn penalty(&self, t: &[f64]) -> f64 {
        self.rho
            * t[..self.ridged]
                .iter()
                .zip(&self.theta0)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
    }

    /// Add the penalty's Gauss–Newton terms at θ, in the reduced coordinates of `basis`, to
    /// JᵀJ and Jᵀr (nothing when ρ = 0).
    fn add_to(
        &self,
        basis: &DMatrix<f64>,
        theta: &[f64],
        jtj: &mut DMatrix<f64>,
        jtr: &mut DVector<f64>,
    ) {
        let (rho, ridged, p) = (self.rho, self.ridged, theta.len());
        if rho > 0.0 {
            // ρ‖θ − θ_0‖² over the rule matrices, in the reduced coordinates.
            let mut sq = basis.clone();
            sq.rows_mut(ridged, p - ridged).fill(0.0);
            let delta = DVector::from_iterator(
                p,
                (0..p).map(|i| {
                    if i < ridged {
                        theta[i] - self.theta0[i]
                    } else {
                        0.0
                    }
                }),
            );
            *jtj += sq.tr_mul(&sq) * rho;
            *jtr += sq.tr_mul(&delta) * rho;
        }
    }
}

/// Each rule's spectral-radius limit for accepted steps: 1, or where it started when it
/// started at or above 1.
fn radius_limits(prob: &Problem, theta: &[f64]) -> Vec<f64> {
    prob.radii(theta)
        .into_iter()
        .map(|rho| if rho < 1.0 { 1.0 } else { rho })
        .collect()
}

/// The stopping rule of both searches: converged after two accepted steps in a row that each
/// gain less than the tolerance (one small step can be followed by larger ones, e.g. when
/// rules that start equal begin to separate).
struct Convergence {
    small: usize,
    tolerance: f64,
}

impl Convergence {
    fn new(tolerance: f64) -> Self {
        Self {
            small: 0,
            tolerance,
        }
    }

    /// Record an accepted step's relative gain; true once converged.
    fn converged(&mut self, gain: f64) -> bool {
        self.small = if gain < self.tolerance {
            self.small + 1
        } else {
            0
        };
        self.small >= 2
    }
}

/// The state both searches start with: each rule's spectral-radius limit, the damping λ, the
/// iterations made, the stopping rule and the reason given if the iteration limit ends it.
struct Search {
    limits: Vec<f64>,
    lambda: f64,
    iterations: usize,
    small: Convergence,
    stopped: String,
}

impl Search {
    fn new(prob: &Problem, theta: &[f64], settings: &RefineSettings) -> Self {
        Self {
            limits: radius_limits(prob, theta),
            lambda: 1e-3,
            iterations: 0,
            small: Convergence::new(settings.tolerance),
            stopped: "iteration limit".to_string(),
        }
    }
}

/// Levenberg–Marquardt from `start` until convergence (two small gains in a row), no step
/// lowers the cost, or the iteration limit; returns the last accepted iterate, the Jacobian
/// evaluations made and why it stopped.
fn minimise(
    prob: &Problem,
    start: Iterate,
    ridge: &Ridge,
    x0_start: &[f64],
    settings: &RefineSettings,
) -> (Iterate, usize, String) {
    let mut it = start;
    let Search {
        limits,
        mut lambda,
        mut iterations,
        mut small,
        mut stopped,
    } = Search::new(prob, &it.theta, settings);
    // The Jacobian's buffer, reused: q = p − n² (or p) directions every iteration.
    let q = prob.output_directions(&it.theta).ncols();
    let mut jac = DMatrix::zeros(prob.samples * prob.m, q);
    while iterations < settings.max_iterations {
        iterations += 1;
        // Directions that change the outputs: the complement of the similarity-transform
        // tangent (x̃ ↦ T x̃ moves θ without changing ŷ), q = p − n² of them.
        let basis = prob.output_directions(&it.theta);
        jacobian(prob, &basis, &it, x0_start, &mut jac);
        let (mut jtj, mut jtr) = normal_equations(&jac, &it.residuals);
        ridge.add_to(&basis, &it.theta, &mut jtj, &mut jtr);
        let dmax = jtj.diagonal().iter().copied().fold(0.0, f64::max);
        if dmax <= 0.0 || !dmax.is_finite() {
            stopped = "no further decrease".into();
            break;
        }
        let step = StepSystem {
            jtj: &jtj,
            jtr: &jtr,
            basis: &basis,
            dmax,
        };
        let Some((next, gain)) =
            damped_step(prob, &step, &mut lambda, &it, &limits, ridge, x0_start)
        else {
            stopped = "no further decrease".into();
            break;
        };
        it = next;
        if small.converged(gain) {
            stopped = "converged".into();
            break;
        }
    }
    (it, iterations, stopped)
}

/// Separable least squares (variable projection) for a linear model with x̃_0 estimated: the
/// free run is linear in (B, D, x̃_0) given (A, C), so those are eliminated — solved exactly
/// by weighted least squares at every point ([`subspace::fit_input_matrices`]) — and
/// Levenberg–Marquardt runs over (A, C) alone, modulo the similarity transforms: m·n
/// nonlinear directions instead of the full parametrisation's n² + nr + mn + mr + n less n²
/// (Golub & Pereyra 1973; for state-space models Bruls, Chou, Haverkamp & Verhaegen 1999). The
/// Gauss–Newton system is the full one with (B, D, x̃_0) eliminated (its Schur complement;
/// Kaufman's approximation of the projected Jacobian), so each step is the best one over
/// (A, C) with the linear parameters following.
struct Separable {
    /// N × r inputs.
    u: DMatrix<f64>,
    /// N × m outputs, each times its weight.
    yw: DMatrix<f64>,
}

impl Separable {
    fn new(prob: &Problem) -> Self {
        let (n_s, r, m) = (prob.samples, prob.r, prob.m);
        Self {
            u: DMatrix::from_row_slice(n_s, r, &prob.u),
            yw: DMatrix::from_fn(n_s, m, |k, o| prob.w[o] * prob.y[k * m + o]),
        }
    }

    /// `theta` with (B, D, x̃_0) replaced by the weighted least squares given its (A, C), and
    /// its residuals; `None` when the fit fails or the free run leaves the finite numbers (at
    /// the start the full refinement is used then). `polish`: the fit's refinement from the
    /// simulated residual even where it is well conditioned.
    fn project(&self, prob: &Problem, theta: &[f64], polish: bool) -> Option<Iterate> {
        let (n, r, m) = (prob.n, prob.r, prob.m);
        let (ob, oc, od, ox) = (n * n, n * n + n * r, n * n + n * r + m * n, prob.per_rule());
        let a = DMatrix::from_row_slice(n, n, &theta[..ob]);
        let cw = DMatrix::from_fn(m, n, |o, l| prob.w[o] * theta[oc + o * n + l]);
        let ((b, dw, x0), gram) =
            super::subspace::fit_input_matrices_gram(&a, &cw, &self.u, &self.yw, polish).ok()?;
        let mut theta = theta.to_vec();
        for i in 0..n {
            for q in 0..r {
                theta[ob + i * r + q] = b[(i, q)];
            }
        }
        for o in 0..m {
            for q in 0..r {
                theta[od + o * r + q] = dw[(o, q)] / prob.w[o];
            }
        }
        theta[ox..ox + n].copy_from_slice(x0.as_slice());
        if !theta.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut residuals = vec![0.0; prob.samples * m];
        if !prob.residuals(&theta, &[], &mut residuals) {
            return None;
        }
        let fit = sum_sq(&residuals);
        Some(Iterate {
            theta,
            residuals,
            fit,
            cost: fit,
            gram: Some(gram),
        })
    }

    /// The Gauss–Newton system (JᵀJ, Jᵀr) of [`Separable::directions`]' basis at `it` (a
    /// projected iterate, its ΦᵀΦ `gram`), from the Jacobian `jac_a` of the (A, C) directions
    /// alone: the residual r = w(y − ŷ) is linear in (B, D, x̃_0) with regressor Φ (weighted
    /// outputs), so their columns of J are −Φ (a D entry's scaled by its output's weight), their
    /// block of JᵀJ is the least squares' own ΦᵀΦ and the cross block and their part of Jᵀr are
    /// −Φᵀ[J_a r] by the adjoint recursion ([`super::subspace::adjoint_products`]) — instead of
    /// simulating and multiplying out a column per linear parameter.
    fn normal_equations(
        &self,
        prob: &Problem,
        it: &Iterate,
        gram: &DMatrix<f64>,
        jac_a: &DMatrix<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let (n, r, m) = (prob.n, prob.r, prob.m);
        let (ob, oc, od, ox) = (n * n, n * n + n * r, n * n + n * r + m * n, prob.per_rule());
        let qa = jac_a.ncols();
        // per linear parameter in the basis' order (B, D, x̃_0): its Φ column and scale
        let linear: Vec<(usize, f64)> = (ob..oc)
            .map(|t| {
                let (i, q) = ((t - ob) / r, (t - ob) % r);
                (n + q * n + i, 1.0)
            })
            .chain((od..od + m * r).map(|t| {
                let (o, q) = ((t - od) / r, (t - od) % r);
                (n + n * r + q * m + o, prob.w[o])
            }))
            .chain((ox..ox + n).map(|t| (t - ox, 1.0)))
            .collect();
        let (jtj, jtr) = normal_equations(jac_a, &it.residuals);
        let a = DMatrix::from_row_slice(n, n, &it.theta[..ob]);
        let cw = DMatrix::from_fn(m, n, |o, l| prob.w[o] * it.theta[oc + o * n + l]);
        let mut v = DMatrix::zeros(jac_a.nrows(), qa + 1);
        v.columns_mut(0, qa).copy_from(jac_a);
        v.column_mut(qa).copy_from_slice(&it.residuals);
        let phi_v = super::subspace::adjoint_products(&a, &cw, &self.u, &v);
        let q = qa + linear.len();
        let mut h = DMatrix::zeros(q, q);
        let mut g = DVector::zeros(q);
        h.view_mut((0, 0), (qa, qa)).copy_from(&jtj);
        g.rows_mut(0, qa).copy_from(&jtr);
        for (c, &(pc, sc)) in linear.iter().enumerate() {
            for j in 0..qa {
                let v = -sc * phi_v[(pc, j)];
                h[(j, qa + c)] = v;
                h[(qa + c, j)] = v;
            }
            for (c2, &(pc2, sc2)) in linear.iter().enumerate() {
                h[(qa + c, qa + c2)] = sc * sc2 * gram[(pc, pc2)];
            }
            g[qa + c] = -sc * phi_v[(pc, qa)];
        }
        (h, g)
    }

    /// Directions of the separable problem in θ (p × (q_a + p_lin)) and q_a: first an
    /// orthonormal basis of the (A, C) directions orthogonal to the similarity orbit's tangent
    /// δA = EA − AE, δC = −CE (m·n of them when (C, A) is observable), then the unit vectors
    /// of the linear parameters (B, D, x̃_0).
    fn directions(prob: &Problem, theta: &[f64]) -> (DMatrix<f64>, usize) {
        let (n, r, m) = (prob.n, prob.r, prob.m);
        let (oc, od) = (n * n + n * r, n * n + n * r + m * n);
        let p = prob.len();
        let k = n * n;
        let ac = n * n + m * n;
        // (A, C) index → θ index
        let at = |i: usize| if i < k { i } else { oc + (i - k) };
        let mut wide = DMatrix::zeros(ac, k + ac);
        for i in 0..n {
            for j in 0..n {
                let col = i * n + j;
                for b in 0..n {
                    wide[(i * n + b, col)] += theta[j * n + b];
                }
                for a in 0..n {
                    wide[(a * n + j, col)] -= theta[a * n + i];
                }
                for o in 0..m {
                    wide[(k + o * n + j, col)] -= theta[oc + o * n + i];
                }
            }
        }
        for i in 0..ac {
            wide[(i, k + i)] = 1.0;
        }
        let q = wide.qr().q();
        let qa = ac - k;
        let linear: Vec<usize> = (n * n..oc).chain(od..p).collect();
        let mut basis = DMatrix::zeros(p, qa + linear.len());
        for c in 0..qa {
            for i in 0..ac {
                basis[(at(i), c)] = q[(i, k + c)];
            }
        }
        for (c, &i) in linear.iter().enumerate() {
            basis[(i, qa + c)] = 1.0;
        }
        (basis, qa)
    }
}

/// Levenberg–Marquardt over (A, C) of the separable problem ([`Separable`]), from a projected
/// start, until two small gains in a row, no step lowers the cost, or the iteration limit; a
/// step is accepted as in [`minimise`] (lower cost, spectral radius below its limit).
fn minimise_separable(
    prob: &Problem,
    sep: &Separable,
    start: Iterate,
    settings: &RefineSettings,
) -> (Iterate, usize, String) {
    let mut it = start;
    let Search {
        limits,
        mut lambda,
        mut iterations,
        mut small,
        mut stopped,
    } = Search::new(prob, &it.theta, settings);
    let rows = prob.samples * prob.m;
    let mut jac_a = DMatrix::zeros(rows, prob.m * prob.n);
    while iterations < settings.max_iterations {
        iterations += 1;
        let (basis, qa) = Separable::directions(prob, &it.theta);
        let reduced = basis.columns(0, qa).into_owned();
        let (h, g) = match it.gram.as_ref() {
            Some(gram) => {
                if jac_a.ncols() != qa {
                    jac_a = DMatrix::zeros(rows, qa);
                }
                jacobian(prob, &reduced, &it, &[], &mut jac_a);
                sep.normal_equations(prob, &it, gram, &jac_a)
            }
            None => {
                // m·n directions of (A, C) and the linear parameters': p − n² in all
                let mut jac = DMatrix::zeros(rows, basis.ncols());
                jacobian(prob, &basis, &it, &[], &mut jac);
                normal_equations(&jac, &it.residuals)
            }
        };
        let Some((s, gr)) = eliminate_linear(&h, &g, qa) else {
            stopped = "no further decrease".into();
            break;
        };
        let dmax = s.diagonal().iter().copied().fold(0.0, f64::max);
        if dmax <= 0.0 || !dmax.is_finite() {
            stopped = "no further decrease".into();
            break;
        }
        let Some((next, gain)) = separable_step(
            prob,
            sep,
            (&s, &gr, &reduced, dmax),
            &mut lambda,
            &it,
            &limits,
        ) else {
            stopped = "no further decrease".into();
            break;
        };
        it = next;
        if small.converged(gain) {
            stopped = "converged".into();
            break;
        }
    }
    // The search's candidates solve the linear part to the normal equations' accuracy; the
    // result gets the refined least squares.
    if let Some(polished) = sep.project(prob, &it.theta, true) {
        if polished.cost <= it.cost {
            it = polished;
        }
    }
    (it, iterations, stopped)
}

/// The Gauss–Newton system over the first `qa` coordinates with the rest eliminated: the Schur
/// complement H_aa − H_ab H_bb⁺ H_ba and g_a − H_ab H_bb⁺ g_b, with H_bb equilibrated and its
/// pseudo-inverse from its eigendecomposition (eigenvalues below 10⁻¹⁰ of the largest
/// dropped): the linear parameters can be exactly dependent — an affine input's B column, its
/// D column and x̃_0 trade a constant between them — and their redundant directions then carry
/// no information about A and C. `None` when H_bb has no positive eigenvalue or a result is
/// not finite.
fn eliminate_linear(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    qa: usize,
) -> Option<(DMatrix<f64>, DVector<f64>)> {
    let q = h.nrows();
    let lin = q - qa;
    let scale: Vec<f64> = (0..lin)
        .map(|i| {
            let v = h[(qa + i, qa + i)];
            if v > 0.0 && v.is_finite() {
                v.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let hbb = DMatrix::from_fn(lin, lin, |i, j| h[(qa + i, qa + j)] / (scale[i] * scale[j]));
    if !hbb.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eig = nalgebra::SymmetricEigen::new(hbb);
    let top = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    if top <= 0.0 || !top.is_finite() {
        return None;
    }
    // [H_ba g_b] in the scaled coordinates, then Vᵀ·, Λ⁺·, V·
    let rhs = DMatrix::from_fn(lin, qa + 1, |i, j| {
        let v = if j < qa { h[(qa + i, j)] } else { g[qa + i] };
        v / scale[i]
    });
    let mut coef = eig.eigenvectors.tr_mul(&rhs);
    for (k, &ev) in eig.eigenvalues.iter().enumerate() {
        let inv = if ev > 1e-10 * top { 1.0 / ev } else { 0.0 };
        coef.row_mut(k).scale_mut(inv);
    }
    let sol = &eig.eigenvectors * coef;
    let mut s = h.view((0, 0), (qa, qa)).into_owned();
    let mut gr = g.rows(0, qa).into_owned();
    for i in 0..qa {
        for t in 0..lin {
            let hit = h[(i, qa + t)] / scale[t];
            for j in 0..qa {
                s[(i, j)] -= hit * sol[(t, j)];
            }
            gr[i] -= hit * sol[(t, qa)];
        }
    }
    let s = (&s + s.transpose()) * 0.5;
    (s.iter().chain(gr.iter()).all(|v| v.is_finite())).then_some((s, gr))
}

/// Raise λ until a step over (A, C) with the linear parameters re-solved lowers the cost and
/// keeps the spectral radius below its limit ([`damped_step`]'s rule); the accepted iterate and
/// its relative gain, or `None` once λ reaches 10¹².
fn separable_step(
    prob: &Problem,
    sep: &Separable,
    (s, gr, reduced, dmax): (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>, f64),
    lambda: &mut f64,
    it: &Iterate,
    limits: &[f64],
) -> Option<(Iterate, f64)> {
    let qa = s.nrows();
    while *lambda < 1e12 {
        let mut h = s.clone();
        for i in 0..qa {
            h[(i, i)] += *lambda * h[(i, i)].max(1e-12 * dmax);
        }
        let Some(ch) = h.cholesky() else {
            *lambda *= 4.0;
            continue;
        };
        let step = reduced * ch.solve(&(-gr));
        let cand: Vec<f64> = it
            .theta
            .iter()
            .zip(step.iter())
            .map(|(a, b)| a + b)
            .collect();
        let stable = prob
            .radii(&cand)
            .iter()
            .zip(limits)
            .all(|(rho, lim)| rho < lim);
        if let Some(next) = stable.then(|| sep.project(prob, &cand, false)).flatten() {
            if next.cost < it.cost {
                let gain = (it.cost - next.cost) / it.cost;
                *lambda = (*lambda / 3.0).max(1e-9);
                return Some((next, gain));
            }
        }
        *lambda *= 4.0;
    }
    None
}

/// Forward-difference Jacobian (N·m × q) of the residuals along each column of `basis`, one
/// simulation each (a linear model's [`LANES`] at a time), on all cores, into `jac`; a
/// direction whose simulation leaves the finite numbers gets a zero column.
fn jacobian(
    prob: &Problem,
    basis: &DMatrix<f64>,
    it: &Iterate,
    x0_start: &[f64],
    jac: &mut DMatrix<f64>,
) {
    let (theta, r0) = (&it.theta, &it.residuals);
    let p = prob.len();
    let rows = prob.samples * prob.m;
    let q = basis.ncols();
    debug_assert_eq!(jac.shape(), (rows, q));
    let scale = 1e-7 * (1.0 + (sum_sq(theta) / p as f64).sqrt());
    let perturbed = |j: usize| -> Vec<f64> {
        theta
            .iter()
            .zip(basis.column(j).iter())
            .map(|(a, d)| a + scale * d)
            .collect()
    };
    let difference = |rj: &mut [f64], ok: bool| {
        if ok {
            for (a, b) in rj.iter_mut().zip(r0) {
                *a = (*a - *b) / scale;
            }
        } else {
            rj.fill(0.0);
        }
    };
    if prob.rules == 1 && prob.estimate_x0 {
        // A linear model: LANES directions per simulation (the same numbers, vectorised).
        jac.as_mut_slice()
            .par_chunks_mut(rows * LANES)
            .enumerate()
            .for_each(|(chunk, cols)| {
                let thetas: [Vec<f64>; LANES] = std::array::from_fn(|t| {
                    let j = chunk * LANES + t;
                    if j < q {
                        perturbed(j)
                    } else {
                        theta.clone()
                    }
                });
                let ok = prob.residuals_lanes(&thetas, cols);
                for (t, rj) in cols.chunks_mut(rows).enumerate() {
                    difference(rj, ok[t]);
                }
            });
    } else {
        jac.as_mut_slice()
            .par_chunks_mut(rows)
            .enumerate()
            .for_each(|(j, rj)| {
                let ok = prob.residuals(&perturbed(j), x0_start, rj);
                difference(rj, ok);
            });
    }
}

/// Directions simulated side by side in the Jacobian of a linear model.
const LANES: usize = 8;

/// JᵀJ (on both cores, two halves of the rows: [`gram`]) and Jᵀr.
fn normal_equations(jac: &DMatrix<f64>, r0: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
    let rows = jac.nrows();
    let half = rows / 2;
    let (top, bottom) = rayon::join(|| gram(jac, 0, half), || gram(jac, half, rows - half));
    let jtj = top + bottom;
    let jtr = jac.tr_mul(&DVector::from_column_slice(r0));
    (jtj, jtr)
}

/// Rows of J read together by [`gram`] (a multiple of 8; 512 rows of 50 columns fit a core's
/// second-level cache).
const GRAM_ROWS: usize = 512;

/// Jᵀ J over rows `r0..r0 + len` of J: every entry summed exactly as nalgebra's `dot` (and so
/// `tr_mul`) sums it — eight interleaved partial sums over the whole groups of eight rows,
/// combined as (s0 + s4) + (s1 + s5) + …, then the remaining rows one by one — so the numbers
/// are the same, but the columns are read in cache-sized blocks of rows instead of once per
/// entry, and the lower triangle is the mirror of the upper one (a product commutes exactly).
/// `tr_mul` took a third of a refinement's time.
fn gram(jac: &DMatrix<f64>, r0: usize, len: usize) -> DMatrix<f64> {
    // Compiled for the widest vectors the processor has (separate multiplies and adds).
    pulp::Arch::new().dispatch(Gram { jac, r0, len })
}

/// [`gram_kernel`] under [`pulp::Arch::dispatch`].
struct Gram<'a> {
    jac: &'a DMatrix<f64>,
    r0: usize,
    len: usize,
}

impl pulp::WithSimd for Gram<'_> {
    type Output = DMatrix<f64>;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        gram_kernel(self.jac, self.r0, self.len)
    }
}

/// The loop of [`gram`].
#[inline(always)]
fn gram_kernel(jac: &DMatrix<f64>, r0: usize, len: usize) -> DMatrix<f64> {
    let (rows, q) = jac.shape();
    let data = jac.as_slice();
    let col = |j: usize| &data[j * rows + r0..j * rows + r0 + len];
    let whole = len / 8 * 8;
    let mut acc = vec![[0.0f64; 8]; q * (q + 1) / 2];
    let mut b0 = 0;
    while b0 < whole {
        let b1 = (b0 + GRAM_ROWS).min(whole);
        let mut pair = 0;
        for i in 0..q {
            let ci = &col(i)[b0..b1];
            for j in i..q {
                let cj = &col(j)[b0..b1];
                let mut a = acc[pair];
                for (x, y) in ci.chunks_exact(8).zip(cj.chunks_exact(8)) {
                    for l in 0..8 {
                        a[l] += x[l] * y[l];
                    }
                }
                acc[pair] = a;
                pair += 1;
            }
        }
        b0 = b1;
    }
    let mut g = DMatrix::zeros(q, q);
    let mut pair = 0;
    for i in 0..q {
        for j in i..q {
            let a = &acc[pair];
            let mut res = 0.0;
            res += a[0] + a[4];
            res += a[1] + a[5];
            res += a[2] + a[6];
            res += a[3] + a[7];
            for (x, y) in col(i)[whole..].iter().zip(&col(j)[whole..]) {
                res += x * y;
            }
            g[(i, j)] = res;
            g[(j, i)] = res;
            pair += 1;
        }
    }
    g
}

/// The Gauss–Newton system of one iteration, in the reduced coordinates of `basis`; `dmax`
/// is the largest diagonal entry of JᵀJ.
struct StepSystem<'a> {
    jtj: &'a DMatrix<f64>,
    jtr: &'a DVector<f64>,
    basis: &'a DMatrix<f64>,
    dmax: f64,
}

/// Raise the damping λ from its current value until a step lowers the cost and keeps every
/// rule's spectral radius below its limit; the accepted iterate and its relative gain, or
/// `None` once λ reaches 10¹². λ is left where the search ended (lowered after a success).
fn damped_step(
    prob: &Problem,
    sys: &StepSystem,
    lambda: &mut f64,
    it: &Iterate,
    limits: &[f64],
    ridge: &Ridge,
    x0_start: &[f64],
) -> Option<(Iterate, f64)> {
    let rows = prob.samples * prob.m;
    let q = sys.basis.ncols();
    while *lambda < 1e12 {
        let mut h = sys.jtj.clone();
        for i in 0..q {
            h[(i, i)] += *lambda * h[(i, i)].max(1e-12 * sys.dmax);
        }
        let step = match h.cholesky() {
            Some(ch) => sys.basis * ch.solve(&(-sys.jtr)),
            None => {
                *lambda *= 4.0;
                continue;
            }
        };
        let cand: Vec<f64> = it
            .theta
            .iter()
            .zip(step.iter())
            .map(|(a, b)| a + b)
            .collect();
        let mut rc = vec![0.0; rows];
        let ok = prob.residuals(&cand, x0_start, &mut rc)
            && prob
                .radii(&cand)
                .iter()
                .zip(limits)
                .all(|(rho, lim)| rho < lim);
        let f = if ok { sum_sq(&rc) } else { f64::INFINITY };
        let c = f + ridge.penalty(&cand);
        if c < it.cost {
            let gain = (it.cost - c) / it.cost;
            *lambda = (*lambda / 3.0).max(1e-9);
            let next = Iterate {
                theta: cand,
                residuals: rc,
                fit: f,
                cost: c,
                gram: None,
            };
            return Some((next, gain));
        }
        *lambda *= 4.0;
    }
    None
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::ident::{self, AntecedentStructure, IdentifySettings};

    /// y = x1 + noise of a stable second-order plant (poles of z² − 1.5z + 0.7) driven by a
    /// random ±1 input: channels `u`, `y`.
    pub(crate) fn second_order(n: usize, seed: u64) -> crate::data::Dataset {
        let mut v = DMatrix::zeros(n, 2);
        let (mut x1, mut x2) = (0.0f64, 0.0f64);
        let mut s = seed;
        for k in 0..n {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = if (s >> 33) & 1 == 1 { 1.0 } else { -1.0 };
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2;
            v[(k, 0)] = u;
            v[(k, 1)] = x1 + noise;
            let n1 = 1.5 * x1 - 0.7 * x2 + u;
            x2 = x1;
            x1 = n1;
        }
        crate::data::Dataset {
            sample_time: 1.0,
            start_time: 0.0,
            channels: vec![
                crate::data::Channel {
                    name: "u".into(),
                    unit: String::new(),
                },
                crate::data::Channel {
                    name: "y".into(),
                    unit: String::new(),
                },
            ],
            values: v,
            provenance: "test".into(),
        }
    }

    #[test]
    fn residuals_match_the_model_simulation() {
        // Plain channels, a derived variable (input minus output) and Gustafson–Kessel sets:
        // the refinement's own simulation must match the model's in every case.
        let data = second_order(300, 1);
        for (vars, clustering) in [
            (vec!["y", "u"], crate::ident::Clustering::Fcm),
            (vec!["u-y"], crate::ident::Clustering::Fcm),
            (vec!["y", "u"], crate::ident::Clustering::Gk),
        ] {
            let mut s = IdentifySettings {
                s: 3,
                alpha: 6,
                beta: 6,
                order: Some(2),
                ..IdentifySettings::default()
            };
            s.antecedent.structure = AntecedentStructure::Joint;
            s.antecedent.groups = vec![vars.iter().map(|v| v.to_string()).collect()];
            s.antecedent.clustering = clustering;
            let model = ident::identify(&data, &["u"], &["y"], &s).unwrap();
            assert_eq!(model.antecedent.clustering, clustering);
            assert_eq!(
                model.antecedent.groups[0].norms.len(),
                if clustering == crate::ident::Clustering::Gk {
                    2
                } else {
                    0
                }
            );
            let io = model.io_data(&data).unwrap();
            let prob = Problem::new(&model, &io, false).unwrap();
            let theta = prob.pack(&[0.0, 0.0]);
            let mut r = vec![0.0; 300];
            assert!(prob.residuals(&theta, &[0.0, 0.0], &mut r));
            let sim = model.simulate(&io.u).unwrap();
            for k in 0..300 {
                let e = prob.w[0] * (io.y[(k, 0)] - sim[(k, 0)]);
                assert!(
                    (e - r[k]).abs() < 1e-9 * (1.0 + e.abs()),
                    "{vars:?} {clustering:?} k {k}: {e} vs {}",
                    r[k]
                );
            }
            // The model file round-trips with its antecedent (norms, derived variables).
            let back = crate::ident::FuzzyModel::from_json(&model.to_json().unwrap()).unwrap();
            let again = back.simulate(&io.u).unwrap();
            assert!((again - &sim).amax() < 1e-9 * (1.0 + sim.amax()));
        }
    }

    /// The linear OKID/ERA model (s 2, α = β 6, n 2) of [`second_order`] data, and the data.
    fn linear_second_order(n: usize, seed: u64) -> (FuzzyModel, IoData) {
        let data = second_order(n, seed);
        let mut s = IdentifySettings {
            s: 2,
            alpha: 6,
            beta: 6,
            order: Some(2),
            ..IdentifySettings::default()
        };
        s.antecedent.structure = AntecedentStructure::Linear;
        let model = ident::identify(&data, &["u"], &["y"], &s).unwrap();
        let io = model.io_data(&data).unwrap();
        (model, io)
    }

    #[test]
    fn refinement_lowers_the_free_run_error_and_keeps_stability() {
        let (model, io) = linear_second_order(400, 7);
        let (refined, summary) = refine(&model, &io, &RefineSettings::default()).unwrap();
        assert!(summary.final_cost <= summary.initial_cost);
        assert!(refined.rules[0].state_space.spectral_radius() < 1.0);
        // The true plant: poles of z² − 1.5z + 0.7, |p| = sqrt(0.7).
        let rho = refined.rules[0].state_space.spectral_radius();
        assert!((rho - 0.7f64.sqrt()).abs() < 0.02, "spectral radius {rho}");
        assert_eq!(refined.initial_state.len(), 2);
    }

    #[test]
    fn side_by_side_simulations_and_the_blocked_gram_give_the_same_numbers() {
        // The linear fast paths must reproduce the general ones bit for bit: the refinement's
        // path (and so every `--auto` choice) may not depend on which one ran.
        let (model, io) = linear_second_order(1003, 3);
        let prob = Problem::new(&model, &io, true).unwrap();
        let base = prob.pack(&[0.3, -0.2]);
        let rows = prob.samples * prob.m;
        let thetas: [Vec<f64>; LANES] = std::array::from_fn(|t| {
            let mut th = base.clone();
            th[t % base.len()] += 1e-3 * (t + 1) as f64;
            th
        });
        // Fewer lanes than LANES in the buffer: the others are simulated and not written.
        let used = LANES - 1;
        let mut outs = vec![f64::NAN; rows * used];
        let ok = prob.residuals_lanes(&thetas, &mut outs);
        for (t, theta) in thetas.iter().enumerate().take(used) {
            let mut one = vec![0.0; rows];
            assert_eq!(ok[t], prob.residuals(theta, &[], &mut one));
            assert_eq!(&outs[t * rows..(t + 1) * rows], &one[..], "lane {t}");
        }
        // JᵀJ over both halves of an odd row count, against nalgebra's tr_mul.
        let jac = DMatrix::from_fn(rows, 7, |i, j| ((i * 31 + j * 17) % 97) as f64 / 97.0 - 0.4);
        for (r0, len) in [(0, rows / 2), (rows / 2, rows - rows / 2), (0, 5)] {
            let v = jac.rows(r0, len);
            assert_eq!(gram(&jac, r0, len), v.tr_mul(&v), "rows {r0}..{}", r0 + len);
        }
    }

    /// A two-input, two-output third-order plant under random steps, outputs of different
    /// scales (so the residual weights differ), identified as a linear model of order 3.
    fn linear_mimo(n: usize, seed: u64) -> (FuzzyModel, IoData) {
        let mut s = seed;
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut v = DMatrix::zeros(n, 4);
        let (mut x, mut u) = ([0.0f64; 3], [0.0f64; 2]);
        for k in 0..n {
            if k % 7 == 0 {
                u = [next().signum(), next()];
            }
            v[(k, 0)] = u[0];
            v[(k, 1)] = u[1];
            v[(k, 2)] = x[0] + 0.2 * x[2] + 0.05 * next();
            v[(k, 3)] = 30.0 * (x[1] - 0.1 * u[1]) + 0.5 * next();
            x = [
                0.8 * x[0] + 0.1 * x[1] + 0.5 * u[0],
                -0.2 * x[0] + 0.7 * x[1] + 0.3 * u[1],
                0.5 * x[2] + 0.4 * u[0] - 0.2 * u[1],
            ];
        }
        let channel = |name: &str| crate::data::Channel {
            name: name.into(),
            unit: String::new(),
        };
        let data = crate::data::Dataset {
            sample_time: 1.0,
            start_time: 0.0,
            channels: ["u1", "u2", "y1", "y2"].map(channel).to_vec(),
            values: v,
            provenance: "test".into(),
        };
        let mut settings = IdentifySettings {
            s: 2,
            alpha: 6,
            beta: 6,
            order: Some(3),
            ..IdentifySettings::default()
        };
        settings.antecedent.structure = AntecedentStructure::Linear;
        let model = ident::identify(&data, &["u1", "u2"], &["y1", "y2"], &settings).unwrap();
        let io = model.io_data(&data).unwrap();
        (model, io)
    }

    #[test]
    fn the_separable_normal_equations_are_the_finite_difference_ones() {
        // The linear parameters' columns of J taken from the least squares' regressor (its
        // ΦᵀΦ and the adjoint products) must give the system the simulated differences give.
        let (mut model, io) = linear_mimo(700, 11);
        model.rules[0].state_space.a *= 0.98;
        let prob = Problem::new(&model, &io, true).unwrap();
        assert!(prob.w[0] != prob.w[1], "weights {:?}", prob.w);
        let sep = Separable::new(&prob);
        let start = starting_iterate(&prob, &[0.0; 3]).unwrap();
        let it = sep.project(&prob, &start.theta, false).unwrap();
        let (basis, qa) = Separable::directions(&prob, &it.theta);
        let rows = prob.samples * prob.m;
        let mut full = DMatrix::zeros(rows, basis.ncols());
        jacobian(&prob, &basis, &it, &[], &mut full);
        let (h0, g0) = normal_equations(&full, &it.residuals);
        let mut jac_a = DMatrix::zeros(rows, qa);
        jacobian(
            &prob,
            &basis.columns(0, qa).into_owned(),
            &it,
            &[],
            &mut jac_a,
        );
        let (h, g) = sep.normal_equations(&prob, &it, it.gram.as_ref().unwrap(), &jac_a);
        let dh = (&h - &h0).abs().max() / h0.abs().max();
        let dg = (&g - &g0).abs().max() / g0.abs().max();
        assert!(
            dh < 1e-6 && dg < 1e-6,
            "relative differences {dh:e}, {dg:e}"
        );
        // at the projected least squares the linear parameters' gradient vanishes
        let lin = g.rows(qa, g.len() - qa).abs().max();
        assert!(lin < 1e-6 * g.abs().max(), "{lin:e}");
    }

    #[test]
    fn the_separable_step_is_the_full_gauss_newton_step_over_a_and_c() {
        // Eliminating the linear parameters must give the (A, C) part of the full solution.
        let q = 7;
        let qa = 3;
        let m = DMatrix::from_fn(12, q, |i, j| (((i * 7 + j * 5) % 11) as f64 - 5.0) / 3.0);
        let h = m.tr_mul(&m) + DMatrix::identity(q, q) * 0.1;
        let g = DVector::from_fn(q, |i, _| (i as f64 - 2.5) * 0.7);
        let full = h.clone().cholesky().unwrap().solve(&(-&g));
        let (s, gr) = eliminate_linear(&h, &g, qa).unwrap();
        let reduced = s.cholesky().unwrap().solve(&(-gr));
        for i in 0..qa {
            assert!((reduced[i] - full[i]).abs() < 1e-10, "{reduced} vs {full}");
        }
        // Linear parameters that are exactly dependent (a repeated column of the Jacobian):
        // the step over the first block is the full minimum-norm solution's.
        let dep = DMatrix::from_fn(12, q + 1, |i, j| m[(i, j.min(q - 1))]);
        let hd = dep.tr_mul(&dep) + {
            let mut d = DMatrix::zeros(q + 1, q + 1);
            for i in 0..qa {
                d[(i, i)] = 0.1;
            }
            d
        };
        let gd = dep.tr_mul(&DVector::from_fn(12, |i, _| (i as f64 * 0.37).sin()));
        let full = hd.clone().svd(true, true).solve(&(-&gd), 1e-12).unwrap();
        let (s, gr) = eliminate_linear(&hd, &gd, qa).unwrap();
        let reduced = s.cholesky().unwrap().solve(&(-gr));
        for i in 0..qa {
            assert!((reduced[i] - full[i]).abs() < 1e-8, "{reduced} vs {full}");
        }
    }

    #[test]
    fn the_separable_refinement_forgets_the_rounding_of_its_start() {
        // From a start 3 % off in A, the refinement of a linear model must reach at least the
        // full parametrisation's cost, and starts 10⁻¹⁰ apart must end at the same model.
        let (mut model, io) = linear_second_order(400, 7);
        model.rules[0].state_space.a *= 0.97;
        let settings = RefineSettings::default();
        let (a, sa) = refine(&model, &io, &settings).unwrap();
        let prob = Problem::new(&model, &io, true).unwrap();
        let x0 = vec![0.0; prob.n];
        let start = starting_iterate(&prob, &x0).unwrap();
        let ridge = Ridge::new(&prob, &start.theta, 0.0);
        let (full, _, _) = minimise(&prob, start, &ridge, &x0, &settings);
        let full_cost = full.fit / prob.samples as f64;
        assert!(
            sa.final_cost <= full_cost * (1.0 + 1e-6),
            "{} vs {full_cost}",
            sa.final_cost
        );
        let mut nudged = model.clone();
        nudged.rules[0].state_space.a[(0, 0)] *= 1.0 + 1e-10;
        let (b, sb) = refine(&nudged, &io, &settings).unwrap();
        assert!((sa.final_cost - sb.final_cost).abs() <= 1e-9 * sa.final_cost);
        let (pa, pb) = (
            a.rules[0].state_space.spectral_radius(),
            b.rules[0].state_space.spectral_radius(),
        );
        assert!((pa - pb).abs() < 1e-7, "{pa} vs {pb}");
    }
}
