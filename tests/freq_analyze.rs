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

fn fmt_msg(ty: u8, len: u8, name: &str, format: &str, labels: &str) -> Vec<u8> {
    let mut m = vec![0xA3, 0x95, 0x80, ty, len];
    for (s, n) in [(name, 4), (format, 16), (labels, 64)] {
        let mut b = s.as_bytes().to_vec();
        b.resize(n, 0);
        m.extend_from_slice(&b);
    }
    m
}

fn msg(out: &mut Vec<u8>, ty: u8, time_us: u64, fields: &[f32]) {
    out.extend_from_slice(&[0xA3, 0x95, ty]);
    out.extend_from_slice(&time_us.to_le_bytes());
    for f in fields {
        out.extend_from_slice(&f.to_le_bytes());
    }
}

/// A DataFlash log of an ArduCopter SYSTEMID run on roll (SIDS.Ax = 1): a 5° chirp from 0.5 to
/// 8 Hz in SIDD.Targ (degrees) at 100 Hz, and ATT.Roll (degrees) a first-order lag
/// y⁺ = a y + (1 − a) u of it, also in SIDD.Gx as a rate (deg/s).
fn sysid_bin(a: f64) -> Vec<u8> {
    let mut f = fmt_msg(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
    f.extend(fmt_msg(
        1,
        40,
        "SIDS",
        "QBfffffff",
        "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout",
    ));
    f.extend(fmt_msg(
        2,
        47,
        "SIDD",
        "Qfffffffff",
        "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay,Az",
    ));
    f.extend(fmt_msg(3, 19, "ATT", "Qff", "TimeUS,DesRoll,Roll"));
    let t0 = 10_000_000u64;
    f.extend_from_slice(&[0xA3, 0x95, 1]);
    f.extend_from_slice(&t0.to_le_bytes());
    f.push(1);
    for v in [5.0f32, 0.5, 8.0, 2.0, 1.0, 40.0, 1.0] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    let (mut y, mut prev) = (0.0f64, 0.0f64);
    let (f0, f1, dur) = (0.5f64, 8.0f64, 40.0f64);
    for k in 0..4000u64 {
        let t = k as f64 / 100.0;
        let phase = 2.0 * std::f64::consts::PI * f0 * dur / (f1 / f0).ln()
            * ((f1 / f0).powf(t / dur) - 1.0);
        let u = 5.0 * phase.sin();
        let us = t0 + 10_000 * k;
        let rate = (y - prev) * 100.0;
        msg(
            &mut f,
            2,
            us,
            &[
                t as f32,
                u as f32,
                0.0,
                rate as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                -9.8,
            ],
        );
        msg(&mut f, 3, us, &[u as f32, y as f32]);
        prev = y;
        y = a * y + (1.0 - a) * u;
    }
    f
}

#[test]
fn an_ardupilot_sysid_log_is_read_by_the_sysid_preset() {
    let dir = temp_dir("sysid");
    let a = 0.8;
    let log = dir.join("sysid.bin");
    std::fs::write(&log, sysid_bin(a)).unwrap();
    let (ok, j, err) = analyze(
        &[log.to_str().unwrap(), "--preset", "sysid", "--rate", "100"],
        &dir,
    );
    assert!(ok, "{err}");
    assert_eq!(j["inputs"], serde_json::json!(["SIDD.Targ"]));
    assert_eq!(j["outputs"], serde_json::json!(["ATT.Roll"]));
    let p = &j["pairs"][0];
    assert_eq!(
        p["input"]["unit"], "rad",
        "SIDD.Targ of an attitude axis is in degrees, read as rad"
    );
    assert!(
        j["axes"][0]["informative"].as_bool().unwrap(),
        "{}",
        j["axes"]
    );
    // The lag's −3 dB bandwidth, 3 dB below its value at the lowest coherent frequency.
    let f_lo = p["coherent_band_hz"][0].as_f64().unwrap();
    let dt = 0.01;
    let w = |f: f64| 2.0 * std::f64::consts::PI * f * dt;
    let h2 = |f: f64| (1.0 - a).powi(2) / (1.0 + a * a - 2.0 * a * w(f).cos());
    let g = h2(p["figures"]["range_hz"][0].as_f64().unwrap()) * 10f64.powf(-0.3);
    let want = ((1.0 + a * a - (1.0 - a).powi(2) / g) / (2.0 * a)).acos() / w(1.0);
    let bw = p["figures"]["bandwidth_hz"].as_f64().unwrap();
    assert!(
        (bw / want - 1.0).abs() < 0.10,
        "{bw} vs {want} (band from {f_lo} Hz)"
    );
    // A log without a SYSTEMID run: a clear error naming what is missing.
    let plain = dir.join("plain.bin");
    let mut f = fmt_msg(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
    f.extend(fmt_msg(3, 19, "ATT", "Qff", "TimeUS,DesRoll,Roll"));
    for k in 0..200u64 {
        msg(&mut f, 3, 1_000_000 + 10_000 * k, &[0.0, 0.0]);
    }
    std::fs::write(&plain, f).unwrap();
    let (ok, _, err) = analyze(&[plain.to_str().unwrap(), "--preset", "sysid"], &dir);
    assert!(!ok && err.contains("SIDD"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
