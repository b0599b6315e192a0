//! The thin adapter between a flown run and the identification core: the one place where the
//! flight's dataset columns are mapped to the core's inputs and outputs, and where the settings
//! `mavid fly --identify` uses are chosen.

use crate::data::Dataset;
use crate::ident::initial::InitialState;
use crate::ident::{self, AntecedentStructure, IdentifySettings};
use crate::job::{AutoSearch, Identified, Job, Search};

/// Inputs of the identified model: the commanded attitude setpoints (rad).
pub const INPUTS: [&str; 3] = ["roll_cmd", "pitch_cmd", "yaw_cmd"];
/// Outputs of the identified model: the measured attitude (rad, yaw unwrapped).
pub const OUTPUTS: [&str; 3] = ["roll", "pitch", "yaw"];
/// Antecedent of the fuzzy candidates `fly` tries: the yaw tracking error (a derived variable,
/// input minus output, so the free run computes it from the model's own yaw).
pub const SCHEDULING: [&str; 1] = ["yaw_cmd-yaw"];

/// A flight's identification: the job's result and the data it saw, both referred to their
/// trim ([`deviations_from_trim`]), as the model sees them.
#[derive(Debug, Clone)]
pub struct FlightModel {
    /// The model, its structure, trials and figures; `held_out` is the validation data's.
    pub identified: Identified,
    /// The training flight as the model saw it.
    pub train: Dataset,
    /// The validation data as the model saw it.
    pub validation: Dataset,
}

/// The base settings `mavid fly --identify` uses for attitude data at the setpoint rate (50 Hz):
/// a single rule (linear structure), minimum-norm least squares; s, α = β and the order given
/// here (10, 20, 6) are replaced by the structure [`identify_and_validate`] chooses on the
/// training flight (the OKID regressor of 50 Hz attitude
/// data is sometimes just below the strict conditioning limit). The antecedent here is linear;
/// [`identify_and_validate`] adds the fuzzy candidates scheduled on [`SCHEDULING`].
/// `mavid identify` offers the full choice.
pub fn fly_settings(seed: u64) -> IdentifySettings {
    let mut s = IdentifySettings {
        seed,
        s: 10,
        alpha: 20,
        beta: 20,
        order: Some(6),
        least_squares: ident::okid::LeastSquares::MinimumNorm,
        ..IdentifySettings::default()
    };
    s.antecedent.structure = AntecedentStructure::Linear;
    s
}

/// The dataset as deviations from the operating point: each input and output channel minus its
/// mean over the `settle_before` rows (`phase` = 0; unchanged when there are none, e.g. a
/// later part of a flight that was already referred to its trim). A
/// flight's trim (its yaw in particular) is arbitrary, and a state-space model simulated from a
/// zero state describes deviations, so both flights are put on the same footing.
pub fn deviations_from_trim(data: &Dataset) -> Dataset {
    let mut d = data.clone();
    let phase = data.index_of("phase");
    let rows: Vec<usize> = (0..data.len())
        .filter(|k| phase.is_some_and(|p| data.values[(*k, p)] == 0.0))
        .collect();
    if rows.is_empty() {
        return d;
    }
    for name in INPUTS.iter().chain(OUTPUTS.iter()) {
        if let Some(j) = data.index_of(name) {
            if data.is_empty() {
                continue;
            }
            let trim = rows.iter().map(|k| data.values[(*k, j)]).sum::<f64>() / rows.len() as f64;
            for k in 0..d.len() {
                d.values[(k, j)] -= trim;
            }
        }
    }
    d
}

/// Identify a model from `train` (inputs [`INPUTS`], outputs [`OUTPUTS`], both as
/// [`deviations_from_trim`]) with the structure search of `mavid fly` started from `settings`,
/// and validate it on `validation` (likewise), every free run from the initial state `x0`.
/// The model's inputs and outputs are deviations from the trim of the flight it is applied to.
pub fn identify_and_validate(
    train: &Dataset,
    validation: &Dataset,
    settings: &IdentifySettings,
    x0: InitialState,
) -> Result<FlightModel, ident::IdentError> {
    let job = Job {
        inputs: INPUTS.iter().map(|s| s.to_string()).collect(),
        outputs: OUTPUTS.iter().map(|s| s.to_string()).collect(),
        search: Search::Auto(Box::new(AutoSearch {
            settings: fly_auto_settings(settings),
            select: None,
            affine: false,
        })),
        x0,
    };
    let train = deviations_from_trim(train);
    let validation = deviations_from_trim(validation);
    // The search's notes about the data go to `data_warnings` (the caller prints them), not
    // to the log.
    let quiet = |_: ident::auto::ProgressState| {};
    let identified = job.run_with(
        &train,
        Some(&validation),
        &ident::auto::Progress::to(&quiet),
    )?;
    Ok(FlightModel {
        identified,
        train,
        validation,
    })
}

/// Time-blocked folds of `fly`'s structure search ([`fly_auto_settings`]).
pub const FOLDS: usize = 3;
/// The fraction of the training flight, at its end, those folds cover.
pub const HOLDOUT: f64 = 0.45;

/// The structure search of `mavid fly` around the base `settings`.
///
/// The structure (s, α = β, n, and linear or fuzzy) is chosen by free-run error on three
/// time-blocked folds over the last 45 % of the training flight: a fixed structure sometimes
/// gave a model whose
/// free run diverged on a separate flight (the 50 Hz attitude regressor is close to collinear).
///
/// The fuzzy candidates have three rules scheduled on the yaw tracking error yaw_cmd − yaw
/// ([`SCHEDULING`]). Under yaw steps the attitude loop is not linear: the controller works on
/// the body-frame error of the target attitude, so while yaw lags its target the roll and
/// pitch errors are rotated into each other by the yaw error (a product of yaw error and
/// roll/pitch error), and large yaw errors saturate the yaw torque. Rules on the yaw error
/// (negative, near zero, positive) capture most of it (docs/fly.md).
pub fn fly_auto_settings(settings: &IdentifySettings) -> ident::auto::AutoSettings {
    let scheduling = ident::AntecedentSpec {
        structure: ident::AntecedentStructure::Joint,
        groups: vec![SCHEDULING.iter().map(|s| s.to_string()).collect()],
        normalise: true,
        clustering: ident::Clustering::Fcm,
    };
    ident::auto::AutoSettings {
        rules: vec![1, 3],
        s: vec![2, 4, 6, 10],
        hankel: vec![10, 20],
        orders: (2..=8).collect(),
        simulation: vec![ident::SimulationMode::SharedState],
        antecedents: vec![scheduling],
        // The base η only: each further value would add a third to the identify stage's time.
        fuzziness: Vec::new(),
        // Three time-blocked folds over the last 45 %, as `identify --auto`: against one block
        // of the last 25 %, every held-out simulator figure but one rose (docs/fly.md).
        holdout: HOLDOUT,
        base: settings.clone(),
        // The fuzzy models start from the best refined linear one, with a small ridge toward
        // it (without it a 3-rule model could score best on the hold-out and then diverge on
        // another flight); the local least squares is not needed with that start.
        refine_fuzzy_top: 1,
        refine_ridges: vec![0.01],
        local_ridges: Vec::new(),
        // 3 rules × n = 8 over a 60 s flight: about 10⁹ multiply-adds per iteration, ~10 s.
        refine_budget: 3e9,
        // OKID/ERA only: fuzzy models refined from a subspace (CVA) linear start won on the
        // flight's own hold-out and generalised worse to another flight (tests/fly_e2e.rs).
        methods: vec![ident::Method::Okid],
        folds: FOLDS,
        signals: vec![ident::tracking::Signals::Plain],
        ..Default::default()
    }
}
