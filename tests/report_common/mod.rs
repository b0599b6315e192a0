//! A small, fully synthetic report input shared by the report tests: the Narendra plant of the
//! paper (eq. 41–42) simulated here, two rules with made-up but plausible memberships,
//! predictions with known errors and metrics computed from them. It does not depend on the
//! identification core, so the renderer is tested on its own.

#![allow(dead_code)]

use mavid::report::*;

pub fn metrics_of(y: &[f64], yh: &[f64]) -> (f64, f64, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let e: Vec<f64> = y.iter().zip(yh).map(|(a, b)| a - b).collect();
    let em = e.iter().sum::<f64>() / n;
    let var_e = e.iter().map(|v| (v - em).powi(2)).sum::<f64>() / n;
    let var_y = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let ss_e = e.iter().map(|v| v * v).sum::<f64>();
    let ss_y = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
    (
        100.0 * (1.0 - var_e / var_y),
        100.0 * (1.0 - (ss_e / ss_y).sqrt()),
        (ss_e / n).sqrt(),
    )
}

fn narendra(n: usize, k0: usize) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let mut y = vec![[0.0, 0.0]];
    let mut u = Vec::new();
    for k in 0..(k0 + n) {
        let t = 2.0 * std::f64::consts::PI * k as f64 / 25.0;
        let uk = [t.sin(), t.cos()];
        let [y1, y2] = y[k];
        let d = 1.0 + y2 * y2;
        y.push([y1 / d + uk[0], y1 * y2 / d + uk[1]]);
        u.push(uk);
    }
    (u[k0..].to_vec(), y[k0..k0 + n].to_vec())
}

fn membership(x: f64, centres: &[f64], j: usize) -> f64 {
    // FCM membership (eq. 7) with η = 1.25 of a scalar against scalar centres.
    let p = 2.0 / (1.25 - 1.0);
    let dj = (x - centres[j]).abs().max(1e-12);
    1.0 / centres
        .iter()
        .map(|c| (dj / (x - c).abs().max(1e-12)).powf(p))
        .sum::<f64>()
}

fn dataset(
    name: &str,
    role: DatasetRole,
    n: usize,
    k0: usize,
    diverge: bool,
) -> (DatasetComparison, ActivationSeries, Vec<MetricRow>) {
    let (_u, y) = narendra(n, k0);
    let dt = 0.01;
    let time_s: Vec<f64> = (0..n).map(|k| (k0 + k) as f64 * dt).collect();
    let centres = [-0.6, 0.9];
    let mut outputs = Vec::new();
    let mut metrics = Vec::new();
    let names = [("y1", "rad"), ("y2", "rad/s")];
    for (j, (nm, unit)) in names.iter().enumerate() {
        let measured: Vec<f64> = y.iter().map(|v| v[j]).collect();
        let mut one_step: Vec<f64> = measured
            .iter()
            .enumerate()
            .map(|(k, v)| v + 0.05 * ((k as f64) * 1.7).sin())
            .collect();
        one_step[0] = f64::NAN;
        let free_run: Vec<f64> = measured
            .iter()
            .enumerate()
            .map(|(k, v)| {
                if diverge && j == 1 {
                    v + 1.1_f64.powi(k as i32) * 0.01
                } else {
                    0.9 * v + 0.1 * ((k as f64) * 0.3).cos()
                }
            })
            .collect();
        let signal = Signal::new(*nm, *unit);
        for (p, yh) in [
            (Prediction::OneStep, &one_step),
            (Prediction::FreeRun, &free_run),
        ] {
            let (vaf, fit, rmse) = metrics_of(&measured[1..], &yh[1..]);
            metrics.push(MetricRow {
                dataset: name.into(),
                output: signal.clone(),
                prediction: p,
                vaf_pct: vaf,
                fit_pct: fit,
                rmse,
                rel_err_pct: None,
                bias: None,
            });
        }
        outputs.push(OutputSeries {
            signal,
            measured,
            one_step: Some(one_step),
            free_run: Some(free_run),
        });
    }
    let activations: Vec<Vec<f64>> = (0..2)
        .map(|i| y.iter().map(|v| membership(v[0], &centres, i)).collect())
        .collect();
    (
        DatasetComparison {
            name: name.into(),
            role,
            time_s: time_s.clone(),
            outputs,
        },
        ActivationSeries {
            dataset: name.into(),
            time_s,
            activations,
            rule_labels: vec!["rule 1".into(), "rule 2".into()],
        },
        metrics,
    )
}

/// The synthetic input: 2 rules, 2 outputs, training and held-out data. With `diverge`, the
/// held-out free run of y2 grows without bound (to exercise clipping).
pub fn sample_input(diverge: bool) -> ReportInput {
    let (train, act_train, mut metrics) = dataset("training", DatasetRole::Training, 100, 0, false);
    let (held, act_held, m2) = dataset("held-out", DatasetRole::HeldOut, 80, 100, diverge);
    metrics.extend(m2);
    let (_, y) = narendra(100, 0);
    let centres = [-0.6, 0.9];
    let memberships = vec![
        MembershipCurves {
            variable: "z1 = [y1, y2, u1]".into(),
            axis: Signal::new("y1", "rad"),
            x: y.iter().map(|v| v[0]).collect(),
            memberships: (0..2)
                .map(|i| y.iter().map(|v| membership(v[0], &centres, i)).collect())
                .collect(),
            set_labels: vec!["F¹₁ (rule 1)".into(), "F²₁ (rule 2)".into()],
            centres: centres.to_vec(),
            style: CurveStyle::Points,
        },
        MembershipCurves {
            variable: "z2 = [y2, y1, u2]".into(),
            axis: Signal::new("y2", "rad/s"),
            x: (0..200).map(|k| -2.0 + 4.0 * k as f64 / 199.0).collect(),
            memberships: (0..2)
                .map(|i| {
                    (0..200)
                        .map(|k| membership(-2.0 + 4.0 * k as f64 / 199.0, &[-0.5, 0.7], i))
                        .collect()
                })
                .collect(),
            set_labels: vec!["F¹₂ (rule 1)".into(), "F²₂ (rule 2)".into()],
            centres: vec![-0.5, 0.7],
            style: CurveStyle::Line,
        },
    ];
    let rules = vec![
        RuleSummary {
            label: "rule 1".into(),
            hankel_singular_values: vec![4.1, 2.2, 0.9, 1.1e-3, 4e-4, 1e-4, 2e-5, 1e-6, 0.0, 1e-9],
            order: 3,
            eigenvalues: vec![
                Complex { re: 0.8, im: 0.3 },
                Complex { re: 0.8, im: -0.3 },
                Complex { re: -0.4, im: 0.0 },
            ],
        },
        RuleSummary {
            label: "rule 2".into(),
            hankel_singular_values: vec![3.0, 1.4, 0.5, 2e-3, 1e-3, 3e-4, 1e-4, 5e-5, 1e-5, 2e-6],
            order: 3,
            eigenvalues: vec![
                Complex { re: 0.95, im: 0.1 },
                Complex { re: 0.95, im: -0.1 },
                Complex { re: 0.2, im: 0.0 },
            ],
        },
    ];
    ReportInput {
        title: "Narendra benchmark (synthetic report test)".into(),
        generated_at: Some("2026-12-14T02:00:00Z".into()),
        model: ModelSummary {
            inputs: vec![Signal::new("u1", ""), Signal::new("u2", "")],
            outputs: vec![Signal::new("y1", "rad"), Signal::new("y2", "rad/s")],
            sample_time_s: 0.01,
            rules: 2,
            antecedent: "per-variable: z1 = [y1, y2, u1]; z2 = [y2, y1, u2]".into(),
        },
        settings: vec![
            KeyValue::new("rules c", 2),
            KeyValue::new("fuzziness η", 1.25),
            KeyValue::new("tolerance ξ", 0.001),
            KeyValue::new("s", 1),
            KeyValue::new("α / β", "5 / 5"),
            KeyValue::new("order n", 3),
            KeyValue::new("seed", 42),
        ],
        provenance: vec![
            KeyValue::new("file", "narendra.csv"),
            KeyValue::new("window", "samples 0–179"),
            KeyValue::new("sample rate", "100 Hz"),
            KeyValue::new("seed", 42),
        ],
        memberships,
        activations: vec![act_train, act_held],
        rules,
        comparisons: vec![train, held],
        metrics,
        run_summary: Some(serde_json::json!({
            "plan": "attitude-multisine",
            "aborted": false,
            "abort_reason": null,
            "phases": [
                {"phase": "wait-vehicle", "start_s": 0.0, "duration_s": 0.4},
                {"phase": "settle", "start_s": 0.4, "duration_s": 2.0},
                {"phase": "excite", "start_s": 2.4, "duration_s": 30.0},
                {"phase": "hold", "start_s": 32.4, "duration_s": 2.0}
            ],
            "link": {"received": 15230, "lost": 12, "crc_errors": 0, "setpoint_rate_hz": 49.98}
        })),
        notes: vec!["Synthetic data made by the report tests, not an identified model.".into()],
        baselines: Vec::new(),
        frequency: None,
        selection: Some(mavid::report::input::SelectionSummary {
            scored_on: "3 time-blocked folds of the training data".into(),
            tried: 12,
            failed: 2,
            rows: vec![
                mavid::report::input::SelectionRow {
                    structure: "1 rule(s), s 2, alpha=beta 20, n 4, shared-state, MOESP".into(),
                    fold_errors_pct: vec![8.0, 10.0, 12.0],
                    mean_pct: 10.0,
                    delivered: true,
                    note: None,
                },
                mavid::report::input::SelectionRow {
                    structure: "2 rule(s), s 2, alpha=beta 20, n 4, shared-state".into(),
                    fold_errors_pct: vec![9.0, 10.5, 11.5],
                    mean_pct: 10.33,
                    delivered: false,
                    note: Some(
                        "passed over: its model on all the training data leaves its range".into(),
                    ),
                },
            ],
            statement: Some(
                "1 of the 9 other scored structures lie within one standard error".into(),
            ),
        }),
    }
}
