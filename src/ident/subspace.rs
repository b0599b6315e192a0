//! Linear subspace identification beside OKID/ERA: N4SID, PO-MOESP and CVA from one LQ
//! factorisation of the input-output block Hankel matrix (Van Overschee & De Moor,
//! *Subspace Identification for Linear Systems*, 1996, ch. 4; Verhaegen 1994).
//!
//! # Data matrices
//! With i block rows, N samples and j = N − 2i + 1 columns, the block Hankel matrices of the
//! past and the future are U_p = U_{0|i−1}, U_f = U_{i|2i−1} (ir × j) and Y_p, Y_f (im × j),
//! W_p = [U_p; Y_p]. They are factored once, scaled by 1/√j:
//!
//! $$\tfrac{1}{\sqrt j}\begin{bmatrix}U_f\\ W_p\\ Y_f\end{bmatrix} =
//!   \begin{bmatrix}L_{11}&0&0\\ L_{21}&L_{22}&0\\ L_{31}&L_{32}&L_{33}\end{bmatrix}
//!   \begin{bmatrix}Q_1\\ Q_2\\ Q_3\end{bmatrix}$$
//!
//! # The three methods (the weighting W_1 O_i W_2 of the oblique projection)
//! The oblique projection of the future outputs along the future inputs onto the past is
//! O_i = Y_f /_{U_f} W_p = L_32 L_22^† W_p. Its column space is the extended observability
//! matrix Γ_i; the methods differ in the weights of the SVD that finds it:
//! - [`SubspaceMethod::N4sid`]: W_1 = W_2 = I, the SVD of O_i itself, i.e. of
//!   [L_32 L_22^† L_21, L_32 L_22^† L_22]; Γ_i = U_n S_n^{1/2}.
//! - [`SubspaceMethod::Moesp`] (PO-MOESP): W_1 = I, W_2 = Π_{U_f}^⊥, i.e. the SVD of L_32;
//!   Γ_i = U_n S_n^{1/2}.
//! - [`SubspaceMethod::Cva`]: W_1 = (Y_f Π_{U_f}^⊥ Y_fᵀ)^{−1/2} = (L_32 L_32ᵀ + L_33 L_33ᵀ)^{−1/2},
//!   W_2 = Π_{U_f}^⊥, i.e. the SVD of W_1 L_32 (its singular values are the canonical
//!   correlations between future outputs and past data given the future inputs);
//!   Γ_i = W_1^{−1} U_n S_n^{1/2}.
//!
//! L_22^† and W_1 are pseudo-inverses: singular values below 10⁻¹⁰·σ_max of L_22 and eigenvalues
//! below 10⁻¹²·λ_max of Y_f Π^⊥ Y_fᵀ count as zero, so noise-free data (where W_p and Y_f Π^⊥ lose
//! rank) are handled.
//!
//! # The model of one order
//! [`SubspaceDecomposition::realize`] takes Γ_i of order n, C = its first m rows and A from the
//! shift invariance Γ_i(first (i−1)m rows) A = Γ_i(last (i−1)m rows) by least squares. B, D and
//! the initial state x₀ of the identification data then follow, for all three methods, from the
//! linear least-squares fit of the simulated output to the data given A, C (output-error
//! optimal for fixed A, C, and robust: it needs no further projection of the noise), not from
//! the book's regression on the state sequence or Verhaegen's Γ^⊥ formula — the departure
//! from the textbook algorithms.
//!
//! # Factorisation
//! The LQ factor is computed from the Gram matrix H Hᵀ (one matrix product, the expensive
//! step), equilibrated, by Cholesky (the correlation route of SLICOT's `IB01MD`); when a pivot of
//! the equilibrated factor is below [`REFINE_PIVOT`] one Cholesky-QR2 pass restores the accuracy
//! of an orthogonal factorisation (Yamamoto et al. 2015), and when the Gram matrix is
//! numerically singular (noise-free data) Householder QR is used instead.

use std::fmt;
use std::str::FromStr;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::era::numerical_rank;
use super::error::{IdentError, Result};
use super::model::StateSpace;
use super::scale::ChannelScales;

/// Smallest equilibrated Cholesky pivot (distance of a normalised row of H from the span of the
/// rows before it) below which one Cholesky-QR2 pass refines the LQ factor. Above it the
/// Gram route's relative error in L, about ε/(2·pivot²), is below 10⁻⁹.
pub const REFINE_PIVOT: f64 = 1e-3;
/// Smallest equilibrated Cholesky pivot accepted at all: below it Householder QR is used.
pub const MIN_PIVOT: f64 = 1e-7;
/// Relative tolerance of the pseudo-inverse of L_22 (N4SID's oblique projection).
const PINV_RTOL: f64 = 1e-10;
/// Relative eigenvalue tolerance of the CVA weight (Y_f Π^⊥ Y_fᵀ)^{−1/2}.
const CVA_RTOL: f64 = 1e-12;
/// Reciprocal condition number of the equilibrated input block Hankel matrix below which the
/// inputs are not persistently exciting.
pub const INPUT_RCOND_LIMIT: f64 = 1e-10;
/// Rows of H per Householder QR block (the fallback factorisation).
const QR_CHUNK: usize = 1024;
/// Samples per block of the regressor of B, D, x₀.
const REGRESSOR_BLOCK: usize = 1024;
/// Smallest equilibrated Cholesky pivot of the normal equations of B, D, x₀ accepted (one
/// refinement step above 10⁻⁴, three below); below it the least squares is solved by
/// Householder QR.
pub const NORMAL_PIVOT: f64 = 1e-6;

/// The subspace method: how the oblique projection is weighted before its SVD.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SubspaceMethod {
    /// Van Overschee & De Moor's N4SID, unweighted (W_1 = W_2 = I).
    N4sid,
    /// Verhaegen's PO-MOESP (W_1 = I, W_2 = Π_{U_f}^⊥).
    Moesp,
    /// Larimore's canonical variate analysis (W_1 = (Y_f Π^⊥ Y_fᵀ)^{−1/2}, W_2 = Π_{U_f}^⊥).
    Cva,
}

impl SubspaceMethod {
    /// All methods, in the order of the documentation.
    pub const ALL: [SubspaceMethod; 3] = [
        SubspaceMethod::N4sid,
        SubspaceMethod::Moesp,
        SubspaceMethod::Cva,
    ];

    /// "n4sid", "moesp" or "cva" (the serde and [`FromStr`] names).
    pub fn as_str(self) -> &'static str {
        match self {
            SubspaceMethod::N4sid => "n4sid",
            SubspaceMethod::Moesp => "moesp",
            SubspaceMethod::Cva => "cva",
        }
    }
}

impl fmt::Display for SubspaceMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SubspaceMethod {
    type Err = IdentError;

    /// The lower-case name, ignoring case and surrounding blanks.
    fn from_str(s: &str) -> Result<Self> {
        SubspaceMethod::ALL
            .into_iter()
            .find(|x| x.as_str().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                IdentError::InvalidSetting(format!(
                    "unknown subspace method `{s}`: use n4sid, moesp or cva"
                ))
            })
    }
}

/// One subspace decomposition of a dataset: the LQ factor, the weighted SVD of the method and
/// what [`Self::realize`] needs for any order up to [`Self::max_order`].
#[derive(Debug, Clone)]
pub struct SubspaceDecomposition {
    method: SubspaceMethod,
    block_rows: usize,
    /// L (2i(r+m) square, lower triangular) of the scaled block Hankel matrix.
    lq: DMatrix<f64>,
    /// Singular values of the weighted projection, descending.
    singular_values: Vec<f64>,
    /// W_1^{−1} U (im × q): Γ_i of order n = its first n columns times S_n^{1/2}.
    basis: DMatrix<f64>,
    /// Numerical rank of the weighted projection.
    rank: usize,
    /// The channel scales the decomposition works in ([`super::scale`]; all ones: the signals
    /// as measured).
    scales: ChannelScales,
    /// How many of the inputs are in the block Hankel matrix when some are constant offsets
    /// ([`decompose_with_offsets`]; `None`: all).
    dynamic_inputs: Option<usize>,
    /// The inputs and outputs divided by their scales.
    u: DMatrix<f64>,
    y: DMatrix<f64>,
}

/// Decompose the inputs `u` (N × r) and outputs `y` (N × m; samples are rows, as in
/// [`super::IoData`]) with `block_rows` = i block rows by `method` (module documentation).
///
/// Errors: `block_rows` < 2 (the shift invariance needs two block rows), no input or output,
/// different sample counts, a non-finite value, a constant channel, fewer than
/// 2i(r+m) + 2i − 1 samples (the block Hankel matrix needs at least as many columns as rows),
/// inputs that are not persistently exciting of order 2i (`RankDeficient`).
pub fn decompose(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    method: SubspaceMethod,
    block_rows: usize,
) -> Result<SubspaceDecomposition> {
    decompose_with_offsets(u, y, method, block_rows, &[])
}

/// [`decompose`] where the input columns `offsets` are constant pseudo-inputs (the affine
/// term, [`super::AFFINE_INPUT`]). A constant has no place in a block Hankel matrix (its 2i
/// rows would be equal): A and C come from the block Hankel matrix of the other inputs and
/// the outputs with every row made orthogonal to the constant row (the LQ factor of the rest
/// of [1ᵀ; H]; the offset's terms of the data equation are multiples of 1ᵀ, so nothing of the
/// dynamics is lost), and the constant's columns of B and D are fitted with the rest of B, D
/// and x₀ by least squares on the data as given ([`SubspaceDecomposition::realize`]). Without
/// `offsets` it is [`decompose`]. An offset column that is not constant is an error.
pub fn decompose_with_offsets(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    method: SubspaceMethod,
    block_rows: usize,
    offsets: &[usize],
) -> Result<SubspaceDecomposition> {
    if offsets.is_empty() {
        check_data(u, y, block_rows)?;
        let scales = ChannelScales::where_needed(u, y);
        let (u, y) = scales.scaled_signals(u, y);
        let ht = block_hankel_transposed(&u, &y, block_rows);
        let lq = lq_factor(&ht, hankel_gram(&u, &y, block_rows))?;
        check_input_excitation(&lq, block_rows, u.ncols())?;
        return SubspaceDecomposition::from_factor(lq, scales, u, y, method, block_rows, None);
    }
    if let Some(&c) = offsets
        .iter()
        .find(|&&c| c >= u.ncols() || !super::auto::constant::is_constant(u.column(c).as_slice()))
    {
        return Err(IdentError::InvalidSetting(format!(
            "subspace input {} is given as a constant offset input (`--affine`'s `1`) but it \
             varies: if the data have a channel named `1`, rename it",
            c + 1
        )));
    }
    let dynamic: Vec<usize> = (0..u.ncols()).filter(|c| !offsets.contains(c)).collect();
    check_data(&u.select_columns(&dynamic), y, block_rows)?;
    let scales = ChannelScales::where_needed(u, y);
    let (u, y) = scales.scaled_signals(u, y);
    let ud = u.select_columns(&dynamic);
    // Each row of H made orthogonal to the constant row: the LQ factor of the rest of
    // [1ᵀ; H] (the offset's terms of the data equation are multiples of 1ᵀ, so this is exact).
    let mut ht = block_hankel_transposed(&ud, &y, block_rows);
    for mut col in ht.column_iter_mut() {
        let mean = col.mean();
        col.add_scalar_mut(-mean);
    }
    let gram = ht.tr_mul(&ht);
    let lq = lq_factor(&ht, gram)?;
    check_input_excitation(&lq, block_rows, ud.ncols())?;
    SubspaceDecomposition::from_factor(lq, scales, u, y, method, block_rows, Some(ud.ncols()))
}

impl SubspaceDecomposition {
    fn from_factor(
        lq: DMatrix<f64>,
        scales: ChannelScales,
        u: DMatrix<f64>,
        y: DMatrix<f64>,
        method: SubspaceMethod,
        block_rows: usize,
        dynamic_inputs: Option<usize>,
    ) -> Result<Self> {
        let (r, m) = (dynamic_inputs.unwrap_or(u.ncols()), y.ncols());
        let (weighted, left) = weighted_projection(&lq, block_rows, r, m, method)?;
        let (rows, cols) = weighted.shape();
        let (uu, sv) = sorted_left_svd(weighted)?;
        let basis = match left {
            Some(w_inv) => w_inv * uu,
            None => uu,
        };
        let rank = numerical_rank(&sv, rows, cols);
        Ok(Self {
            method,
            block_rows,
            lq,
            singular_values: sv,
            basis,
            rank,
            scales,
            dynamic_inputs,
            u,
            y,
        })
    }

    /// The same data decomposed by another `method`, reusing the LQ factor (only the weighted
    /// SVD is computed again).
    pub fn with_method(&self, method: SubspaceMethod) -> Result<Self> {
        Self::from_factor(
            self.lq.clone(),
            self.scales.clone(),
            self.u.clone(),
            self.y.clone(),
            method,
            self.block_rows,
            self.dynamic_inputs,
        )
    }

    /// The method of this decomposition.
    pub fn method(&self) -> SubspaceMethod {
        self.method
    }

    /// Block rows i.
    pub fn block_rows(&self) -> usize {
        self.block_rows
    }

    /// Singular values of the weighted oblique projection, descending (CVA: the canonical
    /// correlations); a gap after the n-th suggests order n.
    pub fn singular_values(&self) -> &[f64] {
        &self.singular_values
    }

    /// The largest order [`Self::realize`] accepts: the numerical rank of the weighted
    /// projection (σ_k > σ_1 · max(rows, cols) · 10⁻¹²), at most (i − 1)·m.
    pub fn max_order(&self) -> usize {
        self.rank.min((self.block_rows - 1) * self.y.ncols())
    }

    /// The model of `order` n: A, C from Γ_i (shift invariance), then B, D by least squares on
    /// the simulated output of the identification data (module documentation).
    pub fn realize(&self, order: usize) -> Result<StateSpace> {
        Ok(self.realize_with_initial_state(order)?.0)
    }

    /// [`Self::realize`] for every order in `orders` (in parallel, rayon), in order.
    pub fn realize_orders(
        &self,
        orders: std::ops::RangeInclusive<usize>,
    ) -> Vec<Result<StateSpace>> {
        let orders: Vec<usize> = orders.collect();
        orders.par_iter().map(|&n| self.realize(n)).collect()
    }

    /// [`Self::realize`] and the initial state x₀ fitted with B and D: the state at the first
    /// sample of the identification data.
    ///
    /// Where the channels are scaled ([`super::scale`]) B, D and x₀ are fitted on the scaled
    /// signals and the model is scaled back to the measured ones.
    pub fn realize_with_initial_state(&self, order: usize) -> Result<(StateSpace, DVector<f64>)> {
        let (a, c) = self.scaled_state_and_output_matrices(order)?;
        let (b, d, x0) = fit_input_matrices(&a, &c, &self.u, &self.y)?;
        Ok((self.scales.unscale(StateSpace { a, b, c, d }), x0))
    }

    /// A (n × n) and C (m × n) of `order` n from the extended observability matrix
    /// Γ_i = basis_n S_n^{1/2}: C its first m rows, A the least-squares solution of
    /// Γ_i(first (i−1)m rows) A = Γ_i(last (i−1)m rows); C for the measured outputs.
    pub fn state_and_output_matrices(&self, order: usize) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        let (a, c) = self.scaled_state_and_output_matrices(order)?;
        let c = DMatrix::from_fn(c.nrows(), c.ncols(), |i, j| c[(i, j)] * self.scales.y[i]);
        Ok((a, c))
    }

    /// [`Self::state_and_output_matrices`] with C for the scaled outputs.
    fn scaled_state_and_output_matrices(
        &self,
        order: usize,
    ) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        self.check_order(order)?;
        let m = self.y.ncols();
        let i = self.block_rows;
        let n = order;
        let gamma = DMatrix::from_fn(i * m, n, |row, col| {
            self.basis[(row, col)] * self.singular_values[col].sqrt()
        });
        let c = gamma.rows(0, m).into_owned();
        let upper = gamma.rows(0, (i - 1) * m).into_owned();
        let lower = gamma.rows(m, (i - 1) * m).into_owned();
        let svd = upper.svd(true, true);
        let smax = svd.singular_values.max();
        let a = svd
            .solve(&lower, smax * f64::EPSILON * ((i - 1) * m) as f64)
            .map_err(|e| IdentError::InvalidSetting(format!("shift invariance of Γ: {e}")))?;
        Ok((a, c))
    }

    fn check_order(&self, order: usize) -> Result<()> {
        let max = self.max_order();
        if order == 0 || order > max {
            return Err(IdentError::InvalidSetting(format!(
                "order n = {order} is not available from this subspace decomposition ({}, {} \
                 block rows): choose 1 <= n <= {max} (the numerical rank of the weighted \
                 projection is {}, and n <= (i - 1)·m = {}); more block rows allow higher orders",
                self.method,
                self.block_rows,
                self.rank,
                (self.block_rows - 1) * self.y.ncols()
            )));
        }
        Ok(())
    }
}

/// Refuse data and settings the decomposition cannot use (see [`decompose`]).
fn check_data(u: &DMatrix<f64>, y: &DMatrix<f64>, block_rows: usize) -> Result<()> {
    if block_rows < 2 {
        return Err(IdentError::InvalidSetting(format!(
            "subspace block rows must be at least 2 (got {block_rows}): the shift invariance \
             of the observability matrix needs two block rows; 10 to 20 are common"
        )));
    }
    let (n, r, m) = (u.nrows(), u.ncols(), y.ncols());
    if r == 0 || m == 0 {
        return Err(IdentError::InvalidSetting(format!(
            "subspace identification needs at least one input and one output (got {r} and {m})"
        )));
    }
    if y.nrows() != n {
        return Err(IdentError::DimensionMismatch(format!(
            "the inputs have {n} samples, the outputs {}",
            y.nrows()
        )));
    }
    for (name, mat) in [("u", u), ("y", y)] {
        check_channels(name, mat)?;
    }
    let i = block_rows;
    let rows = 2 * i * (r + m);
    let needed = rows + 2 * i - 1;
    if n < needed {
        return Err(IdentError::TooFewSamples {
            what: format!(
                "subspace identification with {i} block rows, {r} input(s) and {m} output(s) \
                 (a block Hankel matrix of {rows} rows needs as many columns; lower the block rows)"
            ),
            needed,
            got: n,
        });
    }
    Ok(())
}

/// Every value finite and no channel constant; channels are named `u1`, `y2`, ….
fn check_channels(prefix: &str, mat: &DMatrix<f64>) -> Result<()> {
    for (c, col) in mat.column_iter().enumerate() {
        let channel = format!("{prefix}{}", c + 1);
        if let Some((sample, v)) = col.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IdentError::NonFinite {
                channel,
                sample,
                value: v.to_string(),
            });
        }
        let first = col[0];
        if col.iter().all(|&v| v == first) {
            return Err(IdentError::ConstantChannel {
                channel,
                value: first,
                context: "the subspace identification data".into(),
                why: if prefix == "u" {
                    "a constant input excites nothing".into()
                } else {
                    "a constant output has no dynamics to identify".into()
                },
            });
        }
    }
    Ok(())
}

/// Hᵀ/√j (j × 2i(r+m)): the columns are the rows of [U_f; U_p; Y_p; Y_f], each a window of one
/// channel (block b, channel c: samples b … b + j − 1).
fn block_hankel_transposed(u: &DMatrix<f64>, y: &DMatrix<f64>, i: usize) -> DMatrix<f64> {
    let (n, r, m) = (u.nrows(), u.ncols(), y.ncols());
    let j = n - 2 * i + 1;
    let scale = 1.0 / (j as f64).sqrt();
    let mut ht = DMatrix::zeros(j, 2 * i * (r + m));
    let mut col = 0;
    let blocks: [(&DMatrix<f64>, std::ops::Range<usize>); 4] =
        [(u, i..2 * i), (u, 0..i), (y, 0..i), (y, i..2 * i)];
    for (data, range) in blocks {
        for b in range {
            for c in 0..data.ncols() {
                ht.column_mut(col).copy_from(&data.view((b, c), (j, 1)));
                col += 1;
            }
        }
    }
    ht *= scale;
    ht
}

/// H Hᵀ/j = (Hᵀ)ᵀHᵀ of [`block_hankel_transposed`] from its shift structure: the product of
/// the windows of channels a and b starting at samples s and t is Σ_{k<j} a(s+k) b(t+k), so
/// along a diagonal (s+1, t+1) it changes only by its ends, + a(s+j) b(t+j) − a(s) b(t). Per
/// pair of channels the windows starting at 0 are multiplied out (4i − 1 dot products of j
/// samples) and the rest follows from the ends: O(j·(r+m)²·i) instead of O(j·(2i(r+m))²).
fn hankel_gram(u: &DMatrix<f64>, y: &DMatrix<f64>, i: usize) -> DMatrix<f64> {
    let (n, r, m) = (u.nrows(), u.ncols(), y.ncols());
    let j = n - 2 * i + 1;
    let b = 2 * i;
    let channel = |c: usize| {
        if c < r {
            u.column(c)
        } else {
            y.column(c - r)
        }
    };
    // column of Hᵀ of channel c (u first, then y) and window start w, as
    // block_hankel_transposed orders them: U_f, U_p, Y_p, Y_f
    let column = |c: usize, w: usize| -> usize {
        if c < r {
            if w >= i {
                (w - i) * r + c
            } else {
                i * r + w * r + c
            }
        } else if w < i {
            2 * i * r + w * m + (c - r)
        } else {
            2 * i * r + i * m + (w - i) * m + (c - r)
        }
    };
    let k = b * (r + m);
    let mut gram = DMatrix::zeros(k, k);
    let mut table = DMatrix::zeros(b, b);
    for ca in 0..r + m {
        let xa = channel(ca);
        for cb in ca..r + m {
            let xb = channel(cb);
            // table[(s, t)] = Σ_{k<j} a(s+k) b(t+k)
            for t in 0..b {
                table[(0, t)] = xa.rows(0, j).dot(&xb.rows(t, j));
            }
            for s in 1..b {
                table[(s, 0)] = xa.rows(s, j).dot(&xb.rows(0, j));
            }
            for s in 1..b {
                for t in 1..b {
                    table[(s, t)] = table[(s - 1, t - 1)] - xa[s - 1] * xb[t - 1]
                        + xa[s - 1 + j] * xb[t - 1 + j];
                }
            }
            for s in 0..b {
                for t in 0..b {
                    let v = table[(s, t)] / j as f64;
                    gram[(column(ca, s), column(cb, t))] = v;
                    gram[(column(cb, t), column(ca, s))] = v;
                }
            }
        }
    }
    gram
}

/// Lower-triangular L with H = L Q (Q orthonormal rows), given Hᵀ and H Hᵀ
/// ([`hankel_gram`]): equilibrated Cholesky of the Gram matrix, one Cholesky-QR2 pass when a
/// pivot is below [`REFINE_PIVOT`], Householder QR when the Gram matrix is numerically singular
/// (pivot below [`MIN_PIVOT`]).
fn lq_factor(ht: &DMatrix<f64>, gram: DMatrix<f64>) -> Result<DMatrix<f64>> {
    let k = ht.ncols();
    let d: Vec<f64> = (0..k).map(|c| gram[(c, c)].sqrt()).collect();
    if d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(IdentError::InvalidSetting(
            "the block Hankel matrix has a zero or non-finite row".into(),
        ));
    }
    let gs = DMatrix::from_fn(k, k, |a, b| gram[(a, b)] / (d[a] * d[b]));
    let Some(ch) = gs.cholesky() else {
        return householder_lq(ht);
    };
    let ls = ch.l();
    let pivot = ls.diagonal().min();
    let dm = DMatrix::from_diagonal(&DVector::from_vec(d.clone()));
    if pivot >= REFINE_PIVOT {
        return Ok(&dm * ls);
    }
    if pivot < MIN_PIVOT {
        return householder_lq(ht);
    }
    // Cholesky QR2: Q1 = Hᵀ (D L_s)⁻ᵀ has orthonormal columns up to the error of the first
    // pass; the Cholesky factor of Q1ᵀQ1 corrects it, and L = D L_s L_2.
    let factor = &dm * &ls;
    let Some(inv) = factor.solve_lower_triangular(&DMatrix::identity(k, k)) else {
        return householder_lq(ht);
    };
    let q1 = ht * inv.transpose();
    let Some(ch2) = (q1.transpose() * &q1).cholesky() else {
        return householder_lq(ht);
    };
    Ok(factor * ch2.l())
}

/// L of H = L Q by Householder QR of Hᵀ in blocks of [`QR_CHUNK`] rows (each block stacked
/// under the R of the blocks before it), diagonal made non-negative.
fn householder_lq(ht: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let (j, k) = ht.shape();
    let mut r = DMatrix::<f64>::zeros(0, k);
    let mut start = 0;
    while start < j {
        let len = QR_CHUNK.max(k).min(j - start);
        let mut stacked = DMatrix::zeros(r.nrows() + len, k);
        stacked.view_mut((0, 0), (r.nrows(), k)).copy_from(&r);
        stacked
            .view_mut((r.nrows(), 0), (len, k))
            .copy_from(&ht.rows(start, len));
        r = stacked.qr().r();
        start += len;
    }
    if r.nrows() < k {
        return Err(IdentError::InvalidSetting(
            "the block Hankel matrix has fewer columns than rows".into(),
        ));
    }
    for row in 0..k {
        if r[(row, row)] < 0.0 {
            r.row_mut(row).neg_mut();
        }
    }
    Ok(r.transpose())
}

/// The inputs must be persistently exciting of order 2i: the input block Hankel matrix
/// [U_f; U_p] (the first 2ir rows of L), rows equilibrated, of full rank.
fn check_input_excitation(lq: &DMatrix<f64>, i: usize, r: usize) -> Result<()> {
    let k = 2 * i * r;
    let block = lq.view((0, 0), (k, k));
    let scaled = DMatrix::from_fn(k, k, |a, b| {
        let norm = block.row(a).norm();
        if norm > 0.0 {
            block[(a, b)] / norm
        } else {
            0.0
        }
    });
    let sv = scaled.singular_values();
    let rcond = sv.min() / sv.max();
    // NaN (a non-finite factor) is rank-deficient too
    if rcond.is_nan() || rcond < INPUT_RCOND_LIMIT {
        return Err(IdentError::RankDeficient {
            what: format!(
                "the input block Hankel matrix of the subspace identification ({} block rows of \
                 {r} input(s)): the inputs are not persistently exciting of order {}; lower the \
                 block rows",
                2 * i,
                2 * i
            ),
            rcond,
            limit: INPUT_RCOND_LIMIT,
            unknowns: k,
        });
    }
    Ok(())
}

/// The matrix whose SVD gives Γ_i for `method`, and W_1^{−1} when W_1 ≠ I (module
/// documentation).
fn weighted_projection(
    lq: &DMatrix<f64>,
    i: usize,
    r: usize,
    m: usize,
    method: SubspaceMethod,
) -> Result<(DMatrix<f64>, Option<DMatrix<f64>>)> {
    let (nu, nw, ny) = (i * r, i * (r + m), i * m);
    let l32 = lq.view((nu + nw, nu), (ny, nw)).into_owned();
    match method {
        SubspaceMethod::Moesp => Ok((l32, None)),
        SubspaceMethod::N4sid => {
            let l21 = lq.view((nu, 0), (nw, nu));
            let l22 = lq.view((nu, nu), (nw, nw)).into_owned();
            let x = l32 * pseudo_inverse(l22.clone(), PINV_RTOL)?;
            let mut out = DMatrix::zeros(ny, nu + nw);
            out.view_mut((0, 0), (ny, nu)).copy_from(&(&x * l21));
            out.view_mut((0, nu), (ny, nw)).copy_from(&(&x * l22));
            Ok((out, None))
        }
        SubspaceMethod::Cva => {
            let l33 = lq.view((nu + nw, nu + nw), (ny, ny));
            let cov = &l32 * l32.transpose() + l33 * l33.transpose();
            let (w, w_inv) = inverse_square_root(cov)?;
            Ok((w * l32, Some(w_inv)))
        }
    }
}

/// Pseudo-inverse by SVD, singular values below `rtol`·σ_max treated as zero.
fn pseudo_inverse(mat: DMatrix<f64>, rtol: f64) -> Result<DMatrix<f64>> {
    let svd = mat.svd(true, true);
    let tol = svd.singular_values.max() * rtol;
    svd.pseudo_inverse(tol)
        .map_err(|e| IdentError::InvalidSetting(format!("pseudo-inverse: {e}")))
}

/// (S^{−1/2}, S^{1/2}) of a symmetric positive semi-definite S, eigenvalues below
/// [`CVA_RTOL`]·λ_max treated as zero (in both).
fn inverse_square_root(s: DMatrix<f64>) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let eig = s.symmetric_eigen();
    let lmax = eig.eigenvalues.max();
    if lmax.is_nan() || lmax <= 0.0 {
        return Err(IdentError::InvalidSetting(
            "CVA: the future outputs have no part orthogonal to the future inputs".into(),
        ));
    }
    let v = &eig.eigenvectors;
    let scaled = |f: &dyn Fn(f64) -> f64| {
        let diag = eig
            .eigenvalues
            .map(|l| if l > lmax * CVA_RTOL { f(l) } else { 0.0 });
        v * DMatrix::from_diagonal(&diag) * v.transpose()
    };
    Ok((scaled(&|l| 1.0 / l.sqrt()), scaled(&|l| l.sqrt())))
}

/// Left singular vectors and singular values, descending.
fn sorted_left_svd(mat: DMatrix<f64>) -> Result<(DMatrix<f64>, Vec<f64>)> {
    let rows = mat.nrows();
    let svd = mat.svd(true, false);
    let Some(u) = svd.u else {
        return Err(IdentError::InvalidSetting(
            "SVD of the weighted projection failed".into(),
        ));
    };
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv: Vec<f64> = idx.iter().map(|&k| svd.singular_values[k]).collect();
    let sorted = DMatrix::from_fn(rows, idx.len(), |a, b| u[(a, idx[b])]);
    if sv.iter().any(|v| !v.is_finite()) {
        return Err(IdentError::InvalidSetting(
            "the weighted projection has non-finite singular values".into(),
        ));
    }
    Ok((sorted, sv))
}

/// B (n × r), D (m × r) and x₀ (n) minimising Σ_k ‖y_k − ŷ_k‖² with
/// ŷ_k = C A^k x₀ + Σ_{t<k} C A^{k−1−t} B u_t + D u_k: linear least squares in
/// θ = (x₀, vec B, vec D) with regressor Φ (one row per sample and output). The normal equations
/// Φᵀ[Φ y] are accumulated sample by sample without forming Φ ([`normal_matrix`], in the real
/// Schur basis of A), equilibrated and solved by Cholesky, then refined from the residual of
/// the simulated output (corrected semi-normal equations; Φᵀr by the adjoint recursion,
/// [`adjoint_gradient`]; each step shrinks the error by about κ(Φ)²ε, so it converges to QR's
/// accuracy while κ(Φ) ≪ 10⁸, and the order in which the products were summed does not show in
/// the result). When a pivot of the equilibrated factor is below [`NORMAL_PIVOT`] the problem is
/// solved by block Householder QR of [Φ y] instead (minimum norm, [`regressor_blocks`]).
pub(crate) fn fit_input_matrices(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)> {
    fit_input_matrices_with(a, c, u, y, true)
}

/// [`fit_input_matrices`]; without `polish` the refinement from the simulated residual is made
/// only where the equilibrated factor's smallest pivot is below 10⁻⁴ (a well-conditioned
/// problem is then solved to the normal equations' accuracy, κ(Φ)²ε — what a search that
/// evaluates many candidates and judges each by its simulated cost needs).
pub(crate) fn fit_input_matrices_with(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    polish: bool,
) -> Result<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)> {
    fit_input_matrices_gram(a, c, u, y, polish).map(|(fit, _)| fit)
}

/// [`fit_input_matrices_with`] and the products ΦᵀΦ (p × p, θ = (x₀, vec B, vec D)) of its
/// regressor, which are also the Gauss–Newton matrix of the fitted parameters in an
/// output-error search ([`super::refine`]).
#[allow(clippy::type_complexity)]
pub(crate) fn fit_input_matrices_gram(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    polish: bool,
) -> Result<((DMatrix<f64>, DMatrix<f64>, DVector<f64>), DMatrix<f64>)> {
    let (n, r, m) = (a.nrows(), u.ncols(), c.nrows());
    let p = n + n * r + m * r;
    let gram = normal_matrix(a, c, u, y)?;
    let d: Vec<f64> = (0..p)
        .map(|k| positive_or_one(gram[(k, k)].sqrt()))
        .collect();
    let gs = DMatrix::from_fn(p, p, |i, j| gram[(i, j)] / (d[i] * d[j]));
    let chol = gs
        .cholesky()
        .filter(|ch| ch.l_dirty().diagonal().min() >= NORMAL_PIVOT);
    let theta = match chol {
        Some(ch) => {
            let pivot = ch.l_dirty().diagonal().min();
            let steps = match (pivot >= 1e-4, polish) {
                (true, true) => 1,
                (true, false) => 0,
                (false, _) => 3,
            };
            let mut ts = ch.solve(&DVector::from_fn(p, |k, _| gram[(k, p)] / d[k]));
            for _ in 0..steps {
                let theta = DVector::from_fn(p, |k, _| ts[k] / d[k]);
                let (b, dd, x0) = unpack(&theta, n, r, m);
                let ss = StateSpace {
                    a: a.clone(),
                    b,
                    c: c.clone(),
                    d: dd,
                };
                let residual = y - simulate(&ss, &x0, u)?;
                let g = adjoint_gradient(a, c, u, &residual);
                ts += ch.solve(&DVector::from_fn(p, |k, _| g[k] / d[k]));
            }
            DVector::from_fn(p, |k, _| ts[k] / d[k])
        }
        None => least_squares_qr(a, c, u, y, &d)?,
    };
    Ok((
        unpack(&theta, n, r, m),
        gram.view((0, 0), (p, p)).into_owned(),
    ))
}

/// [Φ y]ᵀ[Φ y] of [`regressor_blocks`]'s regressor without forming it: per sample the rows
/// (Z_k)ᵀ c_l and y_l(k) ("dense", w + 1 values) are made and their products accumulated
/// ([`GramBlock`]); the D columns u_q(k) e_l are zero but in output l's rows, so their products
/// are the sums u_q(k)·(dense row of output l) and, the same for every output, uᵀu.
fn normal_matrix(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let (n, m, (samples, r)) = (a.nrows(), c.nrows(), u.shape());
    let w = n + n * r;
    let p = w + m * r;
    // In the real Schur basis A = Q T Qᵀ (T quasi-upper-triangular) the state recursion skips
    // T's zeros; the products of the basis's unknowns (Qᵀx₀, QᵀB, D) are turned back below.
    let (q, t) = schur_basis(a);
    let mut responses = StateResponses::new(&t, &(c * &q), r);
    // upper triangle of the dense products (column-major, (w + 1)²), per output the dense
    // rows times the inputs ((w + 1) × r each), uᵀu (r × r)
    // (each column padded to a whole number of LANES_GRAM entries: the padding rows are zero)
    let dp = padded(w + 1);
    let mut dense = vec![0.0; dp * (w + 1)];
    let mut cross = vec![0.0; m * dp * r];
    let mut inputs = vec![0.0; r * r];
    let batch = (GRAM_BATCH * GRAM_BATCH / m.max(1)).clamp(1, GRAM_BATCH);
    let mut rows = vec![0.0; batch * m * dp];
    let mut k0 = 0;
    while k0 < samples {
        let len = REGRESSOR_BLOCK.min(samples - k0);
        pulp::Arch::new().dispatch(GramBlock {
            responses: &mut responses,
            u,
            y,
            k0,
            len,
            rows: &mut rows,
            dense: &mut dense,
            cross: &mut cross,
            inputs: &mut inputs,
        });
        // a non-finite regressor value makes a diagonal sum non-finite
        if !(0..=w).all(|i| dense[i * dp + i].is_finite()) {
            return Err(diverged(
                "state response behind the fit of B, D and x0",
                k0,
                a,
            ));
        }
        k0 += len;
    }
    // (x₀, vec B, vec D, y) order of θ: dense index i < w as it is, y (dense w) at p, D
    // column (q, l) at w + q·m + l
    let at = |i: usize| if i < w { i } else { p };
    let mut gram = DMatrix::zeros(p + 1, p + 1);
    for j in 0..=w {
        for i in 0..=j {
            let v = dense[j * dp + i];
            gram[(at(i), at(j))] = v;
            gram[(at(j), at(i))] = v;
        }
    }
    for l in 0..m {
        for q in 0..r {
            let d = w + q * m + l;
            for i in 0..=w {
                let v = cross[(l * r + q) * dp + i];
                gram[(at(i), d)] = v;
                gram[(d, at(i))] = v;
            }
            for q2 in 0..r {
                gram[(d, w + q2 * m + l)] = inputs[q2 * r + q];
            }
        }
    }
    // θ = M θ̃ with M = diag(Q, I_r ⊗ Q, I, 1) orthogonal: [Φ y] = [Φ̃ ỹ] Mᵀ, so the products
    // are M G̃ Mᵀ
    let mut basis = DMatrix::identity(p + 1, p + 1);
    for b in 0..=r {
        basis.view_mut((b * n, b * n), (n, n)).copy_from(&q);
    }
    Ok(&basis * gram * basis.transpose())
}

/// (Q, T) of the real Schur form A = Q T Qᵀ, or (I, A) where it does not converge.
fn schur_basis(a: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    if n == 0 {
        return (DMatrix::identity(0, 0), a.clone());
    }
    nalgebra::Schur::try_new(a.clone(), f64::EPSILON, 100 * n.max(1))
        .map(|s| s.unpack())
        .filter(|(q, t)| q.iter().chain(t.iter()).all(|v| v.is_finite()))
        .unwrap_or_else(|| (DMatrix::identity(n, n), a.clone()))
}

/// `len` samples of [`normal_matrix`] from `k0`, under [`pulp::Arch::dispatch`].
struct GramBlock<'a> {
    responses: &'a mut StateResponses,
    u: &'a DMatrix<f64>,
    y: &'a DMatrix<f64>,
    k0: usize,
    len: usize,
    rows: &'a mut [f64],
    dense: &'a mut [f64],
    cross: &'a mut [f64],
    inputs: &'a mut [f64],
}

impl pulp::WithSimd for GramBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            responses,
            u,
            y,
            k0,
            len,
            rows,
            dense,
            cross,
            inputs,
        } = self;
        let (m, r) = (responses.c_t.ncols(), u.ncols());
        let d = responses.zt.nrows() + 1;
        let dp = padded(d);
        let cap = (rows.len() / (m * dp).max(1)).max(1);
        let mut weights = vec![0.0; cap * m];
        let mut b0 = k0;
        while b0 < k0 + len {
            // up to GRAM_BATCH samples' rows (row t·m + l: sample b0 + t, output l), then their
            // products, each sum still taken in sample order
            let batch = cap.min(k0 + len - b0);
            for t in 0..batch {
                let k = b0 + t;
                for l in 0..m {
                    let row = &mut rows[(t * m + l) * dp..(t * m + l + 1) * dp];
                    responses.output_row(l, row);
                    row[d - 1] = y[(k, l)];
                }
                responses.step(u, k);
            }
            let used = &rows[..batch * m * dp];
            for j in 0..d {
                for (w, row) in weights.iter_mut().zip(used.chunks_exact(dp)) {
                    *w = row[j];
                }
                // entries 0..=j, and those after it to a whole number of LANES_GRAM
                add_weighted_rows(
                    &mut dense[j * dp..j * dp + padded(j + 1)],
                    used,
                    dp,
                    &weights[..batch * m],
                );
            }
            for l in 0..m {
                for q in 0..r {
                    for (t, w) in weights.iter_mut().take(batch).enumerate() {
                        *w = u[(b0 + t, q)];
                    }
                    add_weighted_rows(
                        &mut cross[(l * r + q) * dp..(l * r + q + 1) * dp],
                        &used[l * dp..],
                        m * dp,
                        &weights[..batch],
                    );
                }
            }
            for k in b0..b0 + batch {
                for q2 in 0..r {
                    for q in 0..r {
                        inputs[q2 * r + q] += u[(k, q)] * u[(k, q2)];
                    }
                }
            }
            b0 += batch;
        }
    }
}

/// Regressor rows [`GramBlock`] holds before adding their products (of at most this many
/// samples).
const GRAM_BATCH: usize = 8;

/// col[i] += Σ_t rows[t·stride + i] · weights[t], for each i in order of t (one load and
/// store of col per [`LANES_GRAM`] entries).
#[inline(always)]
fn add_weighted_rows(col: &mut [f64], rows: &[f64], stride: usize, weights: &[f64]) {
    let len = col.len();
    let whole = len / LANES_GRAM * LANES_GRAM;
    for i0 in (0..whole).step_by(LANES_GRAM) {
        let mut acc = [0.0; LANES_GRAM];
        acc.copy_from_slice(&col[i0..i0 + LANES_GRAM]);
        for (t, &w) in weights.iter().enumerate() {
            let row = &rows[t * stride + i0..t * stride + i0 + LANES_GRAM];
            for l in 0..LANES_GRAM {
                acc[l] += row[l] * w;
            }
        }
        col[i0..i0 + LANES_GRAM].copy_from_slice(&acc);
    }
    for i in whole..len {
        let mut a = col[i];
        for (t, &w) in weights.iter().enumerate() {
            a += rows[t * stride + i] * w;
        }
        col[i] = a;
    }
}

/// Entries [`add_weighted_rows`] keeps in registers at a time.
const LANES_GRAM: usize = 8;

/// `len` rounded up to a whole number of [`LANES_GRAM`].
#[inline(always)]
fn padded(len: usize) -> usize {
    len.div_ceil(LANES_GRAM) * LANES_GRAM
}

/// (B, D, x₀) from θ = (x₀, vec B, vec D) (column-major vec).
fn unpack(
    theta: &DVector<f64>,
    n: usize,
    r: usize,
    m: usize,
) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
    let x0 = theta.rows(0, n).into_owned();
    let b = DMatrix::from_column_slice(n, r, theta.rows(n, n * r).as_slice());
    let d = DMatrix::from_column_slice(m, r, theta.rows(n + n * r, m * r).as_slice());
    (b, d, x0)
}

/// Φᵀ r for the residual r (N × m) by the adjoint recursion λ_N = 0,
/// λ_k = Aᵀ λ_{k+1} + Cᵀ r_k: x₀ part λ_0, B part Σ_t λ_{t+1} u_tᵀ, D part Σ_k r_k u_kᵀ.
fn adjoint_gradient(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    residual: &DMatrix<f64>,
) -> DVector<f64> {
    let (n, m, (samples, r)) = (a.nrows(), c.nrows(), u.shape());
    let (a_t, c_t) = (a.transpose(), c.transpose());
    let mut lambda = vec![0.0; n];
    let mut next = vec![0.0; n];
    let mut rk = vec![0.0; m];
    let mut gb = DMatrix::zeros(n, r);
    for k in (0..samples).rev() {
        // here `lambda` is λ_{k+1}; each sum in the order nalgebra's ger and gemv take
        for (q, col) in gb
            .as_mut_slice()
            .chunks_exact_mut(n.max(1))
            .enumerate()
            .take(r)
        {
            axpy(col, u[(k, q)], &lambda);
        }
        for (l, v) in rk.iter_mut().enumerate() {
            *v = residual[(k, l)];
        }
        matrix_vector(&a_t, &lambda, &mut next, false);
        matrix_vector(&c_t, &rk, &mut next, true);
        std::mem::swap(&mut lambda, &mut next);
    }
    let lambda = DVector::from_vec(lambda);
    let gd = residual.transpose() * u;
    let mut g = DVector::zeros(n + n * r + m * r);
    g.rows_mut(0, n).copy_from(&lambda);
    g.rows_mut(n, n * r).copy_from_slice(gb.as_slice());
    g.rows_mut(n + n * r, m * r).copy_from_slice(gd.as_slice());
    g
}

/// Φᵀ V (p × q, rows in θ = (x₀, vec B, vec D) order) for the q columns of `v` (N·m rows,
/// row k·m + l: sample k, output l) by [`adjoint_gradient`]'s recursion, all columns side by
/// side: Λ_N = 0, Λ_k = Aᵀ Λ_{k+1} + Cᵀ V_k; x₀ part Λ_0, B part Σ_t Λ_{t+1} u_t, D part
/// Σ_k V_k u_k.
pub(crate) fn adjoint_products(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    v: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (n, m, (samples, r)) = (a.nrows(), c.nrows(), u.shape());
    let q = v.ncols();
    debug_assert_eq!(v.nrows(), samples * m);
    let p = n + n * r + m * r;
    // row-major copies: the inner loops run along the q columns
    let vt = v.transpose();
    let mut out = vec![0.0; p * q];
    pulp::Arch::new().dispatch(Adjoint {
        a,
        c,
        u,
        vt: vt.as_slice(),
        q,
        out: &mut out,
    });
    DMatrix::from_row_slice(p, q, &out)
}

/// [`adjoint_products`]' recursion under [`pulp::Arch::dispatch`] (out: p × q row-major).
struct Adjoint<'a> {
    a: &'a DMatrix<f64>,
    c: &'a DMatrix<f64>,
    u: &'a DMatrix<f64>,
    vt: &'a [f64],
    q: usize,
    out: &'a mut [f64],
}

impl pulp::WithSimd for Adjoint<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            a,
            c,
            u,
            vt,
            q,
            out,
        } = self;
        let (n, m, (samples, r)) = (a.nrows(), c.nrows(), u.shape());
        // [A; C]: column i holds the coefficients of Λ_{k+1}'s and V_k's rows in Λ_k's row i
        let mut stack = DMatrix::zeros(n + m, n);
        stack.rows_mut(0, n).copy_from(a);
        stack.rows_mut(n, m).copy_from(c);
        // [Λ_{k+1}; V_k] (row-major, rows of q)
        let mut lv = vec![0.0; (n + m) * q];
        let mut next = vec![0.0; n * q];
        for k in (0..samples).rev() {
            lv[n * q..].copy_from_slice(&vt[k * m * q..(k + 1) * m * q]);
            let (lambda, vk) = lv.split_at(n * q);
            let (b_part, d_part) = out[n * q..].split_at_mut(n * r * q);
            for qi in 0..r {
                let uq = u[(k, qi)];
                axpy(&mut b_part[qi * n * q..(qi + 1) * n * q], uq, lambda);
                axpy(&mut d_part[qi * m * q..(qi + 1) * m * q], uq, vk);
            }
            for i in 0..n {
                combine_slices(&lv, q, stack.column(i).as_slice(), &mut next[i * q..]);
            }
            lv[..n * q].copy_from_slice(&next);
        }
        out[..n * q].copy_from_slice(&lv[..n * q]);
    }
}

/// dst += k · src (element by element).
#[inline(always)]
fn axpy(dst: &mut [f64], k: f64, src: &[f64]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += k * s;
    }
}

/// Hand `f` the rows of [Φ y] block by block ([`REGRESSOR_BLOCK`] samples, row t·m + l for
/// output l at the block's sample t; p + 1 columns, p = n + nr + mr): the free responses
/// C A^k e_p, the responses C Σ_{t<k} A^{k−1−t} e_p u_q(t), u_q(k) e_l, and y. The state
/// responses Zᵀ_k = [A^k, S_1(k), …, S_r(k)]ᵀ follow Zᵀ_{k+1} = Zᵀ_k Aᵀ + [0, u_1(k) I, …]ᵀ; a
/// row of Φ is (Z_k)ᵀ c_l, computed as it is made.
fn regressor_blocks(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    f: &mut dyn FnMut(&DMatrix<f64>) -> Result<()>,
) -> Result<()> {
    let (n, m, (samples, r)) = (a.nrows(), c.nrows(), u.shape());
    let w = n + n * r;
    let p = w + m * r;
    let mut responses = StateResponses::new(a, c, r);
    let mut k0 = 0;
    while k0 < samples {
        let len = REGRESSOR_BLOCK.min(samples - k0);
        let mut block_t = DMatrix::zeros(p + 1, len * m);
        pulp::Arch::new().dispatch(FillBlock {
            responses: &mut responses,
            u,
            y,
            k0,
            block_t: &mut block_t,
        });
        // Every value checked without an early exit (the block is almost always finite): the
        // loop then vectorises.
        if !block_t
            .as_slice()
            .iter()
            .fold(true, |ok, v| ok & v.is_finite())
        {
            return Err(diverged(
                "state response behind the fit of B, D and x0",
                k0,
                a,
            ));
        }
        f(&block_t.transpose())?;
        k0 += len;
    }
    Ok(())
}

/// One block of [`regressor_blocks`] (columns of `block_t`: its samples from `k0`), the state
/// responses `zt` carried on to the block's end; under [`pulp::Arch::dispatch`], so the column
/// combinations use the processor's widest vectors (element by element: the same numbers).
struct FillBlock<'a> {
    responses: &'a mut StateResponses,
    u: &'a DMatrix<f64>,
    y: &'a DMatrix<f64>,
    k0: usize,
    block_t: &'a mut DMatrix<f64>,
}

impl pulp::WithSimd for FillBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            responses,
            u,
            y,
            k0,
            block_t,
        } = self;
        let (n, m, r) = (responses.a_t.nrows(), responses.c_t.ncols(), u.ncols());
        let w = n + n * r;
        let rows = block_t.nrows();
        let p = rows - 1;
        for t in 0..block_t.ncols() / m {
            let k = k0 + t;
            // rows 0..w of column t·m + l: (Z_k)ᵀ c_l
            for l in 0..m {
                let col = t * m + l;
                let out = &mut block_t.as_mut_slice()[col * rows..(col + 1) * rows];
                responses.output_row(l, out);
                for q in 0..r {
                    out[w + q * m + l] = u[(k, q)];
                }
                out[p] = y[(k, l)];
            }
            responses.step(u, k);
        }
    }
}

/// The state responses Zᵀ_k = [A^k, S_1(k), …, S_r(k)]ᵀ (w × n, w = n + nr) of the fit of
/// B, D and x₀, and the matrices they are made of.
struct StateResponses {
    a_t: DMatrix<f64>,
    c_t: DMatrix<f64>,
    /// Per row j of A, the first column where it is not zero.
    starts: Vec<usize>,
    zt: DMatrix<f64>,
    next: DMatrix<f64>,
}

impl StateResponses {
    /// Zᵀ_0 = [I, 0, …]ᵀ for A, C and `r` inputs.
    fn new(a: &DMatrix<f64>, c: &DMatrix<f64>, r: usize) -> Self {
        let n = a.nrows();
        let w = n + n * r;
        let mut zt = DMatrix::zeros(w, n);
        zt.view_mut((0, 0), (n, n)).fill_with_identity();
        Self {
            a_t: a.transpose(),
            c_t: c.transpose(),
            starts: leading_zeros(a),
            next: DMatrix::zeros(w, n),
            zt,
        }
    }

    /// out[..w] = (Z_k)ᵀ c_l, the regressor row of output l without its D and y entries.
    #[inline(always)]
    fn output_row(&self, l: usize, out: &mut [f64]) {
        combine_columns(&self.zt, self.c_t.column(l).as_slice(), out);
    }

    /// Zᵀ_{k+1} = Zᵀ_k Aᵀ + [0, u_1(k) I, …]ᵀ: column j of Zᵀ_k Aᵀ is Σ_q a_jq (Zᵀ_k)_{:,q}, from
    /// q = `starts[j]`.
    #[inline(always)]
    fn step(&mut self, u: &DMatrix<f64>, k: usize) {
        let (n, r, w) = (self.a_t.nrows(), u.ncols(), self.zt.nrows());
        for (j, &q0) in self.starts.iter().enumerate() {
            let out = &mut self.next.as_mut_slice()[j * w..(j + 1) * w];
            let coef = &self.a_t.as_slice()[j * n + q0..(j + 1) * n];
            combine_slices(&self.zt.as_slice()[q0 * w..], w, coef, out);
            for q in 0..r {
                out[n + q * n + j] += u[(k, q)];
            }
        }
        std::mem::swap(&mut self.zt, &mut self.next);
    }
}

/// Per row of `a`, the column of its first non-zero entry (its order where the row is zero).
fn leading_zeros(a: &DMatrix<f64>) -> Vec<usize> {
    (0..a.nrows())
        .map(|j| {
            (0..a.ncols())
                .find(|&q| a[(j, q)] != 0.0)
                .unwrap_or(a.ncols())
        })
        .collect()
}

/// out[..rows] = Σ_q coef[q] · mat[:, q] (mat column-major, rows × coef.len()).
#[inline(always)]
fn combine_columns(mat: &DMatrix<f64>, coef: &[f64], out: &mut [f64]) {
    combine_slices(mat.as_slice(), mat.nrows(), coef, out);
}

/// out[..rows] = Σ_q coef[q] · mat[q·rows..(q + 1)·rows], each entry summed from 0 in order of
/// q ([`LANES_GRAM`] entries kept in registers at a time).
#[inline(always)]
fn combine_slices(mat: &[f64], rows: usize, coef: &[f64], out: &mut [f64]) {
    let out = &mut out[..rows];
    let whole = rows / LANES_GRAM * LANES_GRAM;
    for i0 in (0..whole).step_by(LANES_GRAM) {
        let mut acc = [0.0; LANES_GRAM];
        for (q, &k) in coef.iter().enumerate() {
            let col = &mat[q * rows + i0..q * rows + i0 + LANES_GRAM];
            for l in 0..LANES_GRAM {
                acc[l] += k * col[l];
            }
        }
        out[i0..i0 + LANES_GRAM].copy_from_slice(&acc);
    }
    for (i, o) in out.iter_mut().enumerate().skip(whole) {
        let mut a = 0.0;
        for (q, &k) in coef.iter().enumerate() {
            a += k * mat[q * rows + i];
        }
        *o = a;
    }
}

fn diverged(what: &str, sample: usize, a: &DMatrix<f64>) -> IdentError {
    let radius = if a.iter().all(|v| v.is_finite()) && a.nrows() > 0 {
        crate::ident::model::eigenvalues(a)
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
    } else {
        f64::NAN
    };
    IdentError::Diverged {
        what: what.into(),
        sample,
        spectral_radius: radius,
    }
}

fn positive_or_one(v: f64) -> f64 {
    if v > 0.0 {
        v
    } else {
        1.0
    }
}

/// The fallback of [`fit_input_matrices`]: R of [Φ D⁻¹ y] (columns of Φ scaled by 1/`d`) by
/// Householder QR, block by block (each block stacked under the R of the blocks before it),
/// then the minimum-norm solution of R_11 θ_s = r_12 (singular values below
/// max(rows, p)·ε·σ_max treated as zero) and θ = D⁻¹ θ_s.
fn least_squares_qr(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    d: &[f64],
) -> Result<DVector<f64>> {
    let p = d.len();
    let mut r = DMatrix::<f64>::zeros(0, p + 1);
    regressor_blocks(a, c, u, y, &mut |block| {
        let rows = r.nrows();
        let mut stacked = DMatrix::zeros(rows + block.nrows(), p + 1);
        stacked.view_mut((0, 0), (rows, p + 1)).copy_from(&r);
        let mut scaled = stacked.view_mut((rows, 0), (block.nrows(), p + 1));
        scaled.copy_from(block);
        for (k, s) in d.iter().enumerate() {
            scaled.column_mut(k).unscale_mut(*s);
        }
        r = stacked.qr().r();
        Ok(())
    })?;
    if r.nrows() < p + 1 {
        return Err(IdentError::TooFewSamples {
            what: format!("the least squares of B, D and x0 ({p} unknowns)"),
            needed: p + 1,
            got: u.nrows() * c.nrows(),
        });
    }
    let r11 = r.view((0, 0), (p, p)).into_owned();
    let r12 = r.view((0, p), (p, 1)).into_owned();
    let svd = r11.svd(true, true);
    let tol = svd.singular_values.max() * f64::EPSILON * (u.nrows() * c.nrows()).max(p) as f64;
    let th = svd
        .solve(&r12, tol)
        .map_err(|e| IdentError::InvalidSetting(format!("least squares of B, D: {e}")))?;
    Ok(DVector::from_fn(p, |k, _| th[k] / d[k]))
}

/// Free run of `ss` from the state `x0` driven by `u` (N × r): x_{k+1} = A x_k + B u_k,
/// ŷ_k = C x_k + D u_k (N × m). Errors when the sizes disagree or the run overflows
/// ([`IdentError::Diverged`]).
pub fn simulate(ss: &StateSpace, x0: &DVector<f64>, u: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_sizes(ss, x0, u)?;
    let (samples, m) = (u.nrows(), ss.c.nrows());
    let mut out = DMatrix::zeros(samples, m);
    let mut x = x0.as_slice().to_vec();
    let mut next = vec![0.0; x.len()];
    let mut yk = vec![0.0; m];
    for k in 0..samples {
        // y = C x + D u and x⁺ = A x + B u, each sum in order of the columns (as nalgebra's
        // gemv sums them: the same numbers)
        matrix_vector(&ss.c, &x, &mut yk, false);
        matrix_input(&ss.d, u, k, &mut yk);
        if yk.iter().any(|v| !v.is_finite()) {
            return Err(diverged("free run of the subspace model", k, &ss.a));
        }
        for (j, y) in yk.iter().enumerate() {
            out[(k, j)] = *y;
        }
        matrix_vector(&ss.a, &x, &mut next, false);
        matrix_input(&ss.b, u, k, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
    Ok(out)
}

/// out = M v (`add`: out += M v), the sum over M's columns in order.
#[inline(always)]
fn matrix_vector(mat: &DMatrix<f64>, v: &[f64], out: &mut [f64], add: bool) {
    let rows = mat.nrows();
    let cols = mat.as_slice().chunks_exact(rows.max(1)).take(v.len());
    if !add {
        out.fill(0.0);
    }
    for (j, (col, &vj)) in cols.zip(v).enumerate() {
        if j == 0 && !add {
            for (o, a) in out.iter_mut().zip(col) {
                *o = a * vj;
            }
        } else {
            axpy(out, vj, col);
        }
    }
}

/// out += M u_k (u_k: row `k` of `u`), the sum over M's columns in order.
#[inline(always)]
fn matrix_input(mat: &DMatrix<f64>, u: &DMatrix<f64>, k: usize, out: &mut [f64]) {
    let rows = mat.nrows();
    for (q, col) in mat
        .as_slice()
        .chunks_exact(rows.max(1))
        .enumerate()
        .take(u.ncols())
    {
        axpy(out, u[(k, q)], col);
    }
}

fn check_sizes(ss: &StateSpace, x0: &DVector<f64>, u: &DMatrix<f64>) -> Result<()> {
    let n = ss.a.nrows();
    let ok = ss.a.ncols() == n
        && ss.b.nrows() == n
        && ss.c.ncols() == n
        && ss.d.nrows() == ss.c.nrows()
        && ss.d.ncols() == ss.b.ncols()
        && x0.len() == n
        && u.ncols() == ss.b.ncols();
    if !ok {
        return Err(IdentError::DimensionMismatch(format!(
            "state space A {:?}, B {:?}, C {:?}, D {:?}, initial state of {} and inputs of {} \
             columns do not fit together",
            ss.a.shape(),
            ss.b.shape(),
            ss.c.shape(),
            ss.d.shape(),
            x0.len(),
            u.ncols()
        )));
    }
    Ok(())
}

/// The initial state that best explains `y` (N × m) given `u` (N × r) in a free run of `ss`: the
/// least-squares solution of the stacked observability matrix [C; CA; …; CA^{N−1}] against
/// y − ŷ_zero over all N samples, each output weighted by 1/σ_l (its standard deviation, 1 when
/// zero) as in [`super::initial`]; by SVD with columns equilibrated, so unobservable directions
/// get zero.
pub fn estimate_x0(ss: &StateSpace, u: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<DVector<f64>> {
    let n = ss.a.nrows();
    let zero = DVector::zeros(n);
    let free = simulate(ss, &zero, u)?;
    let (samples, m) = (u.nrows(), ss.c.nrows());
    if y.shape() != free.shape() {
        return Err(IdentError::DimensionMismatch(format!(
            "the outputs are {:?}, the model gives {:?}",
            y.shape(),
            free.shape()
        )));
    }
    if n == 0 {
        return Ok(zero);
    }
    let weights: Vec<f64> = y
        .column_iter()
        .map(|c| {
            let s = c.variance().sqrt();
            if s > 0.0 {
                1.0 / s
            } else {
                1.0
            }
        })
        .collect();
    let mut obs = DMatrix::zeros(samples * m, n);
    let mut target = DVector::zeros(samples * m);
    let mut ca = ss.c.clone();
    for k in 0..samples {
        for l in 0..m {
            obs.row_mut(k * m + l).copy_from(&(ca.row(l) * weights[l]));
            target[k * m + l] = (y[(k, l)] - free[(k, l)]) * weights[l];
        }
        ca = &ca * &ss.a;
        if ca.iter().any(|v| !v.is_finite()) {
            return Err(diverged(
                "free response C A^k of the initial state",
                k,
                &ss.a,
            ));
        }
    }
    let norms: Vec<f64> = obs
        .column_iter()
        .map(|c| if c.norm() > 0.0 { c.norm() } else { 1.0 })
        .collect();
    for (c, s) in norms.iter().enumerate() {
        obs.column_mut(c).unscale_mut(*s);
    }
    let svd = obs.svd(true, true);
    let tol = svd.singular_values.max() * f64::EPSILON * (samples * m).max(n) as f64;
    let x = svd
        .solve(&target, tol)
        .map_err(|e| IdentError::InvalidSetting(format!("initial state least squares: {e}")))?;
    Ok(DVector::from_fn(n, |p, _| x[p] / norms[p]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic uniform numbers in [−1, 1) (xorshift64*).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let v = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
            (v >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
        fn matrix(&mut self, rows: usize, cols: usize) -> DMatrix<f64> {
            DMatrix::from_fn(rows, cols, |_, _| self.next())
        }
    }

    /// A second-order SISO plant: poles 0.75 ± 0.371i, DC gain C(I − A)⁻¹B + D = 4.1.
    fn second_order() -> StateSpace {
        StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[1.5, -0.7, 1.0, 0.0]),
            b: DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
            c: DMatrix::from_row_slice(1, 2, &[0.5, 0.3]),
            d: DMatrix::from_row_slice(1, 1, &[0.1]),
        }
    }

    fn dc_gain(ss: &StateSpace) -> DMatrix<f64> {
        let n = ss.order();
        let inv = (DMatrix::identity(n, n) - &ss.a).try_inverse().unwrap();
        &ss.c * inv * &ss.b + &ss.d
    }

    fn sorted_poles(ss: &StateSpace) -> Vec<(f64, f64)> {
        let mut p: Vec<(f64, f64)> = ss.poles().iter().map(|z| (z.re, z.im)).collect();
        p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        p
    }

    #[test]
    fn a_noise_free_second_order_system_is_recovered_by_every_method() {
        let truth = second_order();
        let mut rng = Rng(7);
        let u = rng.matrix(600, 1);
        let x0 = DVector::from_vec(vec![0.8, -0.4]);
        let y = simulate(&truth, &x0, &u).unwrap();
        let dc_true = dc_gain(&truth)[(0, 0)];
        for method in SubspaceMethod::ALL {
            let dec = decompose(&u, &y, method, 6).unwrap();
            let sv = dec.singular_values();
            assert!(sv[2] < 1e-8 * sv[0], "{method}: no gap after 2: {sv:?}");
            assert_eq!(dec.max_order(), 2, "{method}");
            let (ss, x0_hat) = dec.realize_with_initial_state(2).unwrap();
            for (p, q) in sorted_poles(&ss).iter().zip(sorted_poles(&truth)) {
                assert!(
                    (p.0 - q.0).abs() < 1e-6 && (p.1 - q.1).abs() < 1e-6,
                    "{method}: pole {p:?} against {q:?}"
                );
            }
            let dc = dc_gain(&ss)[(0, 0)];
            assert!(
                (dc - dc_true).abs() < 1e-6 * dc_true.abs(),
                "{method}: DC {dc}"
            );
            assert!((ss.d[(0, 0)] - 0.1).abs() < 1e-8, "{method}: D {}", ss.d);
            let yhat = simulate(&ss, &x0_hat, &u).unwrap();
            assert!((&yhat - &y).norm() < 1e-8 * y.norm(), "{method}: free run");
            // The initial state estimated on the data alone gives the same free run.
            let x0_est = estimate_x0(&ss, &u, &y).unwrap();
            let again = simulate(&ss, &x0_est, &u).unwrap();
            assert!(
                (&again - &y).norm() < 1e-8 * y.norm(),
                "{method}: estimate_x0"
            );
        }
    }

    #[test]
    fn an_output_offset_is_fitted_as_the_columns_of_a_constant_input() {
        // y = G u + 2.5 from x₀ ≠ 0: the offset enters through a constant input column (the
        // affine term). The constant is no part of the block Hankel matrix (it would make the
        // input rows dependent); its B, D columns are fitted with the rest, and the noise-free
        // system is recovered exactly.
        let truth = second_order();
        let mut rng = Rng(11);
        let u = rng.matrix(600, 1);
        let x0 = DVector::from_vec(vec![0.8, -0.4]);
        let y = simulate(&truth, &x0, &u).unwrap().add_scalar(2.5);
        let with_one = DMatrix::from_fn(600, 2, |k, c| if c == 0 { u[(k, 0)] } else { 1.0 });
        assert!(matches!(
            decompose(&with_one, &y, SubspaceMethod::Moesp, 6),
            Err(IdentError::ConstantChannel { .. })
        ));
        for method in SubspaceMethod::ALL {
            let dec = decompose_with_offsets(&with_one, &y, method, 6, &[1]).unwrap();
            assert_eq!(dec.max_order(), 2, "{method}");
            let (ss, x0_hat) = dec.realize_with_initial_state(2).unwrap();
            assert_eq!(ss.b.ncols(), 2);
            let dc = dc_gain(&ss);
            assert!((dc[(0, 0)] - 4.1).abs() < 1e-8, "{method}: DC {dc}");
            assert!((dc[(0, 1)] - 2.5).abs() < 1e-8, "{method}: offset {dc}");
            let yhat = simulate(&ss, &x0_hat, &with_one).unwrap();
            assert!((&yhat - &y).norm() < 1e-10 * y.norm(), "{method}: free run");
        }
        // Only a constant column can be an offset.
        assert!(matches!(
            decompose_with_offsets(&with_one, &y, SubspaceMethod::Moesp, 6, &[0]),
            Err(IdentError::InvalidSetting(_))
        ));
    }

    /// A stable 4th-order system with 2 inputs and 3 outputs, and a little output noise.
    fn mimo_data(samples: usize, noise: f64) -> (StateSpace, DMatrix<f64>, DMatrix<f64>) {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.9, 0.2, 0.0, 0.0, -0.2, 0.9, 0.0, 0.0, 0.0, 0.0, 0.5, 0.1, 0.0, 0.0, 0.0, 0.3,
            ],
        );
        let truth = StateSpace {
            a,
            b: DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 0.5, 0.5, 1.0, -1.0]),
            c: DMatrix::from_row_slice(
                3,
                4,
                &[1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0],
            ),
            d: DMatrix::zeros(3, 2),
        };
        let mut rng = Rng(11);
        let u = rng.matrix(samples, 2);
        let mut y = simulate(&truth, &DVector::zeros(4), &u).unwrap();
        y += rng.matrix(samples, 3) * noise;
        (truth, u, y)
    }

    #[test]
    fn mimo_shapes_and_dc_gain() {
        let (truth, u, y) = mimo_data(3000, 1e-3);
        let dc_true = dc_gain(&truth);
        for method in SubspaceMethod::ALL {
            let dec = decompose(&u, &y, method, 8).unwrap();
            assert_eq!(dec.singular_values().len(), 24, "{method}");
            assert_eq!(dec.max_order(), 21, "{method}: (i-1)m");
            let ss = dec.realize(4).unwrap();
            assert_eq!(ss.a.shape(), (4, 4));
            assert_eq!(ss.b.shape(), (4, 2));
            assert_eq!(ss.c.shape(), (3, 4));
            assert_eq!(ss.d.shape(), (3, 2));
            let err = (dc_gain(&ss) - &dc_true).norm() / dc_true.norm();
            assert!(err < 1e-2, "{method}: DC gain error {err}");
            for order in 1..=8 {
                let ss = dec.realize(order).unwrap();
                assert_eq!(ss.order(), order);
            }
        }
    }

    /// The block Hankel Gram matrix from the shift structure is the product of the formed
    /// matrix, for several channel counts and block rows.
    #[test]
    fn the_hankel_gram_matrix_is_the_product_of_the_formed_matrix() {
        let mut rng = Rng(9);
        for (r, m, i, samples) in [(2, 3, 4, 300), (1, 1, 2, 40), (3, 1, 10, 1_000)] {
            let (u, y) = (rng.matrix(samples, r), rng.matrix(samples, m));
            let ht = block_hankel_transposed(&u, &y, i);
            let formed = ht.transpose() * &ht;
            let g = hankel_gram(&u, &y, i);
            let worst = (&g - &formed).abs().max() / formed.abs().max();
            assert!(
                worst < 1e-13,
                "r {r} m {m} i {i}: relative difference {worst:e}"
            );
        }
    }

    /// The normal matrix accumulated in the Schur basis without forming the regressor is the
    /// product of the regressor [`regressor_blocks`] forms, for oscillatory and real poles, a
    /// sample count that is no whole number of blocks or batches, and more outputs than a batch
    /// holds samples.
    #[test]
    fn the_normal_matrix_is_the_product_of_the_formed_regressor() {
        let mut rng = Rng(5);
        for (n, r, m, samples) in [(5, 2, 3, 2_500), (3, 1, 1, 37), (2, 1, 11, 300)] {
            let a = rng.matrix(n, n) * (0.9 / n as f64);
            let (c, u, y) = (
                rng.matrix(m, n),
                rng.matrix(samples, r),
                rng.matrix(samples, m),
            );
            let p = n + n * r + m * r;
            let mut formed = DMatrix::zeros(p + 1, p + 1);
            regressor_blocks(&a, &c, &u, &y, &mut |block| {
                formed += block.transpose() * block;
                Ok(())
            })
            .unwrap();
            let g = normal_matrix(&a, &c, &u, &y).unwrap();
            let scale = formed.abs().max();
            let worst = (&g - &formed).abs().max() / scale;
            assert!(
                worst < 1e-12,
                "n {n} r {r} m {m}: relative difference {worst:e}"
            );
        }
    }

    /// Φᵀ V by the adjoint recursion, all columns side by side, is the product with the formed
    /// regressor, and its one-column form is [`adjoint_gradient`]'s.
    #[test]
    fn the_adjoint_products_are_the_formed_regressor_times_the_columns() {
        let mut rng = Rng(9);
        for (n, r, m, samples, q) in [(4, 2, 3, 1_300, 5), (2, 1, 1, 40, 1), (3, 3, 2, 200, 9)] {
            let a = rng.matrix(n, n) * (0.9 / n as f64);
            let (c, u) = (rng.matrix(m, n), rng.matrix(samples, r));
            let y = DMatrix::zeros(samples, m);
            let v = rng.matrix(samples * m, q);
            let p = n + n * r + m * r;
            let mut phi = DMatrix::zeros(0, p);
            regressor_blocks(&a, &c, &u, &y, &mut |block| {
                let rows = phi.nrows();
                phi = phi.clone().insert_rows(rows, block.nrows(), 0.0);
                phi.rows_mut(rows, block.nrows())
                    .copy_from(&block.columns(0, p));
                Ok(())
            })
            .unwrap();
            let formed = phi.tr_mul(&v);
            let got = adjoint_products(&a, &c, &u, &v);
            let worst = (&got - &formed).abs().max() / formed.abs().max();
            assert!(
                worst < 1e-12,
                "n {n} r {r} m {m}: relative difference {worst:e}"
            );
            let residual = DMatrix::from_fn(samples, m, |k, l| v[(k * m + l, 0)]);
            let one = adjoint_gradient(&a, &c, &u, &residual);
            let worst = (&one - got.column(0)).abs().max() / one.abs().max();
            assert!(worst < 1e-12, "one column: relative difference {worst:e}");
        }
    }

    #[test]
    fn another_method_on_the_same_factor_is_the_same_as_decomposing_again() {
        let (_, u, y) = mimo_data(800, 1e-2);
        let moesp = decompose(&u, &y, SubspaceMethod::Moesp, 5).unwrap();
        for method in SubspaceMethod::ALL {
            let direct = decompose(&u, &y, method, 5).unwrap();
            let reused = moesp.with_method(method).unwrap();
            assert_eq!(reused.method(), method);
            assert_eq!(direct.singular_values(), reused.singular_values());
        }
    }

    #[test]
    fn bad_data_and_settings_are_errors_not_panics() {
        let (_, u, y) = mimo_data(300, 1e-2);
        let moesp = SubspaceMethod::Moesp;
        for i in [0, 1] {
            assert!(matches!(
                decompose(&u, &y, moesp, i),
                Err(IdentError::InvalidSetting(_))
            ));
        }
        assert!(matches!(
            decompose(&u, &y, moesp, 40),
            Err(IdentError::TooFewSamples { .. })
        ));
        let mut bad = y.clone();
        bad[(17, 1)] = f64::NAN;
        assert!(matches!(
            decompose(&u, &bad, moesp, 5),
            Err(IdentError::NonFinite { ref channel, sample: 17, .. }) if channel == "y2"
        ));
        let mut constant = u.clone();
        constant.column_mut(1).fill(0.0);
        assert!(matches!(
            decompose(&constant, &y, moesp, 5),
            Err(IdentError::ConstantChannel { .. })
        ));
        // A duplicated input: never persistently exciting.
        let mut dup = u.clone();
        let first = u.column(0).into_owned();
        dup.column_mut(1).copy_from(&first);
        assert!(matches!(
            decompose(&dup, &y, moesp, 5),
            Err(IdentError::RankDeficient { .. })
        ));
        assert!(matches!(
            decompose(&u, &y.rows(0, 299).into_owned(), moesp, 5),
            Err(IdentError::DimensionMismatch(_))
        ));
        let dec = decompose(&u, &y, moesp, 5).unwrap();
        assert!(matches!(dec.realize(0), Err(IdentError::InvalidSetting(_))));
        let too_many = dec.max_order() + 1;
        assert!(matches!(
            dec.realize(too_many),
            Err(IdentError::InvalidSetting(_))
        ));
        let ss = dec.realize(4).unwrap();
        assert!(matches!(
            simulate(&ss, &DVector::zeros(3), &u),
            Err(IdentError::DimensionMismatch(_))
        ));
    }

    #[test]
    fn an_unidentifiable_initial_state_and_input_split_fall_back_to_the_minimum_norm_fit() {
        // Two identical modes seen through C = [1 1]: only x0_1 + x0_2 and b_1 + b_2 matter,
        // so the normal equations are singular and the QR fallback must still fit the data.
        let a = DMatrix::from_row_slice(2, 2, &[0.6, 0.0, 0.0, 0.6]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        let truth = StateSpace {
            a: a.clone(),
            b: DMatrix::from_row_slice(2, 1, &[0.7, 0.3]),
            c: c.clone(),
            d: DMatrix::from_row_slice(1, 1, &[0.2]),
        };
        let u = Rng(3).matrix(300, 1);
        let y = simulate(&truth, &DVector::from_vec(vec![1.0, 0.5]), &u).unwrap();
        let (b, d, x0) = fit_input_matrices(&a, &c, &u, &y).unwrap();
        assert!(
            (b.sum() - 1.0).abs() < 1e-9 && (b[0] - b[1]).abs() < 1e-9,
            "B {b}"
        );
        assert!(
            (x0.sum() - 1.5).abs() < 1e-9 && (x0[0] - x0[1]).abs() < 1e-9,
            "x0 {x0}"
        );
        assert!((d[(0, 0)] - 0.2).abs() < 1e-9, "D {d}");
    }

    #[test]
    fn method_names_round_trip() {
        for method in SubspaceMethod::ALL {
            assert_eq!(method.as_str().parse::<SubspaceMethod>().unwrap(), method);
            let json = serde_json::to_string(&method).unwrap();
            assert_eq!(json, format!("\"{}\"", method.as_str()));
            assert_eq!(
                serde_json::from_str::<SubspaceMethod>(&json).unwrap(),
                method
            );
        }
        assert_eq!(
            " MOESP ".parse::<SubspaceMethod>().unwrap(),
            SubspaceMethod::Moesp
        );
        assert!("okid".parse::<SubspaceMethod>().is_err());
    }
}
