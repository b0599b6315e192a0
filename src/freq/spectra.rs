//! Spectral estimates of measured data: Welch-averaged auto and cross spectra, the H1 frequency
//! response and the coherence, CIFER-style composite windows, and the excited lines of a
//! periodic (multisine) input.
//!
//! Conventions (those of `scipy.signal.csd`/`welch`/`coherence`, which `scripts/checks/
//! freq_scipy.py` checks to numerical precision): segments of `L` samples start every
//! `L − overlap` samples (the last partial segment is dropped); each segment has its mean
//! removed and is multiplied by the periodic Hann window w[n] = ½ − ½cos(2πn/L); its real FFT
//! X_k gives the one-sided density
//!
//! $$G_{xy}(f_k) = \frac{c_k}{f_s \sum w^2}\,\overline{X_k}\,Y_k,$$
//!
//! with c_k = 2 except at 0 Hz and (L even) at the Nyquist frequency, averaged over segments.
//! Units: G_xx in unit²/Hz. The H1 estimate is H = G_xy / G_xx (output over input) and the
//! coherence γ² = |G_xy|² / (G_xx G_yy) ∈ [0, 1].

use realfft::num_complex::Complex64;
use realfft::RealFftPlanner;

use super::error::FreqError;

/// Settings of one Welch estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WelchSettings {
    /// Samples per segment L (≥ 8).
    pub segment_len: usize,
    /// Samples shared by consecutive segments (< L).
    pub overlap: usize,
}

impl WelchSettings {
    /// Segments of `segment_len` samples with half of them shared (scipy's default overlap).
    pub fn half_overlap(segment_len: usize) -> Self {
        Self {
            segment_len,
            overlap: segment_len / 2,
        }
    }
}

/// Welch auto and cross spectra of an input x and an output y on the FFT bins 0..=L/2.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossSpectra {
    /// Bin frequencies k·f_s/L, Hz.
    pub freq_hz: Vec<f64>,
    /// G_xx, input unit²/Hz.
    pub gxx: Vec<f64>,
    /// G_yy, output unit²/Hz.
    pub gyy: Vec<f64>,
    /// G_xy = mean of conj(X)·Y (scaled as G_xx).
    pub gxy: Vec<Complex64>,
    /// Segments averaged.
    pub segments: usize,
    /// Samples per segment.
    pub segment_len: usize,
}

impl CrossSpectra {
    /// H1 = G_xy / G_xx per bin (NaN where the input has no power).
    pub fn h1(&self) -> Vec<Complex64> {
        self.gxy
            .iter()
            .zip(&self.gxx)
            .map(|(g, x)| {
                if *x > 0.0 {
                    g / x
                } else {
                    Complex64::new(f64::NAN, f64::NAN)
                }
            })
            .collect()
    }

    /// Coherence γ² = |G_xy|²/(G_xx G_yy) per bin (0 where either has no power).
    pub fn coherence(&self) -> Vec<f64> {
        (0..self.gxy.len())
            .map(|k| coherence_of(self.gxx[k], self.gyy[k], self.gxy[k]))
            .collect()
    }
}

/// γ² from the three spectra, 0 when either auto spectrum is zero.
pub fn coherence_of(gxx: f64, gyy: f64, gxy: Complex64) -> f64 {
    let d = gxx * gyy;
    if d > 0.0 {
        (gxy.norm_sqr() / d).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Refuse non-finite samples, naming the channel and the sample.
pub fn check_finite(channel: &str, x: &[f64]) -> Result<(), FreqError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(sample) => Err(FreqError::NonFinite {
            channel: channel.to_string(),
            sample,
        }),
        None => Ok(()),
    }
}

fn check_settings(n: usize, fs: f64, s: &WelchSettings) -> Result<(), FreqError> {
    if !(fs.is_finite() && fs > 0.0) {
        return Err(FreqError::BadSetting {
            name: "sample rate",
            value: fs,
            reason: "must be a positive number of Hz",
        });
    }
    if s.segment_len < 8 {
        return Err(FreqError::BadSetting {
            name: "segment length",
            value: s.segment_len as f64,
            reason: "a Welch segment needs at least 8 samples",
        });
    }
    if s.overlap >= s.segment_len {
        return Err(FreqError::BadSetting {
            name: "overlap",
            value: s.overlap as f64,
            reason: "must be fewer samples than the segment length",
        });
    }
    if n < s.segment_len {
        return Err(FreqError::TooFewSamples {
            what: format!("a Welch segment of {} samples", s.segment_len),
            need: s.segment_len,
            got: n,
        });
    }
    Ok(())
}

/// The periodic Hann window of `len` samples (scipy `get_window('hann', len)`).
pub fn hann(len: usize) -> Vec<f64> {
    (0..len)
        .map(|n| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * n as f64 / len as f64).cos())
        .collect()
}

/// Welch auto and cross spectra of `x` (input) and `y` (output) sampled at `fs` Hz.
pub fn welch(x: &[f64], y: &[f64], fs: f64, s: &WelchSettings) -> Result<CrossSpectra, FreqError> {
    if x.len() != y.len() {
        return Err(FreqError::LengthMismatch {
            a: "input".into(),
            a_len: x.len(),
            b: "output".into(),
            b_len: y.len(),
        });
    }
    check_settings(x.len(), fs, s)?;
    check_finite("input", x)?;
    check_finite("output", y)?;
    let l = s.segment_len;
    let step = l - s.overlap;
    let segments = (x.len() - s.overlap) / step;
    let win = hann(l);
    let scale = 1.0 / (fs * win.iter().map(|w| w * w).sum::<f64>());
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(l);
    let bins = l / 2 + 1;
    let (mut bx, mut by) = (fft.make_input_vec(), fft.make_input_vec());
    let (mut fx, mut fy) = (fft.make_output_vec(), fft.make_output_vec());
    let mut scratch = fft.make_scratch_vec();
    let (mut gxx, mut gyy) = (vec![0.0; bins], vec![0.0; bins]);
    let mut gxy = vec![Complex64::new(0.0, 0.0); bins];
    for seg in 0..segments {
        let a = seg * step;
        windowed(&x[a..a + l], &win, &mut bx);
        windowed(&y[a..a + l], &win, &mut by);
        // Lengths come from the same plan, so the transforms cannot fail.
        let _ = fft.process_with_scratch(&mut bx, &mut fx, &mut scratch);
        let _ = fft.process_with_scratch(&mut by, &mut fy, &mut scratch);
        for k in 0..bins {
            gxx[k] += fx[k].norm_sqr();
            gyy[k] += fy[k].norm_sqr();
            gxy[k] += fx[k].conj() * fy[k];
        }
    }
    let norm = scale / segments as f64;
    for k in 0..bins {
        let c = if k == 0 || (l.is_multiple_of(2) && k == l / 2) {
            1.0
        } else {
            2.0
        };
        gxx[k] *= c * norm;
        gyy[k] *= c * norm;
        gxy[k] *= c * norm;
    }
    Ok(CrossSpectra {
        freq_hz: (0..bins).map(|k| k as f64 * fs / l as f64).collect(),
        gxx,
        gyy,
        gxy,
        segments,
        segment_len: l,
    })
}

/// `seg` minus its mean, times `win`, into `out`.
fn windowed(seg: &[f64], win: &[f64], out: &mut [f64]) {
    let mean = seg.iter().sum::<f64>() / seg.len() as f64;
    for ((o, v), w) in out.iter_mut().zip(seg).zip(win) {
        *o = (v - mean) * w;
    }
}

/// How a frequency response was estimated.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Method {
    /// Welch H1 with several window lengths combined per frequency (CIFER-style composite).
    Composite {
        /// Window lengths used, s.
        windows_s: Vec<f64>,
        /// Overlap of consecutive windows, fraction.
        overlap: f64,
    },
    /// The excited lines of a periodic input: one H per line from the whole record.
    Lines {
        /// Lines found.
        lines: usize,
    },
}

/// A measured frequency response of one input→output pair on a frequency grid.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredResponse {
    /// Frequencies, Hz (ascending).
    pub freq_hz: Vec<f64>,
    /// H(f), output unit per input unit.
    pub h: Vec<Complex64>,
    /// Coherence γ²(f) ∈ [0, 1].
    pub coherence: Vec<f64>,
    /// Input auto spectrum G_xx(f), input unit²/Hz (for lines: the line's power, unit²).
    pub input_power: Vec<f64>,
    /// How it was estimated.
    pub method: Method,
}

/// Settings of [`composite`].
#[derive(Debug, Clone, PartialEq)]
pub struct CompositeSettings {
    /// Window lengths, samples (each ≥ 16; those longer than half the data are skipped, since a
    /// coherence needs at least two segments).
    pub windows: Vec<usize>,
    /// Overlap of consecutive windows, fraction in [0, 0.95].
    pub overlap: f64,
    /// Points per decade of the logarithmic output grid.
    pub points_per_decade: usize,
}

impl CompositeSettings {
    /// CIFER-like defaults for `n` samples: up to five windows from n/2 samples down by halves
    /// (none shorter than 32 samples), 80 % overlap, 40 points per decade.
    pub fn for_samples(n: usize) -> Self {
        let mut windows = Vec::new();
        let mut w = n / 2;
        while w >= 32 && windows.len() < 5 {
            windows.push(w);
            w /= 2;
        }
        Self {
            windows,
            overlap: 0.8,
            points_per_decade: 40,
        }
    }
}

/// Linear interpolation of bin values `v` (spacing `df`) at `f`.
fn interp_bins<T>(v: &[T], df: f64, f: f64) -> T
where
    T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>,
{
    let p = f / df;
    let i = (p.floor() as usize).min(v.len().saturating_sub(2));
    let t = (p - i as f64).clamp(0.0, 1.0);
    v[i] * (1.0 - t) + v[i + 1] * t
}

/// The composite frequency response of `x` → `y` at `fs` Hz: Welch spectra for each window
/// length, put on a common logarithmic grid, and combined per frequency weighted by the inverse
/// variance of each window's H1 estimate, n_d·γ²/(1 − γ²) (n_d segments), the random-error
/// weighting CIFER uses. A window contributes from its third bin (2·f_s/L) up. The coherence
/// shown is that of the combined spectra.
pub fn composite(
    x: &[f64],
    y: &[f64],
    fs: f64,
    s: &CompositeSettings,
) -> Result<MeasuredResponse, FreqError> {
    if s.windows.is_empty() {
        return Err(FreqError::TooFewSamples {
            what: "a composite frequency response (two windows of at least 32 samples)".into(),
            need: 64,
            got: x.len(),
        });
    }
    if !(0.0..=0.95).contains(&s.overlap) {
        return Err(FreqError::BadSetting {
            name: "overlap",
            value: s.overlap,
            reason: "must be a fraction from 0 to 0.95",
        });
    }
    let mut est = Vec::with_capacity(s.windows.len());
    // A window needs at least two segments: the coherence of one segment is 1 whatever the data.
    for &l in s.windows.iter().filter(|&&l| l >= 16 && 2 * l <= x.len()) {
        let overlap = ((l as f64 * s.overlap).round() as usize).min(l - 1);
        est.push(welch(
            x,
            y,
            fs,
            &WelchSettings {
                segment_len: l,
                overlap,
            },
        )?);
    }
    if est.is_empty() {
        let shortest = s.windows.iter().copied().min().unwrap_or(32).max(16);
        return Err(FreqError::TooFewSamples {
            what: format!("two Welch windows of {shortest} samples"),
            need: 2 * shortest,
            got: x.len(),
        });
    }
    let longest = est.iter().map(|e| e.segment_len).max().unwrap_or(16);
    let grid = log_grid(
        2.0 * fs / longest as f64,
        0.999 * fs / 2.0,
        s.points_per_decade,
    );
    Ok(combine(&est, &grid, s, fs))
}

/// Combine per-window spectra on `grid` (see [`composite`]).
fn combine(est: &[CrossSpectra], grid: &[f64], s: &CompositeSettings, fs: f64) -> MeasuredResponse {
    let mut out = MeasuredResponse {
        freq_hz: Vec::with_capacity(grid.len()),
        h: Vec::with_capacity(grid.len()),
        coherence: Vec::with_capacity(grid.len()),
        input_power: Vec::with_capacity(grid.len()),
        method: Method::Composite {
            windows_s: s.windows.iter().map(|l| *l as f64 / fs).collect(),
            overlap: s.overlap,
        },
    };
    for &f in grid {
        let (mut wsum, mut gxx, mut gyy) = (0.0, 0.0, 0.0);
        let mut gxy = Complex64::new(0.0, 0.0);
        let mut fallback = None;
        for e in est {
            let df = fs / e.segment_len as f64;
            if f < 2.0 * df {
                continue;
            }
            let (xx, yy, xy) = (
                interp_bins(&e.gxx, df, f),
                interp_bins(&e.gyy, df, f),
                interp_bins(&e.gxy, df, f),
            );
            let g = coherence_of(xx, yy, xy).min(0.999);
            let w = e.segments as f64 * g / (1.0 - g);
            fallback.get_or_insert((xx, yy, xy));
            if w > 0.0 {
                wsum += w;
                gxx += w * xx;
                gyy += w * yy;
                gxy += xy * w;
            }
        }
        let (xx, yy, xy) = if wsum > 0.0 {
            (gxx / wsum, gyy / wsum, gxy / wsum)
        } else if let Some(v) = fallback {
            v
        } else {
            continue;
        };
        out.freq_hz.push(f);
        out.h.push(if xx > 0.0 {
            xy / xx
        } else {
            Complex64::new(f64::NAN, f64::NAN)
        });
        out.coherence.push(coherence_of(xx, yy, xy));
        out.input_power.push(xx);
    }
    out
}

/// `points_per_decade` logarithmically spaced frequencies from `lo` to `hi` Hz (both included).
pub fn log_grid(lo: f64, hi: f64, points_per_decade: usize) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo) {
        return Vec::new();
    }
    let decades = (hi / lo).log10();
    let n = ((decades * points_per_decade.max(2) as f64).ceil() as usize).max(2);
    (0..=n)
        .map(|i| lo * 10f64.powf(decades * i as f64 / n as f64))
        .collect()
}

/// The whole-record spectrum of `x` (mean removed, Hann window): |X_k|² on bins 0..=N/2.
fn record_power(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(n);
    let mut buf = fft.make_input_vec();
    windowed(x, &hann(n), &mut buf);
    let mut spec = fft.make_output_vec();
    let _ = fft.process(&mut buf, &mut spec);
    spec.iter().map(|c| c.norm_sqr()).collect()
}

/// The excited lines of a periodic input (a multisine), as whole-record bin indices, or `None`
/// when `x` is not line-like. A bin is a line when it is a local maximum of the whole-record
/// Hann spectrum above 1 % of the largest; the input is periodic when it has at least three
/// lines, at least 90 % of its power lies within ±3 bins of them, and between neighbouring lines
/// the spectrum falls below 1 % of the smaller one (a chirp or noise fills the gaps).
pub fn excited_lines(x: &[f64]) -> Option<Vec<usize>> {
    if x.len() < 64 || x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let p = record_power(x);
    let max = p.iter().skip(1).copied().fold(0.0, f64::max);
    if max <= 0.0 {
        return None;
    }
    let peaks: Vec<usize> = (2..p.len() - 1)
        .filter(|&k| p[k] >= 0.01 * max && p[k] > p[k - 1] && p[k] >= p[k + 1])
        .collect();
    if peaks.len() < 3 {
        return None;
    }
    let total: f64 = p.iter().skip(1).sum();
    let near: f64 = (1..p.len())
        .filter(|&k| peaks.iter().any(|&q| k.abs_diff(q) <= 3))
        .map(|k| p[k])
        .sum();
    let deep = peaks
        .windows(2)
        .filter(|w| {
            let floor = p[w[0]..=w[1]].iter().copied().fold(f64::MAX, f64::min);
            floor < 0.01 * p[w[0]].min(p[w[1]])
        })
        .count();
    (near >= 0.9 * total && deep * 10 >= (peaks.len() - 1) * 9).then_some(peaks)
}

/// Whole-record Hann spectrum X_k of `x` (mean removed).
fn record_spectrum(x: &[f64]) -> Vec<Complex64> {
    let n = x.len();
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(n);
    let mut buf = fft.make_input_vec();
    windowed(x, &hann(n), &mut buf);
    let mut spec = fft.make_output_vec();
    let _ = fft.process(&mut buf, &mut spec);
    spec
}

/// The frequency response of `x` → `y` at the excited lines `lines` (whole-record bin indices,
/// e.g. from [`excited_lines`]) of a periodic input: H = Y_k / X_k per line from the whole
/// record. The coherence at a line is γ² = SNR/(1 + SNR), where the noise is the mean |Y|² of the
/// bins within ±8 of the line that are more than 3 bins from every line in `all_lines` (the
/// excited lines of every input, so other axes' responses are not counted as noise).
pub fn line_response(
    x: &[f64],
    y: &[f64],
    fs: f64,
    lines: &[usize],
    all_lines: &[usize],
) -> Result<MeasuredResponse, FreqError> {
    if x.len() != y.len() {
        return Err(FreqError::LengthMismatch {
            a: "input".into(),
            a_len: x.len(),
            b: "output".into(),
            b_len: y.len(),
        });
    }
    check_finite("input", x)?;
    check_finite("output", y)?;
    let n = x.len();
    let (sx, sy) = (record_spectrum(x), record_spectrum(y));
    let mut out = MeasuredResponse {
        freq_hz: Vec::new(),
        h: Vec::new(),
        coherence: Vec::new(),
        input_power: Vec::new(),
        method: Method::Lines { lines: lines.len() },
    };
    for &k in lines.iter().filter(|&&k| k > 0 && k < sx.len()) {
        let noise: Vec<f64> = (k.saturating_sub(8)..(k + 9).min(sy.len()))
            .filter(|j| *j > 0 && all_lines.iter().all(|q| j.abs_diff(*q) > 3))
            .map(|j| sy[j].norm_sqr())
            .collect();
        let signal = sy[k].norm_sqr();
        let g = if noise.is_empty() {
            1.0
        } else {
            let nm = noise.iter().sum::<f64>() / noise.len() as f64;
            let snr = ((signal - nm) / nm.max(f64::MIN_POSITIVE)).max(0.0);
            snr / (1.0 + snr)
        };
        out.freq_hz.push(k as f64 * fs / n as f64);
        out.h.push(sy[k] / sx[k]);
        out.coherence.push(g);
        out.input_power.push(sx[k].norm_sqr());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    #[test]
    fn h1_of_a_gain_and_delay() {
        // y[k] = 2 x[k-1]: |H| = 2, phase = −ωT, coherence 1 away from the edges.
        let x = noise(4096, 3);
        let y: Vec<f64> = (0..x.len())
            .map(|k| if k > 0 { 2.0 * x[k - 1] } else { 0.0 })
            .collect();
        let s = welch(&x, &y, 100.0, &WelchSettings::half_overlap(256)).unwrap();
        let h = s.h1();
        let g = s.coherence();
        for k in 5..100 {
            let f = s.freq_hz[k];
            assert!((h[k].norm() - 2.0).abs() < 0.02, "{f}: {}", h[k].norm());
            let want = -2.0 * std::f64::consts::PI * f / 100.0;
            assert!((h[k].arg() - want).abs() < 0.01, "{f}");
            assert!(g[k] > 0.99, "{f}: {}", g[k]);
        }
    }

    #[test]
    fn bad_input_is_refused() {
        let x = noise(100, 1);
        let mut y = x.clone();
        assert!(matches!(
            welch(&x, &y, 50.0, &WelchSettings::half_overlap(256)),
            Err(FreqError::TooFewSamples { .. })
        ));
        y[7] = f64::NAN;
        assert!(matches!(
            welch(&x, &y, 50.0, &WelchSettings::half_overlap(32)),
            Err(FreqError::NonFinite { sample: 7, .. })
        ));
        let c = vec![1.0; 100];
        let s = welch(&c, &x, 50.0, &WelchSettings::half_overlap(32)).unwrap();
        assert!(s.coherence().iter().all(|g| *g == 0.0));
        assert!(s.h1().iter().all(|h| h.re.is_nan()));
    }

    #[test]
    fn lines_of_a_multisine_and_not_of_a_chirp() {
        let fs = 50.0;
        let n = 3000;
        let t = |k: usize| k as f64 / fs;
        let ms: Vec<f64> = (0..n)
            .map(|k| {
                (1..=10)
                    .map(|i| {
                        (2.0 * std::f64::consts::PI * 0.15 * 3.0 * i as f64 * t(k) + i as f64).sin()
                    })
                    .sum()
            })
            .collect();
        let lines = excited_lines(&ms).expect("multisine has lines");
        assert_eq!(lines.len(), 10);
        let chirp: Vec<f64> = (0..n)
            .map(|k| (2.0 * std::f64::consts::PI * (0.2 * t(k) + 0.04 * t(k) * t(k))).sin())
            .collect();
        assert!(excited_lines(&chirp).is_none());
        assert!(excited_lines(&noise(n, 9)).is_none());
        let y: Vec<f64> = ms.iter().map(|v| 0.5 * v).collect();
        let r = line_response(&ms, &y, fs, &lines, &lines).unwrap();
        for (h, f) in r.h.iter().zip(&r.freq_hz) {
            assert!((h.norm() - 0.5).abs() < 1e-9, "{f}");
        }
    }
}
