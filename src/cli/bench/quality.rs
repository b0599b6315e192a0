//! `mavid bench quality`: free-run model quality against published numbers — the DaISy MIMO
//! sets (protocol of ../shared/data/README.md) and the Narendra benchmark in free run.
//!
//! DaISy protocol: each channel's mean (whole file) removed, identification on the first part,
//! simulation **from the inputs alone** (from the start of the file, so the validation part
//! begins in the state the earlier inputs produced), error % = 100·(1/m)·Σ_i ‖y_i − ŷ_i‖/‖y_i‖
//! on the validation part. Two figures: `auto` picks the structure on a time-ordered hold-out
//! inside the identification part (the validation part is never looked at); `oracle` is the
//! best grid point scored on the validation part, like the published table (minimised over
//! block rows and order).

use std::path::PathBuf;

use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;

use crate::cli::Global;
use crate::data::Dataset;
use crate::ident::{self, auto, AntecedentSpec, AntecedentStructure, IoData};

/// Flags of `mavid bench quality`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder with the DaISy CSV files (default: $MAVID_SHARED_DATA/daisy or ../shared/data/daisy).
    #[arg(long)]
    pub daisy: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Pairs of simulator flights (training multisine, held-out PRBS) to fly; 0 skips them.
    #[arg(long, default_value_t = 2)]
    pub sim_pairs: usize,
    /// Seeds (1..=N) of the Narendra richer-training experiments, each identified with and
    /// without affine consequents (about 17 s per seed and variant); 0 skips them.
    #[arg(long, default_value_t = 5)]
    pub narendra_seeds: u64,
    /// Speed of the simulator flights (times real time).
    #[arg(long, default_value_t = 10.0)]
    pub sim_speed: f64,
}

/// A DaISy set and its published errors (Favoreel et al. 1998, Table 4).
pub struct DaisySet {
    /// File name in the DaISy folder.
    pub file: &'static str,
    /// Inputs r.
    pub inputs: usize,
    /// Outputs m.
    pub outputs: usize,
    /// Samples of the identification part.
    pub ident: usize,
    /// Published CVA error, percent.
    pub cva: f64,
    /// Published N4SID error, percent.
    pub n4sid: f64,
    /// Published MOESP error, percent.
    pub moesp: f64,
}

pub const SETS: [DaisySet; 3] = [
    DaisySet {
        file: "cd_player_arm.csv",
        inputs: 2,
        outputs: 2,
        ident: 1500,
        cva: 19.68,
        n4sid: 23.57,
        moesp: 18.00,
    },
    DaisySet {
        file: "evaporator.csv",
        inputs: 3,
        outputs: 3,
        ident: 5000,
        cva: 43.03,
        n4sid: 42.92,
        moesp: 37.42,
    },
    DaisySet {
        file: "dryer2.csv",
        inputs: 3,
        outputs: 3,
        ident: 600,
        cva: 49.23,
        n4sid: 49.47,
        moesp: 50.38,
    },
];

/// One DaISy result row.
#[derive(Debug, Clone, Serialize)]
pub struct DaisyRow {
    /// File name.
    pub set: String,
    /// Our validation error with the structure chosen on the identification part, percent.
    pub auto_error_pct: f64,
    /// The structure chosen: rules, s, alpha = beta, order, blending.
    pub auto_structure: String,
    /// Our best validation error over the grid (the published protocol), percent.
    pub oracle_error_pct: f64,
    /// The grid point of the oracle figure.
    pub oracle_structure: String,
    /// Published CVA / N4SID / MOESP errors, percent.
    pub published: [f64; 3],
    /// Best published error, percent.
    pub best_published_pct: f64,
    /// Candidates tried.
    pub trials: usize,
    /// Best hold-out error per family of models ([`auto::best_by_family`]): name, percent, structure.
    pub families: Vec<(String, f64, String)>,
    /// FCM against Gustafson–Kessel and possibilistic FCM (`fcm`, `gk`, `pfcm`) on the unrefined
    /// fuzzy grid (2–3 rules): best
    /// hold-out error and best validation error (oracle), percent.
    pub clustering: Vec<ClusteringRow>,
    /// Per-rule ERA bases against one common state basis ([`ident::era::era_common_basis`]) on
    /// the best unrefined fuzzy trials (by hold-out).
    pub basis: Vec<BasisRow>,
    /// The same automatic selection with affine consequents (every candidate gets the
    /// pseudo-input [`ident::AFFINE_INPUT`] and the minimum-norm least squares, as
    /// `identify --auto --affine`): validation error, percent (`None`: it failed).
    pub auto_affine_error_pct: Option<f64>,
    /// The structure it chose, and its hold-out error (percent).
    pub auto_affine_structure: String,
    /// `identify --auto --auto-affine`: the validation error of whichever of the two searches
    /// (plain or affine) scored lower on the hold-out, percent.
    pub auto_either_error_pct: Option<f64>,
    /// Wall time of the automatic selection (grid, refinements, final model), seconds.
    pub auto_seconds: f64,
    /// Wall time of the oracle (every trial re-identified on the identification part), seconds.
    pub oracle_seconds: f64,
}

/// One fuzzy structure realized with per-rule ERA bases (the paper) and with one common state
/// basis: hold-out error (identified on the first 75 % of the identification part) and
/// validation error (identified on all of it), percent; `None` where it failed or diverged.
#[derive(Debug, Clone, Serialize)]
pub struct BasisRow {
    /// The structure ([`auto::Trial::describe`]).
    pub structure: String,
    /// Per-rule bases: hold-out error, percent.
    pub per_rule_holdout_error_pct: Option<f64>,
    /// Common basis: hold-out error, percent.
    pub common_holdout_error_pct: Option<f64>,
    /// Per-rule bases: validation error, percent.
    pub per_rule_validation_error_pct: Option<f64>,
    /// Common basis: validation error, percent.
    pub common_validation_error_pct: Option<f64>,
}

/// The best `top` unrefined fuzzy trials, each realized in per-rule bases and in one common
/// basis, scored on the hold-out and on the validation part.
fn basis_rows(
    ident_part: &Dataset,
    iu: &[&str],
    iy: &[&str],
    full_io: &IoData,
    settings: &auto::AutoSettings,
    trials: &[auto::Trial],
    top: usize,
) -> Vec<BasisRow> {
    let Ok((fit_part, _)) = ident::split_dataset(ident_part, 1.0 - settings.holdout) else {
        return Vec::new();
    };
    let ident_io = IoData {
        u: full_io.u.rows(0, ident_part.len()).into_owned(),
        y: full_io.y.rows(0, ident_part.len()).into_owned(),
    };
    let picks: Vec<&auto::Trial> = trials
        .iter()
        .filter(|t| t.rules > 1 && t.refined.is_none() && t.holdout_error_pct.is_some())
        .take(top)
        .collect();
    picks
        .par_iter()
        .map(|t| {
            let score = |common: bool, data: &Dataset, io: &IoData, from: usize| {
                let mut s = auto::candidate_settings(settings, t);
                s.common_basis = common;
                let m = ident::identify(data, iu, iy, &s).ok()?;
                let e = auto::free_run_error_from(&m, io, from).ok()?;
                e.is_finite().then_some(e)
            };
            BasisRow {
                structure: t.describe(),
                per_rule_holdout_error_pct: score(false, &fit_part, &ident_io, fit_part.len()),
                common_holdout_error_pct: score(true, &fit_part, &ident_io, fit_part.len()),
                per_rule_validation_error_pct: score(false, ident_part, full_io, ident_part.len()),
                common_validation_error_pct: score(true, ident_part, full_io, ident_part.len()),
            }
        })
        .collect()
}

/// Fuzzy models of one clustering on a DaISy set.
#[derive(Debug, Clone, Serialize)]
pub struct ClusteringRow {
    /// `fcm`, `gk` or `pfcm`.
    pub clustering: String,
    /// Best hold-out error of an unrefined fuzzy grid point, percent.
    pub fuzzy_holdout_error_pct: Option<f64>,
    /// Best validation error of an unrefined fuzzy grid point (oracle), percent.
    pub fuzzy_oracle_error_pct: Option<f64>,
    /// Wall time of the extra grid search and its oracle, seconds (`None` for FCM: part of the
    /// main search).
    pub seconds: Option<f64>,
}

/// The DaISy folder: `given`, `$MAVID_SHARED_DATA/daisy`, `../shared/data/daisy` (None if absent).
pub fn daisy_dir(given: Option<&PathBuf>) -> Option<PathBuf> {
    let mut c: Vec<PathBuf> = Vec::new();
    if let Some(g) = given {
        c.push(g.clone());
    }
    if let Ok(s) = std::env::var("MAVID_SHARED_DATA") {
        c.push(PathBuf::from(s).join("daisy"));
    }
    c.push(PathBuf::from("../shared/data/daisy"));
    c.push(PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/daisy"
    )));
    c.into_iter().find(|p| p.join("dryer2.csv").is_file())
}

/// Remove each channel's mean over the whole dataset.
pub fn remove_means(d: &mut Dataset) {
    for mut col in d.values.column_iter_mut() {
        let m = col.mean();
        col.add_scalar_mut(-m);
    }
}

fn describe(t: &auto::Trial) -> String {
    t.describe()
}

/// The oracle: every OKID/ERA trial (fuzzy refinements left out: re-running them all costs
/// minutes) identified on the whole identification part `ident_part` and scored on the
/// validation part of `full_io` (rows after `ident_part`).
fn oracle_errors(
    ident_part: &Dataset,
    iu: &[&str],
    iy: &[&str],
    full_io: &IoData,
    settings: &auto::AutoSettings,
    trials: &[auto::Trial],
) -> Vec<(f64, auto::Trial)> {
    let chosen: Vec<auto::Trial> = trials
        .iter()
        .filter(|t| t.rules == 1 || t.refined.is_none())
        .cloned()
        .collect();
    let cache = auto::AntecedentCache::new(ident_part, iu, iy, settings, &chosen);
    let errors = auto::identify_each(ident_part, iu, iy, settings, &chosen, &cache, |m| {
        auto::free_run_error_from(m, full_io, ident_part.len())
    });
    chosen
        .into_iter()
        .zip(errors)
        .filter_map(|(t, e)| match e {
            Ok(e) if e.is_finite() => Some((e, t)),
            _ => None,
        })
        .collect()
}

/// Run the DaISy protocol on one set (auto and oracle figures).
pub fn daisy_row(dir: &std::path::Path, set: &DaisySet) -> anyhow::Result<DaisyRow> {
    let path = dir.join(set.file);
    let mut data = crate::data::csv::read_csv(&path, Some(1.0))
        .with_context(|| format!("reading {}", path.display()))?;
    if let Some(k) = data.index_of("k") {
        data.channels.remove(k);
        data.values = data.values.clone().remove_column(k);
    }
    remove_means(&mut data);
    let inputs: Vec<String> = (1..=set.inputs).map(|i| format!("u{i}")).collect();
    let outputs: Vec<String> = (1..=set.outputs).map(|i| format!("y{i}")).collect();
    let iu: Vec<&str> = inputs.iter().map(|s| s.as_str()).collect();
    let iy: Vec<&str> = outputs.iter().map(|s| s.as_str()).collect();
    let ident_part = Dataset {
        values: data.values.rows(0, set.ident).into_owned(),
        provenance: format!("{} identification part", set.file),
        ..data.clone()
    };
    let full_io = IoData {
        u: ident::select_columns(&data, &iu, "inputs")?,
        y: ident::select_columns(&data, &iy, "outputs")?,
    };
    let settings = auto::AutoSettings::default();
    let t0 = std::time::Instant::now();
    let (model, trials) = auto::auto_identify(&ident_part, &iu, &iy, &settings)?;
    let auto_seconds = t0.elapsed().as_secs_f64();
    let t0 = std::time::Instant::now();
    let auto_err = auto::free_run_error_from(&model, &full_io, set.ident)?;
    let best_auto = trials
        .iter()
        .find(|t| t.holdout_error_pct.is_some())
        .cloned();
    // Oracle: every grid point identified on the whole identification part, scored on validation.
    // (Fuzzy refinements are left out of the oracle: re-running them all costs minutes.)
    let oracle = oracle_errors(&ident_part, &iu, &iy, &full_io, &settings, &trials);
    let (oe, ot) = oracle
        .iter()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .cloned()
        .context("no grid point could be validated")?;
    // The same search with affine consequents (`identify --auto --affine`).
    let mut iu_affine = iu.clone();
    iu_affine.push(ident::AFFINE_INPUT);
    let mut affine_settings = settings.clone();
    affine_settings.base.least_squares = ident::okid::LeastSquares::MinimumNorm;
    let affine_io = IoData {
        u: ident::select_columns(&data, &iu_affine, "inputs")?,
        y: full_io.y.clone(),
    };
    let (auto_affine_error_pct, auto_affine_structure, affine_holdout) =
        match auto::auto_identify(&ident_part, &iu_affine, &iy, &affine_settings) {
            Ok((m, t)) => {
                let best = t.iter().find(|t| t.holdout_error_pct.is_some());
                (
                    auto::free_run_error_from(&m, &affine_io, set.ident).ok(),
                    best.map(|t| {
                        format!(
                            "{} (hold-out {:.2})",
                            t.describe(),
                            t.holdout_error_pct.unwrap_or(f64::NAN)
                        )
                    })
                    .unwrap_or_default(),
                    best.and_then(|t| t.holdout_error_pct),
                )
            }
            Err(e) => (None, format!("failed: {e}"), None),
        };
    // `identify --auto --auto-affine`: the better of the two searches on the hold-out.
    let plain_holdout = best_auto.as_ref().and_then(|t| t.holdout_error_pct);
    let auto_either_error_pct = match (affine_holdout, plain_holdout) {
        (Some(a), Some(p)) if a < p => auto_affine_error_pct,
        _ => Some(auto_err),
    };
    let published = [set.cva, set.n4sid, set.moesp];
    // FCM (the paper's clustering) against Gustafson–Kessel and possibilistic FCM: the unrefined
    // fuzzy grid (2 and 3 rules, joint antecedent on the outputs, global and local LS) with each,
    // best hold-out and best validation (oracle) error. The refined fuzzy stage is left out: with
    // GK it doubles the time of --auto and never won on these sets.
    let grid = auto::AutoSettings {
        rules: vec![2, 3],
        refine: None,
        ..Default::default()
    };
    // FCM: the main search's unrefined fuzzy trials (its oracle re-identified them already).
    let mut clustering = vec![ClusteringRow {
        clustering: "fcm".into(),
        fuzzy_holdout_error_pct: trials
            .iter()
            .filter(|t| t.rules > 1 && t.refined.is_none())
            .find_map(|t| t.holdout_error_pct),
        fuzzy_oracle_error_pct: oracle
            .iter()
            .filter(|(_, t)| t.rules > 1 && t.refined.is_none())
            .map(|(e, _)| *e)
            .reduce(f64::min),
        seconds: None,
    }];
    for alternative in [ident::Clustering::Gk, ident::Clustering::Pfcm] {
        let mut g = grid.clone();
        g.base.antecedent.clustering = alternative;
        let t_alt = std::time::Instant::now();
        let (_, tr) = auto::auto_identify(&ident_part, &iu, &iy, &g)?;
        let oracle_err = oracle_errors(&ident_part, &iu, &iy, &full_io, &g, &tr)
            .into_iter()
            .map(|(e, _)| e)
            .reduce(f64::min);
        clustering.push(ClusteringRow {
            clustering: alternative.as_str().into(),
            fuzzy_holdout_error_pct: tr.iter().find_map(|t| t.holdout_error_pct),
            fuzzy_oracle_error_pct: oracle_err,
            seconds: Some(t_alt.elapsed().as_secs_f64()),
        });
    }
    let basis = basis_rows(&ident_part, &iu, &iy, &full_io, &settings, &trials, 5);
    Ok(DaisyRow {
        clustering,
        basis,
        set: set.file.trim_end_matches(".csv").to_string(),
        auto_error_pct: auto_err,
        auto_structure: best_auto.as_ref().map(describe).unwrap_or_default(),
        auto_affine_error_pct,
        auto_affine_structure,
        auto_either_error_pct,
        oracle_error_pct: oe,
        oracle_structure: describe(&ot),
        published,
        best_published_pct: published.iter().copied().fold(f64::INFINITY, f64::min),
        trials: trials.len(),
        families: auto::best_by_family(&trials),
        auto_seconds,
        oracle_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The `--auto` grid of the Narendra rows: 1–3 rules (the linear model is tried as the
/// starting point of the fuzzy refinement; the model reported has 2 or 3 rules, the issue's
/// target), s 1–3, α = β = 5, n 1–4, and five antecedent candidates (the paper's per-variable
/// one; joint y1,y2 with FCM, GK and PFCM; joint y2).
fn narendra_auto() -> auto::AutoSettings {
    use super::narendra;
    let mut base = narendra::paper_settings(AntecedentStructure::PerVariable, 0);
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
        ..Default::default()
    }
}

/// Narendra trained on richer data than the paper's single orbit: 1000 samples of
/// [`super::narendra::rotating_input`] (`seed`), the structure chosen (2–3 rules, the
/// [`narendra_auto`] grid) by its free run on a second experiment of 300 samples (seed + 500,
/// `--auto-select`), with or without affine consequents ([`ident::AFFINE_INPUT`]), then
/// validated in free run on the paper's input (eq. 42, 100 samples), on a sine/cosine of period
/// 17 (200 samples) and on random steps (200 samples, [`super::narendra::random_steps`]) — none
/// of which it was fitted or selected on.
pub fn narendra_rich_row(seed: u64, affine: bool) -> anyhow::Result<serde_json::Value> {
    use super::narendra;
    let of = |u: Vec<(f64, f64)>, name: &str| {
        let n = u.len();
        narendra::dataset_with(n, move |k| u[k], name)
    };
    let train = of(
        narendra::rotating_input(1000, seed),
        "rotating sine/cosine segments",
    );
    let select = of(
        narendra::rotating_input(300, seed + 500),
        "selection experiment",
    );
    let periodic = |p: f64, n: usize| {
        narendra::dataset_with(
            n,
            move |k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / p;
                (a.sin(), a.cos())
            },
            "sine/cosine",
        )
    };
    let checks = [
        ("paper_input", periodic(25.0, 100)),
        ("period_17", periodic(17.0, 200)),
        (
            "random_steps",
            of(narendra::random_steps(200, seed + 1000), "random steps"),
        ),
    ];
    let io: &[&str] = if affine {
        &["u1", "u2", ident::AFFINE_INPUT]
    } else {
        &["u1", "u2"]
    };
    let oo = ["y1", "y2"];
    let a = narendra_auto();
    let (_, trials) = auto::auto_identify_selected(&train, &select, io, &oo, &a)?;
    let best = trials
        .iter()
        .find(|t| t.rules > 1 && t.holdout_error_pct.is_some())
        .cloned()
        .context("no fuzzy structure could be identified on the Narendra data")?;
    let model = ident::identify(&train, io, &oo, &auto::candidate_settings(&a, &best))?;
    let mut row = json!({
        "seed": seed, "affine": affine, "structure": best.describe(),
        "antecedent": a.antecedents[best.antecedent].groups,
        "selection_error_pct": best.holdout_error_pct,
    });
    for (key, d) in &checks {
        let v: Vec<f64> = match ident::validate(&model, d) {
            Ok(v) => v.free_run.iter().map(|x| x.vaf_pct).collect(),
            Err(_) => vec![f64::NAN; 2],
        };
        row[format!("{key}_free_run_vaf_pct")] = json!(v);
    }
    Ok(row)
}

/// [`narendra_rich_row`] for seeds 1..=`seeds`, with and without affine consequents, and how
/// many seeds reach the target on both the paper's input and period 17.
pub fn narendra_rich_rows(seeds: u64) -> anyhow::Result<serde_json::Value> {
    let mut out = serde_json::Map::new();
    for (key, affine) in [("affine", true), ("plain", false)] {
        let rows = (1..=seeds)
            .map(|s| narendra_rich_row(s, affine))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let meets = |r: &serde_json::Value, k: &str| {
            r[k].as_array().is_some_and(|v| {
                v.len() == 2
                    && v[0].as_f64().is_some_and(|x| x >= 91.02)
                    && v[1].as_f64().is_some_and(|x| x >= 71.28)
            })
        };
        let met = rows
            .iter()
            .filter(|r| {
                meets(r, "paper_input_free_run_vaf_pct") && meets(r, "period_17_free_run_vaf_pct")
            })
            .count();
        out.insert(
            key.into(),
            json!({"rows": rows, "seeds": seeds, "seeds_meeting_target": met}),
        );
    }
    Ok(serde_json::Value::Object(out))
}

/// Narendra in free run: the paper's settings, and automatic structure selection (2–3 rules),
/// checked on a fresh input sequence (sine/cosine of period 17 instead of 25, 200 samples).
pub fn narendra_rows() -> anyhow::Result<serde_json::Value> {
    use super::narendra;
    let train = narendra::dataset(100);
    let fresh = narendra::dataset_with(
        200,
        |k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / 17.0;
            (a.sin(), a.cos())
        },
        "Narendra, period 17",
    );
    let io = ["u1", "u2"];
    let oo = ["y1", "y2"];
    let paper = narendra::identify_clamped(
        &train,
        &narendra::paper_settings(AntecedentStructure::PerVariable, 0),
    )?;
    let a = narendra_auto();
    let (_, trials) = auto::auto_identify(&train, &io, &oo, &a)?;
    // The best fuzzy structure on the hold-out (the linear ones are only starting points).
    let best = trials
        .iter()
        .find(|t| t.rules > 1 && t.holdout_error_pct.is_some())
        .cloned()
        .context("no fuzzy structure could be identified on the Narendra data")?;
    let model = auto::finalise(&train, &io, &oo, &a, &best)?;
    let vaf = |m: &ident::FuzzyModel, d: &Dataset| -> (Vec<f64>, Vec<f64>) {
        match ident::validate(m, d) {
            Ok(v) => (
                v.one_step.iter().map(|x| x.vaf_pct).collect(),
                v.free_run.iter().map(|x| x.vaf_pct).collect(),
            ),
            Err(_) => (vec![f64::NAN; 2], vec![f64::NAN; 2]),
        }
    };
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
        per_antecedent.push(json!({
            "antecedent": spec.groups, "structure": format!("{:?}", spec.structure).to_lowercase(),
            "clustering": spec.clustering.as_str(), "holdout_error_pct": t.holdout_error_pct,
            "trial": t.describe(), "train_free_run_vaf_pct": vaf(&m, &train).1, "fresh_free_run_vaf_pct": vaf(&m, &fresh).1,
        }));
    }
    let (p1, pf) = vaf(&paper, &train);
    let (p1x, pfx) = vaf(&paper, &fresh);
    let (a1, af) = vaf(&model, &train);
    let (a1x, afx) = vaf(&model, &fresh);
    Ok(json!({
        "paper_settings": {"train_one_step_vaf_pct": p1, "train_free_run_vaf_pct": pf, "fresh_one_step_vaf_pct": p1x, "fresh_free_run_vaf_pct": pfx},
        "families_holdout_error_pct": auto::best_by_family(&trials), "auto": {"structure": best.describe(), "antecedent": a.antecedents[best.antecedent].groups, "train_one_step_vaf_pct": a1, "train_free_run_vaf_pct": af, "fresh_one_step_vaf_pct": a1x, "fresh_free_run_vaf_pct": afx},
        "target_free_run_vaf_pct": [91.02, 71.28],
        "per_antecedent": per_antecedent,
    }))
}

/// One simulator pair: free-run VAF (roll, pitch, yaw) % on the held-out flight.
#[derive(Debug, Clone, Serialize)]
pub struct SimRow {
    /// Pair number (1-based).
    pub pair: usize,
    /// The training flight's plan: `attitude-prbs` (another seed than the held-out flight) or
    /// `attitude-multisine` (a different kind of signal: the harder test).
    pub training: String,
    /// Free-run VAF on the held-out PRBS flight, roll / pitch / yaw, percent.
    pub free_run_vaf_pct: Vec<f64>,
    /// One-step VAF on the held-out flight, percent.
    pub one_step_vaf_pct: Vec<f64>,
    /// The structure `fly` chose.
    pub structure: serde_json::Value,
}

/// The simulator figure: `pairs` times, a held-out PRBS flight and two training flights with
/// other seeds — a PRBS one (same kind of signal, another realisation) and a multisine one (a
/// different signal) — each identified the way `mavid fly` does (flight::identify) and validated
/// on the held-out flight.
fn simulator_rows(pairs: usize, speed: f64) -> anyhow::Result<Vec<SimRow>> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let base = std::env::temp_dir().join(format!("mavid-bench-quality-{}", std::process::id()));
    let multisine = include_str!("../../../excitation/plans/attitude-multisine.toml");
    let prbs = include_str!("../../../excitation/plans/attitude-prbs.toml");
    let mut rows = Vec::new();
    for pair in 1..=pairs {
        let sim_flight = |text: &'static str, plan_seed: u64, sim_seed: u64, name: String| {
            let dir = base.join(name);
            async move {
                let plan =
                    crate::cli::fly::parse_plan(text, "built-in plan", None, Some(plan_seed))?;
                let config = mavid_sim::endpoint::SimConfig {
                    out: None,
                    speed,
                    seed: sim_seed,
                    ..Default::default()
                };
                let (r, _) = crate::cli::fly::fly_bundled_sim(plan, config, dir).await?;
                if r.outcome != crate::flight::Outcome::Completed {
                    anyhow::bail!("simulator flight did not complete: {:?}", r.abort_reason);
                }
                r.dataset
                    .context("the simulator flight recorded no dataset")
            }
        };
        let p = pair as u64;
        let (val, train_prbs, train_ms) = rt.block_on(async {
            let v = sim_flight(prbs, 8 + p, 3 * p - 1, format!("val{pair}")).await?;
            let tp = sim_flight(prbs, 100 + p, 3 * p, format!("prbs{pair}")).await?;
            let tm = sim_flight(multisine, 1, 3 * p - 2, format!("ms{pair}")).await?;
            anyhow::Ok((v, tp, tm))
        })?;
        for (training, td) in [
            (format!("attitude-prbs (seed {})", 100 + p), &train_prbs),
            ("attitude-multisine".to_string(), &train_ms),
        ] {
            let (model, vaf) = crate::flight::identify::identify_and_validate(
                td,
                &val,
                &crate::flight::identify::fly_settings(1),
            )?;
            let m: serde_json::Value = serde_json::from_str(&model)?;
            rows.push(SimRow {
                pair,
                training,
                free_run_vaf_pct: vaf.free_run_vaf_pct,
                one_step_vaf_pct: vaf.one_step_vaf_pct,
                structure: json!({"s": m["settings"]["s"], "alpha": m["settings"]["alpha"], "order": m["order"], "rules": m["rules"].as_array().map(|r| r.len()), "antecedent": m["antecedent"]["groups"].as_array().map(|g| g.iter().map(|g| g["variables"].clone()).collect::<Vec<_>>()), "refined": m["training"].get("refinement").is_some()}),
            });
        }
    }
    let _ = std::fs::remove_dir_all(&base);
    Ok(rows)
}

/// Run `mavid bench quality`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let narendra = narendra_rows()?;
    let narendra_rich = narendra_rich_rows(args.narendra_seeds)?;
    let simulator = if args.sim_pairs > 0 {
        Some(simulator_rows(args.sim_pairs, args.sim_speed)?)
    } else {
        None
    };
    let daisy: Option<Vec<DaisyRow>> = match daisy_dir(args.daisy.as_ref()) {
        Some(dir) => Some(
            SETS.iter()
                .map(|s| daisy_row(&dir, s))
                .collect::<anyhow::Result<Vec<_>>>()?,
        ),
        None => None,
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "narendra": narendra,
                "narendra_rich_training": narendra_rich,
                "daisy": daisy,
                "daisy_skipped": daisy.is_none(),
                "simulator": simulator,
                "simulator_target_free_run_vaf_pct": [95.0, 95.0, 99.0],
                "simulator_paper_ardrone_vaf_pct": [86.26, 82.81, 99.98],
            }))?
        );
        return Ok(());
    }
    println!("Narendra (paper §3.1), VAF % [y1, y2]; target free-run >= [91.02, 71.28]");
    let f = |v: &serde_json::Value| -> String {
        v.as_array()
            .map(|a| {
                a.iter()
                    .map(|x| x.as_f64().map_or("nan".into(), |x| format!("{x:.2}")))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default()
    };
    for (name, key) in [
        ("paper settings", "paper_settings"),
        ("auto structure", "auto"),
    ] {
        let r = &narendra[key];
        println!(
            "  {name:<16} train one-step [{}] free-run [{}] | fresh input (period 17) one-step [{}] free-run [{}]",
            f(&r["train_one_step_vaf_pct"]),
            f(&r["train_free_run_vaf_pct"]),
            f(&r["fresh_one_step_vaf_pct"]),
            f(&r["fresh_free_run_vaf_pct"])
        );
    }
    if let Some(s) = narendra["auto"]["structure"].as_str() {
        println!("  auto chose: {s}");
    }
    if let Some(f) = narendra["families_holdout_error_pct"].as_array() {
        let f: Vec<String> = f
            .iter()
            .map(|x| {
                format!(
                    "{} {:.2}",
                    x[0].as_str().unwrap_or(""),
                    x[1].as_f64().unwrap_or(f64::NAN)
                )
            })
            .collect();
        println!("  best hold-out error % per family: {}", f.join(" | "));
    }
    if let Some(rows) = narendra["per_antecedent"].as_array() {
        println!("  best fuzzy model per antecedent candidate: hold-out error % | free-run VAF train | fresh");
        for r in rows {
            println!(
                "    {} {} {:<22} {:>7.2} | [{}] | [{}]",
                r["structure"].as_str().unwrap_or(""),
                r["clustering"].as_str().unwrap_or(""),
                r["antecedent"].to_string(),
                r["holdout_error_pct"].as_f64().unwrap_or(f64::NAN),
                f(&r["train_free_run_vaf_pct"]),
                f(&r["fresh_free_run_vaf_pct"])
            );
        }
    }
    println!(
        "Narendra trained on 1000 samples of rotating sine/cosine segments (not the paper's input), \
         structure chosen on a second experiment; free-run VAF % [y1, y2] on inputs it never saw:"
    );
    for key in ["affine", "plain"] {
        let block = &narendra_rich[key];
        if args.narendra_seeds == 0 {
            println!("  skipped (--narendra-seeds 0)");
            break;
        }
        for r in block["rows"].as_array().into_iter().flatten() {
            println!(
                "  {key:<6} seed {} | paper input [{}] | period 17 [{}] | random steps [{}] | {}",
                r["seed"],
                f(&r["paper_input_free_run_vaf_pct"]),
                f(&r["period_17_free_run_vaf_pct"]),
                f(&r["random_steps_free_run_vaf_pct"]),
                r["structure"].as_str().unwrap_or("")
            );
        }
        println!(
            "  {key}: {} of {} seeds reach the target on both the paper input and period 17",
            block["seeds_meeting_target"], block["seeds"]
        );
    }
    match &daisy {
        None => {
            println!("DaISy: skipped (no ../shared/data/daisy; set MAVID_SHARED_DATA or --daisy)")
        }
        Some(rows) => {
            println!("DaISy free-run relative error % on the validation part (lower is better)");
            println!(
                "  {:<14} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}  structure (auto | oracle)",
                "set", "auto", "oracle", "CVA", "N4SID", "MOESP", "auto s"
            );
            for r in rows {
                println!(
                    "  {:<14} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>7.1}  {} | {}",
                    r.set,
                    r.auto_error_pct,
                    r.oracle_error_pct,
                    r.published[0],
                    r.published[1],
                    r.published[2],
                    r.auto_seconds,
                    r.auto_structure,
                    r.oracle_structure
                );
            }
            println!("  auto: structure chosen on the last 25 % of the identification part; oracle: best grid point on the validation part (as the published table).");
            println!("  auto with affine consequents (identify --auto --affine), validation error %, and the better of plain and affine on the hold-out (--auto-affine):");
            for r in rows {
                println!(
                    "    {:<14} {:>8.2} | either {:>8.2}  {}",
                    r.set,
                    r.auto_affine_error_pct.unwrap_or(f64::NAN),
                    r.auto_either_error_pct.unwrap_or(f64::NAN),
                    r.auto_affine_structure
                );
            }
            println!(
                "  best hold-out error % per family of models (global LS = the paper's eq. 21-22):"
            );
            for r in rows {
                let f: Vec<String> = r
                    .families
                    .iter()
                    .map(|(name, e, _)| format!("{name} {e:.2}"))
                    .collect();
                println!("    {:<14} {}", r.set, f.join(" | "));
            }
            println!("  unrefined fuzzy grid (2-3 rules) by clustering: best hold-out error % / best validation error % (oracle):");
            for r in rows {
                let f: Vec<String> = r
                    .clustering
                    .iter()
                    .map(|c| {
                        format!(
                            "{} {} / {}{}",
                            c.clustering,
                            c.fuzzy_holdout_error_pct
                                .map_or("-".into(), |v| format!("{v:.2}")),
                            c.fuzzy_oracle_error_pct
                                .map_or("-".into(), |v| format!("{v:.2}")),
                            c.seconds.map_or(String::new(), |v| format!(" ({v:.1} s)"))
                        )
                    })
                    .collect();
                println!("    {:<14} {}", r.set, f.join(" | "));
            }
            println!("  per-rule ERA bases vs one common state basis, the 5 best unrefined fuzzy structures: hold-out error % per-rule / common, validation error % per-rule / common:");
            let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
            for r in rows {
                for b in &r.basis {
                    println!(
                        "    {:<14} {} / {}   {} / {}   {}",
                        r.set,
                        pct(b.per_rule_holdout_error_pct),
                        pct(b.common_holdout_error_pct),
                        pct(b.per_rule_validation_error_pct),
                        pct(b.common_validation_error_pct),
                        b.structure
                    );
                }
            }
        }
    }
    match &simulator {
        None => println!("Bundled simulator: skipped (--sim-pairs 0)"),
        Some(rows) => {
            println!("Bundled simulator: free-run VAF % on a held-out PRBS flight (roll, pitch, yaw); target >= [95, 95, 99], paper on a real AR.Drone 2.0: [86.26, 82.81, 99.98]");
            for r in rows {
                println!(
                    "  pair {}, trained on {}: free-run [{}] one-step [{}]  structure {}",
                    r.pair,
                    r.training,
                    r.free_run_vaf_pct
                        .iter()
                        .map(|v| format!("{v:.2}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    r.one_step_vaf_pct
                        .iter()
                        .map(|v| format!("{v:.2}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    r.structure
                );
            }
        }
    }
    Ok(())
}
