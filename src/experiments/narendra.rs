//! The Narendra–Parthasarathy MIMO benchmark (paper §3.1). [`measure`] reproduces Table 2
//! exactly — plant eq. 41, inputs eq. 42, N = 100, c = 2, η = 1.25, ξ = 0.001, per-variable
//! antecedent z¹ = [y1, y2, u1], z² = [y2, y1, u2], s = 1, α = β = 5, n = 3 — with our one-step
//! and free-run VAF beside the published numbers and the linear (R = 1) baseline;
//! [`free_run_rows`] and [`rich_training_rows`] are the free-run experiments of
//! `mavid bench quality`.

use nalgebra::DMatrix;
use serde::Serialize;

use super::{During, ExperimentError, Result};

use crate::data::{Channel, Dataset};
use crate::ident::{self, auto, AntecedentSpec, AntecedentStructure, IdentifySettings};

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
        method: ident::Method::Okid,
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
pub fn measure(seed: u64) -> Result<(Vec<Row>, ident::FuzzyModel)> {
    let data = dataset(100);
    let fuzzy = identify_clamped(
        &data,
        &paper_settings(AntecedentStructure::PerVariable, seed),
    )
    .during("fuzzy identification of the Narendra benchmark")?;
    let mut z = paper_settings(AntecedentStructure::PerVariable, seed);
    z.antecedent.normalise = true;
    let zscored = identify_clamped(&data, &z)
        .during("z-scored fuzzy identification of the Narendra benchmark")?;
    let mut cb = paper_settings(AntecedentStructure::PerVariable, seed);
    cb.common_basis = true;
    let common = identify_clamped(&data, &cb)
        .during("common-basis fuzzy identification of the Narendra benchmark")?;
    let linear = identify_clamped(&data, &paper_settings(AntecedentStructure::Linear, seed))
        .during("linear identification of the Narendra benchmark")?;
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
) -> ident::Result<ident::FuzzyModel> {
    match ident::identify(data, &["u1", "u2"], &["y1", "y2"], settings) {
        Err(ident::IdentError::OrderTooLarge { rank, .. }) if rank > 0 => {
            let mut s = settings.clone();
            s.order = Some(rank);
            ident::identify(data, &["u1", "u2"], &["y1", "y2"], &s)
        }
        other => other,
    }
}

/// VAF % [y1, y2] of a model on the paper's training data and on a fresh input.
#[derive(Debug, Clone, Serialize)]
pub struct TrainFresh {
    /// One-step VAF on the training data (eq. 42 input, 100 samples).
    pub train_one_step_vaf_pct: Vec<f64>,
    /// Free-run VAF on the training data.
    pub train_free_run_vaf_pct: Vec<f64>,
    /// One-step VAF on the fresh input (sine/cosine of period 17, 200 samples).
    pub fresh_one_step_vaf_pct: Vec<f64>,
    /// Free-run VAF on the fresh input.
    pub fresh_free_run_vaf_pct: Vec<f64>,
}

/// The structure `--auto` chose and its figures.
#[derive(Debug, Clone, Serialize)]
pub struct AutoRow {
    /// The structure ([`auto::Trial::describe`]).
    pub structure: String,
    /// The antecedent's variable groups.
    pub antecedent: Vec<Vec<String>>,
    /// Its figures.
    #[serde(flatten)]
    pub vaf: TrainFresh,
}

/// The best fuzzy model of one antecedent candidate.
#[derive(Debug, Clone, Serialize)]
pub struct AntecedentRow {
    /// The antecedent's variable groups.
    pub antecedent: Vec<Vec<String>>,
    /// `joint`, `pervariable` or `linear`.
    pub structure: String,
    /// `fcm`, `gk` or `pfcm`.
    pub clustering: String,
    /// Its hold-out error, percent.
    pub holdout_error_pct: Option<f64>,
    /// The trial ([`auto::Trial::describe`]).
    pub trial: String,
    /// Free-run VAF on the training data, percent.
    pub train_free_run_vaf_pct: Vec<f64>,
    /// Free-run VAF on the fresh input, percent.
    pub fresh_free_run_vaf_pct: Vec<f64>,
}

/// Narendra in free run: the paper's settings beside the automatic structure.
#[derive(Debug, Clone, Serialize)]
pub struct FreeRunRows {
    /// The paper's §3.1 settings.
    pub paper_settings: TrainFresh,
    /// Best hold-out error per family of models ([`auto::best_by_family`]).
    pub families_holdout_error_pct: Vec<(String, f64, String)>,
    /// The automatic structure (2–3 rules).
    pub auto: AutoRow,
    /// The paper's Table 2 figures, here the free-run target: [91.02, 71.28].
    pub target_free_run_vaf_pct: [f64; 2],
    /// The best fuzzy trial of each antecedent candidate.
    pub per_antecedent: Vec<AntecedentRow>,
}

/// The paper's Table 2 VAF of the proposed method, % [y1, y2]: the free-run target.
pub const TARGET_VAF_PCT: [f64; 2] = [91.02, 71.28];

/// The `--auto` grid of the Narendra experiments: 1–3 rules (the linear model is tried as the
/// starting point of the fuzzy refinement; the model reported has 2 or 3 rules), s 1–3,
/// α = β = 5, n 1–4, and five antecedent candidates (the paper's per-variable one; joint y1,y2
/// with FCM, GK and PFCM; joint y2).
pub fn auto_settings() -> auto::AutoSettings {
    let mut base = paper_settings(AntecedentStructure::PerVariable, 0);
    base.order = None;
    let joint = |vars: &[&str], clustering| AntecedentSpec {
        structure: AntecedentStructure::Joint,
        groups: vec![vars.iter().map(|v| v.to_string()).collect()],
        normalise: false,
        clustering,
    };
    use ident::Clustering::{Fcm, Gk, Pfcm};
    auto::AutoSettings {
        rules: vec![1, 2, 3],
        s: vec![1, 2, 3],
        hankel: vec![5],
        orders: (1..=4).collect(),
        antecedents: vec![
            base.antecedent.clone(),
            joint(&["y1", "y2"], Fcm),
            joint(&["y2"], Fcm),
            joint(&["y1", "y2"], Gk),
            joint(&["y1", "y2"], Pfcm),
        ],
        base,
        refine_fuzzy_top: 4,
        refine_ridges: vec![0.0, 1e-3, 1e-2, 1e-1],
        // The paper's fuzzy structures at every s, as the figures were measured.
        fuzzy_at_linear_s: false,
        refine_linear_top: 4,
        ..Default::default()
    }
}

/// The plant driven by a sine/cosine pair of period `p` samples, `n` samples.
fn periodic(p: f64, n: usize, provenance: &str) -> Dataset {
    dataset_with(
        n,
        move |k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / p;
            (a.sin(), a.cos())
        },
        provenance,
    )
}

/// One-step and free-run VAF % per output of `m` on `d` (NaN where validation fails).
fn vaf(m: &ident::FuzzyModel, d: &Dataset) -> (Vec<f64>, Vec<f64>) {
    match ident::validate(m, d) {
        Ok(v) => (
            v.one_step.iter().map(|x| x.vaf_pct).collect(),
            v.free_run.iter().map(|x| x.vaf_pct).collect(),
        ),
        Err(_) => (vec![f64::NAN; 2], vec![f64::NAN; 2]),
    }
}

fn train_fresh(m: &ident::FuzzyModel, train: &Dataset, fresh: &Dataset) -> TrainFresh {
    let (train_one_step_vaf_pct, train_free_run_vaf_pct) = vaf(m, train);
    let (fresh_one_step_vaf_pct, fresh_free_run_vaf_pct) = vaf(m, fresh);
    TrainFresh {
        train_one_step_vaf_pct,
        train_free_run_vaf_pct,
        fresh_one_step_vaf_pct,
        fresh_free_run_vaf_pct,
    }
}

/// Narendra in free run: the paper's settings, and automatic structure selection (2–3 rules),
/// checked on a fresh input sequence (sine/cosine of period 17 instead of 25, 200 samples).
pub fn free_run_rows() -> Result<FreeRunRows> {
    let train = dataset(100);
    let fresh = periodic(17.0, 200, "Narendra, period 17");
    let io = ["u1", "u2"];
    let oo = ["y1", "y2"];
    let paper = identify_clamped(&train, &paper_settings(AntecedentStructure::PerVariable, 0))?;
    let a = auto_settings();
    let (_, trials) = auto::auto_identify(&train, &io, &oo, &a)?;
    // The best fuzzy structure on the hold-out (the linear ones are only starting points).
    let best = best_fuzzy(&trials)?;
    let model = auto::finalise(&train, &io, &oo, &a, &best)?;
    // The best fuzzy trial of each antecedent candidate, on the training and the fresh input.
    let mut per_antecedent = Vec::new();
    for (i, spec) in a.antecedents.iter().enumerate() {
        let Some(t) = trials
            .iter()
            .find(|t| t.rules > 1 && t.antecedent == i && t.holdout_error_pct.is_some())
        else {
            continue;
        };
        let Ok(m) = auto::finalise(&train, &io, &oo, &a, t) else {
            continue;
        };
        per_antecedent.push(AntecedentRow {
            antecedent: spec.groups.clone(),
            structure: format!("{:?}", spec.structure).to_lowercase(),
            clustering: spec.clustering.as_str().into(),
            holdout_error_pct: t.holdout_error_pct,
            trial: t.describe(),
            train_free_run_vaf_pct: vaf(&m, &train).1,
            fresh_free_run_vaf_pct: vaf(&m, &fresh).1,
        });
    }
    Ok(FreeRunRows {
        paper_settings: train_fresh(&paper, &train, &fresh),
        families_holdout_error_pct: auto::best_by_family(&trials),
        auto: AutoRow {
            structure: best.describe(),
            antecedent: a.antecedents[best.antecedent].groups.clone(),
            vaf: train_fresh(&model, &train, &fresh),
        },
        target_free_run_vaf_pct: TARGET_VAF_PCT,
        per_antecedent,
    })
}

/// The best fuzzy (2+ rules) trial that could be scored.
fn best_fuzzy(trials: &[auto::Trial]) -> Result<auto::Trial> {
    trials
        .iter()
        .find(|t| t.rules > 1 && t.holdout_error_pct.is_some())
        .cloned()
        .ok_or_else(|| {
            ExperimentError::Empty(
                "no fuzzy structure could be identified on the Narendra data".into(),
            )
        })
}

/// One richer-training experiment ([`rich_training_row`]).
#[derive(Debug, Clone, Serialize)]
pub struct RichRow {
    /// Seed of the training input.
    pub seed: u64,
    /// With affine consequents.
    pub affine: bool,
    /// The structure chosen on the selection experiment.
    pub structure: String,
    /// The antecedent's variable groups.
    pub antecedent: Vec<Vec<String>>,
    /// Free-run error on the selection experiment, percent.
    pub selection_error_pct: Option<f64>,
    /// Free-run VAF % [y1, y2] on the paper's input (eq. 42, 100 samples).
    pub paper_input_free_run_vaf_pct: Vec<f64>,
    /// Free-run VAF % on a sine/cosine of period 17 (200 samples).
    pub period_17_free_run_vaf_pct: Vec<f64>,
    /// Free-run VAF % on random steps (200 samples).
    pub random_steps_free_run_vaf_pct: Vec<f64>,
}

impl RichRow {
    /// Whether the free run reaches [`TARGET_VAF_PCT`] on both the paper's input and period 17.
    pub fn meets_target(&self) -> bool {
        let meets =
            |v: &[f64]| v.len() == 2 && v[0] >= TARGET_VAF_PCT[0] && v[1] >= TARGET_VAF_PCT[1];
        meets(&self.paper_input_free_run_vaf_pct) && meets(&self.period_17_free_run_vaf_pct)
    }
}

/// Narendra trained on richer data than the paper's single orbit: 1000 samples of
/// [`rotating_input`] (`seed`), the structure chosen (2–3 rules, the [`auto_settings`] grid)
/// by its free run on a second experiment of 300 samples (seed + 500, as `--auto-select`),
/// with or without affine consequents ([`ident::AFFINE_INPUT`]), then validated in free run on
/// the paper's input (eq. 42, 100 samples), on a sine/cosine of period 17 (200 samples) and on
/// random steps (200 samples, [`random_steps`]) — none of which it was fitted or selected on.
pub fn rich_training_row(seed: u64, affine: bool) -> Result<RichRow> {
    let of = |u: Vec<(f64, f64)>, name: &str| {
        let n = u.len();
        dataset_with(n, move |k| u[k], name)
    };
    let train = of(rotating_input(1000, seed), "rotating sine/cosine segments");
    let select = of(rotating_input(300, seed + 500), "selection experiment");
    let io: &[&str] = if affine {
        &["u1", "u2", ident::AFFINE_INPUT]
    } else {
        &["u1", "u2"]
    };
    let oo = ["y1", "y2"];
    let a = auto_settings();
    let (_, trials) = auto::auto_identify_selected(&train, &select, io, &oo, &a)?;
    let best = best_fuzzy(&trials)?;
    let model = ident::identify(&train, io, &oo, &auto::candidate_settings(&a, &best))?;
    let free = |d: &Dataset| vaf(&model, d).1;
    Ok(RichRow {
        seed,
        affine,
        structure: best.describe(),
        antecedent: a.antecedents[best.antecedent].groups.clone(),
        selection_error_pct: best.holdout_error_pct,
        paper_input_free_run_vaf_pct: free(&periodic(25.0, 100, "sine/cosine")),
        period_17_free_run_vaf_pct: free(&periodic(17.0, 200, "sine/cosine")),
        random_steps_free_run_vaf_pct: free(&of(random_steps(200, seed + 1000), "random steps")),
    })
}

/// [`rich_training_row`] for seeds 1..=`seeds` with one kind of consequent.
#[derive(Debug, Clone, Serialize)]
pub struct RichBlock {
    /// One row per seed.
    pub rows: Vec<RichRow>,
    /// Seeds run.
    pub seeds: u64,
    /// Seeds whose model meets the target on both the paper's input and period 17.
    pub seeds_meeting_target: usize,
}

/// The richer-training experiments with and without affine consequents.
#[derive(Debug, Clone, Serialize)]
pub struct RichRows {
    /// Affine consequents.
    pub affine: RichBlock,
    /// The paper's consequents (no affine term).
    pub plain: RichBlock,
}

/// [`rich_training_row`] for seeds 1..=`seeds`, with and without affine consequents, and how
/// many seeds reach the target on both the paper's input and period 17.
pub fn rich_training_rows(seeds: u64) -> Result<RichRows> {
    let block = |affine: bool| -> Result<RichBlock> {
        let rows = (1..=seeds)
            .map(|s| rich_training_row(s, affine))
            .collect::<Result<Vec<_>>>()?;
        Ok(RichBlock {
            seeds_meeting_target: rows.iter().filter(|r| r.meets_target()).count(),
            rows,
            seeds,
        })
    };
    Ok(RichRows {
        affine: block(true)?,
        plain: block(false)?,
    })
}
