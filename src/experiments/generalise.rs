//! Does the default `identify --auto` generalise? Every DaISy set against its best published
//! simulation error, and real ArduCopter flight logs against the trivial model
//! "attitude = its setpoint, delayed" — data the defaults were not developed on.
//!
//! DaISy protocol (`../shared/data/README.md`): each channel's mean over the whole file
//! removed, `--auto` with the default grid on the identification part (the structure is
//! chosen on folds of it), the free run on the validation part from the initial state
//! estimated there (`--x0 estimate`), error % = 100·(1/m)·Σ_i ‖y_i − ŷ_i‖/‖y_i‖.
//!
//! Flight logs: `--preset attitude --rate 20`, `--auto` on the first 70 %, the free run on
//! the last 30 % from x0 estimated there; per axis the VAF of the model, of the trivial model
//! (delay chosen on the first 70 %) and of the best linear model of the same search, and the
//! model's residual variance as a fraction of the trivial model's.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{During, ExperimentError, Result};
use crate::data::open::OpenOptions;
use crate::ident::auto::folds::rows;
use crate::ident::auto::AutoSettings;
use crate::ident::initial::InitialState;
use crate::job::baseline::Baseline;
use crate::job::{AutoSearch, Identified, Job, Search, Source};

/// A DaISy set: file, inputs, outputs, identification rows, validation rows and the best
/// published error (Favoreel et al. 1998, Table 4; `../shared/data/README.md`).
pub struct Set {
    /// File name in the DaISy folder.
    pub file: &'static str,
    /// Inputs r.
    pub inputs: usize,
    /// Outputs m.
    pub outputs: usize,
    /// Identification rows 0..ident.
    pub ident: usize,
    /// Validation rows.
    pub validation: (usize, usize),
    /// Best published simulation error, percent.
    pub best_published: f64,
}

const fn set(
    file: &'static str,
    inputs: usize,
    outputs: usize,
    ident: usize,
    validation: (usize, usize),
    best_published: f64,
) -> Set {
    Set {
        file,
        inputs,
        outputs,
        ident,
        validation,
        best_published,
    }
}

/// Every DaISy set of `../shared/data/daisy` (ball_and_beam is validated on its
/// identification data: it is too short to split).
pub const ALL_SETS: [Set; 10] = [
    set("ball_and_beam.csv", 1, 1, 1000, (0, 1000), 72.35),
    set("cd_player_arm.csv", 2, 2, 1500, (1500, 2048), 18.00),
    set("cstr.csv", 1, 2, 3000, (3000, 3979), 55.61),
    set("dryer.csv", 1, 1, 750, (750, 1000), 7.51),
    set("dryer2.csv", 3, 3, 600, (600, 867), 49.23),
    set("evaporator.csv", 3, 3, 5000, (5000, 6305), 37.42),
    set("heat_exchanger.csv", 1, 1, 3000, (3000, 4000), 32.57),
    set("ph_neutralization.csv", 2, 1, 1500, (1500, 2001), 100.00),
    set("robot_arm.csv", 1, 1, 800, (800, 1024), 3.53),
    set("thermic_wall.csv", 2, 1, 1000, (1000, 1680), 14.82),
];

/// One DaISy row.
#[derive(Debug, Clone, Serialize)]
pub struct DaisyRow {
    /// File name.
    pub set: String,
    /// The `--auto` model's validation error, percent (`None`: its free run diverged).
    pub mavid_error_pct: Option<f64>,
    /// The best linear model of the same search (the model itself when it is linear).
    pub best_linear_error_pct: Option<f64>,
    /// Best published error, percent.
    pub published_error_pct: f64,
    /// How much of the model's validation error is a constant offset: the mean over outputs
    /// of bias²/RMSE² of its free run, percent ([`crate::ident::OutputMetrics::offset_share`]).
    pub offset_share_pct: Option<f64>,
    /// The structure chosen.
    pub structure: String,
    /// `--auto` warned that its folds barely ranked the candidates
    /// ([`Identified::selection_unranked`]).
    pub selection_warned: bool,
    /// Seconds of the identification.
    pub seconds: f64,
}

/// One flight-log axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisRow {
    /// Output channel.
    pub output: String,
    /// Free-run VAF of the model on the last 30 %, percent (`None`: diverged).
    pub mavid_vaf_pct: Option<f64>,
    /// The best linear model of the same search (the model itself when it is linear).
    pub best_linear_vaf_pct: Option<f64>,
    /// The trivial model.
    pub trivial_vaf_pct: Option<f64>,
    /// The model's residual variance over the trivial model's (1 − VAF ratio).
    pub residual_ratio: Option<f64>,
    /// The result is the trivial model on this axis (the search found nothing better).
    pub trivial_chosen: bool,
    /// `--auto` warned that its folds barely ranked the candidates on this axis
    /// ([`Identified::selection_unranked_on`]).
    pub selection_warned: bool,
}

/// One flight log.
#[derive(Debug, Clone, Serialize)]
pub struct LogRow {
    /// File name.
    pub log: String,
    /// Samples at 20 Hz.
    pub samples: usize,
    /// Per axis.
    pub axes: Vec<AxisRow>,
    /// The structure chosen.
    pub structure: String,
    /// Seconds of the identification.
    pub seconds: f64,
    /// Why the log gave no figures, if it did not.
    pub error: Option<String>,
}

fn auto_job(inputs: Vec<String>, outputs: Vec<String>) -> Job {
    Job {
        inputs,
        outputs,
        search: Search::Auto(Box::new(AutoSearch {
            settings: AutoSettings::default(),
            select: None,
            affine: false,
        })),
        x0: InitialState::Estimate,
    }
}

/// The structure the job chose, one line (the method named where it is a subspace one).
fn structure(r: &Identified) -> String {
    let m = &r.model;
    let signals = m.tracking.as_ref().map_or("plain", |t| t.signals.as_str());
    let method = match m.settings.method {
        crate::ident::Method::Okid => String::new(),
        other => format!(", {other}"),
    };
    // A decoupled model is an ordinary one-rule model: its orders per axis are in its trial.
    let axes = r
        .trials
        .iter()
        .flatten()
        .find(|t| {
            t.holdout_error_pct.is_some()
                && t.rules == m.rules.len()
                && t.order == m.order
                && t.s == m.settings.s
                && t.method == m.settings.method
                && t.signals.as_str() == signals
        })
        .filter(|t| !t.axis_orders.is_empty())
        .map_or(String::new(), |t| {
            let o: Vec<String> = t
                .axis_orders
                .iter()
                .enumerate()
                .map(|(j, n)| match t.axis_method(j) {
                    crate::ident::Method::Fir => format!("fir{}", n + 1),
                    _ => n.to_string(),
                })
                .collect();
            format!(", decoupled {}", o.join("+"))
        });
    format!(
        "{} rule(s), n {}, s {}, {signals}{method}{axes}",
        m.rules.len(),
        m.order,
        m.settings.s
    )
}

/// The DaISy row of `set` from folder `dir`.
pub fn daisy_row(dir: &Path, set: &Set) -> Result<DaisyRow> {
    let data = super::daisy::load_file(dir, set.file)?;
    let inputs: Vec<String> = (1..=set.inputs).map(|i| format!("u{i}")).collect();
    let outputs: Vec<String> = (1..=set.outputs).map(|i| format!("y{i}")).collect();
    let ident_part = rows(&data, 0, set.ident);
    let val = rows(&data, set.validation.0, set.validation.1 - set.validation.0);
    let t0 = std::time::Instant::now();
    let r = auto_job(inputs, outputs)
        .run(&ident_part, Some(&val))
        .during(set.file)?;
    let seconds = t0.elapsed().as_secs_f64();
    let held = r.held_out.as_ref().map(|h| &h.validation.free_run);
    let err = |m: &[crate::ident::OutputMetrics]| {
        (!m.is_empty()).then(|| m.iter().map(|m| m.rel_err_pct).sum::<f64>() / m.len() as f64)
    };
    let mavid = held.and_then(|m| err(m));
    let offset_share_pct = held
        .filter(|m| !m.is_empty())
        .map(|m| 100.0 * m.iter().map(|m| m.offset_share()).sum::<f64>() / m.len() as f64);
    let linear: Vec<_> = r
        .baselines
        .rows
        .iter()
        .filter(|b| b.baseline == Baseline::Linear)
        .map(|b| b.metrics.clone())
        .collect();
    let best_linear = if r.model.rules.len() == 1 {
        mavid
    } else {
        err(&linear)
    };
    Ok(DaisyRow {
        set: set.file.to_string(),
        mavid_error_pct: mavid,
        best_linear_error_pct: best_linear,
        published_error_pct: set.best_published,
        offset_share_pct,
        structure: structure(&r),
        selection_warned: r.selection_unranked(),
        seconds,
    })
}

/// The rows of every DaISy set in `dir`.
pub fn daisy_rows(dir: &Path) -> Result<Vec<DaisyRow>> {
    ALL_SETS.iter().map(|s| daisy_row(dir, s)).collect()
}

/// The flight-log folder: `given`, `$MAVID_SHARED_DATA/flight-logs`, `../shared/data/flight-logs`
/// (from the working directory, then from the crate), the first that holds a log
/// ([`flight_logs`]).
pub fn logs_dir(given: Option<&Path>) -> Option<PathBuf> {
    super::shared_data_dir("flight-logs", given, |p| !flight_logs(p).is_empty())
}

/// The ArduCopter DataFlash logs (`*.BIN`) in `dir`, sorted.
pub fn flight_logs(dir: &Path) -> Vec<PathBuf> {
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bin")))
        .collect();
    logs.sort();
    logs
}

/// The row of one flight log (a log that cannot be read or identified gives a row with its
/// error, not a failure of the whole benchmark).
pub fn log_row(path: &Path) -> LogRow {
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let t0 = std::time::Instant::now();
    let mut row = LogRow {
        log: name,
        samples: 0,
        axes: Vec::new(),
        structure: String::new(),
        seconds: 0.0,
        error: None,
    };
    match identify_log(path) {
        Ok((samples, r)) => {
            row.samples = samples;
            row.structure = structure(&r);
            row.axes = axes(&r);
        }
        Err(e) => row.error = Some(e.to_string()),
    }
    row.seconds = t0.elapsed().as_secs_f64();
    row
}

fn identify_log(path: &Path) -> Result<(usize, Identified)> {
    let what = path.display().to_string();
    let source = Source::new(
        path,
        OpenOptions {
            preset: Some("attitude".into()),
            rate: 20.0,
            ..Default::default()
        },
    );
    let loaded = source
        .load()
        .map_err(|e| ExperimentError::Empty(format!("{what}: {e}")))?;
    let n = loaded.dataset.len();
    let (train, val) = crate::ident::split_dataset(&loaded.dataset, 0.7).during(&what)?;
    let r = auto_job(loaded.inputs, loaded.outputs)
        .run(&train, Some(&val))
        .during(&what)?;
    Ok((n, r))
}

fn axes(r: &Identified) -> Vec<AxisRow> {
    let trivial: Vec<String> = r.trivial_outputs().into_iter().map(|t| t.0).collect();
    let model = r.held_out.as_ref().map(|h| &h.validation.free_run);
    let vaf_of = |kind: Baseline, out: &str| {
        r.baselines
            .rows
            .iter()
            .find(|b| b.baseline == kind && b.output == out)
            .map(|b| b.metrics.vaf_pct)
    };
    r.model
        .outputs
        .iter()
        .map(|c| {
            let out = c.name.as_str();
            let mine = model.and_then(|m| m.iter().find(|m| m.name == out).map(|m| m.vaf_pct));
            let triv = vaf_of(Baseline::Trivial, out);
            let linear = if r.model.rules.len() == 1 {
                mine
            } else {
                vaf_of(Baseline::Linear, out)
            };
            AxisRow {
                output: out.to_string(),
                mavid_vaf_pct: mine,
                best_linear_vaf_pct: linear,
                trivial_vaf_pct: triv,
                residual_ratio: match (mine, triv) {
                    (Some(a), Some(b)) if b < 100.0 => Some((100.0 - a) / (100.0 - b)),
                    _ => None,
                },
                trivial_chosen: trivial.iter().any(|t| t == out),
                selection_warned: r.selection_unranked_on(out),
            }
        })
        .collect()
}

/// The rows of every ArduCopter log in `dir`.
pub fn log_rows(dir: &Path) -> Vec<LogRow> {
    flight_logs(dir).iter().map(|p| log_row(p)).collect()
}
