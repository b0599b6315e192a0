//! `mavid analyze` through the real binary: real logs (verdicts, the band of good coherence,
//! "not informative" for a flight without excitation), a multisine read at its lines, a model
//! overlaid, and clear errors for bad data. docs/analyze.md.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/skip.rs"]
mod skip;

fn shared_logs(test: &str) -> Option<PathBuf> {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let p = base.join("flight-logs");
    if p.is_dir() {
        Some(p)
    } else {
        skip::skip(
            test,
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                p.display()
            ),
        );
        None
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-analyze-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn analyze(args: &[&str], dir: &Path) -> (bool, serde_json::Value, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mavid"))
        .arg("analyze")
        .args(args)
        .arg("-o")
        .arg(dir.join("a.html"))
        .arg("--svg-dir")
        .arg(dir.join("svg"))
        .arg("--json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let j = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.success(), j, stderr)
}

#[test]
fn real_logs_get_a_verdict_per_axis_and_a_flight_without_excitation_is_not_informative() {
    let Some(logs) = shared_logs("real_logs_get_a_verdict_per_axis") else {
        return;
    };
    let mut informative = 0;
    for name in [
        "arducopter-dronekit-flight.tlog",
        "erlebrain-APM-7.BIN",
        "pxf-copter-09-10-2014-31.BIN",
        "arducopter-3.3-30-3-2015_73.BIN",
    ] {
        let dir = temp_dir(&name.replace('.', "-"));
        let log = logs.join(name);
        let (ok, j, err) = analyze(&[log.to_str().unwrap(), "--preset", "attitude"], &dir);
        assert!(ok, "{name}: {err}");
        let axes = j["axes"].as_array().unwrap();
        assert_eq!(axes.len(), 3, "{name}");
        let figures = j["figures"].as_array().unwrap();
        for a in axes {
            let text = a["text"].as_str().unwrap();
            let axis = a["axis"].as_str().unwrap();
            assert!(text.starts_with(axis), "{text}");
            let input = a["input"].as_str().unwrap();
            let has = |kind: &str| {
                figures.iter().any(|f| {
                    let id = f["id"].as_str().unwrap();
                    id.ends_with(kind) && id.contains(&slug(input))
                })
            };
            // The coherence is always drawn; a Bode plot only where the axis is informative.
            assert!(has("-coherence"), "{name} {input}: {figures:?}");
            if a["informative"].as_bool().unwrap() {
                informative += 1;
                assert!(text.contains("coherent from"), "{text}");
                assert!(a["band_hz"].is_array());
                assert!(has("-magnitude") && has("-phase"), "{name} {input}");
            } else {
                assert!(text.contains("not informative"), "{text}");
                assert!(
                    !has("-magnitude"),
                    "{name} {input}: a Bode plot of an uninformative axis"
                );
            }
        }
        if name.ends_with(".tlog") {
            // A guided flight of set points that the copter just follows: nothing to learn.
            assert!(
                axes.iter().all(|a| !a["informative"].as_bool().unwrap()),
                "{name}: {axes:?}"
            );
        }
        let html = std::fs::read_to_string(dir.join("a.html")).unwrap();
        assert!(html.contains("<section id=\"frequency\">"));
        assert!(html.contains("γ² ≥ 0.6"));
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(
        informative >= 3,
        "the stick-flown logs have some informative axes"
    );
}

/// The figure-id form of a channel name (as the report's ids).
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

fn write_csv(path: &Path, header: &str, rows: impl Iterator<Item = Vec<f64>>) {
    let mut s = format!("{header}\n");
    for r in rows {
        let cells: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// A first-order lag y⁺ = a y + (1 − a) u at 50 Hz driven by a multisine on harmonics 1..30
/// of 0.1 Hz.
fn multisine_data(path: &Path) -> f64 {
    let (fs, a) = (50.0, 0.9);
    let mut y = 0.0;
    let rows = (0..3000).map(move |k| {
        let t = k as f64 / fs;
        let u: f64 = (1..=30)
            .map(|i| {
                let p = -std::f64::consts::PI * (i * (i - 1)) as f64 / 30.0;
                (2.0 * std::f64::consts::PI * 0.1 * i as f64 * t + p).sin()
            })
            .sum();
        let row = vec![t, u, y];
        y = a * y + (1.0 - a) * u;
        row
    });
    write_csv(path, "t,u,y", rows);
    a
}

#[test]
fn a_multisine_is_read_at_its_lines_and_matches_the_plant() {
    let dir = temp_dir("multisine");
    let data = dir.join("ms.csv");
    let a = multisine_data(&data);
    let (ok, j, err) = analyze(
        &[data.to_str().unwrap(), "--inputs", "u", "--outputs", "y"],
        &dir,
    );
    assert!(ok, "{err}");
    let p = &j["pairs"][0];
    assert_eq!(p["estimator"], "lines");
    assert!(
        j["axes"][0]["informative"].as_bool().unwrap(),
        "{}",
        j["axes"]
    );
    // |H|² = (1−a)²/(1 + a² − 2a cos ωT); the bandwidth is where it is 3 dB below its value at
    // the first line (0.1 Hz).
    let dt = 0.02;
    let w = |f: f64| 2.0 * std::f64::consts::PI * f * dt;
    let h2 = |f: f64| (1.0 - a).powi(2) / (1.0 + a * a - 2.0 * a * w(f).cos());
    let g = h2(0.1) * 10f64.powf(-0.3);
    let want = ((1.0 + a * a - (1.0 - a).powi(2) / g) / (2.0 * a)).acos() / w(1.0);
    let bw = p["figures"]["bandwidth_hz"].as_f64().unwrap();
    assert!((bw / want - 1.0).abs() < 0.03, "{bw} vs {want}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_data_gets_a_clear_message() {
    let dir = temp_dir("bad");
    let data = dir.join("nan.csv");
    write_csv(
        &data,
        "t,u,y",
        (0..500).map(|k| {
            vec![
                k as f64 * 0.02,
                (k as f64 * 0.3).sin(),
                if k == 77 { f64::NAN } else { 0.0 },
            ]
        }),
    );
    // The reader drops the non-finite sample and interpolates (docs/data.md); the analysis runs
    // and finds the constant output says nothing.
    let (ok, j, err) = analyze(
        &[data.to_str().unwrap(), "--inputs", "u", "--outputs", "y"],
        &dir,
    );
    assert!(ok, "{err}");
    assert!(
        !j["axes"][0]["informative"].as_bool().unwrap(),
        "{}",
        j["axes"]
    );
    let (ok, _, err) = analyze(&[data.to_str().unwrap()], &dir);
    assert!(!ok && err.contains("--inputs"), "{err}");
    let (ok, _, err) = analyze(
        &[data.to_str().unwrap(), "--inputs", "nope", "--outputs", "y"],
        &dir,
    );
    assert!(!ok && err.contains("nope"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
