//! Eigensystem Realization Algorithm per rule (paper eq. 25–40) and the choice of the order
//! from the Hankel singular values.
//!
//! From the system Markov parameters M_0 = D, M_j = C A^{j−1} B, the Hankel matrices
//! H_0 = [M_{i+j−1}] and H_1 = [M_{i+j}] (i = 1..α block rows, j = 1..β block columns, size
//! αm × βr, eq. 27 and 36) give, with H_0 ≈ U_n Σ_n V_nᵀ (eq. 34),
//! A = Σ_n^{−1/2} U_nᵀ H_1 V_n Σ_n^{−1/2} (eq. 38), B = first r columns of Σ_n^{1/2} V_nᵀ (eq. 39),
//! C = first m rows of U_n Σ_n^{1/2} (eq. 40), D = M_0 (eq. 25). The realization is balanced
//! (its finite Gramians over α, β are equal).

use nalgebra::DMatrix;

use super::error::{IdentError, Result};
use super::model::StateSpace;

/// Relative threshold of the numerical rank of H_0: σ_i counts when
/// σ_i > σ_1 · max(αm, βr) · [`RANK_EPS`].
pub const RANK_EPS: f64 = 1e-12;

/// One rule's realization with the quantities needed to judge it.
#[derive(Debug, Clone, PartialEq)]
pub struct Realization {
    /// The state-space model {A, B, C, D}.
    pub state_space: StateSpace,
    /// All singular values of H_0, descending.
    pub singular_values: Vec<f64>,
    /// Numerical rank of H_0.
    pub rank: usize,
}

/// Block Hankel matrix [M_{i+j+shift}] for i = 0..α−1, j = 0..β−1 (αm × βr), so `shift = 1`
/// gives H_0 (eq. 27) and `shift = 2` gives H_1 (eq. 36). Needs `markov.len() ≥ α+β+shift−1`.
pub fn hankel(
    markov: &[DMatrix<f64>],
    alpha: usize,
    beta: usize,
    shift: usize,
) -> Result<DMatrix<f64>> {
    let need = alpha + beta + shift - 1;
    if markov.len() < need || markov.is_empty() {
        return Err(IdentError::DimensionMismatch(format!(
            "Hankel matrix needs {need} Markov parameters, got {}",
            markov.len()
        )));
    }
    let (m, r) = markov[0].shape();
    let mut h = DMatrix::zeros(alpha * m, beta * r);
    for i in 0..alpha {
        for j in 0..beta {
            h.view_mut((i * m, j * r), (m, r))
                .copy_from(&markov[i + j + shift]);
        }
    }
    Ok(h)
}

/// Singular values of H_0 (descending), the "Hankel singular values" used to choose the order.
pub fn hankel_singular_values(
    markov: &[DMatrix<f64>],
    alpha: usize,
    beta: usize,
) -> Result<Vec<f64>> {
    let h0 = hankel(markov, alpha, beta, 1)?;
    let mut sv: Vec<f64> = h0.singular_values().iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    Ok(sv)
}

/// Numerical rank of a descending list of singular values of a rows × cols matrix.
pub fn numerical_rank(sv: &[f64], rows: usize, cols: usize) -> usize {
    let Some(&s1) = sv.first() else { return 0 };
    if s1.is_nan() || s1 <= 0.0 {
        return 0;
    }
    let tol = s1 * rows.max(cols) as f64 * RANK_EPS;
    sv.iter().take_while(|&&s| s > tol).count()
}

/// ERA (eq. 27–40) of order `order` from Markov parameters M_0 … M_{α+β} (at least α+β+1).
/// Errors when `order` exceeds the numerical rank of H_0 or is zero.
pub fn era(
    markov: &[DMatrix<f64>],
    alpha: usize,
    beta: usize,
    order: usize,
    rule: usize,
) -> Result<Realization> {
    if alpha == 0 || beta == 0 {
        return Err(IdentError::InvalidSetting(
            "alpha and beta (Hankel block rows/columns) must be at least 1".into(),
        ));
    }
    let h0 = hankel(markov, alpha, beta, 1)?;
    let h1 = hankel(markov, alpha, beta, 2)?;
    let (m, r) = markov[0].shape();
    let (rows, cols) = h0.shape();
    let svd = h0.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(IdentError::InvalidSetting(
            "SVD of the Hankel matrix failed".into(),
        ));
    };
    // nalgebra returns singular values unsorted in general: sort with their vectors.
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv: Vec<f64> = idx.iter().map(|&i| svd.singular_values[i]).collect();
    let rank = numerical_rank(&sv, rows, cols);
    if order == 0 {
        return Err(IdentError::InvalidSetting(
            "model order n must be at least 1".into(),
        ));
    }
    if order > rank {
        return Err(IdentError::OrderTooLarge {
            order,
            rule,
            rank,
            rows,
            cols,
        });
    }
    let un = DMatrix::from_fn(rows, order, |i, j| u[(i, idx[j])]);
    let vn = DMatrix::from_fn(cols, order, |i, j| vt[(idx[j], i)]);
    let sq: Vec<f64> = sv[..order].iter().map(|s| s.sqrt()).collect();
    let a_mid = un.transpose() * &h1 * &vn;
    let a = DMatrix::from_fn(order, order, |i, j| a_mid[(i, j)] / (sq[i] * sq[j]));
    let b = DMatrix::from_fn(order, r, |i, j| sq[i] * vn[(j, i)]);
    let c = DMatrix::from_fn(m, order, |i, j| un[(i, j)] * sq[j]);
    let d = markov[0].clone();
    Ok(Realization {
        state_space: StateSpace { a, b, c, d },
        singular_values: sv,
        rank,
    })
}

/// Automatic order: the largest relative gap of the Hankel singular values, pooled over rules.
///
/// For every rule the singular values are normalised by its largest and taken in log10; the
/// pooled curve is the mean over rules. The order is the n (1 ≤ n < the smallest rank, and
/// n ≤ `max_order`) that maximises the drop from the n-th to the (n+1)-th pooled value. With a
/// smallest rank of 1 the order is 1.
pub fn choose_order(singular_values: &[Vec<f64>], ranks: &[usize], max_order: usize) -> usize {
    let min_rank = ranks.iter().copied().min().unwrap_or(0);
    let limit = min_rank.min(max_order.max(1));
    if limit <= 1 {
        return 1;
    }
    let mut best = 1;
    let mut best_gap = f64::NEG_INFINITY;
    // compare σ_n with σ_{n+1} for n = 1..=limit
    for n in 1..=limit {
        let mut gap = 0.0;
        for sv in singular_values {
            if sv.len() <= n || sv[0].is_nan() || sv[0] <= 0.0 {
                continue;
            }
            let s1 = sv[0];
            let a = (sv[n - 1] / s1).log10();
            let b = (sv[n].max(f64::MIN_POSITIVE) / s1).log10();
            gap += a - b;
        }
        gap /= singular_values.len() as f64;
        if gap > best_gap {
            best_gap = gap;
            best = n;
        }
    }
    best
}

/// ERA with one state basis shared by all rules (beyond the paper): the extended observability matrix is
/// taken from the SVD of the rules' Hankel matrices side by side, [H_0^1 … H_0^R] ≈ U_n Σ_n V_nᵀ,
/// as O = U_n Σ_n^{1/2}; then for every rule Q^i = O⁺ H_0^i, A^i = O⁺ H_1^i Q^{i+},
/// B^i = first r columns of Q^i, C^i = first m rows of O (common), D^i = M_0^i. Blending the
/// states of such rules (eq. 5) is meaningful, which TS controller design (PDC/LMI) needs.
/// Returns one realization per rule (their `singular_values` are those of the joint matrix).
pub fn era_common_basis(
    markovs: &[Vec<DMatrix<f64>>],
    alpha: usize,
    beta: usize,
    order: usize,
) -> Result<Vec<Realization>> {
    let first = markovs
        .first()
        .ok_or_else(|| IdentError::InvalidSetting("no rules".into()))?;
    let (m, r) = first[0].shape();
    let h0s: Vec<DMatrix<f64>> = markovs
        .iter()
        .map(|mk| hankel(mk, alpha, beta, 1))
        .collect::<Result<_>>()?;
    let h1s: Vec<DMatrix<f64>> = markovs
        .iter()
        .map(|mk| hankel(mk, alpha, beta, 2))
        .collect::<Result<_>>()?;
    let (rows, cols) = h0s[0].shape();
    let mut joint = DMatrix::zeros(rows, cols * h0s.len());
    for (i, h) in h0s.iter().enumerate() {
        joint.view_mut((0, i * cols), (rows, cols)).copy_from(h);
    }
    let jcols = joint.ncols();
    let svd = joint.svd(true, false);
    let Some(u) = svd.u else {
        return Err(IdentError::InvalidSetting(
            "SVD of the joint Hankel matrix failed".into(),
        ));
    };
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv: Vec<f64> = idx.iter().map(|&i| svd.singular_values[i]).collect();
    let rank = numerical_rank(&sv, rows, jcols);
    if order == 0 || order > rank {
        return Err(IdentError::OrderTooLarge {
            order,
            rule: 0,
            rank,
            rows,
            cols: jcols,
        });
    }
    let o = DMatrix::from_fn(rows, order, |i, j| u[(i, idx[j])] * sv[j].sqrt());
    let o_pinv = o
        .clone()
        .pseudo_inverse(0.0)
        .map_err(|e| IdentError::InvalidSetting(e.to_string()))?;
    let c = o.rows(0, m).into_owned();
    let mut out = Vec::with_capacity(markovs.len());
    for ((h0, h1), mk) in h0s.iter().zip(&h1s).zip(markovs) {
        let q = &o_pinv * h0;
        let q_pinv = q
            .clone()
            .pseudo_inverse(sv[0] * 1e-12)
            .map_err(|e| IdentError::InvalidSetting(e.to_string()))?;
        let a = &o_pinv * h1 * q_pinv;
        let b = q.columns(0, r).into_owned();
        out.push(Realization {
            state_space: StateSpace {
                a,
                b,
                c: c.clone(),
                d: mk[0].clone(),
            },
            singular_values: sv.clone(),
            rank,
        });
    }
    Ok(out)
}
