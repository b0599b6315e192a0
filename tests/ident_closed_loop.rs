//! Structures for closed attitude loops and the selection that generalises, on synthetic
//! closed loops (setpoint → attitude with a lag and a delay) through the library's
//! identification job: the increments structure has unity DC gain whatever its matrices, a lag
//! the trivial model cannot follow is identified and beats it on held-out data (and no axis
//! ends below the trivial model), and where the
//! attitude is its setpoint plus unpredictable noise the tool offers the trivial model on every
//! axis — with exactly the trivial baseline's figures. Folds scored from an estimated initial
//! state (`--auto-x0 estimate`) score every candidate from sample s on.

use mavid::data::{Channel, Dataset};
use mavid::ident::auto::AutoSettings;
use mavid::ident::initial::InitialState;
use mavid::ident::tracking::Signals;
use mavid::job::baseline::Baseline;
use mavid::job::{evaluate, AutoSearch, Identified, Job, Search};
use nalgebra::DMatrix;

const SETPOINTS: [&str; 3] = ["roll_cmd", "pitch_cmd", "yaw_cmd"];
const ATTITUDES: [&str; 3] = ["roll", "pitch", "yaw"];

/// A small deterministic generator (xorshift), uniform in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Setpoints: roll and pitch random steps held 10–40 samples, yaw a heading that wanders over
/// hundreds of degrees (steps of its rate). Attitude: a first-order lag (pole `pole`) of the
/// setpoint `delay` samples earlier, plus white noise of `noise` rad. 50 Hz.
fn closed_loop(n: usize, pole: f64, delay: usize, noise: f64, seed: u64) -> Dataset {
    let mut rng = Rng(seed);
    let mut u = DMatrix::zeros(n, 3);
    let (mut hold, mut level, mut heading, mut rate) = (0, [0.0; 2], 0.0, 0.0);
    for k in 0..n {
        if hold == 0 {
            hold = 10 + ((rng.next() + 1.0) * 15.0) as usize;
            level = [0.3 * rng.next(), 0.3 * rng.next()];
            rate = 0.08 * rng.next() + 0.02;
        }
        hold -= 1;
        heading += rate;
        u[(k, 0)] = level[0];
        u[(k, 1)] = level[1];
        u[(k, 2)] = heading;
    }
    let mut y = DMatrix::zeros(n, 3);
    for j in 0..3 {
        let mut x = u[(0, j)];
        for k in 0..n {
            x = pole * x + (1.0 - pole) * u[(k.saturating_sub(delay), j)];
            y[(k, j)] = x + noise * rng.next();
        }
    }
    let mut values = DMatrix::zeros(n, 6);
    values.columns_mut(0, 3).copy_from(&u);
    values.columns_mut(3, 3).copy_from(&y);
    Dataset {
        sample_time: 0.02,
        start_time: 0.0,
        channels: SETPOINTS
            .iter()
            .chain(ATTITUDES.iter())
            .map(|c| Channel {
                name: c.to_string(),
                unit: "rad".into(),
            })
            .collect(),
        values,
        provenance: "synthetic closed loop".into(),
    }
}

fn split(d: &Dataset, at: usize) -> (Dataset, Dataset) {
    let part = |r0: usize, len: usize| Dataset {
        values: d.values.rows(r0, len).into_owned(),
        start_time: r0 as f64 * d.sample_time,
        ..d.clone()
    };
    (part(0, at), part(at, d.len() - at))
}

/// A small linear grid: the tests check the structures and the selection, not the grid.
fn job(signals: Vec<Signals>) -> Job {
    Job {
        inputs: SETPOINTS.iter().map(|s| s.to_string()).collect(),
        outputs: ATTITUDES.iter().map(|s| s.to_string()).collect(),
        search: Search::Auto(Box::new(AutoSearch {
            settings: AutoSettings {
                rules: vec![1],
                s: vec![3],
                hankel: vec![12],
                orders: vec![3, 6, 9],
                signals,
                methods: vec![mavid::ident::Method::Okid],
                refine: None,
                ..Default::default()
            },
            select: None,
            affine: false,
        })),
        x0: InitialState::Estimate,
    }
}

fn vaf(r: &Identified, out: &str) -> f64 {
    r.held_out
        .as_ref()
        .unwrap()
        .validation
        .free_run
        .iter()
        .find(|m| m.name == out)
        .unwrap()
        .vaf_pct
}

fn trivial_vaf(r: &Identified, out: &str) -> f64 {
    r.baselines
        .rows
        .iter()
        .find(|b| b.baseline == Baseline::Trivial && b.output == out)
        .unwrap()
        .metrics
        .vaf_pct
}

#[test]
fn increments_structure_has_unity_dc_gain_and_beats_the_trivial_model_on_a_lag() {
    let data = closed_loop(3000, 0.9, 2, 0.002, 7);
    let (train, held) = split(&data, 2100);
    let r = job(vec![Signals::Increments])
        .run(&train, Some(&held))
        .unwrap();
    let t = r.model.tracking.as_ref().expect("a tracking structure");
    assert_eq!(t.signals, Signals::Increments);
    // Roll and pitch follow their steps with a lag the trivial model cannot: the model must
    // win there. The heading ramps, which the trivial model follows closely: on every axis the
    // result is at least as good as the trivial model (the identified one or the trivial one).
    let trivial: Vec<String> = r.trivial_outputs().into_iter().map(|t| t.0).collect();
    for out in ATTITUDES {
        let (m, tr) = (vaf(&r, out), trivial_vaf(&r, out));
        if out != "yaw" {
            assert!(!trivial.iter().any(|t| t == out), "{out} fell back");
            assert!(m > tr + 5.0, "{out}: model {m:.2} % vs trivial {tr:.2} %");
        }
        assert!(m >= tr - 1e-9, "{out}: model {m:.4} % vs trivial {tr:.4} %");
    }
    // Steady state: every setpoint held at a value far from the training range (a heading of
    // 1000 rad) — the increments structure must land exactly on it.
    let n = 400;
    let mut step = train.clone();
    step.values = DMatrix::zeros(n, 6);
    for (j, v) in [0.2, -0.1, 1000.0].into_iter().enumerate() {
        step.values.column_mut(j).fill(v);
        // The measured outputs only feed the metrics (the free run starts from zero).
        for k in 0..n {
            step.values[(k, 3 + j)] = v + 1e-3 * (k as f64 * 0.1).sin();
        }
    }
    let ev = evaluate(&r.model, &step, InitialState::Zero).unwrap();
    let p = ev.validation.free_run_prediction.unwrap();
    for (j, v) in [0.2, -0.1, 1000.0].into_iter().enumerate() {
        assert!(
            (p[(n - 1, j)] - v).abs() < 1e-9 * v.abs().max(1.0),
            "{}: {} vs {v}",
            ATTITUDES[j],
            p[(n - 1, j)]
        );
    }
}

#[test]
fn where_nothing_beats_the_trivial_model_it_is_the_result_with_its_own_figures() {
    // Attitude = setpoint one sample earlier plus noise: nothing in the inputs predicts the
    // noise, so no structure can beat the trivial model on the folds.
    let data = closed_loop(2400, 0.0, 1, 0.05, 11);
    let (train, held) = split(&data, 1680);
    let r = job(Signals::ALL.to_vec()).run(&train, Some(&held)).unwrap();
    let trivial: Vec<String> = r.trivial_outputs().into_iter().map(|t| t.0).collect();
    assert_eq!(trivial, ATTITUDES.to_vec(), "{:?}", r.trivial_outputs());
    for (o, i, d) in r.trivial_outputs() {
        assert!(i.starts_with(&o) && d == 1, "{o} <- {i} delayed {d}");
        let (m, tr) = (vaf(&r, &o), trivial_vaf(&r, &o));
        assert!((m - tr).abs() < 1e-9, "{o}: {m} vs {tr}");
    }
    // No baseline warning says the trivial model does better than the result.
    assert!(
        !r.baselines
            .warnings
            .iter()
            .any(|w| w.contains("trivial") && w.contains("better")),
        "{:?}",
        r.baselines.warnings
    );
}

#[test]
fn model_json_round_trips_the_tracking_transform() {
    let data = closed_loop(1500, 0.8, 1, 0.002, 3);
    let r = job(vec![Signals::Increments]).run(&data, None).unwrap();
    let text = r.model.to_json().unwrap();
    let back = mavid::ident::FuzzyModel::from_json(&text).unwrap();
    assert_eq!(back.tracking, r.model.tracking);
    assert!(back.tracking.is_some());
    let a = evaluate(&r.model, &data, InitialState::Estimate).unwrap();
    let b = evaluate(&back, &data, InitialState::Estimate).unwrap();
    assert_eq!(a.free_run_vaf_pct(), b.free_run_vaf_pct());
}

#[test]
fn folds_scored_from_an_estimated_initial_state_score_every_linear_candidate() {
    // `--auto-x0 estimate`: each fold's free run starts from a state fitted on the fold's first
    // samples and is scored from its sample s on, as the reported figures are; the samples
    // before s are outside the estimate's window and must not fail a candidate (envelope).
    let data = closed_loop(3000, 0.9, 2, 0.002, 7);
    let (train, held) = split(&data, 2100);
    let mut j = job(vec![Signals::Increments]);
    let Search::Auto(a) = &mut j.search else {
        unreachable!()
    };
    a.settings.s = vec![10];
    a.settings.x0 = InitialState::Estimate;
    let r = j.run(&train, Some(&held)).unwrap();
    let trials = r.trials.as_deref().unwrap();
    assert!(!trials.is_empty());
    for t in trials {
        assert!(
            t.holdout_error_pct.is_some(),
            "n = {}: {:?}",
            t.order,
            t.error
        );
        assert!(t.fold_errors_pct.iter().flatten().all(|e| e.is_finite()));
    }
    for out in ["roll", "pitch"] {
        let (m, tr) = (vaf(&r, out), trivial_vaf(&r, out));
        assert!(m > tr, "{out}: model {m:.2} % vs trivial {tr:.2} %");
    }
}

#[test]
fn independent_axes_are_identified_by_a_decoupled_model_without_cross_terms() {
    // Every attitude follows its own setpoint alone: the decoupled candidates describe this
    // with far fewer parameters than a coupled model, and must be tried and chosen — scored on
    // the training data's folds, and on a separate selection experiment.
    let data = closed_loop(2400, 0.9, 2, 0.01, 5);
    let (train, held) = split(&data, 1680);
    let plain = job(vec![Signals::Increments]);
    let mut selected = plain.clone();
    if let Search::Auto(a) = &mut selected.search {
        a.select = Some(closed_loop(1200, 0.9, 2, 0.01, 6));
    }
    for j in [plain, selected] {
        check_decoupled(&j.run(&train, Some(&held)).unwrap());
    }
}

fn check_decoupled(r: &Identified) {
    let trials = r.trials.as_ref().expect("an --auto search");
    assert!(
        trials
            .iter()
            .any(|t| !t.axis_orders.is_empty() && t.holdout_error_pct.is_some()),
        "no decoupled candidate was scored"
    );
    let best = &trials[0];
    assert_eq!(best.axis_orders.len(), 3, "{}", best.describe());
    assert_eq!(best.order, best.axis_orders.iter().sum::<usize>());
    let ss = &r.model.rules[0].state_space;
    assert_eq!(ss.a.nrows(), best.order);
    // Output j (paired with setpoint j) sees neither another axis's states nor another
    // setpoint, and its block of states is driven by its own states alone.
    let mut at = 0;
    for (j, &n) in best.axis_orders.iter().enumerate() {
        let block = at..at + n;
        for k in 0..best.order {
            if !block.contains(&k) {
                assert_eq!(ss.c[(j, k)], 0.0, "C[{j}, {k}]");
                for l in block.clone() {
                    assert_eq!(ss.a[(l, k)], 0.0, "A[{l}, {k}]");
                }
            }
        }
        for i in (0..3).filter(|&i| i != j) {
            assert_eq!(ss.d[(j, i)], 0.0, "D[{j}, {i}]");
            for l in block.clone() {
                assert_eq!(ss.b[(l, i)], 0.0, "B[{l}, {i}]");
            }
        }
        at += n;
    }
    for out in ATTITUDES {
        let (m, tr) = (vaf(r, out), trivial_vaf(r, out));
        assert!(m >= tr - 1e-9, "{out}: model {m:.3} vs trivial {tr:.3}");
    }
}

/// `data` with `yaw_cmd` held at `value` (and `yaw` at it plus the same noise) on rows
/// `0..until`: a flight that was not yawed until then.
fn yaw_held(mut data: Dataset, until: usize, value: f64) -> Dataset {
    let mut rng = Rng(99);
    for k in 0..until {
        data.values[(k, 2)] = value;
        data.values[(k, 5)] = value + 0.01 * rng.next();
    }
    data
}

#[test]
fn a_setpoint_that_never_moves_is_left_out_and_its_output_given_the_trivial_model() {
    // Never yawed on the training data: how yaw follows its setpoint cannot be identified
    // (and a constant regressor column is singular). Roll and pitch are identified from their
    // setpoints; yaw is its setpoint, so it follows the heading commanded on the held-out part.
    let data = closed_loop(2400, 0.9, 2, 0.01, 5);
    let data = yaw_held(data, 1680, 0.7);
    let (train, held) = split(&data, 1680);
    let r = job(vec![Signals::Plain, Signals::Increments])
        .run(&train, Some(&held))
        .unwrap();
    assert_eq!(r.model.inputs.len(), 3);
    assert_eq!(r.model.outputs.len(), 3);
    assert!(
        r.trivial_by_constant_setpoint("yaw"),
        "{:?}",
        r.data_warnings
    );
    assert!(!r.trivial_by_constant_setpoint("roll") && !r.trivial_by_constant_setpoint("pitch"));
    assert!(r
        .trivial_outputs()
        .contains(&("yaw".into(), "yaw_cmd".into(), 0)));
    for rule in &r.model.rules {
        assert!(rule.state_space.b.column(2).iter().all(|v| *v == 0.0));
        assert!(rule.state_space.d.column(2).iter().all(|v| *v == 0.0));
    }
    let p = r
        .held_out
        .as_ref()
        .unwrap()
        .validation
        .free_run_prediction
        .as_ref()
        .unwrap();
    for k in 0..held.len() {
        assert_eq!(p[(k, 2)], held.values[(k, 2)], "yaw at held-out sample {k}");
    }
    for out in ["roll", "pitch"] {
        let (m, tr) = (vaf(&r, out), trivial_vaf(&r, out));
        assert!(m > tr + 5.0, "{out}: model {m:.2} % vs trivial {tr:.2} %");
    }
    // Every scored trial delivers the trivial model on yaw.
    let trials = r.trials.as_ref().unwrap();
    assert!(trials
        .iter()
        .filter(|t| t.holdout_error_pct.is_some())
        .all(|t| t.trivial_outputs.contains(&2)));
}

#[test]
fn a_fold_fitted_where_a_setpoint_has_not_moved_yet_is_left_out() {
    // Yaw first commanded after sample 1000 of 1680: the first fold (fitted on the first 924
    // samples) cannot identify anything, the other two can — and the model uses yaw_cmd.
    let data = closed_loop(2400, 0.9, 2, 0.01, 5);
    let data = yaw_held(data, 1000, 0.0);
    let (train, held) = split(&data, 1680);
    let r = job(vec![Signals::Increments])
        .run(&train, Some(&held))
        .unwrap();
    assert!(
        r.data_warnings
            .iter()
            .any(|w| w.starts_with("selection fold 1 of 3 is left out: `yaw_cmd`")),
        "{:?}",
        r.data_warnings
    );
    assert!(!r.trivial_by_constant_setpoint("yaw"));
    let trials = r.trials.as_ref().unwrap();
    assert!(trials
        .iter()
        .filter(|t| t.holdout_error_pct.is_some())
        .all(|t| t.fold_errors_pct.len() == 2));
    for out in ATTITUDES {
        let (m, tr) = (vaf(&r, out), trivial_vaf(&r, out));
        assert!(m >= tr - 1e-9, "{out}: model {m:.3} vs trivial {tr:.3}");
    }
}

#[test]
fn a_setpoint_first_moved_after_the_folds_fitting_parts_gets_the_trivial_models_best_delay() {
    // Yaw held for the first 1500 of 1680 training samples (every fold is fitted on at most
    // the first 1428): left out of the search, but it moves at the end of the training data,
    // where the trivial model's delay is fitted — as the trivial baseline's is.
    let data = closed_loop(2400, 0.9, 2, 0.01, 5);
    let heading = data.values[(1500, 2)];
    let data = yaw_held(data, 1500, heading);
    let (train, held) = split(&data, 1680);
    let r = job(vec![Signals::Increments])
        .run(&train, Some(&held))
        .unwrap();
    assert!(
        r.trivial_by_constant_setpoint("yaw"),
        "{:?}",
        r.data_warnings
    );
    let col = |j: usize| -> Vec<f64> { train.values.column(j).iter().copied().collect() };
    let best = mavid::ident::tracking::choose_delay(
        &col(2),
        &col(5),
        mavid::ident::tracking::max_delay(train.sample_time),
    );
    assert!(best > 0);
    let (_, _, delay) = r
        .trivial_outputs()
        .into_iter()
        .find(|t| t.0 == "yaw")
        .unwrap();
    assert_eq!(delay, best);
    let (m, tr) = (vaf(&r, "yaw"), trivial_vaf(&r, "yaw"));
    assert!((m - tr).abs() < 1e-9, "yaw: model {m} vs trivial {tr}");
}
