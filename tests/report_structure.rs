//! Structure of the HTML report: every section present, every plot an `<svg>` with data in it,
//! labelled axes, no external URLs or scripts, user text escaped, files written by
//! `write_report`, bad input rejected with a typed error.

mod report_common;

use mavid::report::*;
use report_common::sample_input;

/// The `<svg ...> ... </svg>` blocks of a page.
fn svg_blocks(html: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(start) = rest.find("<svg") {
        let Some(len) = rest[start..].find("</svg>") else {
            break;
        };
        out.push(&rest[start..start + len + 6]);
        rest = &rest[start + len + 6..];
    }
    out
}

/// Number of coordinate pairs in all `<polyline points="...">` of an SVG block, plus circles.
fn drawn_points(svg: &str) -> usize {
    let mut n = 0;
    for part in svg.split("<polyline").skip(1) {
        if let Some(p) = part.split("points=\"").nth(1) {
            let pts = p.split('"').next().unwrap_or("");
            n += pts.split_whitespace().count();
        }
    }
    n + svg.matches("<circle").count()
}

#[test]
fn every_section_and_plot_is_present_with_data() {
    let input = sample_input(false);
    let html = render_html(&input).unwrap();
    for s in Section::ALL {
        assert!(
            html.contains(&format!("<section id=\"{}\">", s.id())),
            "section {} missing",
            s.id()
        );
    }
    let figs = render_figures(&input).unwrap();
    // 2 membership + 2 activation + 1 Hankel + 2×2 outputs + 2×2 residuals + 1 eigenvalue.
    assert_eq!(
        figs.len(),
        14,
        "{:?}",
        figs.iter().map(|f| &f.id).collect::<Vec<_>>()
    );
    let blocks = svg_blocks(&html);
    assert_eq!(blocks.len(), figs.len());
    for (b, f) in blocks.iter().zip(&figs) {
        // Axes, ticks and data lines: a real plot has many points, a blank one almost none.
        let pts = drawn_points(b);
        assert!(pts > 40, "figure {} has only {pts} points", f.id);
        assert!(b.contains("<text"), "figure {} has no text", f.id);
    }
    for id in [
        "membership-z1-y1-y2-u1-y1",
        "activations-training",
        "activations-held-out",
        "hankel-singular-values",
        "output-y1-training",
        "output-y2-held-out",
        "residual-y1-held-out",
        "eigenvalues",
    ] {
        assert!(
            html.contains(&format!("data-figure=\"{id}\"")),
            "figure {id} missing"
        );
    }
    // Each section holds its own figures.
    let pos = |needle: &str| html.find(needle).unwrap();
    assert!(pos("id=\"fig-hankel-singular-values\"") > pos("<section id=\"hankel\">"));
    assert!(pos("id=\"fig-hankel-singular-values\"") < pos("<section id=\"outputs\">"));
    assert!(pos("id=\"fig-eigenvalues\"") > pos("<section id=\"eigenvalues\">"));
}

#[test]
fn axes_are_labelled_with_units_and_legends() {
    let html = render_html(&sample_input(false)).unwrap();
    for label in [
        "time [s]",
        "y1 [rad]",
        "y2 [rad/s]",
        "membership μ [-]",
        "activation γ [-]",
        "σⱼ [-] (log scale)",
        "real part Re λ [-]",
        "residual y2 [rad/s]",
        // legends
        "measured",
        "one-step prediction",
        "free-run simulation",
        "unit circle |λ| = 1",
        "chosen order n",
        "n = 3",
    ] {
        assert!(html.contains(label), "label {label:?} missing");
    }
    // Hankel axis: log scale ticks printed as powers of ten.
    let hankel = svg_blocks(&html)
        .into_iter()
        .find(|b| b.contains("Hankel singular values"))
        .unwrap();
    assert!(
        hankel.contains("1e0") || hankel.contains("1e-1"),
        "no log ticks"
    );
}

#[test]
fn page_is_self_contained() {
    let html = render_html(&sample_input(false)).unwrap();
    let lower = html.to_ascii_lowercase();
    for bad in [
        "http://", "https://", "<script", "src=", "url(", "@import", "<link", "<iframe",
    ] {
        assert!(!lower.contains(bad), "page contains {bad:?}");
    }
    assert!(lower.starts_with("<!doctype html>"));
    assert!(lower.contains("<meta charset=\"utf-8\">"));
    // Every internal link points to an anchor that exists.
    for part in html.split("href=\"").skip(1) {
        let target = part.split('"').next().unwrap();
        assert!(target.starts_with('#'), "non-local link {target}");
        assert!(
            html.contains(&format!("id=\"{}\"", &target[1..])),
            "dangling {target}"
        );
    }
}

#[test]
fn metrics_settings_provenance_and_run_are_shown() {
    let input = sample_input(false);
    let html = render_html(&input).unwrap();
    let m = &input.metrics[0];
    assert!(html.contains(&format!("{:.2}", m.vaf_pct)));
    assert!(html.contains(&format!("{:.2}", m.fit_pct)));
    for text in [
        "fuzziness η",
        "narendra.csv",
        "samples 0–179",
        "100 Hz",
        "excite",
        "setpoint_rate_hz",
        "all rules stable",
        "natural frequency [Hz]",
    ] {
        assert!(html.contains(text), "{text:?} missing");
    }
}

#[test]
fn user_text_is_escaped() {
    let mut input = sample_input(false);
    input.title = "model <script>alert(1)</script> & co".into();
    input.comparisons[0].outputs[0].signal.name = "y<1>".into();
    input
        .settings
        .push(KeyValue::new("note", "\"quoted\" <b>bold</b>"));
    let html = render_html(&input).unwrap();
    assert!(!html.contains("<script>"));
    assert!(!html.contains("<b>bold</b>"));
    assert!(html.contains("model &lt;script&gt;alert(1)&lt;/script&gt; &amp; co"));
    assert!(html.contains("y&lt;1&gt;"));
}

#[test]
fn diverging_free_run_is_clipped_and_said_so() {
    let input = sample_input(true);
    let figs = render_figures(&input).unwrap();
    let out = figs.iter().find(|f| f.id == "output-y2-held-out").unwrap();
    assert!(out.caption.contains("clipped"), "{}", out.caption);
    let calm = figs.iter().find(|f| f.id == "output-y1-held-out").unwrap();
    assert!(!calm.caption.contains("clipped"));
}

#[test]
fn unstable_rule_is_flagged() {
    let mut input = sample_input(false);
    input.rules[1].eigenvalues[0] = Complex { re: 1.02, im: 0.1 };
    let html = render_html(&input).unwrap();
    assert!(html.contains("UNSTABLE rule"));
    assert!(html.contains("<span class=\"warn\">unstable</span>"));
}

#[test]
fn sections_without_data_say_so() {
    let mut input = sample_input(false);
    input.memberships.clear();
    input.activations.clear();
    input.run_summary = None;
    input.selection = None;
    let html = render_html(&input).unwrap();
    for s in Section::ALL {
        assert!(html.contains(&format!("<section id=\"{}\">", s.id())));
    }
    assert!(html.contains("No membership functions"));
    assert!(html.contains("there is no run summary"));
    assert!(html.contains("The structure was given, not searched for"));
}

#[test]
fn the_selection_section_lists_the_candidates_and_marks_the_delivered_one() {
    let html = render_html(&sample_input(false)).unwrap();
    let start = html.find("<section id=\"selection\">").unwrap();
    let section = &html[start..start + html[start..].find("</section>").unwrap()];
    assert!(
        section
            .contains("12 structures tried on 3 time-blocked folds of the training data; 2 failed"),
        "{section}"
    );
    // three fold columns, the delivered row in bold with its mean, the passed-over one noted
    assert!(
        section.contains("<th class=\"num\">fold 3 %</th>"),
        "{section}"
    );
    assert!(!section.contains("fold 4 %"), "{section}");
    assert!(
        section.contains(
            "<td><strong>1 rule(s), s 2, alpha=beta 20, n 4, shared-state, MOESP</strong></td>"
        ),
        "{section}"
    );
    assert!(
        section.contains("<strong>10.00</strong></td><td>delivered</td>"),
        "{section}"
    );
    assert!(
        section
            .contains("<td>passed over: its model on all the training data leaves its range</td>"),
        "{section}"
    );
    assert!(
        section.contains("1 of the 9 other scored structures"),
        "{section}"
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    let mut input = sample_input(false);
    input.comparisons[1].outputs[0]
        .free_run
        .as_mut()
        .unwrap()
        .pop();
    match render_html(&input) {
        Err(ReportError::LengthMismatch {
            what,
            expected,
            got,
            ..
        }) => {
            assert!(what.contains("free-run y1 on held-out"), "{what}");
            assert_eq!((expected, got), (80, 79));
        }
        other => panic!("expected LengthMismatch, got {other:?}"),
    }
    let mut input = sample_input(false);
    input.model.sample_time_s = 0.0;
    assert!(matches!(
        render_html(&input),
        Err(ReportError::NotPositive { .. })
    ));
    let mut input = sample_input(false);
    input.rules[0].order = 11;
    let e = render_html(&input).unwrap_err();
    assert!(e.to_string().contains("order 11"), "{e}");
    let mut input = sample_input(false);
    input.model.outputs.clear();
    assert!(matches!(render_html(&input), Err(ReportError::NoOutputs)));
}

#[test]
fn nan_and_huge_series_do_not_break_drawing() {
    let mut input = sample_input(false);
    let o = &mut input.comparisons[0].outputs[0];
    for v in o.measured.iter_mut().take(10) {
        *v = f64::NAN;
    }
    o.free_run = Some(vec![f64::INFINITY; o.measured.len()]);
    input.rules[0].hankel_singular_values = vec![0.0; 10];
    input.rules[0].order = 0;
    input.rules[1].eigenvalues.push(Complex {
        re: f64::NAN,
        im: 0.0,
    });
    let html = render_html(&input).unwrap();
    assert!(!html.contains("NaN\""), "NaN leaked into SVG coordinates");
}

#[test]
fn write_report_writes_html_and_svg_files() {
    let dir = std::env::temp_dir().join(format!("mavid-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let html_path = dir.join("report.html");
    let svg_dir = dir.join("svg");
    let out = write_report(
        &sample_input(false),
        &ReportOptions {
            html_path: html_path.clone(),
            svg_dir: Some(svg_dir.clone()),
        },
    )
    .unwrap();
    let html = std::fs::read_to_string(&html_path).unwrap();
    assert_eq!(out.html_bytes as usize, html.len());
    assert_eq!(out.figures.len(), 14);
    for f in &out.figures {
        let p = f.svg_path.as_ref().unwrap();
        assert_eq!(p, &svg_dir.join(format!("{}.svg", f.id)));
        let svg = std::fs::read_to_string(p).unwrap();
        // Standalone SVG keeps its namespace so it opens in any viewer.
        assert!(svg.starts_with("<svg") && svg.contains("xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.trim_end().ends_with("</svg>"));
    }
    // No temporary files left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
    let json = serde_json::to_value(&out).unwrap();
    assert!(json["html_path"].is_string());
    assert_eq!(json["figures"][0]["section"], "memberships");

    // A directory that does not exist is a clear error, not a panic.
    let err = write_report(
        &sample_input(false),
        &ReportOptions {
            html_path: dir.join("missing/dir/report.html"),
            svg_dir: None,
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("missing/dir/report.html"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn nan_survives_json_as_null() {
    let input = sample_input(false);
    let text = serde_json::to_string(&input).unwrap();
    let back: ReportInput = serde_json::from_str(&text).unwrap();
    let p = back.comparisons[0].outputs[0].one_step.as_ref().unwrap();
    assert!(p[0].is_nan());
    let orig = input.comparisons[0].outputs[0].one_step.as_ref().unwrap();
    assert_eq!(p.len(), orig.len());
    assert!((p[1] - orig[1]).abs() < 1e-12);
    assert_eq!(back.title, input.title);
    assert_eq!(back.rules.len(), 2);
    assert_eq!(back.memberships[1].style, CurveStyle::Line);
}

#[test]
fn long_series_are_thinned_so_the_page_stays_small() {
    // 150,000 samples per dataset (a long flight at 250 Hz is 10 minutes).
    let mut input = sample_input(false);
    let n = 150_000;
    for c in &mut input.comparisons {
        c.time_s = (0..n).map(|k| k as f64 * 0.004).collect();
        for o in &mut c.outputs {
            o.measured = (0..n).map(|k| (k as f64 * 0.001).sin()).collect();
            o.one_step = Some(o.measured.iter().map(|v| v + 0.01).collect());
            o.free_run = Some(o.measured.iter().map(|v| v * 0.9).collect());
        }
    }
    for a in &mut input.activations {
        a.time_s = (0..n).map(|k| k as f64 * 0.004).collect();
        a.activations = vec![
            (0..n).map(|k| (k as f64 * 0.0001).sin().abs()).collect(),
            (0..n)
                .map(|k| 1.0 - (k as f64 * 0.0001).sin().abs())
                .collect(),
        ];
    }
    let figs = render_figures(&input).unwrap();
    // Each long output gets an overview and a detail window where every sample is drawn.
    let detail = figs
        .iter()
        .find(|f| f.id == "output-y1-training-detail")
        .unwrap();
    assert!(
        detail.caption.contains("samples 74500–75499"),
        "{}",
        detail.caption
    );
    assert_eq!(figs.iter().filter(|f| f.id.ends_with("-detail")).count(), 4);
    let act = figs
        .iter()
        .find(|f| f.id == "activations-training")
        .unwrap();
    assert!(
        act.caption.contains("means over windows of 150 samples"),
        "{}",
        act.caption
    );
    let html = render_html(&input).unwrap();
    assert!(html.len() < 1_500_000, "page is {} bytes", html.len());
    for b in svg_blocks(&html) {
        for part in b.split("<polyline").skip(1) {
            let pts = part
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            assert!(pts.split_whitespace().count() <= 2 * plots::MAX_BUCKETS + 2);
        }
    }
}

#[test]
fn elements_are_balanced() {
    let html = render_html(&sample_input(false)).unwrap();
    for tag in [
        "section", "figure", "table", "div", "svg", "ul", "nav", "main", "header",
    ] {
        let open =
            html.matches(&format!("<{tag}>")).count() + html.matches(&format!("<{tag} ")).count();
        let close = html.matches(&format!("</{tag}>")).count();
        assert_eq!(
            open, close,
            "<{tag}> opened {open} times, closed {close} times"
        );
    }
}

#[test]
fn run_summary_long_lists_are_abbreviated() {
    let mut input = sample_input(false);
    let rates: Vec<f64> = (0..5000).map(|k| 50.0 + (k % 7) as f64 * 0.01).collect();
    input.run_summary = Some(serde_json::json!({
        "abort_reason": "link lost: no ATTITUDE for 1.5 s",
        "rates_hz": rates,
    }));
    let html = render_html(&input).unwrap();
    assert!(html.contains("(5000 values in all)"));
    assert!(html.len() < render_html(&sample_input(false)).unwrap().len() + 5_000);
    // A set abort reason is highlighted.
    assert!(html.contains("<th>abort_reason</th><td class=\"poor\">link lost"));
}
