//! The data-quality gauge of a flight in progress: per excited axis, the running coherence from
//! setpoint to attitude over the plan's band, from the samples recorded so far.
//!
//! [`reading`] is a pure function of the two series (uniformly sampled), cheap enough to run
//! once a second on a whole flight's samples (one Welch estimate of a few thousand samples), and
//! never on the setpoint stream's thread.

use serde::Serialize;

use super::analysis::GOOD_COHERENCE;
use super::figures::coherent_band;
use super::spectra::{welch, WelchSettings};

/// What the gauge shows for one axis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaugeReading {
    /// Axis name, e.g. `roll`.
    pub axis: String,
    /// Seconds of excitation the reading is based on.
    pub seconds: f64,
    /// Fraction (0..1, on log frequency) of the plan's band where γ² ≥ 0.6 so far.
    pub band_fraction: f64,
    /// Longest run of frequencies with γ² ≥ 0.6, Hz.
    pub coherent_band_hz: Option<(f64, f64)>,
    /// Mean γ² over the plan's band.
    pub mean_coherence: f64,
}

impl GaugeReading {
    /// Short form for a progress line: `roll γ² 0.2–3.1 Hz (64 %)`.
    pub fn short(&self) -> String {
        match self.coherent_band_hz {
            Some((a, b)) => format!(
                "{} γ² {:.2}–{:.1} Hz ({:.0} %)",
                self.axis,
                a,
                b,
                100.0 * self.band_fraction
            ),
            None => format!("{} γ² —", self.axis),
        }
    }
}

/// The gauge for one axis from the setpoint `cmd` and the response `meas` sampled at `fs` Hz
/// over the plan's band `band_hz`. Windows of 2.5 periods of the band's lowest frequency (at
/// least 32 samples, at most half the data), half overlapped. `None` before there are two
/// windows of data or when the data are not finite.
pub fn reading(
    axis: &str,
    cmd: &[f64],
    meas: &[f64],
    fs: f64,
    band_hz: (f64, f64),
) -> Option<GaugeReading> {
    let n = cmd.len().min(meas.len());
    let want = ((2.5 * fs / band_hz.0.max(1e-3)).ceil() as usize).max(32);
    let l = want.min(n / 2);
    if l < 32 {
        return None;
    }
    let s = welch(&cmd[..n], &meas[..n], fs, &WelchSettings::half_overlap(l)).ok()?;
    let g = s.coherence();
    let in_band: Vec<usize> = (1..g.len())
        .filter(|&k| (band_hz.0..=band_hz.1).contains(&s.freq_hz[k]))
        .collect();
    if in_band.is_empty() {
        return None;
    }
    // Bins are uniform in f; weight each by its share of log f (≈ df/f).
    let w = |k: usize| 1.0 / s.freq_hz[k];
    let total: f64 = in_band.iter().map(|&k| w(k)).sum();
    let good_w: f64 = in_band
        .iter()
        .filter(|&&k| g[k] >= GOOD_COHERENCE)
        .map(|&k| w(k))
        .sum();
    Some(GaugeReading {
        axis: axis.to_string(),
        seconds: n as f64 / fs,
        band_fraction: good_w / total,
        // Without the 0 Hz bin: each segment's mean is removed, so its coherence means nothing.
        coherent_band_hz: coherent_band(&s.freq_hz[1..], &g[1..], GOOD_COHERENCE),
        mean_coherence: in_band.iter().map(|&k| g[k]).sum::<f64>() / in_band.len() as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coherent_sweep_reads_high_and_noise_low() {
        let fs = 50.0;
        let n = 2000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / fs).collect();
        let chirp: Vec<f64> = t
            .iter()
            .map(|t| (2.0 * std::f64::consts::PI * (0.2 * t + 0.06 * t * t)).sin())
            .collect();
        let y: Vec<f64> = chirp.iter().map(|v| 0.8 * v).collect();
        let r = reading("roll", &chirp, &y, fs, (0.2, 5.0)).unwrap();
        assert!(r.band_fraction > 0.8, "{r:?}");
        let mut s = 7u64;
        let noise: Vec<f64> = (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
                (s >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect();
        let r = reading("roll", &chirp, &noise, fs, (0.2, 5.0)).unwrap();
        assert!(r.band_fraction < 0.2, "{r:?}");
        assert!(reading("roll", &chirp[..40], &y[..40], fs, (0.2, 5.0)).is_none());
    }
}
