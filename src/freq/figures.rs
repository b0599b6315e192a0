//! The figures a tuner reads off a frequency response and a step response.
//!
//! On a response H(f) over the frequencies where it is trusted (measured: coherence γ² ≥ 0.6,
//! gain and phase smoothed over ±0.075 decade first; model: the whole grid):
//! - reference gain |H| at the lowest such frequency (≈ the DC gain of a tracking loop);
//! - −3 dB bandwidth: the first frequency where |H| falls 3 dB below the reference
//!   (interpolated on log f), with the phase there;
//! - phase crossovers: the first frequencies where the unwrapped phase reaches −135° and −180°;
//! - equivalent time delay: the ADS-33 phase delay τ_p = −(φ(2f₁₈₀) + 180°)/(360°·2f₁₈₀) when
//!   2f₁₈₀ is in range, otherwise the least-squares phase slope −dφ/dω over the upper half (on
//!   log f) of the range;
//! - resonance: the largest |H| above the reference and its frequency.
//!
//! Step response (of a model): rise time 10–90 % of the final value, overshoot % above it, and
//! the 2 % settling time.

use realfft::num_complex::Complex64;
use serde::Serialize;

use super::response::state_space_response;
use crate::ident::StateSpace;

/// Figures of one response (degrees, Hz, s, dB). `None`: not reached in the trusted range.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ResponseFigures {
    /// Lowest and highest trusted frequency, Hz.
    pub range_hz: Option<(f64, f64)>,
    /// |H| at the lowest trusted frequency, dB.
    pub reference_gain_db: Option<f64>,
    /// −3 dB bandwidth, Hz.
    pub bandwidth_hz: Option<f64>,
    /// Phase at the bandwidth, degrees (unwrapped from the lowest trusted frequency).
    pub phase_at_bandwidth_deg: Option<f64>,
    /// First frequency where the phase reaches −135°, Hz.
    pub phase_crossover_135_hz: Option<f64>,
    /// First frequency where the phase reaches −180°, Hz.
    pub phase_crossover_180_hz: Option<f64>,
    /// Equivalent time delay, s.
    pub time_delay_s: Option<f64>,
    /// How the delay was found: `ads33-phase-delay` or `phase-slope`.
    pub time_delay_method: Option<&'static str>,
    /// Largest |H| above the reference, dB (relative to the reference).
    pub resonance_peak_db: Option<f64>,
    /// Where it is, Hz.
    pub resonance_hz: Option<f64>,
}

/// 20·log10|h|.
pub fn db(h: Complex64) -> f64 {
    20.0 * h.norm().log10()
}

/// Phases in degrees unwrapped along the sequence, the first one in (−180°, 180°].
pub fn unwrapped_phase_deg(h: &[Complex64]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(h.len());
    for v in h {
        let p = v.arg().to_degrees();
        let p = match out.last() {
            Some(&prev) if prev.is_finite() && p.is_finite() => {
                prev + (p - prev + 180.0).rem_euclid(360.0) - 180.0
            }
            _ => p,
        };
        out.push(p);
    }
    out
}

/// Where `v` first crosses `level` going down (v[k−1] > level ≥ v[k]), interpolated on log f.
fn first_down_crossing(f: &[f64], v: &[f64], level: f64) -> Option<f64> {
    (1..v.len()).find_map(|k| {
        let (a, b) = (v[k - 1], v[k]);
        (a > level && b <= level).then(|| {
            let t = (a - level) / (a - b);
            (f[k - 1].ln() + t * (f[k].ln() - f[k - 1].ln())).exp()
        })
    })
}

/// Linear interpolation of `v` at `x` on the increasing grid `f` (log f), `None` outside.
fn at(f: &[f64], v: &[f64], x: f64) -> Option<f64> {
    let k = f.iter().position(|fk| *fk >= x)?;
    if k == 0 {
        return (f[0] == x).then_some(v[0]);
    }
    let t = (x.ln() - f[k - 1].ln()) / (f[k].ln() - f[k - 1].ln());
    Some(v[k - 1] + t * (v[k] - v[k - 1]))
}

/// The figures of `h` on `freq_hz`, over the points where `trusted` is true (contiguous or
/// not; the figures follow the trusted points in frequency order).
pub fn response_figures(freq_hz: &[f64], h: &[Complex64], trusted: &[bool]) -> ResponseFigures {
    let idx: Vec<usize> = (0..freq_hz.len())
        .filter(|&k| {
            trusted.get(k).copied().unwrap_or(false) && h[k].norm().is_finite() && h[k].norm() > 0.0
        })
        .collect();
    if idx.len() < 2 {
        return ResponseFigures::default();
    }
    let f: Vec<f64> = idx.iter().map(|&k| freq_hz[k]).collect();
    let hs: Vec<Complex64> = idx.iter().map(|&k| h[k]).collect();
    let mag: Vec<f64> = hs.iter().map(|v| db(*v)).collect();
    let ph = unwrapped_phase_deg(&hs);
    let reference = mag[0];
    let bw = first_down_crossing(&f, &mag, reference - 3.0);
    let f135 = first_down_crossing(&f, &ph, -135.0);
    let f180 = first_down_crossing(&f, &ph, -180.0);
    let (delay, method) = match f180.and_then(|x| at(&f, &ph, 2.0 * x).map(|p| (x, p))) {
        Some((x, p)) => (
            Some(-(p + 180.0) / (360.0 * 2.0 * x)),
            Some("ads33-phase-delay"),
        ),
        None => match phase_slope_delay(&f, &ph) {
            Some(d) => (Some(d), Some("phase-slope")),
            None => (None, None),
        },
    };
    let (kmax, peak) =
        mag.iter().enumerate().fold(
            (0, f64::MIN),
            |acc, (k, m)| if *m > acc.1 { (k, *m) } else { acc },
        );
    let resonant = kmax > 0 && peak > reference + 0.1;
    ResponseFigures {
        range_hz: Some((f[0], f[f.len() - 1])),
        reference_gain_db: Some(reference),
        bandwidth_hz: bw,
        phase_at_bandwidth_deg: bw.and_then(|b| at(&f, &ph, b)),
        phase_crossover_135_hz: f135,
        phase_crossover_180_hz: f180,
        time_delay_s: delay,
        time_delay_method: method,
        resonance_peak_db: resonant.then_some(peak - reference),
        resonance_hz: resonant.then_some(f[kmax]),
    }
}

/// −dφ/dω (s) by least squares over the upper half (log f) of the points.
fn phase_slope_delay(f: &[f64], ph_deg: &[f64]) -> Option<f64> {
    let (lo, hi) = (f[0].ln(), f[f.len() - 1].ln());
    let mid = 0.5 * (lo + hi);
    let pts: Vec<(f64, f64)> = f
        .iter()
        .zip(ph_deg)
        .filter(|(fk, _)| fk.ln() >= mid)
        .map(|(fk, p)| (2.0 * std::f64::consts::PI * fk, p.to_radians()))
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| -sxy / sxx)
}

/// The frequencies where `coherence` ≥ `threshold`, as the longest run of consecutive points:
/// (lowest, highest) Hz; `None` when fewer than three points in a row qualify.
pub fn coherent_band(freq_hz: &[f64], coherence: &[f64], threshold: f64) -> Option<(f64, f64)> {
    let (mut best, mut start) = (None::<(usize, usize)>, None::<usize>);
    for k in 0..=coherence.len() {
        let ok = k < coherence.len() && coherence[k] >= threshold;
        match (ok, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| k - s > b - a + 1) {
                    best = Some((s, k - 1));
                }
                start = None;
            }
            _ => {}
        }
    }
    best.filter(|(a, b)| b - a >= 2)
        .map(|(a, b)| (freq_hz[a], freq_hz[b]))
}

/// Step-response figures (time in s, overshoot in %).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepFigures {
    /// Final value of the response to a unit step (output unit per input unit).
    pub final_value: f64,
    /// Time from 10 % to 90 % of the final value, s.
    pub rise_time_s: Option<f64>,
    /// Largest excursion beyond the final value, % of it.
    pub overshoot_pct: f64,
    /// Last time the response is outside ±2 % of the final value, s.
    pub settling_time_s: Option<f64>,
}

/// Response of output `output` of `ss` (sample time `dt`) to a unit step on input `input`,
/// from rest, for `duration` s: (times, values).
pub fn step_response(
    ss: &StateSpace,
    dt: f64,
    input: usize,
    output: usize,
    duration: f64,
) -> (Vec<f64>, Vec<f64>) {
    let steps = ((duration / dt).ceil() as usize).clamp(2, 100_000);
    let n = ss.order();
    let mut x = nalgebra::DVector::<f64>::zeros(n);
    let bu = ss.b.column(input).into_owned();
    let du = ss.d[(output, input)];
    let c = ss.c.row(output).into_owned();
    let (mut t, mut y) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for k in 0..steps {
        t.push(k as f64 * dt);
        y.push((&c * &x)[(0, 0)] + du);
        x = &ss.a * x + &bu;
    }
    (t, y)
}

/// Figures of a step response; `None` when it does not settle to a nonzero value (the final
/// value is the DC gain C(I − A)⁻¹B + D; an unstable or integrating model has none).
pub fn step_figures(
    ss: &StateSpace,
    dt: f64,
    input: usize,
    output: usize,
    t: &[f64],
    y: &[f64],
) -> Option<StepFigures> {
    if ss.spectral_radius() >= 1.0 {
        return None;
    }
    let fin = state_space_response(ss, dt, &[0.0])[0][(output, input)].re;
    if !(fin.is_finite() && fin.abs() > 1e-9) {
        return None;
    }
    let cross = |level: f64| (0..y.len()).find(|&k| (y[k] / fin) >= level).map(|k| t[k]);
    let rise = match (cross(0.1), cross(0.9)) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let peak = y.iter().map(|v| v / fin).fold(f64::MIN, f64::max);
    let settle = y
        .iter()
        .rposition(|v| (v / fin - 1.0).abs() > 0.02)
        .and_then(|k| (k + 1 < y.len()).then(|| t[k + 1]));
    Some(StepFigures {
        final_value: fin,
        rise_time_s: rise,
        overshoot_pct: (100.0 * (peak - 1.0)).max(0.0),
        settling_time_s: if y.iter().all(|v| (v / fin - 1.0).abs() <= 0.02) {
            Some(0.0)
        } else {
            settle
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A discretised second-order loop (ωn = 2π·2 Hz, ζ = 0.5) by Tustin-free exact ZOH of the
    /// companion form; its −3 dB bandwidth is ωn·√(1−2ζ²+√(2−4ζ²+4ζ⁴)) ≈ 1.272·ωn.
    fn second_order(dt: f64) -> StateSpace {
        let (wn, z) = (2.0 * std::f64::consts::PI * 2.0, 0.5);
        let ac = nalgebra::Matrix2::new(0.0, 1.0, -wn * wn, -2.0 * z * wn);
        let bc = nalgebra::Vector2::new(0.0, wn * wn);
        // ZOH by a fine Euler-free series: exp([A B; 0 0] dt).
        let mut m = nalgebra::Matrix3::zeros();
        m.fixed_view_mut::<2, 2>(0, 0).copy_from(&ac);
        m.fixed_view_mut::<2, 1>(0, 2).copy_from(&bc);
        let e = (m * dt).exp();
        StateSpace {
            a: DMatrix::from_fn(2, 2, |i, j| e[(i, j)]),
            b: DMatrix::from_fn(2, 1, |i, _| e[(i, 2)]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            d: DMatrix::zeros(1, 1),
        }
    }

    #[test]
    fn second_order_figures() {
        let dt = 0.002;
        let ss = second_order(dt);
        let f = super::super::spectra::log_grid(0.01, 50.0, 200);
        let h: Vec<Complex64> = state_space_response(&ss, dt, &f)
            .iter()
            .map(|m| m[(0, 0)])
            .collect();
        let fig = response_figures(&f, &h, &vec![true; f.len()]);
        let z: f64 = 0.5;
        let want = 2.0 * (1.0 - 2.0 * z * z + (2.0 - 4.0 * z * z + 4.0 * z.powi(4)).sqrt()).sqrt();
        let bw = fig.bandwidth_hz.unwrap();
        assert!((bw / want - 1.0).abs() < 0.01, "{bw} vs {want}");
        // Second order: −90° at ωn; −135° above it; ZOH adds a little lag.
        assert!(fig.phase_crossover_135_hz.unwrap() > 2.0);
        let (t, y) = step_response(&ss, dt, 0, 0, 5.0);
        let s = step_figures(&ss, dt, 0, 0, &t, &y).unwrap();
        // ζ = 0.5: overshoot exp(−πζ/√(1−ζ²)) = 16.3 %.
        assert!((s.overshoot_pct - 16.3).abs() < 0.5, "{}", s.overshoot_pct);
        assert!((s.final_value - 1.0).abs() < 1e-9);
        assert!(s.rise_time_s.unwrap() > 0.05 && s.rise_time_s.unwrap() < 0.2);
    }

    #[test]
    fn band_of_good_coherence() {
        let f = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
        let g = [0.1, 0.7, 0.8, 0.9, 0.2, 0.9, 0.95];
        assert_eq!(coherent_band(&f, &g, 0.6), Some((0.2, 0.4)));
        assert_eq!(coherent_band(&f, &[0.0; 7], 0.6), None);
    }
}
