//! Quality measures of a prediction, per output channel.
//!
//! - VAF (eq. 44), in percent: 100 · (1 − var(y − ŷ)/var(y)). Insensitive to a constant offset.
//! - fit %: 100 · (1 − ‖y − ŷ‖ / ‖y − ȳ‖) (NRMSE fit, as MATLAB's `compare`); 100 is perfect,
//!   0 is no better than the mean, negative is worse.
//! - RMSE: sqrt(mean((y − ŷ)²)) in the channel's unit.
//! - DaISy relative error, in percent: 100 · sqrt(Σ(y − ŷ)² / Σ y²) (Favoreel et al. 1998; the
//!   data are expected mean-removed); the set's figure is the mean over outputs.
//! - bias: mean(y − ŷ) in the channel's unit, the constant part of the error that VAF does not
//!   see (RMSE² = bias² + var(y − ŷ)); [`OutputMetrics::offset_share`] is bias²/RMSE².

use serde::{Deserialize, Serialize};

use super::error::{IdentError, Result};

/// Metrics of one output channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputMetrics {
    /// Output channel name.
    pub name: String,
    /// Variance accounted for, percent (eq. 44).
    pub vaf_pct: f64,
    /// NRMSE fit, percent.
    pub fit_pct: f64,
    /// Root-mean-square error, channel unit.
    pub rmse: f64,
    /// DaISy relative error, percent.
    pub rel_err_pct: f64,
    /// Mean error mean(y − ŷ), channel unit (0 in files written before it was recorded).
    #[serde(default)]
    pub bias: f64,
    /// Number of samples compared.
    pub samples: usize,
}

/// The offset share ([`OutputMetrics::offset_share`]) from which `identify` and `validate`
/// note that a prediction is offset: a constant is at least half of its RMS error.
pub const OFFSET_NOTE_SHARE: f64 = 0.25;

/// bias²/RMSE², at most 1; 0 when the RMSE is 0.
pub fn offset_share(bias: f64, rmse: f64) -> f64 {
    if rmse > 0.0 {
        (bias / rmse).powi(2).min(1.0)
    } else {
        0.0
    }
}

impl OutputMetrics {
    /// bias²/RMSE²: the share of the mean-square error that is a constant offset (0 for an
    /// exact prediction).
    pub fn offset_share(&self) -> f64 {
        offset_share(self.bias, self.rmse)
    }

    /// A note when at least [`OFFSET_NOTE_SHARE`] of the mean-square error is a constant
    /// offset (VAF, which ignores it, then reads much better than fit and RMSE).
    pub fn offset_note(&self, what: &str) -> Option<String> {
        let share = self.offset_share();
        (share >= OFFSET_NOTE_SHARE).then(|| {
            format!(
                "{}: the {what} is offset: its mean error (data − model) is {:.4e}, {:.0} % of \
                 its mean-square error (VAF ignores a constant offset, fit and RMSE do not): a \
                 drift or an operating point the inputs do not explain",
                self.name,
                self.bias,
                100.0 * share
            )
        })
    }
}

/// VAF in percent (eq. 44). Errors when `y` is constant (VAF undefined).
pub fn vaf_pct(y: &[f64], yhat: &[f64], name: &str) -> Result<f64> {
    let vy = variance(y);
    if vy.is_nan() || vy <= 0.0 {
        return Err(constant(name, y));
    }
    let e: Vec<f64> = y.iter().zip(yhat).map(|(a, b)| a - b).collect();
    Ok(100.0 * (1.0 - variance(&e) / vy))
}

/// All metrics of one output. `y` and `yhat` have the same length (≥ 2).
pub fn output_metrics(y: &[f64], yhat: &[f64], name: &str) -> Result<OutputMetrics> {
    if y.len() != yhat.len() || y.len() < 2 {
        return Err(IdentError::DimensionMismatch(format!(
            "metrics of `{name}` need two equally long series of at least 2 samples ({} vs {})",
            y.len(),
            yhat.len()
        )));
    }
    if let Some(k) = yhat.iter().position(|v| !v.is_finite()) {
        return Err(IdentError::NonFinite {
            channel: format!("prediction of {name} (the model diverged)"),
            sample: k,
            value: format!("{}", yhat[k]),
        });
    }
    let n = y.len() as f64;
    // Each sum in sample order, as separate passes would add them, but in two passes
    // (the independent sums side by side) and without a copy of the errors.
    let (mut sy, mut se, mut sse, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for (a, b) in y.iter().zip(yhat) {
        let e = a - b;
        sy += a;
        se += e;
        sse += e * e;
        syy += a * a;
    }
    let (mean, mean_e) = (sy / n, se / n);
    let (mut sst, mut sse_c) = (0.0, 0.0);
    for (a, b) in y.iter().zip(yhat) {
        let e = a - b;
        sst += (a - mean) * (a - mean);
        sse_c += (e - mean_e) * (e - mean_e);
    }
    let bias = mean_e;
    if sst.is_nan() || sst <= 0.0 {
        return Err(constant(name, y));
    }
    // vaf_pct's figure: 100 (1 − var(e) / var(y)).
    let vaf = 100.0 * (1.0 - (sse_c / n) / (sst / n));
    Ok(OutputMetrics {
        name: name.to_string(),
        vaf_pct: vaf,
        fit_pct: 100.0 * (1.0 - (sse / sst).sqrt()),
        rmse: (sse / n).sqrt(),
        rel_err_pct: if syy > 0.0 {
            100.0 * (sse / syy).sqrt()
        } else {
            f64::NAN
        },
        bias,
        samples: y.len(),
    })
}

/// DaISy relative error of a set: mean over outputs of [`OutputMetrics::rel_err_pct`].
pub fn daisy_error_pct(metrics: &[OutputMetrics]) -> f64 {
    metrics.iter().map(|m| m.rel_err_pct).sum::<f64>() / metrics.len().max(1) as f64
}

fn variance(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.is_empty() {
        return 0.0;
    }
    let m = x.iter().sum::<f64>() / n;
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n
}

fn constant(name: &str, y: &[f64]) -> IdentError {
    IdentError::ConstantChannel {
        channel: name.to_string(),
        value: y.first().copied().unwrap_or(f64::NAN),
        context: "the data compared".into(),
        why: "VAF and fit are undefined for a signal with zero variance".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_mean_predictions() {
        let y = [1.0, 2.0, 4.0, 3.0];
        let m = output_metrics(&y, &y, "y").unwrap();
        assert!((m.vaf_pct - 100.0).abs() < 1e-12 && (m.fit_pct - 100.0).abs() < 1e-12);
        let mean = [2.5; 4];
        let m = output_metrics(&y, &mean, "y").unwrap();
        assert!(m.fit_pct.abs() < 1e-12 && m.vaf_pct.abs() < 1e-12);
        assert!(output_metrics(&[1.0, 1.0], &[1.0, 1.0], "c").is_err());
    }

    #[test]
    fn a_constant_offset_is_the_bias_and_vaf_does_not_see_it() {
        let y = [1.0, 2.0, 4.0, 3.0];
        let low = y.map(|v| v - 0.5);
        let m = output_metrics(&y, &low, "y").unwrap();
        assert!((m.bias - 0.5).abs() < 1e-12 && (m.vaf_pct - 100.0).abs() < 1e-12);
        assert!(m.fit_pct < 100.0 && (m.offset_share() - 1.0).abs() < 1e-12);
        assert!(m
            .offset_note("free run")
            .is_some_and(|n| n.contains("5.0000e-1")));
        // A zero-mean error: no offset, no note.
        let wiggle = [1.1, 1.9, 4.1, 2.9];
        let m = output_metrics(&y, &wiggle, "y").unwrap();
        assert!(m.bias.abs() < 1e-12 && m.offset_note("free run").is_none());
        // Half of the RMS error a constant: the share is a quarter, the threshold.
        let mixed = [0.5, 1.5, 4.0, 3.0];
        let m = output_metrics(&y, &mixed, "y").unwrap();
        assert!((m.offset_share() - 0.5).abs() < 1e-12 && m.offset_note("run").is_some());
    }
}
