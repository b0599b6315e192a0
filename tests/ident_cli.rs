//! `mavid identify` / `mavid validate` end to end through the real binary: held-out metrics,
//! predictions that let anyone recompute the metrics, typed errors, and the DaISy sets when
//! ../shared/data is present.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/skip.rs"]
mod skip;

fn mavid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavid"))
}

/// Run `cmd`, require success (showing its stderr otherwise) and parse its stdout as JSON.
fn json_of(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-ident-cli-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The second-order two-input two-output system of these tests, sampled at 100 Hz:
/// `sample(k)` gives the inputs u1, u2 and the output noise of y1, y2 at sample k.
fn write_system_csv(path: &Path, n: usize, mut sample: impl FnMut(usize) -> [f64; 4]) {
    let mut s = String::from("t,u1,u2,y1,y2\n");
    let (mut x1, mut x2) = (0.0f64, 0.0f64);
    for k in 0..n {
        let [u1, u2, e1, e2] = sample(k);
        let y1 = x1 + e1;
        let y2 = x1 - x2 + e2;
        s.push_str(&format!("{},{u1},{u2},{y1},{y2}\n", k as f64 * 0.01));
        let n1 = 0.9 * x1 + 0.2 * x2 + u1;
        let n2 = -0.1 * x1 + 0.7 * x2 + 0.5 * u2;
        x1 = n1;
        x2 = n2;
    }
    std::fs::write(path, s).unwrap();
}

/// The system driven by white noise, with a little output noise.
/// Uniform values in [−0.5, 0.5) from a linear congruential generator seeded with `seed`.
fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }
}

fn write_linear_csv(path: &Path, n: usize) {
    let mut rnd = uniform(12345);
    write_system_csv(path, n, |_| {
        let (u1, u2) = (rnd(), rnd());
        [u1, u2, 0.001 * rnd(), 0.001 * rnd()]
    });
}

fn vaf(y: &[f64], yh: &[f64]) -> f64 {
    let n = y.len() as f64;
    let var = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n
    };
    let e: Vec<f64> = y.iter().zip(yh).map(|(a, b)| a - b).collect();
    100.0 * (1.0 - var(&e) / var(y))
}

#[test]
fn identify_split_then_validate_with_predictions() {
    let dir = tmpdir("split");
    let data = dir.join("data.csv");
    write_linear_csv(&data, 2000);
    let model = dir.join("model.json");
    let j = json_of(
        mavid()
            .args(["identify"])
            .arg(&data)
            .args([
                "--inputs",
                "u1,u2",
                "--outputs",
                "y1,y2",
                "--s",
                "4",
                "--alpha",
                "8",
                "--beta",
                "8",
                "--split",
                "0.7",
                "--json",
                "-o",
            ])
            .arg(&model),
    );
    assert_eq!(j["samples"], 1400);
    assert_eq!(j["rules"], 2);
    assert!(j["order"].as_u64().unwrap() >= 1);
    for key in ["one_step", "free_run"] {
        for m in j["held_out"][key].as_array().unwrap() {
            assert!(m["vaf_pct"].as_f64().unwrap() > 95.0, "{key}: {m}");
        }
    }
    // validate on the full file, writing predictions; recompute VAF from the file.
    let pred = dir.join("pred.csv");
    let v = json_of(
        mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .arg("--predictions")
            .arg(&pred)
            .arg("--json"),
    );
    let first = v["first_sample"].as_u64().unwrap() as usize;
    let text = std::fs::read_to_string(&pred).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,y1,y1_one_step,y1_free_run,y2,y2_one_step,y2_free_run"
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 2000);
    // The initial state (default --x0 estimate) is fitted from the first scored sample on, so
    // neither prediction is defined before it: empty cells, not extrapolated values.
    assert!(first >= 1);
    for r in &rows[..first] {
        for j_out in 0..2 {
            assert!(
                r[2 + 3 * j_out].is_empty() && r[3 + 3 * j_out].is_empty(),
                "{r:?}"
            );
        }
    }
    for (j_out, name) in ["y1", "y2"].iter().enumerate() {
        for (kind, off) in [("one_step", 1), ("free_run", 2)] {
            let y: Vec<f64> = rows[first..]
                .iter()
                .map(|r| r[1 + 3 * j_out].parse().unwrap())
                .collect();
            let yh: Vec<f64> = rows[first..]
                .iter()
                .map(|r| r[1 + 3 * j_out + off].parse().unwrap())
                .collect();
            let reported = v[kind][j_out]["vaf_pct"].as_f64().unwrap();
            assert!(
                (vaf(&y, &yh) - reported).abs() < 1e-6,
                "{name} {kind}: {} vs {reported}",
                vaf(&y, &yh)
            );
        }
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tmpdir("bad");
    let data = dir.join("data.csv");
    write_linear_csv(&data, 300);
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args(["--inputs", "u1,u9", "--outputs", "y1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("u9") && err.contains("u1, u2, y1, y2"),
        "{err}"
    );
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args(["--inputs", "u1", "--outputs", "y1", "--eta", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("greater than 1"));
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args(["--inputs", "u1", "--outputs", "y1", "--s", "200"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("too few samples"));
}

fn shared_data() -> Option<PathBuf> {
    let p = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")));
    p.join("daisy/cd_player_arm.csv").is_file().then_some(p)
}

#[test]
fn daisy_cd_player_identifies() {
    let Some(root) = shared_data() else {
        skip::skip(
            "ident_cli/daisy_cd_player_identifies",
            "no daisy/cd_player_arm.csv in $MAVID_SHARED_DATA or ../shared/data",
        );
        return;
    };
    let j = json_of(
        mavid()
            .arg("identify")
            .arg(root.join("daisy/cd_player_arm.csv"))
            .args([
                "--inputs",
                "u1,u2",
                "--outputs",
                "y1,y2",
                "--sample-time",
                "1",
                "--antecedent",
                "linear",
                "--s",
                "2",
                "--alpha",
                "15",
                "--beta",
                "15",
                "--order",
                "4",
                "--split",
                "0.7324",
                "--json",
            ]),
    );
    assert_eq!(j["samples"], 1500);
    for m in j["held_out"]["one_step"].as_array().unwrap() {
        assert!(m["vaf_pct"].as_f64().unwrap() > 90.0, "{m}");
    }
}

#[test]
fn auto_tries_the_given_antecedents_and_refinement_and_reports_them() {
    let dir = tmpdir("auto");
    let data = dir.join("data.csv");
    write_linear_csv(&data, 1200);
    let j = json_of(
        mavid()
            .args(["identify"])
            .arg(&data)
            .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto"])
            .args([
                "--auto-rules",
                "1,2",
                "--auto-s",
                "2,4",
                "--auto-orders",
                "2,3",
            ])
            .args([
                "--auto-antecedent",
                "joint:y1",
                "--auto-eta",
                "1.25,2",
                "--json",
                "-q",
                "--no-report",
            ]),
    );
    let trials = j["auto_trials"].as_array().unwrap();
    let fuzzy_with = |a: u64| {
        trials
            .iter()
            .any(|t| t["rules"] == 2 && t["antecedent"] == a && t["holdout_error_pct"].is_number())
    };
    assert!(fuzzy_with(0) && fuzzy_with(1), "both antecedents tried");
    // Both fuzziness values, for fuzzy trials only.
    for eta in [1.25, 2.0] {
        assert!(trials
            .iter()
            .any(|t| t["rules"] == 2 && t["fuzziness"].as_f64() == Some(eta)));
    }
    assert!(trials
        .iter()
        .filter(|t| t["rules"] == 1)
        .all(|t| t.get("fuzziness").is_none()));
    assert!(trials.iter().any(|t| t["refined"] == "linear"));
    assert!(trials.iter().any(|t| t["local_ridge"].is_number()));
    // The system is linear and second order: the winner simulates the training data closely.
    let free: Vec<f64> = j["training"]["free_run"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["vaf_pct"].as_f64().unwrap())
        .collect();
    assert!(free.iter().all(|v| *v > 99.0), "{free:?}");
    // An impossible fuzziness is a clear error, not a table of failed trials.
    let e = mavid()
        .args(["identify"])
        .arg(&data)
        .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto"])
        .args(["--auto-eta", "1.0", "-q", "--no-report"])
        .output()
        .unwrap();
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(msg.contains("fuzziness eta must be"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A periodic input (period 40 samples) through the same linear system.
fn write_periodic_csv(path: &Path, n: usize) {
    write_system_csv(path, n, |k| {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 40.0;
        // Several harmonics so that the regressor is not rank-deficient, and output noise.
        let u1 = a.sin() + 0.5 * (3.0 * a).sin() + 0.3 * (5.0 * a).cos() + 0.2 * (7.0 * a).sin();
        let u2 = a.cos() + 0.4 * (2.0 * a).sin() + 0.3 * (4.0 * a).cos() + 0.2 * (6.0 * a).sin();
        let noise = 0.001 * (((k * 7919) % 997) as f64 / 997.0 - 0.5);
        [u1, u2, noise, -noise]
    });
}

#[test]
fn gustafson_kessel_derived_antecedent_and_a_separate_selection_set() {
    let dir = tmpdir("gk");
    let data = dir.join("data.csv");
    let other = dir.join("other.csv");
    let periodic = dir.join("periodic.csv");
    write_linear_csv(&data, 1200);
    write_linear_csv(&other, 600);
    write_periodic_csv(&periodic, 800);
    // A 2-rule, order-2 model of `data` with `extra` flags, written to `path` and read back.
    let identify_model = |extra: &[&str], path: &Path| -> serde_json::Value {
        let out = mavid()
            .args(["identify"])
            .arg(&data)
            .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--rules", "2"])
            .args(extra)
            .args(["--order", "2", "-q", "--no-report", "-o"])
            .arg(path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let model = dir.join("m.json");
    // GK clustering on a derived variable (input minus output) and an output.
    let m = identify_model(&["--antecedent", "joint:u1-y1,y2@gk"], &model);
    assert_eq!(m["antecedent"]["clustering"], "gk");
    let g = &m["antecedent"]["groups"][0];
    assert_eq!(g["variables"], serde_json::json!(["u1-y1", "y2"]));
    assert_eq!(g["norms"].as_array().unwrap().len(), 2);
    // The free-run VAF of the first output of a saved model on the other data.
    let validate_vaf = |path: &Path| -> (f64, serde_json::Value) {
        let v = json_of(
            mavid()
                .args(["validate"])
                .arg(path)
                .arg(&other)
                .args(["--json"]),
        );
        (v["free_run"][0]["vaf_pct"].as_f64().unwrap(), v)
    };
    // The saved model validates on other data (the derived variable is computed there too).
    let (vaf, vj) = validate_vaf(&model);
    assert!(vaf > 95.0, "{vj}");
    // Possibilistic FCM by flag: round fuzzy sets (no norms), recorded in the model.
    let pmodel = dir.join("p.json");
    let pm = identify_model(&["--clustering", "pfcm"], &pmodel);
    assert_eq!(pm["antecedent"]["clustering"], "pfcm");
    assert!(pm["antecedent"]["groups"][0].get("norms").is_none());
    let (vaf, pv) = validate_vaf(&pmodel);
    assert!(vaf > 95.0, "{pv}");
    // --affine: the pseudo-input `1` joins the inputs (every B and D gets its column), the
    // minimum-norm least squares is used, and the model validates on data without a `1` channel.
    let amodel = dir.join("a.json");
    let am = identify_model(&["--affine"], &amodel);
    let names: Vec<&str> = am["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["u1", "u2", "1"]);
    assert_eq!(am["settings"]["least_squares"], "minimum-norm");
    let b = &am["rules"][0]["state_space"]["b"];
    assert_eq!(
        b["cols"]
            .as_u64()
            .or(b[0].as_array().map(|r| r.len() as u64)),
        Some(3),
        "{b}"
    );
    let (vaf, av) = validate_vaf(&amodel);
    assert!(vaf > 95.0, "{av}");
    // A linear subspace model with the affine term (the constant is kept out of the block
    // Hankel matrix, its B and D columns fitted with the rest) validates as well.
    let smodel = dir.join("s.json");
    let out = mavid()
        .args(["identify"])
        .arg(&data)
        .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--rules", "1"])
        .args([
            "--method", "moesp", "--alpha", "10", "--order", "2", "--affine",
        ])
        .args(["-q", "--no-report", "-o"])
        .arg(&smodel)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (vaf, sv) = validate_vaf(&smodel);
    assert!(vaf > 95.0, "{sv}");
    // An unknown clustering and an unresolvable derived variable are clear errors.
    for (ante, needle) in [
        ("joint:y1@kmeans", "unknown clustering"),
        ("joint:u1-q", "u1-q"),
    ] {
        let e = mavid()
            .args(["identify"])
            .arg(&data)
            .args([
                "--inputs",
                "u1,u2",
                "--outputs",
                "y1,y2",
                "--antecedent",
                ante,
            ])
            .args(["-q", "--no-report"])
            .output()
            .unwrap();
        assert!(!e.status.success());
        let msg = String::from_utf8_lossy(&e.stderr);
        assert!(msg.contains(needle), "{ante}: {msg}");
        assert!(!msg.contains("panicked"), "{msg}");
    }
    // Periodic training input: --auto says so; --auto-select scores on the other file instead.
    let auto = |extra: &[&str]| {
        json_of(
            mavid()
                .args(["identify"])
                .arg(&periodic)
                .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto"])
                .args(["--auto-rules", "1", "--auto-s", "2", "--auto-orders", "2,3"])
                .args(["--json", "-q", "--no-report"])
                .args(extra),
        )
    };
    let j = auto(&[]);
    assert_eq!(j["auto_holdout_input_period"], 40);
    assert_eq!(j["auto_selected_on"], "holdout");
    let other_s = other.display().to_string();
    let j = auto(&["--auto-select", &other_s]);
    assert_eq!(j["auto_selected_on"], other_s.as_str());
    assert!(j["auto_holdout_input_period"].is_null());
    let best = j["auto_trials"][0]["holdout_error_pct"].as_f64().unwrap();
    assert!(best < 5.0, "the linear system is found: {best}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fresh folder `name` holding offset.csv: the test system of `rows` samples with
/// `offset(k)` added to y1 at sample k (through the "noise" slot).
fn offset_csv(name: &str, rows: usize, offset: impl Fn(usize) -> f64) -> (PathBuf, PathBuf) {
    let dir = tmpdir(name);
    let data = dir.join("offset.csv");
    let mut rnd = uniform(777);
    write_system_csv(&data, rows, |k| {
        let (u1, u2) = (rnd(), rnd());
        [u1, u2, offset(k) + 0.001 * rnd(), 0.001 * rnd()]
    });
    (dir, data)
}

#[test]
fn auto_affine_tries_both_consequents_and_keeps_the_offset_model() {
    // The test system with a constant offset of 2 on y1.
    let (dir, data) = offset_csv("auto-affine", 1200, |_| 2.0);
    let j = json_of(
        mavid()
            .args(["identify"])
            .arg(&data)
            .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto"])
            .args(["--auto-affine", "--auto-rules", "1", "--auto-s", "2"])
            .args(["--auto-orders", "2,3", "--json", "-q", "--no-report"]),
    );
    let trials = j["auto_trials"].as_array().unwrap();
    for affine in [true, false] {
        assert!(
            trials
                .iter()
                .any(|t| t["affine"] == affine && t["holdout_error_pct"].is_number()),
            "no finished trial with affine = {affine}"
        );
    }
    // Only the affine model can give y1 its offset: it scores best and is the one kept.
    assert_eq!(trials[0]["affine"], true, "{}", trials[0]);
    let fit: Vec<f64> = j["training"]["free_run"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["fit_pct"].as_f64().unwrap())
        .collect();
    assert!(fit.iter().all(|v| *v > 90.0), "{fit:?}");
    // --affine and --auto-affine together are refused.
    let e = mavid()
        .args(["identify"])
        .arg(&data)
        .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto"])
        .args(["--auto-affine", "--affine", "-q", "--no-report"])
        .output()
        .unwrap();
    assert!(!e.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Free-run VAF per output from a `--json` metrics list (`[{name, vaf_pct, ..}]`).
fn free_run_vafs(list: &serde_json::Value) -> Vec<f64> {
    list.as_array()
        .unwrap()
        .iter()
        .map(|m| m["vaf_pct"].as_f64().unwrap())
        .collect()
}

#[test]
fn identify_validate_and_report_print_the_same_vaf_for_the_same_model_and_data() {
    // A refined two-rule model: it carries an estimated training initial state, so a figure
    // computed from another initial state than the one printed would show here.
    let dir = tmpdir("same-vaf");
    let (train, held) = (dir.join("train.csv"), dir.join("held.csv"));
    write_linear_csv(&train, 1200);
    write_system_csv(&held, 600, |k| {
        let a = k as f64 * 0.05;
        [a.sin(), (1.7 * a).cos(), 0.0, 0.0]
    });
    let model = dir.join("model.json");
    let id = json_of(
        mavid()
            .args(["identify"])
            .arg(&train)
            .args([
                "--inputs",
                "u1,u2",
                "--outputs",
                "y1,y2",
                "--rules",
                "2",
                "--order",
                "2",
                "--refine",
                "--no-report",
                "--json",
                "-o",
            ])
            .arg(&model)
            .arg("--validate-on")
            .arg(&held),
    );
    assert_eq!(id["x0"], "estimate");
    let validate =
        |data: &Path| json_of(mavid().arg("validate").arg(&model).arg(data).arg("--json"));
    let (vt, vh) = (validate(&train), validate(&held));
    let report = json_of(
        mavid()
            .arg("report")
            .arg(&model)
            .arg(&train)
            .arg("--validate-on")
            .arg(&held)
            .arg("-o")
            .arg(dir.join("report.html"))
            .arg("--json"),
    );
    let report_vafs = |dataset: &str| -> Vec<f64> {
        report["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["dataset"] == dataset && m["prediction"] == "free-run")
            .map(|m| m["vaf_pct"].as_f64().unwrap())
            .collect()
    };
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let printed_train = free_run_vafs(&id["training"]["free_run"]);
    let printed_held = free_run_vafs(&id["held_out"]["free_run"]);
    assert_eq!(printed_train.len(), 2);
    assert_eq!(printed_train, free_run_vafs(&saved["training"]["free_run"]));
    assert_eq!(printed_train, free_run_vafs(&vt["free_run"]));
    assert_eq!(printed_train, report_vafs("training"));
    assert_eq!(printed_held, free_run_vafs(&vh["free_run"]));
    assert_eq!(printed_held, report_vafs("held-out"));
}

/// The channels of [`write_linear_csv`]'s file, without a report.
const LINEAR_ARGS: [&str; 5] = ["--inputs", "u1,u2", "--outputs", "y1,y2", "--no-report"];

/// A fresh folder `name` holding data.csv of [`write_linear_csv`] with `rows` rows.
fn linear_csv(name: &str, rows: usize) -> (PathBuf, PathBuf) {
    let dir = tmpdir(name);
    let data = dir.join("data.csv");
    write_linear_csv(&data, rows);
    (dir, data)
}

/// `mavid identify DATA` with [`LINEAR_ARGS`].
fn identify_linear(data: &Path) -> Command {
    let mut cmd = mavid();
    cmd.arg("identify").arg(data).args(LINEAR_ARGS);
    cmd
}

#[test]
fn one_rule_is_the_linear_model_and_a_fuzzy_one_needs_two() {
    let (dir, data) = linear_csv("one-rule", 600);
    let args = LINEAR_ARGS;
    let j = json_of(
        identify_linear(&data)
            .args(["--rules", "1", "--json", "-o"])
            .arg(dir.join("m.json")),
    );
    assert_eq!(j["rules"], 1, "{j}");
    for (rules, extra) in [("1", Some("joint")), ("0", None)] {
        let mut cmd = mavid();
        cmd.arg("identify")
            .arg(&data)
            .args(args)
            .args(["--rules", rules]);
        if let Some(a) = extra {
            cmd.args(["--antecedent", a]);
        }
        let out = cmd.output().unwrap();
        assert!(!out.status.success(), "--rules {rules} {extra:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("at least 2 (got {rules})")) && err.contains("--rules 1"),
            "{err}"
        );
    }
}

#[test]
fn an_impulse_response_is_one_rule_that_fits_a_stable_system_and_refuses_two() {
    // Poles 0.8 ± 0.1i (modulus 0.81): after 50 taps the response is below 1e-4 of its peak.
    let (_dir, data) = linear_csv("fir", 3000);
    let args = LINEAR_ARGS;
    let j = json_of(
        identify_linear(&data)
            .args(["--method", "fir", "--alpha", "25", "--beta", "25"])
            .args(["--split", "0.7", "--json"]),
    );
    assert_eq!(j["rules"], 1, "{j}");
    // Two inputs, 50 taps: a shift register of 49 past values each, all poles at 0.
    assert_eq!(j["order"], 98, "{j}");
    assert_eq!(j["spectral_radius"][0], 0.0, "{j}");
    for o in j["held_out"]["free_run"].as_array().unwrap() {
        let v = o["vaf_pct"].as_f64().unwrap();
        assert!(v > 99.0, "{o}");
    }
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args(args)
        .args(["--method", "fir", "--rules", "2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("one rule"), "{err}");
}

#[test]
fn an_offset_the_inputs_do_not_explain_is_measured_and_noted() {
    // y1 steps up by 0.5 over the last 30 % (a drift no input explains); y2 does not.
    let (dir, data) = offset_csv("offset", 2000, |k| if k >= 1400 { 0.5 } else { 0.0 });
    let run = |extra: &[&str]| {
        identify_linear(&data)
            .args(["--rules", "1", "--split", "0.7"])
            .args(extra)
            .output()
            .unwrap()
    };
    let j: serde_json::Value = serde_json::from_slice(&run(&["--json"]).stdout).unwrap();
    let free = j["held_out"]["free_run"].as_array().unwrap();
    let bias = |i: usize| free[i]["bias"].as_f64().unwrap();
    assert!((bias(0) - 0.5).abs() < 0.05, "{}", free[0]);
    assert!(bias(1).abs() < 0.01, "{}", free[1]);
    let training = j["training"]["free_run"].as_array().unwrap();
    assert!(
        training[0]["bias"].as_f64().unwrap().abs() < 0.01,
        "{}",
        training[0]
    );
    let text = String::from_utf8_lossy(&run(&[]).stdout).into_owned();
    let notes: Vec<&str> = text.lines().filter(|l| l.contains("is offset")).collect();
    assert_eq!(notes.len(), 1, "{text}");
    assert!(notes[0].contains("y1: the free run is offset"), "{text}");
    // The report says it too, once, under the metrics table.
    let report = dir.join("r.html");
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args([
            "--inputs",
            "u1,u2",
            "--outputs",
            "y1,y2",
            "--rules",
            "1",
            "--split",
            "0.7",
        ])
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(&report).unwrap();
    assert_eq!(html.matches("the free run is offset").count(), 1);
    assert!(html.contains("<th class=\"num\">mean error</th>"));
}

#[test]
fn auto_records_the_in_sample_fit_that_the_information_criteria_weigh() {
    let (_dir, data) = linear_csv("aic", 1200);
    let grid = [
        "--auto",
        "--auto-rules",
        "1",
        "--auto-s",
        "2",
        "--auto-orders",
        "1,2",
    ];
    let j = json_of(identify_linear(&data).args(grid).args([
        "--auto-methods",
        "okid",
        "--auto-choice",
        "aic",
        "--json",
    ]));
    let trials = j["auto_trials"].as_array().unwrap();
    let scored: Vec<_> = trials
        .iter()
        .filter(|t| t["holdout_error_pct"].is_number())
        .collect();
    assert!(!scored.is_empty(), "{j}");
    for t in scored {
        let fit = t["fit_errors_pct"].as_array().unwrap();
        let n: Vec<u64> = t["fit_samples"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        // Three folds, each fitted on more of the data than the one before; two outputs.
        assert_eq!(fit.len(), 3, "{t}");
        assert!(n.len() == 3 && n[0] < n[1] && n[1] < n[2], "{t}");
        assert!(fit.iter().all(|e| e.as_array().unwrap().len() == 2), "{t}");
    }
    // The order 2 system: its in-sample fit is far closer than order 1's, and AIC takes it.
    assert_eq!(j["order"], 2, "{j}");
    let out = identify_linear(&data)
        .args(grid)
        .args(["--auto-choice", "smallest"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("aic") && err.contains("one-se"), "{err}");
    // The criteria need the folds' in-sample runs: not with a state fitted on each fold.
    let out = identify_linear(&data)
        .args(grid)
        .args(["--auto-choice", "bic", "--auto-x0", "estimate"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--auto-x0 model"), "{err}");
}

#[test]
fn the_report_carries_the_warnings_of_the_search() {
    // The short record of the test below: its search warns that the grid was capped, and the
    // HTML report says so at the top of the page, as the terminal and --json do.
    let (dir, data) = linear_csv("short-record-report", 50);
    let out = mavid()
        .arg("identify")
        .arg(&data)
        .args(["--inputs", "u1,u2", "--outputs", "y1,y2", "--auto", "-o"])
        .arg(dir.join("m.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: the shortest fitting part"),
        "{stderr}"
    );
    let html = std::fs::read_to_string(dir.join("m.report.html")).unwrap();
    assert!(
        html.contains("Warning: The shortest fitting part of the --auto folds has 28 samples"),
        "the report does not carry the warning"
    );
}

#[test]
fn a_record_too_short_for_the_grid_gets_a_search_within_it() {
    // 50 samples: the folds' shortest fitting part (28 samples) cannot hold the grid's
    // α = β = 15 (30 Markov parameters), so every candidate failed before; the grid is capped
    // to the data, with a warning, and a model comes out.
    let (dir, data) = linear_csv("short-record", 50);
    let out = identify_linear(&data)
        .args(["--auto", "--json", "-o"])
        .arg(dir.join("m.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let warnings = j["data_warnings"].as_array().unwrap();
    // The reader found nothing to warn of in this CSV (the key is there, empty).
    assert_eq!(j["reader_warnings"], serde_json::json!([]));
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0]
            .as_str()
            .unwrap()
            .contains("shortest fitting part of the --auto folds has 28 samples"),
        "{warnings:?}"
    );
    let trials = j["auto_trials"].as_array().unwrap();
    let scored: Vec<&serde_json::Value> = trials
        .iter()
        .filter(|t| t["holdout_error_pct"].is_number())
        .collect();
    assert!(!scored.is_empty(), "{j}");
    // (The subspace trials need more samples than a fold holds for even 2 block rows: they
    // stay skipped.)
    for t in trials.iter().filter(|t| t["method"] == "okid") {
        let h = t["hankel"].as_u64().unwrap();
        assert!(h < 15, "a trial kept the grid's alpha = beta: {t}");
    }
    let free = j["training"]["free_run"].as_array().unwrap();
    assert!(
        free.iter().all(|m| m["vaf_pct"].as_f64().unwrap() > 90.0),
        "{j}"
    );
}

#[test]
fn an_operating_point_the_fixed_consequents_must_reproduce_is_warned_about() {
    // y1 sits at 50 (far more than 3 standard deviations from zero); y2 and the inputs do not.
    let (dir, data) = offset_csv("operating-point", 600, |_| 50.0);
    let run = |extra: &[&str]| {
        let j = json_of(
            identify_linear(&data)
                .args(["--rules", "1", "--json", "-o"])
                .arg(dir.join("m.json"))
                .args(extra),
        );
        j["data_warnings"].as_array().unwrap().clone()
    };
    let warned = run(&[]);
    assert_eq!(warned.len(), 1, "{warned:?}");
    assert!(
        warned[0]
            .as_str()
            .unwrap()
            .starts_with("output `y1` sits at 49.9"),
        "{warned:?}"
    );
    // An affine term carries the offset, and --auto copes with it: no warning.
    assert!(run(&["--affine"]).is_empty());
    let auto = run(&["--auto", "--auto-rules", "1", "--auto-orders", "2"]);
    assert!(
        !auto.iter().any(|w| w.as_str().unwrap().contains("sits at")),
        "{auto:?}"
    );
    // The text output says it on stderr.
    let out = identify_linear(&data)
        .args(["--rules", "1", "-q", "-o"])
        .arg(dir.join("m.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("warning: output `y1` sits at 49.9"),
        "{stderr}"
    );
}
