//! Inputs that never move where the search fits: a setpoint that is constant over the
//! identification data (a flight that was never yawed) carries no information about how its
//! output follows it, and a constant regressor column makes every least squares singular.
//!
//! Such an input is left out of the search ([`Reduction::of`]); an output whose setpoint it is
//! ([`super::tracking::paired_input`]) is left out with it and delivered as the trivial model
//! "output = its setpoint, delayed" — the closed loop's unity gain, the one thing known about
//! it (the delay is the best fit on all the data, 0 where the setpoint never moves) — and
//! the other outputs are identified from the inputs that vary. [`Reduction::embed`] puts the
//! searched model back on every channel: zero input columns for the left-out inputs, the
//! trivial model on the left-out outputs.

use nalgebra::DMatrix;

use super::super::model::Rule;
use super::super::tracking::{self, Signals, TrackedOutput, Tracking};
use super::super::{error::Result, metrics, FuzzyModel, IdentError, AFFINE_INPUT};
use super::Trial;
use crate::data::Dataset;

/// The phrase that says an input was left out ([`Reduction::note`]).
pub const CONSTANT_NOTE: &str = "does not vary over";

/// Whether `note` is a [`Reduction::note`] that gives output `output` the trivial model.
pub fn left_out_output(note: &str, output: &str) -> bool {
    note.contains(CONSTANT_NOTE) && note.contains(&format!("`{output}`, whose setpoint"))
}

/// One left-out input: its index among the caller's inputs, its value, and the index of the
/// output whose setpoint it is (if any).
#[derive(Debug, Clone, PartialEq)]
struct LeftOut {
    input: usize,
    value: f64,
    output: Option<usize>,
}

/// The search's channels without the inputs that are constant where it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Reduction {
    inputs: Vec<String>,
    outputs: Vec<String>,
    kept_inputs: Vec<usize>,
    kept_outputs: Vec<usize>,
    left_out: Vec<LeftOut>,
}

/// `v` to six decimals without trailing zeros ("0.25", "0", "1.322261").
pub fn short(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "" | "-" | "-0" => "0".to_string(),
        s => s.to_string(),
    }
}

/// Whether every value of `col` is its first one (false when it is empty).
pub(crate) fn is_constant(col: &[f64]) -> bool {
    col.first().is_some_and(|&v| col.iter().all(|x| *x == v))
}

impl Reduction {
    /// The reduction for the inputs of `data` that are constant over its first `rows` rows
    /// (those every fold is fitted on); `None` when every input varies there. An error when
    /// nothing would be left to identify (every input, or every output, left out) — the
    /// constant channel's error.
    pub fn of(
        data: &Dataset,
        rows: usize,
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<Option<Self>> {
        let rows = rows.min(data.len());
        let column = |name: &str| -> Option<Vec<f64>> {
            let j = data.index_of(name)?;
            Some(
                data.values
                    .view((0, j), (rows, 1))
                    .iter()
                    .copied()
                    .collect(),
            )
        };
        let pairing = tracking::pairing(inputs, outputs);
        let mut left_out = Vec::new();
        for (i, name) in inputs.iter().enumerate() {
            if *name == AFFINE_INPUT {
                continue;
            }
            let Some(col) = column(name) else { continue };
            if is_constant(&col) {
                left_out.push(LeftOut {
                    input: i,
                    value: col[0],
                    output: pairing.iter().position(|p| *p == Some(i)),
                });
            }
        }
        let Some(first) = left_out.first() else {
            return Ok(None);
        };
        let kept_inputs: Vec<usize> = (0..inputs.len())
            .filter(|i| left_out.iter().all(|l| l.input != *i))
            .collect();
        let kept_outputs: Vec<usize> = (0..outputs.len())
            .filter(|j| left_out.iter().all(|l| l.output != Some(*j)))
            .collect();
        if kept_outputs.is_empty() || kept_inputs.iter().all(|&i| inputs[i] == AFFINE_INPUT) {
            return Err(IdentError::ConstantChannel {
                channel: inputs[first.input].to_string(),
                value: first.value,
                context: "the identification data".into(),
                why: format!(
                    "a constant input carries no information about the dynamics, and without \
                     it there is no {} left to identify",
                    if kept_outputs.is_empty() {
                        "output"
                    } else {
                        "input"
                    }
                ),
            });
        }
        Ok(Some(Self {
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            kept_inputs,
            kept_outputs,
            left_out,
        }))
    }

    /// The inputs the search runs on.
    pub fn inputs(&self) -> Vec<&str> {
        self.kept_inputs
            .iter()
            .map(|&i| self.inputs[i].as_str())
            .collect()
    }

    /// The outputs the search runs on.
    pub fn outputs(&self) -> Vec<&str> {
        self.kept_outputs
            .iter()
            .map(|&j| self.outputs[j].as_str())
            .collect()
    }

    /// What was left out and why, for the user (`where_` names the rows checked, e.g. "the
    /// first 85 % of the training data, where every selection fold is fitted").
    pub fn note(&self, where_: &str) -> String {
        let each: Vec<String> = self
            .left_out
            .iter()
            .map(|l| {
                let input = &self.inputs[l.input];
                let value = short(l.value);
                match l.output {
                    Some(j) => {
                        let o = &self.outputs[j];
                        format!(
                            "`{input}` {CONSTANT_NOTE} {where_} (value {value}): it is left out \
                             of the search, and `{o}`, whose setpoint it is, is given the \
                             trivial model {o} = {input}"
                        )
                    }
                    None => format!(
                        "`{input}` {CONSTANT_NOTE} {where_} (value {value}): it is left out of \
                         the search (the model does not depend on it)"
                    ),
                }
            })
            .collect();
        format!(
            "{}; the other outputs are identified from the inputs that vary (an excitation \
             that moves every setpoint identifies every axis)",
            each.join("; ")
        )
    }

    /// `model`, identified on [`Self::inputs`] and [`Self::outputs`], on every channel: zero
    /// columns of B and D (and of the observer) for the left-out inputs, zero rows of C and D
    /// for the left-out outputs, which are given the trivial model (its delay the best fit on
    /// `data`, the data it was identified on; also the channel units and the trivial model's
    /// training figures).
    pub fn embed(&self, model: FuzzyModel, data: &Dataset) -> Result<FuzzyModel> {
        let (r, m) = (self.inputs.len(), self.outputs.len());
        let (ri, mo) = (&self.kept_inputs, &self.kept_outputs);
        if model.inputs.len() != ri.len() || model.outputs.len() != mo.len() {
            return Err(IdentError::DimensionMismatch(format!(
                "a model of {} inputs and {} outputs embedded as one of {} and {}",
                model.inputs.len(),
                model.outputs.len(),
                ri.len(),
                mo.len()
            )));
        }
        let n = model.order;
        let s = model.s();
        let mut out = model.clone();
        out.inputs = channels(data, &self.inputs, &model.inputs, ri);
        out.outputs = channels(data, &self.outputs, &model.outputs, mo);
        out.rules = model
            .rules
            .iter()
            .map(|rule| embed_rule(rule, n, s, (r, m), ri, mo))
            .collect();
        let tr = model.tracking.clone().unwrap_or_else(|| Tracking {
            signals: Signals::Plain,
            outputs: vec![None; mo.len()],
        });
        let mut outputs: Vec<Option<TrackedOutput>> = vec![None; m];
        for (jr, t) in tr.outputs.into_iter().enumerate() {
            outputs[mo[jr]] = t.map(|t| TrackedOutput {
                input: ri[t.input],
                ..t
            });
        }
        // The trivial model's delay is the best fit on `data` (0 where the setpoint never
        // moves there; it may move after the rows the folds fit).
        let mut delays = vec![0; m];
        for l in &self.left_out {
            if let Some(j) = l.output {
                let u = column(data, &self.inputs[l.input])?;
                let y = column(data, &self.outputs[j])?;
                delays[j] = tracking::choose_delay(&u, &y, tracking::max_delay(data.sample_time));
                outputs[j] = Some(TrackedOutput {
                    input: l.input,
                    delay: delays[j],
                    offset: 0.0,
                    trivial: true,
                });
            }
        }
        out.tracking = Some(Tracking {
            signals: tr.signals,
            outputs,
        });
        // The training figures of a left-out output are the trivial model's.
        for figures in [&mut out.training.one_step, &mut out.training.free_run] {
            if figures.len() != mo.len() {
                continue;
            }
            let mut all = Vec::with_capacity(m);
            let mut kept = figures.drain(..);
            for (j, (name, &delay)) in self.outputs.iter().zip(&delays).enumerate() {
                match self.left_out.iter().find(|l| l.output == Some(j)) {
                    Some(l) => {
                        let u = column(data, &self.inputs[l.input])?;
                        let y = column(data, name)?;
                        all.push(metrics::output_metrics(
                            &y,
                            &tracking::delayed(&u, delay),
                            name,
                        )?);
                    }
                    None => all.extend(kept.next()),
                }
            }
            drop(kept);
            *figures = all;
        }
        out.check()?;
        Ok(out)
    }

    /// The search's `trials` on every output: their trivial outputs as indices of the caller's
    /// outputs, with every left-out output among them (each scored trial delivers the trivial
    /// model there).
    pub fn trials(&self, mut trials: Vec<Trial>) -> Vec<Trial> {
        for t in &mut trials {
            let mut all: Vec<usize> = t
                .trivial_outputs
                .iter()
                .map(|&j| self.kept_outputs[j])
                .collect();
            if t.holdout_error_pct.is_some() {
                all.extend(self.left_out.iter().filter_map(|l| l.output));
            }
            all.sort_unstable();
            t.trivial_outputs = all;
        }
        trials
    }
}

/// Column `name` of `data`.
fn column(data: &Dataset, name: &str) -> Result<Vec<f64>> {
    let j = data
        .index_of(name)
        .ok_or_else(|| IdentError::UnknownChannel {
            name: name.to_string(),
            role: "a left-out output".into(),
            available: data
                .channels
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
    Ok(data.values.column(j).iter().copied().collect())
}

/// Every channel of `names`: the model's own for the kept ones (`kept[k]` is the index of the
/// model's k-th channel), the data's for the others.
fn channels(
    data: &Dataset,
    names: &[String],
    model: &[crate::data::Channel],
    kept: &[usize],
) -> Vec<crate::data::Channel> {
    (0..names.len())
        .map(|i| match kept.iter().position(|&k| k == i) {
            Some(k) => model[k].clone(),
            None => data
                .index_of(&names[i])
                .map(|c| data.channels[c].clone())
                .unwrap_or_else(|| crate::data::Channel {
                    name: names[i].clone(),
                    unit: String::new(),
                }),
        })
        .collect()
}

/// `rule` (order `n`, `s` observer lags) with zero input columns and output rows inserted:
/// `(r, m)` the full sizes, `ri` / `mo` the full index of each kept input / output.
fn embed_rule(
    rule: &Rule,
    n: usize,
    s: usize,
    (r, m): (usize, usize),
    ri: &[usize],
    mo: &[usize],
) -> Rule {
    let ss = &rule.state_space;
    let mut b = DMatrix::zeros(n, r);
    let mut c = DMatrix::zeros(m, n);
    let mut d = DMatrix::zeros(m, r);
    for (k, &i) in ri.iter().enumerate() {
        b.column_mut(i).copy_from(&ss.b.column(k));
    }
    for (k, &j) in mo.iter().enumerate() {
        c.row_mut(j).copy_from(&ss.c.row(k));
        for (q, &i) in ri.iter().enumerate() {
            d[(j, i)] = ss.d[(k, q)];
        }
    }
    // θ = [D, M̄_1, …, M̄_s], each M̄ over w = [u; y] (eq. 18).
    let (rr, mr) = (ri.len(), mo.len());
    let col_of = |kc: usize| -> usize {
        if kc < rr {
            return ri[kc];
        }
        let lag = (kc - rr) / (rr + mr);
        let at = (kc - rr) % (rr + mr);
        let base = r + lag * (r + m);
        if at < rr {
            base + ri[at]
        } else {
            base + r + mo[at - rr]
        }
    };
    let theta = &rule.observer_markov;
    let mut observer = DMatrix::zeros(m, super::super::okid::regressor_len(r, m, s));
    for (k, &j) in mo.iter().enumerate() {
        for kc in 0..theta.ncols() {
            observer[(j, col_of(kc))] = theta[(k, kc)];
        }
    }
    Rule {
        state_space: super::super::model::StateSpace {
            a: ss.a.clone(),
            b,
            c,
            d,
        },
        observer_markov: observer,
        hankel_singular_values: rule.hankel_singular_values.clone(),
        hankel_rank: rule.hankel_rank,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::{AntecedentStructure, IdentifySettings};

    /// Setpoints `a_cmd`, `b_cmd`, `c_cmd` and attitudes `a`, `b`, `c`, each a lag of its own
    /// setpoint with a little cross-coupling; `c_cmd` is held at 0.25 when `hold_c`.
    fn axes(n: usize, hold_c: bool) -> Dataset {
        let mut v = DMatrix::zeros(n, 6);
        let mut seed = 3u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        let (mut u, mut y) = ([0.0; 3], [0.0; 3]);
        for k in 0..n {
            for (i, period) in [7, 11, 13].into_iter().enumerate() {
                if k % period == 0 {
                    u[i] = rnd();
                }
            }
            if hold_c {
                u[2] = 0.25;
            }
            for i in 0..3 {
                v[(k, i)] = u[i];
                v[(k, 3 + i)] = y[i] + 0.002 * rnd();
            }
            y = [
                0.8 * y[0] + 0.2 * u[0] + 0.05 * u[1],
                0.6 * y[1] + 0.4 * u[1],
                0.9 * y[2] + 0.1 * u[2] + 0.02 * u[0],
            ];
        }
        Dataset {
            sample_time: 0.05,
            start_time: 0.0,
            channels: ["a_cmd", "b_cmd", "c_cmd", "a", "b", "c"]
                .iter()
                .map(|s| crate::data::Channel {
                    name: s.to_string(),
                    unit: "rad".into(),
                })
                .collect(),
            values: v,
            provenance: "three axes".into(),
        }
    }

    const INPUTS: [&str; 3] = ["a_cmd", "b_cmd", "c_cmd"];
    const OUTPUTS: [&str; 3] = ["a", "b", "c"];

    #[test]
    fn only_a_constant_input_and_the_output_it_is_the_setpoint_of_are_left_out() {
        assert_eq!(
            Reduction::of(&axes(300, false), 300, &INPUTS, &OUTPUTS).unwrap(),
            None
        );
        let r = Reduction::of(&axes(300, true), 300, &INPUTS, &OUTPUTS)
            .unwrap()
            .unwrap();
        assert_eq!(r.inputs(), ["a_cmd", "b_cmd"]);
        assert_eq!(r.outputs(), ["a", "b"]);
        let note = r.note("the data");
        assert!(
            left_out_output(&note, "c") && !left_out_output(&note, "a"),
            "{note}"
        );
        assert!(note.contains("value 0.25)"), "{note}");
        // With the affine pseudo-input: it is kept, and it alone is nothing to identify from.
        let r = Reduction::of(&axes(300, true), 300, &["c_cmd", AFFINE_INPUT], &["a", "c"])
            .unwrap_err();
        assert!(matches!(r, IdentError::ConstantChannel { ref channel, .. } if channel == "c_cmd"));
    }

    #[test]
    fn the_embedded_model_predicts_the_kept_outputs_as_the_searched_one_and_the_others_trivially() {
        let held = axes(600, true);
        let r = Reduction::of(&held, 600, &INPUTS, &OUTPUTS)
            .unwrap()
            .unwrap();
        let mut s = IdentifySettings {
            s: 3,
            alpha: 8,
            beta: 8,
            order: Some(3),
            ..IdentifySettings::default()
        };
        s.antecedent.structure = AntecedentStructure::Linear;
        let small = crate::ident::identify(&held, &r.inputs(), &r.outputs(), &s).unwrap();
        let full = r.embed(small.clone(), &held).unwrap();
        assert_eq!(full.inputs.len(), 3);
        assert_eq!(full.outputs.len(), 3);
        assert_eq!(full.training.free_run.len(), 3);
        assert_eq!(full.training.free_run[2].name, "c");
        assert!(full.rules[0]
            .state_space
            .b
            .column(2)
            .iter()
            .all(|v| *v == 0.0));
        // On data where every setpoint moves, the kept outputs are the searched model's, one
        // step ahead and in free run, and the left-out one is its setpoint exactly.
        let moving = axes(600, false);
        let io_full = full.io_data(&moving).unwrap();
        let io_small = small.io_data(&moving).unwrap();
        let (sim_full, sim_small) = (
            full.simulate(&io_full.u).unwrap(),
            small.simulate(&io_small.u).unwrap(),
        );
        let (os_full, os_small) = (
            full.predict_one_step(&io_full).unwrap(),
            small.predict_one_step(&io_small).unwrap(),
        );
        let sim_full = full
            .tracking
            .as_ref()
            .unwrap()
            .measured_from_core(&io_full.u, &sim_full);
        for k in 0..600 {
            for j in 0..2 {
                assert!(
                    (sim_full[(k, j)] - sim_small[(k, j)]).abs() < 1e-12,
                    "sim {k} {j}"
                );
                let (a, b) = (os_full[(k, j)], os_small[(k, j)]);
                assert!(a == b || (a - b).abs() < 1e-12 || (a.is_nan() && b.is_nan()));
            }
            assert_eq!(sim_full[(k, 2)], io_full.u[(k, 2)]);
        }
        let back = FuzzyModel::from_json(&full.to_json().unwrap()).unwrap();
        assert_eq!(back.tracking, full.tracking);
    }
}
