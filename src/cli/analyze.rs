//! `mavid analyze DATA [--inputs ..] [--outputs ..] [--model model.json]`: the frequency-domain
//! analysis of a dataset or log (docs/analyze.md): per axis the measured frequency response,
//! its coherence and verdict, the figures a tuner reads off, the model's response overlaid;
//! prints them and writes the frequency-domain section as an HTML page.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use super::data_args::DataArgs;
use super::Global;
use mavid::freq::response::named_point;
use mavid::freq::{analyze, Analysis, AnalyzeSettings, Estimator};
use mavid::ident::FuzzyModel;
use mavid::report::frequency::{from_analysis, write_page};
use mavid::report::{ReportOptions, WrittenFigure};

/// Flags of `mavid analyze`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset CSV or log (tlog, ULog, DataFlash, CSV with a time column).
    pub data: PathBuf,
    #[command(flatten)]
    pub select: DataArgs,
    /// A model to overlay (model.json); its channels are analysed when none are named.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Estimator: `auto` (excited lines for a multisine, composite Welch otherwise), `welch`,
    /// `lines`.
    #[arg(long, default_value = "auto", value_parser = parse_estimator)]
    pub estimator: Estimator,
    /// Welch window lengths in seconds, comma-separated (default: up to five from half the
    /// record down by halves).
    #[arg(long, value_delimiter = ',', value_name = "SECONDS")]
    pub windows: Vec<f64>,
    /// An operating point of a fuzzy model, `VAR=VALUE[,VAR=VALUE...]` (repeatable; default:
    /// the rule centres).
    #[arg(long = "at", value_name = "VAR=VALUE,...")]
    pub at: Vec<String>,
    /// The band the excitation meant to cover, `LO..HI` Hz, for the verdict.
    #[arg(long, value_name = "LO..HI")]
    pub band: Option<String>,
    /// The HTML page of the frequency-domain section.
    #[arg(short = 'o', long = "output", default_value = "analysis.html")]
    pub output: PathBuf,
    /// Also write every figure as `DIR/<figure id>.svg`.
    #[arg(long, value_name = "DIR")]
    pub svg_dir: Option<PathBuf>,
    /// Also write the plain Welch spectra of every pair (one window: the first of --windows,
    /// else half the record; half overlapped; Hann; mean removed) as CSV, for checking against
    /// other tools (scipy.signal.csd/coherence).
    #[arg(long, value_name = "CSV")]
    pub spectra: Option<PathBuf>,
    /// Print JSON (stable keys, docs/analyze.md).
    #[arg(long)]
    pub json: bool,
}

/// Write the plain Welch spectra of every input × output pair of `d` to `path`.
fn write_spectra(
    path: &Path,
    d: &mavid::data::Dataset,
    inputs: &[String],
    outputs: &[String],
    segment_len: usize,
) -> anyhow::Result<()> {
    use mavid::freq::spectra::{welch, WelchSettings};
    let col = |n: &str| -> anyhow::Result<Vec<f64>> {
        let j = d.index_of(n).with_context(|| format!("no channel `{n}`"))?;
        Ok(d.values.column(j).iter().copied().collect())
    };
    let mut o = String::from("input,output,freq_hz,gxx,gyy,gxy_re,gxy_im,h1_re,h1_im,coherence\n");
    for i in inputs {
        let x = col(i)?;
        for j in outputs {
            let y = col(j)?;
            let s = welch(
                &x,
                &y,
                1.0 / d.sample_time,
                &WelchSettings::half_overlap(segment_len),
            )?;
            let (h, g) = (s.h1(), s.coherence());
            for k in 0..s.freq_hz.len() {
                let _ = writeln!(
                    o,
                    "{i},{j},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                    s.freq_hz[k],
                    s.gxx[k],
                    s.gyy[k],
                    s.gxy[k].re,
                    s.gxy[k].im,
                    h[k].re,
                    h[k].im,
                    g[k]
                );
            }
        }
    }
    std::fs::write(path, o).with_context(|| format!("writing {}", path.display()))
}

fn parse_estimator(s: &str) -> Result<Estimator, String> {
    match s {
        "auto" => Ok(Estimator::Auto),
        "welch" => Ok(Estimator::Welch),
        "lines" => Ok(Estimator::Lines),
        o => Err(format!("unknown estimator `{o}` (auto, welch, lines)")),
    }
}

fn parse_band(s: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = s
        .split_once("..")
        .with_context(|| format!("--band `{s}`: expected LO..HI in Hz, e.g. 0.2..5"))?;
    let (a, b): (f64, f64) = (a.trim().parse()?, b.trim().parse()?);
    if !(a > 0.0 && b > a) {
        bail!("--band `{s}`: need 0 < LO < HI");
    }
    Ok((a, b))
}

fn parse_point(
    model: &FuzzyModel,
    s: &str,
) -> anyhow::Result<mavid::freq::response::OperatingPoint> {
    let mut pairs = Vec::new();
    for part in s.split(',') {
        let (n, v) = part
            .split_once('=')
            .with_context(|| format!("--at `{s}`: expected VAR=VALUE, e.g. yaw_cmd-yaw=0.2"))?;
        let v: f64 = v
            .trim()
            .parse()
            .with_context(|| format!("--at `{s}`: `{v}` is not a number"))?;
        pairs.push((n.trim().to_string(), v));
    }
    Ok(named_point(model, &pairs)?)
}

/// `--json` output of `mavid analyze`.
#[derive(Debug, Serialize)]
struct JsonOut<'a> {
    data: &'a Path,
    inputs: &'a [String],
    outputs: &'a [String],
    #[serde(flatten)]
    analysis: &'a Analysis,
    html_path: &'a Path,
    figures: &'a [WrittenFigure],
}

/// Run `mavid analyze`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let model = match &args.model {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(FuzzyModel::from_json(&text).with_context(|| format!("loading {}", p.display()))?)
        }
        None => None,
    };
    let mut opts = args.select.options();
    if opts.preset.is_none() && opts.inputs.is_empty() && opts.outputs.is_empty() {
        let Some(m) = &model else {
            bail!("name the channels to analyse: --inputs and --outputs, --preset attitude or sysid, or --model");
        };
        opts.inputs = m
            .inputs
            .iter()
            .map(|c| c.name.clone())
            .filter(|n| n != mavid::ident::AFFINE_INPUT)
            .collect();
        opts.outputs = m.outputs.iter().map(|c| c.name.clone()).collect();
    }
    let opened = mavid::data::open(&args.data, &opts)
        .with_context(|| format!("reading {}", args.data.display()))?;
    if opened.inputs.is_empty() || opened.outputs.is_empty() {
        bail!("an analysis needs at least one input and one output channel");
    }
    let fs = 1.0 / opened.dataset.sample_time;
    let settings = AnalyzeSettings {
        estimator: args.estimator,
        windows: (!args.windows.is_empty()).then(|| {
            args.windows
                .iter()
                .map(|w| (w * fs).round() as usize)
                .collect()
        }),
        points: match &model {
            Some(m) => args
                .at
                .iter()
                .map(|s| parse_point(m, s))
                .collect::<anyhow::Result<_>>()?,
            None if !args.at.is_empty() => bail!("--at needs --model"),
            None => Vec::new(),
        },
        intended_band_hz: args.band.as_deref().map(parse_band).transpose()?,
        step_duration_s: None,
    };
    let a = analyze(
        &opened.dataset,
        &opened.inputs,
        &opened.outputs,
        model.as_ref(),
        &settings,
    )
    .with_context(|| format!("analysing {}", args.data.display()))?;
    if let Some(p) = &args.spectra {
        let l = settings
            .windows
            .as_ref()
            .and_then(|w| w.first().copied())
            .unwrap_or(opened.dataset.len() / 2);
        write_spectra(p, &opened.dataset, &opened.inputs, &opened.outputs, l)?;
    }
    let section = from_analysis(&a, &args.data.display().to_string());
    let title = format!("Frequency response: {}", args.data.display());
    let written = write_page(
        &title,
        &section,
        &ReportOptions {
            html_path: args.output.clone(),
            svg_dir: args.svg_dir.clone(),
        },
    )
    .with_context(|| format!("writing {}", args.output.display()))?;
    if args.json {
        let j = JsonOut {
            data: &args.data,
            inputs: &opened.inputs,
            outputs: &opened.outputs,
            analysis: &a,
            html_path: &written.html_path,
            figures: &written.figures,
        };
        return crate::cli::out::print_out(&format!("{}\n", serde_json::to_string_pretty(&j)?));
    }
    crate::cli::out::print_out(&text(&a, &written.html_path, written.figures.len()))
}

fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("—".into(), |v| format!("{v:.3} {unit}"))
}

/// The text output: verdicts, then per on-axis pair its figures (and the model's).
fn text(a: &Analysis, html: &Path, figures: usize) -> String {
    let mut o = String::new();
    for v in &a.axes {
        let _ = writeln!(o, "{}", v.text);
    }
    for p in a.pairs.iter().filter(|p| p.on_axis) {
        let f = &p.figures;
        let _ = writeln!(
            o,
            "{} -> {} ({}): bandwidth {}, phase there {}, -135° at {}, -180° at {}, delay {}, resonance {}",
            p.input.name,
            p.output.name,
            p.estimator,
            fmt_opt(f.bandwidth_hz, "Hz"),
            f.phase_at_bandwidth_deg.map_or("—".into(), |v| format!("{v:.1}°")),
            fmt_opt(f.phase_crossover_135_hz, "Hz"),
            fmt_opt(f.phase_crossover_180_hz, "Hz"),
            f.time_delay_s.map_or("—".into(), |v| format!("{:.1} ms", 1e3 * v)),
            match (f.resonance_peak_db, f.resonance_hz) {
                (Some(d), Some(h)) => format!("+{d:.1} dB at {h:.2} Hz"),
                _ => "none".into(),
            }
        );
        for m in &p.models {
            let _ = writeln!(
                o,
                "  {}: bandwidth {}, max error {} / {} where γ² ≥ 0.8{}",
                m.label,
                fmt_opt(m.figures.bandwidth_hz, "Hz"),
                m.max_gain_error_db
                    .map_or("—".into(), |v| format!("{v:.2} dB")),
                m.max_phase_error_deg
                    .map_or("—".into(), |v| format!("{v:.1}°")),
                m.step.as_ref().map_or(String::new(), |s| format!(
                    ", step: rise {}, overshoot {:.1} %, settling {}",
                    fmt_opt(s.rise_time_s, "s"),
                    s.overshoot_pct,
                    fmt_opt(s.settling_time_s, "s")
                ))
            );
        }
    }
    for c in &a.coupling {
        if let (Some(p), Some(f)) = (c.peak_db, c.at_hz) {
            let _ = writeln!(
                o,
                "coupling {} -> {}: {p:.1} dB at {f:.2} Hz{}",
                c.input,
                c.output,
                c.relative_db
                    .map_or(String::new(), |r| format!(" ({r:.1} dB re on-axis)"))
            );
        }
    }
    for n in &a.notes {
        let _ = writeln!(o, "note: {n}");
    }
    let _ = writeln!(o, "wrote {} ({figures} figures)", html.display());
    o
}
