//! Batch fuzzy OKID: observer Markov parameters of every rule by one least-squares problem
//! (paper eq. 17–22).
//!
//! With w_k = [u_k; y_k] and the regressor φ_k = [u_k; w_{k−1}; …; w_{k−s}] (length
//! L = r + s(r+m)), the fuzzy model output is ỹ_k = Σ_i γ^i(z_k) θ^i φ_k (eq. 19) = Θ (Γ_k ⊗ φ_k)
//! (eq. 20–21) with Θ = [θ^1 … θ^R] and θ^i = [D^i, M̄_1^i, …, M̄_s^i] (m × L). Θ minimises
//! Σ_{k>s} ‖y_k − Θ(Γ_k ⊗ φ_k)‖² (eq. 22).
//!
//! # How it is solved
//! The N × R·L fuzzy regressor is never materialised. The normal matrix
//! $G = \sum_k (\Gamma_k\Gamma_k^T) \otimes (\varphi_k\varphi_k^T)$ is accumulated block by block
//! (R(R+1)/2 distinct L × L blocks) from chunks of 256 samples with matrix products, in
//! parallel over fixed blocks of samples (so the result does not depend on the thread count).
//! G is equilibrated (unit diagonal), factored by Cholesky, and its reciprocal condition number
//! is estimated (Hager's 1-norm estimator). Below [`RCOND_LIMIT`] the problem is rejected as
//! rank-deficient; below [`RCOND_REFINE`] one step of corrected semi-normal refinement
//! (a second pass computing Ψᵀ(y − ΨΘ)) restores QR-like accuracy.

use nalgebra::{Cholesky, DMatrix, DMatrixView, DVector, Dyn};
use rayon::prelude::*;

use super::error::{IdentError, Result};

/// Reciprocal condition number (1-norm, equilibrated normal matrix) below which the regressor
/// is reported as rank-deficient. The regressor itself then has condition ≳ 3·10⁶·… i.e. the
/// normal equations would have lost all digits.
pub const RCOND_LIMIT: f64 = 1e-13;
/// Reciprocal condition number below which one refinement pass is made.
pub const RCOND_REFINE: f64 = 1e-7;

const CHUNK: usize = 256;
/// The regressor length is padded to a multiple of this (every vector width divides it).
const PAD: usize = 8;

/// Relative eigenvalue threshold of the minimum-norm solution.
pub const PINV_EIG_TOL: f64 = 1e-12;

/// How the OKID least squares treats a rank-deficient regressor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LeastSquares {
    /// Full column rank required (Cholesky with a conditioning check); the default.
    #[default]
    Strict,
    /// Minimum-norm solution through the pseudo-inverse (the paper's eq. 22 with Φ†).
    MinimumNorm,
}

/// Result of [`observer_markov_parameters`].
#[derive(Debug, Clone, PartialEq)]
pub struct OkidResult {
    /// θ^i for each rule, m × L with columns [D^i | M̄_1^i | … | M̄_s^i], where
    /// M̄_j^i = [M̄_j^{i(1)} (m × r, on u_{k−j}) | M̄_j^{i(2)} (m × m, on y_{k−j})].
    pub theta: Vec<DMatrix<f64>>,
    /// Number of regression rows (samples k = s … N−1).
    pub rows: usize,
    /// Unknowns per output (R·L).
    pub unknowns: usize,
    /// Estimated reciprocal condition number of the equilibrated normal matrix.
    pub rcond: f64,
    /// True when the refinement pass was made.
    pub refined: bool,
    /// Root-mean-square one-step residual of the fit (all outputs pooled), output units.
    pub residual_rms: f64,
    /// From [`observer_markov_parameters_keeping`] with several rules whose activations sum
    /// to one: the one-rule problem's normal equations on the same data, summed from this
    /// problem's blocks ([`observer_markov_parameters_pooled`]).
    pub pooled: Option<Box<PooledNormalEquations>>,
}

/// The normal equations of the one-rule OKID problem (regressor φ_k) on some data, for
/// [`observer_markov_parameters_pooled`] on the same data.
///
/// Where the activations of every sample sum to one, Σ_ab Σ_k γ_aγ_b φ_kφ_kᵀ = Σ_k φ_kφ_kᵀ
/// and Σ_a Σ_k γ_a φ_k y_kᵀ = Σ_k φ_k y_kᵀ: a fuzzy problem's normal equations hold the
/// linear one's, and summing their blocks costs nothing next to another pass over the data.
#[derive(Debug, Clone, PartialEq)]
pub struct PooledNormalEquations {
    g: DMatrix<f64>,
    b: DMatrix<f64>,
    /// Samples, inputs, outputs and s of the data they were summed from.
    shape: (usize, usize, usize, usize),
}

/// How far from one the activations of a sample may sum for [`PooledNormalEquations`].
const POOL_TOLERANCE: f64 = 1e-12;

/// Length L = r + s(r+m) of the regressor φ_k.
pub fn regressor_len(r: usize, m: usize, s: usize) -> usize {
    r + s * (r + m)
}

/// Minimum number of samples for the OKID least squares with these sizes: s + R·L + 1
/// (at least as many regression rows as unknowns per output, plus one).
pub fn min_samples(r: usize, m: usize, s: usize, rules: usize) -> usize {
    s + rules * regressor_len(r, m, s) + 1
}

/// Batch fuzzy OKID (eq. 21–22). `u` is N × r, `y` is N × m (samples are rows), `gamma` is
/// R × N (column k = Γ_k, the normalised activations of sample k). `s ≥ 1` is the number of
/// observer Markov parameters.
///
/// `solver` chooses what to do with a rank-deficient regressor: [`LeastSquares::Strict`]
/// rejects it with [`IdentError::RankDeficient`]; [`LeastSquares::MinimumNorm`] returns the
/// minimum-norm solution Θ = Y Φ† (eq. 22 with the pseudo-inverse), truncating eigenvalues of
/// the normal matrix below 10⁻¹² of the largest (singular values of Φ below 10⁻⁶ of the largest).
pub fn observer_markov_parameters(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    s: usize,
    solver: LeastSquares,
) -> Result<OkidResult> {
    observer_markov_parameters_keeping(u, y, gamma, s, solver, false)
}

/// [`observer_markov_parameters`]; with `keep_pooled`, also the one-rule problem's normal
/// equations in [`OkidResult::pooled`] where the activations allow.
pub fn observer_markov_parameters_keeping(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    s: usize,
    solver: LeastSquares,
    keep_pooled: bool,
) -> Result<OkidResult> {
    let (n, r, m, rules) = check_inputs(u, y, gamma, s)?;
    let l = regressor_len(r, m, s);
    let rl = rules * l;
    let needed = min_samples(r, m, s, rules);
    if n < needed {
        return Err(IdentError::TooFewSamples {
            what: format!("OKID with s = {s}, {rules} rule(s), {r} input(s), {m} output(s) ({rl} unknowns per output)"),
            needed,
            got: n,
        });
    }
    let q = r + m;
    let w = stacked_samples(u, y);
    let ctx = Ctx {
        w: &w,
        y,
        gamma,
        r,
        q,
        s,
        l,
        rules,
    };
    let rows = n - s;
    let blocks = block_ranges(s, n);
    let Some((g, b)) = normal_equations(&ctx, &blocks) else {
        return Err(IdentError::TooFewSamples {
            what: "OKID".into(),
            needed,
            got: n,
        });
    };
    let pooled = pooled_of(&ctx, &g, &b).filter(|_| keep_pooled).map(|p| {
        Box::new(PooledNormalEquations {
            g: p.0,
            b: p.1,
            shape: (n, r, m, s),
        })
    });
    let yy: f64 = (s..n).map(|k| y.row(k).norm_squared()).sum();
    let mut result = match solver {
        LeastSquares::MinimumNorm => minimum_norm(ctx, &blocks, g, &b, rows, yy),
        LeastSquares::Strict => strict_solution(&ctx, &blocks, g, &b, rows, yy),
    }?;
    result.pooled = pooled;
    Ok(result)
}

/// One-rule OKID (as [`observer_markov_parameters`] with all activations one) from normal
/// equations a several-rule problem on the same `u`, `y` and `s` summed
/// ([`OkidResult::pooled`]). The solution is the one-rule problem's to rounding.
pub fn observer_markov_parameters_pooled(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    s: usize,
    solver: LeastSquares,
    pooled: &PooledNormalEquations,
) -> Result<OkidResult> {
    let (n, r) = u.shape();
    let m = y.ncols();
    if pooled.shape != (n, r, m, s) || y.nrows() != n {
        return Err(IdentError::DimensionMismatch(format!(
            "OKID: normal equations of {:?} (samples, inputs, outputs, s) for data of {:?}",
            pooled.shape,
            (n, r, m, s)
        )));
    }
    let ones = DMatrix::from_element(1, n, 1.0);
    let w = stacked_samples(u, y);
    let ctx = Ctx {
        w: &w,
        y,
        gamma: &ones,
        r,
        q: r + m,
        s,
        l: regressor_len(r, m, s),
        rules: 1,
    };
    let blocks = block_ranges(s, n);
    let yy: f64 = (s..n).map(|k| y.row(k).norm_squared()).sum();
    let (g, b) = (pooled.g.clone(), &pooled.b);
    match solver {
        LeastSquares::MinimumNorm => minimum_norm(ctx, &blocks, g, b, n - s, yy),
        LeastSquares::Strict => strict_solution(&ctx, &blocks, g, b, n - s, yy),
    }
}

/// The one-rule normal equations in the blocks of a several-rule problem's (internal order),
/// where every sample's activations sum to one.
fn pooled_of(
    ctx: &Ctx<'_>,
    g: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let (l, rules) = (ctx.l, ctx.rules);
    let n = ctx.y.nrows();
    let sums_to_one = (ctx.s..n).all(|k| (ctx.gamma.column(k).sum() - 1.0).abs() <= POOL_TOLERANCE);
    if rules < 2 || !sums_to_one {
        return None;
    }
    let mut gl = DMatrix::zeros(l, l);
    let mut bl = DMatrix::zeros(l, b.ncols());
    for a in 0..rules {
        bl += b.rows(a * l, l);
        for c in 0..rules {
            gl += g.view((a * l, c * l), (l, l));
        }
    }
    Some((gl, bl))
}

/// w_k = [u_k; y_k] as the columns of a q × N matrix (contiguous per sample).
fn stacked_samples(u: &DMatrix<f64>, y: &DMatrix<f64>) -> Vec<f64> {
    let (n, r) = u.shape();
    let m = y.ncols();
    let q = r + m;
    let mut w = vec![0.0; q * n];
    for k in 0..n {
        for i in 0..r {
            w[k * q + i] = u[(k, i)];
        }
        for i in 0..m {
            w[k * q + r + i] = y[(k, i)];
        }
    }
    w
}

/// Pass 1: the normal matrix and right-hand side, accumulated over the blocks in parallel and
/// summed in block order; `None` when there are no blocks.
fn normal_equations(
    ctx: &Ctx<'_>,
    blocks: &[(usize, usize)],
) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let partials: Vec<Acc> = blocks
        .par_iter()
        .map(|&(k0, k1)| ctx.accumulate(k0, k1))
        .collect();
    let mut parts = partials.into_iter();
    let mut total = parts.next()?;
    for p in parts {
        for (a, b) in total.gram.iter_mut().zip(&p.gram) {
            *a += b;
        }
        total.b += &p.b;
    }
    Some(ctx.assemble(&total))
}

/// The full-rank solution: the normal matrix equilibrated and factored by Cholesky, refused
/// below [`RCOND_LIMIT`], refined once below [`RCOND_REFINE`].
fn strict_solution(
    ctx: &Ctx<'_>,
    blocks: &[(usize, usize)],
    g: DMatrix<f64>,
    b: &DMatrix<f64>,
    rows: usize,
    yy: f64,
) -> Result<OkidResult> {
    let rl = g.nrows();
    let m = b.ncols();
    let (dscale, gs) = equilibrate(g, ctx.l)?;
    let norm1 = (0..rl)
        .map(|j| gs.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let chol = Cholesky::new(gs).ok_or_else(|| IdentError::RankDeficient {
        what: "OKID (the normal matrix is not positive definite)".into(),
        rcond: 0.0,
        limit: RCOND_LIMIT,
        unknowns: rl,
    })?;
    let rcond = 1.0 / (norm1 * inverse_norm1_estimate(&chol, rl));
    if rcond.is_nan() || rcond < RCOND_LIMIT {
        return Err(IdentError::RankDeficient {
            what: "OKID".into(),
            rcond,
            limit: RCOND_LIMIT,
            unknowns: rl,
        });
    }
    let solve = |rhs: &DMatrix<f64>| -> DMatrix<f64> {
        let mut t = rhs.clone();
        for j in 0..t.ncols() {
            for i in 0..rl {
                t[(i, j)] *= dscale[i];
            }
        }
        let mut x = chol.solve(&t);
        for j in 0..x.ncols() {
            for i in 0..rl {
                x[(i, j)] *= dscale[i];
            }
        }
        x
    };
    // Θᵀ (R·L × m) in the internal regressor order.
    let mut theta_t = solve(b);
    let mut refined = false;
    if rcond < RCOND_REFINE {
        let corr = residual_pass(ctx, blocks, &theta_t).0;
        theta_t += solve(&corr);
        refined = true;
    }
    let ssr = if refined {
        residual_pass(ctx, blocks, &theta_t).1
    } else {
        // At the least-squares solution Σ‖y − Θψ‖² = Σ‖y‖² − tr(Θ B); cheap, and accurate to
        // far more digits than the diagnostic needs.
        (yy - theta_t.component_mul(b).sum()).max(0.0)
    };
    let residual_rms = (ssr / (rows * m) as f64).sqrt();
    Ok(OkidResult {
        theta: to_paper_order(ctx, &theta_t),
        rows,
        unknowns: rl,
        rcond,
        refined,
        residual_rms,
        pooled: None,
    })
}

/// The scales 1/√G_ii and the equilibrated matrix D G D (unit diagonal); a zero or
/// non-finite diagonal entry (regressor column `i % l` of rule `i / l` identically zero) is
/// refused as rank-deficient.
fn equilibrate(g: DMatrix<f64>, l: usize) -> Result<(DVector<f64>, DMatrix<f64>)> {
    let rl = g.nrows();
    let mut dscale = DVector::<f64>::zeros(rl);
    for i in 0..rl {
        let gi = g[(i, i)];
        if gi.is_nan() || gi <= 0.0 || !gi.is_finite() {
            return Err(IdentError::RankDeficient {
                what: format!(
                    "OKID (regressor column {} of rule {} is identically zero)",
                    i % l,
                    i / l
                ),
                rcond: 0.0,
                limit: RCOND_LIMIT,
                unknowns: rl,
            });
        }
        dscale[i] = 1.0 / gi.sqrt();
    }
    let mut gs = g;
    for j in 0..rl {
        for i in 0..rl {
            gs[(i, j)] *= dscale[i] * dscale[j];
        }
    }
    Ok((dscale, gs))
}

fn minimum_norm(
    ctx: Ctx<'_>,
    blocks: &[(usize, usize)],
    g: DMatrix<f64>,
    b: &DMatrix<f64>,
    rows: usize,
    yy: f64,
) -> Result<OkidResult> {
    let rl = g.nrows();
    let m = b.ncols();
    let eig = nalgebra::SymmetricEigen::new(g);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    if lmax.is_nan() || lmax <= 0.0 {
        return Err(IdentError::RankDeficient {
            what: "OKID (the regressor is zero)".into(),
            rcond: 0.0,
            limit: PINV_EIG_TOL,
            unknowns: rl,
        });
    }
    let vt_b = eig.eigenvectors.transpose() * b;
    let mut scaled = vt_b;
    let mut lmin_kept = lmax;
    for i in 0..rl {
        let l = eig.eigenvalues[i];
        let f = if l > lmax * PINV_EIG_TOL {
            lmin_kept = lmin_kept.min(l);
            1.0 / l
        } else {
            0.0
        };
        for j in 0..m {
            scaled[(i, j)] *= f;
        }
    }
    let theta_t = &eig.eigenvectors * scaled;
    let (_, ssr) = residual_pass(&ctx, blocks, &theta_t);
    let _ = yy;
    Ok(OkidResult {
        theta: to_paper_order(&ctx, &theta_t),
        rows,
        unknowns: rl,
        rcond: lmin_kept / lmax,
        refined: false,
        residual_rms: (ssr / (rows * m) as f64).sqrt(),
        pooled: None,
    })
}

/// Θᵀ in the internal order → θ^i (m × L) in the paper's order [u_k; w_{k−1}; …; w_{k−s}].
fn to_paper_order(ctx: &Ctx<'_>, theta_t: &DMatrix<f64>) -> Vec<DMatrix<f64>> {
    let (r, q, s, l, rules) = (ctx.r, ctx.q, ctx.s, ctx.l, ctx.rules);
    let m = theta_t.ncols();
    (0..rules)
        .map(|a| {
            DMatrix::from_fn(m, l, |o, col| {
                let internal = if col < r {
                    col
                } else {
                    let lag = (col - r) / q + 1; // 1..=s
                    let within = (col - r) % q;
                    r + (s - lag) * q + within
                };
                theta_t[(a * l + internal, o)]
            })
        })
        .collect()
}

/// Fixed blocks of regression rows [k0, k1) (independent of the thread count).
fn block_ranges(s: usize, n: usize) -> Vec<(usize, usize)> {
    let rows = n - s;
    let target = rows.div_ceil(16).max(4 * CHUNK);
    let mut out = Vec::new();
    let mut k0 = s;
    while k0 < n {
        let k1 = (k0 + target).min(n);
        out.push((k0, k1));
        k0 = k1;
    }
    out
}

struct Ctx<'a> {
    w: &'a [f64],
    y: &'a DMatrix<f64>,
    gamma: &'a DMatrix<f64>,
    r: usize,
    q: usize,
    s: usize,
    l: usize,
    rules: usize,
}

impl Ctx<'_> {
    /// Fill `x` (R·L × kc, column t = Γ_k ⊗ φ'_k for k = k0 + t) with the internal regressor
    /// order φ'_k = [u_k; w_{k−s}; …; w_{k−1}].
    fn fill(&self, k0: usize, kc: usize, x: &mut [f64]) {
        let (r, q, s, l, rules) = (self.r, self.q, self.s, self.l, self.rules);
        let rl = rules * l;
        let mut phi = vec![0.0; l];
        for t in 0..kc {
            let k = k0 + t;
            phi[..r].copy_from_slice(&self.w[k * q..k * q + r]);
            phi[r..].copy_from_slice(&self.w[(k - s) * q..k * q]);
            let col = &mut x[t * rl..(t + 1) * rl];
            for a in 0..rules {
                let ga = self.gamma[(a, k)];
                for (dst, src) in col[a * l..(a + 1) * l].iter_mut().zip(&phi) {
                    *dst = ga * src;
                }
            }
        }
    }

    /// The regressor length padded to a whole number of [`PAD`]s (the padding is zero).
    fn padded_len(&self) -> usize {
        self.l.next_multiple_of(PAD)
    }

    /// The rule pairs (a, b), a ≤ b, in the order of the accumulators.
    fn pairs(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for a in 0..self.rules {
            for b in a..self.rules {
                out.push((a, b));
            }
        }
        out
    }

    /// Accumulate, over rows [k0, k1), the distinct entries of the normal matrix and the
    /// right-hand side. Every block G_ab = Σ γ_a γ_b φ'φ'ᵀ is symmetric, so for each pair
    /// (a ≤ b) only its upper triangle is needed: the kernel of [`GramChunk`] sums it by
    /// register tiles, with the widest vectors the processor has (found at run time).
    fn accumulate(&self, k0: usize, k1: usize) -> Acc {
        let (l, rules) = (self.l, self.rules);
        let lp = self.padded_len();
        let m = self.y.ncols();
        let pairs = self.pairs();
        let np = pairs.len();
        let panels = Panels::new(lp);
        let mut acc = Acc {
            gram: vec![0.0; np * panels.size],
            b: DMatrix::zeros(l, rules * m),
        };
        // φ' per sample, padded with zeros to lp: lp × kc (column t = φ'_{k+t}).
        let mut phit = vec![0.0; lp * CHUNK];
        // The pair weights γ_aγ_b per sample: kc × np, sample-major.
        let mut gp = vec![0.0; CHUNK * np];
        // γ_a ∘ y: kc × (R·m).
        let mut gy = vec![0.0; CHUNK * rules * m];
        let mut scratch = PanelScratch::new(lp, CHUNK);
        let (r, q, s) = (self.r, self.q, self.s);
        let arch = pulp::Arch::new();
        let mut k = k0;
        while k < k1 {
            let kc = CHUNK.min(k1 - k);
            for t in 0..kc {
                let kk = k + t;
                let col = &mut phit[t * lp..t * lp + l];
                col[..r].copy_from_slice(&self.w[kk * q..kk * q + r]);
                col[r..].copy_from_slice(&self.w[(kk - s) * q..kk * q]);
                for (g, &(a, b)) in gp[t * np..(t + 1) * np].iter_mut().zip(&pairs) {
                    *g = self.gamma[(a, kk)] * self.gamma[(b, kk)];
                }
                for a in 0..rules {
                    let ga = self.gamma[(a, kk)];
                    for o in 0..m {
                        gy[(a * m + o) * kc + t] = ga * self.y[(kk, o)];
                    }
                }
            }
            let chunk = GramChunk {
                phi: &phit[..lp * kc],
                weights: &gp[..kc * np],
                len: lp,
                panels: &panels,
                gram: &mut acc.gram,
                scratch: &mut scratch,
            };
            arch.dispatch(chunk);
            let phit_v = DMatrixView::from_slice_with_strides(&phit[..lp * kc], l, kc, 1, lp);
            let gy_v = DMatrixView::from_slice(&gy[..kc * rules * m], kc, rules * m);
            gemm_acc(&mut acc.b, 1.0, &phit_v, &gy_v);
            k += kc;
        }
        acc
    }

    /// The full symmetric normal matrix (R·L × R·L) and right-hand side (R·L × m) from the
    /// summed accumulators.
    fn assemble(&self, acc: &Acc) -> (DMatrix<f64>, DMatrix<f64>) {
        let (l, rules) = (self.l, self.rules);
        let lp = self.padded_len();
        let m = self.y.ncols();
        let rl = rules * l;
        let panels = Panels::new(lp);
        let size = panels.size;
        let mut g = DMatrix::zeros(rl, rl);
        for (pi, (a, b)) in self.pairs().into_iter().enumerate() {
            let sums = &acc.gram[pi * size..(pi + 1) * size];
            for jj in 0..l {
                for j in 0..=jj {
                    let v = sums[panels.index(j, jj)];
                    g[(a * l + j, b * l + jj)] = v;
                    g[(a * l + jj, b * l + j)] = v;
                    g[(b * l + j, a * l + jj)] = v;
                    g[(b * l + jj, a * l + j)] = v;
                }
            }
        }
        let mut bm = DMatrix::zeros(rl, m);
        for a in 0..rules {
            for o in 0..m {
                for j in 0..l {
                    bm[(a * l + j, o)] = acc.b[(j, a * m + o)];
                }
            }
        }
        (g, bm)
    }
}

/// Columns of one register tile of the Gram kernel (one vector of rows by this many columns:
/// 12 accumulators hide the multiply-add latency, 16 registers with AVX2).
const TILE_COLUMNS: usize = 12;

/// Where the Gram kernel keeps one rule pair's sums: panel after panel of [`TILE_COLUMNS`]
/// columns j, each column holding the rows i below the panel's end (rounded up to [`PAD`],
/// so that whole vectors of rows fit), one column after the other.
struct Panels {
    list: Vec<Panel>,
    /// Values per pair.
    size: usize,
}

#[derive(Clone, Copy)]
struct Panel {
    j0: usize,
    width: usize,
    rows: usize,
    offset: usize,
}

impl Panels {
    fn new(len: usize) -> Self {
        let mut list = Vec::new();
        let mut offset = 0;
        for j0 in (0..len).step_by(TILE_COLUMNS) {
            let width = TILE_COLUMNS.min(len - j0);
            let rows = (j0 + width).next_multiple_of(PAD).min(len);
            list.push(Panel {
                j0,
                width,
                rows,
                offset,
            });
            offset += rows * width;
        }
        Panels { list, size: offset }
    }

    /// The index of entry (i, j), i ≤ j.
    fn index(&self, i: usize, j: usize) -> usize {
        let p = &self.list[j / TILE_COLUMNS];
        p.offset + (j - p.j0) * p.rows + i
    }
}

/// The Gram kernel's packed copies of one chunk: φ' by vectors of rows and by panels of
/// [`TILE_COLUMNS`] columns (each sample after sample), and one panel of weighted columns.
struct PanelScratch {
    rows: Vec<f64>,
    columns: Vec<f64>,
    panel: Vec<f64>,
}

impl PanelScratch {
    /// For chunks of up to `samples` samples of padded length `lp`.
    fn new(lp: usize, samples: usize) -> Self {
        PanelScratch {
            rows: vec![0.0; lp * samples],
            columns: vec![0.0; lp * samples],
            panel: vec![0.0; TILE_COLUMNS * samples],
        }
    }
}

/// One chunk of samples for the Gram kernel.
struct GramChunk<'a> {
    /// φ'_t padded to `len`, one run of `len` values per sample.
    phi: &'a [f64],
    /// The weights of every rule pair, one run of `np` values per sample.
    weights: &'a [f64],
    len: usize,
    panels: &'a Panels,
    /// Per pair, the sums laid out by `panels`.
    gram: &'a mut [f64],
    scratch: &'a mut PanelScratch,
}

impl pulp::WithSimd for GramChunk<'_> {
    type Output = ();

    /// As a blocked matrix product: the rows of φ' packed by vectors once per chunk; per
    /// pair and panel of [`TILE_COLUMNS`] columns j, the weighted w_p(t) φ'_t[j] packed
    /// (they stay in the first-level cache while every vector of rows i up to the panel's
    /// diagonal is summed against them).
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let GramChunk {
            phi,
            weights,
            len,
            panels,
            gram,
            scratch,
        } = self;
        let kc = phi.len() / len;
        let np = gram.len() / panels.size;
        let lanes = S::F64_LANES;
        let packed_rows = &mut scratch.rows[..len * kc];
        let packed_columns = &mut scratch.columns[..len * kc];
        for (t, row) in phi.chunks_exact(len).enumerate() {
            for (it, vector) in row.chunks_exact(lanes).enumerate() {
                let at = (it * kc + t) * lanes;
                packed_rows[at..at + lanes].copy_from_slice(vector);
            }
            for j0 in (0..len).step_by(TILE_COLUMNS) {
                let w = TILE_COLUMNS.min(len - j0);
                let at = j0 * kc + t * w;
                packed_columns[at..at + w].copy_from_slice(&row[j0..j0 + w]);
            }
        }
        for (p, pair_gram) in gram.chunks_exact_mut(panels.size).enumerate() {
            for pl in &panels.list {
                let (j0, w) = (pl.j0, pl.width);
                let panel = &mut scratch.panel[..w * kc];
                let columns = &scratch.columns[j0 * kc..(j0 + w) * kc];
                for ((dst, src), wt) in panel
                    .chunks_exact_mut(w)
                    .zip(columns.chunks_exact(w))
                    .zip(weights.iter().skip(p).step_by(np))
                {
                    for (d, x) in dst.iter_mut().zip(src) {
                        *d = x * wt;
                    }
                }
                let panel = &scratch.panel[..w * kc];
                let out = &mut pair_gram[pl.offset..pl.offset + pl.rows * w];
                // The vectors of rows i that reach the panel's columns j ≥ i.
                for i0 in (0..(j0 + w).min(len)).step_by(lanes) {
                    let a = &scratch.rows[i0 * kc..(i0 + lanes) * kc];
                    let tile = Tile {
                        a,
                        panel,
                        rows: pl.rows,
                        i0,
                    };
                    // len is a multiple of PAD = 8 and j0 of 12: w is 4, 8 or 12.
                    debug_assert!(w % 4 == 0);
                    match w {
                        12 => tile.add_to::<S, 12>(simd, out),
                        8 => tile.add_to::<S, 8>(simd, out),
                        _ => tile.add_to::<S, 4>(simd, out),
                    }
                }
            }
        }
    }
}

/// One register tile: a vector of rows (packed sample after sample) by a panel of columns.
struct Tile<'a> {
    a: &'a [f64],
    panel: &'a [f64],
    /// Rows per column of the panel's sums.
    rows: usize,
    i0: usize,
}

impl Tile<'_> {
    /// out[c, i0 + lane] += Σ_t φ_t[i0 + lane] · (w_p(t) φ_t[j0 + c]) for the `NC` columns
    /// of the panel (`out`: its sums, column after column): summed in registers over the
    /// chunk, term by term in sample order (fused multiply-add where the processor has it),
    /// then added to `out`.
    #[inline(always)]
    fn add_to<S: pulp::Simd, const NC: usize>(&self, simd: S, out: &mut [f64]) {
        let lanes = S::F64_LANES;
        let mut acc = [simd.splat_f64s(0.0); NC];
        for (ai, bi) in self.a.chunks_exact(lanes).zip(self.panel.chunks_exact(NC)) {
            let (av, _) = S::as_simd_f64s(ai);
            let av = av[0];
            let bi: &[f64; NC] = bi.try_into().expect("whole panels");
            for (accc, &x) in acc.iter_mut().zip(bi) {
                *accc = simd.mul_add_e_f64s(av, simd.splat_f64s(x), *accc);
            }
        }
        for (c, accc) in acc.iter().enumerate() {
            let start = c * self.rows + self.i0;
            let (dst, _) = S::as_mut_simd_f64s(&mut out[start..start + lanes]);
            dst[0] = simd.add_f64s(dst[0], *accc);
        }
    }
}

/// Partial sums of the normal equations over a block of samples (see [`Ctx::accumulate`]).
struct Acc {
    /// Per rule pair, the upper triangle of Σ γ_aγ_b φ'φ'ᵀ (see [`GramChunk::gram`]).
    gram: Vec<f64>,
    b: DMatrix<f64>,
}

/// Second pass: Ψᵀ(y − ΨΘᵀ) (R·L × m) and the residual sum of squares.
fn residual_pass(
    ctx: &Ctx<'_>,
    blocks: &[(usize, usize)],
    theta_t: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let rl = ctx.rules * ctx.l;
    let m = ctx.y.ncols();
    let parts: Vec<(DMatrix<f64>, f64)> = blocks
        .par_iter()
        .map(|&(k0, k1)| {
            let mut corr = DMatrix::<f64>::zeros(rl, m);
            let mut ssr = 0.0;
            let mut xbuf = vec![0.0; rl * CHUNK];
            let mut res = DMatrix::<f64>::zeros(CHUNK, m);
            let mut k = k0;
            while k < k1 {
                let kc = CHUNK.min(k1 - k);
                ctx.fill(k, kc, &mut xbuf[..rl * kc]);
                let x = DMatrixView::from_slice(&xbuf[..rl * kc], rl, kc);
                let xt = DMatrixView::from_slice_with_strides(&xbuf[..rl * kc], kc, rl, rl, 1);
                let mut rc = res.view_mut((0, 0), (kc, m));
                rc.copy_from(&ctx.y.view((k, 0), (kc, m)));
                gemm_acc(&mut rc, -1.0, &xt, &theta_t.view((0, 0), (rl, m)));
                ssr += rc.iter().map(|v| v * v).sum::<f64>();
                let rcv = res.view((0, 0), (kc, m));
                gemm_acc(&mut corr.view_mut((0, 0), (rl, m)), 1.0, &x, &rcv);
                k += kc;
            }
            (corr, ssr)
        })
        .collect();
    let mut corr = DMatrix::<f64>::zeros(rl, m);
    let mut ssr = 0.0;
    for (c, s) in parts {
        corr += c;
        ssr += s;
    }
    (corr, ssr)
}

/// c += alpha · a · b. Large products go to nalgebra's `gemm` (matrixmultiply, any strides);
/// small ones are done here (nalgebra's small-size fallback mishandles strided views).
fn gemm_acc<S1, S2, S3>(
    c: &mut nalgebra::Matrix<f64, Dyn, Dyn, S1>,
    alpha: f64,
    a: &nalgebra::Matrix<f64, Dyn, Dyn, S2>,
    b: &nalgebra::Matrix<f64, Dyn, Dyn, S3>,
) where
    S1: nalgebra::StorageMut<f64, Dyn, Dyn>,
    S2: nalgebra::Storage<f64, Dyn, Dyn>,
    S3: nalgebra::Storage<f64, Dyn, Dyn>,
{
    let (m, k) = a.shape();
    let n = b.ncols();
    if (m > 5 && n > 5 && k > 5) || (a.strides().0 == 1 && b.strides().0 == 1 && c.strides().0 == 1)
    {
        c.gemm(alpha, a, b, 1.0);
        return;
    }
    for j in 0..n {
        for p in 0..k {
            let bpj = alpha * b[(p, j)];
            if bpj != 0.0 {
                for i in 0..m {
                    c[(i, j)] += a[(i, p)] * bpj;
                }
            }
        }
    }
}

/// Hager's estimate of ‖A⁻¹‖₁ for the symmetric positive definite A factored in `chol`.
fn inverse_norm1_estimate(chol: &Cholesky<f64, nalgebra::Dyn>, n: usize) -> f64 {
    let mut x = DVector::<f64>::from_element(n, 1.0 / n as f64);
    let mut est = 0.0;
    for _ in 0..5 {
        let yv = chol.solve(&x);
        est = yv.iter().map(|v| v.abs()).sum::<f64>();
        let xi = yv.map(|v| if v >= 0.0 { 1.0 } else { -1.0 });
        let z = chol.solve(&xi);
        let (jmax, zmax) = z.iter().enumerate().fold((0, 0.0f64), |acc, (j, v)| {
            if v.abs() > acc.1 {
                (j, v.abs())
            } else {
                acc
            }
        });
        if zmax <= z.dot(&x) {
            break;
        }
        x.fill(0.0);
        x[jmax] = 1.0;
    }
    if est.is_finite() {
        est
    } else {
        f64::INFINITY
    }
}

/// Shapes of the OKID inputs checked against each other: (N, r, m, R).
fn check_inputs(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    s: usize,
) -> Result<(usize, usize, usize, usize)> {
    let (n, r) = u.shape();
    let m = y.ncols();
    let rules = gamma.nrows();
    if y.nrows() != n || gamma.ncols() != n {
        return Err(IdentError::DimensionMismatch(format!(
            "OKID: u has {n} samples, y {} and the activations {}",
            y.nrows(),
            gamma.ncols()
        )));
    }
    if s == 0 {
        return Err(IdentError::InvalidSetting(
            "s (number of observer Markov parameters) must be at least 1".into(),
        ));
    }
    if r == 0 || m == 0 || rules == 0 {
        return Err(IdentError::InvalidSetting(
            "OKID needs at least one input, one output and one rule".into(),
        ));
    }
    Ok((n, r, m, rules))
}

/// Locally weighted least squares per rule (beyond the paper; the alternative to its global
/// eq. 21–22): for each rule i, θ^i = argmin Σ_k γ^i_k ‖y_k − θ^i φ_k‖² + λ_i ‖θ^i‖², with
/// λ_i = `ridge` · tr(G_i)/L (G_i = Σ_k γ^i_k φ_k φ_kᵀ), so `ridge` is dimensionless. Each rule
/// is then a local linear model of the data where its activation is high, instead of one
/// component of a global blend; with `ridge` > 0 a rule that sees little data stays small
/// rather than ill-conditioned. Same result layout as [`observer_markov_parameters`]
/// (`rcond` is the smallest over the rules; `residual_rms` of the blended one-step prediction).
pub fn local_observer_markov_parameters(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    s: usize,
    ridge: f64,
) -> Result<OkidResult> {
    let (n, r, m, rules) = check_inputs(u, y, gamma, s)?;
    if !(ridge >= 0.0 && ridge.is_finite()) {
        return Err(IdentError::InvalidSetting(format!(
            "the local least-squares ridge must be a non-negative number (got {ridge})"
        )));
    }
    let l = regressor_len(r, m, s);
    let needed = s + l + 1;
    if n < needed {
        return Err(IdentError::TooFewSamples {
            what: format!("local OKID with s = {s} ({l} unknowns per output and rule)"),
            needed,
            got: n,
        });
    }
    let rows = n - s;
    let phi = lagged_regressor(u, y, s);
    let yt = y.rows(s, rows).into_owned();
    let results: Vec<Result<(DMatrix<f64>, f64)>> = (0..rules)
        .into_par_iter()
        .map(|i| local_rule_fit(&phi, &yt, gamma, i, s, ridge))
        .collect();
    let mut theta = Vec::with_capacity(rules);
    let mut rcond = f64::INFINITY;
    for res in results {
        let (t, rc) = res?;
        rcond = rcond.min(rc);
        theta.push(t);
    }
    let ssr = blended_ssr(&theta, &phi, &yt, gamma, s);
    Ok(OkidResult {
        theta,
        rows,
        unknowns: rules * l,
        rcond,
        refined: false,
        residual_rms: (ssr / (rows * m) as f64).sqrt(),
        pooled: None,
    })
}

/// Φ: (N − s) × L in the paper's order [u_k, (u_{k−1}, y_{k−1}), …, (u_{k−s}, y_{k−s})],
/// one row per sample k = s … N−1.
fn lagged_regressor(u: &DMatrix<f64>, y: &DMatrix<f64>, s: usize) -> DMatrix<f64> {
    let (n, r) = u.shape();
    let m = y.ncols();
    let l = regressor_len(r, m, s);
    let rows = n - s;
    let mut phi = DMatrix::zeros(rows, l);
    for k in s..n {
        let row = k - s;
        for i in 0..r {
            phi[(row, i)] = u[(k, i)];
        }
        for lag in 1..=s {
            let base = r + (lag - 1) * (r + m);
            for i in 0..r {
                phi[(row, base + i)] = u[(k - lag, i)];
            }
            for i in 0..m {
                phi[(row, base + r + i)] = y[(k - lag, i)];
            }
        }
    }
    phi
}

/// θ^i (m × L) of rule `i` by ridge-regularised weighted least squares, and the ratio of the
/// smallest to the largest diagonal entry of its normal matrix.
fn local_rule_fit(
    phi: &DMatrix<f64>,
    yt: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    i: usize,
    s: usize,
    ridge: f64,
) -> Result<(DMatrix<f64>, f64)> {
    let (rows, l) = phi.shape();
    let mut pw = phi.clone();
    let mut yw = yt.clone();
    for row in 0..rows {
        let g = gamma[(i, row + s)].max(0.0).sqrt();
        pw.row_mut(row).scale_mut(g);
        yw.row_mut(row).scale_mut(g);
    }
    let mut gm = pw.tr_mul(&pw);
    let b = pw.tr_mul(&yw);
    let tr = gm.trace() / l as f64;
    for j in 0..l {
        gm[(j, j)] += ridge * tr;
    }
    let diag_max = gm.diagonal().iter().copied().fold(0.0, f64::max);
    let diag_min = gm.diagonal().iter().copied().fold(f64::INFINITY, f64::min);
    let chol = Cholesky::new(gm).ok_or_else(|| IdentError::RankDeficient {
        what: format!("local OKID of rule {i} (try a ridge > 0)"),
        rcond: 0.0,
        limit: RCOND_LIMIT,
        unknowns: l,
    })?;
    let x = chol.solve(&b); // L × m
    Ok((x.transpose(), diag_min / diag_max))
}

/// Sum of squares of the blended one-step residual y_k − Σ_i γ^i_k θ^i φ_k.
fn blended_ssr(
    theta: &[DMatrix<f64>],
    phi: &DMatrix<f64>,
    yt: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    s: usize,
) -> f64 {
    let (rows, l) = phi.shape();
    let m = yt.ncols();
    let mut ssr = 0.0;
    for row in 0..rows {
        for o in 0..m {
            let mut v = 0.0;
            for (i, t) in theta.iter().enumerate() {
                let g = gamma[(i, row + s)];
                let mut p = 0.0;
                for j in 0..l {
                    p += t[(o, j)] * phi[(row, j)];
                }
                v += g * p;
            }
            ssr += (yt[(row, o)] - v).powi(2);
        }
    }
    ssr
}

#[cfg(test)]
mod local_tests {
    use super::*;

    #[test]
    fn local_least_squares_with_one_rule_and_no_ridge_is_the_global_one() {
        let n = 300;
        let mut u = DMatrix::zeros(n, 2);
        let mut y = DMatrix::zeros(n, 1);
        let mut st = 12345u64;
        let mut x = 0.0;
        for k in 0..n {
            for i in 0..2 {
                st = st.wrapping_mul(6364136223846793005).wrapping_add(1);
                u[(k, i)] = (st >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            }
            st = st.wrapping_mul(6364136223846793005).wrapping_add(1);
            let noise = ((st >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1;
            y[(k, 0)] = x + 0.3 * u[(k, 1)] + noise;
            x = 0.8 * x + u[(k, 0)];
        }
        let gamma = DMatrix::from_element(1, n, 1.0);
        let g = observer_markov_parameters(&u, &y, &gamma, 3, LeastSquares::Strict).unwrap();
        let l = local_observer_markov_parameters(&u, &y, &gamma, 3, 0.0).unwrap();
        assert!((&g.theta[0] - &l.theta[0]).abs().max() < 1e-8);
        assert!((g.residual_rms - l.residual_rms).abs() < 1e-9);
        // A ridge shrinks the solution.
        let r = local_observer_markov_parameters(&u, &y, &gamma, 3, 0.5).unwrap();
        assert!(r.theta[0].norm() < l.theta[0].norm());
        assert!(local_observer_markov_parameters(&u, &y, &gamma, 3, -1.0).is_err());
    }
}

#[cfg(test)]
mod gram_tests {
    use super::*;

    fn lcg(st: &mut u64) -> f64 {
        *st = st
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*st >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    /// The normal matrix and right-hand side summed directly from Ψ (row k = Γ_k ⊗ φ'_k).
    fn direct(ctx: &Ctx<'_>) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = ctx.y.nrows();
        let rl = ctx.rules * ctx.l;
        let m = ctx.y.ncols();
        let mut g = DMatrix::zeros(rl, rl);
        let mut b = DMatrix::zeros(rl, m);
        let mut x = vec![0.0; rl];
        for k in ctx.s..n {
            ctx.fill(k, 1, &mut x);
            for i in 0..rl {
                for j in 0..rl {
                    g[(i, j)] += x[i] * x[j];
                }
                for o in 0..m {
                    b[(i, o)] += x[i] * ctx.y[(k, o)];
                }
            }
        }
        (g, b)
    }

    #[test]
    fn the_linear_problem_is_solved_from_a_fuzzy_problems_blocks() {
        let (n, r, m, s) = (700, 2, 2, 3);
        let mut st = 7;
        let u = DMatrix::from_fn(n, r, |_, _| lcg(&mut st));
        let y = DMatrix::from_fn(n, m, |_, _| lcg(&mut st));
        let mut gamma = DMatrix::from_fn(3, n, |_, _| lcg(&mut st) + 0.6);
        for mut c in gamma.column_iter_mut() {
            let total = c.sum();
            c /= total;
        }
        let plain = observer_markov_parameters(&u, &y, &gamma, s, LeastSquares::Strict).unwrap();
        assert!(plain.pooled.is_none(), "kept only when asked for");
        let fuzzy =
            observer_markov_parameters_keeping(&u, &y, &gamma, s, LeastSquares::Strict, true)
                .unwrap();
        assert_eq!(fuzzy.theta, plain.theta);
        let pooled = fuzzy.pooled.expect("activations that sum to one");
        let ones = DMatrix::from_element(1, n, 1.0);
        let direct =
            observer_markov_parameters_keeping(&u, &y, &ones, s, LeastSquares::Strict, true)
                .unwrap();
        assert!(direct.pooled.is_none(), "one rule has nothing to pool");
        for solver in [LeastSquares::Strict, LeastSquares::MinimumNorm] {
            let from = observer_markov_parameters_pooled(&u, &y, s, solver, &pooled).unwrap();
            let scale = direct.theta[0].amax();
            assert!((&from.theta[0] - &direct.theta[0]).amax() < 1e-10 * scale);
            assert!((from.residual_rms - direct.residual_rms).abs() < 1e-10);
            assert_eq!(from.rows, direct.rows);
        }
        // Other data, or another s, is refused.
        let short = u.rows(0, n - 1).into_owned();
        let y_short = y.rows(0, n - 1).into_owned();
        assert!(observer_markov_parameters_pooled(
            &short,
            &y_short,
            s,
            LeastSquares::Strict,
            &pooled
        )
        .is_err());
        assert!(
            observer_markov_parameters_pooled(&u, &y, s + 1, LeastSquares::Strict, &pooled)
                .is_err()
        );
        // Weights that do not sum to one hold no linear problem.
        let unnormalised = gamma.map(|g| 0.9 * g);
        let r = observer_markov_parameters_keeping(
            &u,
            &y,
            &unnormalised,
            s,
            LeastSquares::Strict,
            true,
        )
        .unwrap();
        assert!(r.pooled.is_none());
    }

    #[test]
    fn the_blocked_gram_kernel_is_the_direct_sum_for_any_length_and_rule_count() {
        // Lengths that are and are not whole blocks (l = r + s(r + m)), one to four rules
        // (an odd number of pairs leaves one pair alone), more samples than one chunk.
        for &(r, m, s, rules) in &[(1, 1, 3, 1), (2, 1, 2, 2), (1, 2, 5, 3), (3, 3, 4, 4)] {
            let n = CHUNK + 77;
            let mut st = (r * 1000 + m * 100 + s * 10 + rules) as u64;
            let u = DMatrix::from_fn(n, r, |_, _| lcg(&mut st));
            let y = DMatrix::from_fn(n, m, |_, _| lcg(&mut st));
            let mut gamma = DMatrix::from_fn(rules, n, |_, _| lcg(&mut st) + 0.5);
            for mut c in gamma.column_iter_mut() {
                let total = c.sum();
                c /= total;
            }
            let w = stacked_samples(&u, &y);
            let ctx = Ctx {
                w: &w,
                y: &y,
                gamma: &gamma,
                r,
                q: r + m,
                s,
                l: regressor_len(r, m, s),
                rules,
            };
            let (g0, b0) = direct(&ctx);
            let scale = g0.amax();
            let (g, b) = ctx.assemble(&ctx.accumulate(s, n));
            assert!(
                (&g - &g0).amax() < 1e-12 * scale,
                "r {r} m {m} s {s} rules {rules}: {}",
                (&g - &g0).amax()
            );
            assert!((&b - &b0).amax() < 1e-12 * scale);
            // The scalar path (no vectors, no fused multiply-add) gives the same sums.
            let lp = ctx.padded_len();
            let np = rules * (rules + 1) / 2;
            let mut phi = vec![0.0; lp * (n - s)];
            let mut wts = vec![0.0; np * (n - s)];
            for (t, k) in (s..n).enumerate() {
                let col = &mut phi[t * lp..t * lp + ctx.l];
                col[..r].copy_from_slice(&w[k * (r + m)..k * (r + m) + r]);
                col[r..].copy_from_slice(&w[(k - s) * (r + m)..k * (r + m)]);
                for (p, (a, bb)) in ctx.pairs().into_iter().enumerate() {
                    wts[t * np + p] = gamma[(a, k)] * gamma[(bb, k)];
                }
            }
            let panels = Panels::new(lp);
            let mut gram = vec![0.0; np * panels.size];
            pulp::WithSimd::with_simd(
                GramChunk {
                    phi: &phi,
                    weights: &wts,
                    len: lp,
                    panels: &panels,
                    gram: &mut gram,
                    scratch: &mut PanelScratch::new(lp, n - s),
                },
                pulp::Scalar::new(),
            );
            let acc = Acc {
                gram,
                b: DMatrix::zeros(ctx.l, rules * m),
            };
            let (gs, _) = ctx.assemble(&acc);
            assert!((&gs - &g0).amax() < 1e-12 * scale);
        }
    }
}
