//! The frequency-domain section of the report: per excited axis the measured frequency
//! response (Bode magnitude and phase, log frequency in Hz, dB, degrees) with the band of good
//! coherence shaded and the model's responses overlaid, the coherence below it, the model's step
//! response, the figures a tuner reads off, and a verdict per axis. An axis without an
//! informative band gets its verdict and its coherence plot only (no Bode plot of noise).
//!
//! [`FrequencySection`] is plain data like the rest of [`ReportInput`](super::ReportInput);
//! [`from_analysis`] fills it from a [`crate::freq::Analysis`].

use std::fmt::Write as _;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::html::{escape, num};
use super::input::Signal;
use super::plots::{series_color, series_color_hex, tick_label};
use super::{Figure, ReportError, Section};
use crate::freq::figures::{db, unwrapped_phase_deg, ResponseFigures};
use crate::freq::Analysis;

/// A model's curves on one pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCurve {
    /// Legend label.
    pub label: String,
    /// |H| in dB on the pair's frequencies.
    pub magnitude_db: Vec<Option<f64>>,
    /// Phase in degrees (unwrapped) on the pair's frequencies.
    pub phase_deg: Vec<Option<f64>>,
    /// Step response: times s and values (on-axis pairs of stable models).
    pub step: Option<(Vec<f64>, Vec<f64>)>,
    /// Largest gain / phase error against the measurement where γ² ≥ 0.8.
    pub max_error: Option<(f64, f64)>,
    /// Figures of the model's response: (key, value) rows.
    pub figures: Vec<(String, String)>,
}

/// One on-axis pair as drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrequencyPair {
    /// Input (setpoint).
    pub input: Signal,
    /// Output.
    pub output: Signal,
    /// Estimator: `composite-welch` or `lines`.
    pub estimator: String,
    /// Frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// Measured |H|, dB.
    pub magnitude_db: Vec<Option<f64>>,
    /// Measured phase, degrees (unwrapped).
    pub phase_deg: Vec<Option<f64>>,
    /// Coherence γ².
    pub coherence: Vec<f64>,
    /// Band of good coherence, Hz.
    pub band_hz: Option<(f64, f64)>,
    /// The verdict says this axis is informative (Bode plots drawn).
    pub informative: bool,
    /// Figures of the measured response: (key, value) rows.
    pub figures: Vec<(String, String)>,
    /// The model's curves.
    pub models: Vec<ModelCurve>,
}

/// The section's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FrequencySection {
    /// The dataset analysed (e.g. `training`).
    pub dataset: String,
    /// One verdict line per axis.
    pub verdicts: Vec<(bool, String)>,
    /// The on-axis pairs.
    pub pairs: Vec<FrequencyPair>,
    /// Cross-axis coupling rows.
    pub coupling: Vec<crate::freq::analysis::Coupling>,
    /// Why there is no analysis, or remarks on it.
    pub notes: Vec<String>,
}

fn opt(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

/// The figures of a response as table rows.
pub fn figure_rows(f: &ResponseFigures) -> Vec<(String, String)> {
    let hz = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{} Hz", num(v)));
    let mut rows = vec![
        ("−3 dB bandwidth".to_string(), hz(f.bandwidth_hz)),
        (
            "phase at bandwidth".into(),
            f.phase_at_bandwidth_deg
                .map_or("—".into(), |v| format!("{v:.1}°")),
        ),
        ("−135° crossover".into(), hz(f.phase_crossover_135_hz)),
        ("−180° crossover".into(), hz(f.phase_crossover_180_hz)),
        (
            "equivalent delay".into(),
            f.time_delay_s.map_or("—".into(), |v| {
                format!("{:.1} ms ({})", 1e3 * v, f.time_delay_method.unwrap_or(""))
            }),
        ),
    ];
    rows.push((
        "resonance".into(),
        match (f.resonance_peak_db, f.resonance_hz) {
            (Some(p), Some(h)) => format!("+{p:.1} dB at {} Hz", num(h)),
            _ => "none".into(),
        },
    ));
    rows
}

/// The section from an analysis of dataset `dataset`.
pub fn from_analysis(a: &Analysis, dataset: &str) -> FrequencySection {
    let pairs = a
        .pairs
        .iter()
        .filter(|p| p.on_axis)
        .map(|p| {
            let informative = a
                .axes
                .iter()
                .any(|v| v.input == p.input.name && v.informative);
            let m = &p.measured;
            FrequencyPair {
                input: Signal::new(&p.input.name, &p.input.unit),
                output: Signal::new(&p.output.name, &p.output.unit),
                estimator: p.estimator.to_string(),
                freq_hz: m.freq_hz.clone(),
                magnitude_db: opt(&m.h.iter().map(|h| db(*h)).collect::<Vec<_>>()),
                phase_deg: opt(&unwrapped_phase_deg(&m.h)),
                coherence: m.coherence.clone(),
                band_hz: p.coherent_band_hz,
                informative,
                figures: figure_rows(&p.figures),
                models: p
                    .models
                    .iter()
                    .map(|o| ModelCurve {
                        label: o.label.clone(),
                        magnitude_db: opt(&o.h.iter().map(|h| db(*h)).collect::<Vec<_>>()),
                        phase_deg: opt(&unwrapped_phase_deg(&o.h)),
                        step: o.step_series.clone(),
                        max_error: o.max_gain_error_db.zip(o.max_phase_error_deg),
                        figures: {
                            let mut r = figure_rows(&o.figures);
                            if let Some(s) = &o.step {
                                r.push((
                                    "step: rise / overshoot / settling".into(),
                                    format!(
                                        "{} / {:.1} % / {}",
                                        s.rise_time_s.map_or("—".into(), |v| format!("{v:.3} s")),
                                        s.overshoot_pct,
                                        s.settling_time_s
                                            .map_or("—".into(), |v| format!("{v:.2} s"))
                                    ),
                                ));
                            }
                            r
                        },
                    })
                    .collect(),
            }
        })
        .collect();
    FrequencySection {
        dataset: dataset.to_string(),
        verdicts: a
            .axes
            .iter()
            .map(|v| (v.informative, v.text.clone()))
            .collect(),
        pairs,
        coupling: a.coupling.clone(),
        notes: a.notes.clone(),
    }
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;
const SIZE: (u32, u32) = (960, 300);
const MEASURED: RGBColor = RGBColor(30, 30, 30);
const BAND: RGBColor = RGBColor(227, 244, 234);

fn svg(
    id: &str,
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<String, ReportError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, SIZE).into_drawing_area();
        let e = |e: Box<dyn std::error::Error>| ReportError::Plot {
            figure: id.to_string(),
            message: e.to_string(),
        };
        root.fill(&WHITE).map_err(|x| e(x.into()))?;
        draw(&root).map_err(e)?;
        root.present().map_err(|x| e(x.into()))?;
    }
    Ok(buf)
}

/// Points of a curve with gaps where values are missing.
fn segments(f: &[f64], v: &[Option<f64>]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (x, y) in f.iter().zip(v) {
        match y {
            Some(y) if y.is_finite() => out.last_mut().map(|s| s.push((*x, *y))).unwrap_or(()),
            _ => {
                if out.last().is_some_and(|s| !s.is_empty()) {
                    out.push(Vec::new());
                }
            }
        }
    }
    out.retain(|s| s.len() > 1);
    out
}

struct Curve<'a> {
    label: String,
    color: RGBColor,
    width: u32,
    y: &'a [Option<f64>],
}

/// A log-frequency chart with the coherent band shaded and a legend above it.
/// A chart's id, title and y-axis label.
struct Labels<'a> {
    id: &'a str,
    title: &'a str,
    y: &'a str,
}

fn bode_chart(
    labels: Labels,
    f: &[f64],
    band: Option<(f64, f64)>,
    curves: &[Curve],
    y_fixed: Option<(f64, f64)>,
    hline: Option<f64>,
) -> Result<String, ReportError> {
    let Labels {
        id,
        title,
        y: y_label,
    } = labels;
    let fl = f.first().copied().unwrap_or(0.1).max(1e-4);
    let fh = f.last().copied().unwrap_or(10.0).max(fl * 1.01);
    let all = curves
        .iter()
        .flat_map(|c| c.y.iter().flatten().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = y_fixed.unwrap_or_else(|| {
        let (a, b) = all.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        if a > b {
            (-1.0, 1.0)
        } else {
            let p = ((b - a) * 0.06).max(1.0);
            (a - p, b + p)
        }
    });
    svg(id, |root| {
        root.draw(&Text::new(
            title.to_string(),
            (78, 8),
            ("sans-serif", 17).into_font().style(FontStyle::Bold),
        ))?;
        let mut x = 78;
        for c in curves {
            root.draw(&PathElement::new(
                vec![(x, 40), (x + 22, 40)],
                c.color.stroke_width(c.width + 1),
            ))?;
            root.draw(&Text::new(
                c.label.clone(),
                (x + 28, 33),
                ("sans-serif", 14).into_font(),
            ))?;
            x += 28 + (c.label.chars().count() as i32 * 8) + 18;
        }
        if band.is_some() {
            root.draw(&Rectangle::new([(x, 34), (x + 22, 46)], BAND.filled()))?;
            root.draw(&Text::new(
                "γ² ≥ 0.6".to_string(),
                (x + 28, 33),
                ("sans-serif", 14).into_font(),
            ))?;
        }
        let mut chart = ChartBuilder::on(root)
            .margin_top(56)
            .margin_right(18)
            .margin_bottom(6)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d((fl..fh).log_scale(), lo..hi)?;
        if let Some((a, b)) = band {
            chart.draw_series([Rectangle::new([(a, lo), (b, hi)], BAND.filled())])?;
        }
        chart
            .configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc(y_label)
            .axis_desc_style(("sans-serif", 14))
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()?;
        if let Some(h) = hline {
            chart.draw_series(LineSeries::new(
                [(fl, h), (fh, h)],
                RGBColor(150, 150, 150).stroke_width(1),
            ))?;
        }
        for c in curves {
            for s in segments(f, c.y) {
                chart.draw_series(LineSeries::new(s, c.color.stroke_width(c.width)))?;
            }
        }
        Ok(())
    })
}

/// A model's step response with its index (colour) and curve.
type StepRef<'a> = (usize, &'a ModelCurve, &'a (Vec<f64>, Vec<f64>));

fn step_chart(id: &str, title: &str, p: &FrequencyPair) -> Result<Option<String>, ReportError> {
    let steps: Vec<StepRef> = p
        .models
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.step.as_ref().map(|s| (i, m, s)))
        .collect();
    if steps.is_empty() {
        return Ok(None);
    }
    let t_hi = steps
        .iter()
        .flat_map(|s| s.2 .0.last().copied())
        .fold(1.0, f64::max);
    let (lo, hi) = steps
        .iter()
        .flat_map(|s| s.2 .1.iter().copied())
        .filter(|v| v.is_finite())
        .fold((0.0f64, 1.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = 0.06 * (hi - lo).max(1e-9);
    svg(id, |root| {
        root.draw(&Text::new(
            title.to_string(),
            (78, 8),
            ("sans-serif", 17).into_font().style(FontStyle::Bold),
        ))?;
        let mut x = 78;
        for (i, m, _) in &steps {
            root.draw(&PathElement::new(
                vec![(x, 40), (x + 22, 40)],
                series_color(*i).stroke_width(3),
            ))?;
            root.draw(&Text::new(
                m.label.clone(),
                (x + 28, 33),
                ("sans-serif", 14).into_font(),
            ))?;
            x += 28 + (m.label.chars().count() as i32 * 8) + 18;
        }
        let mut chart = ChartBuilder::on(root)
            .margin_top(56)
            .margin_right(18)
            .margin_bottom(6)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..t_hi, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(format!(
                "{} per unit {}",
                p.output.axis_label(),
                p.input.name
            ))
            .axis_desc_style(("sans-serif", 14))
            .label_style(("sans-serif", 12))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()?;
        chart.draw_series(LineSeries::new(
            [(0.0, 1.0), (t_hi, 1.0)],
            RGBColor(150, 150, 150).stroke_width(1),
        ))?;
        for (i, _, (t, y)) in &steps {
            chart.draw_series(LineSeries::new(
                t.iter().copied().zip(y.iter().copied()),
                series_color(*i).stroke_width(2),
            ))?;
        }
        Ok(())
    })
    .map(Some)
}

fn slug(s: &str) -> String {
    let t: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    t.split('-')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

/// (kind, title, caption, SVG) of one figure.
type Drawn = (&'static str, String, String, String);

/// The Bode magnitude and phase figures of an informative pair.
fn bode_figures(
    p: &FrequencyPair,
    dataset: &str,
    base: &str,
    what: &str,
) -> Result<Vec<Drawn>, ReportError> {
    let band = p.band_hz;
    let mut out = Vec::new();
    let mut mag = vec![Curve {
        label: "measured".into(),
        color: MEASURED,
        width: 2,
        y: &p.magnitude_db,
    }];
    let mut ph = vec![Curve {
        label: "measured".into(),
        color: MEASURED,
        width: 2,
        y: &p.phase_deg,
    }];
    for (i, m) in p.models.iter().enumerate() {
        mag.push(Curve {
            label: m.label.clone(),
            color: series_color(i),
            width: 2,
            y: &m.magnitude_db,
        });
        ph.push(Curve {
            label: m.label.clone(),
            color: series_color(i),
            width: 2,
            y: &m.phase_deg,
        });
    }
    let unit = format!(
        "|H| [dB re 1 {}/{}]",
        blank(&p.output.unit),
        blank(&p.input.unit)
    );
    let t = format!("Bode magnitude of {what}");
    let svg = bode_chart(
        Labels {
            id: &format!("{base}-magnitude"),
            title: &t,
            y: &unit,
        },
        &p.freq_hz,
        band,
        &mag,
        None,
        None,
    )?;
    out.push(("magnitude", t, format!("Measured frequency response |H(f)| ({}) of {what} on {} data, with the model's responses; the shaded band is where the coherence γ² ≥ 0.6.", p.estimator, dataset), svg));
    let t = format!("Bode phase of {what}");
    let svg = bode_chart(
        Labels {
            id: &format!("{base}-phase"),
            title: &t,
            y: "phase [deg]",
        },
        &p.freq_hz,
        band,
        &ph,
        None,
        Some(-180.0),
    )?;
    out.push((
        "phase",
        t,
        "Phase of H(f), unwrapped from the lowest frequency; the grey line is −180°.".into(),
        svg,
    ));
    Ok(out)
}

/// The section's figures: per pair Bode magnitude, phase and coherence (magnitude and phase only
/// when informative) and the step response when a model is there.
pub fn figures(s: &FrequencySection) -> Result<Vec<Figure>, ReportError> {
    let mut out = Vec::new();
    for p in &s.pairs {
        let base = format!("freq-{}-{}", slug(&p.input.name), slug(&p.output.name));
        let what = format!("{} → {}", p.input.name, p.output.name);
        let band = p.band_hz;
        let mut fig = |kind: &str, title: String, caption: String, svg: String| {
            out.push(Figure {
                id: format!("{base}-{kind}"),
                section: Section::Frequency,
                title,
                caption,
                svg,
            });
        };
        if p.informative {
            for (kind, title, caption, svg) in bode_figures(p, &s.dataset, &base, &what)? {
                fig(kind, title, caption, svg);
            }
        }
        let coh: Vec<Option<f64>> = p.coherence.iter().map(|g| Some(*g)).collect();
        let t = format!("Coherence of {what}");
        let curves = [Curve {
            label: "γ²".into(),
            color: MEASURED,
            width: 2,
            y: &coh,
        }];
        let svg = bode_chart(
            Labels {
                id: &format!("{base}-coherence"),
                title: &t,
                y: "coherence γ² [-]",
            },
            &p.freq_hz,
            band,
            &curves,
            Some((0.0, 1.02)),
            Some(0.6),
        )?;
        fig("coherence", t, "Coherence γ²(f) = |G_xy|²/(G_xx·G_yy): the fraction of the output's power explained linearly by the input; the grey line is 0.6.".into(), svg);
        let t = format!("Step response of {what}");
        if let Some(svg) = step_chart(&format!("{base}-step"), &t, p)? {
            fig("step", t, "The model's response to a unit step of the input, from rest (grey: the unit level).".into(), svg);
        }
    }
    Ok(out)
}

fn blank(u: &str) -> &str {
    if u.is_empty() {
        "-"
    } else {
        u
    }
}

/// The section's HTML around its figures (`figs`: the page's numbered figures).
pub(crate) fn section_html(
    out: &mut String,
    s: Option<&FrequencySection>,
    figs: &[(usize, &Figure)],
    render_fig: impl Fn(&mut String, &Figure, usize),
) {
    let _ = writeln!(
        out,
        "<section id=\"{}\">\n<h2>{}</h2>\n<p class=\"lead\">Measured frequency response from each setpoint to its axis (Welch H1 with composite windows, or the excited lines of a multisine), its coherence and the model's response over the same frequencies. Figures over the band where γ² ≥ 0.6.</p>",
        Section::Frequency.id(),
        escape(Section::Frequency.heading())
    );
    let Some(s) = s else {
        out.push_str("<p class=\"none\">No frequency-domain analysis was made for this report.</p>\n</section>\n");
        return;
    };
    if !s.notes.is_empty() {
        out.push_str("<div class=\"notes\"><ul>\n");
        for n in &s.notes {
            let _ = writeln!(out, "<li>{}</li>", escape(n));
        }
        out.push_str("</ul></div>\n");
    }
    out.push_str("<ul class=\"verdicts\">\n");
    for (ok, v) in &s.verdicts {
        let _ = writeln!(
            out,
            "<li class=\"{}\" data-informative=\"{ok}\">{}</li>",
            if *ok { "good" } else { "warn" },
            escape(v)
        );
    }
    out.push_str("</ul>\n");
    for p in &s.pairs {
        let _ = writeln!(
            out,
            "<h3>{} → {}</h3>",
            escape(&p.input.name),
            escape(&p.output.name)
        );
        figures_table(out, p);
        for (n, f) in figs.iter().filter(|(_, f)| {
            f.section == Section::Frequency
                && f.id.starts_with(&format!(
                    "freq-{}-{}-",
                    slug(&p.input.name),
                    slug(&p.output.name)
                ))
        }) {
            render_fig(out, f, *n);
        }
    }
    if !s.coupling.is_empty() {
        out.push_str("<h3>Cross-axis coupling</h3>\n<table>\n<tr><th>input</th><th>output</th><th class=\"num\">peak |H| [dB]</th><th class=\"num\">at [Hz]</th><th class=\"num\">re on-axis [dB]</th></tr>\n");
        let o = |v: Option<f64>| v.map_or("—".to_string(), num);
        for c in &s.coupling {
            let _ = writeln!(out, "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>", escape(&c.input), escape(&c.output), o(c.peak_db), o(c.at_hz), o(c.relative_db));
        }
        out.push_str("</table>\n");
    }
    out.push_str("</section>\n");
}

fn figures_table(out: &mut String, p: &FrequencyPair) {
    out.push_str("<table class=\"freq-figures\">\n<tr><th></th><th>measured</th>");
    for (i, m) in p.models.iter().enumerate() {
        let _ = write!(
            out,
            "<th><span class=\"swatch\" style=\"background:{}\"></span>{}</th>",
            series_color_hex(i),
            escape(&m.label)
        );
    }
    out.push_str("</tr>\n");
    let mut keys: Vec<String> = p.figures.iter().map(|(k, _)| k.clone()).collect();
    for m in &p.models {
        for (k, _) in &m.figures {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    keys.push("max error vs measured (γ² ≥ 0.8)".into());
    for k in &keys {
        let cell = |rows: &[(String, String)]| {
            rows.iter()
                .find(|(a, _)| a == k)
                .map_or("—".to_string(), |(_, v)| v.clone())
        };
        let _ = write!(
            out,
            "<tr><th>{}</th><td>{}</td>",
            escape(k),
            escape(&cell(&p.figures))
        );
        for m in &p.models {
            let v = if k.starts_with("max error") {
                m.max_error
                    .map_or("—".into(), |(g, ph)| format!("{g:.2} dB / {ph:.1}°"))
            } else {
                cell(&m.figures)
            };
            let _ = write!(out, "<td>{}</td>", escape(&v));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
}

/// Write the section alone as an HTML page (`mavid analyze`), and with `options.svg_dir` each
/// figure as `<dir>/<id>.svg`; returns what was written, as [`super::write_report`] does.
pub fn write_page(
    title: &str,
    s: &FrequencySection,
    options: &super::ReportOptions,
) -> Result<super::ReportOutput, ReportError> {
    let figs = figures(s)?;
    let page = super::html::frequency_page(title, s, &figs);
    super::write_files(&page, &figs, options)
}
