//! The report of a real identified model: the paper's Narendra benchmark (§3.1) identified by
//! the core, evaluated on its training data and on held-out data from a different input, turned
//! into a report by `from_model`, and the `mavid report` command on files.

use std::process::Command;

#[path = "common/skip.rs"]
mod skip;

use mavid::experiments::narendra;
use mavid::ident::{self, AntecedentStructure};
use mavid::report::from_model::{from_model, ReportContext, ReportDataset};
use mavid::report::*;

fn model_and_data() -> (
    ident::FuzzyModel,
    mavid::data::Dataset,
    mavid::data::Dataset,
) {
    let train = narendra::dataset(100);
    // Held-out: the same plant driven by a different (two-tone) input.
    let held = narendra::dataset_with(
        120,
        |k| {
            let a = 2.0 * std::f64::consts::PI * k as f64;
            (
                0.8 * (a / 25.0).sin() + 0.2 * (a / 7.0).sin(),
                0.8 * (a / 25.0).cos() + 0.2 * (a / 11.0).cos(),
            )
        },
        "Narendra eq. 41, two-tone input",
    );
    let model = narendra::identify_clamped(
        &train,
        &narendra::paper_settings(AntecedentStructure::PerVariable, 0),
    )
    .unwrap();
    (model, train, held)
}

#[test]
fn report_of_the_narendra_model_has_every_figure_and_the_cores_numbers() {
    let (model, train, held) = model_and_data();
    let datasets = [
        ReportDataset {
            name: "training",
            role: DatasetRole::Training,
            data: &train,
            validation: None,
        },
        ReportDataset {
            name: "held-out",
            role: DatasetRole::HeldOut,
            data: &held,
            validation: None,
        },
    ];
    let input = from_model(&model, &datasets, &ReportContext::default()).unwrap();
    input.validate().unwrap();
    // A caller's own evaluation of the same data gives the same page (no second evaluation).
    let ctx = ReportContext::default();
    let evaluated: Vec<_> = [&train, &held]
        .iter()
        .map(|d| {
            let io = model.io_data(d).unwrap();
            mavid::ident::evaluate_with(&model, &io, ctx.x0).unwrap()
        })
        .collect();
    let given: Vec<ReportDataset> = datasets
        .iter()
        .zip(&evaluated)
        .map(|(d, v)| ReportDataset {
            validation: Some(v),
            ..*d
        })
        .collect();
    let reused = from_model(&model, &given, &ctx).unwrap();
    assert_eq!(
        serde_json::to_value(&reused.metrics).unwrap(),
        serde_json::to_value(&input.metrics).unwrap()
    );
    // (Debug text: the one-step prediction starts with NaN, which equals nothing.)
    assert_eq!(
        format!("{:?}", reused.comparisons),
        format!("{:?}", input.comparisons)
    );
    // Per-variable antecedent with 2 groups of 3 variables: one plot each, against y1 and y2.
    assert_eq!(input.memberships.len(), 2);
    assert_eq!(input.memberships[0].axis.name, "y1");
    assert_eq!(input.memberships[1].axis.name, "y2");
    assert_eq!(input.memberships[0].style, CurveStyle::Points);
    for m in &input.memberships {
        // Memberships of each sample sum to 1 over the fuzzy sets (eq. 7).
        for k in 0..m.x.len() {
            let s: f64 = m.memberships.iter().map(|mu| mu[k]).sum();
            assert!((s - 1.0).abs() < 1e-9, "sum {s}");
        }
    }
    assert_eq!(input.activations.len(), 2);
    for a in &input.activations {
        for k in 0..a.time_s.len() {
            let s: f64 = a.activations.iter().map(|g| g[k]).sum();
            assert!((s - 1.0).abs() < 1e-9);
        }
    }
    assert_eq!(input.rules.len(), 2);
    for r in &input.rules {
        assert_eq!(r.order, model.order);
        assert_eq!(r.eigenvalues.len(), model.order);
        assert!(r.hankel_singular_values.windows(2).all(|w| w[0] >= w[1]));
    }
    // The metrics are the core's own validation numbers.
    let v = ident::validate(&model, &held).unwrap();
    let row = input
        .metrics
        .iter()
        .find(|m| {
            m.dataset == "held-out" && m.prediction == Prediction::OneStep && m.output.name == "y2"
        })
        .unwrap();
    assert_eq!(row.vaf_pct, v.one_step[1].vaf_pct);
    assert_eq!(row.rmse, v.one_step[1].rmse);
    // Training one-step VAF of y1 as in the model's own training summary.
    let t = input
        .metrics
        .iter()
        .find(|m| {
            m.dataset == "training" && m.prediction == Prediction::OneStep && m.output.name == "y1"
        })
        .unwrap();
    assert!((t.vaf_pct - model.training.one_step[0].vaf_pct).abs() < 1e-9);

    let figs = render_figures(&input).unwrap();
    // 2 memberships + 2 activations + Hankel + 2×2 outputs + 2×2 residuals + eigenvalues, and
    // the frequency section's (its own tests: tests/freq_analyze.rs).
    let freq = figs
        .iter()
        .filter(|f| f.section == Section::Frequency)
        .count();
    assert!(freq >= 1);
    assert_eq!(figs.len() - freq, 14);
    let html = render_html(&input).unwrap();
    for s in Section::ALL {
        assert!(html.contains(&format!("<section id=\"{}\">", s.id())));
    }
    assert!(html.contains(&format!("n = {}", model.order)));
    assert!(html.contains("per-variable"));
    assert!(html.contains("z1 = [y1, y2, u1]"));
}

#[test]
fn mavid_report_command_writes_the_page_svgs_and_json() {
    let (model, train, held) = model_and_data();
    let dir = std::env::temp_dir().join(format!("mavid-report-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let model_path = dir.join("model.json");
    std::fs::write(&model_path, model.to_json().unwrap()).unwrap();
    let write = |name: &str, d: &mavid::data::Dataset| {
        let p = dir.join(name);
        let f = std::fs::File::create(&p).unwrap();
        mavid::data::csv::write_csv(f, d).unwrap();
        p
    };
    let train_csv = write("train.csv", &train);
    let held_csv = write("held.csv", &held);
    let html = dir.join("report.html");
    let out = Command::new(env!("CARGO_BIN_EXE_mavid"))
        .arg("report")
        .arg(&model_path)
        .arg(&train_csv)
        .arg("--validate-on")
        .arg(&held_csv)
        .arg("-o")
        .arg(&html)
        .arg("--svg-dir")
        .arg(dir.join("svg"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["html_path"], html.display().to_string());
    let figures = j["figures"].as_array().unwrap();
    let freq = figures
        .iter()
        .filter(|f| f["section"] == "frequency")
        .count();
    assert_eq!(figures.len() - freq, 14);
    for f in figures {
        let p = f["svg_path"].as_str().unwrap();
        assert!(std::path::Path::new(p).is_file(), "{p}");
    }
    assert_eq!(j["datasets"][0]["role"], "training");
    assert_eq!(j["datasets"][1]["name"], "held-out");
    assert_eq!(j["metrics"].as_array().unwrap().len(), 8);
    assert!(j["metrics"][0]["vaf_pct"].is_number());
    // stderr is not a terminal here: no progress output at all.
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = std::fs::read_to_string(&html).unwrap();
    assert_eq!(page.len() as u64, j["html_bytes"].as_u64().unwrap());
    assert!(!page.contains("http://") && !page.contains("https://"));

    // Bad input: a dataset without the model's channels is one clear error line.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "time,a,b\n0,1,2\n1,2,3\n2,3,4\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mavid"))
        .arg("report")
        .arg(&model_path)
        .arg(&bad)
        .arg("-o")
        .arg(dir.join("bad.html"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("u1"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("bad.html").exists());
    // MAVID_KEEP_REPORT_DIR=1 keeps the files (model, CSVs, report, SVGs) to look at.
    if std::env::var_os("MAVID_KEEP_REPORT_DIR").is_none() {
        std::fs::remove_dir_all(&dir).unwrap();
    } else {
        println!("kept {}", dir.display());
    }
}

#[test]
fn joint_and_linear_antecedents_are_reported() {
    let train = narendra::dataset(100);
    let ds = [ReportDataset {
        name: "training",
        role: DatasetRole::Training,
        data: &train,
        validation: None,
    }];
    // Joint antecedent on both outputs: one membership plot per component.
    let mut joint = narendra::paper_settings(AntecedentStructure::Joint, 0);
    joint.antecedent.groups = vec![vec!["y1".into(), "y2".into()]];
    let model = narendra::identify_clamped(&train, &joint).unwrap();
    let input = from_model(&model, &ds, &ReportContext::default()).unwrap();
    let axes: Vec<&str> = input
        .memberships
        .iter()
        .map(|m| m.axis.name.as_str())
        .collect();
    assert_eq!(axes, ["y1", "y2"]);
    assert!(input.memberships[0].set_labels[0].starts_with("cluster 1"));
    // Linear (one rule): no memberships, no activations, and the page says so.
    let linear = narendra::identify_clamped(
        &train,
        &narendra::paper_settings(AntecedentStructure::Linear, 0),
    )
    .unwrap();
    let input = from_model(&linear, &ds, &ReportContext::default()).unwrap();
    assert!(input.memberships.is_empty());
    assert!(input.activations.is_empty());
    assert_eq!(input.rules.len(), 1);
    let html = render_html(&input).unwrap();
    assert!(html.contains("No membership functions"));
    assert!(html.contains("<section id=\"activations\">"));
}

/// On a terminal (a pseudo-terminal made by util-linux `script`) the command shows its progress
/// and clears it at the end; with `--quiet` it shows nothing. Skips without `script`.
#[test]
fn progress_shows_on_a_terminal_and_not_with_quiet() {
    let have_script = Command::new("script")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !have_script {
        skip::skip(
            "report_from_model/progress_shows_on_a_terminal_and_not_with_quiet",
            "util-linux `script` not found, cannot make a terminal",
        );
        return;
    }
    let (model, train, _) = model_and_data();
    let dir = std::env::temp_dir().join(format!("mavid-report-tty-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.json"), model.to_json().unwrap()).unwrap();
    let f = std::fs::File::create(dir.join("train.csv")).unwrap();
    mavid::data::csv::write_csv(f, &train).unwrap();
    let on_tty = |extra: &str| {
        let cmd = format!(
            "{} report model.json train.csv -o r.html {extra} >/dev/null",
            env!("CARGO_BIN_EXE_mavid")
        );
        let out = Command::new("script")
            .args(["-q", "-e", "-c", &cmd, "/dev/null"])
            .current_dir(&dir)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let shown = on_tty("");
    assert!(shown.contains("evaluating the model"), "{shown:?}");
    assert!(
        shown.contains("\u{1b}[2K"),
        "progress line not cleared: {shown:?}"
    );
    let quiet = on_tty("--quiet");
    assert!(!quiet.contains("evaluating"), "{quiet:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
