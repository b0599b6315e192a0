//! Stability of the blended Takagi–Sugeno model, beyond the per-rule eigenvalues.
//!
//! In shared-state simulation (eq. 5 as a TS model) the state evolves by
//! A(γ_k) = Σ_i γ^i_k A^i, so every rule being stable does not make the blend stable. Two checks:
//! - **on the data**: the largest spectral radius of A(γ_k) over the training samples'
//!   activations (a frozen-time check: necessary for a stable free run there, not sufficient);
//! - **for any activations**: a common quadratic Lyapunov function V(x) = xᵀPx, P ≻ 0, with
//!   A^iᵀ P A^i − P ≺ 0 for every rule. Because A ↦ AᵀPA is matrix-convex, it then holds for every
//!   convex blend A(γ), so the blended model is stable however the activations vary (the
//!   Tanaka–Wang condition for open-loop TS stability). Finding P is an LMI; mavid tries a few
//!   closed-form candidates (the Lyapunov solutions of the mean A, of each A^i and of the sum
//!   Σ_i A^iᵀPA^i − R·P = −I), then a projected subgradient descent on
//!   max_i λ_max(A^iᵀPA^i − P) over P ≻ 0 with trace n. Success proves stability; failure
//!   proves nothing.

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::model::FuzzyModel;

/// The result of [`blended_stability`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlendedStability {
    /// Largest spectral radius of A(γ_k) = Σ_i γ^i_k A^i over the training samples (< 1 at
    /// every sample is necessary for a stable free run there).
    pub max_spectral_radius_on_data: f64,
    /// The training sample where it occurs.
    pub at_sample: usize,
    /// True when a common quadratic Lyapunov function was found: the blended model is stable
    /// for any activations. False: none of the candidates worked (not a proof of instability).
    pub common_lyapunov: bool,
    /// The candidate P that worked: `mean`, `sum`, `rule i` (1-based) or `search` (projected
    /// subgradient descent on max_i λ_max(A^iᵀPA^i − P)); null when none did.
    pub lyapunov_candidate: Option<String>,
}

/// Solve the discrete Lyapunov-type equation Σ_j A_jᵀ P A_j − w·P = −I for symmetric P
/// (Kronecker form; n ≤ a few tens). `None` when singular or P is not positive definite.
fn lyapunov(mats: &[&DMatrix<f64>], w: f64) -> Option<DMatrix<f64>> {
    let n = mats.first()?.nrows();
    let nn = n * n;
    let mut k = DMatrix::<f64>::zeros(nn, nn);
    // vec(AᵀPA) = (Aᵀ ⊗ Aᵀ) vec(P) (column-major vec).
    for a in mats {
        let at = a.transpose();
        k += at.kronecker(&at);
    }
    for i in 0..nn {
        k[(i, i)] -= w;
    }
    let mut rhs = DMatrix::<f64>::zeros(nn, 1);
    for i in 0..n {
        rhs[(i * n + i, 0)] = -1.0;
    }
    let x = k.lu().solve(&rhs)?;
    let p = DMatrix::from_column_slice(n, n, x.as_slice());
    let p = (&p + p.transpose()) * 0.5;
    let eig = SymmetricEigen::new(p.clone());
    (eig.eigenvalues.iter().all(|l| *l > 0.0 && l.is_finite())).then_some(p)
}

/// True when A_jᵀ P A_j − P is negative definite for every j (relative margin 1e-9 of ‖P‖).
fn decreases(p: &DMatrix<f64>, mats: &[&DMatrix<f64>]) -> bool {
    let scale = p.amax().max(f64::MIN_POSITIVE);
    mats.iter().all(|a| {
        let m = a.transpose() * p * *a - p;
        let m = (&m + m.transpose()) * 0.5;
        SymmetricEigen::new(m)
            .eigenvalues
            .iter()
            .all(|l| *l < -1e-9 * scale)
    })
}

/// Search for P ≻ 0 (trace n) with max_j λ_max(A_jᵀ P A_j − P) < 0 by projected subgradient
/// descent on that largest eigenvalue, started at `start`. Returns P when it succeeds.
fn subgradient_search(mats: &[&DMatrix<f64>], start: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = start.nrows();
    let normalise = |p: &DMatrix<f64>| -> DMatrix<f64> {
        // Symmetric, eigenvalues floored at 1e-6 of the largest, trace n.
        let e = SymmetricEigen::new((p + p.transpose()) * 0.5);
        let top = e
            .eigenvalues
            .iter()
            .copied()
            .fold(0.0f64, f64::max)
            .max(1e-300);
        let lam = e.eigenvalues.map(|l| l.max(1e-6 * top));
        let q = &e.eigenvectors * DMatrix::from_diagonal(&lam) * e.eigenvectors.transpose();
        let tr = q.trace();
        q * (n as f64 / tr)
    };
    let mut p = normalise(start);
    let mut step = 0.05;
    let mut best = f64::INFINITY;
    for _ in 0..3000 {
        // The worst vertex and its top eigenvector.
        let mut worst = (f64::NEG_INFINITY, DMatrix::<f64>::zeros(n, n));
        for a in mats {
            let m = a.transpose() * &p * *a - &p;
            let e = SymmetricEigen::new((&m + m.transpose()) * 0.5);
            let (k, l) = e.eigenvalues.iter().copied().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |b, (i, l)| if l > b.1 { (i, l) } else { b },
            );
            if l > worst.0 {
                let v = e.eigenvectors.column(k).into_owned();
                let av = *a * &v;
                worst = (l, &av * av.transpose() - &v * v.transpose());
            }
        }
        if worst.0 < 0.0 && decreases(&p, mats) {
            return Some(p);
        }
        if worst.0 < best {
            best = worst.0;
        } else {
            step *= 0.995;
        }
        p = normalise(&(&p - worst.1 * step));
    }
    None
}

/// Both checks for `model` with activations `gamma` (R × N, e.g. [`FuzzyModel::activations`]
/// of the training data). `None` for a single rule (its spectral radius says it all) or an
/// order-0 model.
pub fn blended_stability(model: &FuzzyModel, gamma: &DMatrix<f64>) -> Option<BlendedStability> {
    let r = model.rules.len();
    if r < 2 || model.order == 0 || gamma.nrows() != r {
        return None;
    }
    let a: Vec<&DMatrix<f64>> = model.rules.iter().map(|x| &x.state_space.a).collect();
    let n = a[0].nrows();
    if a.iter().any(|m| m.nrows() != n || m.ncols() != n) {
        return None;
    }
    // Frozen-time spectral radius over (at most ~2000) samples.
    let samples = gamma.ncols();
    let step = (samples / 2000).max(1);
    // The samples' radii on all cores, then the worst in sample order.
    let ks: Vec<usize> = (0..samples).step_by(step).collect();
    let radii: Vec<f64> = ks
        .par_iter()
        .map_init(
            || DMatrix::<f64>::zeros(n, n),
            |blend, &k| {
                blend.fill(0.0);
                for (i, ai) in a.iter().enumerate() {
                    let g = gamma[(i, k)];
                    for (b, x) in blend.as_mut_slice().iter_mut().zip(ai.as_slice()) {
                        *b += x * g;
                    }
                }
                crate::ident::model::eigenvalues(blend)
                    .iter()
                    .map(|c| c.norm())
                    .fold(0.0, f64::max)
            },
        )
        .collect();
    let mut worst = (0.0f64, 0usize);
    for (&k, &rho) in ks.iter().zip(&radii) {
        if rho > worst.0 || !rho.is_finite() {
            worst = (rho, k);
        }
    }
    // Common Lyapunov candidates.
    let mean = a
        .iter()
        .fold(DMatrix::<f64>::zeros(n, n), |acc, m| acc + *m)
        / r as f64;
    let mut candidates: Vec<(String, Option<DMatrix<f64>>)> = vec![
        ("sum".into(), lyapunov(&a, r as f64)),
        ("mean".into(), lyapunov(&[&mean], 1.0)),
    ];
    for (i, ai) in a.iter().enumerate() {
        candidates.push((format!("rule {}", i + 1), lyapunov(&[*ai], 1.0)));
    }
    let mut found = None;
    let mut start = None;
    for (name, p) in candidates {
        let Some(p) = p else { continue };
        if decreases(&p, &a) {
            found = Some(name);
            break;
        }
        start.get_or_insert(p);
    }
    if found.is_none() && worst.0 < 1.0 {
        // No closed-form candidate works: search from the first positive definite one (not
        // when a blend on the data is unstable: then no common P exists).
        let s0 = start.unwrap_or_else(|| DMatrix::identity(n, n));
        if subgradient_search(&a, &s0).is_some() {
            found = Some("search".into());
        }
    }
    Some(BlendedStability {
        max_spectral_radius_on_data: worst.0,
        at_sample: worst.1,
        common_lyapunov: found.is_some(),
        lyapunov_candidate: found,
    })
}

/// How close to the unit circle a spectral radius counts as **marginal** ("integrator-like"):
/// 1 − tol ≤ ρ ≤ 1 + tol. A mode with ρ = 1 − 10⁻³ loses only 0.1 % per sample (1000 samples,
/// 10 s at 100 Hz, to fall to 1/e), so over a flight log it behaves as an integrator: a free run
/// can drift without bound on any input bias. Below 1 − tol is **stable**, above 1 + tol
/// **unstable**.
pub const MARGINAL_TOLERANCE: f64 = 1e-3;

/// The stability verdict of a model ([`Summary::verdict`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// Every rule's spectral radius below 1 − [`MARGINAL_TOLERANCE`] and, for several rules in
    /// shared-state simulation, a common Lyapunov function found or the blend's largest
    /// spectral radius on the training data below 1 − tol.
    Stable,
    /// Not unstable, but some spectral radius within [`MARGINAL_TOLERANCE`] of 1
    /// (integrator-like): free runs can drift without bound.
    Marginal,
    /// Some spectral radius above 1 + [`MARGINAL_TOLERANCE`] (a rule, or the shared-state blend
    /// on the training data), or a non-finite A.
    Unstable,
}

impl Verdict {
    /// `stable`, `marginal` or `unstable` (as in JSON).
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Stable => "stable",
            Verdict::Marginal => "marginal",
            Verdict::Unstable => "unstable",
        }
    }
}

/// One rule's part of a [`Summary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleStability {
    /// Rule number, 1-based.
    pub rule: usize,
    /// Spectral radius ρ of A (largest pole modulus; 0 for order 0, NaN for a non-finite A).
    pub spectral_radius: f64,
    /// 1 − ρ: the distance of the slowest pole inside the unit circle (negative outside).
    pub margin: f64,
    /// The pole of largest modulus, `[re, im]` (of a complex pair, the one with im ≥ 0).
    pub dominant_pole: [f64; 2],
}

/// The stability of a model in one verdict ([`summary`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `stable`, `marginal` or `unstable`.
    pub verdict: Verdict,
    /// One line in plain language, e.g. "marginal (integrator-like): rule 1 has a pole at
    /// 0.99997, 3.0e-5 from the unit circle; free runs can drift without bound".
    pub description: String,
    /// [`MARGINAL_TOLERANCE`], for the reader of the JSON.
    pub tolerance: f64,
    /// Largest spectral radius over the rules.
    pub max_spectral_radius: f64,
    /// Per rule: spectral radius, margin and dominant pole.
    pub rules: Vec<RuleStability>,
    /// The blended check of the training summary ([`blended_stability`], rules ≥ 2; null for
    /// one rule or a model file without it). Only used for the verdict in shared-state
    /// simulation (in parallel-states simulation every rule runs on its own state).
    pub blended: Option<BlendedStability>,
}

/// `rho` with as many decimals as it takes to tell it from 1 (at least 4, trailing zeros cut):
/// 0.5, 0.99997, 1.01.
pub fn format_radius(rho: f64) -> String {
    if !rho.is_finite() {
        return format!("{rho}");
    }
    let dist = (1.0 - rho.abs()).abs();
    let decimals = if dist > 0.0 {
        ((-dist.log10()).ceil() as i64 + 1).clamp(4, 12) as usize
    } else {
        12
    };
    let s = format!("{rho:.decimals$}");
    let s = s.trim_end_matches('0');
    s.trim_end_matches('.').to_string()
}

fn rule_stability(i: usize, a: &DMatrix<f64>) -> RuleStability {
    let (rho, pole) = if a.nrows() == 0 {
        (0.0, [0.0, 0.0])
    } else if a.iter().any(|v| !v.is_finite()) {
        (f64::NAN, [f64::NAN, f64::NAN])
    } else {
        crate::ident::model::eigenvalues(a)
            .iter()
            .fold((0.0, [0.0, 0.0]), |best, p| {
                let r = p.norm();
                // Prefer the larger modulus; on a tie (a complex pair) the one with im ≥ 0.
                if r > best.0 + 1e-12 || (r >= best.0 - 1e-12 && p.im > best.1[1]) {
                    (r.max(best.0), [p.re, p.im])
                } else {
                    best
                }
            })
    };
    RuleStability {
        rule: i + 1,
        spectral_radius: rho,
        margin: 1.0 - rho,
        dominant_pole: pole,
    }
}

/// "a pole at 0.99997" / "a pole pair at 0.9 ± 0.3i (modulus 0.9487)".
fn describe_pole(r: &RuleStability) -> String {
    let [re, im] = r.dominant_pole;
    if im.abs() <= 1e-12 * r.spectral_radius.max(1e-300) {
        format!("a pole at {}", format_radius(re))
    } else {
        format!(
            "a pole pair at {re:.4} ± {:.4}i (modulus {})",
            im.abs(),
            format_radius(r.spectral_radius)
        )
    }
}

/// "3.0e-5 from the unit circle" / "1.0e-2 outside the unit circle".
fn describe_distance(rho: f64) -> String {
    if rho > 1.0 {
        format!("{:.1e} outside the unit circle", rho - 1.0)
    } else {
        format!("{:.1e} from the unit circle", 1.0 - rho)
    }
}

/// The stability verdict of `model` from its rules' A matrices and, for several rules, the
/// blended check stored in its training summary (`training.blended`, written by
/// [`super::annotate_stability`]), tol = [`MARGINAL_TOLERANCE`]:
/// - **unstable** when some ρ_i exceeds 1 + tol (or is non-finite) or, in shared-state
///   simulation, the blend's largest spectral radius on the training data exceeds 1 + tol;
/// - else **stable** when every ρ_i is below 1 − tol and (one rule, or a common Lyapunov
///   function found, or the blend's radius on the data below 1 − tol, or no blended check
///   recorded);
/// - else **marginal**.
pub fn summary(model: &FuzzyModel) -> Summary {
    let rules: Vec<RuleStability> = model
        .rules
        .iter()
        .enumerate()
        .map(|(i, r)| rule_stability(i, &r.state_space.a))
        .collect();
    let worst = worst_rule(&rules);
    let max_rho = worst.map_or(0.0, |w| w.spectral_radius);
    let blended = if model.rules.len() > 1 {
        model.training.blended.clone()
    } else {
        None
    };
    let shared = model.simulation == super::model::SimulationMode::SharedState;
    let (verdict, description) = verdict(model, &rules, worst, blended.as_ref(), shared);
    Summary {
        verdict,
        description,
        tolerance: MARGINAL_TOLERANCE,
        max_spectral_radius: max_rho,
        rules,
        blended,
    }
}

/// The worst rule: the largest spectral radius (a NaN radius counts as the worst).
fn worst_rule(rules: &[RuleStability]) -> Option<&RuleStability> {
    rules.iter().reduce(|w, r| {
        if !w.spectral_radius.is_nan()
            && (r.spectral_radius.is_nan() || r.spectral_radius > w.spectral_radius)
        {
            r
        } else {
            w
        }
    })
}

/// "the blend sum(gamma_i A_i) has spectral radius … at training sample …".
fn blend_text(b: &BlendedStability) -> String {
    format!(
        "the blend sum(gamma_i A_i) has spectral radius {} at training sample {}",
        format_radius(b.max_spectral_radius_on_data),
        b.at_sample
    )
}

/// The verdict of [`summary`] and its one-line description (the blended check counts only in
/// shared-state simulation).
fn verdict(
    model: &FuzzyModel,
    rules: &[RuleStability],
    worst: Option<&RuleStability>,
    blended: Option<&BlendedStability>,
    shared: bool,
) -> (Verdict, String) {
    let tol = MARGINAL_TOLERANCE;
    let max_rho = worst.map_or(0.0, |w| w.spectral_radius);
    let blend = blended.filter(|_| shared);
    let blend_rho = blend.map(|b| b.max_spectral_radius_on_data);
    match worst {
        None => (
            Verdict::Stable,
            "stable: the model has no rules".to_string(),
        ),
        Some(_) if model.order == 0 => (
            Verdict::Stable,
            "stable: a static model (order 0) has no poles".to_string(),
        ),
        Some(w) if w.spectral_radius.is_nan() => (
            Verdict::Unstable,
            format!(
                "unstable: rule {}'s A has non-finite entries; free runs are meaningless",
                w.rule
            ),
        ),
        Some(w) if w.spectral_radius > 1.0 + tol => (
            Verdict::Unstable,
            format!(
                "unstable: rule {} has {}, {}; free runs diverge",
                w.rule,
                describe_pole(w),
                describe_distance(w.spectral_radius)
            ),
        ),
        Some(_) if blend_rho.is_some_and(|r| r.is_nan() || r > 1.0 + tol) => (
            Verdict::Unstable,
            format!(
                "unstable: every rule's spectral radius is at most {} but {}; free runs can \
                 diverge where the rules mix",
                format_radius(max_rho),
                blend_text(blend.expect("checked"))
            ),
        ),
        Some(w) if w.spectral_radius >= 1.0 - tol => (
            Verdict::Marginal,
            format!(
                "marginal (integrator-like): rule {} has {}, {}; free runs can drift without bound",
                w.rule,
                describe_pole(w),
                describe_distance(w.spectral_radius)
            ),
        ),
        Some(_)
            if blend.is_some_and(|b| {
                !b.common_lyapunov && b.max_spectral_radius_on_data >= 1.0 - tol
            }) =>
        {
            (
                Verdict::Marginal,
                format!(
                    "marginal (integrator-like): every rule is stable but {} and no common \
                     Lyapunov function was found; free runs can drift without bound",
                    blend_text(blend.expect("checked"))
                ),
            )
        }
        Some(w) => (
            Verdict::Stable,
            stable_description(w, rules.len(), blended, shared),
        ),
    }
}

/// The description of a stable model: its largest pole modulus and, for several rules, what
/// makes the blend stable (or that it was not checked).
fn stable_description(
    w: &RuleStability,
    rules: usize,
    blended: Option<&BlendedStability>,
    shared: bool,
) -> String {
    let mut d = format!(
        "stable: largest pole modulus {}{}, {}",
        format_radius(w.spectral_radius),
        if rules > 1 {
            format!(" (rule {})", w.rule)
        } else {
            String::new()
        },
        describe_distance(w.spectral_radius)
    );
    if rules > 1 {
        d.push_str(&match (blended, shared) {
            (_, false) => "; parallel states: every rule runs on its own state".into(),
            (None, true) => "; the blend of the rules was not checked".into(),
            (Some(b), true) => match &b.lyapunov_candidate {
                Some(c) => {
                    format!("; a common Lyapunov function ({c}) makes every blend stable")
                }
                None => format!(
                    "; the blend's spectral radius on the training data is at most {} \
                     (no common Lyapunov function found)",
                    format_radius(b.max_spectral_radius_on_data)
                ),
            },
        });
    }
    d
}

/// The largest spectral radius over `model`'s rules (NaN when an A is non-finite; 0 without
/// rules or states), without the eigen-decomposition of a non-finite matrix.
pub fn max_spectral_radius(model: &FuzzyModel) -> f64 {
    model
        .rules
        .iter()
        .enumerate()
        .map(|(i, r)| rule_stability(i, &r.state_space.a).spectral_radius)
        .fold(0.0, |m: f64, r| {
            if r.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.max(r)
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::model::SimulationMode;
    use crate::data::Channel;
    use crate::ident::{
        Antecedent, IdentError, IdentifySettings, Rule, StateSpace, TrainingSummary,
    };

    /// A model with one rule per matrix in `a` (input u, output y; B = 1, C = e₁ᵀ, D = 0).
    fn model_of(a: &[DMatrix<f64>]) -> FuzzyModel {
        let n = a[0].nrows();
        let ch = |name: &str| Channel {
            name: name.into(),
            unit: String::new(),
        };
        FuzzyModel {
            schema_version: super::super::model::SCHEMA_VERSION,
            sample_time: 0.01,
            inputs: vec![ch("u")],
            outputs: vec![ch("y")],
            antecedent: Antecedent::linear(),
            rules: a
                .iter()
                .map(|a| Rule {
                    state_space: StateSpace {
                        a: a.clone(),
                        b: DMatrix::from_element(n, 1, 1.0),
                        c: DMatrix::from_fn(1, n, |_, j| if j == 0 { 1.0 } else { 0.0 }),
                        d: DMatrix::zeros(1, 1),
                    },
                    observer_markov: DMatrix::zeros(1, 3),
                    hankel_singular_values: Vec::new(),
                    hankel_rank: n,
                })
                .collect(),
            order: n,
            order_auto: false,
            simulation: SimulationMode::SharedState,
            settings: IdentifySettings {
                s: 1,
                order: Some(n),
                ..IdentifySettings::default()
            },
            training: TrainingSummary::default(),
            initial_state: Vec::new(),
            tracking: None,
        }
    }

    fn diag(p: &[f64]) -> DMatrix<f64> {
        DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(p))
    }

    #[test]
    fn verdict_of_one_linear_rule() {
        let s = summary(&model_of(&[diag(&[0.99997, 0.3])]));
        assert_eq!(s.verdict, Verdict::Marginal, "{}", s.description);
        assert_eq!(
            s.description,
            "marginal (integrator-like): rule 1 has a pole at 0.99997, 3.0e-5 from the unit \
             circle; free runs can drift without bound"
        );
        assert!((s.rules[0].margin - 3e-5).abs() < 1e-12);
        assert_eq!(s.rules[0].rule, 1);

        let s = summary(&model_of(&[diag(&[0.5, -0.2])]));
        assert_eq!(s.verdict, Verdict::Stable, "{}", s.description);
        assert!(s
            .description
            .starts_with("stable: largest pole modulus 0.5,"));
        assert!((s.rules[0].margin - 0.5).abs() < 1e-12);

        let s = summary(&model_of(&[diag(&[1.01, 0.5])]));
        assert_eq!(s.verdict, Verdict::Unstable, "{}", s.description);
        assert!(s
            .description
            .contains("rule 1 has a pole at 1.01, 1.0e-2 outside"));
        assert!(s.rules[0].margin < 0.0);

        // The threshold: 1 ± 1e-3 is marginal, just beyond it is not.
        let v = |p: f64| summary(&model_of(&[diag(&[p])])).verdict;
        assert_eq!(v(1.0 - MARGINAL_TOLERANCE), Verdict::Marginal);
        assert_eq!(v(1.0 - 1.01 * MARGINAL_TOLERANCE), Verdict::Stable);
        assert_eq!(v(1.0), Verdict::Marginal);
        assert_eq!(v(1.0 + MARGINAL_TOLERANCE), Verdict::Marginal);
        assert_eq!(v(1.0 + 1.01 * MARGINAL_TOLERANCE), Verdict::Unstable);
        // A pole at −0.99999 is as marginal as one at +0.99999.
        assert_eq!(v(-0.99999), Verdict::Marginal);

        // A complex pair on the unit circle, and a non-finite A.
        let (c, sn) = (0.3f64.cos(), 0.3f64.sin());
        let rot = DMatrix::from_row_slice(2, 2, &[c, -sn, sn, c]);
        let s = summary(&model_of(&[rot]));
        assert_eq!(s.verdict, Verdict::Marginal, "{}", s.description);
        assert!(s
            .description
            .contains("a pole pair at 0.9553 ± 0.2955i (modulus 1)"));
        assert!(s.rules[0].dominant_pole[1] > 0.0);
        let s = summary(&model_of(&[diag(&[f64::NAN, 0.5])]));
        assert_eq!(s.verdict, Verdict::Unstable);
        assert!(max_spectral_radius(&model_of(&[diag(&[f64::NAN])])).is_nan());
    }

    #[test]
    fn verdict_of_several_rules_uses_the_blended_check() {
        let blended = |rho: f64, lyap: bool| BlendedStability {
            max_spectral_radius_on_data: rho,
            at_sample: 42,
            common_lyapunov: lyap,
            lyapunov_candidate: lyap.then(|| "sum".to_string()),
        };
        let mut m = model_of(&[diag(&[0.5, 0.2]), diag(&[0.8, 0.1])]);
        // Not checked: the rules decide.
        let s = summary(&m);
        assert_eq!(s.verdict, Verdict::Stable);
        assert!(s.description.contains("(rule 2)"), "{}", s.description);
        assert!(s.description.contains("not checked"));
        m.training.blended = Some(blended(0.8, true));
        let s = summary(&m);
        assert_eq!(s.verdict, Verdict::Stable);
        assert!(s.description.contains("common Lyapunov function (sum)"));
        assert_eq!(s.blended, m.training.blended);
        m.training.blended = Some(blended(0.9999, false));
        let s = summary(&m);
        assert_eq!(s.verdict, Verdict::Marginal, "{}", s.description);
        assert!(s.description.contains("training sample 42"));
        m.training.blended = Some(blended(1.2, false));
        assert_eq!(summary(&m).verdict, Verdict::Unstable);
        // In parallel-states simulation the blend of the A's plays no part.
        m.simulation = SimulationMode::ParallelStates;
        let s = summary(&m);
        assert_eq!(s.verdict, Verdict::Stable, "{}", s.description);
        // A marginal rule makes the whole model marginal whatever the blend.
        m.simulation = SimulationMode::SharedState;
        m.rules[0].state_space.a = diag(&[0.99997, 0.2]);
        m.training.blended = Some(blended(0.9, true));
        assert_eq!(summary(&m).verdict, Verdict::Marginal);
        // The JSON keys.
        let j = serde_json::to_value(summary(&m)).unwrap();
        assert_eq!(j["verdict"], "marginal");
        assert_eq!(j["rules"][0]["rule"], 1);
        assert!(j["rules"][0]["spectral_radius"].is_number());
        assert!(j["rules"][0]["margin"].is_number());
        assert_eq!(j["blended"]["common_lyapunov"], true);
        assert_eq!(j["tolerance"], MARGINAL_TOLERANCE);
    }

    #[test]
    fn radii_are_printed_with_the_digits_that_tell_them_from_one() {
        assert_eq!(format_radius(0.5), "0.5");
        assert_eq!(format_radius(0.99997), "0.99997");
        assert_eq!(format_radius(1.01), "1.01");
        assert_eq!(format_radius(0.9999999), "0.9999999");
        assert_eq!(format_radius(1.0), "1");
        assert_eq!(format_radius(0.12345678), "0.1235");
    }

    #[test]
    fn a_diverging_free_run_is_the_model_not_the_data() {
        let m = model_of(&[diag(&[1.6, 0.2])]);
        let u = DMatrix::from_element(3000, 1, 1.0);
        let e = m.simulate(&u).unwrap_err();
        match &e {
            IdentError::Diverged {
                what,
                spectral_radius,
                ..
            } => {
                assert_eq!(what, "free run of output `y`");
                assert!((spectral_radius - 1.6).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        let text = e.to_string();
        assert!(text.starts_with("the model diverged"), "{text}");
        assert!(
            text.contains("1.6 (outside the unit circle: unstable)"),
            "{text}"
        );
        assert!(text.contains("--order") && text.contains("--refine") && text.contains("--auto"));
        assert!(!text.contains("remove or interpolate"), "{text}");
        // Through evaluate_with: a free-run error, also when the initial-state estimate is what
        // overflows first: a slow plant scaled by 10 (ρ ≈ 9.75) has A^k overflow after ~310
        // samples of its estimation window, and with the input zero for the first 2500 samples
        // the free run from a zero state stays finite until then.
        let mut slow = model_of(&[DMatrix::from_row_slice(2, 2, &[0.97, 0.1, -0.1, 0.97])]);
        slow.rules[0].state_space.a *= 10.0;
        let mut seed = 4u64;
        let u = DMatrix::from_fn(3000, 1, |k, _| {
            if k < 2500 {
                return 0.0;
            }
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        });
        let y = DMatrix::from_fn(3000, 1, |k, _| (k as f64 * 0.1).sin());
        let io = crate::ident::IoData { u, y };
        for x0 in [
            crate::ident::initial::InitialState::Estimate,
            crate::ident::initial::InitialState::Zero,
        ] {
            let v = crate::ident::evaluate_with(&slow, &io, x0).unwrap();
            let err = v.free_run_error.unwrap();
            assert!(v.free_run.is_empty());
            assert!(
                err.starts_with("the model diverged (the data are fine)"),
                "{err}"
            );
            assert!(!err.contains("remove or interpolate"), "{err}");
            let estimated = x0 == crate::ident::initial::InitialState::Estimate;
            assert_eq!(
                err.contains("while estimating the initial state"),
                estimated,
                "{err}"
            );
        }
        // A non-finite input is still the data's fault.
        let mut u = DMatrix::from_element(10, 1, 1.0);
        u[(4, 0)] = f64::NAN;
        assert!(matches!(
            m.simulate(&u),
            Err(IdentError::NonFinite { sample: 4, ref channel, .. }) if channel == "u"
        ));
    }

    #[test]
    fn lyapunov_solution_satisfies_the_equation() {
        let a = DMatrix::from_row_slice(2, 2, &[0.9, 0.2, -0.1, 0.7]);
        let p = lyapunov(&[&a], 1.0).unwrap();
        let res = a.transpose() * &p * &a - &p + DMatrix::identity(2, 2);
        assert!(res.amax() < 1e-10, "{res}");
        assert!(decreases(&p, &[&a]));
        // An unstable matrix has no positive definite solution.
        let b = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        assert!(lyapunov(&[&b], 1.0).is_none());
    }

    #[test]
    fn two_stable_rules_whose_blend_is_unstable_are_not_certified() {
        // Each A_i has both eigenvalues at 0.5; their average has one at 1.5 (the classic
        // counter-example: stable rules, unstable blend).
        let a1 = DMatrix::from_row_slice(2, 2, &[0.5, 2.0, 0.0, 0.5]);
        let a2 = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 2.0, 0.5]);
        let mean = (&a1 + &a2) * 0.5;
        let rho = crate::ident::model::eigenvalues(&mean)
            .iter()
            .map(|c| c.norm())
            .fold(0.0, f64::max);
        assert!(rho > 1.0, "the blend is unstable: {rho}");
        let pick = [
            lyapunov(&[&a1, &a2], 2.0),
            lyapunov(&[&mean], 1.0),
            lyapunov(&[&a1], 1.0),
            lyapunov(&[&a2], 1.0),
        ];
        assert!(pick.iter().flatten().all(|p| !decreases(p, &[&a1, &a2])));
        // Two contractions with a common P = I are certified.
        let c1 = DMatrix::from_row_slice(2, 2, &[0.5, 0.3, -0.3, 0.5]);
        let c2 = DMatrix::from_row_slice(2, 2, &[0.2, 0.0, 0.1, 0.6]);
        let p = lyapunov(&[&c1, &c2], 2.0).unwrap();
        assert!(decreases(&p, &[&c1, &c2]));
        let found = subgradient_search(&[&c1, &c2], &DMatrix::identity(2, 2)).unwrap();
        assert!(decreases(&found, &[&c1, &c2]));
    }
}
