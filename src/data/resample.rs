//! Putting asynchronous streams on one uniform time grid: angle unwrapping, linear
//! interpolation (measured signals), zero-order hold (setpoints), and gap detection.

/// How a stream is carried between its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interp {
    /// Straight line between the two neighbouring samples (measured signals).
    Linear,
    /// The last sample at or before the grid time (setpoints: a command holds until the next).
    Hold,
}

/// Unwrap an angle sequence in place (rad): wherever consecutive finite values jump by more
/// than π, add the multiple of 2π that makes the jump smallest, so the result is continuous.
/// NaN entries are left as they are and do not break the unwrapping.
pub fn unwrap_angle(values: &mut [f64]) {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut offset = 0.0;
    let mut prev_raw: Option<f64> = None;
    for v in values.iter_mut() {
        if !v.is_finite() {
            continue;
        }
        if let Some(p) = prev_raw {
            let d = *v - p;
            offset -= two_pi * (d / two_pi).round();
        }
        prev_raw = Some(*v);
        *v += offset;
    }
}

/// Sample the stream (`times` increasing, s; NaN values are ignored) at `t0 + k·dt` for
/// `k = 0..n`. Grid times before the first or after the last finite sample give NaN (callers
/// choose grids inside the data).
pub fn resample(
    times: &[f64],
    values: &[f64],
    t0: f64,
    dt: f64,
    n: usize,
    interp: Interp,
) -> Vec<f64> {
    let pts: Vec<(f64, f64)> = times
        .iter()
        .zip(values)
        .filter(|(t, v)| t.is_finite() && v.is_finite())
        .map(|(t, v)| (*t, *v))
        .collect();
    let mut out = Vec::with_capacity(n);
    let mut j = 0usize;
    for k in 0..n {
        let t = t0 + k as f64 * dt;
        while j + 1 < pts.len() && pts[j + 1].0 <= t {
            j += 1;
        }
        let v = match pts.get(j) {
            None => f64::NAN,
            Some(&(tj, vj)) if t < tj => {
                // before the first sample: allow a rounding-sized step
                if (tj - t) <= 1e-9 * tj.abs().max(1.0) {
                    vj
                } else {
                    f64::NAN
                }
            }
            Some(&(tj, vj)) => match (interp, pts.get(j + 1)) {
                (Interp::Hold, _) => vj,
                (Interp::Linear, Some(&(tn, vn))) if tn > tj => {
                    vj + (vn - vj) * (t - tj) / (tn - tj)
                }
                (Interp::Linear, _) => {
                    if t - tj <= 1e-9 * tj.abs().max(1.0) {
                        vj
                    } else {
                        f64::NAN
                    }
                }
            },
        };
        out.push(v);
    }
    out
}

/// Intervals inside `[from, to]` longer than `max_gap` (s) with no finite sample, as
/// `(start, length)`; the stretches before the first and after the last sample count.
pub fn find_gaps(
    times: &[f64],
    values: &[f64],
    from: f64,
    to: f64,
    max_gap: f64,
) -> Vec<(f64, f64)> {
    let mut gaps = Vec::new();
    let mut last = from;
    for (t, v) in times.iter().zip(values) {
        if !(t.is_finite() && v.is_finite()) || *t < from {
            continue;
        }
        if *t > to {
            break;
        }
        if *t - last > max_gap {
            gaps.push((last, *t - last));
        }
        last = *t;
    }
    if to - last > max_gap {
        gaps.push((last, to - last));
    }
    gaps
}

/// The intersection of two lists of disjoint intervals `(start, end)` sorted by start, sorted
/// by start; touching ends give nothing.
pub fn intersect_intervals(a: &[(f64, f64)], b: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        let lo = a[i].0.max(b[j].0);
        let hi = a[i].1.min(b[j].1);
        if hi > lo {
            out.push((lo, hi));
        }
        if a[i].1 < b[j].1 {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}
