//! `mavid report model.json DATASET -o report.html [--svg-dir DIR] [--json]`: the HTML report of
//! a model evaluated on a dataset (see docs/report.md).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use super::Global;
use mavid::data::Dataset;
use mavid::ident::FuzzyModel;
use mavid::report::from_model::{from_model, ReportContext, ReportDataset};
use mavid::report::progress::Progress;
use mavid::report::{
    utc_timestamp_now, write_report, DatasetRole, MetricRow, ReportInput, ReportOptions,
    ReportOutput, WrittenFigure,
};

/// Role of the main DATASET in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RoleArg {
    /// The model was estimated on it.
    Training,
    /// Not used for estimation (validation data).
    HeldOut,
}

/// Flags of `mavid report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model JSON written by `mavid identify` or `mavid fly`.
    pub model: PathBuf,
    /// Dataset CSV with the model's input and output channels.
    pub dataset: PathBuf,
    /// The HTML file to write.
    #[arg(short = 'o', long = "output", default_value = "report.html")]
    pub output: PathBuf,
    /// Also write every figure as `DIR/<figure id>.svg`.
    #[arg(long, value_name = "DIR")]
    pub svg_dir: Option<PathBuf>,
    /// Treat the first FRACTION of DATASET as training data and the rest as held-out
    /// (the same split as `mavid identify --split`).
    #[arg(long, value_name = "FRACTION")]
    pub split: Option<f64>,
    /// What DATASET is (ignored with --split).
    #[arg(long, value_enum, default_value = "training")]
    pub role: RoleArg,
    /// More held-out datasets to validate on (repeatable).
    #[arg(long = "validate-on", value_name = "CSV")]
    pub validate_on: Vec<PathBuf>,
    /// Sample time in seconds for CSV files without a time column.
    #[arg(long, value_name = "SECONDS")]
    pub sample_time: Option<f64>,
    /// Flight run summary to include; default: run.json beside the model, if there is one.
    #[arg(long, value_name = "RUN_JSON")]
    pub run_json: Option<PathBuf>,
    /// Page title.
    #[arg(long)]
    pub title: Option<String>,
    /// Initial state of the free runs: `estimate` (least squares on the first samples of each
    /// dataset), `zero`, or `model` (the training data's estimated state).
    #[arg(long, default_value = "estimate")]
    pub x0: mavid::ident::initial::InitialState,
    /// Print what was written as JSON (keys documented in docs/report.md).
    #[arg(long)]
    pub json: bool,
}

/// `--json` output of `mavid report`.
#[derive(Debug, Serialize)]
struct JsonOut<'a> {
    html_path: &'a Path,
    html_bytes: u64,
    figures: &'a [WrittenFigure],
    datasets: Vec<JsonDataset>,
    metrics: &'a [MetricRow],
    notes: &'a [String],
}

#[derive(Debug, Serialize)]
struct JsonDataset {
    name: String,
    role: DatasetRole,
    samples: usize,
    source: String,
}

fn load_dataset(path: &Path, sample_time: Option<f64>) -> anyhow::Result<Dataset> {
    mavid::data::csv::read_csv(path, sample_time)
        .with_context(|| format!("cannot read the dataset {}", path.display()))
}

/// A dataset of the report: its name, its role and the data.
type Owned = (String, DatasetRole, Dataset);

/// Run `mavid report`.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let model = load_model(&args.model)?;
    let owned = load_datasets(&args)?;
    let run_summary = load_run_summary(&args)?;
    if let Some(dir) = &args.svg_dir {
        if dir.is_file() {
            bail!("--svg-dir {} is a file; give a directory", dir.display());
        }
    }
    let progress = Progress::spinner("evaluating the model", global.quiet || args.json);
    let input = evaluate(&args, &model, &owned, run_summary)?;
    progress.set_message("drawing the report");
    let out = write_report(
        &input,
        &ReportOptions {
            html_path: args.output.clone(),
            svg_dir: args.svg_dir.clone(),
        },
    )?;
    progress.clear();
    let text = if args.json {
        json_text(&out, &owned, &input)?
    } else {
        summary_text(&args, &out, &input)
    };
    crate::cli::out::print_out(&text)
}

/// Read and parse the model file.
fn load_model(path: &Path) -> anyhow::Result<FuzzyModel> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the model {}", path.display()))?;
    FuzzyModel::from_json(&text)
        .with_context(|| format!("{} is not a usable mavid model", path.display()))
}

/// DATASET (whole, or split with --split) and the --validate-on datasets, named and in order.
fn load_datasets(args: &Args) -> anyhow::Result<Vec<Owned>> {
    let main = load_dataset(&args.dataset, args.sample_time)?;
    let mut owned: Vec<Owned> = Vec::new();
    match args.split {
        Some(f) => {
            let (a, b) = mavid::ident::split_dataset(&main, f)
                .with_context(|| format!("cannot split {} at {f}", args.dataset.display()))?;
            owned.push(("training".into(), DatasetRole::Training, a));
            owned.push(("held-out".into(), DatasetRole::HeldOut, b));
        }
        None => {
            let role = match args.role {
                RoleArg::Training => DatasetRole::Training,
                RoleArg::HeldOut => DatasetRole::HeldOut,
            };
            owned.push((role.as_str().into(), role, main));
        }
    }
    for (i, p) in args.validate_on.iter().enumerate() {
        let name = if args.validate_on.len() == 1 && !owned.iter().any(|o| o.0 == "held-out") {
            "held-out".to_string()
        } else {
            format!("held-out {}", i + 1)
        };
        owned.push((
            name,
            DatasetRole::HeldOut,
            load_dataset(p, args.sample_time)?,
        ));
    }
    Ok(owned)
}

/// The flight run summary: --run-json, else run.json beside the model if there is one.
fn load_run_summary(args: &Args) -> anyhow::Result<Option<serde_json::Value>> {
    let run_json = match &args.run_json {
        Some(p) => Some(p.clone()),
        None => args
            .model
            .parent()
            .map(|d| d.join("run.json"))
            .filter(|p| p.is_file()),
    };
    Ok(match &run_json {
        Some(p) => {
            let t = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the run summary {}", p.display()))?;
            Some(serde_json::from_str(&t).with_context(|| format!("{} is not JSON", p.display()))?)
        }
        None => None,
    })
}

/// Evaluate the model on every dataset: the report's input.
fn evaluate(
    args: &Args,
    model: &FuzzyModel,
    owned: &[Owned],
    run_summary: Option<serde_json::Value>,
) -> anyhow::Result<ReportInput> {
    let datasets: Vec<ReportDataset> = owned
        .iter()
        .map(|(name, role, data)| ReportDataset {
            validation: None,
            name,
            role: *role,
            data,
        })
        .collect();
    let ctx = ReportContext {
        title: args.title.clone(),
        model_path: Some(args.model.display().to_string()),
        generated_at: Some(utc_timestamp_now()),
        run_summary,
        extra_provenance: Vec::new(),
        notes: Vec::new(),
        x0: args.x0,
        selection: None,
    };
    let mut input = from_model(model, &datasets, &ctx)?;
    add_baselines(model, owned, args.x0, &mut input)?;
    Ok(input)
}

/// The baselines beside the model (docs/identification.md, "Baselines") on the first held-out
/// dataset, else on the first dataset; chosen there as `mavid validate` does (the trivial
/// delay and the mean from its first half).
fn add_baselines(
    model: &FuzzyModel,
    owned: &[Owned],
    x0: mavid::ident::initial::InitialState,
    input: &mut ReportInput,
) -> anyhow::Result<()> {
    let Some((name, _, data)) = owned
        .iter()
        .find(|o| o.1 == DatasetRole::HeldOut)
        .or(owned.first())
    else {
        return Ok(());
    };
    let inputs: Vec<&str> = model.inputs.iter().map(|c| c.name.as_str()).collect();
    let outputs: Vec<&str> = model.outputs.iter().map(|c| c.name.as_str()).collect();
    let v = mavid::job::evaluate(model, data, x0)?.validation;
    let b = mavid::job::baseline::of_validation(data, &inputs, &outputs, (model, &v));
    mavid::job::report::add_baselines(input, &b, name);
    Ok(())
}

/// The `--json` document (keys documented in docs/report.md), with its final newline.
fn json_text(out: &ReportOutput, owned: &[Owned], input: &ReportInput) -> anyhow::Result<String> {
    let j = JsonOut {
        html_path: &out.html_path,
        html_bytes: out.html_bytes,
        figures: &out.figures,
        datasets: owned
            .iter()
            .map(|(name, role, d)| JsonDataset {
                name: name.clone(),
                role: *role,
                samples: d.len(),
                source: d.provenance.clone(),
            })
            .collect(),
        metrics: &input.metrics,
        notes: &input.notes,
    };
    let mut text = serde_json::to_string_pretty(&j)?;
    text.push('\n');
    Ok(text)
}

/// The text summary: what was written, the metrics table and the notes.
fn summary_text(args: &Args, out: &ReportOutput, input: &ReportInput) -> String {
    let mut text = String::new();
    let _ = writeln!(
        text,
        "wrote {} ({} figures, {:.0} kB)",
        out.html_path.display(),
        out.figures.len(),
        out.html_bytes as f64 / 1024.0
    );
    if let Some(dir) = &args.svg_dir {
        let _ = writeln!(
            text,
            "wrote {} SVG files to {}",
            out.figures.len(),
            dir.display()
        );
    }
    for m in &input.metrics {
        let _ = writeln!(
            text,
            "  {:<10} {:<16} {:<9} VAF {:>7.2} %  fit {:>7.2} %  RMSE {:.4} {}",
            m.dataset,
            m.output.name,
            m.prediction.as_str(),
            m.vaf_pct,
            m.fit_pct,
            m.rmse,
            m.output.unit
        );
    }
    for n in &input.notes {
        let _ = writeln!(text, "  note: {n}");
    }
    text
}
