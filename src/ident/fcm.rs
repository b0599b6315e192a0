//! Fuzzy C-Means clustering (paper eq. 6–10), seeded and deterministic.
//!
//! Given points z_k ∈ ℝᵖ (k = 1..N) FCM minimises
//! $$J_m = \sum_{k=1}^{N}\sum_{i=1}^{c} (\mu^i(z_k))^{\eta}\,\|z_k - v_i\|^2 \quad\text{(eq. 6)}$$
//! by alternating the centre update (eq. 8) and the membership update (eq. 7, in its standard
//! form $\mu^i(z) = 1/\sum_j (\|z-v_i\|/\|z-v_j\|)^{2/(\eta-1)}$) until the largest membership
//! change (eq. 9, max-norm) or the change of the objective (eq. 10) is below ξ.
//!
//! Convention: points are the **columns** of a p × N matrix; memberships are a c × N matrix
//! (the paper's U), each column summing to one.

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{IdentError, Result};

/// Settings of Fuzzy C-Means, checked by [`FcmSettings::validate`] before fitting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FcmSettings {
    /// Number of clusters c (≥ 2).
    pub clusters: usize,
    /// Fuzziness exponent η (> 1); 1.25 in the paper.
    pub fuzziness: f64,
    /// Tolerance ξ of both stopping rules (eq. 9 and eq. 10); 0.001 in the paper.
    pub tolerance: f64,
    /// Iteration cap (the result records whether it converged before the cap).
    pub max_iterations: usize,
    /// Seed of the initialisation (recorded in the result and the model).
    pub seed: u64,
}

impl Default for FcmSettings {
    fn default() -> Self {
        Self {
            clusters: 2,
            fuzziness: 1.25,
            tolerance: 1e-3,
            max_iterations: 300,
            seed: 0,
        }
    }
}

impl FcmSettings {
    /// Check the settings: c ≥ 2, η > 1 finite, ξ > 0 finite, at least one iteration.
    pub fn validate(&self) -> Result<()> {
        if self.clusters < 2 {
            return Err(IdentError::InvalidClusters(self.clusters));
        }
        if !self.fuzziness.is_finite() || self.fuzziness <= 1.0 {
            return Err(IdentError::InvalidFuzziness(self.fuzziness));
        }
        if !self.tolerance.is_finite() || self.tolerance <= 0.0 {
            return Err(IdentError::InvalidSetting(format!(
                "FCM tolerance must be a positive number (got {})",
                self.tolerance
            )));
        }
        if self.max_iterations == 0 {
            return Err(IdentError::InvalidSetting(
                "FCM needs at least one iteration".into(),
            ));
        }
        Ok(())
    }
}

/// Result of [`fuzzy_c_means`].
#[derive(Debug, Clone, PartialEq)]
pub struct FcmResult {
    /// Cluster centres v_i as the columns of a p × c matrix (eq. 8).
    pub centres: DMatrix<f64>,
    /// Memberships μ^i(z_k) as a c × N matrix (eq. 7), columns sum to one.
    pub memberships: DMatrix<f64>,
    /// Iterations performed.
    pub iterations: usize,
    /// Final objective J_m (eq. 6).
    pub objective: f64,
    /// True when a stopping rule (eq. 9 or 10) fired before the iteration cap.
    pub converged: bool,
    /// The seed used.
    pub seed: u64,
    /// Iterations on the subsample before `iterations` on all points (0: no subsample stage,
    /// fewer than [`WARM_START_MIN_POINTS`] points).
    pub subsample_iterations: usize,
}

/// SplitMix64: a tiny, well-mixed seeded generator (enough for initialisation).
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub(crate) fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// The membership exponent e = 1/(η−1) with fast paths for integer e (η = 1.25 → e = 4).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Exponent {
    e: f64,
    int: Option<i32>,
}

impl Exponent {
    pub(crate) fn new(eta: f64) -> Self {
        let e = 1.0 / (eta - 1.0);
        let r = e.round();
        let int = if (e - r).abs() < 1e-12 && (1.0..=64.0).contains(&r) {
            Some(r as i32)
        } else {
            None
        };
        Self { e, int }
    }
    /// x^(−e) for x = squared distance > 0.
    #[inline]
    fn inv_pow(&self, d2: f64) -> f64 {
        match self.int {
            Some(1) => 1.0 / d2,
            Some(2) => 1.0 / (d2 * d2),
            Some(4) => {
                let t = d2 * d2;
                1.0 / (t * t)
            }
            Some(i) => 1.0 / d2.powi(i),
            None => d2.powf(-self.e),
        }
    }
    /// y^e for y = 1/d² (so the result is d^(−2e)).
    #[inline]
    fn pow_inv(&self, y: f64) -> f64 {
        match self.int {
            Some(1) => y,
            Some(2) => y * y,
            Some(4) => {
                let t = y * y;
                t * t
            }
            Some(i) => y.powi(i),
            None => y.powf(self.e),
        }
    }
    /// x^(1/e).
    #[inline]
    fn root(&self, x: f64) -> f64 {
        match self.int {
            Some(1) => x,
            Some(2) => x.sqrt(),
            Some(4) => x.sqrt().sqrt(),
            _ => x.powf(1.0 / self.e),
        }
    }
}

/// Memberships of one point `z` (length p) in the clusters whose centres are the columns of
/// `centres` (p × c), eq. 7: $\mu^i = (d_i^2)^{-e} / \sum_j (d_j^2)^{-e}$ with e = 1/(η−1).
/// A point on a centre gets membership one there (shared equally among coincident centres).
/// Writes c values into `out` and returns the point's objective contribution
/// $\sum_i \mu_i^\eta d_i^2$ (eq. 6).
pub fn point_memberships(
    centres: &DMatrix<f64>,
    fuzziness: f64,
    z: &[f64],
    out: &mut [f64],
) -> f64 {
    point_memberships_exp(centres, Exponent::new(fuzziness), z, out)
}

#[inline]
fn point_memberships_exp(centres: &DMatrix<f64>, ex: Exponent, z: &[f64], out: &mut [f64]) -> f64 {
    let c = squared_distances(centres, z, out);
    memberships_from_d2_exp(ex, &mut out[..c])
}

/// The squared distances of `z` to every centre (column of `centres`) into `out`; returns
/// the number of centres.
#[inline]
fn squared_distances(centres: &DMatrix<f64>, z: &[f64], out: &mut [f64]) -> usize {
    let p = centres.nrows();
    let c = centres.ncols();
    let cs = centres.as_slice();
    for (i, o) in out[..c].iter_mut().enumerate() {
        let v = &cs[i * p..(i + 1) * p];
        let mut d2 = 0.0;
        for (a, b) in z.iter().zip(v) {
            let t = a - b;
            d2 += t * t;
        }
        *o = d2;
    }
    c
}

/// Eq. 7 from given squared distances `d2` (one per cluster, any norm — Euclidean for FCM, the
/// cluster norms for Gustafson–Kessel): writes the memberships into `out` and returns
/// Σ μ_i^η d_i². A zero distance gets membership one (shared among ties).
pub fn memberships_from_d2(d2: &[f64], fuzziness: f64, out: &mut [f64]) -> f64 {
    let c = d2.len();
    out[..c].copy_from_slice(d2);
    memberships_from_d2_exp(Exponent::new(fuzziness), &mut out[..c])
}

/// [`point_memberships`] without the objective, with the exponent computed beforehand: what
/// evaluating a model's activations needs, sample after sample.
pub(crate) fn point_memberships_only(
    centres: &DMatrix<f64>,
    ex: Exponent,
    z: &[f64],
    out: &mut [f64],
) {
    let c = squared_distances(centres, z, out);
    memberships_in_place::<false>(ex, &mut out[..c]);
}

/// [`memberships_from_d2`] in place, without the objective, with the exponent computed
/// beforehand.
pub(crate) fn memberships_from_d2_only(ex: Exponent, w: &mut [f64]) {
    memberships_in_place::<false>(ex, w);
}

/// In place: `w` holds squared distances on entry and memberships on return.
#[inline]
fn memberships_from_d2_exp(ex: Exponent, w: &mut [f64]) -> f64 {
    memberships_in_place::<true>(ex, w)
}

/// In place: `w` holds squared distances on entry and memberships on return; the objective
/// Σ μ_i^η d_i² when `OBJECTIVE` (else 0).
#[inline]
fn memberships_in_place<const OBJECTIVE: bool>(ex: Exponent, w: &mut [f64]) -> f64 {
    let mut zeros = 0usize;
    let mut sum = 0.0;
    let mut best = 0;
    let mut best_d = f64::INFINITY;
    for (i, o) in w.iter_mut().enumerate() {
        let d2 = *o;
        if d2 < best_d {
            best_d = d2;
            best = i;
        }
        if d2 <= f64::MIN_POSITIVE {
            zeros += 1;
            *o = f64::INFINITY;
        } else {
            let x = ex.inv_pow(d2);
            *o = x;
            sum += x;
        }
    }
    if zeros > 0 {
        for o in w.iter_mut() {
            *o = if o.is_infinite() {
                1.0 / zeros as f64
            } else {
                0.0
            };
        }
        return 0.0;
    }
    if !(sum.is_finite() && sum > 0.0) {
        // All distances so large that every weight underflowed (or so small it overflowed):
        // fall back to the nearest-centre decision.
        for (i, o) in w.iter_mut().enumerate() {
            *o = if i == best { 1.0 } else { 0.0 };
        }
        return best_d;
    }
    let inv = 1.0 / sum;
    for o in w.iter_mut() {
        *o *= inv;
    }
    if !OBJECTIVE {
        return 0.0;
    }
    // Σ μ_i^η d_i² = S^(−1/e) (because μ_i^(1/e) = d_i^(−2) S^(−1/e) and Σ μ_i = 1).
    1.0 / ex.root(sum)
}

/// Number of fixed blocks the data are split into for parallel passes (fixed so that sums are
/// reduced in the same order whatever the number of threads: results are reproducible).
const BLOCK: usize = 4096;

struct PassOut {
    objective: f64,
    num: Vec<f64>,
    den: Vec<f64>,
    max_change: f64,
}

/// From this many points on, [`fuzzy_c_means`] starts from the centres of a subsample.
pub const WARM_START_MIN_POINTS: usize = 40_000;
/// The subsample's size (about): every ⌈N / this⌉-th point.
pub const WARM_START_POINTS: usize = 10_000;

/// Fuzzy C-Means (Algorithm 1 of the paper) on the columns of `points` (p × N).
///
/// Initialisation (seeded): c distinct points are drawn by k-means++ (D² sampling) with
/// `settings.seed`, and U⁽⁰⁾ is eq. 7 applied to them — a random initialisation as in the paper
/// but one that converges in far fewer iterations than uniformly random memberships.
/// Each iteration computes the centres from U (eq. 8), the new memberships (eq. 7) and the
/// objective (eq. 6), and stops when max|ΔU| < ξ (eq. 9) or |ΔJ| < ξ (eq. 10).
///
/// With [`WARM_START_MIN_POINTS`] points or more, the k-means++ centres are first refined by
/// the same iteration on a systematic subsample (every k-th point, about
/// [`WARM_START_POINTS`] of them, spread over the whole record), and the iteration on all
/// points starts from the subsample's centres. It ends by the same stopping rule on all
/// points, so the result is a fixed point of the same iteration; only the start differs, and
/// most iterations run on a tenth of the data or less.
///
/// Errors: invalid settings, fewer points than clusters, non-finite values.
pub fn fuzzy_c_means(points: &DMatrix<f64>, settings: &FcmSettings) -> Result<FcmResult> {
    check_points(points, settings)?;
    let (p, n, c) = (points.nrows(), points.ncols(), settings.clusters);
    if n >= WARM_START_MIN_POINTS {
        let stride = n.div_ceil(WARM_START_POINTS);
        let sub = DMatrix::from_fn(p, n.div_ceil(stride), |q, j| points[(q, j * stride)]);
        // A subsample that cannot be clustered (too few distinct points) starts cold.
        if let Ok(warm) = fuzzy_c_means_from(&sub, settings, kmeanspp(&sub, c, settings.seed)) {
            let mut full = fuzzy_c_means_from(points, settings, warm.centres)?;
            full.subsample_iterations = warm.iterations;
            return Ok(full);
        }
    }
    fuzzy_c_means_from(points, settings, kmeanspp(points, c, settings.seed))
}

/// The checks of [`fuzzy_c_means`].
fn check_points(points: &DMatrix<f64>, settings: &FcmSettings) -> Result<()> {
    settings.validate()?;
    let p = points.nrows();
    let n = points.ncols();
    let c = settings.clusters;
    if p == 0 {
        return Err(IdentError::InvalidSetting(
            "FCM needs at least one antecedent variable".into(),
        ));
    }
    if n < c + 1 {
        return Err(IdentError::TooFewSamples {
            what: format!("Fuzzy C-Means with c = {c}"),
            needed: c + 1,
            got: n,
        });
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(IdentError::NonFinite {
            channel: format!("antecedent variable {}", k % p),
            sample: k / p,
            value: format!("{}", points[k]),
        });
    }
    Ok(())
}

/// [`fuzzy_c_means`] (checked points) from the given centres (p × c) instead of k-means++.
pub(crate) fn fuzzy_c_means_from(
    points: &DMatrix<f64>,
    settings: &FcmSettings,
    start: DMatrix<f64>,
) -> Result<FcmResult> {
    let (p, n, c) = (points.nrows(), points.ncols(), settings.clusters);
    let ex = Exponent::new(settings.fuzziness);
    let data = points.as_slice();
    let mut centres = start;
    // Block-major structure-of-arrays copies for the vectorised passes.
    let zb = to_blocks(data, n, p);
    let mut ub = vec![0.0; n * c];
    // U(0) from the initial centres (eq. 7) and, from the same pass's sums, the centres of
    // U(0) (eq. 8).
    let first = membership_pass(&zb, n, p, c, &centres, ex, &mut ub);
    first.update_centres(&mut centres);
    let mut j_old = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    let mut objective = f64::INFINITY;
    for it in 1..=settings.max_iterations {
        iterations = it;
        // eq. 7 (new memberships from the centres), eq. 6 (objective) and the sums of eq. 8
        // for the next centres, in one pass over the data.
        let pass = membership_pass(&zb, n, p, c, &centres, ex, &mut ub);
        objective = pass.objective;
        let done =
            pass.max_change < settings.tolerance || (objective - j_old).abs() < settings.tolerance;
        j_old = objective;
        if done {
            // Keep the centres the final memberships were computed from (eq. 7 of the stored
            // centres reproduces them exactly).
            converged = true;
            break;
        }
        pass.update_centres(&mut centres);
    }
    let mut u = DMatrix::<f64>::zeros(c, n);
    from_blocks(&ub, n, c, u.as_mut_slice());
    Ok(FcmResult {
        centres,
        memberships: u,
        iterations,
        objective,
        converged,
        seed: settings.seed,
        subsample_iterations: 0,
    })
}

/// μ^η in place for every value (fast paths for η = 1 + 1/e with integer e, e.g. 1.25).
pub(crate) fn pow_fuzziness(values: &mut [f64], eta: f64) {
    let ex = Exponent::new(eta);
    for v in values {
        *v = pow_eta(*v, eta, ex);
    }
}

#[inline]
fn pow_eta(mu: f64, eta: f64, ex: Exponent) -> f64 {
    // μ^η = μ · μ^(1/e) with e = 1/(η−1).
    match ex.int {
        Some(_) => mu * ex.root(mu),
        None => mu.powf(eta),
    }
}

/// Dot product with four accumulators.
#[inline]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for j in 0..4 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Point-major `x` (dim values per point, n points) to block-major structure of arrays: for
/// each block of [`BLOCK`] points (the last may be shorter, of length len), dim runs of len.
fn to_blocks(x: &[f64], n: usize, dim: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * dim];
    let mut k0 = 0;
    while k0 < n {
        let len = BLOCK.min(n - k0);
        let base = k0 * dim;
        for t in 0..len {
            for q in 0..dim {
                out[base + q * len + t] = x[(k0 + t) * dim + q];
            }
        }
        k0 += len;
    }
    out
}

/// Inverse of [`to_blocks`].
fn from_blocks(b: &[f64], n: usize, dim: usize, x: &mut [f64]) {
    let mut k0 = 0;
    while k0 < n {
        let len = BLOCK.min(n - k0);
        let base = k0 * dim;
        for t in 0..len {
            for q in 0..dim {
                x[(k0 + t) * dim + q] = b[base + q * len + t];
            }
        }
        k0 += len;
    }
}

/// Membership update (eq. 7) in place on block-major memberships `ub`, returning the
/// objective (eq. 6), max |ΔU| (eq. 9) and the sums Σ μ^η z and Σ μ^η of eq. 8 for the next
/// centres. Uses μ_i^η = μ_i · d_i^{−2} · S^{−1/e} with S = Σ_j d_j^{−2e}, so each point needs a
/// single root, and Σ_i μ_i^η d_i² = S^{−1/e}. Loops run over points (vectorisable).
fn membership_pass(
    zb: &[f64],
    n: usize,
    p: usize,
    c: usize,
    centres: &DMatrix<f64>,
    ex: Exponent,
    ub: &mut [f64],
) -> PassOut {
    let partials: Vec<PassOut> = ub
        .par_chunks_mut(BLOCK * c)
        .zip(zb.par_chunks(BLOCK * p))
        .map(|(ublk, zblk)| block_pass(ublk, zblk, p, centres, ex))
        .collect();
    let _ = n;
    let mut total = PassOut::zero(p, c);
    for part in partials {
        total.objective += part.objective;
        total.max_change = total.max_change.max(part.max_change);
        for (a, b) in total.num.iter_mut().zip(&part.num) {
            *a += b;
        }
        for (a, b) in total.den.iter_mut().zip(&part.den) {
            *a += b;
        }
    }
    total
}

impl PassOut {
    /// Eq. 8 from the pass's sums: each centre (column of the p × c `centres`) to
    /// Σ μ^η z / Σ μ^η; a cluster with no weight keeps its centre.
    fn update_centres(&self, centres: &mut DMatrix<f64>) {
        let p = centres.nrows();
        for (i, &den) in self.den.iter().enumerate() {
            if den > 0.0 && den.is_finite() {
                for q in 0..p {
                    centres[(q, i)] = self.num[i * p + q] / den;
                }
            }
        }
    }

    /// All sums zero, for p variables and c clusters.
    fn zero(p: usize, c: usize) -> Self {
        PassOut {
            objective: 0.0,
            max_change: 0.0,
            num: vec![0.0; p * c],
            den: vec![0.0; c],
        }
    }
}

/// [`membership_pass`] on one block of points (`zblk` and `ublk` block-major, `len` points):
/// the vectorised update, redone point by point when a point is degenerate (on a centre, or
/// under/overflow) or the objective is not finite.
fn block_pass(
    ublk: &mut [f64],
    zblk: &[f64],
    p: usize,
    centres: &DMatrix<f64>,
    ex: Exponent,
) -> PassOut {
    // One monomorphic copy per common exponent: a `match` per element keeps the loops scalar.
    match ex.int {
        Some(1) => block_pass_with(ublk, zblk, p, centres, ex, |y| y, |x| x),
        Some(2) => block_pass_with(ublk, zblk, p, centres, ex, |y| y * y, f64::sqrt),
        Some(4) => block_pass_with(
            ublk,
            zblk,
            p,
            centres,
            ex,
            |y| {
                let t = y * y;
                t * t
            },
            |x| x.sqrt().sqrt(),
        ),
        _ => block_pass_with(
            ublk,
            zblk,
            p,
            centres,
            ex,
            |y| ex.pow_inv(y),
            |x| ex.root(x),
        ),
    }
}

/// [`block_pass`] with the exponent's y ↦ y^e (`pow`) and x ↦ x^(1/e) (`root`) given as
/// closures (the same values as [`Exponent::pow_inv`] and [`Exponent::root`]).
#[inline(always)]
fn block_pass_with(
    ublk: &mut [f64],
    zblk: &[f64],
    p: usize,
    centres: &DMatrix<f64>,
    ex: Exponent,
    pow: impl Fn(f64) -> f64 + Copy,
    root: impl Fn(f64) -> f64,
) -> PassOut {
    let c = centres.ncols();
    let len = zblk.len() / p;
    let mut out = PassOut::zero(p, c);
    let mut s = inverse_distances(zblk, p, centres.as_slice(), pow);
    // S^(1/e) and the degenerate points (on a centre, or under/overflow).
    let bad = s.sum.iter().any(|s| !(s.is_finite() && *s > 0.0));
    let rinv: Vec<f64> = s.sum.iter().map(|&s| 1.0 / root(s)).collect();
    out.objective = dot4(&rinv, &vec![1.0; len]);
    update_block(ublk, zblk, p, &mut s, &rinv, &mut out);
    if bad || !out.objective.is_finite() {
        out = careful_block_pass(ublk, zblk, p, centres, ex);
    }
    out
}

/// Work arrays of one block (cluster-major runs of `len` values): `invd` = d_ik^{−2},
/// `w` = d_ik^{−2/(η−1)} (later μ_ik^η), `sum` = S_k = Σ_i w_ik.
struct BlockScratch {
    invd: Vec<f64>,
    w: Vec<f64>,
    sum: Vec<f64>,
}

/// The inverse squared distances of every point of the block to every centre (`cs`, p values
/// per centre) and their powers and sums.
#[inline(always)]
fn inverse_distances(zblk: &[f64], p: usize, cs: &[f64], pow: impl Fn(f64) -> f64) -> BlockScratch {
    let c = cs.len() / p;
    let len = zblk.len() / p;
    let mut invd = vec![0.0; c * len];
    let mut w = vec![0.0; c * len];
    let mut sum = vec![0.0; len];
    for i in 0..c {
        let v = &cs[i * p..(i + 1) * p];
        let id = &mut invd[i * len..(i + 1) * len];
        let d2: &mut [f64] = id;
        d2.iter_mut().for_each(|x| *x = 0.0);
        for (q, vq) in v.iter().enumerate() {
            let zq = &zblk[q * len..(q + 1) * len];
            for (d, z) in d2.iter_mut().zip(zq) {
                let t = z - vq;
                *d += t * t;
            }
        }
        let wi = &mut w[i * len..(i + 1) * len];
        for ((wv, d), s) in wi.iter_mut().zip(d2.iter_mut()).zip(sum.iter_mut()) {
            let inv = 1.0 / *d;
            *d = inv;
            let x = pow(inv);
            *wv = x;
            *s += x;
        }
    }
    BlockScratch { invd, w, sum }
}

/// The new memberships μ_ik = w_ik / S_k into `ublk`, their largest change, μ^η and the
/// block's sums of eq. 8 into `out` (`rinv` = S_k^{−1/e}).
fn update_block(
    ublk: &mut [f64],
    zblk: &[f64],
    p: usize,
    s: &mut BlockScratch,
    rinv: &[f64],
    out: &mut PassOut,
) {
    let c = out.den.len();
    let len = zblk.len() / p;
    let sum = &s.sum;
    for i in 0..c {
        let wi = &mut s.w[i * len..(i + 1) * len];
        let id = &s.invd[i * len..(i + 1) * len];
        let ui = &mut ublk[i * len..(i + 1) * len];
        // Four independent accumulators (the reductions are latency-bound otherwise).
        let mut den4 = [0.0f64; 4];
        let mut ch4 = [0.0f64; 4];
        let body = len - len % 4;
        for (((w4, i4), u4), (s4, r4)) in wi[..body]
            .chunks_exact_mut(4)
            .zip(id[..body].chunks_exact(4))
            .zip(ui[..body].chunks_exact_mut(4))
            .zip(
                sum[..body]
                    .chunks_exact(4)
                    .zip(rinv[..body].chunks_exact(4)),
            )
        {
            for j in 0..4 {
                let mu = w4[j] / s4[j];
                let d = (mu - u4[j]).abs();
                // f64::max (a NaN d keeps ch as well) without its NaN branch, so that the loop
                // vectorises.
                if d > ch4[j] {
                    ch4[j] = d;
                }
                u4[j] = mu;
                let me = mu * i4[j] * r4[j];
                w4[j] = me;
                den4[j] += me;
            }
        }
        let mut t = body;
        while t < len {
            let mu = wi[t] / sum[t];
            ch4[0] = ch4[0].max((mu - ui[t]).abs());
            ui[t] = mu;
            let me = mu * id[t] * rinv[t];
            wi[t] = me;
            den4[0] += me;
            t += 1;
        }
        let den = (den4[0] + den4[1]) + (den4[2] + den4[3]);
        let change = ch4[0].max(ch4[1]).max(ch4[2].max(ch4[3]));
        out.den[i] = den;
        out.max_change = out.max_change.max(change);
        for q in 0..p {
            let zq = &zblk[q * len..(q + 1) * len];
            out.num[i * p + q] = dot4(wi, zq);
        }
    }
}

/// [`block_pass`] done carefully, point by point (eq. 7 with the degenerate cases handled).
fn careful_block_pass(
    ublk: &mut [f64],
    zblk: &[f64],
    p: usize,
    centres: &DMatrix<f64>,
    ex: Exponent,
) -> PassOut {
    let c = centres.ncols();
    let len = zblk.len() / p;
    let mut out = PassOut::zero(p, c);
    let mut z = vec![0.0; p];
    let mut mu = vec![0.0; c];
    for t in 0..len {
        for q in 0..p {
            z[q] = zblk[q * len + t];
        }
        out.objective += point_memberships_exp(centres, ex, &z, &mut mu);
        for i in 0..c {
            let prev = ublk[i * len + t];
            out.max_change = out.max_change.max((mu[i] - prev).abs());
            ublk[i * len + t] = mu[i];
            let me = pow_eta(mu[i], 1.0 + 1.0 / ex.e, ex);
            out.den[i] += me;
            for (acc, zq) in out.num[i * p..(i + 1) * p].iter_mut().zip(&z) {
                *acc += me * zq;
            }
        }
    }
    out
}

/// Seeded k-means++ choice of c initial centres (columns of a p × c matrix).
fn kmeanspp(points: &DMatrix<f64>, c: usize, seed: u64) -> DMatrix<f64> {
    let p = points.nrows();
    let n = points.ncols();
    let mut rng = SplitMix64::new(seed);
    let mut centres = DMatrix::<f64>::zeros(p, c);
    let first = (rng.next_u64() % n as u64) as usize;
    centres.set_column(0, &points.column(first));
    let data = points.as_slice();
    let dist = |k: usize, v: &[f64]| -> f64 {
        data[k * p..(k + 1) * p]
            .iter()
            .zip(v)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    };
    let c0: Vec<f64> = centres.column(0).iter().copied().collect();
    let mut d2: Vec<f64> = (0..n).map(|k| dist(k, &c0)).collect();
    for i in 1..c {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let target = rng.next_f64() * total;
            let mut acc = 0.0;
            let mut chosen = n - 1;
            for (k, d) in d2.iter().enumerate() {
                acc += d;
                if acc > target {
                    chosen = k;
                    break;
                }
            }
            chosen
        } else {
            (rng.next_u64() % n as u64) as usize
        };
        centres.set_column(i, &points.column(pick));
        let ci: Vec<f64> = centres.column(i).iter().copied().collect();
        for (k, d) in d2.iter_mut().enumerate() {
            let nd = dist(k, &ci);
            if nd < *d {
                *d = nd;
            }
        }
    }
    centres
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` points (2 × n) around three centres, in time-ordered runs as a flight log's.
    fn three_clusters(n: usize) -> DMatrix<f64> {
        let mut rng = SplitMix64::new(11);
        let centres = [(-2.0, 0.0), (0.0, 1.5), (2.5, -0.5)];
        DMatrix::from_fn(2, n, |q, k| {
            let (a, b) = centres[(k / 500) % 3];
            let noise = rng.next_f64() - 0.5;
            (if q == 0 { a } else { b }) + 0.6 * noise
        })
    }

    #[test]
    fn large_data_start_from_a_subsample_and_reach_the_same_clusters() {
        let settings = FcmSettings {
            clusters: 3,
            fuzziness: 2.0,
            ..FcmSettings::default()
        };
        let pts = three_clusters(WARM_START_MIN_POINTS + 1000);
        let warm = fuzzy_c_means(&pts, &settings).unwrap();
        let cold = fuzzy_c_means_from(&pts, &settings, kmeanspp(&pts, 3, settings.seed)).unwrap();
        assert!(warm.subsample_iterations > 0 && warm.converged && cold.converged);
        assert!(warm.iterations < cold.iterations, "{warm:?} {cold:?}");
        // The same three clusters, to well within their spread (0.6 wide).
        for i in 0..3 {
            let near = (0..3)
                .map(|j| (warm.centres.column(i) - cold.centres.column(j)).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(near < 0.02, "centre {i}: {near}");
        }
        let small = fuzzy_c_means(&three_clusters(WARM_START_MIN_POINTS - 1), &settings).unwrap();
        assert_eq!(small.subsample_iterations, 0);
    }

    #[test]
    fn exponent_fast_paths_match_powf() {
        for eta in [1.25, 1.5, 2.0, 1.3, 3.0] {
            let ex = Exponent::new(eta);
            for x in [0.1, 0.7, 2.5, 13.0] {
                assert!(
                    (ex.inv_pow(x) - x.powf(-1.0 / (eta - 1.0))).abs() <= 1e-12 * ex.inv_pow(x)
                );
                assert!((pow_eta(x.min(1.0), eta, ex) - x.min(1.0).powf(eta)).abs() < 1e-12);
            }
        }
    }
}
