//! The adapter from the identification core to the report: [`from_model`] evaluates a
//! [`FuzzyModel`] on datasets (activations, one-step prediction, free-run simulation, metrics)
//! and collects everything the report draws into a plain [`ReportInput`].
//!
//! This is the only file of `report` that knows the core's types.

use crate::data::Dataset;
use crate::ident::antecedent::AntecedentStructure;
use crate::ident::{FuzzyModel, Validation};

use super::input::{
    ActivationSeries, Complex, CurveStyle, DatasetComparison, DatasetRole, KeyValue,
    MembershipCurves, MetricRow, ModelSummary, OutputSeries, Prediction, ReportInput, RuleSummary,
    Signal,
};
use super::{ReportError, ReportOptions, ReportOutput};

/// Points of the grid on which the membership of a one-variable antecedent is drawn.
const MEMBERSHIP_GRID: usize = 240;

/// A dataset to evaluate the model on, with the name and role shown in the report.
#[derive(Debug, Clone, Copy)]
pub struct ReportDataset<'a> {
    /// Name used in captions and tables, e.g. `training` or `flight 2`.
    pub name: &'a str,
    /// Whether the model was estimated on it.
    pub role: DatasetRole,
    /// The data (must contain the model's input and output channels).
    pub data: &'a Dataset,
    /// The model's evaluation on `data` with the context's initial-state rule, when the caller
    /// has it already ([`crate::ident::evaluate_with`]); `None`: the report computes it.
    pub validation: Option<&'a crate::ident::Validation>,
}

/// What the report says besides the model and the data.
#[derive(Debug, Clone, Default)]
pub struct ReportContext {
    /// Page title; default: `Fuzzy TS model: <outputs> from <inputs>`.
    pub title: Option<String>,
    /// The model file, shown in the provenance.
    pub model_path: Option<String>,
    /// Generation time (see [`super::utc_timestamp_now`]).
    pub generated_at: Option<String>,
    /// For flights: the run summary (`run.json`).
    pub run_summary: Option<serde_json::Value>,
    /// More provenance rows (e.g. the command line, the plan).
    pub extra_provenance: Vec<KeyValue>,
    /// More notes for the top of the page.
    pub notes: Vec<String>,
    /// Initial state of every free run the report shows (the same rule as the figures the
    /// command printed, so the numbers agree).
    pub x0: crate::ident::initial::InitialState,
    /// How a structure search chose the model's structure (`identify --auto`, `fly`).
    pub selection: Option<super::input::SelectionSummary>,
}

/// `n` in Unicode superscript digits (F¹, F²).
fn superscript(n: usize) -> String {
    const D: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    n.to_string()
        .chars()
        .map(|c| D[c.to_digit(10).unwrap_or(0) as usize])
        .collect()
}

/// `n` in Unicode subscript digits (F₁, F₂).
fn subscript(n: usize) -> String {
    const D: [char; 10] = ['₀', '₁', '₂', '₃', '₄', '₅', '₆', '₇', '₈', '₉'];
    n.to_string()
        .chars()
        .map(|c| D[c.to_digit(10).unwrap_or(0) as usize])
        .collect()
}

fn signal(c: &crate::data::Channel) -> Signal {
    Signal::new(c.name.clone(), c.unit.clone())
}

fn channel_unit(model: &FuzzyModel, data: &Dataset, name: &str) -> String {
    let unit = |n: &str| {
        model
            .inputs
            .iter()
            .chain(&model.outputs)
            .chain(&data.channels)
            .find(|c| c.name == n)
            .map(|c| c.unit.clone())
    };
    if let Some(u) = unit(name) {
        return u;
    }
    // A derived variable `a-b` has the unit of its operands.
    name.match_indices('-')
        .find_map(|(i, _)| unit(&name[..i]).filter(|_| unit(&name[i + 1..]).is_some()))
        .unwrap_or_default()
}

/// The values of antecedent variable `name` over `data`: a channel, or a derived `a-b` of two
/// channels (crate::ident::model::resolve_variable); `None` when the data lack it.
fn variable_values(data: &Dataset, name: &str) -> Option<Vec<f64>> {
    let names = data.channel_names();
    let names: Vec<&str> = names.iter().map(|s| s.as_ref()).collect();
    let src = crate::ident::model::resolve_variable(name, &names, &[])?;
    let mut row = vec![0.0; names.len()];
    Some(
        (0..data.len())
            .map(|k| {
                for (j, r) in row.iter_mut().enumerate() {
                    *r = data.values[(k, j)];
                }
                src.value(&row, &[])
            })
            .collect(),
    )
}

fn antecedent_text(model: &FuzzyModel) -> String {
    let a = &model.antecedent;
    let groups: Vec<String> = a
        .groups
        .iter()
        .enumerate()
        .map(|(j, g)| format!("z{} = [{}]", j + 1, g.variables.join(", ")))
        .collect();
    let clustering = match a.clustering {
        crate::ident::Clustering::Fcm => "FCM",
        crate::ident::Clustering::Gk => "Gustafson-Kessel clustering",
        crate::ident::Clustering::Pfcm => "possibilistic FCM",
    };
    match a.structure {
        AntecedentStructure::PerVariable => format!(
            "per-variable (one {clustering} per antecedent vector, product t-norm): {}",
            groups.join("; ")
        ),
        AntecedentStructure::Joint => format!(
            "joint (one {clustering} on the stacked vector): {}",
            groups.join("; ")
        ),
        AntecedentStructure::Linear => "linear (a single rule, no antecedent)".into(),
    }
}

fn settings_rows(model: &FuzzyModel) -> Vec<KeyValue> {
    let s = &model.settings;
    let t = &model.training;
    let mut rows = vec![
        KeyValue::new("rules R (FCM clusters c)", model.rules.len()),
        KeyValue::new("fuzziness η", s.fuzziness),
        KeyValue::new("FCM tolerance ξ", s.tolerance),
        KeyValue::new("FCM iteration cap", s.max_iterations),
        KeyValue::new(
            "FCM iterations used",
            t.fcm_iterations
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", "),
        ),
        KeyValue::new("FCM seed", s.seed),
        KeyValue::new("antecedent normalised (z-score)", s.antecedent.normalise),
        KeyValue::new("observer Markov parameters s", s.s),
        KeyValue::new("Hankel block rows α", s.alpha),
        KeyValue::new("Hankel block columns β", s.beta),
        KeyValue::new(
            "order n",
            if model.order_auto {
                format!(
                    "{} (chosen automatically at the largest gap of σ)",
                    model.order
                )
            } else {
                format!("{} (given)", model.order)
            },
        ),
        KeyValue::new("free-run simulation", format!("{:?}", model.simulation)),
        KeyValue::new("least squares", format!("{:?}", s.least_squares)),
        KeyValue::new("training samples", t.samples),
        KeyValue::new(
            "OKID regression rows × unknowns per output",
            format!("{} × {}", t.regression_rows, t.unknowns_per_output),
        ),
        KeyValue::new(
            "OKID reciprocal condition number",
            format!("{:.3e}", t.rcond),
        ),
        KeyValue::new(
            "OKID residual RMS (all outputs)",
            format!("{:.4e}", t.residual_rms),
        ),
        KeyValue::new(
            "output-error refinement",
            match &t.refinement {
                None => "none (the OKID/ERA matrices as realized)".to_string(),
                Some(r) => format!(
                    "{} parameters, {} iterations, training Σ(1 − VAF) {:.4} → {:.4} ({}), start {:?}, ridge {}",
                    r.parameters,
                    r.iterations,
                    r.initial_cost,
                    r.final_cost,
                    r.stopped,
                    s.refine.as_ref().map(|x| x.start).unwrap_or_default(),
                    s.refine.as_ref().map_or(0.0, |x| x.ridge)
                ),
            },
        ),
        KeyValue::new(
            "consequent least squares",
            match s.local_ridge {
                Some(r) if model.rules.len() > 1 => format!("locally weighted per rule, ridge {r}"),
                _ => "global (eq. 21–22)".to_string(),
            },
        ),
        KeyValue::new("model schema_version", model.schema_version),
    ];
    rows.retain(|r| !r.value.is_empty());
    rows
}

/// Membership plots of every antecedent group, drawn over the training data `data`.
///
/// A one-variable group gets a curve over a grid spanning the data; a multi-variable group gets
/// one dot per sample against its leading variable (per-variable structure, like the paper's
/// Fig. 1/6) or against each of its variables (joint structure).
fn memberships(model: &FuzzyModel, data: &Dataset) -> Result<Vec<MembershipCurves>, ReportError> {
    let a = &model.antecedent;
    let r = a.rules;
    let mut out = Vec::new();
    for (j, g) in a.groups.iter().enumerate() {
        let cols: Vec<Option<Vec<f64>>> = g
            .variables
            .iter()
            .map(|v| variable_values(data, v))
            .collect();
        let Some(cols) = cols.into_iter().collect::<Option<Vec<Vec<f64>>>>() else {
            continue; // The dataset lacks a variable: the data section reports it elsewhere.
        };
        let variable = format!("z{} = [{}]", j + 1, g.variables.join(", "));
        let set_labels: Vec<String> = (0..r)
            .map(|i| match a.structure {
                AntecedentStructure::PerVariable => {
                    format!(
                        "F{}{} (rule {})",
                        superscript(i + 1),
                        subscript(j + 1),
                        i + 1
                    )
                }
                _ => format!("cluster {} (rule {})", i + 1, i + 1),
            })
            .collect();
        let centre = |i: usize, v: usize| g.mean[v] + g.scale[v] * g.centres[(i, v)];
        let mut mu = vec![0.0; r];
        if g.variables.len() == 1 {
            let Some((lo, hi)) = super::plots::finite_range(cols[0].iter().copied()) else {
                continue;
            };
            let (lo, hi) = if hi > lo {
                (lo, hi)
            } else {
                (lo - 1.0, hi + 1.0)
            };
            let x: Vec<f64> = (0..MEMBERSHIP_GRID)
                .map(|k| lo + (hi - lo) * k as f64 / (MEMBERSHIP_GRID - 1) as f64)
                .collect();
            let mut curves = vec![Vec::with_capacity(x.len()); r];
            for xv in &x {
                a.group_memberships(j, &[*xv], &mut mu)?;
                for (i, c) in curves.iter_mut().enumerate() {
                    c.push(mu[i]);
                }
            }
            out.push(MembershipCurves {
                variable,
                axis: Signal::new(
                    g.variables[0].clone(),
                    channel_unit(model, data, &g.variables[0]),
                ),
                x,
                memberships: curves,
                set_labels,
                centres: (0..r).map(|i| centre(i, 0)).collect(),
                style: CurveStyle::Line,
            });
            continue;
        }
        // Memberships of the training samples the scatter plot draws (every stride-th, as
        // `plots` thins a scatter to at most MAX_SCATTER points): a long log does not hold
        // rules × samples values per plot.
        let stride = data.len().div_ceil(super::plots::MAX_SCATTER).max(1);
        let cols: Vec<Vec<f64>> = cols
            .into_iter()
            .map(|c| c.into_iter().step_by(stride).collect())
            .collect();
        let n = cols.first().map_or(0, Vec::len);
        let mut per_sample = vec![Vec::with_capacity(n); r];
        let mut z = vec![0.0; cols.len()];
        for k in 0..n {
            for (zi, c) in z.iter_mut().zip(&cols) {
                *zi = c[k];
            }
            if z.iter().all(|v| v.is_finite()) {
                a.group_memberships(j, &z, &mut mu)?;
            } else {
                mu.iter_mut().for_each(|m| *m = f64::NAN);
            }
            for (i, s) in per_sample.iter_mut().enumerate() {
                s.push(mu[i]);
            }
        }
        let axes: Vec<usize> = match a.structure {
            AntecedentStructure::PerVariable => vec![0],
            _ => (0..g.variables.len()).collect(),
        };
        for v in axes {
            out.push(MembershipCurves {
                variable: variable.clone(),
                axis: Signal::new(
                    g.variables[v].clone(),
                    channel_unit(model, data, &g.variables[v]),
                ),
                x: cols[v].clone(),
                memberships: per_sample.clone(),
                set_labels: set_labels.clone(),
                centres: (0..r).map(|i| centre(i, v)).collect(),
                style: CurveStyle::Points,
            });
        }
    }
    Ok(out)
}

fn metric_rows(model: &FuzzyModel, name: &str, v: &Validation) -> Vec<MetricRow> {
    let mut rows = Vec::new();
    for (p, list) in [
        (Prediction::OneStep, &v.one_step),
        (Prediction::FreeRun, &v.free_run),
    ] {
        for (j, m) in list.iter().enumerate() {
            let output = model
                .outputs
                .get(j)
                .map_or_else(|| Signal::new(m.name.clone(), ""), signal);
            rows.push(MetricRow {
                dataset: name.to_string(),
                output,
                prediction: p,
                vaf_pct: m.vaf_pct,
                fit_pct: m.fit_pct,
                rmse: m.rmse,
                rel_err_pct: Some(m.rel_err_pct),
                bias: Some(m.bias),
            });
        }
    }
    rows
}

/// Evaluate `model` on `datasets` and collect the report's input.
///
/// For each dataset: rule activations (eq. 3), one-step prediction (eq. 19) and free-run
/// simulation (eq. 5) with VAF / fit / RMSE per output over samples k ≥ s (core's
/// `ident::validate`). Memberships are drawn over the first training dataset (or the first
/// dataset). A free run that diverges is drawn as far as it is finite and noted.
pub fn from_model(
    model: &FuzzyModel,
    datasets: &[ReportDataset],
    ctx: &ReportContext,
) -> Result<ReportInput, ReportError> {
    let dt = model.sample_time;
    let mut notes = ctx.notes.clone();
    let mut activations = Vec::new();
    let mut comparisons = Vec::new();
    let mut metrics = Vec::new();
    let mut provenance = model_provenance(model, ctx);
    let rule_labels: Vec<String> = (1..=model.rules.len())
        .map(|i| format!("rule {i}"))
        .collect();
    for ds in datasets {
        let part = evaluate_dataset(model, ds, ctx, &rule_labels)?;
        notes.extend(part.note);
        activations.extend(part.activations);
        comparisons.push(part.comparison);
        metrics.extend(part.metrics);
        provenance.push(part.provenance);
    }
    provenance.extend(ctx.extra_provenance.iter().cloned());
    let membership_data = datasets
        .iter()
        .find(|d| d.role == DatasetRole::Training)
        .or(datasets.first());
    let memberships = match membership_data {
        Some(d) => memberships(model, d.data)?,
        None => Vec::new(),
    };
    let rules = rule_summaries(model, &rule_labels);
    model_notes(model, &rules, &mut notes);
    let frequency = frequency_section(model, datasets);
    Ok(ReportInput {
        title: report_title(model, ctx),
        generated_at: ctx.generated_at.clone(),
        model: ModelSummary {
            inputs: model.inputs.iter().map(signal).collect(),
            outputs: model.outputs.iter().map(signal).collect(),
            sample_time_s: dt,
            rules: model.rules.len(),
            antecedent: antecedent_text(model),
        },
        settings: settings_rows(model),
        provenance,
        memberships,
        activations,
        rules,
        comparisons,
        metrics,
        run_summary: ctx.run_summary.clone(),
        notes,
        baselines: Vec::new(),
        frequency,
        selection: ctx.selection.clone(),
    })
}

/// The frequency-domain section ([`super::frequency`]) on the longest dataset: the model's
/// inputs → outputs (without the affine pseudo-input), measured and model responses. When the
/// data cannot be analysed (too short, non-finite), the section says why.
fn frequency_section(
    model: &FuzzyModel,
    datasets: &[ReportDataset],
) -> Option<super::frequency::FrequencySection> {
    let ds = datasets.iter().max_by_key(|d| d.data.len())?;
    let inputs: Vec<String> = model
        .inputs
        .iter()
        .map(|c| c.name.clone())
        .filter(|n| n != crate::ident::AFFINE_INPUT)
        .collect();
    let outputs: Vec<String> = model.outputs.iter().map(|c| c.name.clone()).collect();
    let settings = crate::freq::AnalyzeSettings::default();
    Some(
        match crate::freq::analyze(ds.data, &inputs, &outputs, Some(model), &settings) {
            Ok(a) => super::frequency::from_analysis(&a, ds.name),
            Err(e) => super::frequency::FrequencySection {
                dataset: ds.name.to_string(),
                notes: vec![format!("No frequency response: {e}")],
                ..Default::default()
            },
        },
    )
}

/// The first provenance rows: model file, sample time, FCM seed, mavid version.
fn model_provenance(model: &FuzzyModel, ctx: &ReportContext) -> Vec<KeyValue> {
    let dt = model.sample_time;
    let mut provenance = Vec::new();
    if let Some(p) = &ctx.model_path {
        provenance.push(KeyValue::new("model file", p));
    }
    provenance.push(KeyValue::new(
        "sample time",
        format!("{dt} s ({:.4} Hz)", 1.0 / dt),
    ));
    provenance.push(KeyValue::new("FCM seed", model.settings.seed));
    provenance.push(KeyValue::new("mavid version", env!("CARGO_PKG_VERSION")));
    provenance
}

/// What one dataset contributes to the report.
struct DatasetPart {
    /// Why the free run gave no metrics, if it gave none.
    note: Option<String>,
    /// The rule activations (several rules only).
    activations: Option<ActivationSeries>,
    comparison: DatasetComparison,
    metrics: Vec<MetricRow>,
    provenance: KeyValue,
}

/// Evaluate `model` on one dataset (initial state by `ctx.x0`): activations, measured and
/// predicted outputs, metrics and its provenance row.
fn evaluate_dataset(
    model: &FuzzyModel,
    ds: &ReportDataset,
    ctx: &ReportContext,
    rule_labels: &[String],
) -> Result<DatasetPart, ReportError> {
    let n = ds.data.len();
    let time_s: Vec<f64> = (0..n)
        .map(|k| ds.data.start_time + k as f64 * ds.data.sample_time)
        .collect();
    let computed;
    let v = match ds.validation {
        Some(v) => v,
        None => {
            computed = crate::ident::evaluate_with(model, &model.io_data(ds.data)?, ctx.x0)?;
            &computed
        }
    };
    let note = v.free_run_error.as_ref().map(|e| {
        format!(
            "Free-run simulation on the {} data gave no metrics: {e}",
            ds.name
        )
    });
    let activations = if model.rules.len() > 1 {
        // The data's channels are copied only for as long as the activations need them.
        let g = model.activations(&model.io_data(ds.data)?)?;
        Some(ActivationSeries {
            dataset: ds.name.to_string(),
            time_s: time_s.clone(),
            activations: (0..g.nrows())
                .map(|i| g.row(i).iter().copied().collect())
                .collect(),
            rule_labels: rule_labels.to_vec(),
        })
    } else {
        None
    };
    let outputs = model
        .outputs
        .iter()
        .enumerate()
        .map(|(j, c)| OutputSeries {
            signal: signal(c),
            measured: v.measured.column(j).iter().copied().collect(),
            one_step: Some(v.one_step_prediction.column(j).iter().copied().collect()),
            free_run: v
                .free_run_prediction
                .as_ref()
                .map(|p| p.column(j).iter().copied().collect()),
        })
        .collect();
    let comparison = DatasetComparison {
        name: ds.name.to_string(),
        role: ds.role,
        time_s,
        outputs,
    };
    let provenance = KeyValue::new(
        format!("{} data", ds.name),
        format!(
            "{} — {} samples, t = {:.3} … {:.3} s, metrics from sample {}",
            ds.data.provenance,
            n,
            ds.data.start_time,
            ds.data.start_time + n.saturating_sub(1) as f64 * ds.data.sample_time,
            v.first_sample
        ),
    );
    Ok(DatasetPart {
        note,
        activations,
        comparison,
        metrics: metric_rows(model, ds.name, v),
        provenance,
    })
}

/// Each rule's Hankel singular values, order and eigenvalues.
fn rule_summaries(model: &FuzzyModel, rule_labels: &[String]) -> Vec<RuleSummary> {
    model
        .rules
        .iter()
        .enumerate()
        .map(|(i, r)| RuleSummary {
            label: rule_labels[i].clone(),
            hankel_singular_values: r.hankel_singular_values.clone(),
            order: model.order.min(r.hankel_singular_values.len()),
            eigenvalues: r
                .state_space
                .poles()
                .iter()
                .map(|p| Complex { re: p.re, im: p.im })
                .collect(),
        })
        .collect()
}

/// Notes on the model itself: FCM stopped at its cap, the stability verdict when not stable,
/// unstable local models, and the blended model's stability.
fn model_notes(model: &FuzzyModel, rules: &[RuleSummary], notes: &mut Vec<String>) {
    for (j, g) in model.antecedent.groups.iter().enumerate() {
        if !g.converged {
            notes.push(format!(
                "FCM for z{} stopped at its iteration cap ({} iterations) before reaching the tolerance ξ.",
                j + 1,
                g.iterations
            ));
        }
    }
    let stability = crate::ident::stability::summary(model);
    if stability.verdict != crate::ident::stability::Verdict::Stable {
        notes.push(format!("Stability: {}.", stability.description));
    }
    for r in rules {
        let max = r.eigenvalues.iter().map(|l| l.abs()).fold(0.0, f64::max);
        if max >= 1.0 {
            notes.push(format!(
                "{}: its local model is unstable (largest |λ| = {max:.4}); free-run simulation can diverge where it is active.",
                r.label
            ));
        }
    }
    if let Some(b) = &model.training.blended {
        notes.push(format!(
            "Blended model (Σ γ^i A^i): largest spectral radius on the training data {:.4}{}; {}.",
            b.max_spectral_radius_on_data,
            if b.max_spectral_radius_on_data >= 1.0 {
                " (unstable at some training samples)"
            } else {
                ""
            },
            match &b.lyapunov_candidate {
                Some(c) => format!(
                    "a common quadratic Lyapunov function exists (candidate {c}), so it is stable for any rule activations"
                ),
                None => "no common quadratic Lyapunov function was found (this does not prove instability)".into(),
            }
        ));
    }
}

/// `ctx.title`, or "Fuzzy TS model: outputs from inputs".
fn report_title(model: &FuzzyModel, ctx: &ReportContext) -> String {
    let names = |c: &[crate::data::Channel]| {
        c.iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    ctx.title.clone().unwrap_or_else(|| {
        format!(
            "Fuzzy TS model: {} from {}",
            names(&model.outputs),
            names(&model.inputs)
        )
    })
}

/// [`from_model`] then [`super::write_report`]: what `mavid identify` and `mavid fly` call at
/// their end to leave a `report.html` beside the model.
pub fn write_model_report(
    model: &FuzzyModel,
    datasets: &[ReportDataset],
    ctx: &ReportContext,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let input = from_model(model, datasets, ctx)?;
    super::write_report(&input, options)
}
