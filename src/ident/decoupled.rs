//! Linear models decoupled by axis (beyond the paper): every output is modelled from one input
//! alone — an attitude from its own setpoint — and the models are put side by side in one
//! state space.
//!
//! A multirotor's attitude loops are nearly independent: roll follows the roll setpoint, pitch
//! the pitch setpoint. A coupled model of 3 setpoints and 3 attitudes fits every cross term
//! (n·(r + m) + m·r input and output parameters for one state basis), which on a short or
//! weakly excited flight log mostly fits noise. The decoupled model has one single-input,
//! single-output model per output, of its own order n_j, identified by the same method and s
//! as a coupled candidate:
//! A = diag(A_1, …, A_m), B with B_j in block j's rows and the paired input's column, C with
//! C_j in row j, D with D_j at (j, p(j)). Its outputs do not depend on one another, so every
//! figure of output j is that of the j-th small model.
//!
//! The rule's observer Markov parameters (the one-step predictor, eq. 19) are those of the
//! coupled OKID of all inputs and outputs with the same s, as for a subspace model, and so are
//! its Hankel singular values; the initial state is the small models' initial states stacked
//! (zero for a model without one).
//!
//! Each axis may have its own method: OKID/ERA, a subspace method, or the regularised impulse
//! response ([`super::fir`], `fir`), whose order is fixed by its taps (L − 1, the order passed
//! for it is not used).

use nalgebra::DMatrix;

use super::error::{IdentError, Result};
use super::model::{FuzzyModel, StateSpace};
use super::{identify_unsummarised, IdentifySettings, Method, Prepared};
use crate::data::Dataset;

/// The decoupled linear model of `data`: output `outputs[j]` from input `inputs[pairs[j]]`
/// alone, of order `orders[j]`, each identified with `settings` (one rule; its method — or
/// `methods[j]` where `methods` is not empty — s, α, β; the order is replaced). The training
/// summary's metrics are left empty, as by [`identify_unsummarised`].
pub fn identify(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    pairs: &[usize],
    orders: &[usize],
    methods: &[Method],
    settings: &IdentifySettings,
) -> Result<FuzzyModel> {
    prepare(data, inputs, outputs, pairs, settings)?.realize(data, orders, methods, settings)
}

/// What every order of a decoupled model with the same data, pairing, method and s shares: the
/// coupled OKID (the one-step predictor) and each axis's OKID solve and subspace decomposition
/// ([`super::prepare`]). [`PreparedAxes::realize`] finishes it for given orders.
pub struct PreparedAxes {
    /// The coupled model of order 1: channels, observer, training summary.
    coupled: FuzzyModel,
    /// Per output: its input's name, its own name and its prepared identification.
    axes: Vec<(String, String, Prepared)>,
    /// Per output: the index of its input.
    pairs: Vec<usize>,
}

/// Check the pairing and prepare a decoupled identification ([`PreparedAxes`]).
pub fn prepare(
    data: &Dataset,
    inputs: &[&str],
    outputs: &[&str],
    pairs: &[usize],
    settings: &IdentifySettings,
) -> Result<PreparedAxes> {
    if pairs.len() != outputs.len() {
        return Err(IdentError::InvalidSetting(format!(
            "a decoupled model needs one input per output ({} outputs, {} pairings)",
            outputs.len(),
            pairs.len()
        )));
    }
    if let Some(&p) = pairs.iter().find(|&&p| p >= inputs.len()) {
        return Err(IdentError::InvalidSetting(format!(
            "a decoupled model pairs an output with input {p}, but there are {} inputs",
            inputs.len()
        )));
    }
    if settings.rule_count() != 1 {
        return Err(IdentError::InvalidSetting(
            "a decoupled model is linear: one rule".into(),
        ));
    }
    let order_one = IdentifySettings {
        order: Some(1),
        ..settings.clone()
    };
    // The coupled OKID with the same s: its observer (one-step predictor), channels and
    // training summary; its matrices are replaced by [`PreparedAxes::realize`] (so a subspace
    // method is not run on the coupled data).
    let coupled = identify_unsummarised(
        data,
        inputs,
        outputs,
        &IdentifySettings {
            method: super::Method::Okid,
            ..order_one.clone()
        },
    )?;
    let axes = outputs
        .iter()
        .zip(pairs)
        .map(|(o, &p)| {
            let prepared = super::prepare(data, &[inputs[p]], &[*o], &order_one, None)?;
            Ok((inputs[p].to_string(), o.to_string(), prepared))
        })
        .collect::<Result<_>>()?;
    Ok(PreparedAxes {
        coupled,
        axes,
        pairs: pairs.to_vec(),
    })
}

impl PreparedAxes {
    /// The decoupled model with output j of order `orders[j]` by method `methods[j]` (all by
    /// the settings' method where `methods` is empty; `settings` as prepared, but for the
    /// order, method and α, β).
    pub fn realize(
        &self,
        data: &Dataset,
        orders: &[usize],
        methods: &[Method],
        settings: &IdentifySettings,
    ) -> Result<FuzzyModel> {
        if orders.len() != self.axes.len() || !(methods.is_empty() || methods.len() == orders.len())
        {
            return Err(IdentError::InvalidSetting(format!(
                "a decoupled model needs one order (and method) per output ({} outputs, {} \
                 orders, {} methods)",
                self.axes.len(),
                orders.len(),
                methods.len()
            )));
        }
        let small: Vec<FuzzyModel> = self
            .axes
            .iter()
            .zip(orders)
            .enumerate()
            .map(|(j, ((input, output, prepared), &n))| {
                let s = IdentifySettings {
                    order: Some(n),
                    method: methods.get(j).copied().unwrap_or(settings.method),
                    ..settings.clone()
                };
                super::realize(prepared, data, &[input], &[output], &s, false)
            })
            .collect::<Result<_>>()?;
        let mut model = self.coupled.clone();
        let (r, m) = (model.inputs.len(), model.outputs.len());
        let total: usize = small.iter().map(|s| s.order).sum();
        let mut ss = StateSpace {
            a: DMatrix::zeros(total, total),
            b: DMatrix::zeros(total, r),
            c: DMatrix::zeros(m, total),
            d: DMatrix::zeros(m, r),
        };
        let mut x0 = Vec::with_capacity(total);
        let mut at = 0;
        for (j, (s, &p)) in small.iter().zip(&self.pairs).enumerate() {
            let part = &s.rules[0].state_space;
            let n = s.order;
            ss.a.view_mut((at, at), (n, n)).copy_from(&part.a);
            ss.b.view_mut((at, p), (n, 1)).copy_from(&part.b);
            ss.c.view_mut((j, at), (1, n)).copy_from(&part.c);
            ss.d[(j, p)] = part.d[(0, 0)];
            if s.initial_state.len() == n {
                x0.extend_from_slice(&s.initial_state);
            } else {
                x0.extend(std::iter::repeat_n(0.0, n));
            }
            at += n;
        }
        model.settings = settings.clone();
        model.settings.order = Some(total);
        let rule = &mut model.rules[0];
        rule.state_space = ss;
        rule.hankel_rank = total;
        model.order = total;
        model.order_auto = false;
        model.initial_state = x0;
        Ok(model)
    }
}

/// Free parameters of a decoupled model of these orders and methods (empty: none is `fir`):
/// Σ_j (n_j² + 2·n_j + 1), and L = n_j + 1 taps for an impulse-response axis.
pub fn parameters(orders: &[usize], methods: &[Method]) -> usize {
    orders
        .iter()
        .enumerate()
        .map(|(j, n)| match methods.get(j) {
            Some(Method::Fir) => n + 1,
            _ => n * n + 2 * n + 1,
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::{model::IoData, AntecedentStructure};

    /// Two first-order lags, each output driven by its own input only, sampled at 20 Hz.
    fn two_axes(n: usize) -> Dataset {
        let mut v = DMatrix::zeros(n, 4);
        let (mut y1, mut y2) = (0.0, 0.0);
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        let (mut u1, mut u2) = (0.0, 0.0);
        for k in 0..n {
            if k % 7 == 0 {
                u1 = rnd();
            }
            if k % 11 == 0 {
                u2 = rnd();
            }
            v[(k, 0)] = u1;
            v[(k, 1)] = u2;
            // A little measurement noise: noise-free data make the OKID regression singular.
            v[(k, 2)] = y1 + 0.002 * rnd();
            v[(k, 3)] = y2 + 0.002 * rnd();
            y1 = 0.8 * y1 + 0.2 * u1;
            y2 = 0.6 * y2 + 0.5 * u2;
        }
        Dataset {
            sample_time: 0.05,
            start_time: 0.0,
            channels: ["u1", "u2", "y1", "y2"]
                .iter()
                .map(|s| crate::data::Channel {
                    name: s.to_string(),
                    unit: String::new(),
                })
                .collect(),
            values: v,
            provenance: "two axes".into(),
        }
    }

    fn linear(method: crate::ident::Method) -> IdentifySettings {
        let mut s = IdentifySettings {
            s: 2,
            alpha: 8,
            beta: 8,
            method,
            ..IdentifySettings::default()
        };
        s.antecedent.structure = AntecedentStructure::Linear;
        s
    }

    #[test]
    fn the_decoupled_model_is_block_diagonal_and_each_output_is_its_own_small_model() {
        let data = two_axes(800);
        let (ins, outs) = (["u1", "u2"], ["y1", "y2"]);
        for method in [crate::ident::Method::Okid, crate::ident::Method::Moesp] {
            let s = linear(method);
            let m = identify(&data, &ins, &outs, &[0, 1], &[1, 2], &[], &s).unwrap();
            assert_eq!(m.order, 3);
            let ss = &m.rules[0].state_space;
            // No coupling: y1's block sees only u1, y2's only u2, and the blocks do not mix.
            assert_eq!(ss.a[(0, 1)], 0.0);
            assert_eq!(ss.a[(1, 0)], 0.0);
            assert_eq!(ss.b[(0, 1)], 0.0);
            assert_eq!(ss.b[(1, 0)] + ss.b[(2, 0)], 0.0);
            assert_eq!(ss.c[(0, 1)] + ss.c[(0, 2)] + ss.c[(1, 0)], 0.0);
            assert_eq!(ss.d[(0, 1)] + ss.d[(1, 0)], 0.0);
            // The free run of y2 is the one of y2's own model, driven by u2 alone.
            let io = m.io_data(&data).unwrap();
            let both = m.simulate(&io.u).unwrap();
            let alone = identify_unsummarised(
                &data,
                &["u2"],
                &["y2"],
                &IdentifySettings {
                    order: Some(2),
                    ..s.clone()
                },
            )
            .unwrap();
            let u2 = IoData {
                u: io.u.columns(1, 1).into_owned(),
                y: io.y.columns(1, 1).into_owned(),
            };
            let y2 = alone.simulate(&u2.u).unwrap();
            for k in 0..data.len() {
                assert!((both[(k, 1)] - y2[(k, 0)]).abs() < 1e-9, "{method:?} {k}");
            }
            // A noise-free first-order lag is identified almost exactly.
            let ev = crate::ident::evaluate(&m, &io).unwrap();
            for f in &ev.free_run {
                assert!(f.vaf_pct > 99.0, "{method:?}: {f:?}");
            }
        }
    }

    #[test]
    fn impossible_decoupled_settings_are_clear_errors() {
        let data = two_axes(300);
        let s = linear(crate::ident::Method::Okid);
        let (ins, outs) = (["u1", "u2"], ["y1", "y2"]);
        let e = identify(&data, &ins, &outs, &[0], &[1, 1], &[], &s).unwrap_err();
        assert!(e.to_string().contains("one input per output"), "{e}");
        let e = identify(&data, &ins, &outs, &[0, 1], &[1], &[], &s).unwrap_err();
        assert!(
            e.to_string().contains("one order (and method) per output"),
            "{e}"
        );
        let e = identify(&data, &ins, &outs, &[0, 1], &[1, 1], &[Method::Fir], &s).unwrap_err();
        assert!(e.to_string().contains("1 methods"), "{e}");
        let e = identify(&data, &ins, &outs, &[0, 2], &[1, 1], &[], &s).unwrap_err();
        assert!(e.to_string().contains("input 2"), "{e}");
        assert_eq!(parameters(&[1, 2], &[]), 4 + 9);
        assert_eq!(parameters(&[1, 15], &[Method::Okid, Method::Fir]), 4 + 16);
    }

    #[test]
    fn an_axis_can_be_an_impulse_response_beside_an_okid_axis() {
        let data = two_axes(800);
        let (ins, outs) = (["u1", "u2"], ["y1", "y2"]);
        let s = linear(Method::Okid);
        let methods = [Method::Okid, Method::Fir];
        let m = identify(&data, &ins, &outs, &[0, 1], &[1, 15], &methods, &s).unwrap();
        // Order 15: 16 taps, a shift register of 15 past values of u2.
        assert_eq!(m.order, 1 + 15);
        let ss = &m.rules[0].state_space;
        assert_eq!(ss.b.column(0).rows(1, 15).norm(), 0.0);
        assert_eq!(ss.b[(0, 1)], 0.0);
        assert_eq!(ss.c[(0, 1)] + ss.c.row(1).columns(0, 1).norm(), 0.0);
        // Every eigenvalue of the impulse response's block is 0.
        assert_eq!(ss.a.view((1, 1), (15, 15)).diagonal().norm(), 0.0);
        let io = m.io_data(&data).unwrap();
        let ev = crate::ident::evaluate(&m, &io).unwrap();
        for f in &ev.free_run {
            assert!(f.vaf_pct > 99.0, "{f:?}");
        }
    }
}
