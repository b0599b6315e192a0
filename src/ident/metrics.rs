//! Quality measures of a prediction, per output channel.
//!
//! - VAF (eq. 44), in percent: 100 · (1 − var(y − ŷ)/var(y)). Insensitive to a constant offset.
//! - fit %: 100 · (1 − ‖y − ŷ‖ / ‖y − ȳ‖) (NRMSE fit, as MATLAB's `compare`); 100 is perfect,
//!   0 is no better than the mean, negative is worse.
//! - RMSE: sqrt(mean((y − ŷ)²)) in the channel's unit.
//! - DaISy relative error, in percent: 100 · sqrt(Σ(y − ŷ)² / Σ y²) (Favoreel et al. 1998; the
//!   data are expected mean-removed); the set's figure is the mean over outputs.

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
    /// Number of samples compared.
    pub samples: usize,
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
    let mean = y.iter().sum::<f64>() / n;
    let sse: f64 = y.iter().zip(yhat).map(|(a, b)| (a - b) * (a - b)).sum();
    let sst: f64 = y.iter().map(|a| (a - mean) * (a - mean)).sum();
    let syy: f64 = y.iter().map(|a| a * a).sum();
    if sst.is_nan() || sst <= 0.0 {
        return Err(constant(name, y));
    }
    Ok(OutputMetrics {
        name: name.to_string(),
        vaf_pct: vaf_pct(y, yhat, name)?,
        fit_pct: 100.0 * (1.0 - (sse / sst).sqrt()),
        rmse: (sse / n).sqrt(),
        rel_err_pct: if syy > 0.0 {
            100.0 * (sse / syy).sqrt()
        } else {
            f64::NAN
        },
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
}
