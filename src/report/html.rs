//! The HTML page: inline CSS, inline SVG, no scripts and no external resources.

use std::fmt::Write as _;

use super::input::{Complex, DatasetRole, KeyValue, MetricRow, Prediction, ReportInput};
use super::plots::series_color_hex;
use super::{Figure, Section};

/// Escape text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

const CSS: &str = r#"
:root { --ink:#1d1d1f; --muted:#5f6368; --line:#dadce0; --bg:#ffffff; --panel:#f6f7f9;
        --good:#e3f4ea; --fair:#fff4d6; --poor:#fde4e1; }
* { box-sizing: border-box; }
body { margin:0; background:var(--bg); color:var(--ink);
       font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
main { max-width: 1020px; margin: 0 auto; padding: 24px 28px 64px; }
header h1 { font-size: 26px; margin: 0 0 4px; }
header .meta { color: var(--muted); font-size: 13px; }
nav.toc { margin: 18px 0 8px; padding: 10px 14px; background: var(--panel); border-radius: 8px;
          font-size: 14px; display: flex; flex-wrap: wrap; gap: 4px 16px; }
nav.toc a { color: #0b57d0; text-decoration: none; white-space: nowrap; }
section { margin-top: 34px; padding-top: 8px; border-top: 1px solid var(--line); }
h2 { font-size: 20px; margin: 8px 0 10px; }
h3 { font-size: 16px; margin: 18px 0 6px; }
p.lead { color: var(--muted); margin: 0 0 12px; font-size: 14px; }
p.none { color: var(--muted); font-style: italic; }
p.note { margin: 8px 0; }
figure { margin: 14px 0 22px; }
figure svg { display: block; max-width: 100%; height: auto; border: 1px solid var(--line);
             border-radius: 6px; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 6px; }
figcaption b { color: var(--ink); }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(440px, 1fr)); gap: 0 22px; }
table { border-collapse: collapse; margin: 6px 0 14px; font-size: 14px; }
th, td { border-bottom: 1px solid var(--line); padding: 5px 12px 5px 0; text-align: left;
         vertical-align: top; }
th { font-weight: 600; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; padding-right: 14px; }
td.good { background: var(--good); } td.fair { background: var(--fair); }
td.poor { background: var(--poor); }
table.kv th { color: var(--muted); font-weight: 500; padding-right: 22px; }
.cards { display: flex; flex-wrap: wrap; gap: 12px; margin: 8px 0 12px; }
.card { background: var(--panel); border-radius: 8px; padding: 10px 14px; min-width: 150px; }
.card .v { font-size: 20px; font-weight: 600; }
.card .k { color: var(--muted); font-size: 12px; }
.notes { background: var(--fair); border-radius: 8px; padding: 8px 14px; margin: 10px 0; }
.warn { color: #a50e0e; font-weight: 600; }
.swatch { display: inline-block; width: 10px; height: 10px; border-radius: 2px;
          margin-right: 6px; vertical-align: baseline; }
footer { margin-top: 48px; color: var(--muted); font-size: 12px; }
code { font-size: 13px; background: var(--panel); padding: 1px 4px; border-radius: 3px; }
@media print { nav.toc { display: none; } section { break-inside: avoid-page; } }
"#;

/// Format a number for tables: 4 significant digits, scientific when very large or small.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "—".into()
        } else {
            format!("{v}")
        };
    }
    let a = v.abs();
    if a == 0.0 {
        return "0".into();
    }
    if !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "—".into()
    }
}

fn vaf_class(v: f64) -> &'static str {
    if !v.is_finite() {
        "poor"
    } else if v >= 90.0 {
        "good"
    } else if v >= 70.0 {
        "fair"
    } else {
        "poor"
    }
}

/// Inline form of a plotters SVG: without the XML namespace URL (not needed inside HTML) and
/// with an accessible title.
fn inline_svg(fig: &Figure) -> String {
    let svg = fig
        .svg
        .replacen(" xmlns=\"http://www.w3.org/2000/svg\"", "", 1);
    match svg.find('>') {
        Some(end) if svg.starts_with("<svg") => format!(
            "{} role=\"img\" aria-label=\"{}\">\n<title>{}</title>{}",
            &svg[..end],
            escape(&fig.title),
            escape(&fig.title),
            &svg[end + 1..]
        ),
        _ => svg,
    }
}

fn figure_html(out: &mut String, fig: &Figure, number: usize) {
    let _ = write!(
        out,
        "<figure id=\"fig-{id}\" data-figure=\"{id}\">\n{svg}<figcaption><b>Figure {number}.</b> {cap}</figcaption>\n</figure>\n",
        id = escape(&fig.id),
        svg = inline_svg(fig),
        cap = escape(&fig.caption),
    );
}

fn kv_table(out: &mut String, rows: &[KeyValue]) {
    out.push_str("<table class=\"kv\">\n");
    for r in rows {
        let _ = writeln!(
            out,
            "<tr><th>{}</th><td>{}</td></tr>",
            escape(&r.key),
            escape(&r.value)
        );
    }
    out.push_str("</table>\n");
}

fn section_open(out: &mut String, s: Section, lead: &str) {
    let _ = writeln!(
        out,
        "<section id=\"{}\">\n<h2>{}</h2>",
        s.id(),
        escape(s.heading())
    );
    if !lead.is_empty() {
        let _ = writeln!(out, "<p class=\"lead\">{}</p>", escape(lead));
    }
}

fn none(out: &mut String, text: &str) {
    let _ = writeln!(out, "<p class=\"none\">{}</p>", escape(text));
}

/// Continuous-time equivalent of a discrete eigenvalue: s = ln(λ)/Δt; returns the natural
/// frequency |s|/2π in Hz and the damping ratio ζ = −Re(s)/|s|; `None` for λ = 0.
pub fn natural_frequency_damping(l: Complex, dt: f64) -> Option<(f64, f64)> {
    let m = l.abs();
    if !(m > 0.0 && m.is_finite() && dt > 0.0) {
        return None;
    }
    let s_re = m.ln() / dt;
    let s_im = l.im.atan2(l.re) / dt;
    let wn = s_re.hypot(s_im);
    if wn == 0.0 {
        return Some((0.0, 1.0));
    }
    Some((wn / (2.0 * std::f64::consts::PI), -s_re / wn))
}

fn mean_vaf(metrics: &[MetricRow], dataset: &str, p: Prediction) -> Option<f64> {
    let v: Vec<f64> = metrics
        .iter()
        .filter(|m| m.dataset == dataset && m.prediction == p)
        .map(|m| m.vaf_pct)
        .collect();
    if v.is_empty() {
        None
    } else {
        Some(v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// The summary cards (value, label, CSS class): rules, order, channels, sample time, the
/// largest pole modulus with its verdict, and the mean VAF of each prediction per dataset.
fn summary_cards(input: &ReportInput) -> Vec<(String, String, &'static str)> {
    let m = &input.model;
    let orders: Vec<usize> = input.rules.iter().map(|r| r.order).collect();
    let order_text = match (orders.first(), orders.windows(2).all(|w| w[0] == w[1])) {
        (None, _) => "—".to_string(),
        (Some(n), true) => n.to_string(),
        _ => orders
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(" / "),
    };
    let max_abs = input
        .rules
        .iter()
        .flat_map(|r| r.eigenvalues.iter())
        .map(|l| l.abs())
        .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))));
    let mut cards: Vec<(String, String, &str)> = vec![
        (m.rules.to_string(), "rules R".into(), ""),
        (order_text, "order n".into(), ""),
        (
            format!("{} → {}", m.inputs.len(), m.outputs.len()),
            "inputs → outputs".into(),
            "",
        ),
        (
            format!("{} s", num(m.sample_time_s)),
            format!("sample time ({} Hz)", num(1.0 / m.sample_time_s)),
            "",
        ),
    ];
    if let Some(a) = max_abs {
        // The verdict of `ident::stability::summary`: within its tolerance of the unit circle a
        // pole acts as an integrator over a log.
        let tol = crate::ident::stability::MARGINAL_TOLERANCE;
        let (label, class) = if a < 1.0 - tol {
            ("largest |λ| — all rules stable", "")
        } else if a <= 1.0 + tol {
            ("largest |λ| — marginal (integrator-like)", "warn")
        } else {
            ("largest |λ| — UNSTABLE rule", "warn")
        };
        cards.push((num(a), label.into(), class));
    }
    let mut datasets: Vec<&str> = Vec::new();
    for r in &input.metrics {
        if !datasets.contains(&r.dataset.as_str()) {
            datasets.push(&r.dataset);
        }
    }
    for d in &datasets {
        for p in [Prediction::OneStep, Prediction::FreeRun] {
            if let Some(v) = mean_vaf(&input.metrics, d, p) {
                cards.push((
                    format!("{} %", pct(v)),
                    format!("mean VAF, {} on {d}", p.as_str()),
                    "",
                ));
            }
        }
    }
    cards
}

/// The summary section: notes, the summary cards and the model's channels.
fn summary(out: &mut String, input: &ReportInput) {
    section_open(out, Section::Summary, "");
    if !input.notes.is_empty() {
        out.push_str("<div class=\"notes\"><b>Notes</b><ul>\n");
        for n in &input.notes {
            let _ = writeln!(out, "<li>{}</li>", escape(n));
        }
        out.push_str("</ul></div>\n");
    }
    let m = &input.model;
    let cards = summary_cards(input);
    out.push_str("<div class=\"cards\">\n");
    for (v, k, class) in cards {
        let _ = writeln!(
            out,
            "<div class=\"card\"><div class=\"v {class}\">{}</div><div class=\"k\">{}</div></div>",
            escape(&v),
            escape(&k)
        );
    }
    out.push_str("</div>\n");
    let chans = |s: &[super::input::Signal]| {
        s.iter()
            .map(|c| {
                if c.unit.is_empty() {
                    escape(&c.name)
                } else {
                    format!("{} [{}]", escape(&c.name), escape(&c.unit))
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        out,
        "<table class=\"kv\"><tr><th>inputs u</th><td>{}</td></tr>\n<tr><th>outputs y</th><td>{}</td></tr>\n<tr><th>antecedent</th><td>{}</td></tr></table>",
        chans(&m.inputs),
        chans(&m.outputs),
        escape(&m.antecedent)
    );
    out.push_str("</section>\n");
}

fn metrics(out: &mut String, input: &ReportInput) {
    section_open(
        out,
        Section::Metrics,
        "VAF (paper eq. 44) = 100·(1 − var(y − ŷ)/var(y)); fit = 100·(1 − ‖y − ŷ‖/‖y − ȳ‖); \
         RMSE in the output's unit; relative error (DaISy) = 100·‖y − ŷ‖/‖y‖; mean error = \
         mean(y − ŷ), the offset VAF does not see. One-step: prediction with measured data in the regressor \
         (eq. 19). Free-run: simulation from the inputs alone (eq. 5), the harder test. Cells: \
         green VAF ≥ 90 %, yellow ≥ 70 %, red below.",
    );
    if input.metrics.is_empty() {
        none(out, "No metrics were computed for this model.");
        out.push_str("</section>\n");
        return;
    }
    let rel = input.metrics.iter().any(|r| r.rel_err_pct.is_some());
    out.push_str(
        "<table class=\"metrics\">\n<tr><th>dataset</th><th>output</th><th>prediction</th>\
         <th class=\"num\">VAF %</th><th class=\"num\">fit %</th><th class=\"num\">RMSE</th>",
    );
    if rel {
        out.push_str("<th class=\"num\">rel. error %</th>");
    }
    let biased = input.metrics.iter().any(|r| r.bias.is_some());
    if biased {
        out.push_str("<th class=\"num\">mean error</th>");
    }
    out.push_str("</tr>\n");
    for r in &input.metrics {
        let unit = if r.output.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", escape(&r.output.unit))
        };
        let rel_cell = if rel {
            format!(
                "<td class=\"num\">{}</td>",
                r.rel_err_pct.map_or("—".to_string(), pct)
            )
        } else {
            String::new()
        };
        let bias_cell = if biased {
            format!(
                "<td class=\"num\">{}</td>",
                r.bias
                    .map_or("—".to_string(), |b| format!("{}{unit}", num(b)))
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td class=\"num {}\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}{}</td>{rel_cell}{bias_cell}</tr>",
            escape(&r.dataset),
            escape(&r.output.name),
            r.prediction.as_str(),
            vaf_class(r.vaf_pct),
            pct(r.vaf_pct),
            pct(r.fit_pct),
            num(r.rmse),
            unit
        );
    }
    out.push_str("</table>\n");
    offset_notes(out, input);
    baselines_table(out, input);
    out.push_str("</section>\n");
}

/// A note per free run whose mean error is at least half its RMSE
/// ([`crate::ident::metrics::OFFSET_NOTE_SHARE`] of the mean-square error), as `identify` prints.
fn offset_notes(out: &mut String, input: &ReportInput) {
    for r in input
        .metrics
        .iter()
        .filter(|r| r.prediction == Prediction::FreeRun)
    {
        let Some(bias) = r.bias else { continue };
        let share = crate::ident::metrics::offset_share(bias, r.rmse);
        if share >= crate::ident::metrics::OFFSET_NOTE_SHARE {
            let _ = writeln!(
                out,
                "<p class=\"note\">{} on {}: the free run is offset: its mean error is {} ({:.0} % \
                 of its mean-square error). VAF ignores a constant offset, fit and RMSE do not: a \
                 drift or an operating point the inputs do not explain.</p>",
                escape(&r.output.name),
                escape(&r.dataset),
                num(bias),
                100.0 * share
            );
        }
    }
}

/// The baselines beside the metrics: trivial models scored like the model's free run on the
/// same data and samples (docs/identification.md, "Baselines").
fn baselines_table(out: &mut String, input: &ReportInput) {
    if input.baselines.is_empty() {
        return;
    }
    out.push_str(
        "<h3 id=\"baselines\">Baselines</h3>\n<p class=\"lead\">Trivial models scored like the \
         model's free run, on the same data and samples: trivial = the output's setpoint input, \
         delayed by the d chosen on the training data; mean = the training mean; zero = 0; \
         linear = the best linear model of the same search. A model worth its rules beats them \
         all (VAF against trivial and linear, fit against mean and zero).</p>\n\
         <table class=\"metrics baselines\">\n<tr><th>dataset</th><th>output</th><th>baseline</th>\
         <th>predicts</th><th class=\"num\">VAF %</th><th class=\"num\">fit %</th>\
         <th class=\"num\">RMSE</th><th class=\"num\">model VAF %</th>\
         <th class=\"num\">model fit %</th><th>as good as the model</th></tr>\n",
    );
    for r in &input.baselines {
        let opt = |v: Option<f64>| v.map_or("—".to_string(), pct);
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"num {}\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"{}\">{}</td></tr>",
            escape(&r.dataset),
            escape(&r.output.name),
            escape(&r.baseline),
            escape(&r.description),
            vaf_class(r.vaf_pct),
            pct(r.vaf_pct),
            pct(r.fit_pct),
            num(r.rmse),
            opt(r.model_vaf_pct),
            opt(r.model_fit_pct),
            if r.as_good_as_model { "poor" } else { "" },
            if r.as_good_as_model { "yes" } else { "no" }
        );
    }
    out.push_str("</table>\n");
}

fn figures_section(
    out: &mut String,
    s: Section,
    lead: &str,
    figs: &[(usize, &Figure)],
    empty: &str,
    grid: bool,
) {
    section_open(out, s, lead);
    let mine: Vec<&(usize, &Figure)> = figs.iter().filter(|(_, f)| f.section == s).collect();
    if mine.is_empty() {
        none(out, empty);
    } else {
        if grid {
            out.push_str("<div class=\"grid\">\n");
        }
        for (n, f) in mine {
            figure_html(out, f, *n);
        }
        if grid {
            out.push_str("</div>\n");
        }
    }
}

fn eigen_table(out: &mut String, input: &ReportInput) {
    if input.rules.iter().all(|r| r.eigenvalues.is_empty()) {
        return;
    }
    out.push_str(
        "<table class=\"eigen\">\n<tr><th>rule</th><th class=\"num\">λ</th><th class=\"num\">|λ|</th>\
         <th class=\"num\">natural frequency [Hz]</th><th class=\"num\">damping ζ [-]</th><th></th></tr>\n",
    );
    for (i, r) in input.rules.iter().enumerate() {
        for l in &r.eigenvalues {
            let lam = if l.im == 0.0 {
                num(l.re)
            } else {
                format!(
                    "{} {} {}i",
                    num(l.re),
                    if l.im < 0.0 { "−" } else { "+" },
                    num(l.im.abs())
                )
            };
            let (f, z) = natural_frequency_damping(*l, input.model.sample_time_s)
                .map_or(("—".to_string(), "—".to_string()), |(f, z)| {
                    (num(f), num(z))
                });
            let stable = l.abs() < 1.0;
            let _ = writeln!(
                out,
                "<tr><td><span class=\"swatch\" style=\"background:{}\"></span>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td></tr>",
                series_color_hex(i),
                escape(&r.label),
                lam,
                num(l.abs()),
                f,
                z,
                if stable { "stable" } else { "<span class=\"warn\">unstable</span>" }
            );
        }
    }
    out.push_str("</table>\n");
    let _ = writeln!(
        out,
        "<p class=\"lead\">Continuous-time equivalent s = ln(λ)/Δt with Δt = {} s: natural \
         frequency |s|/2π, damping −Re(s)/|s|. Real negative λ oscillate at the Nyquist frequency.</p>",
        num(input.model.sample_time_s)
    );
}

fn hankel_table(out: &mut String, input: &ReportInput) {
    if input.rules.is_empty() {
        return;
    }
    let shown = 10;
    out.push_str("<table class=\"hankel\">\n<tr><th>rule</th><th class=\"num\">order n</th>");
    for j in 1..=shown {
        let _ = write!(out, "<th class=\"num\">σ{j}</th>");
    }
    out.push_str("</tr>\n");
    for (i, r) in input.rules.iter().enumerate() {
        let _ = write!(
            out,
            "<tr><td><span class=\"swatch\" style=\"background:{}\"></span>{}</td><td class=\"num\">{}</td>",
            series_color_hex(i),
            escape(&r.label),
            r.order
        );
        for j in 0..shown {
            let cell = r
                .hankel_singular_values
                .get(j)
                .map_or(String::new(), |v| num(*v));
            let style = if j < r.order {
                " style=\"font-weight:600\""
            } else {
                ""
            };
            let _ = write!(out, "<td class=\"num\"{style}>{cell}</td>");
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n<p class=\"lead\">Bold: the singular values kept (the first n).</p>\n");
}

/// Render a JSON value as nested HTML: objects as key/value tables, arrays of objects as tables
/// with one column per key, scalars as text. Keys that mention an abort are highlighted.
fn json_html(out: &mut String, v: &serde_json::Value, depth: usize) {
    use serde_json::Value;
    match v {
        Value::Object(map) => {
            out.push_str("<table class=\"kv\">\n");
            for (k, val) in map {
                let highlight = k.to_ascii_lowercase().contains("abort")
                    && !matches!(val, Value::Null | Value::Bool(false));
                let _ = write!(
                    out,
                    "<tr><th>{}</th><td{}>",
                    escape(k),
                    if highlight { " class=\"poor\"" } else { "" }
                );
                json_html(out, val, depth + 1);
                out.push_str("</td></tr>\n");
            }
            out.push_str("</table>\n");
        }
        Value::Array(items) => {
            let all_objects = !items.is_empty() && items.iter().all(|i| i.is_object());
            if all_objects && depth < 6 {
                let mut keys: Vec<&String> = Vec::new();
                for i in items {
                    if let Value::Object(m) = i {
                        for k in m.keys() {
                            if !keys.contains(&k) {
                                keys.push(k);
                            }
                        }
                    }
                }
                out.push_str("<table>\n<tr>");
                for k in &keys {
                    let _ = write!(out, "<th>{}</th>", escape(k));
                }
                out.push_str("</tr>\n");
                for i in items {
                    out.push_str("<tr>");
                    for k in &keys {
                        out.push_str("<td>");
                        if let Some(val) = i.get(k.as_str()) {
                            json_html(out, val, depth + 1);
                        }
                        out.push_str("</td>");
                    }
                    out.push_str("</tr>\n");
                }
                out.push_str("</table>\n");
            } else {
                // Long lists of scalars (sample times, rates) are abbreviated.
                const SHOWN: usize = 12;
                let render = |i: &Value| {
                    let mut s = String::new();
                    json_html(&mut s, i, depth + 1);
                    s
                };
                let parts: Vec<String> = if items.len() > SHOWN {
                    let mut p: Vec<String> = items[..SHOWN - 2].iter().map(render).collect();
                    p.push(format!("… ({} values in all) …", items.len()));
                    p.extend(items[items.len() - 2..].iter().map(render));
                    p
                } else {
                    items.iter().map(render).collect()
                };
                out.push_str(&parts.join(", "));
            }
        }
        Value::String(s) => out.push_str(&escape(s)),
        Value::Number(n) => out.push_str(&n.as_f64().map_or(n.to_string(), num)),
        Value::Bool(b) => out.push_str(if *b { "yes" } else { "no" }),
        Value::Null => out.push('—'),
    }
}

/// The whole page. `figs` are the rendered figures in order.
pub(crate) fn page(input: &ReportInput, figs: &[Figure]) -> String {
    let mut out = String::with_capacity(figs.iter().map(|f| f.svg.len()).sum::<usize>() + 64_000);
    page_head(&mut out, input);
    let ordered = numbered_figures(figs);
    summary(&mut out, input);
    metrics(&mut out, input);
    figure_sections(&mut out, input, &ordered);
    settings_section(&mut out, input);
    selection_section(&mut out, input);
    provenance_section(&mut out, input);
    run_section(&mut out, input);
    out.push_str(
        "<footer>This page is self-contained: it loads no scripts, fonts or images from anywhere. \
         Plots are drawn with plotters; long series are thinned for drawing (per-bucket min/max), \
         metrics use every sample.</footer>\n</main>\n</body>\n</html>\n",
    );
    out
}

/// A page of the frequency-domain section alone (`mavid analyze`): the report's head and style,
/// `title`, then the section with its numbered figures.
pub(crate) fn frequency_page(
    title: &str,
    section: &super::frequency::FrequencySection,
    figs: &[Figure],
) -> String {
    let mut out = String::with_capacity(figs.iter().map(|f| f.svg.len()).sum::<usize>() + 16_000);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"mavid {ver}\">\n<title>{t}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n\
         <header>\n<h1>{t}</h1>\n<div class=\"meta\">Frequency-domain analysis · mavid {ver}</div>\n</header>\n",
        ver = env!("CARGO_PKG_VERSION"),
        t = escape(title),
    );
    let ordered: Vec<(usize, &Figure)> = figs.iter().enumerate().map(|(i, f)| (i + 1, f)).collect();
    super::frequency::section_html(&mut out, Some(section), &ordered, figure_html);
    out.push_str("</main>\n</body>\n</html>\n");
    out
}

/// The document head, the page header and the table of contents.
fn page_head(out: &mut String, input: &ReportInput) {
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"mavid {ver}\">\n<title>{title}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n\
         <header>\n<h1>{title}</h1>\n<div class=\"meta\">Fuzzy Takagi–Sugeno model identified by Fuzzy C-Means and batch fuzzy OKID/ERA · mavid {ver}{when}</div>\n</header>\n",
        ver = env!("CARGO_PKG_VERSION"),
        title = escape(&input.title),
        when = input
            .generated_at
            .as_ref()
            .map_or(String::new(), |t| format!(" · generated {}", escape(t))),
    );
    out.push_str("<nav class=\"toc\">");
    for s in Section::ALL {
        let _ = writeln!(out, "<a href=\"#{}\">{}</a>", s.id(), escape(s.heading()));
    }
    out.push_str("</nav>\n");
}

/// The figures in page order (by section), each with its figure number.
fn numbered_figures(figs: &[Figure]) -> Vec<(usize, &Figure)> {
    let mut ordered: Vec<(usize, &Figure)> = Vec::new();
    for s in Section::ALL {
        for f in figs.iter().filter(|f| f.section == s) {
            ordered.push((ordered.len() + 1, f));
        }
    }
    ordered
}

/// The sections of figures, from the memberships to the eigenvalues, with the Hankel and
/// eigenvalue tables.
fn figure_sections(out: &mut String, input: &ReportInput, ordered: &[(usize, &Figure)]) {
    figures_section(
        out,
        Section::Memberships,
        "Fuzzy sets found by clustering (Fuzzy C-Means as in the paper, or Gustafson-Kessel; see the antecedent above) for each antecedent variable (paper Fig. 1 and 6).",
        ordered,
        "No membership functions: the model has a single rule (a linear model) or none were supplied.",
        true,
    );
    out.push_str("</section>\n");
    figures_section(
        out,
        Section::Activations,
        "How strongly each rule's local model is used over time (paper Fig. 2 and 7).",
        ordered,
        "No rule activations were supplied.",
        false,
    );
    out.push_str("</section>\n");
    figures_section(
        out,
        Section::Hankel,
        "The order n is chosen where the singular values drop (paper Fig. 3 and 8).",
        ordered,
        "No Hankel singular values were supplied.",
        false,
    );
    hankel_table(out, input);
    out.push_str("</section>\n");
    for s in [Section::Outputs, Section::Residuals] {
        let lead = if s == Section::Outputs {
            "Measured outputs against the model, on training and held-out data (paper Fig. 4 and 9)."
        } else {
            "Residuals y − ŷ: structure left in them is dynamics the model missed."
        };
        figures_section(
            out,
            s,
            lead,
            ordered,
            "No measured/predicted series were supplied.",
            false,
        );
        out.push_str("</section>\n");
    }
    super::frequency::section_html(out, input.frequency.as_ref(), ordered, figure_html);
    figures_section(
        out,
        Section::Eigenvalues,
        "Stability of each local model at a glance.",
        ordered,
        "No eigenvalues were supplied.",
        false,
    );
    eigen_table(out, input);
    out.push_str("</section>\n");
}

/// The identification settings section.
fn settings_section(out: &mut String, input: &ReportInput) {
    section_open(
        out,
        Section::Settings,
        "Identification settings as used (c: rules, η: fuzziness, ξ: tolerance, s: observer \
         horizon, α/β: Hankel block rows/columns, n: order).",
    );
    if input.settings.is_empty() {
        none(out, "No settings were recorded.");
    } else {
        kv_table(out, &input.settings);
    }
    out.push_str("</section>\n");
}

/// The structure-selection section: the best candidates of the search with their fold errors,
/// the delivered one marked, and how sharply the folds chose.
fn selection_section(out: &mut String, input: &ReportInput) {
    section_open(
        out,
        Section::Selection,
        "How the structure was chosen: each candidate identified on the data before a \
         time-blocked fold and scored by its free run's relative error on the fold \
         (100 = the fold's own mean; lower is better).",
    );
    let Some(sel) = &input.selection else {
        none(
            out,
            "The structure was given, not searched for (no --auto); there is no selection to show.",
        );
        out.push_str("</section>\n");
        return;
    };
    let _ = writeln!(
        out,
        "<p>{} structures tried on {}; {} failed or were skipped. The best, best first:</p>",
        sel.tried,
        escape(&sel.scored_on),
        sel.failed
    );
    let folds = sel
        .rows
        .iter()
        .map(|r| r.fold_errors_pct.len())
        .max()
        .unwrap_or(0);
    out.push_str("<table>\n<tr><th>structure</th>");
    for f in 1..=folds {
        let _ = write!(out, "<th class=\"num\">fold {f} %</th>");
    }
    out.push_str("<th class=\"num\">mean %</th><th></th></tr>\n");
    for r in &sel.rows {
        let (open, close) = if r.delivered {
            ("<strong>", "</strong>")
        } else {
            ("", "")
        };
        let _ = write!(out, "<tr><td>{open}{}{close}</td>", escape(&r.structure));
        for f in 0..folds {
            let _ = write!(
                out,
                "<td class=\"num\">{}</td>",
                r.fold_errors_pct.get(f).map_or("—".into(), |&e| pct(e))
            );
        }
        let mark = match (&r.note, r.delivered) {
            (Some(n), _) => escape(n),
            (None, true) => "delivered".into(),
            (None, false) => String::new(),
        };
        let _ = writeln!(
            out,
            "<td class=\"num\">{open}{}{close}</td><td>{mark}</td></tr>",
            pct(r.mean_pct)
        );
    }
    out.push_str("</table>\n");
    if let Some(st) = &sel.statement {
        let _ = writeln!(out, "<p>{}</p>", escape(st));
    }
    out.push_str("</section>\n");
}

/// The provenance section: the recorded rows and a table of the datasets.
fn provenance_section(out: &mut String, input: &ReportInput) {
    section_open(
        out,
        Section::Provenance,
        "Where the data came from, so the result can be reproduced.",
    );
    if input.provenance.is_empty() {
        none(out, "No provenance was recorded.");
    } else {
        kv_table(out, &input.provenance);
    }
    let sets: Vec<String> = input
        .comparisons
        .iter()
        .map(|c| {
            let (t0, t1) = (
                c.time_s.first().copied().unwrap_or(f64::NAN),
                c.time_s.last().copied().unwrap_or(f64::NAN),
            );
            format!(
                "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{} … {}</td></tr>",
                escape(&c.name),
                match c.role {
                    DatasetRole::Training => "training",
                    DatasetRole::HeldOut => "held-out (validation)",
                },
                c.time_s.len(),
                num(t0),
                num(t1)
            )
        })
        .collect();
    if !sets.is_empty() {
        out.push_str(
            "<table>\n<tr><th>dataset</th><th>role</th><th class=\"num\">samples</th><th class=\"num\">time window [s]</th></tr>\n",
        );
        out.push_str(&sets.join("\n"));
        out.push_str("\n</table>\n");
    }
    out.push_str("</section>\n");
}

/// The flight run summary section.
fn run_section(out: &mut String, input: &ReportInput) {
    section_open(
        out,
        Section::Run,
        "For models identified from a flight: the run summary (phases, aborts, link statistics).",
    );
    match &input.run_summary {
        Some(v) => json_html(out, v, 0),
        None => none(
            out,
            "This model was not identified from a flight run by mavid; there is no run summary.",
        ),
    }
    out.push_str("</section>\n");
}
