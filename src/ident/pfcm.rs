//! Possibilistic Fuzzy C-Means (Pal, Pal, Keller & Bezdek 2005), the clustering alternative the
//! paper names in its conclusion (§4, "PFCM").
//!
//! FCM's memberships of a point sum to one over the clusters, so a point far from every cluster
//! (an outlier, or a stretch of the flight outside the usual envelope) still pulls the centres
//! with its full share. PFCM adds a *typicality* t_ik ∈ (0, 1] that does not sum to one and
//! falls off with the distance from each centre, and minimises
//! $$J = \sum_{k}\sum_{i} \left(a\,\mu_{ik}^{\eta} + b\,t_{ik}^{\tau}\right) d_{ik}^2
//!       + \sum_i \gamma_i \sum_k (1 - t_{ik})^{\tau},\qquad \sum_i \mu_{ik} = 1,$$
//! with d_ik the Euclidean distance. Its minimisers are
//! - μ_ik: the FCM formula (eq. 7) with the same distances;
//! - t_ik = 1 / (1 + (b d_ik² / γ_i)^{1/(τ−1)});
//! - v_i = Σ_k (a μ^η + b t^τ) z_k / Σ_k (a μ^η + b t^τ).
//!
//! A point far from every centre has a small typicality everywhere, so it weighs less in the
//! centres than in FCM. The scales γ_i are fixed from the FCM partition the iteration starts
//! from (same seed): γ_i = Σ μ^η d² / Σ μ^η (Pal et al.'s choice with K = 1), the mean squared
//! distance of cluster i's members. This module uses a = b = 1 and τ = 2 (the settings of Pal
//! et al.'s examples); with τ = 2 the typicality is the Cauchy kernel 1 / (1 + d²/γ_i).
//!
//! The rule activations of a model use the FCM memberships (eq. 7) to the PFCM centres: they
//! sum to one, as the TS blend (eq. 3) needs, and new samples need nothing but the centres. The
//! typicalities only shape where the centres go.
//!
//! Convention as in [`super::fcm`]: points are the columns of a p × N matrix; memberships are c × N.

use nalgebra::DMatrix;
use rayon::prelude::*;

use super::error::{IdentError, Result};
use super::fcm::{fuzzy_c_means, memberships_from_d2, pow_fuzziness, FcmSettings};

/// Points per parallel block (fixed, so sums are reduced in the same order on any machine).
const BLOCK: usize = 2048;

/// Weight a of the fuzzy (membership) term.
pub const WEIGHT_MEMBERSHIP: f64 = 1.0;
/// Weight b of the possibilistic (typicality) term.
pub const WEIGHT_TYPICALITY: f64 = 1.0;
/// Typicality exponent τ (> 1); 2 gives the Cauchy kernel t = 1 / (1 + b d²/γ).
pub const TYPICALITY_EXPONENT: f64 = 2.0;

/// Result of [`possibilistic_fcm`].
#[derive(Debug, Clone, PartialEq)]
pub struct PfcmResult {
    /// Cluster centres v_i as the columns of a p × c matrix.
    pub centres: DMatrix<f64>,
    /// Memberships μ^i(z_k) as a c × N matrix (eq. 7 to the final centres), columns sum to one.
    pub memberships: DMatrix<f64>,
    /// Typicalities t_ik as a c × N matrix (each in (0, 1]).
    pub typicalities: DMatrix<f64>,
    /// The scales γ_i (squared distance at which a point's typicality is one half with τ = 2).
    pub gamma: Vec<f64>,
    /// PFCM iterations performed (after the FCM initialisation).
    pub iterations: usize,
    /// Final objective J.
    pub objective: f64,
    /// True when a stopping rule (eq. 9 or 10 on the memberships and J) fired before the cap.
    pub converged: bool,
}

/// Typicality with τ = 2 (or any τ > 1): t = 1 / (1 + (b d²/γ)^{1/(τ−1)}).
#[inline]
fn typicality(d2: f64, gamma: f64) -> f64 {
    let x = WEIGHT_TYPICALITY * d2 / gamma;
    let e = 1.0 / (TYPICALITY_EXPONENT - 1.0);
    let x = if e == 1.0 { x } else { x.powf(e) };
    1.0 / (1.0 + x)
}

/// Possibilistic Fuzzy C-Means on the columns of `points` (p × N) with the FCM settings (c, η,
/// ξ, iteration cap, seed); starts from FCM with the same settings. Errors as
/// [`fuzzy_c_means`], and a clear error when the iteration diverges.
pub fn possibilistic_fcm(points: &DMatrix<f64>, settings: &FcmSettings) -> Result<PfcmResult> {
    let init = fuzzy_c_means(points, settings)?;
    let p = points.nrows();
    let n = points.ncols();
    let c = settings.clusters;
    let eta = settings.fuzziness;
    let data = points.as_slice();
    let mut centres = init.centres;
    let mut u = init.memberships;
    let gamma = typicality_scales(data, &centres, &u, eta);

    let mut t = DMatrix::<f64>::zeros(c, n);
    let mut j_old = f64::INFINITY;
    let mut objective = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=settings.max_iterations {
        iterations = it;
        let (obj, change, acc) = pfcm_pass(&mut u, &mut t, data, &centres, &gamma, eta);
        objective = obj;
        if !objective.is_finite() {
            return Err(IdentError::InvalidSetting(
                "possibilistic FCM diverged (non-finite objective); use FCM (--clustering fcm) \
                 or check the antecedent data for extreme values"
                    .into(),
            ));
        }
        // Not on the first pass: the FCM start is a fixed point of the memberships, and the
        // centres have not moved yet.
        let done = it > 1
            && (change < settings.tolerance || (objective - j_old).abs() < settings.tolerance);
        j_old = objective;
        if done {
            // Keep the centres the final memberships were computed from.
            converged = true;
            break;
        }
        let stride = 1 + p;
        for i in 0..c {
            let a = &acc[i * stride..(i + 1) * stride];
            if a[0] > 0.0 && a[0].is_finite() {
                for q in 0..p {
                    centres[(q, i)] = a[1 + q] / a[0];
                }
            }
        }
    }
    Ok(PfcmResult {
        centres,
        memberships: u,
        typicalities: t,
        gamma,
        iterations,
        objective,
        converged,
    })
}

/// γ_i from the FCM partition: Σ μ^η d² / Σ μ^η per cluster. A cluster with no spread (all
/// members on the centre) gets a tiny positive scale.
fn typicality_scales(data: &[f64], centres: &DMatrix<f64>, u: &DMatrix<f64>, eta: f64) -> Vec<f64> {
    let (p, c) = centres.shape();
    let cs = centres.as_slice();
    let mut num = vec![0.0; c];
    let mut den = vec![0.0; c];
    let mut w = vec![0.0; c];
    for (z, uk) in data.chunks(p).zip(u.as_slice().chunks(c)) {
        w.copy_from_slice(uk);
        pow_fuzziness(&mut w, eta);
        for i in 0..c {
            let d2: f64 = z
                .iter()
                .zip(&cs[i * p..(i + 1) * p])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            num[i] += w[i] * d2;
            den[i] += w[i];
        }
    }
    num.iter()
        .zip(&den)
        .map(|(a, b)| {
            let g = if *b > 0.0 { a / b } else { 0.0 };
            if g.is_finite() && g > 1e-12 {
                g
            } else {
                1e-12
            }
        })
        .collect()
}

/// One PFCM pass from the centres: memberships (eq. 7) into `u` and typicalities into `t`;
/// returns the objective, the largest membership change and the sums of the next centres
/// (Σ w and Σ w z per cluster, w = a μ^η + b t^τ) — one parallel pass in fixed blocks,
/// reduced in block order (the same result on any number of threads).
fn pfcm_pass(
    u: &mut DMatrix<f64>,
    t: &mut DMatrix<f64>,
    data: &[f64],
    centres: &DMatrix<f64>,
    gamma: &[f64],
    eta: f64,
) -> (f64, f64, Vec<f64>) {
    let (p, c) = centres.shape();
    let cs = centres.as_slice();
    let stride = 1 + p;
    let parts: Vec<(f64, f64, Vec<f64>)> = u
        .as_mut_slice()
        .par_chunks_mut(BLOCK * c)
        .zip(t.as_mut_slice().par_chunks_mut(BLOCK * c))
        .zip(data.par_chunks(BLOCK * p))
        .map(|((ub, tb), zb)| {
            let (mut obj, mut ch) = (0.0f64, 0.0f64);
            let mut acc = vec![0.0; c * stride];
            let (mut d2, mut mu, mut w) = (vec![0.0; c], vec![0.0; c], vec![0.0; c]);
            for ((uk, tk), z) in ub.chunks_mut(c).zip(tb.chunks_mut(c)).zip(zb.chunks(p)) {
                for i in 0..c {
                    d2[i] = z
                        .iter()
                        .zip(&cs[i * p..(i + 1) * p])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                }
                memberships_from_d2(&d2, eta, &mut mu);
                w.copy_from_slice(&mu);
                pow_fuzziness(&mut w, eta);
                for i in 0..c {
                    ch = ch.max((mu[i] - uk[i]).abs());
                    uk[i] = mu[i];
                    let ti = typicality(d2[i], gamma[i]);
                    tk[i] = ti;
                    let tt = ti.powf(TYPICALITY_EXPONENT);
                    let wi = WEIGHT_MEMBERSHIP * w[i] + WEIGHT_TYPICALITY * tt;
                    obj += wi * d2[i] + gamma[i] * (1.0 - ti).powf(TYPICALITY_EXPONENT);
                    let a = &mut acc[i * stride..(i + 1) * stride];
                    a[0] += wi;
                    for (q, zq) in z.iter().enumerate() {
                        a[1 + q] += wi * zq;
                    }
                }
            }
            (obj, ch, acc)
        })
        .collect();
    let mut acc = vec![0.0; c * stride];
    let (mut obj, mut change) = (0.0f64, 0.0f64);
    for (o, ch, part) in parts {
        obj += o;
        change = change.max(ch);
        for (a, b) in acc.iter_mut().zip(part) {
            *a += b;
        }
    }
    (obj, change, acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two round clusters at (±2, 0) (deterministic jitter) and, with `outliers`, far points
    /// spread along y ∈ [6, 10] at x ≈ 0 — equidistant from both clusters.
    fn clusters_with_outliers(per: usize, outliers: usize) -> DMatrix<f64> {
        let mut cols = Vec::new();
        let mut rng = super::super::fcm::SplitMix64::new(7);
        for &cx in &[-CX, CX] {
            for _ in 0..per {
                let (a, b) = (rng.next_f64() - 0.5, rng.next_f64() - 0.5);
                cols.push([cx + 0.8 * a, 0.8 * b]);
            }
        }
        for _ in 0..outliers {
            let (a, b) = (rng.next_f64() - 0.5, rng.next_f64() - 0.5);
            cols.push([0.5 * a, 8.0 + 4.0 * b]);
        }
        DMatrix::from_fn(2, cols.len(), |r, k| cols[k][r])
    }

    fn settings() -> FcmSettings {
        FcmSettings {
            clusters: 2,
            fuzziness: 2.0,
            tolerance: 1e-9,
            max_iterations: 500,
            seed: 3,
        }
    }

    /// Distance of the found centres (sorted by x) from (−2, 0) and (2, 0), the larger one.
    fn centre_error(c: &DMatrix<f64>) -> f64 {
        let mut cs: Vec<(f64, f64)> = (0..c.ncols()).map(|i| (c[(0, i)], c[(1, i)])).collect();
        cs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let e0 = ((cs[0].0 + CX).powi(2) + cs[0].1.powi(2)).sqrt();
        let e1 = ((cs[1].0 - CX).powi(2) + cs[1].1.powi(2)).sqrt();
        e0.max(e1)
    }

    const OUTLIERS: usize = 12;
    const CX: f64 = 6.0;

    #[test]
    fn pfcm_centres_are_pulled_less_by_outliers_than_fcm() {
        let pts = clusters_with_outliers(100, OUTLIERS);
        let fcm = fuzzy_c_means(&pts, &settings()).unwrap();
        let pf = possibilistic_fcm(&pts, &settings()).unwrap();
        assert!(
            pf.converged,
            "PFCM did not converge in {} iterations",
            pf.iterations
        );
        let (ef, ep) = (centre_error(&fcm.centres), centre_error(&pf.centres));
        // FCM's centres move toward the outliers (measured: 0.33); PFCM's clearly less (0.19).
        assert!(
            ef > 0.25,
            "FCM centre error {ef} — the outliers should pull it"
        );
        assert!(ep < 0.7 * ef, "PFCM centre error {ep} vs FCM {ef}");
        // Memberships still sum to one; typicalities of the outliers are small, of members large.
        for k in 0..pts.ncols() {
            let s: f64 = pf.memberships.column(k).sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
        let n = pts.ncols();
        let outlier_t = (n - OUTLIERS..n)
            .map(|k| pf.typicalities.column(k).max())
            .fold(0.0f64, f64::max);
        let member_t = (0..200)
            .map(|k| pf.typicalities.column(k).max())
            .fold(1.0f64, f64::min);
        assert!(outlier_t < 0.1, "outlier typicality {outlier_t}");
        assert!(member_t > 0.3, "member typicality {member_t}");
    }

    #[test]
    fn pfcm_matches_fcm_on_clean_clusters_and_is_deterministic() {
        let pts = clusters_with_outliers(150, 0);
        let fcm = fuzzy_c_means(&pts, &settings()).unwrap();
        let pf = possibilistic_fcm(&pts, &settings()).unwrap();
        assert!(centre_error(&fcm.centres) < 0.15);
        assert!(centre_error(&pf.centres) < 0.15);
        let again = possibilistic_fcm(&pts, &settings()).unwrap();
        assert_eq!(pf, again);
        assert!(pf.gamma.iter().all(|g| g.is_finite() && *g > 0.0));
    }
}
