//! Channel scales for the realization steps (ERA's Hankel SVD, the subspace methods' weighted
//! SVD and their least-squares fit of B and D). An SVD that mixes channels is not invariant to
//! their units: when the standard deviations of the inputs, or of the outputs, on the
//! identification data span more than [`SPREAD_LIMIT`], the largest channels take the states
//! the others need (an output logged in micrometres beside others in metres). Then these steps
//! work on the signals divided by their standard deviations and the realized matrices are
//! scaled back, so a change of unit changes the model only by that unit (up to rounding).
//! Below the limit the signals are used as measured: the realization in the data's own units
//! is the paper's, and scaling every data set changed choices without making them better
//! (docs/identification.md).

use nalgebra::DMatrix;

use super::model::StateSpace;

/// Largest ratio of the standard deviations of two varying inputs (or of two outputs) at which
/// the realization works on the signals as measured.
pub const SPREAD_LIMIT: f64 = 1e3;

/// Standard deviations of the inputs and outputs (1 for a channel that does not vary), or all
/// ones where the signals are used as measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelScales {
    /// Per input.
    pub u: Vec<f64>,
    /// Per output.
    pub y: Vec<f64>,
}

/// Mean and (population) standard deviation of `values`.
pub fn mean_and_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    (mean, sd)
}

/// Standard deviation of each column of `m` (samples are rows); 1 where it is zero or not
/// finite (a constant channel, such as the affine pseudo-input, keeps its unit).
pub fn column_scales(m: &DMatrix<f64>) -> Vec<f64> {
    m.column_iter()
        .map(|c| {
            let (_, sd) = mean_and_sd(c.as_slice());
            if sd.is_finite() && sd > f64::MIN_POSITIVE {
                sd
            } else {
                1.0
            }
        })
        .collect()
}

/// Largest over smallest of the `scales` of the varying columns of `m` (1 with fewer than two).
fn spread(m: &DMatrix<f64>, scales: &[f64]) -> f64 {
    let varying: Vec<f64> = m
        .column_iter()
        .zip(scales)
        .filter(|(c, _)| c.iter().any(|&v| v != c[0]))
        .map(|(_, &s)| s)
        .collect();
    let (lo, hi) = varying
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    if varying.len() < 2 {
        1.0
    } else {
        hi / lo
    }
}

impl ChannelScales {
    /// The scales of inputs `u` (N × r) and outputs `y` (N × m).
    pub fn of(u: &DMatrix<f64>, y: &DMatrix<f64>) -> Self {
        Self {
            u: column_scales(u),
            y: column_scales(y),
        }
    }

    /// [`Self::of`] where the inputs' or the outputs' scales span more than [`SPREAD_LIMIT`];
    /// else all ones (the signals as measured).
    pub fn where_needed(u: &DMatrix<f64>, y: &DMatrix<f64>) -> Self {
        let s = Self::of(u, y);
        if spread(u, &s.u) > SPREAD_LIMIT || spread(y, &s.y) > SPREAD_LIMIT {
            s
        } else {
            Self {
                u: vec![1.0; s.u.len()],
                y: vec![1.0; s.y.len()],
            }
        }
    }

    /// True when every scale is one (nothing to scale).
    pub fn is_unit(&self) -> bool {
        self.u.iter().chain(&self.y).all(|&v| v == 1.0)
    }

    /// `u` (N × r) and `y` (N × m) divided by their scales, column by column (copies as they
    /// are where every scale is one).
    pub fn scaled_signals(
        &self,
        u: &DMatrix<f64>,
        y: &DMatrix<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>) {
        if self.is_unit() {
            return (u.clone(), y.clone());
        }
        let div = |x: &DMatrix<f64>, s: &[f64]| {
            DMatrix::from_fn(x.nrows(), x.ncols(), |k, j| x[(k, j)] / s[j])
        };
        (div(u, &self.u), div(y, &self.y))
    }

    /// A Markov parameter M (m × r) of the measured signals as one of the scaled signals:
    /// S_y⁻¹ M S_u.
    pub fn scaled_markov(&self, mk: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(mk.nrows(), mk.ncols(), |i, j| {
            mk[(i, j)] * self.u[j] / self.y[i]
        })
    }

    /// A model of the scaled signals as one of the measured signals (same states):
    /// B S_u⁻¹, S_y C, S_y D S_u⁻¹ (`ss` itself where every scale is one).
    pub fn unscale(&self, ss: StateSpace) -> StateSpace {
        if self.is_unit() {
            return ss;
        }
        let StateSpace { a, b, c, d } = ss;
        StateSpace {
            b: DMatrix::from_fn(b.nrows(), b.ncols(), |i, j| b[(i, j)] / self.u[j]),
            c: DMatrix::from_fn(c.nrows(), c.ncols(), |i, j| c[(i, j)] * self.y[i]),
            d: DMatrix::from_fn(d.nrows(), d.ncols(), |i, j| {
                d[(i, j)] * self.y[i] / self.u[j]
            }),
            a,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_are_standard_deviations_and_a_constant_keeps_its_unit() {
        let m = DMatrix::from_row_slice(4, 2, &[1.0, 5.0, 3.0, 5.0, 1.0, 5.0, 3.0, 5.0]);
        assert_eq!(column_scales(&m), vec![1.0, 1.0]);
        let m = DMatrix::from_row_slice(2, 2, &[0.0, 7.0, 10.0, 7.0]);
        assert_eq!(column_scales(&m), vec![5.0, 1.0]);
    }

    #[test]
    fn signals_are_scaled_only_where_their_scales_span_more_than_the_limit() {
        let col = |a: f64| (0..10).map(move |k| a * (k % 3) as f64);
        let mk = |a: f64, b: f64| {
            let v: Vec<f64> = col(a).zip(col(b)).flat_map(|(x, y)| [x, y]).collect();
            DMatrix::from_row_slice(10, 2, &v)
        };
        let ones = DMatrix::from_element(10, 1, 1.0);
        // Two decades apart: as measured.
        assert!(ChannelScales::where_needed(&mk(1.0, 100.0), &ones).is_unit());
        // Four decades apart: scaled, inputs and outputs.
        let s = ChannelScales::where_needed(&ones, &mk(1.0, 1e4));
        assert!(!s.is_unit());
        assert!((s.y[1] / s.y[0] - 1e4).abs() < 1e-6, "{:?}", s.y);
        // A constant channel (the affine pseudo-input) does not count.
        let with_constant =
            DMatrix::from_fn(
                10,
                2,
                |k, j| if j == 0 { 1.0 } else { 1e-6 * (k % 3) as f64 },
            );
        assert!(ChannelScales::where_needed(&with_constant, &ones).is_unit());
    }

    #[test]
    fn unscaling_undoes_the_scaling_of_the_markov_parameters() {
        let s = ChannelScales {
            u: vec![2.0, 0.5],
            y: vec![10.0],
        };
        let ss = StateSpace {
            a: DMatrix::from_element(1, 1, 0.5),
            b: DMatrix::from_row_slice(1, 2, &[1.0, 2.0]),
            c: DMatrix::from_element(1, 1, 3.0),
            d: DMatrix::from_row_slice(1, 2, &[0.1, 0.2]),
        };
        // Markov parameter C B of the measured model, and of the scaled one.
        let measured = &ss.c * &ss.b;
        let scaled_model = StateSpace {
            a: ss.a.clone(),
            b: DMatrix::from_fn(1, 2, |i, j| ss.b[(i, j)] * s.u[j]),
            c: DMatrix::from_fn(1, 1, |i, j| ss.c[(i, j)] / s.y[i]),
            d: DMatrix::from_fn(1, 2, |i, j| ss.d[(i, j)] * s.u[j] / s.y[i]),
        };
        let scaled = &scaled_model.c * &scaled_model.b;
        assert!((s.scaled_markov(&measured) - &scaled).abs().max() < 1e-15);
        let back = s.unscale(scaled_model);
        assert!((back.b - ss.b).abs().max() < 1e-15);
        assert!((back.c - ss.c).abs().max() < 1e-15);
        assert!((back.d - ss.d).abs().max() < 1e-15);
    }
}
