//! SVG plots (plotters) and the self-contained HTML report of an identified model.
//!
//! The report shows, for every model, the paper's figures: membership functions of each
//! antecedent variable (Fig. 1, 6), normalised rule activations over time (Fig. 2, 7), Hankel
//! singular values of each rule on a log scale with the chosen order (Fig. 3, 8), measured vs.
//! one-step and free-run model output on training and held-out data (Fig. 4, 9) with their
//! residuals, and the eigenvalues of each rule's A against the unit circle; plus the metrics
//! table, the settings, the data provenance and, for flights, the run summary.
//!
//! # Use
//! Fill a [`ReportInput`] (plain data; see [`input`]) and call [`write_report`], or
//! [`render_html`] for the page as a string. The page is one HTML file with inline CSS and
//! inline SVG: no scripts, no fonts, no URLs, so it opens offline in any browser.
//!
//! # Layout
//! - [`from_model`]: the adapter from the identification core's `FuzzyModel` to a
//!   `ReportInput` (the only file that knows the core's types).
//! - [`input`]: the plain-data [`ReportInput`] and its validation.
//! - [`plots`]: each figure as an SVG string (plotters' SVG backend).
//! - `html`: the page around them.
//! - [`progress`]: indicatif progress bars that hide themselves off a terminal or with `--quiet`.
//! - [`error`]: the error type, [`ReportError`].

use std::path::{Path, PathBuf};

use serde::Serialize;

pub mod error;
pub mod frequency;
pub mod from_model;
mod html;
pub mod input;
pub mod plots;
pub mod progress;

pub use error::ReportError;
pub use from_model::{write_model_report, ReportContext, ReportDataset};
pub use html::{escape, natural_frequency_damping};
pub use input::{
    ActivationSeries, Complex, CurveStyle, DatasetComparison, DatasetRole, KeyValue,
    MembershipCurves, MetricRow, ModelSummary, OutputSeries, Prediction, ReportInput, RuleSummary,
    Signal,
};

/// The sections of the page, in page order. Every section is always present (with a note when
/// it has nothing to show), so readers and tests find them by id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Section {
    /// Headline numbers, notes, channels.
    Summary,
    /// VAF / fit / RMSE table.
    Metrics,
    /// Membership functions (Fig. 1, 6).
    Memberships,
    /// Rule activations over time (Fig. 2, 7).
    Activations,
    /// Hankel singular values (Fig. 3, 8).
    Hankel,
    /// Measured vs. model (Fig. 4, 9).
    Outputs,
    /// Residuals of the predictions.
    Residuals,
    /// Measured and model frequency responses, coherence, step responses.
    Frequency,
    /// Eigenvalues of each rule's A.
    Eigenvalues,
    /// Identification settings.
    Settings,
    /// How a structure search chose the structure.
    Selection,
    /// Data provenance.
    Provenance,
    /// Flight run summary.
    Run,
}

impl Section {
    /// All sections in page order.
    pub const ALL: [Section; 13] = [
        Section::Summary,
        Section::Metrics,
        Section::Memberships,
        Section::Activations,
        Section::Hankel,
        Section::Outputs,
        Section::Residuals,
        Section::Frequency,
        Section::Eigenvalues,
        Section::Settings,
        Section::Selection,
        Section::Provenance,
        Section::Run,
    ];

    /// HTML id of the section element (`<section id="...">`), stable.
    pub fn id(&self) -> &'static str {
        match self {
            Section::Summary => "summary",
            Section::Metrics => "metrics",
            Section::Memberships => "memberships",
            Section::Activations => "activations",
            Section::Hankel => "hankel",
            Section::Outputs => "outputs",
            Section::Residuals => "residuals",
            Section::Frequency => "frequency",
            Section::Eigenvalues => "eigenvalues",
            Section::Settings => "settings",
            Section::Selection => "selection",
            Section::Provenance => "provenance",
            Section::Run => "run",
        }
    }

    /// Heading shown on the page.
    pub fn heading(&self) -> &'static str {
        match self {
            Section::Summary => "At a glance",
            Section::Metrics => "Metrics",
            Section::Memberships => "Membership functions",
            Section::Activations => "Rule activations",
            Section::Hankel => "Hankel singular values",
            Section::Outputs => "Measured vs. model",
            Section::Residuals => "Residuals",
            Section::Frequency => "Frequency response",
            Section::Eigenvalues => "Eigenvalues of A",
            Section::Settings => "Settings",
            Section::Selection => "Structure selection",
            Section::Provenance => "Data provenance",
            Section::Run => "Flight run",
        }
    }
}

/// One rendered figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Stable, file-name-safe id, e.g. `output-roll-training`; the `--svg-dir` file is `<id>.svg`.
    pub id: String,
    /// Section it belongs to.
    pub section: Section,
    /// Short title (also drawn in the SVG).
    pub title: String,
    /// Caption below it on the page: what is drawn, the paper's equation/figure numbers.
    pub caption: String,
    /// The standalone SVG document.
    pub svg: String,
}

/// Draw every figure of the report, in page order within each section.
pub fn render_figures(input: &ReportInput) -> Result<Vec<Figure>, ReportError> {
    input.validate()?;
    let mut ids = plots::IdAllocator::new();
    let mut figs = Vec::new();
    for m in &input.memberships {
        figs.push(plots::membership_figure(m, &mut ids)?);
    }
    for a in &input.activations {
        figs.push(plots::activation_figure(a, &mut ids)?);
    }
    if input
        .rules
        .iter()
        .any(|r| !r.hankel_singular_values.is_empty())
    {
        figs.push(plots::hankel_figure(&input.rules, &mut ids)?);
    }
    let mut residuals = Vec::new();
    for c in &input.comparisons {
        for j in 0..c.outputs.len() {
            let (f, r) = plots::output_figures(c, j, &mut ids)?;
            figs.extend(f);
            residuals.extend(r);
        }
    }
    figs.extend(residuals);
    if let Some(f) = &input.frequency {
        figs.extend(frequency::figures(f)?);
    }
    if input.rules.iter().any(|r| !r.eigenvalues.is_empty()) {
        figs.push(plots::eigenvalue_figure(&input.rules, &mut ids)?);
    }
    Ok(figs)
}

/// The report as one self-contained HTML string (validates the input first).
pub fn render_html(input: &ReportInput) -> Result<String, ReportError> {
    let figs = render_figures(input)?;
    Ok(html::page(input, &figs))
}

/// Where [`write_report`] writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportOptions {
    /// The HTML file (its directory must exist). An existing file is replaced only once the new
    /// page is completely written.
    pub html_path: PathBuf,
    /// Also write each figure as `<dir>/<figure id>.svg` (the directory is created).
    pub svg_dir: Option<PathBuf>,
}

/// A figure as written, for `--json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WrittenFigure {
    /// Figure id.
    pub id: String,
    /// Section it belongs to.
    pub section: Section,
    /// Title.
    pub title: String,
    /// The standalone `.svg` file, when `--svg-dir` was given.
    pub svg_path: Option<PathBuf>,
}

/// What [`write_report`] wrote (the `--json` output of `mavid report`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportOutput {
    /// The HTML file.
    pub html_path: PathBuf,
    /// Its size in bytes.
    pub html_bytes: u64,
    /// Every figure in the page.
    pub figures: Vec<WrittenFigure>,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Write `contents` to `path` through a temporary file in the same directory and a rename, so a
/// reader never sees half a file and an older file survives a failed write.
fn write_atomically(path: &Path, contents: &str) -> Result<(), ReportError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "report".into());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, contents).map_err(io_error(path))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io_error(path)(e)
    })
}

/// Render the report of `input` and write it: the HTML page, and with `svg_dir` each figure as
/// its own SVG. This is the function `mavid identify`, `mavid fly` and `mavid report` call.
pub fn write_report(
    input: &ReportInput,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let figs = render_figures(input)?;
    let page = html::page(input, &figs);
    write_files(&page, &figs, options)
}

/// Write `page` and, with `options.svg_dir`, each of `figs` as its own SVG.
fn write_files(
    page: &str,
    figs: &[Figure],
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let mut written = Vec::with_capacity(figs.len());
    if let Some(dir) = &options.svg_dir {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    for f in figs {
        let svg_path = match &options.svg_dir {
            Some(dir) => {
                let p = dir.join(format!("{}.svg", f.id));
                write_atomically(&p, &f.svg)?;
                Some(p)
            }
            None => None,
        };
        written.push(WrittenFigure {
            id: f.id.clone(),
            section: f.section,
            title: f.title.clone(),
            svg_path,
        });
    }
    write_atomically(&options.html_path, page)?;
    Ok(ReportOutput {
        html_path: options.html_path.clone(),
        html_bytes: page.len() as u64,
        figures: written,
    })
}

/// The current UTC time as `YYYY-MM-DDTHH:MM:SSZ` (for [`ReportInput::generated_at`]).
pub fn utc_timestamp_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    utc_timestamp(secs)
}

/// `secs` since the UNIX epoch as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian, UTC).
pub fn utc_timestamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps() {
        assert_eq!(utc_timestamp(0), "1970-01-01T00:00:00Z");
        // date -u -d @1797212217 → Mon Dec 14 01:36:57 UTC 2026
        assert_eq!(utc_timestamp(1_797_212_217), "2026-12-14T01:36:57Z");
        assert_eq!(utc_timestamp(951_782_400), "2000-02-29T00:00:00Z");
    }

    #[test]
    fn eigenvalue_to_frequency_and_damping() {
        // λ = exp(s Δt) with s = −ζω ± iω√(1−ζ²), ω = 2π·2 Hz, ζ = 0.3, Δt = 0.01 s.
        let (w, z, dt) = (2.0 * std::f64::consts::PI * 2.0, 0.3_f64, 0.01);
        let (re, im) = (-z * w * dt, w * (1.0 - z * z).sqrt() * dt);
        let l = Complex {
            re: re.exp() * im.cos(),
            im: re.exp() * im.sin(),
        };
        let (f, zz) = natural_frequency_damping(l, dt).unwrap();
        assert!((f - 2.0).abs() < 1e-9, "{f}");
        assert!((zz - 0.3).abs() < 1e-9, "{zz}");
        assert!(natural_frequency_damping(Complex { re: 0.0, im: 0.0 }, dt).is_none());
    }
}
