//! `mavid validate model.json DATA.csv [--predictions pred.csv]`: metrics per output, one-step
//! and free-run, and optionally the predictions themselves.

use crate::cli::out::say;
use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;

use super::Global;
use mavid::data::open::OpenOptions;
use mavid::ident::initial::InitialState;
use mavid::ident::{self, FuzzyModel};
use mavid::job::Source;

/// Flags of `mavid validate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model JSON written by `mavid identify`.
    pub model: PathBuf,
    /// Data file (CSV) with the model's input and output channels.
    pub data: PathBuf,
    /// Sample time in seconds when the CSV has no `t`/`time` column.
    #[arg(long)]
    pub sample_time: Option<f64>,
    /// Write, per sample, each measured output beside its one-step and free-run prediction.
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// Initial state of the free run: `estimate` (least squares on the first samples of this
    /// data, as MATLAB's `compare`), `zero`, or `model` (the state estimated on the training
    /// data: for the training data itself).
    #[arg(long, default_value = "estimate")]
    pub x0: InitialState,
    /// Print JSON (stable keys, docs/identification.md).
    #[arg(long)]
    pub json: bool,
}

/// Run `mavid validate`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.model)
        .with_context(|| format!("reading {}", args.model.display()))?;
    let model = FuzzyModel::from_json(&text)
        .with_context(|| format!("loading {}", args.model.display()))?;
    let names = |c: &[mavid::data::Channel]| c.iter().map(|x| x.name.clone()).collect::<Vec<_>>();
    let source = Source::new(
        &args.data,
        OpenOptions {
            csv_sample_time: args.sample_time,
            ..OpenOptions::default()
        },
    );
    let data = source
        .load_channels(&names(&model.inputs), &names(&model.outputs))
        .with_context(|| format!("loading {}", args.data.display()))?;
    if (data.sample_time - model.sample_time).abs() > 1e-6 * model.sample_time {
        tracing::warn!(
            "the data's sample time {} s differs from the model's {} s",
            data.sample_time,
            model.sample_time
        );
    }
    let v = mavid::job::evaluate(&model, &data, args.x0)?.validation;
    let baselines = {
        let (inputs, outputs) = (names(&model.inputs), names(&model.outputs));
        let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let outputs: Vec<&str> = outputs.iter().map(String::as_str).collect();
        mavid::job::baseline::of_validation(&data, &inputs, &outputs, (&model, &v))
    };
    let stability = ident::stability::summary(&model);
    if let Some(p) = &args.predictions {
        write_predictions(p, &model, &data, &v)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if args.json {
        let out = json!({
            "model_file": args.model.display().to_string(),
            "data_file": args.data.display().to_string(),
            "samples": v.measured.nrows(),
            "first_sample": v.first_sample,
            "x0": args.x0.as_str(),
            "one_step": v.one_step,
            "free_run": v.free_run,
            "free_run_error": v.free_run_error,
            "stability": stability,
            "predictions_file": args.predictions.as_ref().map(|p| p.display().to_string()),
            "baselines": baselines.to_json(),
        });
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    super::identify::print_metrics(
        &format!(
            "{} on {} ({} samples, metrics from sample {}, free run from x0 = {}):",
            args.model.display(),
            args.data.display(),
            v.measured.nrows(),
            v.first_sample,
            args.x0.as_str()
        ),
        &v.one_step,
        &v.free_run,
        v.free_run_error.as_deref(),
    );
    super::identify::print_baselines(&baselines);
    say!("stability: {}", stability.description);
    if let Some(p) = &args.predictions {
        say!("predictions written to {}", p.display());
    }
    Ok(())
}

fn write_predictions(
    path: &std::path::Path,
    model: &FuzzyModel,
    data: &mavid::data::Dataset,
    v: &ident::Validation,
) -> anyhow::Result<()> {
    let f = std::fs::File::create(path)?;
    let mut w = std::io::BufWriter::new(f);
    let mut header = vec!["t".to_string()];
    for o in &model.outputs {
        header.push(o.name.clone());
        header.push(format!("{}_one_step", o.name));
        header.push(format!("{}_free_run", o.name));
    }
    writeln!(w, "{}", header.join(","))?;
    let n = v.measured.nrows();
    for k in 0..n {
        write!(w, "{}", data.start_time + k as f64 * data.sample_time)?;
        for j in 0..model.outputs.len() {
            let one = v.one_step_prediction[(k, j)];
            let free = v
                .free_run_prediction
                .as_ref()
                .map_or(f64::NAN, |p| p[(k, j)]);
            let fmt = |x: f64| {
                if x.is_finite() {
                    format!("{x}")
                } else {
                    String::new()
                }
            };
            write!(w, ",{},{},{}", v.measured[(k, j)], fmt(one), fmt(free))?;
        }
        writeln!(w)?;
    }
    w.flush()?;
    Ok(())
}
