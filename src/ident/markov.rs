//! System Markov parameters from observer Markov parameters (paper eq. 23–24, Juang 1994).
//!
//! The OKID regression y_k = D u_k + Σ_{j=1}^{s} (M̄_j^{(1)} u_{k−j} + M̄_j^{(2)} y_{k−j}) is an
//! ARX model whose impulse response is the system's: M_0 = D and
//! $$M_k = \bar M_k^{(1)} + \sum_{j=1}^{\min(k,s)} \bar M_j^{(2)} M_{k-j},$$
//! with M̄_k^{(1)} = 0 for k > s (eq. 24). (The sign of M̄^{(2)} here is that of the regression
//! coefficient on y, i.e. −C Ā^{j−1} K in Juang's notation.)

use nalgebra::DMatrix;

use super::error::{IdentError, Result};

/// System Markov parameters M_0 … M_count (each m × r) from one rule's θ = [D, M̄_1, …, M̄_s]
/// (m × (r + s(r+m)), as returned by OKID).
pub fn system_markov_parameters(
    theta: &DMatrix<f64>,
    r: usize,
    s: usize,
    count: usize,
) -> Result<Vec<DMatrix<f64>>> {
    let m = theta.nrows();
    let q = r + m;
    if theta.ncols() != r + s * q {
        return Err(IdentError::DimensionMismatch(format!(
            "θ has {} columns, expected r + s(r+m) = {}",
            theta.ncols(),
            r + s * q
        )));
    }
    let bar1 = |j: usize| theta.view((0, r + (j - 1) * q), (m, r));
    let bar2 = |j: usize| theta.view((0, r + (j - 1) * q + r), (m, m));
    let mut out: Vec<DMatrix<f64>> = Vec::with_capacity(count + 1);
    out.push(theta.view((0, 0), (m, r)).into_owned());
    for k in 1..=count {
        let mut acc = if k <= s {
            bar1(k).into_owned()
        } else {
            DMatrix::zeros(m, r)
        };
        for j in 1..=k.min(s) {
            acc.gemm(1.0, &bar2(j), &out[k - j], 1.0);
        }
        out.push(acc);
    }
    Ok(out)
}
