//! `mavid bench narendra`: the paper's §3.1 benchmark (Table 2) reproduced exactly — plant
//! eq. 41, inputs eq. 42, N = 100, c = 2, η = 1.25, ξ = 0.001, per-variable antecedent
//! z¹ = [y1, y2, u1], z² = [y2, y1, u2], s = 1, α = β = 5, n = 3 — with our one-step and
//! free-run VAF beside the published numbers, and the linear (R = 1) baseline.

use anyhow::Context;
use nalgebra::DMatrix;
use serde::Serialize;

use crate::cli::Global;
use crate::data::{Channel, Dataset};
use crate::ident::{self, AntecedentSpec, AntecedentStructure, IdentifySettings};

/// Flags of `mavid bench narendra`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// FCM seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The Narendra–Parthasarathy MIMO plant (paper eq. 41) driven by eq. 42, from y_0 = 0:
/// samples k = 0 … n−1, channels u1, u2, y1, y2, sample time 1 s.
pub fn dataset(n: usize) -> Dataset {
    let inputs = |k: usize| {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 25.0;
        (a.sin(), a.cos())
    };
    dataset_with(n, inputs, "Narendra eq. 41-42")
}

/// The same plant driven by any input sequence `input(k) = (u1, u2)`.
pub fn dataset_with(n: usize, input: impl Fn(usize) -> (f64, f64), provenance: &str) -> Dataset {
    let mut v = DMatrix::zeros(n, 4);
    let (mut y1, mut y2) = (0.0f64, 0.0f64);
    for k in 0..n {
        let (u1, u2) = input(k);
        v[(k, 0)] = u1;
        v[(k, 1)] = u2;
        v[(k, 2)] = y1;
        v[(k, 3)] = y2;
        let d = 1.0 + y2 * y2;
        let n1 = y1 / d + u1;
        let n2 = y1 * y2 / d + u2;
        y1 = n1;
        y2 = n2;
    }
    let ch = |n: &str| Channel {
        name: n.into(),
        unit: String::new(),
    };
    Dataset {
        sample_time: 1.0,
        start_time: 0.0,
        channels: vec![ch("u1"), ch("u2"), ch("y1"), ch("y2")],
        values: v,
        provenance: provenance.into(),
    }
}

/// A richer training input for the same plant than eq. 42's single orbit: segments of 30
/// samples, each a sine/cosine pair (the paper's input family) with its own period (uniform in
/// 8–48 samples), amplitude (uniform in 0.3–1.2) and phase, drawn from `seed`.
pub fn rotating_input(n: usize, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = crate::ident::fcm::SplitMix64::new(seed);
    let mut u = Vec::with_capacity(n);
    while u.len() < n {
        let period = 8.0 + 40.0 * rng.next_f64();
        let amplitude = 0.3 + 0.9 * rng.next_f64();
        let phase = 2.0 * std::f64::consts::PI * rng.next_f64();
        for j in u.len()..(u.len() + 30).min(n) {
            let a = 2.0 * std::f64::consts::PI * j as f64 / period + phase;
            u.push((amplitude * a.sin(), amplitude * a.cos()));
        }
    }
    u
}

/// Random steps: each input holds a level uniform in [−1, 1] for 1–4 samples (drawn from
/// `seed`); a different family of inputs from eq. 42's.
pub fn random_steps(n: usize, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = crate::ident::fcm::SplitMix64::new(seed);
    let mut u = Vec::with_capacity(n);
    while u.len() < n {
        let hold = 1 + (4.0 * rng.next_f64()) as usize;
        let level = (2.0 * rng.next_f64() - 1.0, 2.0 * rng.next_f64() - 1.0);
        u.extend(std::iter::repeat_n(level, hold.min(n - u.len())));
    }
    u
}

/// The paper's §3.1 settings (with `structure` linear for the R = 1 baseline).
pub fn paper_settings(structure: AntecedentStructure, seed: u64) -> IdentifySettings {
    IdentifySettings {
        rules: 2,
        fuzziness: 1.25,
        tolerance: 1e-3,
        max_iterations: 300,
        seed,
        s: 1,
        alpha: 5,
        beta: 5,
        order: Some(3),
        antecedent: AntecedentSpec {
            structure,
            groups: vec![
                vec!["y1".into(), "y2".into(), "u1".into()],
                vec!["y2".into(), "y1".into(), "u2".into()],
            ],
            // The paper clusters the raw signals (its Fig. 1 shows memberships over y in its own
            // units); z-scoring is mavid's default elsewhere and is reported as an extra row.
            normalise: false,
            clustering: ident::Clustering::Fcm,
        },
        simulation: ident::SimulationMode::SharedState,
        // u_{k-1} is a linear combination of u_k for eq. 42's sine/cosine pair, so the
        // regressor is rank-deficient by construction: the paper's Φ† (minimum norm) is needed.
        least_squares: ident::okid::LeastSquares::MinimumNorm,
        common_basis: false,
        refine: None,
        local_ridge: None,
    }
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Method label.
    pub method: String,
    /// VAF of y1, percent.
    pub vaf_y1_pct: f64,
    /// VAF of y2, percent.
    pub vaf_y2_pct: f64,
    /// Number of rules.
    pub rules: usize,
    /// "published" or "measured".
    pub source: String,
}

/// Our figures for the benchmark: (fuzzy one-step, fuzzy free-run, linear one-step, linear
/// free-run), each [VAF y1, VAF y2] in percent, plus the fuzzy model.
pub fn measure(seed: u64) -> anyhow::Result<(Vec<Row>, ident::FuzzyModel)> {
    let data = dataset(100);
    let fuzzy = identify_clamped(
        &data,
        &paper_settings(AntecedentStructure::PerVariable, seed),
    )
    .context("fuzzy identification of the Narendra benchmark")?;
    let mut z = paper_settings(AntecedentStructure::PerVariable, seed);
    z.antecedent.normalise = true;
    let zscored = identify_clamped(&data, &z)
        .context("z-scored fuzzy identification of the Narendra benchmark")?;
    let mut cb = paper_settings(AntecedentStructure::PerVariable, seed);
    cb.common_basis = true;
    let common = identify_clamped(&data, &cb)
        .context("common-basis fuzzy identification of the Narendra benchmark")?;
    let linear = identify_clamped(&data, &paper_settings(AntecedentStructure::Linear, seed))
        .context("linear identification of the Narendra benchmark")?;
    let row = |method: &str, m: &[ident::OutputMetrics], rules: usize| Row {
        method: method.into(),
        vaf_y1_pct: m.first().map_or(f64::NAN, |x| x.vaf_pct),
        vaf_y2_pct: m.get(1).map_or(f64::NAN, |x| x.vaf_pct),
        rules,
        source: "measured".into(),
    };
    let published = |method: &str, a: f64, b: f64, rules: usize| Row {
        method: method.into(),
        vaf_y1_pct: a,
        vaf_y2_pct: b,
        rules,
        source: "published".into(),
    };
    let rows = vec![
        published("paper: Proposed (fuzzy OKID/ERA)", 91.02, 71.28, 2),
        published("paper: Rec. Id. 1 (Trabelsi 2004)", 49.79, 38.61, 3),
        published("paper: Rec. Id. 2 (Trabelsi 2004)", 88.81, 69.62, 3),
        row(
            "mavid fuzzy, one-step (eq. 19)",
            &fuzzy.training.one_step,
            2,
        ),
        row("mavid fuzzy, free-run (eq. 5)", &fuzzy.training.free_run, 2),
        row(
            "mavid fuzzy common state basis, free-run",
            &common.training.free_run,
            2,
        ),
        row(
            "mavid fuzzy z-scored antecedent, one-step",
            &zscored.training.one_step,
            2,
        ),
        row(
            "mavid fuzzy z-scored antecedent, free-run",
            &zscored.training.free_run,
            2,
        ),
        row("mavid linear, one-step", &linear.training.one_step, 1),
        row("mavid linear, free-run", &linear.training.free_run, 1),
    ];
    Ok((rows, fuzzy))
}

/// Identify with the paper's n = 3, or with the Hankel rank when n = 3 exceeds it (with s = 1
/// every rule is an ARX(1) model of 2 outputs, whose McMillan degree is at most 2; the paper's
/// n = 3 then rests on a numerically zero singular value). The order used is in the model.
pub fn identify_clamped(
    data: &Dataset,
    settings: &IdentifySettings,
) -> Result<ident::FuzzyModel, ident::IdentError> {
    match ident::identify(data, &["u1", "u2"], &["y1", "y2"], settings) {
        Err(ident::IdentError::OrderTooLarge { rank, .. }) if rank > 0 => {
            let mut s = settings.clone();
            s.order = Some(rank);
            ident::identify(data, &["u1", "u2"], &["y1", "y2"], &s)
        }
        other => other,
    }
}

/// Run `mavid bench narendra`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let (rows, model) = measure(args.seed)?;
    if args.json {
        let out = serde_json::json!({
            "benchmark": "narendra",
            "samples": 100,
            "seed": args.seed,
            "settings": model.settings,
            "rows": rows,
            "order_used": model.order,
            "hankel_ranks": model.rules.iter().map(|r| r.hankel_rank).collect::<Vec<_>>(),
            "hankel_singular_values": model.rules.iter().map(|r| r.hankel_singular_values.clone()).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("Narendra MIMO benchmark (paper §3.1, Table 2): N = 100, c = 2, eta = 1.25, s = 1, alpha = beta = 5, n = 3, seed {}", args.seed);
    println!(
        "{:<44} {:>9} {:>9} {:>6}",
        "method", "VAF y1 %", "VAF y2 %", "rules"
    );
    let cell = |v: f64| {
        if v < -1000.0 {
            "diverged".to_string()
        } else {
            format!("{v:.2}")
        }
    };
    for r in &rows {
        println!(
            "{:<44} {:>9} {:>9} {:>6}",
            r.method,
            cell(r.vaf_y1_pct),
            cell(r.vaf_y2_pct),
            r.rules
        );
    }
    println!(
        "VAF = 100(1 - var(y - yhat)/var(y)) over samples k >= s on the 100 training samples."
    );
    println!(
        "order used: n = {} (paper: 3; Hankel numerical ranks {:?}; one-step prediction uses the observer Markov parameters and does not depend on n)",
        model.order,
        model.rules.iter().map(|r| r.hankel_rank).collect::<Vec<_>>()
    );
    Ok(())
}
