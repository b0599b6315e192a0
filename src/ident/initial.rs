//! The initial state of a free run on data that does not start at rest (beyond the paper).
//!
//! A free run (eq. 5) started from x = 0 on held-out data of a slow system is dominated by the
//! start-up transient: the data started wherever the vehicle was, the simulation at rest. MATLAB's
//! `compare` estimates the initial state for that reason; [`estimate`] does the same for a
//! [`FuzzyModel`], and [`initial_states`] gives what [`FuzzyModel::simulate_from`] needs for
//! each [`InitialState`] choice.
//!
//! # Cost
//! The free-run output error over the first W samples (the *window*; from sample s on, the
//! first sample every figure is scored on), each output weighted by
//! 1/σ_j with σ_j the standard deviation of output j over all of the given data (1 when that is
//! zero), so that all outputs count alike:
//! J(x₀) = (1/W) Σ_{k<W} Σ_j ((y_kj − ŷ_kj(x₀)) / σ_j)².
//!
//! # Window
//! W = min(N, max(10·n, T)) with n the model order, N the samples, and T the samples the slowest
//! rule's slowest mode takes to decay to 1 %: T = ⌈ln 0.01 / ln ρ⌉ with ρ the largest spectral
//! radius of the rules' A, capped at [`MAX_SETTLE`] = 2000 (also used when ρ ≥ 1). Past T the
//! initial state has (almost) no influence on the output, so later samples only add the model's
//! error with respect to the data to the fit; 10·n samples are kept at least so that a fast
//! model still has many more equations than unknowns. The rule depends on the model alone, not
//! on any dataset. At least n + 1 (and 2) samples are needed.
//!
//! # Solver
//! - **One rule** (a linear model): ŷ(k) = C A^k x₀ + ŷ_zero(k) exactly, so x₀ is the least
//!   squares solution of the weighted, stacked observability matrix [C; CA; …; CA^{W−1}]
//!   against y − ŷ_zero, by SVD (columns equilibrated first) with the singular values below
//!   max(rows, n) · ε · σ_max treated as zero: unobservable directions get zero.
//! - **Several rules**: the blend is nonlinear in x₀ (the activations may depend on the model's
//!   own outputs), so J is minimised by Levenberg–Marquardt with a central-difference Jacobian
//!   (one pair of window simulations per parameter, in parallel). The parameters are the shared
//!   state ([`SimulationMode::SharedState`]) or every rule's state
//!   ([`SimulationMode::ParallelStates`]). It starts from zero and from the *linear-style*
//!   solution: the same least squares as for one rule with the time-varying blended matrices
//!   Σγ^i(k)A^i, Σγ^i(k)C^i (shared) or the stacked γ^i(k)C^i(A^i)^k (parallel), the
//!   activations γ(k) taken from the measured data; the better of the two results is kept.
//!
//! # Fallback
//! A solution is accepted only if its cost over the window, evaluated by the model's own
//! simulation, is no higher than the zero state's, and its cost over all the given samples
//! (two more simulations) is no higher than the zero state's either; otherwise the zero state is returned
//! ([`Estimated::accepted`] false). So an estimated start is never worse than zero on the
//! window. A model whose free run from zero diverges within the window is an error (the
//! simulation's), and so is one whose free response from a nonzero state (one rule: C A^k; several
//! rules: the states next to zero of the difference Jacobian) overflows there
//! ([`IdentError::NonFinite`]); neither is an estimate.

use std::fmt;
use std::str::FromStr;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{IdentError, Result};
use super::model::{FuzzyModel, IoData, SimulationMode};

/// Where a free run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// Least squares on the first samples of the data ([`estimate`]); the default, as MATLAB's
    /// `compare`.
    #[default]
    Estimate,
    /// At rest, x = 0 (the paper; [`super::evaluate`]).
    Zero,
    /// The model's stored initial state of its training data ([`FuzzyModel::initial_state`]);
    /// zero when it has none.
    Model,
}

impl InitialState {
    /// All choices, in the order of the documentation.
    pub const ALL: [InitialState; 3] = [
        InitialState::Estimate,
        InitialState::Zero,
        InitialState::Model,
    ];

    /// "estimate", "zero" or "model" (the serde and [`FromStr`] names).
    pub fn as_str(self) -> &'static str {
        match self {
            InitialState::Estimate => "estimate",
            InitialState::Zero => "zero",
            InitialState::Model => "model",
        }
    }
}

impl fmt::Display for InitialState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for InitialState {
    type Err = IdentError;

    fn from_str(s: &str) -> Result<Self> {
        InitialState::ALL
            .into_iter()
            .find(|x| x.as_str() == s.trim())
            .ok_or_else(|| {
                IdentError::InvalidSetting(format!(
                    "unknown initial state `{s}`: use estimate (least squares on the first \
                     samples), zero (start at rest) or model (the model's training initial state)"
                ))
            })
    }
}

/// Decay that defines the window: the slowest mode has fallen to this fraction.
pub const DECAY: f64 = 0.01;
/// Cap of the decay time T in samples (also used when the model does not decay, ρ ≥ 1).
pub const MAX_SETTLE: usize = 2000;
/// Samples per state the window holds at least.
pub const SAMPLES_PER_STATE: usize = 10;
/// Levenberg–Marquardt iterations (Jacobian evaluations) at most, per start.
const MAX_ITERATIONS: usize = 50;

/// An estimated initial state and how it compares with zero.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimated {
    /// The states in [`FuzzyModel::simulate_from`]'s form: one per rule (in shared-state mode
    /// all equal).
    pub states: Vec<DVector<f64>>,
    /// Samples of the window W the states were fitted on (from the first sample).
    pub window: usize,
    /// Cost J over the window from the zero state.
    pub zero_cost: f64,
    /// Cost J over the window from [`Self::states`] (≤ `zero_cost`).
    pub cost: f64,
    /// False when no solution beat the zero state and `states` are zero.
    pub accepted: bool,
    /// Levenberg–Marquardt iterations made (0 for one rule: solved directly).
    pub iterations: usize,
    /// The free run over all the given samples from [`Self::states`] (N × m), when the check
    /// over all samples computed it; `None` otherwise.
    pub run: Option<DMatrix<f64>>,
}

/// The window W of [`estimate`] for `model` on `samples` samples (module docs).
pub fn window(model: &FuzzyModel, samples: usize) -> usize {
    let rho = model
        .rules
        .iter()
        .map(|r| r.state_space.spectral_radius())
        .fold(0.0, f64::max);
    let settle = if !(rho.is_finite() && rho < 1.0) {
        MAX_SETTLE
    } else if rho <= 0.0 {
        1
    } else {
        let t = (DECAY.ln() / rho.ln()).ceil();
        if t.is_finite() && t < MAX_SETTLE as f64 {
            (t as usize).max(1)
        } else {
            MAX_SETTLE
        }
    };
    samples.min((SAMPLES_PER_STATE * model.order).max(settle))
}

/// Least-squares initial state(s) of `model` on inputs `u` (N × r) and measured outputs `y`
/// (N × m): the free-run output error over the first W samples is minimised (module docs for
/// the window, the solver and the fallback to zero).
pub fn estimate(model: &FuzzyModel, u: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Estimated> {
    check_data(model, u, y)?;
    let n = model.order;
    let needed = (n + 1).max(2);
    if u.nrows() < needed {
        return Err(IdentError::TooFewSamples {
            what: format!("estimating the initial state of an order-{n} model"),
            needed,
            got: u.nrows(),
        });
    }
    check_matrices(model)?;
    let w = window(model, u.nrows());
    let prob = Problem::new(model, u, y, w);
    let zero = prob.zero_states();
    let r0 = prob.residuals(&zero)?;
    let zero_cost = prob.cost(&r0);
    let zero_result = |iterations| Estimated {
        states: zero.clone(),
        window: w,
        zero_cost,
        cost: zero_cost,
        accepted: false,
        iterations,
        run: None,
    };
    if n == 0 || zero_cost == 0.0 {
        return Ok(zero_result(0));
    }
    let (best, iterations) = if model.rules.len() == 1 {
        let o = prob.linear_observability()?;
        (solve_least_squares(&o, &r0), 0)
    } else {
        prob.nonlinear(&r0)?
    };
    let Some(p) = best else {
        return Ok(zero_result(iterations));
    };
    let states = prob.states_of(&p);
    let mut run = None;
    if w < u.nrows() {
        let (better, from_states) = no_worse_on_all_samples(&prob, u, y, &states, &zero);
        if !better {
            return Ok(zero_result(iterations));
        }
        run = from_states;
    }
    match prob.residuals(&states) {
        Ok(r) if prob.cost(&r) <= zero_cost => Ok(Estimated {
            cost: prob.cost(&r),
            states,
            window: w,
            zero_cost,
            accepted: true,
            iterations,
            run,
        }),
        _ => Ok(zero_result(iterations)),
    }
}

/// The initial states [`FuzzyModel::simulate_from`] needs for the choice `which` on inputs `u`
/// and measured outputs `y`, with the estimate behind them for [`InitialState::Estimate`].
pub fn initial_states(
    model: &FuzzyModel,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    which: InitialState,
) -> Result<(Vec<DVector<f64>>, Option<Estimated>)> {
    check_data(model, u, y)?;
    let zero = || vec![DVector::zeros(model.order); model.rules.len()];
    match which {
        InitialState::Zero => Ok((zero(), None)),
        InitialState::Model => {
            if model.initial_state.len() == model.order {
                let x = DVector::from_column_slice(&model.initial_state);
                Ok((vec![x; model.rules.len()], None))
            } else {
                Ok((zero(), None))
            }
        }
        InitialState::Estimate => {
            let e = estimate(model, u, y)?;
            Ok((e.states.clone(), Some(e)))
        }
    }
}

/// Whether the free run from `states` has a cost over all the samples no higher than from
/// `zero`: the window chooses the state, and the whole data confirms it, so an estimated start
/// is never worse than rest on the data it is scored on. Also the free run from `states` when
/// it is the better one (so that the caller need not repeat it).
fn no_worse_on_all_samples(
    prob: &Problem,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    states: &[DVector<f64>],
    zero: &[DVector<f64>],
) -> (bool, Option<DMatrix<f64>>) {
    // The same weights and first sample as the window's cost, over all rows, no copy of the
    // data, summed in sample order. The run from rest is stepped only until it meets the run
    // from `states` (FuzzyModel::simulate_beside); its cost sums that run's terms from there,
    // the same value as summing a whole run from rest.
    let term = |yk: &mut dyn Iterator<Item = f64>, k: usize| {
        yk.enumerate()
            .map(|(j, v)| (prob.weights[j] * (y[(k, j)] - v)).powi(2))
            .sum::<f64>()
    };
    let of_run = |sim: &DMatrix<f64>, k: usize| term(&mut sim.row(k).iter().copied(), k);
    // The run from rest's terms, kept only until it meets the other run.
    let mut rest_terms = Vec::new();
    let runs = prob.model.simulate_beside(u, states, zero, |k, yk| {
        if k >= prob.from {
            rest_terms.push(term(&mut yk.iter().copied(), k));
        }
    });
    let Ok(runs) = runs else {
        // Neither run exists (as two failed runs: both costs infinite).
        return (true, None);
    };
    let c = match &runs.main {
        Ok(sim) => (prob.from..y.nrows()).map(|k| of_run(sim, k)).sum::<f64>(),
        Err(_) => f64::INFINITY,
    };
    let c0 = match (&runs.reference, &runs.main) {
        (Ok(()), Ok(sim)) => rest_terms
            .iter()
            .copied()
            .chain((runs.same_from.max(prob.from)..y.nrows()).map(|k| of_run(sim, k)))
            .sum::<f64>(),
        // The main run failed before the runs met: the run from rest went on alone.
        (Ok(()), Err(_)) => rest_terms.iter().sum::<f64>(),
        (Err(_), _) => f64::INFINITY,
    };
    if c <= c0 {
        (true, runs.main.ok())
    } else {
        (false, None)
    }
}

fn check_data(model: &FuzzyModel, u: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<()> {
    if u.ncols() != model.r() || y.ncols() != model.m() || u.nrows() != y.nrows() {
        return Err(IdentError::DimensionMismatch(format!(
            "the model has {} inputs and {} outputs, the data {} and {} ({} and {} samples)",
            model.r(),
            model.m(),
            u.ncols(),
            y.ncols(),
            u.nrows(),
            y.nrows()
        )));
    }
    if model.rules.is_empty()
        || model
            .rules
            .iter()
            .any(|r| r.state_space.a.shape() != (model.order, model.order))
    {
        return Err(IdentError::DimensionMismatch(format!(
            "the model's rules do not all have order {}",
            model.order
        )));
    }
    let names = |c: &[crate::data::Channel], j: usize| {
        c.get(j).map_or_else(|| format!("#{j}"), |c| c.name.clone())
    };
    for (m, chans) in [(u, &model.inputs), (y, &model.outputs)] {
        for j in 0..m.ncols() {
            if let Some(k) = super::first_non_finite(m.column(j).as_slice()) {
                return Err(IdentError::NonFinite {
                    channel: names(chans, j),
                    sample: k,
                    value: format!("{}", m[(k, j)]),
                });
            }
        }
    }
    Ok(())
}

fn check_matrices(model: &FuzzyModel) -> Result<()> {
    for (i, rule) in model.rules.iter().enumerate() {
        let ss = &rule.state_space;
        if [&ss.a, &ss.b, &ss.c, &ss.d]
            .iter()
            .any(|m| m.iter().any(|v| !v.is_finite()))
        {
            return Err(IdentError::ModelFormat(format!(
                "rule {i} has a non-finite entry in A, B, C or D"
            )));
        }
    }
    Ok(())
}

/// x = O⁺ b with the columns of O equilibrated and singular values below
/// max(rows, cols) · ε · σ_max treated as zero; `None` when O or b is not finite.
fn solve_least_squares(o: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    if o.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    let norms: Vec<f64> = o.column_iter().map(|c| c.norm()).collect();
    let mut scaled = o.clone();
    for (j, nj) in norms.iter().enumerate() {
        if *nj > 0.0 {
            scaled.column_mut(j).unscale_mut(*nj);
        }
    }
    let svd = scaled.svd(true, true);
    let smax = svd.singular_values.iter().copied().fold(0.0, f64::max);
    if smax <= 0.0 {
        return Some(DVector::zeros(o.ncols()));
    }
    let tol = o.nrows().max(o.ncols()) as f64 * f64::EPSILON * smax;
    let mut x = svd.solve(b, tol).ok()?;
    for (xj, nj) in x.iter_mut().zip(&norms) {
        *xj = if *nj > 0.0 { *xj / nj } else { 0.0 };
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The window problem: inputs and outputs of the first W samples and the output weights.
struct Problem<'a> {
    model: &'a FuzzyModel,
    u: DMatrix<f64>,
    y: DMatrix<f64>,
    /// 1/σ_j per output.
    weights: Vec<f64>,
    shared: bool,
    /// The first sample of the cost: s, the first sample every figure is scored on.
    from: usize,
}

impl<'a> Problem<'a> {
    fn new(model: &'a FuzzyModel, u: &DMatrix<f64>, y: &DMatrix<f64>, w: usize) -> Self {
        let weights = y
            .column_iter()
            .map(|c| {
                let mean = c.mean();
                let var = c.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / c.len() as f64;
                let sd = var.sqrt();
                if sd > 0.0 && sd.is_finite() {
                    1.0 / sd
                } else {
                    1.0
                }
            })
            .collect();
        Self {
            model,
            u: u.rows(0, w).into_owned(),
            y: y.rows(0, w).into_owned(),
            weights,
            shared: model.simulation == SimulationMode::SharedState || model.rules.len() == 1,
            from: model.s().min(w.saturating_sub(2)),
        }
    }

    fn window(&self) -> usize {
        self.u.nrows()
    }

    /// Parameters: the shared state, or every rule's state stacked.
    fn parameters(&self) -> usize {
        if self.shared {
            self.model.order
        } else {
            self.model.order * self.model.rules.len()
        }
    }

    fn zero_states(&self) -> Vec<DVector<f64>> {
        vec![DVector::zeros(self.model.order); self.model.rules.len()]
    }

    fn states_of(&self, p: &DVector<f64>) -> Vec<DVector<f64>> {
        let n = self.model.order;
        (0..self.model.rules.len())
            .map(|i| {
                if self.shared {
                    p.clone()
                } else {
                    p.rows(i * n, n).into_owned()
                }
            })
            .collect()
    }

    /// Weighted free-run residuals over the window, k-major (W·m).
    fn residuals(&self, states: &[DVector<f64>]) -> Result<DVector<f64>> {
        let sim = self.model.simulate_from(&self.u, states)?;
        let m = self.y.ncols();
        Ok(DVector::from_fn(self.window() * m, |i, _| {
            let (k, j) = (i / m, i % m);
            if k < self.from {
                return 0.0;
            }
            self.weights[j] * (self.y[(k, j)] - sim[(k, j)])
        }))
    }

    fn cost(&self, r: &DVector<f64>) -> f64 {
        r.norm_squared() / self.window() as f64
    }

    /// Cost of parameters `p`, infinite when the simulation diverges.
    fn cost_of(&self, p: &DVector<f64>) -> (f64, Option<DVector<f64>>) {
        match self.residuals(&self.states_of(p)) {
            Ok(r) => {
                let c = self.cost(&r);
                if c.is_finite() {
                    (c, Some(r))
                } else {
                    (f64::INFINITY, None)
                }
            }
            Err(_) => (f64::INFINITY, None),
        }
    }

    /// Weighted stacked observability matrix of the single rule: row k·m + j is
    /// (C A^k)_j / σ_j. Errors when A^k overflows within the window.
    fn linear_observability(&self) -> Result<DMatrix<f64>> {
        let ss = &self.model.rules[0].state_space;
        let gamma = DMatrix::from_element(1, self.window(), 1.0);
        self.time_varying_observability(&[&ss.a], &[&ss.c], &gamma)
            .ok_or_else(|| self.diverged())
    }

    /// The error of a free response from a nonzero state that overflows within the window.
    fn diverged(&self) -> IdentError {
        IdentError::NonFinite {
            channel: "initial-state estimation (the model diverged: its free response from a \
                      nonzero state overflows within the window; check its stability)"
                .into(),
            sample: self.window(),
            value: "inf".into(),
        }
    }

    /// Observability matrix of the blend with activations `gamma` (R × W, column k = γ(k)):
    /// shared, row block k = Σγ^i(k)C^i · Π_{j<k} Σγ^i(j)A^i; parallel, column block i holds
    /// γ^i(k) C^i (A^i)^k. Weighted by 1/σ_j; `None` when it overflows.
    fn time_varying_observability(
        &self,
        a: &[&DMatrix<f64>],
        c: &[&DMatrix<f64>],
        gamma: &DMatrix<f64>,
    ) -> Option<DMatrix<f64>> {
        let (w, m, n) = (self.window(), self.y.ncols(), self.model.order);
        let rules = a.len();
        let mut o = DMatrix::zeros(w * m, self.parameters());
        let blend = |mats: &[&DMatrix<f64>], k: usize| {
            let mut out = DMatrix::zeros(mats[0].nrows(), mats[0].ncols());
            for (i, mi) in mats.iter().enumerate() {
                out += *mi * gamma[(i, k)];
            }
            out
        };
        if self.shared {
            let mut phi = DMatrix::<f64>::identity(n, n);
            for k in 0..w {
                let block = blend(c, k) * &phi;
                o.view_mut((k * m, 0), (m, n)).copy_from(&block);
                phi = blend(a, k) * phi;
                if phi.iter().any(|v| !v.is_finite()) {
                    return None;
                }
            }
        } else {
            for i in 0..rules {
                let mut ca = c[i].clone();
                for k in 0..w {
                    o.view_mut((k * m, i * n), (m, n))
                        .copy_from(&(&ca * gamma[(i, k)]));
                    ca = &ca * a[i];
                    if ca.iter().any(|v| !v.is_finite()) {
                        return None;
                    }
                }
            }
        }
        for (row, mut r) in o.row_iter_mut().enumerate() {
            r *= if row / m < self.from {
                0.0
            } else {
                self.weights[row % m]
            };
        }
        o.iter().all(|v| v.is_finite()).then_some(o)
    }

    /// The linear-style start of several rules: activations from the measured window data.
    fn linear_style_start(&self, r0: &DVector<f64>) -> Option<DVector<f64>> {
        let io = IoData {
            u: self.u.clone(),
            y: self.y.clone(),
        };
        let gamma = self.model.activations(&io).ok()?;
        let a: Vec<&DMatrix<f64>> = self.model.rules.iter().map(|r| &r.state_space.a).collect();
        let c: Vec<&DMatrix<f64>> = self.model.rules.iter().map(|r| &r.state_space.c).collect();
        let o = self.time_varying_observability(&a, &c, &gamma)?;
        solve_least_squares(&o, r0)
    }

    /// Levenberg–Marquardt from zero and from the linear-style start; the best parameters
    /// (`None` when nothing beat zero) and the iterations made. An error when the free
    /// response from states next to zero already overflows (no Jacobian at zero).
    fn nonlinear(&self, r0: &DVector<f64>) -> Result<(Option<DVector<f64>>, usize)> {
        let p = self.parameters();
        let zero = DVector::zeros(p);
        let zero_cost = self.cost(r0);
        let mut starts = vec![(zero.clone(), zero_cost, r0.clone())];
        if let Some(lin) = self.linear_style_start(r0) {
            if let (c, Some(r)) = self.cost_of(&lin) {
                starts.push((lin, c, r));
            }
        }
        let scale = starts
            .iter()
            .map(|s| s.0.amax())
            .fold(0.0, f64::max)
            .max(self.state_scale());
        if self.jacobian(&zero, scale).is_none() {
            return Err(self.diverged());
        }
        let mut best: Option<(DVector<f64>, f64)> = None;
        let mut iterations = 0;
        for (p0, c0, r) in starts {
            let (pe, ce, it) = self.levenberg_marquardt(p0, c0, r, scale);
            iterations += it;
            if ce < best.as_ref().map_or(f64::INFINITY, |b| b.1) {
                best = Some((pe, ce));
            }
        }
        Ok(match best {
            Some((pe, ce)) if ce <= zero_cost && pe != zero => (Some(pe), iterations),
            _ => (None, iterations),
        })
    }

    /// A typical size of the states for the difference steps: the output standard deviations
    /// (ERA's balanced coordinates give states of the outputs' size), at least 1e-6.
    fn state_scale(&self) -> f64 {
        self.weights.iter().map(|w| 1.0 / w).fold(1e-6, f64::max)
    }

    /// Central-difference Jacobian of the residuals at `p` (W·m × P); `None` when a perturbed
    /// simulation diverges.
    fn jacobian(&self, p: &DVector<f64>, scale: f64) -> Option<DMatrix<f64>> {
        let cols: Vec<Option<DVector<f64>>> = (0..p.len())
            .into_par_iter()
            .map(|j| {
                let h = 1e-6 * p[j].abs().max(scale);
                let mut plus = p.clone();
                plus[j] += h;
                let mut minus = p.clone();
                minus[j] -= h;
                let rp = self.residuals(&self.states_of(&plus)).ok()?;
                let rm = self.residuals(&self.states_of(&minus)).ok()?;
                let col = (rp - rm) / (2.0 * h);
                col.iter().all(|v| v.is_finite()).then_some(col)
            })
            .collect();
        let cols: Vec<DVector<f64>> = cols.into_iter().collect::<Option<_>>()?;
        Some(DMatrix::from_columns(&cols))
    }

    /// Marquardt-scaled Levenberg–Marquardt on the window cost from `p` (cost `c`, residuals
    /// `r`): (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr, a step kept only when it lowers the cost.
    fn levenberg_marquardt(
        &self,
        mut p: DVector<f64>,
        mut c: f64,
        mut r: DVector<f64>,
        scale: f64,
    ) -> (DVector<f64>, f64, usize) {
        let mut lambda = 1e-3;
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS && c > 0.0 {
            iterations += 1;
            let Some(j) = self.jacobian(&p, scale) else {
                break;
            };
            let jt = j.transpose();
            let h = &jt * &j;
            let g = &jt * &r;
            let dmax = h.diagonal().iter().copied().fold(0.0, f64::max);
            if !(dmax > 0.0 && dmax.is_finite()) {
                break;
            }
            let mut improved = false;
            while lambda <= 1e10 {
                let mut damped = h.clone();
                for i in 0..damped.nrows() {
                    damped[(i, i)] += lambda * h[(i, i)].max(1e-12 * dmax);
                }
                let Some(delta) = damped.cholesky().map(|ch| ch.solve(&(-&g))) else {
                    lambda *= 10.0;
                    continue;
                };
                let trial = &p + &delta;
                if let (ct, Some(rt)) = self.cost_of(&trial) {
                    if ct < c {
                        improved = c - ct > 1e-12 * c;
                        p = trial;
                        c = ct;
                        r = rt;
                        lambda = (lambda / 10.0).max(1e-12);
                        break;
                    }
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (p, c, iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Channel, Dataset};
    use crate::ident::{
        self, Antecedent, AntecedentStructure, IdentifySettings, Rule, StateSpace, TrainingSummary,
    };

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64 - 0.5
    }

    fn random_input(n: usize, r: usize, seed: u64) -> DMatrix<f64> {
        let mut s = seed;
        DMatrix::from_fn(n, r, |_, _| 2.0 * lcg(&mut s))
    }

    /// A FuzzyModel by hand from rules and an antecedent (1 input, 1 output, s = 1).
    fn model_of(
        rules: Vec<StateSpace>,
        antecedent: Antecedent,
        mode: SimulationMode,
    ) -> FuzzyModel {
        let (n, r, m) = (rules[0].a.nrows(), rules[0].b.ncols(), rules[0].c.nrows());
        let mut settings = IdentifySettings {
            s: 1,
            order: Some(n),
            simulation: mode,
            ..IdentifySettings::default()
        };
        settings.antecedent.structure = antecedent.structure;
        let ch = |name: String| Channel {
            name,
            unit: String::new(),
        };
        FuzzyModel {
            schema_version: ident::model::SCHEMA_VERSION,
            sample_time: 1.0,
            inputs: (0..r).map(|i| ch(format!("u{i}"))).collect(),
            outputs: (0..m).map(|i| ch(format!("y{i}"))).collect(),
            antecedent,
            rules: rules
                .into_iter()
                .map(|ss| Rule {
                    state_space: ss,
                    observer_markov: DMatrix::zeros(m, ident::okid::regressor_len(r, m, 1)),
                    hankel_singular_values: Vec::new(),
                    hankel_rank: n,
                })
                .collect(),
            order: n,
            order_auto: false,
            simulation: mode,
            settings,
            training: TrainingSummary::default(),
            initial_state: Vec::new(),
            tracking: None,
        }
    }

    /// A slow second-order plant (poles 0.97 ± 0.1i) with 1 input and 2 outputs.
    fn slow_plant() -> StateSpace {
        StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.97, 0.1, -0.1, 0.97]),
            b: DMatrix::from_row_slice(2, 1, &[0.1, 0.05]),
            c: DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.3, -0.8]),
            d: DMatrix::from_row_slice(2, 1, &[0.0, 0.1]),
        }
    }

    #[test]
    fn window_follows_the_slowest_mode() {
        let model = model_of(
            vec![slow_plant()],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        let rho = slow_plant().spectral_radius();
        let t = (0.01f64.ln() / rho.ln()).ceil() as usize;
        assert!(t > 20, "{t}");
        assert_eq!(window(&model, 100_000), t);
        assert_eq!(window(&model, 50), 50);
        let mut fast = slow_plant();
        fast.a = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, -0.2]);
        let model = model_of(
            vec![fast],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        assert_eq!(window(&model, 100_000), 20, "at least 10 samples per state");
        let mut unstable = slow_plant();
        unstable.a = DMatrix::from_row_slice(2, 2, &[1.01, 0.0, 0.0, 0.5]);
        let model = model_of(
            vec![unstable],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        assert_eq!(window(&model, 100_000), MAX_SETTLE);
    }

    #[test]
    fn linear_model_recovers_the_initial_state() {
        let model = model_of(
            vec![slow_plant()],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        let u = random_input(600, 1, 5);
        let x0 = DVector::from_column_slice(&[1.5, -0.7]);
        let y = model.simulate_from(&u, std::slice::from_ref(&x0)).unwrap();
        let est = estimate(&model, &u, &y).unwrap();
        assert!(est.accepted);
        assert_eq!(est.window, window(&model, 600));
        let err = (&est.states[0] - &x0).amax();
        assert!(err < 1e-8, "x0 error {err}: {:?}", est.states[0]);
        assert!(est.cost < 1e-16 * est.zero_cost, "{est:?}");
        // The free run from the estimate beats the one from zero.
        let io = IoData { u, y };
        let with = ident::evaluate_with(&model, &io, InitialState::Estimate).unwrap();
        let zero = ident::evaluate_with(&model, &io, InitialState::Zero).unwrap();
        let plain = ident::evaluate(&model, &io).unwrap();
        assert_eq!(zero.free_run, plain.free_run);
        assert_eq!(with.one_step, plain.one_step);
        for (e, z) in with.free_run.iter().zip(&zero.free_run) {
            assert!(e.rmse <= z.rmse, "{e:?} vs {z:?}");
            assert!(e.rmse < 1e-9, "{e:?}");
            assert!(z.rmse > 1e-3, "{z:?}");
        }
    }

    #[test]
    fn unobservable_directions_get_zero() {
        // The second state never reaches the output.
        let ss = StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.9, 0.0, 0.0, 0.8]),
            b: DMatrix::from_row_slice(2, 1, &[1.0, 1.0]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            d: DMatrix::zeros(1, 1),
        };
        let model = model_of(vec![ss], Antecedent::linear(), SimulationMode::SharedState);
        let u = random_input(200, 1, 9);
        let y = model
            .simulate_from(&u, &[DVector::from_column_slice(&[2.0, 5.0])])
            .unwrap();
        let est = estimate(&model, &u, &y).unwrap();
        assert!((est.states[0][0] - 2.0).abs() < 1e-9, "{:?}", est.states[0]);
        assert_eq!(est.states[0][1], 0.0);
    }

    #[test]
    fn identified_linear_model_on_data_from_a_nonzero_state() {
        let plant = slow_plant();
        let mut seed = 11;
        let sim = |n: usize, x0: &[f64], noise: f64, seed: &mut u64| {
            let u = random_input(n, 1, *seed + 1);
            let mut x = DVector::from_column_slice(x0);
            let mut v = DMatrix::zeros(n, 3);
            for k in 0..n {
                let uk = DVector::from_element(1, u[(k, 0)]);
                let yk = &plant.c * &x + &plant.d * &uk;
                v[(k, 0)] = u[(k, 0)];
                v[(k, 1)] = yk[0] + noise * lcg(seed);
                v[(k, 2)] = yk[1] + noise * lcg(seed);
                x = &plant.a * x + &plant.b * uk;
            }
            Dataset {
                sample_time: 1.0,
                start_time: 0.0,
                channels: ["u", "y1", "y2"]
                    .iter()
                    .map(|c| Channel {
                        name: (*c).into(),
                        unit: String::new(),
                    })
                    .collect(),
                values: v,
                provenance: "test".into(),
            }
        };
        let train = sim(1500, &[0.0, 0.0], 1e-3, &mut seed);
        let val = sim(400, &[3.0, -2.0], 1e-3, &mut seed);
        let mut s = IdentifySettings {
            s: 4,
            alpha: 6,
            beta: 6,
            order: Some(2),
            ..IdentifySettings::default()
        };
        s.antecedent.structure = AntecedentStructure::Linear;
        let model = ident::identify(&train, &["u"], &["y1", "y2"], &s).unwrap();
        let io = model.io_data(&val).unwrap();
        let est = estimate(&model, &io.u, &io.y).unwrap();
        assert!(est.accepted && est.cost < 0.01 * est.zero_cost, "{est:?}");
        let with = ident::evaluate_with(&model, &io, InitialState::Estimate).unwrap();
        let zero = ident::evaluate_with(&model, &io, InitialState::Zero).unwrap();
        for (e, z) in with.free_run.iter().zip(&zero.free_run) {
            assert!(e.vaf_pct > 99.0 && e.vaf_pct > z.vaf_pct, "{e:?} vs {z:?}");
        }
        // No stored training state: Model is Zero.
        let (states, none) = initial_states(&model, &io.u, &io.y, InitialState::Model).unwrap();
        assert!(none.is_none() && states.iter().all(|x| x.amax() == 0.0));
    }

    /// Two rules on the output y0 (FCM sets at ±1 in z-score units of y0).
    fn two_rule_model(mode: SimulationMode) -> FuzzyModel {
        let a = StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.95, 0.15, -0.15, 0.95]),
            b: DMatrix::from_row_slice(2, 1, &[0.2, 0.1]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.2]),
            d: DMatrix::zeros(1, 1),
        };
        let b = StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.8, 0.05, -0.05, 0.9]),
            b: DMatrix::from_row_slice(2, 1, &[0.3, -0.1]),
            c: DMatrix::from_row_slice(1, 2, &[0.7, -0.3]),
            d: DMatrix::from_element(1, 1, 0.05),
        };
        let antecedent = Antecedent {
            structure: AntecedentStructure::Joint,
            rules: 2,
            fuzziness: 2.0,
            clustering: ident::Clustering::Fcm,
            groups: vec![ident::antecedent::AntecedentGroup {
                variables: vec!["y0".into()],
                mean: vec![0.0],
                scale: vec![1.0],
                centres: DMatrix::from_row_slice(2, 1, &[-1.0, 1.0]),
                norms: Vec::new(),
                iterations: 0,
                converged: true,
            }],
        };
        model_of(vec![a, b], antecedent, mode)
    }

    #[test]
    fn runs_beside_are_the_runs_alone() {
        for mode in [SimulationMode::SharedState, SimulationMode::ParallelStates] {
            let model = two_rule_model(mode);
            let u = random_input(3000, 1, 5);
            let x0 = vec![
                DVector::from_column_slice(&[2.0, -1.0]),
                DVector::from_column_slice(&[1.0, 0.5]),
            ];
            let zero = vec![DVector::zeros(2); 2];
            let alone = model.simulate_from(&u, &x0).unwrap();
            let rest = model.simulate_from(&u, &zero).unwrap();
            let mut seen = Vec::new();
            let runs = model
                .simulate_beside(&u, &x0, &zero, |k, y| seen.push((k, y[0])))
                .unwrap();
            assert_eq!(runs.main.as_ref().unwrap(), &alone, "{mode:?}");
            // The stable model forgets its start: the runs meet, and from there on the run
            // from rest is the main run to the last bit.
            assert!(
                runs.same_from > 0 && runs.same_from < 3000,
                "{mode:?}: {runs:?}"
            );
            assert_eq!(seen.len(), runs.same_from);
            for (k, v) in &seen {
                assert_eq!(*v, rest[(*k, 0)], "{mode:?} sample {k}");
            }
            for k in runs.same_from..3000 {
                assert_eq!(rest[(k, 0)], alone[(k, 0)], "{mode:?} sample {k}");
            }
            assert!(runs.reference.is_ok());
        }
    }

    #[test]
    fn two_rule_model_beats_zero_on_the_window() {
        for mode in [SimulationMode::SharedState, SimulationMode::ParallelStates] {
            let model = two_rule_model(mode);
            let u = random_input(500, 1, 21);
            let x0 = vec![
                DVector::from_column_slice(&[2.0, -1.0]),
                DVector::from_column_slice(&[1.0, 0.5]),
            ];
            let y = model.simulate_from(&u, &x0).unwrap();
            let est = estimate(&model, &u, &y).unwrap();
            assert!(est.cost <= est.zero_cost, "{mode:?}: {est:?}");
            assert!(est.accepted && est.iterations > 0, "{mode:?}: {est:?}");
            // Noiseless data of the model itself: the start is found (up to the difference
            // Jacobian's accuracy).
            assert!(est.cost < 1e-8 * est.zero_cost, "{mode:?}: {est:?}");
            for (i, x) in est.states.iter().enumerate() {
                let truth = if mode == SimulationMode::SharedState {
                    &x0[0]
                } else {
                    &x0[i]
                };
                assert!((x - truth).amax() < 1e-6, "{mode:?} rule {i}: {x:?}");
            }
            let sim = model.simulate_from(&u, &est.states).unwrap();
            assert!((&sim - &y).amax() < 1e-4, "{mode:?}");
            // Noisy and biased data: still no worse than zero on the window.
            let mut s = 3;
            let noisy = y.map(|v| v + 0.3 * lcg(&mut s) + 0.2);
            let est = estimate(&model, &u, &noisy).unwrap();
            assert!(est.cost <= est.zero_cost, "{mode:?}: {est:?}");
            let io = IoData { u, y: noisy };
            let with = ident::evaluate_with(&model, &io, InitialState::Estimate).unwrap();
            assert_eq!(with.free_run.len(), 1);
        }
    }

    #[test]
    fn identified_two_rule_model_beats_zero_on_the_window() {
        let plant = slow_plant();
        let n = 1200;
        let u = random_input(n, 1, 77);
        let mut x = DVector::from_column_slice(&[4.0, -3.0]);
        let mut v = DMatrix::zeros(n, 2);
        for k in 0..n {
            let uk = DVector::from_element(1, u[(k, 0)]);
            let yk = &plant.c * &x + &plant.d * &uk;
            // A mild nonlinearity so the two rules differ.
            v[(k, 0)] = u[(k, 0)];
            v[(k, 1)] = yk[0] + 0.05 * yk[0] * yk[0];
            x = &plant.a * x + &plant.b * uk;
        }
        let data = Dataset {
            sample_time: 1.0,
            start_time: 0.0,
            channels: ["u", "y"]
                .iter()
                .map(|c| Channel {
                    name: (*c).into(),
                    unit: String::new(),
                })
                .collect(),
            values: v,
            provenance: "test".into(),
        };
        let (train, val) = ident::split_dataset(&data, 0.5).unwrap();
        let settings = IdentifySettings {
            s: 4,
            alpha: 6,
            beta: 6,
            order: Some(2),
            ..IdentifySettings::default()
        };
        let model = ident::identify(&train, &["u"], &["y"], &settings).unwrap();
        assert_eq!(model.rules.len(), 2);
        let io = model.io_data(&val).unwrap();
        let est = estimate(&model, &io.u, &io.y).unwrap();
        assert!(est.cost <= est.zero_cost, "{est:?}");
        let (states, e) = initial_states(&model, &io.u, &io.y, InitialState::Estimate).unwrap();
        assert_eq!(states, est.states);
        assert_eq!(e.as_ref(), Some(&est));
    }

    #[test]
    fn bad_data_gives_errors_not_panics() {
        let model = model_of(
            vec![slow_plant()],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        // Too short: n + 1 samples are needed.
        let u = random_input(2, 1, 1);
        let y = DMatrix::from_element(2, 2, 1.0);
        assert!(matches!(
            estimate(&model, &u, &y),
            Err(IdentError::TooFewSamples {
                needed: 3,
                got: 2,
                ..
            })
        ));
        let io = IoData { u, y };
        assert!(matches!(
            ident::evaluate_with(&model, &io, InitialState::Estimate),
            Err(IdentError::TooFewSamples { .. })
        ));
        // Wrong sizes.
        let u = random_input(50, 1, 1);
        let y1 = DMatrix::from_element(50, 1, 1.0);
        assert!(matches!(
            estimate(&model, &u, &y1),
            Err(IdentError::DimensionMismatch(_))
        ));
        assert!(matches!(
            initial_states(&model, &u, &y1, InitialState::Zero),
            Err(IdentError::DimensionMismatch(_))
        ));
        let io = IoData {
            u: u.clone(),
            y: y1,
        };
        assert!(matches!(
            ident::evaluate_with(&model, &io, InitialState::Estimate),
            Err(IdentError::DimensionMismatch(_))
        ));
        // Non-finite data.
        let mut y = DMatrix::from_element(50, 2, 1.0);
        y[(7, 1)] = f64::NAN;
        assert!(matches!(
            estimate(&model, &u, &y),
            Err(IdentError::NonFinite { sample: 7, .. })
        ));
        // A diverging model: an error from the estimate, a free-run error from the validation.
        for rules in [1, 2] {
            let mut unstable = if rules == 1 {
                model_of(
                    vec![slow_plant()],
                    Antecedent::linear(),
                    SimulationMode::SharedState,
                )
            } else {
                two_rule_model(SimulationMode::SharedState)
            };
            for r in &mut unstable.rules {
                r.state_space.a *= 1.6;
            }
            let u = random_input(3000, 1, 4);
            let y = DMatrix::from_fn(3000, unstable.m(), |k, _| (k as f64 * 0.1).sin());
            let e = estimate(&unstable, &u, &y).unwrap_err();
            assert!(e.to_string().contains("diverged"), "{rules} rule(s): {e}");
            // Without input only the response from a nonzero state diverges.
            let still = DMatrix::zeros(3000, 1);
            let e = estimate(&unstable, &still, &y).unwrap_err();
            assert!(
                e.to_string().contains("diverged"),
                "{rules} rule(s), no input: {e}"
            );
            let v =
                ident::evaluate_with(&unstable, &IoData { u, y }, InitialState::Estimate).unwrap();
            assert!(v.free_run.is_empty() && v.free_run_error.is_some());
        }
        // A non-finite model matrix.
        let mut broken = model.clone();
        broken.rules[0].state_space.a[(0, 0)] = f64::NAN;
        let y = DMatrix::from_element(50, 2, 1.0);
        assert!(matches!(
            estimate(&broken, &u, &y),
            Err(IdentError::ModelFormat(_))
        ));
    }

    #[test]
    fn stored_training_state_and_names() {
        let mut model = model_of(
            vec![slow_plant()],
            Antecedent::linear(),
            SimulationMode::SharedState,
        );
        model.initial_state = vec![0.5, -0.25];
        let u = random_input(30, 1, 2);
        let y = DMatrix::from_element(30, 2, 1.0);
        let (states, e) = initial_states(&model, &u, &y, InitialState::Model).unwrap();
        assert!(e.is_none());
        assert_eq!(states[0].as_slice(), &[0.5, -0.25]);
        let (states, _) = initial_states(&model, &u, &y, InitialState::Zero).unwrap();
        assert_eq!(states[0].as_slice(), &[0.0, 0.0]);
        for x in InitialState::ALL {
            assert_eq!(x.as_str().parse::<InitialState>().unwrap(), x);
            assert_eq!(x.to_string(), x.as_str());
            let json = serde_json::to_string(&x).unwrap();
            assert_eq!(json, format!("\"{}\"", x.as_str()));
            assert_eq!(serde_json::from_str::<InitialState>(&json).unwrap(), x);
        }
        let err = "guess".parse::<InitialState>().unwrap_err().to_string();
        assert!(
            err.contains("estimate") && err.contains("zero") && err.contains("model"),
            "{err}"
        );
    }
}
