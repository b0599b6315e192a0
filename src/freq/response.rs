//! The frequency response of identified models on a frequency grid: of a discrete state-space
//! model, of each rule's local model, and of the fuzzy model frozen at operating points.
//!
//! For x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k with sample time T,
//!
//! $$H(f) = C\,(e^{j2\pi fT} I - A)^{-1} B + D \quad (m \times r),$$
//!
//! defined up to the Nyquist frequency 1/(2T). The fuzzy model at an operating point z₀ is the
//! local model blended with the activations there, {Σγ^i(z₀)A^i, Σγ^i B^i, Σγ^i C^i, Σγ^i D^i}
//! (the frozen-time linearisation of the shared-state TS model, eq. 5, that neglects ∂γ/∂z).

use nalgebra::{Complex, DMatrix, DVector};
use realfft::num_complex::Complex64;

use super::error::FreqError;
use crate::ident::{FuzzyModel, StateSpace};

/// H(f) of `ss` (sample time `dt` s) at each of `freq_hz`: one m × r matrix per frequency.
/// Frequencies at or above Nyquist, or where e^{jωT} is an eigenvalue of A, give NaN entries.
pub fn state_space_response(ss: &StateSpace, dt: f64, freq_hz: &[f64]) -> Vec<DMatrix<Complex64>> {
    let n = ss.order();
    let (m, r) = (ss.c.nrows(), ss.b.ncols());
    let to_c = |a: &DMatrix<f64>| a.map(|v| Complex::new(v, 0.0));
    let (a, b, c, d) = (to_c(&ss.a), to_c(&ss.b), to_c(&ss.c), to_c(&ss.d));
    freq_hz
        .iter()
        .map(|&f| {
            if !(f >= 0.0 && f * dt <= 0.5 + 1e-12) {
                return DMatrix::from_element(m, r, Complex::new(f64::NAN, f64::NAN));
            }
            if n == 0 {
                return d.clone();
            }
            let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * dt);
            let zi_a = DMatrix::from_diagonal(&DVector::from_element(n, z)) - &a;
            match zi_a.lu().solve(&b) {
                Some(x) => &c * x + &d,
                None => DMatrix::from_element(m, r, Complex::new(f64::NAN, f64::NAN)),
            }
        })
        .collect()
}

/// The local model blended with activations `gamma` (length R, summing to 1).
pub fn blended(model: &FuzzyModel, gamma: &[f64]) -> StateSpace {
    let first = &model.rules[0].state_space;
    let mut out = StateSpace {
        a: DMatrix::zeros(first.a.nrows(), first.a.ncols()),
        b: DMatrix::zeros(first.b.nrows(), first.b.ncols()),
        c: DMatrix::zeros(first.c.nrows(), first.c.ncols()),
        d: DMatrix::zeros(first.d.nrows(), first.d.ncols()),
    };
    for (rule, g) in model.rules.iter().zip(gamma) {
        let s = &rule.state_space;
        out.a += &s.a * *g;
        out.b += &s.b * *g;
        out.c += &s.c * *g;
        out.d += &s.d * *g;
    }
    out
}

/// An operating point of the antecedent: its flat variable values (raw units, in the order of
/// `Antecedent::flat_variables`) and a label.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatingPoint {
    /// Shown in legends and JSON, e.g. `centre of rule 2` or `yaw_cmd-yaw = 0.3`.
    pub label: String,
    /// Flat antecedent values.
    pub z: Vec<f64>,
}

/// The rule centres as operating points: for rule i, every group's centre of fuzzy set i in
/// raw units (mean + scale·centre). Empty for a linear model.
pub fn rule_centres(model: &FuzzyModel) -> Vec<OperatingPoint> {
    let ante = &model.antecedent;
    if ante.groups.is_empty() || model.rules.len() < 2 {
        return Vec::new();
    }
    (0..ante.rules)
        .map(|i| OperatingPoint {
            label: format!("centre of rule {}", i + 1),
            z: ante
                .groups
                .iter()
                .flat_map(|g| {
                    (0..g.variables.len()).map(move |j| g.mean[j] + g.scale[j] * g.centres[(i, j)])
                })
                .collect(),
        })
        .collect()
}

/// An operating point from `name=value` pairs; antecedent variables not named take their
/// training mean. Unknown names are refused, naming the variables there are.
pub fn named_point(
    model: &FuzzyModel,
    pairs: &[(String, f64)],
) -> Result<OperatingPoint, FreqError> {
    let vars = model.antecedent.flat_variables();
    let mut z: Vec<f64> = model
        .antecedent
        .groups
        .iter()
        .flat_map(|g| g.mean.iter().copied())
        .collect();
    for (name, v) in pairs {
        let hits: Vec<usize> = (0..vars.len()).filter(|i| vars[*i] == *name).collect();
        if hits.is_empty() {
            return Err(FreqError::ModelMismatch(format!(
                "`{name}` is not an antecedent variable of the model (it has: {})",
                if vars.is_empty() {
                    "none, it is linear".to_string()
                } else {
                    vars.join(", ")
                }
            )));
        }
        for i in hits {
            z[i] = *v;
        }
    }
    let label = pairs
        .iter()
        .map(|(n, v)| format!("{n} = {v}"))
        .collect::<Vec<_>>()
        .join(", ");
    Ok(OperatingPoint { label, z })
}

/// Activations γ(z) of the model at an operating point.
pub fn activations_at(model: &FuzzyModel, p: &OperatingPoint) -> Vec<f64> {
    let mut g = vec![0.0; model.rules.len()];
    if model.antecedent.groups.is_empty() {
        g.iter_mut()
            .for_each(|v| *v = 1.0 / model.rules.len() as f64);
    } else {
        model.antecedent.activations(&p.z, &mut g);
    }
    g
}

/// Which model a response is of.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum ModelKind {
    /// A single-rule (linear) model.
    Linear,
    /// Rule i's local model (1-based).
    Rule {
        /// Rule number, from 1.
        rule: usize,
    },
    /// The fuzzy model frozen at an operating point.
    OperatingPoint {
        /// What the point is.
        label: String,
        /// The activations there.
        activations: Vec<f64>,
    },
}

/// One model's response and its state-space form.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelResponse {
    /// Legend label.
    pub label: String,
    /// What it is.
    pub kind: ModelKind,
    /// The linear model whose response it is.
    pub state_space: StateSpace,
}

/// The models whose responses are overlaid: the linear model (one rule), or each rule's local
/// model and the fuzzy model at each of `points` (the rule centres when `points` is empty).
pub fn model_responses(model: &FuzzyModel, points: &[OperatingPoint]) -> Vec<ModelResponse> {
    if model.rules.len() == 1 {
        return vec![ModelResponse {
            label: "model".into(),
            kind: ModelKind::Linear,
            state_space: model.rules[0].state_space.clone(),
        }];
    }
    let mut out: Vec<ModelResponse> = model
        .rules
        .iter()
        .enumerate()
        .map(|(i, r)| ModelResponse {
            label: format!("rule {}", i + 1),
            kind: ModelKind::Rule { rule: i + 1 },
            state_space: r.state_space.clone(),
        })
        .collect();
    let centres;
    let pts = if points.is_empty() {
        centres = rule_centres(model);
        &centres
    } else {
        points
    };
    for p in pts {
        let g = activations_at(model, p);
        out.push(ModelResponse {
            label: format!("fuzzy at {}", p.label),
            kind: ModelKind::OperatingPoint {
                label: p.label.clone(),
                activations: g.clone(),
            },
            state_space: blended(model, &g),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_lag() {
        // x+ = a x + (1−a) u, y = x: unit DC gain, |H| = (1−a)/|e^{jωT} − a|.
        let a = 0.9;
        let ss = StateSpace {
            a: DMatrix::from_element(1, 1, a),
            b: DMatrix::from_element(1, 1, 1.0 - a),
            c: DMatrix::from_element(1, 1, 1.0),
            d: DMatrix::zeros(1, 1),
        };
        let h = state_space_response(&ss, 0.02, &[0.0, 1.0, 25.0, 30.0]);
        assert!((h[0][(0, 0)].norm() - 1.0).abs() < 1e-12);
        let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * 0.02);
        assert!((h[1][(0, 0)].norm() - (1.0 - a) / (z - a).norm()).abs() < 1e-12);
        assert!(h[2][(0, 0)].re.is_finite());
        assert!(h[3][(0, 0)].re.is_nan());
    }
}
