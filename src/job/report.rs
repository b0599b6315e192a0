//! The report of an identification job: the report of its model ([`crate::report`]) with the
//! baselines of the job beside the model's metrics and their warnings at the top.

use crate::ident::FuzzyModel;
use crate::report::input::{BaselineRow, ReportInput, Signal};
use crate::report::{
    from_model::from_model, write_report as write_page, ReportContext, ReportDataset, ReportError,
    ReportOptions, ReportOutput,
};

use super::baseline::{Baseline, Baselines};

/// Write the report of `model` on `datasets` with `baselines` (computed on the dataset named
/// `baselines_on`, one of `datasets`).
pub fn write_report(
    model: &FuzzyModel,
    datasets: &[ReportDataset],
    baselines: &Baselines,
    baselines_on: &str,
    ctx: &ReportContext,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let mut input = from_model(model, datasets, ctx)?;
    add_baselines(&mut input, baselines, baselines_on);
    write_page(&input, options)
}

/// `warnings` (the job's `data_warnings`, the baselines' warnings) as notes for the top of the
/// page: "Warning: …." with a capital first letter.
pub fn warning_notes(warnings: &[String]) -> Vec<String> {
    warnings
        .iter()
        .map(|w| {
            let mut w = w.clone();
            if let Some(c) = w.get(..1).map(str::to_ascii_uppercase) {
                w.replace_range(..1, &c);
            }
            format!("Warning: {w}.")
        })
        .collect()
}

/// Put the baselines `b` of the model's free run on the dataset named `dataset` into `input`:
/// their warnings first among the notes at the top of the page, their rows in the baselines
/// table beside the metrics.
pub fn add_baselines(input: &mut ReportInput, b: &Baselines, dataset: &str) {
    input.notes.splice(0..0, warning_notes(&b.warnings));
    for r in &b.rows {
        let model = b.model.iter().find(|m| m.name == r.output);
        let output = input
            .model
            .outputs
            .iter()
            .find(|o| o.name == r.output)
            .cloned()
            .unwrap_or_else(|| Signal::new(r.output.clone(), ""));
        let description = match r.baseline {
            Baseline::Trivial => format!(
                "{} {}",
                r.input.as_deref().unwrap_or("its setpoint"),
                match (r.delay_samples, r.delay_s) {
                    (Some(0), _) | (None, _) => "at the same sample".to_string(),
                    (Some(d), Some(s)) => format!("{d} sample(s) ({s:.3} s) later"),
                    (Some(d), None) => format!("{d} sample(s) later"),
                }
            ),
            Baseline::Mean => "the training mean".into(),
            Baseline::Zero => "0".into(),
            Baseline::Linear => r.structure.clone().unwrap_or_default(),
        };
        input.baselines.push(BaselineRow {
            dataset: dataset.to_string(),
            output,
            baseline: r.baseline.as_str().to_string(),
            description,
            vaf_pct: r.metrics.vaf_pct,
            fit_pct: r.metrics.fit_pct,
            rmse: r.metrics.rmse,
            model_vaf_pct: model.map(|m| m.vaf_pct),
            model_fit_pct: model.map(|m| m.fit_pct),
            as_good_as_model: model.is_none_or(|m| r.does_as_well(m)),
        });
    }
}
