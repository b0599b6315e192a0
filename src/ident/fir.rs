//! Finite impulse response by kernel-regularised least squares (beyond the paper): the first L
//! Markov parameters h_0 … h_{L−1} (y_k = Σ_i h_i u_{k−i}) are estimated directly, with the
//! tuned/correlated ("TC") prior of Chen, Ohlsson and Ljung (*On the estimation of transfer
//! functions, regularizations and Gaussian processes — revisited*, Automatica 48, 2012):
//! cov(h_i, h_j) = c · λ^max(i,j), a smooth response decaying at the rate λ. The hyperparameters
//! c and λ are chosen per output by the marginal likelihood of the training data (empirical
//! Bayes), so nothing is tuned by hand or on held-out data; the noise variance is that of the
//! unregularised least-squares fit. MATLAB's `impulseest` estimates pulse responses the same
//! way.
//!
//! A closed attitude loop is the case it is made for: the response of the attitude to its
//! setpoint is stable, smooth and dies out within a second or two, and the model is the
//! response itself, with no order to choose and no pole that can leave the unit circle. Its
//! state-space form ([`state_space`]) is a shift register of the past L − 1 inputs of every
//! input (order r · (L − 1)), with every eigenvalue at 0: the free run never diverges.
//!
//! Inputs and outputs are scaled to unit standard deviation for the fit (one kernel serves
//! all inputs of an output) and the taps scaled back. The regression uses the rows that have L
//! real past inputs (k ≥ L − 1).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::error::{IdentError, Result};
use super::model::StateSpace;

/// Decay rates λ of the TC kernel tried by the marginal likelihood.
const DECAYS: [f64; 12] = [
    0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.93, 0.95, 0.97, 0.98, 0.99, 0.995,
];

/// Scales c tried per decay: 10^−6 … 10^3 in quarter decades (on unit-variance data).
fn scales() -> impl Iterator<Item = f64> {
    (-24..=12).map(|k| 10f64.powf(f64::from(k) / 4.0))
}

/// The estimated pulse response of every output: `taps[k]` is h_k (m × r), k = 0 … L − 1, and
/// per output the chosen decay λ and scale c.
#[derive(Debug, Clone)]
pub struct Fir {
    /// h_0 … h_{L−1}, each m × r.
    pub taps: Vec<DMatrix<f64>>,
    /// Per output: the TC kernel's decay λ and scale c (on unit-variance data).
    pub hyperparameters: Vec<(f64, f64)>,
}

/// The best kernel of one output so far: (negative log marginal likelihood, λ, c, θ).
type Candidate = (f64, f64, f64, DVector<f64>);

/// Estimate `taps` Markov parameters of the system from `u` (N × r) to `y` (N × m).
pub fn estimate(u: &DMatrix<f64>, y: &DMatrix<f64>, taps: usize) -> Result<Fir> {
    let (n, r, m) = (u.nrows(), u.ncols(), y.ncols());
    if taps < 2 {
        return Err(IdentError::InvalidSetting(format!(
            "an impulse response needs at least 2 taps (got {taps})"
        )));
    }
    let p = r * taps;
    let rows = n.saturating_sub(taps - 1);
    if rows < 2 * p {
        return Err(IdentError::TooFewSamples {
            what: format!("an impulse response of {taps} taps from {r} input(s)"),
            needed: 2 * p + taps - 1,
            got: n,
        });
    }
    let std = |c: nalgebra::DVectorView<f64>| {
        let mean = c.mean();
        let v = c.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / c.len() as f64;
        if v > 0.0 && v.is_finite() {
            v.sqrt()
        } else {
            1.0
        }
    };
    let su: Vec<f64> = (0..r).map(|i| std(u.column(i))).collect();
    let sy: Vec<f64> = (0..m).map(|j| std(y.column(j))).collect();
    // Regressor row k − (L − 1): u_i(k − l) / su_i at column i·L + l.
    let phi = DMatrix::from_fn(rows, p, |row, col| {
        let (i, l) = (col / taps, col % taps);
        u[(row + taps - 1 - l, i)] / su[i]
    });
    let gram = phi.transpose() * &phi;
    let targets = DMatrix::from_fn(rows, m, |row, j| y[(row + taps - 1, j)] / sy[j]);
    let cross = phi.transpose() * &targets;
    // Noise variance per output from the unregularised fit (a whisker of ridge keeps it
    // solvable when an input is nearly collinear with its own past).
    let ridge = 1e-10 * gram.trace() / p as f64;
    let mut g = gram.clone();
    for d in 0..p {
        g[(d, d)] += ridge;
    }
    let chol = g.cholesky().ok_or_else(|| IdentError::RankDeficient {
        what: "the impulse-response regression".into(),
        rcond: 0.0,
        limit: 1e-10,
        unknowns: p,
    })?;
    let ls = chol.solve(&cross);
    let dof = (rows - p) as f64;
    let noise: Vec<f64> = (0..m)
        .map(|j| {
            let yy = targets.column(j).norm_squared();
            let fit = cross.column(j).dot(&ls.column(j));
            ((yy - fit) / dof)
                .max(1e-12 * yy / rows as f64)
                .max(f64::MIN_POSITIVE)
        })
        .collect();
    let yy: Vec<f64> = (0..m).map(|j| targets.column(j).norm_squared()).collect();
    let mut best: Vec<Option<Candidate>> = vec![None; m];
    for &decay in &DECAYS {
        // K0 = blockdiag over inputs of λ^max(i,j); F = K0^{1/2} so that K = c·F·Fᵀ.
        let k0 = DMatrix::from_fn(taps, taps, |i, j| decay.powi(i.max(j) as i32));
        let eig = SymmetricEigen::new(k0);
        let half = DMatrix::from_fn(taps, taps, |i, j| {
            eig.eigenvectors[(i, j)] * eig.eigenvalues[j].max(0.0).sqrt()
        });
        let mut f = DMatrix::zeros(p, p);
        for i in 0..r {
            f.view_mut((i * taps, i * taps), (taps, taps))
                .copy_from(&half);
        }
        let w = f.transpose() * &gram * &f;
        let w = (&w + w.transpose()) * 0.5;
        let we = SymmetricEigen::new(w);
        let q = &we.eigenvectors;
        let z = q.transpose() * f.transpose() * &cross;
        for j in 0..m {
            let s2 = noise[j];
            for c in scales() {
                let mut logdet = 0.0;
                let mut fitted = 0.0;
                for (k, &l) in we.eigenvalues.iter().enumerate() {
                    let l = l.max(0.0);
                    logdet += (1.0 + c * l / s2).ln();
                    fitted += c * z[(k, j)].powi(2) / (s2 + c * l);
                }
                let nll = rows as f64 * s2.ln() + logdet + (yy[j] - fitted) / s2;
                if best[j].as_ref().is_none_or(|b| nll < b.0) {
                    let gain = DVector::from_fn(p, |k, _| {
                        c * z[(k, j)] / (s2 + c * we.eigenvalues[k].max(0.0))
                    });
                    best[j] = Some((nll, decay, c, &f * (q * gain)));
                }
            }
        }
    }
    let mut out = vec![DMatrix::zeros(m, r); taps];
    let mut hyperparameters = Vec::with_capacity(m);
    for (j, b) in best.into_iter().enumerate() {
        let (_, decay, c, theta) = b.ok_or_else(|| {
            IdentError::InvalidSetting("no impulse-response hyperparameters fitted".into())
        })?;
        if theta.iter().any(|v| !v.is_finite()) {
            return Err(IdentError::InvalidSetting(
                "the impulse-response estimate is not finite; check the data for huge values"
                    .into(),
            ));
        }
        for (l, h) in out.iter_mut().enumerate() {
            for i in 0..r {
                h[(j, i)] = theta[i * taps + l] * sy[j] / su[i];
            }
        }
        hyperparameters.push((decay, c));
    }
    Ok(Fir {
        taps: out,
        hyperparameters,
    })
}

/// The state-space form of a pulse response h_0 … h_{L−1} (each m × r, L ≥ 2): per input a
/// shift register of its last L − 1 values, x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k with
/// D = h_0 and C's block of input i holding h_1 … h_{L−1}. Order r · (L − 1).
pub fn state_space(taps: &[DMatrix<f64>]) -> Result<StateSpace> {
    let Some(h0) = taps.first().filter(|_| taps.len() >= 2) else {
        return Err(IdentError::InvalidSetting(
            "an impulse response needs at least 2 taps".into(),
        ));
    };
    let (m, r) = h0.shape();
    let lag = taps.len() - 1;
    let n = r * lag;
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, r);
    let mut c = DMatrix::zeros(m, n);
    for i in 0..r {
        let at = i * lag;
        b[(at, i)] = 1.0;
        for l in 1..lag {
            a[(at + l, at + l - 1)] = 1.0;
        }
        for (l, h) in taps.iter().skip(1).enumerate() {
            for j in 0..m {
                c[(j, at + l)] = h[(j, i)];
            }
        }
    }
    Ok(StateSpace {
        a,
        b,
        c,
        d: h0.clone(),
    })
}

/// The state of [`state_space`] after the inputs `u` held for at least L − 1 samples.
pub fn steady_state(taps: &[DMatrix<f64>], u: &[f64]) -> Vec<f64> {
    let lag = taps.len().saturating_sub(1);
    u.iter()
        .flat_map(|&v| std::iter::repeat_n(v, lag))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
    }

    /// A second-order lag with a one-sample delay, driven by a random staircase, plus output
    /// noise.
    fn lag_data(n: usize, noise_level: f64) -> (DMatrix<f64>, DMatrix<f64>, Vec<f64>) {
        let mut seed = 3u64;
        let mut u = DMatrix::zeros(n, 1);
        let mut y = DMatrix::zeros(n, 1);
        let mut level = 0.0;
        for k in 0..n {
            if k % 5 == 0 {
                level = noise(&mut seed);
            }
            u[(k, 0)] = level;
        }
        // y_k = 0.5 y_{k−1} … as a pulse response: h_k for k = 1.. of (1 − 0.6)² k 0.6^(k−1).
        let h: Vec<f64> = (0..60)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    0.16 * k as f64 * 0.6f64.powi(k - 1)
                }
            })
            .collect();
        for k in 0..n {
            let mut v = 0.0;
            for (l, hl) in h.iter().enumerate().take(k + 1) {
                v += hl * u[(k - l, 0)];
            }
            y[(k, 0)] = v + noise_level * noise(&mut seed);
        }
        (u, y, h)
    }

    #[test]
    fn the_pulse_response_of_a_lag_is_recovered_and_regularised() {
        let (u, y, h) = lag_data(2000, 0.05);
        let fir = estimate(&u, &y, 30).unwrap();
        let err: f64 = (0..30).map(|k| (fir.taps[k][(0, 0)] - h[k]).powi(2)).sum();
        let size: f64 = h.iter().take(30).map(|v| v * v).sum();
        assert!(err / size < 0.01, "relative error {}", err / size);
        // The tail of a fast lag is shrunk toward zero, far below its unregularised noise.
        let tail: f64 = (20..30).map(|k| fir.taps[k][(0, 0)].abs()).sum();
        assert!(tail < 0.01, "tail {tail}");
        let (decay, _) = fir.hyperparameters[0];
        assert!(decay < 0.95, "decay {decay}");
    }

    #[test]
    fn the_state_space_form_simulates_the_convolution() {
        let (u, y, _) = lag_data(400, 0.0);
        let fir = estimate(&u, &y, 12).unwrap();
        let ss = state_space(&fir.taps).unwrap();
        assert_eq!(ss.a.nrows(), 11);
        let mut x = DVector::zeros(11);
        for k in 0..u.nrows() {
            let uk = u.row(k).transpose();
            let sim = (&ss.c * &x + &ss.d * &uk)[0];
            let conv: f64 = (0..12.min(k + 1))
                .map(|l| fir.taps[l][(0, 0)] * u[(k - l, 0)])
                .sum();
            assert!((sim - conv).abs() < 1e-12, "{k}: {sim} vs {conv}");
            x = &ss.a * &x + &ss.b * &uk;
        }
    }

    #[test]
    fn too_few_samples_and_too_few_taps_are_clear_errors() {
        let (u, y, _) = lag_data(50, 0.01);
        let e = estimate(&u, &y, 40).unwrap_err();
        assert!(e.to_string().contains("40 taps"), "{e}");
        let e = estimate(&u, &y, 1).unwrap_err();
        assert!(e.to_string().contains("at least 2 taps"), "{e}");
    }
}
