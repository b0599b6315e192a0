//! The report of an identification job: the report of its model ([`crate::report`]) with the
//! baselines of the job beside the model's metrics and their warnings at the top.

use crate::ident::auto::Trial;
use crate::ident::FuzzyModel;
use crate::report::input::{BaselineRow, ReportInput, SelectionRow, SelectionSummary, Signal};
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

/// "3 time-blocked fold(s) over the last 45 % of the `data`": what a search's candidates were
/// scored on.
pub fn folds_description(folds: usize, holdout: f64, data: &str) -> String {
    format!(
        "{folds} time-blocked fold(s) over the last {:.0} % of the {data}",
        100.0 * holdout
    )
}

/// How many of the best trials the selection section lists.
pub const SELECTION_ROWS: usize = 10;

/// How sharply the folds chose the delivered trial of `trials` (the one with a
/// [`crate::ident::auto::Selection`]): its fold errors and their mean ± one standard error
/// (how much the error level varies from block to block), how many other scored structures
/// the folds cannot rank below it (paired), and how many lie within that band. `None` when no
/// trial was delivered from the folds' ranking.
pub fn selection_statement(trials: &[Trial]) -> Option<String> {
    let (w, sel) = trials
        .iter()
        .find_map(|t| t.selection.as_ref().map(|s| (t, s)))?;
    let folds: Vec<String> = sel
        .fold_means_pct
        .iter()
        .map(|e| format!("{e:.2}"))
        .collect();
    let mean = w.score().unwrap_or(f64::NAN);
    Some(format!(
        "fold errors {} % (mean {mean:.2} ± {:.2}, one standard error): the error on new data \
         can differ from {mean:.2} % by about that much or more; {} of the {} other scored \
         structures are not beaten by it by one standard error of the paired fold differences \
         (the folds cannot rank them below it), {} lie within {mean:.2} ± {:.2} %",
        folds.join(" / "),
        sel.standard_error_pct,
        sel.not_beaten,
        sel.scored,
        sel.within_one_se,
        sel.standard_error_pct,
    ))
}

/// The report's selection section from a search's `trials` (ranked, best first) scored on
/// `scored_on`: the best [`SELECTION_ROWS`] scored trials and the delivered one (and any passed
/// over) where they are not among them.
pub fn selection_summary(trials: &[Trial], scored_on: &str) -> SelectionSummary {
    let row = |t: &Trial| {
        // The delivered trial's folds as delivered; another trial's fold columns are its own
        // model's errors, its mean as delivered (ranked so).
        let as_delivered = (t.delivered_error_pct.is_some() && t.selection.is_none()).then(|| {
            let outs: Vec<String> = t
                .trivial_outputs
                .iter()
                .map(|j| (j + 1).to_string())
                .collect();
            format!(
                "mean as delivered, with the trivial model on output(s) {}; the fold columns are \
                 the structure's own errors",
                outs.join(", ")
            )
        });
        SelectionRow {
            structure: t.describe(),
            fold_errors_pct: t
                .selection
                .as_ref()
                .map_or_else(|| t.fold_means(), |s| s.fold_means_pct.clone()),
            mean_pct: t.score().unwrap_or(f64::NAN),
            delivered: t.selection.is_some(),
            note: t
                .passed_over
                .as_ref()
                .map(|why| format!("passed over: {why}"))
                .or(as_delivered),
        }
    };
    let scored: Vec<&Trial> = trials.iter().filter(|t| t.score().is_some()).collect();
    let mut rows: Vec<SelectionRow> = scored.iter().take(SELECTION_ROWS).map(|t| row(t)).collect();
    rows.extend(
        scored
            .iter()
            .skip(SELECTION_ROWS)
            .filter(|t| t.selection.is_some() || t.passed_over.is_some())
            .map(|t| row(t)),
    );
    SelectionSummary {
        scored_on: scored_on.to_string(),
        tried: trials.len(),
        failed: trials.len() - scored.len(),
        rows,
        statement: selection_statement(trials).map(|st| format!("The delivered structure's {st}.")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scored linear trial of order `n` with fold errors `folds` (one output).
    fn trial(n: usize, folds: &[f64]) -> Trial {
        let mean = folds.iter().sum::<f64>() / folds.len() as f64;
        serde_json::from_value(serde_json::json!({
            "rules": 1, "s": 2, "hankel": 10, "order": n, "simulation": "shared-state",
            "holdout_error_pct": mean, "error": null,
            "fold_errors_pct": folds.iter().map(|e| vec![*e]).collect::<Vec<_>>(),
        }))
        .unwrap()
    }

    #[test]
    fn the_selection_section_keeps_the_best_and_the_delivered_one() {
        // 14 scored trials, best first; the delivered one is 13th (the fuzzy-over-linear rule
        // or a passed-over winner can put it below the best), the 12th was passed over; one
        // trial failed.
        let mut trials: Vec<Trial> = (0..14)
            .map(|i| trial(i + 1, &[10.0 + i as f64, 11.0 + i as f64]))
            .collect();
        trials[11].passed_over = Some("its free run leaves its range".into());
        trials[12].selection = Some(crate::ident::auto::Selection {
            fold_means_pct: vec![22.0, 23.0],
            standard_error_pct: 0.5,
            not_beaten: 1,
            within_one_se: 2,
            scored: 13,
        });
        let mut failed = trial(20, &[1.0]);
        failed.holdout_error_pct = None;
        failed.error = Some("diverged".into());
        trials.push(failed);
        let s = selection_summary(&trials, "3 folds");
        assert_eq!((s.tried, s.failed), (15, 1));
        let orders: Vec<&str> = s.rows.iter().map(|r| r.structure.as_str()).collect();
        assert_eq!(s.rows.len(), SELECTION_ROWS + 2, "{orders:?}");
        assert!(s.rows[..SELECTION_ROWS].iter().all(|r| !r.delivered));
        let (passed, delivered) = (&s.rows[SELECTION_ROWS], &s.rows[SELECTION_ROWS + 1]);
        assert!(passed.structure.contains("n 12"), "{}", passed.structure);
        assert_eq!(
            passed.note.as_deref(),
            Some("passed over: its free run leaves its range")
        );
        assert!(delivered.delivered && delivered.structure.contains("n 13"));
        // the delivered row carries its fold errors as delivered, and the statement
        assert_eq!(delivered.fold_errors_pct, vec![22.0, 23.0]);
        let st = s.statement.unwrap();
        assert!(
            st.starts_with("The delivered structure's fold errors 22.00 / 23.00 %"),
            "{st}"
        );
        assert!(st.contains("1 of the 13 other scored structures"), "{st}");
    }
}
