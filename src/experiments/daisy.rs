//! The DaISy benchmark protocol: free-run model quality on the DaISy MIMO sets against the
//! published subspace results (Favoreel et al. 1998, Table 4).
//!
//! Protocol: each channel's mean (whole file) removed, identification on the first part,
//! simulation **from the inputs alone** (from the start of the file, so the validation part
//! begins in the state the earlier inputs produced), error % = 100·(1/m)·Σ_i ‖y_i − ŷ_i‖/‖y_i‖
//! on the validation part. Two figures: `auto` picks the structure on a time-ordered hold-out
//! inside the identification part (the validation part is never looked at); `oracle` is the
//! best grid point scored on the validation part, like the published table (minimised over
//! block rows and order).

use std::path::PathBuf;

use rayon::prelude::*;
use serde::Serialize;

use super::{During, ExperimentError, Result};
use crate::data::Dataset;
use crate::ident::initial::InitialState;
use crate::ident::{self, auto, IoData};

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

/// The DaISy sets of the benchmark, with their identification parts and published errors.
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
    /// The same model simulated on the validation part alone, from the initial state estimated
    /// there (`--x0 estimate`) and from rest (`--x0 zero`): [estimate, zero] error %, samples
    /// k ≥ s (`None`: the free run diverged).
    pub validation_part_error_pct: [Option<f64>; 2],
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
    super::shared_data_dir("daisy", given.map(PathBuf::as_path), |p| {
        p.join("dryer2.csv").is_file()
    })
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
pub fn daisy_row(dir: &std::path::Path, set: &DaisySet) -> Result<DaisyRow> {
    let data = load_set(dir, set)?;
    let (inputs, outputs) = channel_names(set);
    let iu: Vec<&str> = inputs.iter().map(|s| s.as_str()).collect();
    let iy: Vec<&str> = outputs.iter().map(|s| s.as_str()).collect();
    let (ident_part, full_io) = split_parts(&data, set, &iu, &iy)?;
    let settings = auto::AutoSettings::default();
    let t0 = std::time::Instant::now();
    let (model, trials) = auto::auto_identify(&ident_part, &iu, &iy, &settings)?;
    let auto_seconds = t0.elapsed().as_secs_f64();
    let t0 = std::time::Instant::now();
    let auto_err = auto::free_run_error_from(&model, &full_io, set.ident)?;
    let validation_part = Dataset {
        values: data
            .values
            .rows(set.ident, data.len() - set.ident)
            .into_owned(),
        start_time: data.start_time + set.ident as f64 * data.sample_time,
        provenance: format!("{} validation part", set.file),
        ..data.clone()
    };
    let on_validation_part = |x0| validation_part_error(&model, &validation_part, x0);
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
        .ok_or_else(|| ExperimentError::Empty("no grid point could be validated".into()))?;
    let affine = affine_search(&data, &ident_part, &iu, &iy, &settings, &full_io, set.ident)?;
    // `identify --auto --auto-affine`: the better of the two searches on the hold-out.
    let plain_holdout = best_auto.as_ref().and_then(|t| t.holdout_error_pct);
    let auto_either_error_pct = match (affine.holdout_pct, plain_holdout) {
        (Some(a), Some(p)) if a < p => affine.error_pct,
        _ => Some(auto_err),
    };
    let published = [set.cva, set.n4sid, set.moesp];
    let clustering = clustering_rows(&ident_part, &iu, &iy, &full_io, &trials, &oracle)?;
    let basis = basis_rows(&ident_part, &iu, &iy, &full_io, &settings, &trials, 5);
    Ok(DaisyRow {
        clustering,
        basis,
        set: set.file.trim_end_matches(".csv").to_string(),
        auto_error_pct: auto_err,
        validation_part_error_pct: [
            on_validation_part(InitialState::Estimate),
            on_validation_part(InitialState::Zero),
        ],
        auto_structure: best_auto.as_ref().map(describe).unwrap_or_default(),
        auto_affine_error_pct: affine.error_pct,
        auto_affine_structure: affine.structure,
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

/// The DaISy error % (mean over outputs of 100·‖y − ŷ‖/‖y‖, samples k ≥ s) of the free run on
/// the validation part alone, from the initial state `x0` chooses (`None`: it diverged).
fn validation_part_error(
    model: &ident::FuzzyModel,
    part: &Dataset,
    x0: InitialState,
) -> Option<f64> {
    let e = crate::job::evaluate(model, part, x0).ok()?;
    let free = &e.validation.free_run;
    (!free.is_empty()).then(|| free.iter().map(|m| m.rel_err_pct).sum::<f64>() / free.len() as f64)
}

/// Read a set's CSV (sample time 1 s), drop its `k` index column and remove the means.
fn load_set(dir: &std::path::Path, set: &DaisySet) -> Result<Dataset> {
    load_file(dir, set.file)
}

/// A DaISy file of folder `dir`: sample time 1, the `k` column dropped, each channel's mean
/// over the whole file removed.
pub fn load_file(dir: &std::path::Path, file: &str) -> Result<Dataset> {
    let path = dir.join(file);
    let mut data = crate::data::csv::read_csv(&path, Some(1.0))
        .during(format!("reading {}", path.display()))?;
    if let Some(k) = data.index_of("k") {
        data.channels.remove(k);
        data.values = data.values.clone().remove_column(k);
    }
    remove_means(&mut data);
    Ok(data)
}

/// The channel names of a set: `u1..ur` and `y1..ym`.
fn channel_names(set: &DaisySet) -> (Vec<String>, Vec<String>) {
    let inputs: Vec<String> = (1..=set.inputs).map(|i| format!("u{i}")).collect();
    let outputs: Vec<String> = (1..=set.outputs).map(|i| format!("y{i}")).collect();
    (inputs, outputs)
}

/// The identification part (first `set.ident` rows) and the whole file's inputs and outputs.
fn split_parts(
    data: &Dataset,
    set: &DaisySet,
    iu: &[&str],
    iy: &[&str],
) -> Result<(Dataset, IoData)> {
    let ident_part = Dataset {
        values: data.values.rows(0, set.ident).into_owned(),
        provenance: format!("{} identification part", set.file),
        ..data.clone()
    };
    let full_io = IoData {
        u: ident::select_columns(data, iu, "inputs")?,
        y: ident::select_columns(data, iy, "outputs")?,
    };
    Ok((ident_part, full_io))
}

/// The automatic search with affine consequents: validation error, structure, hold-out error.
struct AffineSearch {
    /// Validation error, percent (`None`: it failed).
    error_pct: Option<f64>,
    /// The structure chosen and its hold-out error, or why the search failed.
    structure: String,
    /// Hold-out error of the chosen structure, percent.
    holdout_pct: Option<f64>,
}

/// The same search with affine consequents (`identify --auto --affine`).
fn affine_search(
    data: &Dataset,
    ident_part: &Dataset,
    iu: &[&str],
    iy: &[&str],
    settings: &auto::AutoSettings,
    full_io: &IoData,
    validation_from: usize,
) -> Result<AffineSearch> {
    let mut iu_affine = iu.to_vec();
    iu_affine.push(ident::AFFINE_INPUT);
    let mut affine_settings = settings.clone();
    affine_settings.base.least_squares = ident::okid::LeastSquares::MinimumNorm;
    let affine_io = IoData {
        u: ident::select_columns(data, &iu_affine, "inputs")?,
        y: full_io.y.clone(),
    };
    Ok(
        match auto::auto_identify(ident_part, &iu_affine, iy, &affine_settings) {
            Ok((m, t)) => {
                let best = t.iter().find(|t| t.holdout_error_pct.is_some());
                AffineSearch {
                    error_pct: auto::free_run_error_from(&m, &affine_io, validation_from).ok(),
                    structure: best
                        .map(|t| {
                            format!(
                                "{} (hold-out {:.2})",
                                t.describe(),
                                t.holdout_error_pct.unwrap_or(f64::NAN)
                            )
                        })
                        .unwrap_or_default(),
                    holdout_pct: best.and_then(|t| t.holdout_error_pct),
                }
            }
            Err(e) => AffineSearch {
                error_pct: None,
                structure: format!("failed: {e}"),
                holdout_pct: None,
            },
        },
    )
}

/// FCM (the paper's clustering) against Gustafson–Kessel and possibilistic FCM: the unrefined
/// fuzzy grid (2 and 3 rules, joint antecedent on the outputs, global and local LS) with each,
/// best hold-out and best validation (oracle) error. The refined fuzzy stage is left out: with
/// GK it doubles the time of --auto and never won on these sets. FCM's figures come from the
/// main search's unrefined fuzzy `trials` and their `oracle` (re-identified already).
fn clustering_rows(
    ident_part: &Dataset,
    iu: &[&str],
    iy: &[&str],
    full_io: &IoData,
    trials: &[auto::Trial],
    oracle: &[(f64, auto::Trial)],
) -> Result<Vec<ClusteringRow>> {
    let grid = auto::AutoSettings {
        rules: vec![2, 3],
        refine: None,
        ..Default::default()
    };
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
        let (_, tr) = auto::auto_identify(ident_part, iu, iy, &g)?;
        let oracle_err = oracle_errors(ident_part, iu, iy, full_io, &g, &tr)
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
    Ok(clustering)
}
