//! The figures of the report, drawn with plotters' SVG backend into strings.
//!
//! Every plot has labelled axes with units and a legend row above the plotting area (so the
//! legend never hides data). Long time series are thinned for drawing by keeping, in each of at
//! most [`MAX_BUCKETS`] consecutive buckets of samples, the minimum and the maximum (so peaks and
//! the envelope survive); the numbers in the metrics table always use every sample. Non-finite
//! values are drawn as gaps. When a prediction leaves the range of the measured data by far
//! (a diverging free run), the y axis keeps the measured range and the prediction is clipped at
//! the border; the figure's caption says so.

use std::borrow::Cow;
use std::error::Error;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::input::{
    ActivationSeries, CurveStyle, DatasetComparison, MembershipCurves, RuleSummary,
};
use super::{Figure, ReportError, Section};

/// At most this many buckets of samples per drawn line (each bucket gives ≤ 2 points).
pub const MAX_BUCKETS: usize = 1000;

/// At most about this many dots per fuzzy set in a membership scatter plot (every k-th sample
/// is drawn when there are more).
pub const MAX_SCATTER: usize = 1500;

type DrawResult = Result<(), Box<dyn Error>>;

const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 17;
const LABEL_PX: u32 = 14;
const TICK_PX: u32 = 12;
const LEGEND_ROW_PX: i32 = 22;

/// Okabe–Ito colours (distinguishable with the common colour-vision deficiencies).
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(120, 120, 120), // grey
];
const MEASURED: RGBColor = RGBColor(30, 30, 30);
const ONE_STEP: RGBColor = PALETTE[0];
const FREE_RUN: RGBColor = PALETTE[1];
const GRID_LIGHT: RGBColor = RGBColor(238, 238, 238);
const GRID_BOLD: RGBColor = RGBColor(215, 215, 215);
const AXIS_GREY: RGBColor = RGBColor(150, 150, 150);

/// Colour of series `i` (rules, fuzzy sets) in every figure, so rule 2 is always the same colour.
pub fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Hex form `#rrggbb` of [`series_color`], for the HTML tables.
pub fn series_color_hex(i: usize) -> String {
    let c = series_color(i);
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

fn plot_error(figure: &str, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        figure: figure.to_string(),
        message: e.to_string(),
    }
}

/// Draw into an SVG string of `size` pixels.
fn render_svg(
    id: &str,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<String, ReportError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(id, e))?;
        draw(&root).map_err(|e| plot_error(id, e))?;
        root.present().map_err(|e| plot_error(id, e))?;
    }
    Ok(buf)
}

/// How a legend entry is drawn.
#[derive(Clone, Copy)]
enum Mark {
    Line(u32),
    Dot,
    Shape(usize),
}

/// A legend row drawn at the top of the figure below the title, left-aligned with the plot.
fn draw_legend(
    root: &DrawingArea<SVGBackend, Shift>,
    x0: i32,
    y: i32,
    items: &[(String, RGBColor, Mark)],
) -> DrawResult {
    let font = (FONT, LABEL_PX).into_font().color(&BLACK);
    let (width, _) = root.dim_in_pixel();
    let mut x = x0;
    let mut row_y = y;
    for (label, color, mark) in items {
        // Crude width estimate of the label (the browser picks the font): 0.56 em per char.
        let text_w = (label.chars().count() as f64 * LABEL_PX as f64 * 0.53).ceil() as i32;
        if x + 28 + text_w > width as i32 - 10 && x > x0 {
            x = x0;
            row_y += LEGEND_ROW_PX;
        }
        match mark {
            Mark::Line(w) => root.draw(&PathElement::new(
                vec![(x, row_y), (x + 22, row_y)],
                color.stroke_width(*w + 1),
            ))?,
            Mark::Dot => root.draw(&Circle::new((x + 11, row_y), 4, color.filled()))?,
            Mark::Shape(s) => draw_shape_px(root, (x + 11, row_y), *s, *color)?,
        }
        root.draw(&Text::new(
            label.clone(),
            (x + 28, row_y - (LABEL_PX as i32) / 2),
            font.clone(),
        ))?;
        x += 28 + text_w + 18;
    }
    Ok(())
}

/// Rows the legend needs (same estimate as [`draw_legend`]).
fn legend_rows(width: u32, x0: i32, labels: &[String]) -> i32 {
    let mut x = x0;
    let mut rows = 1;
    for label in labels {
        let text_w = (label.chars().count() as f64 * LABEL_PX as f64 * 0.53).ceil() as i32;
        if x + 28 + text_w > width as i32 - 10 && x > x0 {
            x = x0;
            rows += 1;
        }
        x += 28 + text_w + 18;
    }
    rows
}

/// Draw marker shape `s` (0 circle, 1 cross, 2 triangle, 3 square, then again) at pixel `p`.
fn draw_shape_px(
    root: &DrawingArea<SVGBackend, Shift>,
    p: (i32, i32),
    s: usize,
    color: RGBColor,
) -> DrawResult {
    let style = color.stroke_width(2);
    match s % 4 {
        0 => root.draw(&Circle::new(p, 5, style))?,
        1 => root.draw(&Cross::new(p, 5, style))?,
        2 => root.draw(&TriangleMarker::new(p, 6, style))?,
        _ => root.draw(&Rectangle::new(
            [(p.0 - 4, p.1 - 4), (p.0 + 4, p.1 + 4)],
            style,
        ))?,
    }
    Ok(())
}

/// The same shapes at chart coordinates `pts`.
fn draw_shapes<DB, CT>(
    chart: &mut ChartContext<DB, CT>,
    pts: &[(f64, f64)],
    s: usize,
    color: RGBColor,
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    CT: plotters::coord::CoordTranslate<From = (f64, f64)>,
{
    let style = color.stroke_width(2);
    match s % 4 {
        0 => chart.draw_series(pts.iter().map(|p| Circle::new(*p, 5, style)))?,
        1 => chart.draw_series(pts.iter().map(|p| Cross::new(*p, 5, style)))?,
        2 => chart.draw_series(pts.iter().map(|p| TriangleMarker::new(*p, 6, style)))?,
        _ => chart.draw_series(
            pts.iter()
                .map(|p| EmptyElement::at(*p) + Rectangle::new([(-4, -4), (4, 4)], style)),
        )?,
    };
    Ok(())
}

/// Smallest and largest finite value, if any.
pub fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Widen `(lo, hi)` by `frac` of its span on both sides; a zero span becomes ±(|lo|·0.1 or 1).
fn pad((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span > 0.0 && span.is_finite() {
        (lo - frac * span, hi + frac * span)
    } else {
        let d = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - d, hi + d)
    }
}

/// Thin `(x[k], y[k])` for drawing: split at non-finite values into segments and keep, in each
/// bucket of ⌈n / max_buckets⌉ consecutive samples, the minimum and maximum in time order.
pub fn decimate(x: &[f64], y: &[f64], max_buckets: usize) -> Vec<Vec<(f64, f64)>> {
    let n = x.len().min(y.len());
    let bucket = n.div_ceil(max_buckets.max(1)).max(1);
    let mut segments = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start + bucket).min(n);
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        let flush =
            |lo: &mut Option<usize>, hi: &mut Option<usize>, cur: &mut Vec<(f64, f64)>| match (
                lo.take(),
                hi.take(),
            ) {
                (Some(a), Some(b)) if a != b => {
                    let (first, second) = if a < b { (a, b) } else { (b, a) };
                    cur.push((x[first], y[first]));
                    cur.push((x[second], y[second]));
                }
                (Some(a), _) => cur.push((x[a], y[a])),
                _ => {}
            };
        for k in start..end {
            if !(x[k].is_finite() && y[k].is_finite()) {
                flush(&mut lo, &mut hi, &mut current);
                if !current.is_empty() {
                    segments.push(std::mem::take(&mut current));
                }
                continue;
            }
            if lo.is_none_or(|i| y[k] < y[i]) {
                lo = Some(k);
            }
            if hi.is_none_or(|i| y[k] > y[i]) {
                hi = Some(k);
            }
        }
        flush(&mut lo, &mut hi, &mut current);
        start = end;
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

/// Thin `(x[k], y[k])` by averaging: one point (mean x, mean y of the finite samples) per bucket
/// of ⌈n / max_buckets⌉ consecutive samples; a bucket without finite samples breaks the line.
pub fn decimate_mean(x: &[f64], y: &[f64], max_buckets: usize) -> Vec<Vec<(f64, f64)>> {
    let n = x.len().min(y.len());
    let bucket = n.div_ceil(max_buckets.max(1)).max(1);
    if bucket == 1 {
        return decimate(x, y, max_buckets);
    }
    let mut segments = Vec::new();
    let mut current = Vec::new();
    for start in (0..n).step_by(bucket) {
        let end = (start + bucket).min(n);
        let (mut sx, mut sy, mut count) = (0.0, 0.0, 0usize);
        for k in start..end {
            if x[k].is_finite() && y[k].is_finite() {
                sx += x[k];
                sy += y[k];
                count += 1;
            }
        }
        if count == 0 {
            if !current.is_empty() {
                segments.push(std::mem::take(&mut current));
            }
        } else {
            current.push((sx / count as f64, sy / count as f64));
        }
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

/// One line of a time-series chart.
struct LineSpec<'a> {
    label: String,
    color: RGBColor,
    width: u32,
    x: &'a [f64],
    y: Cow<'a, [f64]>,
    /// Whether this line decides the y range (measured data does; predictions may not).
    sets_range: bool,
    /// Thin long series by the mean of each bucket (activations) instead of its min and max.
    mean: bool,
}

/// How the y axis of a time-series chart is chosen.
enum YAxis {
    /// From the data (see [`line_chart`]).
    Auto,
    /// Fixed limits.
    Fixed(f64, f64),
}

/// A chart of lines over a shared x axis. Returns the SVG and whether any point was clipped.
///
/// With [`YAxis::Auto`], the range covers every line unless that is more than 4× the span of
/// the lines with `sets_range`; then it covers those (padded 25 %) and others are clipped.
#[allow(clippy::too_many_arguments)]
fn line_chart(
    id: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    size: (u32, u32),
    lines: &[LineSpec],
    y_axis: YAxis,
    zero_line: bool,
) -> Result<(String, bool), ReportError> {
    let x_range = finite_range(lines.iter().flat_map(|l| l.x.iter().copied()))
        .map(|(lo, hi)| {
            if hi > lo {
                (lo, hi)
            } else {
                pad((lo, hi), 0.0)
            }
        })
        .unwrap_or((0.0, 1.0));
    let (y_lo, y_hi, clip) = y_limits(lines, y_axis);
    let (prepared, clipped) = thinned_lines(lines, clip, y_lo, y_hi);
    let labels: Vec<String> = lines.iter().map(|l| l.label.clone()).collect();
    let left = 78;
    let rows = legend_rows(size.0, left, &labels);
    let svg = render_svg(id, size, |root| {
        root.draw(&Text::new(
            title.to_string(),
            (left, 8),
            (FONT, TITLE_PX).into_font().style(FontStyle::Bold),
        ))?;
        let items: Vec<(String, RGBColor, Mark)> = lines
            .iter()
            .map(|l| (l.label.clone(), l.color, Mark::Line(l.width)))
            .collect();
        draw_legend(root, left, 40, &items)?;
        let top = 30 + LEGEND_ROW_PX * rows;
        let mut chart = ChartBuilder::on(root)
            .margin_top(top as u32)
            .margin_right(18)
            .margin_bottom(6)
            .x_label_area_size(44)
            .y_label_area_size(left as u32 - 6)
            .build_cartesian_2d(x_range.0..x_range.1, y_lo..y_hi)?;
        configure_mesh(&mut chart, x_label, y_label)?;
        if zero_line && y_lo < 0.0 && y_hi > 0.0 {
            chart.draw_series(LineSeries::new(
                [(x_range.0, 0.0), (x_range.1, 0.0)],
                AXIS_GREY.stroke_width(1),
            ))?;
        }
        for (l, segs) in lines.iter().zip(&prepared) {
            for seg in segs {
                chart.draw_series(LineSeries::new(
                    seg.iter().copied(),
                    l.color.stroke_width(l.width),
                ))?;
            }
        }
        Ok(())
    })?;
    Ok((svg, clipped))
}

/// The y limits of [`line_chart`] and whether lines must be clipped to them.
fn y_limits(lines: &[LineSpec], y_axis: YAxis) -> (f64, f64, bool) {
    match y_axis {
        YAxis::Fixed(lo, hi) => (lo, hi, false),
        YAxis::Auto => {
            let all = finite_range(lines.iter().flat_map(|l| l.y.iter().copied()));
            let base = finite_range(
                lines
                    .iter()
                    .filter(|l| l.sets_range)
                    .flat_map(|l| l.y.iter().copied()),
            );
            match (all, base) {
                (Some(a), Some(b)) if (a.1 - a.0) > 4.0 * (b.1 - b.0).max(f64::MIN_POSITIVE) => {
                    let (lo, hi) = pad(b, 0.25);
                    (lo, hi, true)
                }
                (Some(a), _) => {
                    let (lo, hi) = pad(a, 0.05);
                    (lo, hi, false)
                }
                (None, _) => (-1.0, 1.0, false),
            }
        }
    }
}

/// The drawn points of one line: segments between gaps.
type Segments = Vec<Vec<(f64, f64)>>;

/// Every line thinned for drawing and, with `clip`, clamped to [y_lo, y_hi]; also whether any
/// point was clamped.
fn thinned_lines(lines: &[LineSpec], clip: bool, y_lo: f64, y_hi: f64) -> (Vec<Segments>, bool) {
    let mut clipped = false;
    let prepared: Vec<Segments> = lines
        .iter()
        .map(|l| {
            let mut segs = if l.mean {
                decimate_mean(l.x, &l.y, MAX_BUCKETS)
            } else {
                decimate(l.x, &l.y, MAX_BUCKETS)
            };
            if clip {
                for seg in &mut segs {
                    for p in seg.iter_mut() {
                        if p.1 < y_lo || p.1 > y_hi {
                            clipped = true;
                            p.1 = p.1.clamp(y_lo, y_hi);
                        }
                    }
                }
            }
            segs
        })
        .collect();
    (prepared, clipped)
}

fn configure_mesh<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    x_label: &str,
    y_label: &str,
) -> DrawResult
where
    X: plotters::coord::ranged1d::Ranged<ValueType = f64>
        + plotters::coord::ranged1d::ValueFormatter<f64>,
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>
        + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .light_line_style(GRID_LIGHT)
        .bold_line_style(GRID_BOLD)
        .axis_style(AXIS_GREY)
        .max_light_lines(1)
        .x_labels(8)
        .y_labels(7)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .draw()?;
    Ok(())
}

/// Tick label: at most 4 decimals, trailing zeros dropped (`20`, `0.25`, `-1.5`), scientific
/// notation for very large or small magnitudes.
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".into();
    }
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let t = format!("{v:.4}");
    let t = t.trim_end_matches('0').trim_end_matches('.');
    if t == "-0" {
        "0".into()
    } else {
        t.to_string()
    }
}

fn slug(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    let t = out.trim_matches('-').to_string();
    if t.is_empty() {
        "x".into()
    } else {
        t
    }
}

/// Figure ids are unique within a report: `base`, then `base-2`, `base-3`, ...
pub(crate) struct IdAllocator(std::collections::HashMap<String, usize>);

impl IdAllocator {
    pub(crate) fn new() -> Self {
        Self(std::collections::HashMap::new())
    }

    pub(crate) fn id(&mut self, parts: &[&str]) -> String {
        let base = parts.iter().map(|p| slug(p)).collect::<Vec<_>>().join("-");
        let n = self.0.entry(base.clone()).or_insert(0);
        *n += 1;
        if *n == 1 {
            base
        } else {
            format!("{base}-{n}")
        }
    }
}

/// Membership functions of one antecedent variable (paper eq. 7; Fig. 1 and 6).
pub(crate) fn membership_figure(
    m: &MembershipCurves,
    ids: &mut IdAllocator,
) -> Result<Figure, ReportError> {
    let id = ids.id(&["membership", &m.variable, &m.axis.name]);
    let size = (470, 330);
    let x_range = finite_range(m.x.iter().copied())
        .map(|r| pad(r, 0.03))
        .unwrap_or((0.0, 1.0));
    let labels = m.set_labels.clone();
    let left = 70;
    let rows = legend_rows(size.0, left, &labels);
    let title = match m.style {
        CurveStyle::Line => format!("Membership functions of {}", m.variable),
        CurveStyle::Points => format!("Memberships of {} vs {}", m.variable, m.axis.name),
    };
    let svg = render_svg(&id, size, |root| {
        root.draw(&Text::new(
            title.clone(),
            (left, 8),
            (FONT, TITLE_PX).into_font().style(FontStyle::Bold),
        ))?;
        let mark = match m.style {
            CurveStyle::Line => Mark::Line(2),
            CurveStyle::Points => Mark::Dot,
        };
        let items: Vec<_> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| (l.clone(), series_color(i), mark))
            .collect();
        draw_legend(root, left, 40, &items)?;
        let top = 30 + LEGEND_ROW_PX * rows;
        let mut chart = ChartBuilder::on(root)
            .margin_top(top as u32)
            .margin_right(18)
            .margin_bottom(6)
            .x_label_area_size(44)
            .y_label_area_size(left as u32 - 6)
            .build_cartesian_2d(x_range.0..x_range.1, 0.0..1.05)?;
        configure_mesh(&mut chart, &m.axis.axis_label(), "membership μ [-]")?;
        for (i, mu) in m.memberships.iter().enumerate() {
            let color = series_color(i);
            match m.style {
                CurveStyle::Line => {
                    let mut pts: Vec<(f64, f64)> =
                        m.x.iter()
                            .copied()
                            .zip(mu.iter().copied())
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .collect();
                    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
                }
                CurveStyle::Points => {
                    let stride = m.x.len().div_ceil(MAX_SCATTER).max(1);
                    chart.draw_series(
                        m.x.iter()
                            .zip(mu.iter())
                            .step_by(stride)
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .map(|(x, y)| Circle::new((*x, *y), 2, color.mix(0.7).filled())),
                    )?;
                }
            }
            if let Some(c) = m.centres.get(i).filter(|c| c.is_finite()) {
                chart.draw_series(LineSeries::new(
                    [(*c, 0.0), (*c, 1.05)],
                    color.mix(0.6).stroke_width(1),
                ))?;
            }
        }
        Ok(())
    })?;
    let centres = if m.centres.is_empty() {
        String::new()
    } else {
        " Thin vertical lines mark the cluster centres projected on this axis.".to_string()
    };
    let how = match m.style {
        CurveStyle::Line => "Curves over a grid of the variable.",
        CurveStyle::Points => {
            "One dot per training sample: the membership of the whole antecedent vector, drawn \
             against this component."
        }
    };
    Ok(Figure {
        id,
        section: Section::Memberships,
        title,
        caption: format!(
            "Membership degree μ of each fuzzy set of {} against {} (paper eq. 7, Fig. 1/6). {how}{centres}",
            m.variable,
            m.axis.axis_label()
        ),
        svg,
    })
}

/// Normalised rule activations over time (paper eq. 3; Fig. 2 and 7).
pub(crate) fn activation_figure(
    a: &ActivationSeries,
    ids: &mut IdAllocator,
) -> Result<Figure, ReportError> {
    let id = ids.id(&["activations", &a.dataset]);
    let lines: Vec<LineSpec> = a
        .activations
        .iter()
        .enumerate()
        .map(|(i, g)| LineSpec {
            label: a.rule_labels[i].clone(),
            color: series_color(i),
            width: 1,
            x: &a.time_s,
            y: Cow::Borrowed(g.as_slice()),
            sets_range: true,
            mean: true,
        })
        .collect();
    let title = format!("Normalised rule activations — {}", a.dataset);
    let n = a.time_s.len();
    let bucket = n.div_ceil(MAX_BUCKETS);
    let averaged = if bucket > 1 {
        format!(
            " Drawn as means over windows of {bucket} samples ({} s) to stay readable.",
            tick_label(bucket as f64 * (a.time_s[n - 1] - a.time_s[0]) / (n - 1) as f64)
        )
    } else {
        String::new()
    };
    let (svg, _) = line_chart(
        &id,
        &title,
        "time [s]",
        "activation γ [-]",
        (960, 320),
        &lines,
        YAxis::Fixed(0.0, 1.05),
        false,
    )?;
    Ok(Figure {
        id,
        section: Section::Activations,
        title,
        caption: format!(
            "Normalised degree of activation γⁱ(z_k) of each rule over the {} data (paper eq. 3, \
             Fig. 2/7); at every instant the activations sum to 1.{}",
            a.dataset, averaged
        ),
        svg,
    })
}

/// Hankel singular values of every rule on a log scale, chosen order marked (Fig. 3 and 8).
pub(crate) fn hankel_figure(
    rules: &[RuleSummary],
    ids: &mut IdAllocator,
) -> Result<Figure, ReportError> {
    let id = ids.id(&["hankel-singular-values"]);
    let size = (720, 400);
    let axes = HankelAxes::of(rules);
    let mut labels: Vec<String> = rules.iter().map(|r| r.label.clone()).collect();
    labels.push("chosen order n".into());
    let left = 78;
    let rows = legend_rows(size.0, left, &labels);
    let title = "Hankel singular values of each rule".to_string();
    let svg = render_svg(&id, size, |root| {
        root.draw(&Text::new(
            title.clone(),
            (left, 8),
            (FONT, TITLE_PX).into_font().style(FontStyle::Bold),
        ))?;
        let mut items: Vec<_> = rules
            .iter()
            .enumerate()
            .map(|(i, r)| (r.label.clone(), series_color(i), Mark::Shape(i)))
            .collect();
        items.push(("chosen order n".into(), BLACK, Mark::Line(1)));
        draw_legend(root, left, 40, &items)?;
        let top = 30 + LEGEND_ROW_PX * rows;
        draw_hankel_chart(root, rules, &axes, top, left)
    })?;
    let orders: Vec<String> = rules
        .iter()
        .map(|r| format!("{}: n = {}", r.label, r.order))
        .collect();
    Ok(Figure {
        id,
        section: Section::Hankel,
        title,
        caption: format!(
            "Singular values σⱼ of each rule's Hankel matrix H(0), largest first, on a log scale \
             (paper eq. 32, Fig. 3/8). The vertical line sits between the kept and the discarded \
             values ({}). Zero singular values cannot be drawn on a log scale and are left out.",
            orders.join("; ")
        ),
        svg,
    })
}

/// The axes of [`hankel_figure`]: the number of singular values (x) and the log-scale y limits
/// around the positive ones.
struct HankelAxes {
    count: usize,
    lo: f64,
    hi: f64,
}

impl HankelAxes {
    fn of(rules: &[RuleSummary]) -> Self {
        let count = rules
            .iter()
            .map(|r| r.hankel_singular_values.len())
            .max()
            .unwrap_or(0)
            .max(1);
        let positive = finite_range(
            rules
                .iter()
                .flat_map(|r| r.hankel_singular_values.iter().copied())
                .filter(|v| *v > 0.0),
        );
        let (lo, hi) = positive.map_or((1e-3, 1.0), |(lo, hi)| (lo / 3.0, hi * 3.0));
        let hi = if hi > lo { hi } else { lo * 10.0 };
        Self { count, lo, hi }
    }
}

/// The chart of [`hankel_figure`] below the legend: each rule's singular values as a line
/// with markers, and the chosen order as a vertical line (one shared line, labelled, when all
/// rules have the same order).
fn draw_hankel_chart(
    root: &DrawingArea<SVGBackend, Shift>,
    rules: &[RuleSummary],
    axes: &HankelAxes,
    top: i32,
    left: i32,
) -> DrawResult {
    let (count, lo, hi) = (axes.count, axes.lo, axes.hi);
    let same_order = rules.windows(2).all(|w| w[0].order == w[1].order);
    let mut chart = ChartBuilder::on(root)
        .margin_top(top as u32)
        .margin_right(18)
        .margin_bottom(6)
        .x_label_area_size(44)
        .y_label_area_size(left as u32 - 6)
        .build_cartesian_2d(0.5..count as f64 + 0.5, (lo..hi).log_scale())?;
    let int_label = |v: &f64| {
        if (v - v.round()).abs() < 1e-9 && *v >= 1.0 {
            format!("{}", v.round() as i64)
        } else {
            String::new()
        }
    };
    let sci = |v: &f64| format!("{v:.0e}");
    chart
        .configure_mesh()
        .x_desc("index j of the singular value σⱼ")
        .y_desc("σⱼ [-] (log scale)")
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .light_line_style(GRID_LIGHT)
        .bold_line_style(GRID_BOLD)
        .axis_style(AXIS_GREY)
        .max_light_lines(1)
        .x_labels(count.min(25))
        .x_label_formatter(&int_label)
        .y_label_formatter(&sci)
        .draw()?;
    let vline = |chart: &mut ChartContext<_, _>, x: f64, color: RGBColor| -> DrawResult {
        chart.draw_series(LineSeries::new([(x, lo), (x, hi)], color.stroke_width(1)))?;
        Ok(())
    };
    for (i, r) in rules.iter().enumerate() {
        let color = series_color(i);
        let pts: Vec<(f64, f64)> = r
            .hankel_singular_values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite() && **v > 0.0)
            .map(|(j, v)| ((j + 1) as f64, *v))
            .collect();
        chart.draw_series(LineSeries::new(pts.clone(), color.mix(0.5).stroke_width(1)))?;
        draw_shapes(&mut chart, &pts, i, color)?;
        if !same_order && r.order > 0 {
            vline(&mut chart, r.order as f64 + 0.5, color)?;
        }
    }
    if same_order {
        if let Some(n) = rules.first().map(|r| r.order).filter(|n| *n > 0) {
            vline(&mut chart, n as f64 + 0.5, BLACK)?;
            chart.draw_series(std::iter::once(Text::new(
                format!("n = {n}"),
                (n as f64 + 0.6, hi / 1.6),
                (FONT, LABEL_PX).into_font(),
            )))?;
        }
    }
    Ok(())
}

/// Eigenvalues of every rule's A in the complex plane with the unit circle (stability).
pub(crate) fn eigenvalue_figure(
    rules: &[RuleSummary],
    ids: &mut IdAllocator,
) -> Result<Figure, ReportError> {
    let id = ids.id(&["eigenvalues"]);
    let size = (560, 590);
    let r_max = rules
        .iter()
        .flat_map(|r| r.eigenvalues.iter())
        .map(|l| l.abs())
        .filter(|v| v.is_finite())
        .fold(1.0_f64, f64::max);
    let r = r_max * 1.12;
    let mut labels: Vec<String> = rules.iter().map(|r| r.label.clone()).collect();
    labels.push("unit circle |λ| = 1".into());
    let left = 70;
    let rows = legend_rows(size.0, left, &labels);
    let title = "Eigenvalues of each rule's A".to_string();
    let svg = render_svg(&id, size, |root| {
        root.draw(&Text::new(
            title.clone(),
            (left, 8),
            (FONT, TITLE_PX).into_font().style(FontStyle::Bold),
        ))?;
        let mut items: Vec<_> = rules
            .iter()
            .enumerate()
            .map(|(i, r)| (r.label.clone(), series_color(i), Mark::Shape(i)))
            .collect();
        items.push(("unit circle |λ| = 1".into(), AXIS_GREY, Mark::Line(1)));
        draw_legend(root, left, 40, &items)?;
        let top = 30 + LEGEND_ROW_PX * rows;
        // Keep the plotting area square so the circle is round.
        let (w, h) = root.dim_in_pixel();
        let plot_w = w as i32 - left - 18;
        let plot_h = h as i32 - top - 6 - 44;
        let side = plot_w.min(plot_h).max(50);
        let mut chart = ChartBuilder::on(root)
            .margin_top(top as u32)
            .margin_right((w as i32 - left - side).max(18) as u32)
            .margin_bottom((h as i32 - top - 44 - side).max(6) as u32)
            .x_label_area_size(44)
            .y_label_area_size(left as u32 - 6)
            .build_cartesian_2d(-r..r, -r..r)?;
        configure_mesh(&mut chart, "real part Re λ [-]", "imaginary part Im λ [-]")?;
        chart.draw_series(LineSeries::new([(-r, 0.0), (r, 0.0)], AXIS_GREY.mix(0.6)))?;
        chart.draw_series(LineSeries::new([(0.0, -r), (0.0, r)], AXIS_GREY.mix(0.6)))?;
        chart.draw_series(LineSeries::new(
            (0..=360).map(|k| {
                let a = (k as f64).to_radians();
                (a.cos(), a.sin())
            }),
            AXIS_GREY.stroke_width(2),
        ))?;
        for (i, rule) in rules.iter().enumerate() {
            let pts: Vec<(f64, f64)> = rule
                .eigenvalues
                .iter()
                .filter(|l| l.re.is_finite() && l.im.is_finite())
                .map(|l| (l.re, l.im))
                .collect();
            draw_shapes(&mut chart, &pts, i, series_color(i))?;
        }
        Ok(())
    })?;
    Ok(Figure {
        id,
        section: Section::Eigenvalues,
        title,
        caption:
            "Eigenvalues λ of each rule's discrete-time state matrix Aⁱ (paper eq. 1). Inside \
                  the unit circle the local model is stable; on or outside it, it is not. The \
                  table lists them with the equivalent natural frequency and damping."
                .to_string(),
        svg,
    })
}

/// Datasets longer than this get, besides the overview, a detail figure of
/// [`DETAIL_WINDOW`] samples from the middle, where individual samples can be seen.
pub const DETAIL_THRESHOLD: usize = 4 * MAX_BUCKETS;

/// Samples in the detail window of a long dataset.
pub const DETAIL_WINDOW: usize = 1000;

/// One measured-vs-model chart of output `j` over the samples `range` of a dataset.
fn output_chart(
    c: &DatasetComparison,
    j: usize,
    range: std::ops::Range<usize>,
    id: String,
    title: String,
    window_note: &str,
) -> Result<Figure, ReportError> {
    let o = &c.outputs[j];
    let x = &c.time_s[range.clone()];
    let mut lines = vec![LineSpec {
        label: "measured".into(),
        color: MEASURED,
        width: 2,
        x,
        y: Cow::Borrowed(&o.measured[range.clone()]),
        sets_range: true,
        mean: false,
    }];
    if let Some(p) = &o.one_step {
        lines.push(LineSpec {
            label: "one-step prediction".into(),
            color: ONE_STEP,
            width: 1,
            x,
            y: Cow::Borrowed(&p[range.clone()]),
            sets_range: true,
            mean: false,
        });
    }
    if let Some(p) = &o.free_run {
        lines.push(LineSpec {
            label: "free-run simulation".into(),
            color: FREE_RUN,
            width: 1,
            x,
            y: Cow::Borrowed(&p[range.clone()]),
            sets_range: false,
            mean: false,
        });
    }
    let (svg, clipped) = line_chart(
        &id,
        &title,
        "time [s]",
        &o.signal.axis_label(),
        (960, 330),
        &lines,
        YAxis::Auto,
        false,
    )?;
    let clip_note = if clipped {
        " The free-run simulation leaves the plotted range (it diverges); it is clipped at the \
         border."
    } else {
        ""
    };
    Ok(Figure {
        id,
        section: Section::Outputs,
        title,
        caption: format!(
            "Measured {} and the model's one-step prediction (paper eq. 19, measured data in the \
             regressor) and free-run simulation (eq. 5, inputs only) on the {} data (paper \
             Fig. 4/9).{window_note}{clip_note}",
            o.signal.axis_label(),
            c.name
        ),
        svg,
    })
}

/// Measured vs. one-step and free-run for output `j` of a dataset (paper Fig. 4 and 9): the
/// whole dataset, plus a detail window for long datasets; and the matching residual figure.
pub(crate) fn output_figures(
    c: &DatasetComparison,
    j: usize,
    ids: &mut IdAllocator,
) -> Result<(Vec<Figure>, Option<Figure>), ReportError> {
    let o = &c.outputs[j];
    let n = c.time_s.len();
    let title = if c.name == c.role.as_str() {
        format!("{} — {} data", o.signal.name, c.name)
    } else {
        format!("{} — {} ({} data)", o.signal.name, c.name, c.role.as_str())
    };
    let id = ids.id(&["output", &o.signal.name, &c.name]);
    let overview_note = if n > DETAIL_THRESHOLD {
        format!(
            " All {n} samples, thinned for drawing (per-bucket min/max); the next figure shows \
             {DETAIL_WINDOW} of them."
        )
    } else {
        String::new()
    };
    let mut figs = vec![output_chart(c, j, 0..n, id, title.clone(), &overview_note)?];
    if n > DETAIL_THRESHOLD {
        let start = n / 2 - DETAIL_WINDOW / 2;
        let range = start..start + DETAIL_WINDOW;
        let (t0, t1) = (c.time_s[range.start], c.time_s[range.end - 1]);
        let id = ids.id(&["output", &o.signal.name, &c.name, "detail"]);
        let note = format!(
            " Detail: samples {}–{} (t = {} … {} s), every sample drawn.",
            range.start,
            range.end - 1,
            tick_label(t0),
            tick_label(t1)
        );
        figs.push(output_chart(
            c,
            j,
            range,
            id,
            format!("{title}, detail"),
            &note,
        )?);
    }
    let rfig = residual_figure(c, j, ids)?;
    Ok((figs, rfig))
}

/// The residuals y − ŷ of output `j` of a dataset for each prediction it has, over the whole
/// dataset; `None` when it has none.
fn residual_figure(
    c: &DatasetComparison,
    j: usize,
    ids: &mut IdAllocator,
) -> Result<Option<Figure>, ReportError> {
    let o = &c.outputs[j];
    let residual = |p: &Vec<f64>| -> Vec<f64> {
        o.measured
            .iter()
            .zip(p.iter())
            .map(|(y, yh)| y - yh)
            .collect()
    };
    let mut res_lines = Vec::new();
    if let Some(p) = &o.one_step {
        res_lines.push(LineSpec {
            label: "measured − one-step".into(),
            color: ONE_STEP,
            width: 1,
            x: &c.time_s,
            y: Cow::Owned(residual(p)),
            sets_range: true,
            mean: false,
        });
    }
    if let Some(p) = &o.free_run {
        res_lines.push(LineSpec {
            label: "measured − free-run".into(),
            color: FREE_RUN,
            width: 1,
            x: &c.time_s,
            y: Cow::Owned(residual(p)),
            sets_range: o.one_step.is_none(),
            mean: false,
        });
    }
    if res_lines.is_empty() {
        return Ok(None);
    }
    let rid = ids.id(&["residual", &o.signal.name, &c.name]);
    let rtitle = format!("Residuals of {} — {} data", o.signal.name, c.name);
    let (rsvg, rclipped) = line_chart(
        &rid,
        &rtitle,
        "time [s]",
        &format!("residual {}", o.signal.axis_label()),
        (960, 260),
        &res_lines,
        YAxis::Auto,
        true,
    )?;
    let rclip = if rclipped {
        " The free-run residual is much larger than the one-step residual and is clipped at the \
         border."
    } else {
        ""
    };
    Ok(Some(Figure {
        id: rid,
        section: Section::Residuals,
        title: rtitle,
        caption: format!(
            "Residual y − ŷ of {} on the {} data, for each prediction; the grey line is zero.{rclip}",
            o.signal.axis_label(),
            c.name
        ),
        svg: rsvg,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_extremes_and_breaks_at_nan() {
        let x: Vec<f64> = (0..10_000).map(|k| k as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|t| (t / 100.0).sin()).collect();
        y[5000] = f64::NAN;
        y[7000] = 5.0;
        let segs = decimate(&x, &y, 100);
        assert_eq!(segs.len(), 2);
        let pts: usize = segs.iter().map(|s| s.len()).sum();
        assert!(pts <= 202, "{pts}");
        assert!(segs.iter().flatten().any(|p| p.1 == 5.0));
        assert!(segs.iter().flatten().all(|p| p.1.is_finite()));
        // Time order kept.
        for s in &segs {
            assert!(s.windows(2).all(|w| w[0].0 < w[1].0));
        }
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(20.0), "20");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(-1.5), "-1.5");
        assert_eq!(tick_label(1e-15), "0");
        assert_eq!(tick_label(2.5e6), "2.5e6");
    }

    #[test]
    fn ids_are_unique_and_file_safe() {
        let mut ids = IdAllocator::new();
        assert_eq!(
            ids.id(&["output", "ATTITUDE.roll", "training"]),
            "output-attitude-roll-training"
        );
        assert_eq!(
            ids.id(&["output", "ATTITUDE.roll", "training"]),
            "output-attitude-roll-training-2"
        );
        assert_eq!(ids.id(&["a/../b"]), "a-b");
    }
}
