//! The stability verdict and the diverged-model error through the real binary: `identify` and
//! `validate` print the verdict and add a `stability` JSON key; a diverging model's `validate`
//! says the model diverged, never that the data need cleaning.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mavid::ident::stability::{self, Verdict};
use mavid::ident::FuzzyModel;

fn mavid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavid"))
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-ident-stab-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stdout_of(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// A stable second-order SISO system (poles 0.9 ± 0.1i) driven by white noise, 100 Hz.
fn write_csv(path: &Path, n: usize) {
    let mut seed = 777u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut s = String::from("t,u1,y1\n");
    let (mut x1, mut x2) = (0.0f64, 0.0f64);
    for k in 0..n {
        let u = rnd();
        s.push_str(&format!("{},{u},{}\n", k as f64 * 0.01, x1 + 0.001 * rnd()));
        let n1 = 0.9 * x1 + 0.1 * x2 + u;
        let n2 = -0.1 * x1 + 0.9 * x2 + 0.5 * u;
        x1 = n1;
        x2 = n2;
    }
    std::fs::write(path, s).unwrap();
}

/// Identify a linear order-2 model of `data` into `model`; the `--json` output.
fn identify(data: &Path, model: &Path) -> serde_json::Value {
    let out = mavid()
        .arg("identify")
        .arg(data)
        .args([
            "--inputs",
            "u1",
            "--outputs",
            "y1",
            "--antecedent",
            "linear",
        ])
        .args(["--order", "2", "--s", "5", "--no-report", "--json", "-o"])
        .arg(model)
        .output()
        .unwrap();
    serde_json::from_str(&stdout_of(&out)).unwrap()
}

#[test]
fn identify_and_validate_report_the_verdict() {
    let dir = tmpdir("verdict");
    let (data, model) = (dir.join("data.csv"), dir.join("model.json"));
    write_csv(&data, 1500);
    let j = identify(&data, &model);
    assert_eq!(j["stability"]["verdict"], "stable", "{}", j["stability"]);
    let rho = j["stability"]["rules"][0]["spectral_radius"]
        .as_f64()
        .unwrap();
    assert!((rho - 0.1f64.hypot(0.9)).abs() < 0.01, "{rho}");
    let margin = j["stability"]["rules"][0]["margin"].as_f64().unwrap();
    assert!((margin - (1.0 - rho)).abs() < 1e-12);
    assert!(j["stability"]["blended"].is_null());
    // The old keys stay.
    assert!(j["spectral_radius"].is_array() && j.get("blended_stability").is_some());

    let text = stdout_of(
        &mavid()
            .arg("identify")
            .arg(&data)
            .args([
                "--inputs",
                "u1",
                "--outputs",
                "y1",
                "--antecedent",
                "linear",
            ])
            .args(["--order", "2", "--s", "5", "--no-report"])
            .output()
            .unwrap(),
    );
    assert!(
        text.contains("  stability: stable: largest pole modulus"),
        "{text}"
    );

    let text = stdout_of(
        &mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .output()
            .unwrap(),
    );
    assert!(text.contains("\nstability: stable: "), "{text}");
    let v: serde_json::Value = serde_json::from_str(&stdout_of(
        &mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .arg("--json")
            .output()
            .unwrap(),
    ))
    .unwrap();
    assert_eq!(v["stability"]["verdict"], "stable");
    assert!(v["free_run_error"].is_null());

    // The same model with its slowest pole moved to 0.99997 is marginal.
    let mut m = FuzzyModel::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let scale = 0.99997 / stability::summary(&m).max_spectral_radius;
    m.rules[0].state_space.a *= scale;
    let s = stability::summary(&m);
    assert_eq!(s.verdict, Verdict::Marginal, "{}", s.description);
    assert!(
        s.description
            .starts_with("marginal (integrator-like): rule 1 has a pole pair at"),
        "{}",
        s.description
    );
    assert!(s
        .description
        .contains("(modulus 0.99997), 3.0e-5 from the unit circle"));
    std::fs::write(&model, m.to_json().unwrap()).unwrap();
    let text = stdout_of(
        &mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .output()
            .unwrap(),
    );
    assert!(
        text.contains("\nstability: marginal (integrator-like): rule 1"),
        "{text}"
    );
}

#[test]
fn validate_of_a_diverging_model_says_the_model_diverged() {
    let dir = tmpdir("diverged");
    let (data, model) = (dir.join("data.csv"), dir.join("model.json"));
    write_csv(&data, 3000);
    identify(&data, &model);
    // Scale A until its spectral radius is 1.6: the free run overflows within 3000 samples.
    let mut m = FuzzyModel::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let rho = stability::summary(&m).max_spectral_radius;
    m.rules[0].state_space.a *= 1.6 / rho;
    std::fs::write(&model, m.to_json().unwrap()).unwrap();

    for x0 in ["estimate", "zero"] {
        let out = mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .args(["--x0", x0, "--json"])
            .output()
            .unwrap();
        let stdout = stdout_of(&out);
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        let err = v["free_run_error"]
            .as_str()
            .unwrap_or_else(|| panic!("{v}"));
        assert!(
            err.starts_with("the model diverged (the data are fine)"),
            "--x0 {x0}: {err}"
        );
        assert!(err.contains("at sample "), "{err}");
        assert!(
            err.contains("the largest spectral radius of a rule's A is 1.6 (outside the unit circle: unstable)"),
            "{err}"
        );
        assert!(err.contains("--order") && err.contains("--refine") && err.contains("--auto"));
        assert!(!stdout.contains("remove or interpolate"), "{stdout}");
        assert!(v["free_run"].as_array().unwrap().is_empty());
        assert_eq!(v["stability"]["verdict"], "unstable");
        let r = v["stability"]["rules"][0]["spectral_radius"]
            .as_f64()
            .unwrap();
        assert!((r - 1.6).abs() < 1e-9, "{r}");

        // The text output: the same error as the free-run line, and the verdict.
        let out = mavid()
            .arg("validate")
            .arg(&model)
            .arg(&data)
            .args(["--x0", x0])
            .output()
            .unwrap();
        let text = stdout_of(&out);
        assert!(
            text.contains("  free-run: the model diverged (the data are fine): its "),
            "{text}"
        );
        assert!(
            text.contains("\nstability: unstable: rule 1 has a pole pair at"),
            "{text}"
        );
        assert!(!text.contains("remove or interpolate"), "{text}");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("remove or interpolate"));
    }
}
