//! Behaviour of the identification core: ERA and OKID recover known systems, FCM separates
//! known clusters, the Narendra figures (golden numbers), bad input gives typed errors, and
//! property tests (memberships sum to one, similarity invariance, JSON round trip).

use mavid::data::{Channel, Dataset};
use mavid::experiments::narendra;
use mavid::ident::{
    self, era, fcm, markov, okid, AntecedentSpec, AntecedentStructure, FcmSettings, FuzzyModel,
    IdentError, IdentifySettings, StateSpace,
};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A stable 3-state, 2-input, 2-output system with distinct modes.
fn known_system() -> StateSpace {
    StateSpace {
        a: DMatrix::from_row_slice(3, 3, &[0.8, 0.1, 0.0, -0.2, 0.7, 0.1, 0.0, 0.05, 0.5]),
        b: DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.3, 1.0, 0.0, 0.5]),
        c: DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.2, 0.0, 1.0, -0.4]),
        d: DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.0]),
    }
}

struct Lcg(u64);
impl Lcg {
    fn normal(&mut self) -> f64 {
        // Box-Muller on a 64-bit LCG: enough for test excitation.
        let mut u = || {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

fn simulate(ss: &StateSpace, u: &DMatrix<f64>) -> DMatrix<f64> {
    let mut x = DVector::zeros(ss.order());
    let mut y = DMatrix::zeros(u.nrows(), ss.c.nrows());
    for k in 0..u.nrows() {
        let uk = u.row(k).transpose();
        let yk = &ss.c * &x + &ss.d * &uk;
        y.row_mut(k).copy_from(&yk.transpose());
        x = &ss.a * &x + &ss.b * &uk;
    }
    y
}

fn max_rel_diff(a: &[DMatrix<f64>], b: &[DMatrix<f64>]) -> f64 {
    let scale = a.iter().map(|m| m.norm()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0, f64::max)
        / scale
}

#[test]
fn era_recovers_known_mimo_system_markov_parameters() {
    let sys = known_system();
    let mk = sys.markov_parameters(20);
    let real = era::era(&mk, 8, 8, 3, 0).unwrap();
    assert_eq!(
        real.rank, 3,
        "exact Markov parameters of a 3rd-order system: Hankel rank 3"
    );
    let got = real.state_space.markov_parameters(20);
    let err = max_rel_diff(&mk, &got);
    assert!(err < 1e-9, "impulse responses differ by {err}");
    // Order 4 exceeds the Hankel rank: typed error.
    assert!(matches!(
        era::era(&mk, 8, 8, 4, 0),
        Err(IdentError::OrderTooLarge { rank: 3, .. })
    ));
}

#[test]
fn okid_recovers_markov_parameters_from_noisy_data() {
    let sys = known_system();
    let n = 4000;
    let mut rng = Lcg(7);
    let u = DMatrix::from_fn(n, 2, |_, _| rng.normal());
    let mut y = simulate(&sys, &u);
    for v in y.iter_mut() {
        *v += 0.01 * rng.normal();
    }
    let gamma = DMatrix::from_element(1, n, 1.0);
    let res =
        okid::observer_markov_parameters(&u, &y, &gamma, 10, okid::LeastSquares::Strict).unwrap();
    let mk = markov::system_markov_parameters(&res.theta[0], 2, 10, 15).unwrap();
    let truth = sys.markov_parameters(15);
    let err = max_rel_diff(&truth, &mk);
    assert!(err < 0.02, "Markov parameters off by {err} (relative)");
    // And the whole pipeline realises a model with the same impulse response.
    let real = era::era(&mk, 6, 6, 3, 0).unwrap();
    let err2 = max_rel_diff(&truth, &real.state_space.markov_parameters(15));
    assert!(err2 < 0.03, "realised impulse response off by {err2}");
}

#[test]
fn fcm_separates_known_clusters() {
    let mut rng = Lcg(3);
    let centres = [(-4.0, 0.0), (4.0, 1.0), (0.0, 6.0)];
    let n = 300;
    let pts = DMatrix::from_fn(2, n, |i, k| {
        let c = centres[k % 3];
        (if i == 0 { c.0 } else { c.1 }) + 0.5 * rng.normal()
    });
    let res = fcm::fuzzy_c_means(
        &pts,
        &FcmSettings {
            clusters: 3,
            fuzziness: 2.0,
            seed: 5,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(res.converged);
    for c in centres {
        let best = (0..3)
            .map(|i| {
                ((res.centres[(0, i)] - c.0).powi(2) + (res.centres[(1, i)] - c.1).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best < 0.3, "no centre near {c:?} (closest {best})");
    }
    // Every point's largest membership is in its own cluster.
    for k in 0..n {
        let c = centres[k % 3];
        let mut bi = 0;
        for i in 1..3 {
            if res.memberships[(i, k)] > res.memberships[(bi, k)] {
                bi = i;
            }
        }
        let d =
            ((res.centres[(0, bi)] - c.0).powi(2) + (res.centres[(1, bi)] - c.1).powi(2)).sqrt();
        assert!(d < 0.3);
    }
    // Same seed, same result.
    let again = fcm::fuzzy_c_means(
        &pts,
        &FcmSettings {
            clusters: 3,
            fuzziness: 2.0,
            seed: 5,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(res, again);
}

/// Golden numbers: the paper's Table 2 target (91.02 / 71.28 one-step) and our own measured
/// figures (mavid bench narendra, seed 0: 98.61 / 71.40 one-step) with ±0.1 tolerance.
#[test]
fn narendra_golden_numbers() {
    let (rows, model) = narendra::measure(0).unwrap();
    let one = rows
        .iter()
        .find(|r| r.method.contains("fuzzy, one-step"))
        .unwrap();
    assert!(
        one.vaf_y1_pct >= 91.02 && one.vaf_y2_pct >= 71.28,
        "below the paper: {one:?}"
    );
    assert!((one.vaf_y1_pct - 98.61).abs() < 0.1, "{one:?}");
    assert!((one.vaf_y2_pct - 71.40).abs() < 0.1, "{one:?}");
    let lin = rows
        .iter()
        .find(|r| r.method.contains("linear, one-step"))
        .unwrap();
    assert!(
        (lin.vaf_y1_pct - 91.39).abs() < 0.1 && (lin.vaf_y2_pct - 54.46).abs() < 0.1,
        "{lin:?}"
    );
    assert_eq!(model.rules.len(), 2);
}

fn small_dataset(n: usize) -> Dataset {
    let sys = known_system();
    let mut rng = Lcg(11);
    let u = DMatrix::from_fn(n, 2, |_, _| rng.normal());
    let mut y = simulate(&sys, &u);
    // Measurement noise: noise-free data of a 3rd-order system make the s = 4 regressor exactly
    // rank-deficient (lagged outputs are linear combinations of each other).
    for v in y.iter_mut() {
        *v += 0.002 * rng.normal();
    }
    let mut v = DMatrix::zeros(n, 4);
    v.columns_mut(0, 2).copy_from(&u);
    v.columns_mut(2, 2).copy_from(&y);
    let ch = |s: &str| Channel {
        name: s.into(),
        unit: String::new(),
    };
    Dataset {
        sample_time: 0.01,
        start_time: 0.0,
        channels: vec![ch("u1"), ch("u2"), ch("y1"), ch("y2")],
        values: v,
        provenance: "test".into(),
    }
}

fn settings() -> IdentifySettings {
    IdentifySettings {
        s: 4,
        alpha: 6,
        beta: 6,
        order: Some(3),
        ..Default::default()
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let data = small_dataset(400);
    let io = (&["u1", "u2"][..], &["y1", "y2"][..]);
    // too few samples
    let short = small_dataset(30);
    match ident::identify(&short, io.0, io.1, &settings()) {
        Err(IdentError::TooFewSamples {
            needed, got: 30, ..
        }) => assert!(needed > 30),
        other => panic!("{other:?}"),
    }
    // NaN
    let mut nan = data.clone();
    nan.values[(17, 2)] = f64::NAN;
    assert!(matches!(
        ident::identify(&nan, io.0, io.1, &settings()),
        Err(IdentError::NonFinite { sample: 17, .. })
    ));
    // a value whose square's sums overflow (the search reported a zero regressor column)
    let mut huge = data.clone();
    huge.values[(23, 0)] = 3e200;
    match ident::identify(&huge, io.0, io.1, &settings()) {
        Err(e @ IdentError::TooLarge { sample: 23, .. }) => {
            assert!(e.to_string().contains("`u1` has the value 3e200"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    // constant channel
    let mut cst = data.clone();
    cst.values.column_mut(3).fill(1.5);
    assert!(matches!(
        ident::identify(&cst, io.0, io.1, &settings()),
        Err(IdentError::ConstantChannel { .. })
    ));
    // rank-deficient: u2 duplicates u1
    let mut dup = data.clone();
    let c0 = dup.values.column(0).into_owned();
    dup.values.column_mut(1).copy_from(&c0);
    assert!(matches!(
        ident::identify(&dup, io.0, io.1, &settings()),
        Err(IdentError::RankDeficient { .. })
    ));
    // c < 2, eta <= 1
    assert!(matches!(
        ident::identify(
            &data,
            io.0,
            io.1,
            &IdentifySettings {
                rules: 1,
                ..settings()
            }
        ),
        Err(IdentError::InvalidClusters(1))
    ));
    assert!(matches!(
        ident::identify(
            &data,
            io.0,
            io.1,
            &IdentifySettings {
                fuzziness: 1.0,
                ..settings()
            }
        ),
        Err(IdentError::InvalidFuzziness(_))
    ));
    // order larger than the Hankel rank allows
    assert!(matches!(
        ident::identify(
            &data,
            io.0,
            io.1,
            &IdentifySettings {
                order: Some(13),
                ..settings()
            }
        ),
        Err(IdentError::OrderTooLarge { .. })
    ));
    // unknown column names list the existing ones
    match ident::identify(&data, &["u1", "nope"], io.1, &settings()) {
        Err(e @ IdentError::UnknownChannel { .. }) => {
            assert!(e.to_string().contains("u1, u2, y1, y2"))
        }
        other => panic!("{other:?}"),
    }
    // VAF of a constant validation channel is undefined: said so.
    let model = ident::identify(&data, io.0, io.1, &settings()).unwrap();
    assert!(matches!(
        ident::validate(&model, &cst),
        Err(IdentError::ConstantChannel { .. })
    ));
}

#[test]
fn identify_validate_on_linear_data_is_accurate() {
    let data = small_dataset(1500);
    let (train, test) = ident::split_dataset(&data, 0.7).unwrap();
    let model = ident::identify(&train, &["u1", "u2"], &["y1", "y2"], &settings()).unwrap();
    let v = ident::validate(&model, &test).unwrap();
    for m in v.one_step.iter().chain(&v.free_run) {
        assert!(m.vaf_pct > 99.0, "{m:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn memberships_sum_to_one(seed in 0u64..1000, eta in 1.1f64..3.0, x in -5.0f64..5.0, y in -5.0f64..5.0) {
        let mut rng = Lcg(seed);
        let pts = DMatrix::from_fn(2, 60, |_, k| (k % 3) as f64 * 2.0 + 0.3 * rng.normal());
        let res = fcm::fuzzy_c_means(&pts, &FcmSettings { clusters: 3, fuzziness: eta, seed, ..Default::default() }).unwrap();
        for k in 0..60 {
            let s: f64 = res.memberships.column(k).sum();
            prop_assert!((s - 1.0).abs() < 1e-12);
        }
        let mut out = [0.0; 3];
        fcm::point_memberships(&res.centres, eta, &[x, y], &mut out);
        prop_assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(out.iter().all(|m| (0.0..=1.0).contains(m)));
    }

    #[test]
    fn markov_parameters_invariant_under_similarity(t in proptest::collection::vec(-2.0f64..2.0, 9)) {
        let sys = known_system();
        let tm = DMatrix::from_row_slice(3, 3, &t) + DMatrix::identity(3, 3) * 3.0;
        if let Some(other) = sys.similarity_transform(&tm) {
            let a = sys.markov_parameters(10);
            let b = other.markov_parameters(10);
            prop_assert!(max_rel_diff(&a, &b) < 1e-9);
        }
    }

    #[test]
    fn model_json_round_trip(seed in 0u64..50, rules in 2usize..4) {
        let data = small_dataset(600);
        let s = IdentifySettings { seed, rules, antecedent: AntecedentSpec { structure: AntecedentStructure::Joint, groups: vec![vec!["y1".into(), "u1".into()]], normalise: true, clustering: Default::default() }, ..settings() };
        let model = ident::identify(&data, &["u1", "u2"], &["y1", "y2"], &s).unwrap();
        let text = model.to_json().unwrap();
        let back = FuzzyModel::from_json(&text).unwrap();
        prop_assert_eq!(&back.settings, &model.settings);
        prop_assert_eq!(back.rules.len(), model.rules.len());
        for (a, b) in back.rules.iter().zip(&model.rules) {
            prop_assert!((&a.state_space.a - &b.state_space.a).norm() <= 1e-12 * b.state_space.a.norm().max(1.0));
        }
        // Row-major nested arrays, readable by anyone.
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let a = &v["rules"][0]["state_space"]["a"];
        prop_assert_eq!(a.as_array().unwrap().len(), 3);
        prop_assert!((a[0][1].as_f64().unwrap() - model.rules[0].state_space.a[(0, 1)]).abs() < 1e-12);
    }
}

#[test]
fn common_basis_realization_reproduces_every_rule() {
    let s1 = known_system();
    let mut s2 = known_system();
    s2.a[(0, 0)] = 0.3;
    s2.a[(2, 2)] = -0.6;
    s2.b[(1, 0)] = -0.8;
    let mk = vec![s1.markov_parameters(20), s2.markov_parameters(20)];
    // The two rules' Hankel matrices side by side have rank ≤ 6: order 6 reproduces both.
    let reals = era::era_common_basis(&mk, 8, 8, 6).unwrap();
    for (r, m) in reals.iter().zip(&mk) {
        let got = r.state_space.markov_parameters(20);
        assert!(max_rel_diff(m, &got) < 1e-8, "{}", max_rel_diff(m, &got));
    }
    // One C for all rules: a common state basis.
    assert_eq!(reals[0].state_space.c, reals[1].state_space.c);
}

#[test]
fn a_prepared_identification_realizes_exactly_what_identify_gives() {
    // `--auto` prepares the antecedent and OKID solve once and realizes many orders, Hankel
    // sizes and blendings from it: each must be the model `identify` builds on its own.
    let data = small_dataset(1500);
    let (io, oo) = (["u1", "u2"], ["y1", "y2"]);
    let first = IdentifySettings {
        rules: 2,
        local_ridge: Some(0.01),
        ..settings()
    };
    let prepared = ident::prepare(&data, &io, &oo, &first, None).unwrap();
    for (order, hankel, simulation, common) in [
        (3, 6, ident::SimulationMode::SharedState, false),
        (2, 8, ident::SimulationMode::ParallelStates, false),
        (4, 10, ident::SimulationMode::SharedState, true),
    ] {
        let s = IdentifySettings {
            order: Some(order),
            alpha: hankel,
            beta: hankel,
            simulation,
            common_basis: common,
            ..first.clone()
        };
        let realized = ident::realize(&prepared, &data, &io, &oo, &s, true).unwrap();
        let direct = ident::identify(&data, &io, &oo, &s).unwrap();
        assert_eq!(realized, direct, "order {order}, alpha=beta {hankel}");
        // Without the training metrics: the same matrices, no metrics.
        let bare = ident::realize(&prepared, &data, &io, &oo, &s, false).unwrap();
        assert_eq!(bare.rules, direct.rules);
        assert!(bare.training.free_run.is_empty());
    }
    // Settings that need another OKID solve are refused, not silently realized.
    for other in [
        IdentifySettings {
            rules: 3,
            ..first.clone()
        },
        IdentifySettings {
            s: 5,
            ..first.clone()
        },
        IdentifySettings {
            local_ridge: None,
            ..first.clone()
        },
    ] {
        assert!(ident::realize(&prepared, &data, &io, &oo, &other, true).is_err());
    }
}

#[test]
fn subspace_methods_prepared_together_realize_what_each_gives_alone() {
    // `--auto` prepares the N4SID, MOESP and CVA candidates of one block-row count together
    // (one OKID solve, one LQ factor): each method's model must be the one `identify` builds
    // on its own, bit for bit.
    use mavid::ident::subspace::SubspaceMethod;
    let data = small_dataset(1500);
    let (io, oo) = (["u1", "u2"], ["y1", "y2"]);
    let linear = |method: ident::Method, order: usize| IdentifySettings {
        rules: 1,
        s: 2,
        alpha: 8,
        beta: 8,
        order: Some(order),
        method,
        antecedent: ident::AntecedentSpec {
            structure: AntecedentStructure::Linear,
            ..Default::default()
        },
        ..settings()
    };
    let mut prepared =
        ident::prepare(&data, &io, &oo, &linear(ident::Method::N4sid, 3), None).unwrap();
    prepared.add_subspace_methods(&[
        SubspaceMethod::Moesp,
        SubspaceMethod::Cva,
        SubspaceMethod::N4sid,
    ]);
    let mut models = Vec::new();
    for method in [
        ident::Method::N4sid,
        ident::Method::Moesp,
        ident::Method::Cva,
    ] {
        for order in [2, 3, 4] {
            let s = linear(method, order);
            let shared = ident::realize(&prepared, &data, &io, &oo, &s, true).unwrap();
            let alone = ident::identify(&data, &io, &oo, &s).unwrap();
            assert_eq!(shared, alone, "{method:?}, order {order}");
            models.push(shared);
        }
    }
    // The methods give different models (the decompositions are not one reused for all).
    assert_ne!(
        models[1].rules[0].state_space,
        models[4].rules[0].state_space
    );
    assert_ne!(
        models[4].rules[0].state_space,
        models[7].rules[0].state_space
    );
}

/// x+ = 0.8 x + 0.5 u + 0.3, y = x: a steady offset of 1.5 that a local model through the
/// origin cannot give. Channels `u` and `y` only (no `1` channel).
fn offset_dataset(n: usize, seed: u64) -> Dataset {
    let mut rng = Lcg(seed);
    let mut v = DMatrix::zeros(n, 2);
    let mut x = 0.0;
    for k in 0..n {
        let u = rng.normal();
        v[(k, 0)] = u;
        v[(k, 1)] = x;
        x = 0.8 * x + 0.5 * u + 0.3;
    }
    let ch = |s: &str| Channel {
        name: s.into(),
        unit: String::new(),
    };
    Dataset {
        sample_time: 0.1,
        start_time: 0.0,
        channels: vec![ch("u"), ch("y")],
        values: v,
        provenance: "offset test".into(),
    }
}

#[test]
fn affine_pseudo_input_gives_the_model_its_offset() {
    let train = offset_dataset(600, 5);
    let check = offset_dataset(400, 6);
    let settings = IdentifySettings {
        s: 2,
        alpha: 4,
        beta: 4,
        order: Some(1),
        antecedent: AntecedentSpec {
            structure: AntecedentStructure::Linear,
            ..Default::default()
        },
        least_squares: okid::LeastSquares::MinimumNorm,
        ..Default::default()
    };
    let with = ident::identify(&train, &["u", ident::AFFINE_INPUT], &["y"], &settings).unwrap();
    let without = ident::identify(&train, &["u"], &["y"], &settings).unwrap();
    let names: Vec<&str> = with.inputs.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["u", "1"]);
    // Validation data without a `1` channel: the pseudo-input is supplied.
    let fit = |m: &FuzzyModel| ident::validate(m, &check).unwrap().free_run[0].fit_pct;
    let (a, b) = (fit(&with), fit(&without));
    println!("free-run fit %: affine {a:.2}, through the origin {b:.2}");
    assert!(a > 90.0, "{a}");
    assert!(b < 50.0, "{b}");
    // Survives the model file.
    let back = FuzzyModel::from_json(&with.to_json().unwrap()).unwrap();
    assert!((fit(&back) - a).abs() < 1e-9);
    // A real channel named `1` is only an input: as an output it is unknown.
    assert!(matches!(
        ident::identify(&train, &["u"], &[ident::AFFINE_INPUT], &settings),
        Err(IdentError::UnknownChannel { .. })
    ));
}

#[test]
fn the_final_linear_model_is_no_worse_on_the_training_data_than_a_fresh_identification() {
    use mavid::ident::auto;
    let data = small_dataset(800);
    let a = auto::AutoSettings {
        rules: vec![1],
        s: vec![4],
        hankel: vec![6],
        orders: vec![2, 3],
        ..Default::default()
    };
    let (_, trials) = auto::auto_identify(&data, &["u1", "u2"], &["y1", "y2"], &a).unwrap();
    let best = trials
        .iter()
        .find(|t| t.refined.is_some() && t.holdout_error_pct.is_some())
        .unwrap();
    let model = auto::finalise(&data, &["u1", "u2"], &["y1", "y2"], &a, best).unwrap();
    // finalise keeps the lower training free-run cost of its warm start and of this.
    let fresh = ident::identify(
        &data,
        &["u1", "u2"],
        &["y1", "y2"],
        &auto::candidate_settings(&a, best),
    )
    .unwrap();
    let cost = auto::training_cost;
    assert!(
        cost(&model) <= cost(&fresh) + 1e-12,
        "{} > {}",
        cost(&model),
        cost(&fresh)
    );
    assert!(cost(&model) < 0.01, "{}", cost(&model));
}

/// `data` with input u1 multiplied by `u_factor` and output y2 by `y_factor` (a change of unit).
fn in_units(data: &Dataset, u_factor: f64, y_factor: f64) -> Dataset {
    let mut d = data.clone();
    d.values.column_mut(0).scale_mut(u_factor);
    d.values.column_mut(3).scale_mut(y_factor);
    d
}

#[test]
fn a_change_of_unit_changes_the_model_only_by_that_unit() {
    // Order 2 of a 3-state system: which states the realization keeps depends on how the
    // channels are weighted. Two sets of units ten decades apart (each spanning more than the
    // scaling limit) must give the same model in their own units, so the same VAF per output,
    // for the OKID/ERA path and every subspace method.
    let data = small_dataset(1500);
    let (train, test) = ident::split_dataset(&data, 0.7).unwrap();
    let methods = [
        ident::Method::Okid,
        ident::Method::N4sid,
        ident::Method::Moesp,
        ident::Method::Cva,
    ];
    for method in methods {
        let s = IdentifySettings {
            order: Some(2),
            antecedent: AntecedentSpec {
                structure: AntecedentStructure::Linear,
                ..Default::default()
            },
            alpha: if method == ident::Method::Okid { 6 } else { 10 },
            method,
            ..settings()
        };
        let vaf = |u_factor: f64, y_factor: f64| -> Vec<f64> {
            let model = ident::identify(
                &in_units(&train, u_factor, y_factor),
                &["u1", "u2"],
                &["y1", "y2"],
                &s,
            )
            .unwrap();
            let v = ident::validate(&model, &in_units(&test, u_factor, y_factor)).unwrap();
            v.free_run.iter().map(|m| m.vaf_pct).collect()
        };
        let (small, large) = (vaf(1e-4, 1e5), vaf(1e4, 1e-5));
        for (a, b) in small.iter().zip(&large) {
            assert!(
                (a - b).abs() < 1e-6,
                "{method:?}: {small:?} against {large:?}"
            );
        }
        // And the large output has not taken the small one's states.
        assert!(small.iter().all(|&v| v > 80.0), "{method:?}: {small:?}");
    }
}
