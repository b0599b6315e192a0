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
    let mut worst = (0.0f64, 0usize);
    let mut blend = DMatrix::<f64>::zeros(n, n);
    for k in (0..samples).step_by(step) {
        blend.fill(0.0);
        for (i, ai) in a.iter().enumerate() {
            blend += *ai * gamma[(i, k)];
        }
        let rho = blend
            .complex_eigenvalues()
            .iter()
            .map(|c| c.norm())
            .fold(0.0, f64::max);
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let rho = mean
            .complex_eigenvalues()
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
