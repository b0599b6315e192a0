//! Baselines beside every model, through the real binary: the trivial model "output = its
//! setpoint, d samples later" finds the delay of a pure-delay system, beats a model forced to be
//! too poor, and the warning says so; `mavid validate` shows the same table; on a real
//! ArduCopter log (../shared/data/flight-logs) `identify --preset attitude --auto` prints it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "common/skip.rs"]
mod skip;

fn mavid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavid"))
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "mavid-ident-baselines-{tag}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json_of(cmd: &mut Command) -> serde_json::Value {
    serde_json::from_slice(&run_ok(cmd).stdout).unwrap()
}

/// `roll` = `roll_cmd` three samples earlier plus a tiny noise, at 20 Hz; `roll_cmd` is white.
fn write_delay_csv(path: &Path, n: usize) {
    let mut seed = 987654321u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let u: Vec<f64> = (0..n).map(|_| rnd()).collect();
    let mut s = String::from("t,roll_cmd,roll\n");
    for k in 0..n {
        let y = if k >= 3 { u[k - 3] } else { 0.0 } + 1e-4 * rnd();
        s.push_str(&format!("{},{},{y}\n", k as f64 * 0.05, u[k]));
    }
    std::fs::write(path, s).unwrap();
}

/// The rows of `baseline` in a `baselines` JSON object.
fn rows<'a>(b: &'a serde_json::Value, baseline: &str) -> Vec<&'a serde_json::Value> {
    b["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["baseline"] == baseline)
        .collect()
}

/// The poor model: one state for a three-sample delay.
const POOR: [&str; 12] = [
    "--inputs",
    "roll_cmd",
    "--outputs",
    "roll",
    "--order",
    "1",
    "--s",
    "1",
    "--split",
    "0.7",
    "--no-report",
    "--rules",
];

#[test]
fn trivial_baseline_finds_the_delay_and_beats_a_poor_model() {
    let dir = tmpdir("delay");
    let data = dir.join("delay.csv");
    write_delay_csv(&data, 1000);
    let model = dir.join("poor.json");
    let j = json_of(
        mavid()
            .arg("identify")
            .arg(&data)
            .args(POOR)
            .arg("2")
            .arg("-o")
            .arg(&model)
            .arg("--json"),
    );
    let b = &j["baselines"];
    assert_eq!(b["data"], "held_out", "{b}");
    assert_eq!(b["delay_chosen_on"], "training");
    let trivial = rows(b, "trivial");
    assert_eq!(trivial.len(), 1, "{b}");
    let t = trivial[0];
    assert_eq!(t["output"], "roll");
    assert_eq!(t["input"], "roll_cmd");
    assert_eq!(t["delay_samples"], 3, "{t}");
    assert!((t["delay_s"].as_f64().unwrap() - 0.15).abs() < 1e-9, "{t}");
    // ≈ 100: only the first 3 held-out samples (u_0 before the delay) and the noise miss.
    assert!(t["vaf_pct"].as_f64().unwrap() > 99.0, "{t}");
    assert!(t["fit_pct"].as_f64().unwrap() > 90.0, "{t}");
    // Over the same samples as the model's free run.
    let model_vaf = j["held_out"]["free_run"][0]["vaf_pct"].as_f64().unwrap();
    assert_eq!(t["samples"], j["held_out"]["free_run"][0]["samples"]);
    assert!(
        model_vaf < 50.0,
        "the forced model should be poor: {model_vaf}"
    );
    for kind in ["mean", "zero", "linear"] {
        assert_eq!(rows(b, kind).len(), 1, "{kind}: {b}");
    }
    let mean = rows(b, "mean")[0];
    assert!(mean["vaf_pct"].as_f64().unwrap().abs() < 1e-6, "{mean}");
    let warnings: Vec<&str> = b["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    let expected = format!(
        "on roll the trivial model (roll_cmd 3 samples later) does better than the model on the held-out data: VAF {:.1} % against {model_vaf:.1} %",
        t["vaf_pct"].as_f64().unwrap()
    );
    assert!(warnings.contains(&expected.as_str()), "{warnings:?}");

    // Text: the table on stdout, the warning on stderr.
    let out = run_ok(mavid().arg("identify").arg(&data).args(POOR).arg("2"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stdout.contains("baselines on the held-out data"),
        "{stdout}"
    );
    assert!(stdout.contains("trivial"), "{stdout}");
    assert!(stdout.contains("3 (0.150 s) roll_cmd"), "{stdout}");
    assert!(
        stderr.contains(
            "warning: on roll the trivial model (roll_cmd 3 samples later) does better than the model on the held-out data"
        ),
        "{stderr}"
    );

    // validate: the same table on the validated data, the delay chosen on its first half.
    let v = json_of(mavid().arg("validate").arg(&model).arg(&data).arg("--json"));
    let b = &v["baselines"];
    assert_eq!(b["data"], "validated", "{b}");
    assert_eq!(b["delay_chosen_on"], "first half of the validated data");
    let t = rows(b, "trivial")[0];
    assert_eq!(t["delay_samples"], 3, "{t}");
    assert!(t["vaf_pct"].as_f64().unwrap() > 99.0, "{t}");
    assert!(rows(b, "linear").is_empty(), "validate has no search: {b}");
    assert!(!b["warnings"].as_array().unwrap().is_empty(), "{b}");
    let out = run_ok(mavid().arg("validate").arg(&model).arg(&data));
    assert!(String::from_utf8_lossy(&out.stdout).contains("baselines on the validated data"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("warning: on roll the trivial model"));
}

#[test]
fn a_good_model_draws_no_warning_and_the_report_shows_the_table() {
    let dir = tmpdir("good");
    let data = dir.join("delay.csv");
    write_delay_csv(&data, 1000);
    let html = dir.join("good.report.html");
    let j = json_of(
        mavid()
            .arg("identify")
            .arg(&data)
            .args([
                "--inputs",
                "roll_cmd",
                "--outputs",
                "roll",
                "--antecedent",
                "linear",
                "--s",
                "5",
                "--order",
                "3",
                "--split",
                "0.7",
                "--json",
                "--report",
            ])
            .arg(&html),
    );
    let b = &j["baselines"];
    // A linear model has no linear baseline.
    assert!(rows(b, "linear").is_empty(), "{b}");
    let model_vaf = j["held_out"]["free_run"][0]["vaf_pct"].as_f64().unwrap();
    assert!(model_vaf > 99.0, "{j}");
    // The trivial model is exact but for the noise: the verdict compares, it may go either way;
    // against the mean and zero the model wins.
    for w in b["warnings"].as_array().unwrap() {
        assert!(w.as_str().unwrap().contains("trivial model"), "{w}");
    }
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("<h3 id=\"baselines\">Baselines</h3>"));
    assert!(
        page.contains("roll_cmd 3 sample(s) (0.150 s) later"),
        "trivial row"
    );

    // The poor model's report has the warning at the top.
    let html = dir.join("poor.report.html");
    run_ok(
        mavid()
            .arg("identify")
            .arg(&data)
            .args(&POOR[..POOR.len() - 2])
            .args(["--rules", "2", "--report"])
            .arg(&html),
    );
    let page = std::fs::read_to_string(&html).unwrap();
    let warn = page
        .find("Warning: On roll the trivial model")
        .expect("warning in the notes");
    assert!(warn < page.find("<section id=\"metrics\">").unwrap());
}

#[test]
fn csv_names_without_a_setpoint_get_mean_and_zero_only() {
    let dir = tmpdir("unpaired");
    let data = dir.join("d.csv");
    let mut s = String::from("t,u1,y1\n");
    let mut seed = 42u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut x = 0.0f64;
    for k in 0..600 {
        let u = rnd();
        s.push_str(&format!("{},{u},{}\n", k as f64 * 0.01, x + 1e-3 * rnd()));
        x = 0.8 * x + 0.5 * u;
    }
    std::fs::write(&data, s).unwrap();
    let j = json_of(mavid().arg("identify").arg(&data).args([
        "--inputs",
        "u1",
        "--outputs",
        "y1",
        "--antecedent",
        "linear",
        "--s",
        "3",
        "--json",
    ]));
    let b = &j["baselines"];
    assert_eq!(b["data"], "training", "no held-out data: {b}");
    assert!(rows(b, "trivial").is_empty(), "{b}");
    assert_eq!(rows(b, "mean").len(), 1);
    assert_eq!(rows(b, "zero").len(), 1);
    assert!(
        b["notes"][0]
            .as_str()
            .unwrap()
            .contains("no input is its setpoint"),
        "{b}"
    );
}

fn flight_logs() -> Option<PathBuf> {
    let p = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")))
        .join("flight-logs");
    p.is_dir().then_some(p)
}

#[test]
fn real_arducopter_log_prints_the_table() {
    const NAME: &str = "ident_baselines/real_arducopter_log_prints_the_table";
    let Some(dir) = flight_logs() else {
        skip::skip(
            NAME,
            "no flight-logs in $MAVID_SHARED_DATA or ../shared/data",
        );
        return;
    };
    let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "BIN"))
        .collect();
    logs.sort();
    if logs.is_empty() {
        skip::skip(NAME, &format!("no .BIN log in {}", dir.display()));
        return;
    }
    // The first log the command identifies (some logs have gaps in ATT the default
    // --max-gap rejects).
    let mut tried = Vec::new();
    for log in &logs {
        let out = mavid()
            .arg("identify")
            .arg(log)
            .args([
                "--preset", "attitude", "--rate", "20", "--split", "0.7", "--auto",
            ])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        if !out.status.success() {
            tried.push(format!(
                "{}: {}",
                log.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            ));
            continue;
        }
        assert!(
            stdout.contains("baselines on the held-out data"),
            "{}: {stdout}",
            log.display()
        );
        for axis in ["ATT.Roll", "ATT.Pitch", "ATT.Yaw"] {
            assert!(stdout.contains(axis), "{axis}: {stdout}");
        }
        let trivial = stdout
            .lines()
            .filter(|l| l.trim_start().starts_with("trivial"))
            .count();
        assert_eq!(trivial, 3, "one trivial row per axis: {stdout}");
        assert!(stdout.contains("ATT.DesRoll"), "{stdout}");
        return;
    }
    panic!("no .BIN log could be identified:\n{}", tried.join("\n"));
}
