//! Gustafson–Kessel fuzzy clustering (an alternative to the paper's FCM clustering).
//!
//! FCM measures every cluster with the same Euclidean norm, so its fuzzy sets are round. GK
//! (Gustafson & Kessel 1979) gives cluster i its own norm-inducing matrix
//! $$A_i = (\rho_i \det F_i)^{1/p} F_i^{-1},\qquad
//!   F_i = \frac{\sum_k \mu_{ik}^\eta (z_k - v_i)(z_k - v_i)^\top}{\sum_k \mu_{ik}^\eta}$$
//! (ρ_i = 1: every cluster has unit volume), and the distance
//! $d_{ik}^2 = (z_k - v_i)^\top A_i (z_k - v_i)$. Clusters then follow elongated, tilted regions
//! of the data — for TS models this means rules along the hyperplanes where one local linear model
//! holds, which is why GK is the usual choice in TS identification (Babuška 1998).
//!
//! The memberships use the FCM formula (eq. 7) with these distances; the stopping rules are the
//! paper's eq. 9 and eq. 10. The iteration starts from the FCM partition (same seed), as Babuška
//! recommends. Numerics follow Babuška, van der Veen & Kaymak (2002): the eigenvalues of F_i are
//! clipped so that λ_max / λ_min ≤ [`MAX_CONDITION`] (a cluster of nearly collinear points would
//! otherwise make F_i singular), and F_i is blended with a small multiple of the data's overall
//! covariance ([`COVARIANCE_BLEND`]) so that a cluster cannot collapse into a line.
//!
//! Convention as in [`super::fcm`]: points are the columns of a p × N matrix; memberships are c × N.

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;

use super::error::{IdentError, Result};
use super::fcm::{fuzzy_c_means, memberships_from_d2, pow_fuzziness, FcmSettings};

/// Points per parallel block (fixed, so sums are reduced in the same order on any machine).
const BLOCK: usize = 2048;

/// Largest ratio of the eigenvalues of a cluster covariance F_i (Babuška et al. 2002 use 10¹⁵;
/// a smaller bound keeps the fuzzy sets from becoming needle-thin, which matters when the model
/// is evaluated away from the training data).
pub const MAX_CONDITION: f64 = 1e6;

/// Weight γ of the data's overall covariance blended into every F_i
/// (F_i ← (1−γ) F_i + γ det(F_0)^{1/p} I, Babuška et al. 2002).
pub const COVARIANCE_BLEND: f64 = 0.01;

/// Result of [`gustafson_kessel`].
#[derive(Debug, Clone, PartialEq)]
pub struct GkResult {
    /// Cluster centres v_i as the columns of a p × c matrix.
    pub centres: DMatrix<f64>,
    /// Norm-inducing matrices A_i (p × p, symmetric positive definite, det A_i = 1), one per
    /// cluster in the order of the centres.
    pub norms: Vec<DMatrix<f64>>,
    /// Memberships μ^i(z_k) as a c × N matrix, columns sum to one.
    pub memberships: DMatrix<f64>,
    /// GK iterations performed (after the FCM initialisation).
    pub iterations: usize,
    /// Final objective Σ μ^η d² with the GK distances.
    pub objective: f64,
    /// True when a stopping rule fired before the iteration cap.
    pub converged: bool,
}

/// Squared GK distance (z − v)ᵀ A (z − v) with `a` the p × p norm matrix (column-major slice).
#[inline]
pub fn gk_distance2(a: &[f64], v: &[f64], z: &[f64], diff: &mut [f64]) -> f64 {
    let p = v.len();
    for q in 0..p {
        diff[q] = z[q] - v[q];
    }
    let mut d2 = 0.0;
    for c in 0..p {
        let col = &a[c * p..(c + 1) * p];
        let mut t = 0.0;
        for r in 0..p {
            t += col[r] * diff[r];
        }
        d2 += t * diff[c];
    }
    d2.max(0.0)
}

/// Gustafson–Kessel clustering of the columns of `points` (p × N) with the FCM settings (c, η,
/// ξ, iteration cap, seed). Errors as [`fuzzy_c_means`].
pub fn gustafson_kessel(points: &DMatrix<f64>, settings: &FcmSettings) -> Result<GkResult> {
    let init = fuzzy_c_means(points, settings)?;
    let p = points.nrows();
    let c = settings.clusters;
    let eta = settings.fuzziness;
    let data = points.as_slice();
    let f0_scale = data_covariance_scale(points);

    let mut u = init.memberships;
    let mut centres = init.centres;
    let mut norms = vec![DMatrix::<f64>::identity(p, p); c];
    let mut j_old = f64::INFINITY;
    let mut objective = init.objective;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=settings.max_iterations {
        iterations = it;
        let acc = weighted_moments(data, u.as_slice(), p, c, eta);
        update_centres_and_norms(&acc, f0_scale, &mut centres, &mut norms);
        let (obj, change) = update_memberships(&mut u, data, &centres, &norms, eta);
        objective = obj;
        if !objective.is_finite() {
            return Err(IdentError::InvalidSetting(
                "Gustafson-Kessel clustering diverged (non-finite objective); use FCM \
                 (--clustering fcm) or fewer rules"
                    .into(),
            ));
        }
        let done = change < settings.tolerance || (objective - j_old).abs() < settings.tolerance;
        j_old = objective;
        if done {
            converged = true;
            break;
        }
    }
    Ok(GkResult {
        centres,
        norms,
        memberships: u,
        iterations,
        objective,
        converged,
    })
}

/// det(F_0)^{1/p} of the covariance F_0 of the whole data set, for the covariance blend.
fn data_covariance_scale(points: &DMatrix<f64>) -> f64 {
    let p = points.nrows();
    let n = points.ncols();
    let mean: Vec<f64> = (0..p).map(|q| points.row(q).mean()).collect();
    let mut f0 = DMatrix::<f64>::zeros(p, p);
    for z in points.as_slice().chunks(p) {
        for a in 0..p {
            for b in 0..p {
                f0[(a, b)] += (z[a] - mean[a]) * (z[b] - mean[b]);
            }
        }
    }
    f0 /= n as f64;
    geometric_mean_eigen(&f0).unwrap_or(1.0).max(1e-300)
}

/// The sums Σ μ^η, Σ μ^η z and Σ μ^η z zᵀ of every cluster (1 + p + p² values each, cluster
/// after cluster), in one parallel pass over the data in fixed blocks reduced in block order.
/// z is z-scored, so the second-moment form F = S₂/S₀ − v vᵀ loses nothing noticeable.
fn weighted_moments(data: &[f64], us: &[f64], p: usize, c: usize, eta: f64) -> Vec<f64> {
    let stride = 1 + p + p * p;
    let parts: Vec<Vec<f64>> = data
        .par_chunks(BLOCK * p)
        .zip(us.par_chunks(BLOCK * c))
        .map(|(zb, ub)| {
            let mut w = ub.to_vec();
            pow_fuzziness(&mut w, eta);
            let mut acc = vec![0.0; c * stride];
            for (z, wk) in zb.chunks(p).zip(w.chunks(c)) {
                for i in 0..c {
                    let wi = wk[i];
                    let a = &mut acc[i * stride..(i + 1) * stride];
                    a[0] += wi;
                    for q in 0..p {
                        let wz = wi * z[q];
                        a[1 + q] += wz;
                        let row = &mut a[1 + p + q * p..1 + p + (q + 1) * p];
                        for (r, zr) in row.iter_mut().zip(z) {
                            *r += wz * zr;
                        }
                    }
                }
            }
            acc
        })
        .collect();
    let mut acc = vec![0.0; c * stride];
    for part in parts {
        for (a, b) in acc.iter_mut().zip(part) {
            *a += b;
        }
    }
    acc
}

/// Centres v_i and norm matrices A_i from the weighted moments of [`weighted_moments`]: F_i
/// symmetrised and blended with the data covariance (`f0_scale` = det(F_0)^{1/p}). An empty
/// cluster keeps its centre and norm; so does a cluster whose F_i gives no norm.
fn update_centres_and_norms(
    acc: &[f64],
    f0_scale: f64,
    centres: &mut DMatrix<f64>,
    norms: &mut [DMatrix<f64>],
) {
    let (p, c) = centres.shape();
    let stride = 1 + p + p * p;
    for i in 0..c {
        let a = &acc[i * stride..(i + 1) * stride];
        let den = a[0];
        if !(den > 0.0 && den.is_finite()) {
            continue; // an empty cluster keeps its centre and norm
        }
        for q in 0..p {
            centres[(q, i)] = a[1 + q] / den;
        }
        let mut f = DMatrix::<f64>::zeros(p, p);
        for r in 0..p {
            for q in 0..p {
                f[(r, q)] = a[1 + p + r * p + q] / den - centres[(r, i)] * centres[(q, i)];
            }
        }
        f = (&f + f.transpose()) * 0.5;
        f = f * (1.0 - COVARIANCE_BLEND) + DMatrix::identity(p, p) * (COVARIANCE_BLEND * f0_scale);
        if let Some(a) = norm_matrix(&f) {
            norms[i] = a;
        }
    }
}

/// Memberships from the GK distances (eq. 7) written into `u` (c × N), in one parallel pass
/// in fixed blocks; returns the objective Σ μ^η d² and the largest membership change, reduced
/// in block order (the same result on any number of threads).
fn update_memberships(
    u: &mut DMatrix<f64>,
    data: &[f64],
    centres: &DMatrix<f64>,
    norms: &[DMatrix<f64>],
    eta: f64,
) -> (f64, f64) {
    let (p, c) = centres.shape();
    let cs = centres.as_slice();
    let parts: Vec<(f64, f64)> = u
        .as_mut_slice()
        .par_chunks_mut(BLOCK * c)
        .zip(data.par_chunks(BLOCK * p))
        .map(|(ub, zb)| {
            let (mut obj, mut ch) = (0.0f64, 0.0f64);
            let (mut d2, mut mu, mut diff) = (vec![0.0; c], vec![0.0; c], vec![0.0; p]);
            for (uk, z) in ub.chunks_mut(c).zip(zb.chunks(p)) {
                for i in 0..c {
                    d2[i] =
                        gk_distance2(norms[i].as_slice(), &cs[i * p..(i + 1) * p], z, &mut diff);
                }
                obj += memberships_from_d2(&d2, eta, &mut mu);
                for i in 0..c {
                    ch = ch.max((mu[i] - uk[i]).abs());
                    uk[i] = mu[i];
                }
            }
            (obj, ch)
        })
        .collect();
    parts
        .into_iter()
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, f64::max(a.1, b.1)))
}

/// det(F)^{1/p} F^{-1} with the eigenvalues of F clipped to λ_max / [`MAX_CONDITION`]; `None`
/// when F is not finite or not positive.
fn norm_matrix(f: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if f.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let p = f.nrows();
    let eig = SymmetricEigen::new(f.clone());
    let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
    if lmax.is_nan() || lmax <= 0.0 {
        return None;
    }
    let floor = lmax / MAX_CONDITION;
    let lam: Vec<f64> = eig.eigenvalues.iter().map(|l| l.max(floor)).collect();
    let gm = (lam.iter().map(|l| l.ln()).sum::<f64>() / p as f64).exp();
    let mut inv = DMatrix::<f64>::zeros(p, p);
    for (j, l) in lam.iter().enumerate() {
        let vj = eig.eigenvectors.column(j);
        inv += (vj * vj.transpose()) * (gm / l);
    }
    // Symmetrise against rounding.
    let sym = (&inv + inv.transpose()) * 0.5;
    Some(sym)
}

/// det(F)^{1/p} as the geometric mean of the (clipped) eigenvalues.
fn geometric_mean_eigen(f: &DMatrix<f64>) -> Option<f64> {
    let eig = SymmetricEigen::new(f.clone());
    let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
    if !(lmax > 0.0 && lmax.is_finite()) {
        return None;
    }
    let floor = lmax / MAX_CONDITION;
    let p = f.nrows() as f64;
    Some(
        (eig.eigenvalues
            .iter()
            .map(|l| l.max(floor).ln())
            .sum::<f64>()
            / p)
            .exp(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::fcm::SplitMix64;

    /// Two long thin clusters crossing at an angle: FCM's round sets mix them near the
    /// crossing and at the ends; GK's ellipsoidal sets follow the lines.
    fn two_lines(n: usize) -> (DMatrix<f64>, Vec<usize>) {
        let mut rng = SplitMix64::new(7);
        let mut pts = DMatrix::zeros(2, 2 * n);
        let mut label = Vec::new();
        for k in 0..2 * n {
            let t = rng.next_f64() * 10.0 - 5.0;
            let e = (rng.next_f64() - 0.5) * 0.2;
            let (x, y) = if k % 2 == 0 {
                (t, 0.5 * t + 3.0 + e)
            } else {
                (t, -0.5 * t - 3.0 + e)
            };
            pts[(0, k)] = x;
            pts[(1, k)] = y;
            label.push(k % 2);
        }
        (pts, label)
    }

    #[test]
    fn gk_norms_have_unit_determinant_and_follow_the_lines() {
        let (pts, label) = two_lines(400);
        let s = FcmSettings {
            clusters: 2,
            fuzziness: 2.0,
            ..Default::default()
        };
        let gk = gustafson_kessel(&pts, &s).unwrap();
        for a in &gk.norms {
            assert!(
                (a.determinant() - 1.0).abs() < 1e-6,
                "det {}",
                a.determinant()
            );
            // The long axis of each cluster (slope ±0.5) is the eigenvector of A's smallest
            // eigenvalue; its slope must be ±0.5.
            let e = SymmetricEigen::new(a.clone());
            let j = if e.eigenvalues[0] < e.eigenvalues[1] {
                0
            } else {
                1
            };
            let v = e.eigenvectors.column(j);
            let slope = v[1] / v[0];
            assert!((slope.abs() - 0.5).abs() < 0.05, "slope {slope}");
        }
        // Hard assignment agrees with the generating line (up to label swap).
        let agree = |u: &DMatrix<f64>| {
            let same = (0..label.len())
                .filter(|&k| (u[(1, k)] > u[(0, k)]) as usize == label[k])
                .count();
            same.max(label.len() - same) as f64 / label.len() as f64
        };
        let fcm = fuzzy_c_means(&pts, &s).unwrap();
        let a_gk = agree(&gk.memberships);
        let a_fcm = agree(&fcm.memberships);
        assert!(a_gk > 0.99, "GK assignment {a_gk}");
        assert!(a_gk >= a_fcm, "GK {a_gk} vs FCM {a_fcm}");
        for k in 0..pts.ncols() {
            let s: f64 = gk.memberships.column(k).sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }
}
