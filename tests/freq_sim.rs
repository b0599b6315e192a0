//! The measured frequency response of a roll chirp flown against the bundled simulator
//! (excitation/plans/roll-chirp.toml over real UDP) against the simulator's own closed-loop
//! roll response, linearised at hover from its known gains and airframe (sim/src/control.rs,
//! sim/src/dynamics.rs, `Airframe::quad_450`), and an identified linear model's response
//! against both. docs/analyze.md, "Checks".

#[path = "common/mod.rs"]
#[allow(dead_code)] // the helpers other flight tests use (run_json)
mod common;

use mavid::data::Dataset;
use mavid::flight::Outcome;
use mavid::freq::figures::{db, response_figures};
use mavid::freq::response::state_space_response;
use mavid::freq::spectra::MeasuredResponse;
use mavid::freq::Complex64;
use mavid::freq::{analyze, AnalyzeSettings, Estimator};
use mavid::ident::{self, AntecedentStructure, IdentifySettings, StateSpace};
use mavid_excitation::plan::{Axis, AxisExcitation};
use mavid_excitation::Plan;
use mavid_sim::dynamics::GRAVITY;
use mavid_sim::vehicle::{CONTROL_DT, PHYSICS_SUBSTEPS};
use mavid_sim::Airframe;
use nalgebra::{DMatrix, DVector};

/// The continuous-time roll plant at hover, states [w, p, φ, v], input the rate controller's
/// normalised roll output: w the differential motor speed (δω_i = −sy_i·w, first-order lag
/// τ to 0.5·dω/du·du/df·out per motor, the mixer's ½ and the thrust-curve slopes of the
/// simulator and of the controller's linearisation at the hover command), p the roll rate
/// (I_x ṗ = 4·arm·2k_f ω₀·w − D_rot p − k_flap v), φ the roll angle, v the lateral air speed
/// (v̇ = gφ − D_y/m v; blade flapping feeds it back as a rolling moment).
fn roll_plant(af: &Airframe) -> (DMatrix<f64>, DVector<f64>) {
    let t0 = af.mass * GRAVITY / 4.0;
    let frac = t0 / af.motor_max_thrust;
    let (ea, ec) = (af.thrust_expo, af.ctrl_thrust_expo);
    // (1 − e)u + e u² = frac at hover.
    let u0 = (-(1.0 - ea) + ((1.0 - ea).powi(2) + 4.0 * ea * frac).sqrt()) / (2.0 * ea);
    let dw_du = af.motor_max_speed * ((1.0 - ea) + 2.0 * ea * u0) / (2.0 * frac.sqrt());
    let du_df = 1.0 / ((1.0 - ec) + 2.0 * ec * u0);
    let kf = af.motor_max_thrust / af.motor_max_speed.powi(2);
    let w0 = (t0 / kf).sqrt();
    let arm = af.arm_length / std::f64::consts::SQRT_2;
    let torque_per_w = 4.0 * arm * 2.0 * kf * w0;
    let tau = af.motor_time_constant;
    let ix = af.inertia[0];
    let a = DMatrix::from_row_slice(
        4,
        4,
        &[
            -1.0 / tau,
            0.0,
            0.0,
            0.0,
            torque_per_w / ix,
            -af.drag_rotational[0] / ix,
            0.0,
            -af.flapping_moment / ix,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            GRAVITY,
            -af.drag_linear[1] / af.mass,
        ],
    );
    let b = DVector::from_column_slice(&[0.5 * dw_du * du_df / tau, 0.0, 0.0, 0.0]);
    (a, b)
}

/// Exact zero-order-hold discretisation of (a, b) over `dt`.
fn zoh(a: &DMatrix<f64>, b: &DVector<f64>, dt: f64) -> (DMatrix<f64>, DVector<f64>) {
    let n = a.nrows();
    let mut m = DMatrix::zeros(n + 1, n + 1);
    m.view_mut((0, 0), (n, n)).copy_from(a);
    m.view_mut((0, n), (n, 1)).copy_from(b);
    let e = (m * dt).exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, 1)).column(0).into_owned(),
    )
}

/// The closed loop at the controller rate (400 Hz) from the roll setpoint to the roll angle:
/// plant states [w, p, φ, v] and controller states [I, d, e_prev] of `Controller::update`
/// (angle P, rate PID with the filtered D term on the rate error), the output measured at the
/// start of each period as the controller sees it. Then held over `hold` controller periods
/// (the setpoint's zero-order hold at the plan's rate) and sampled every `hold` periods,
/// `offset` periods after each new setpoint (0: as it arrives).
fn closed_loop(af: &Airframe, hold: usize, offset: usize) -> StateSpace {
    let dt = CONTROL_DT;
    let (ap, bp) = zoh(&roll_plant(af).0, &roll_plant(af).1, dt);
    let (kp, ki, kd) = (af.rate_p[0], af.rate_i[0], af.rate_d[0]);
    let rc = 1.0 / (2.0 * std::f64::consts::PI * af.rate_d_filter_hz);
    let alpha = dt / (dt + rc);
    let kang = af.angle_p[0];
    // err = kang (φc − φ) − p as a row over [w, p, φ, v, I, d, e_prev, φc].
    let n = 7;
    let mut err = DVector::zeros(n + 1);
    err[1] = -1.0;
    err[2] = -kang;
    err[n] = kang;
    // d' = d + α((err − e_prev)/dt − d); I' = I + ki err dt; out = kp err + I' + kd d'.
    let mut d_new = err.clone() * (alpha / dt);
    d_new[5] += 1.0 - alpha;
    d_new[6] -= alpha / dt;
    let mut i_new = err.clone() * (ki * dt);
    i_new[4] += 1.0;
    let out = err.clone() * kp + &i_new + &d_new * kd;
    let mut m = DMatrix::zeros(n, n + 1);
    for r in 0..4 {
        for c in 0..4 {
            m[(r, c)] = ap[(r, c)];
        }
        for c in 0..=n {
            m[(r, c)] += bp[r] * out[c];
        }
    }
    for c in 0..=n {
        m[(4, c)] = i_new[c];
        m[(5, c)] = d_new[c];
        m[(6, c)] = err[c];
    }
    let a1 = m.view((0, 0), (n, n)).into_owned();
    let b1 = m.view((0, n), (n, 1)).into_owned();
    // Hold the setpoint over `hold` periods.
    let held = |steps: usize| {
        let mut a = DMatrix::identity(n, n);
        let mut b = DMatrix::zeros(n, 1);
        for _ in 0..steps {
            b = &a1 * b + &b1;
            a = &a1 * a;
        }
        (a, b)
    };
    let (a, b) = held(hold);
    let (a_off, b_off) = held(offset);
    let mut c = DMatrix::zeros(1, n);
    c[(0, 2)] = 1.0;
    StateSpace {
        a,
        b,
        c: &c * a_off,
        d: &c * b_off,
    }
}

/// Gain and phase errors (max |Δ dB|, max |Δ deg|) of `h` against the measurement `m` at `good`.
fn errors(m: &MeasuredResponse, good: &[usize], h: &[Complex64]) -> (f64, f64) {
    good.iter().fold((0.0f64, 0.0f64), |(g, ph), &k| {
        (
            g.max((db(h[k]) - db(m.h[k])).abs()),
            ph.max((h[k] / m.h[k]).arg().to_degrees().abs()),
        )
    })
}

/// The frequency and coherence of the bin of `good` with the largest gain error of `h`.
fn worst_bin(m: &MeasuredResponse, good: &[usize], h: &[Complex64]) -> (f64, f64) {
    let k = good
        .iter()
        .copied()
        .max_by(|&a, &b| {
            let e = |k: usize| (db(h[k]) - db(m.h[k])).abs();
            e(a).total_cmp(&e(b))
        })
        .unwrap();
    (m.freq_hz[k], m.coherence[k])
}

/// What the comparison found.
struct Comparison {
    band: (f64, f64),
    truth: (f64, f64),
    /// Frequency (Hz) and coherence of the bin where the measurement is farthest from `truth`.
    worst: (f64, f64),
    model: (f64, f64),
    bw: f64,
    bw_truth: f64,
    bw_model: f64,
}

/// Analyse roll_cmd → roll of `data`, compare with `truth` over the plan's sweep where
/// γ² ≥ 0.8 (the noise-free simulator is also coherent outside the sweep, on the little the
/// chirp's fades and harmonics put there), and identify a linear model and compare it too.
fn compare(data: &Dataset, swept: (f64, f64), truth: &StateSpace) -> Comparison {
    let (ins, outs) = (vec!["roll_cmd".to_string()], vec!["roll".to_string()]);
    let s = AnalyzeSettings {
        estimator: Estimator::Welch,
        ..AnalyzeSettings::default()
    };
    let id = IdentifySettings {
        rules: 1,
        s: 8,
        alpha: 20,
        beta: 20,
        order: Some(4),
        antecedent: ident::AntecedentSpec {
            structure: AntecedentStructure::Linear,
            ..Default::default()
        },
        refine: Some(Default::default()),
        ..IdentifySettings::default()
    };
    let model = ident::identify(data, &["roll_cmd"], &["roll"], &id).unwrap();
    let a = analyze(data, &ins, &outs, Some(&model), &s).unwrap();
    assert!(a.axes[0].informative, "{:?}", a.axes);
    let p = &a.pairs[0];
    let m = &p.measured;
    let h_true: Vec<Complex64> = state_space_response(truth, data.sample_time, &m.freq_hz)
        .iter()
        .map(|x| x[(0, 0)])
        .collect();
    let good: Vec<usize> = (0..m.freq_hz.len())
        .filter(|&k| m.coherence[k] >= 0.8 && (swept.0..=swept.1).contains(&m.freq_hz[k]))
        .collect();
    assert!(good.len() > 40, "{} coherent points", good.len());
    let upto: Vec<bool> = m.freq_hz.iter().map(|f| *f <= swept.1).collect();
    let o = &p.models[0];
    Comparison {
        band: (m.freq_hz[good[0]], m.freq_hz[good[good.len() - 1]]),
        truth: errors(m, &good, &h_true),
        worst: worst_bin(m, &good, &h_true),
        model: errors(m, &good, &o.h),
        bw: p.figures.bandwidth_hz.unwrap(),
        bw_truth: response_figures(&m.freq_hz, &h_true, &upto)
            .bandwidth_hz
            .unwrap(),
        bw_model: response_figures(&m.freq_hz, &o.h, &upto)
            .bandwidth_hz
            .unwrap(),
    }
}

fn check(c: &Comparison, what: &str) {
    println!(
        "{what}: over {:.2}–{:.2} Hz (γ² ≥ 0.8): measured vs linearised simulator {:.2} dB / {:.1}°, \
         identified model vs measured {:.2} dB / {:.1}°; bandwidth measured {:.3} Hz, simulator {:.3} Hz, model {:.3} Hz",
        c.band.0, c.band.1, c.truth.0, c.truth.1, c.model.0, c.model.1, c.bw, c.bw_truth, c.bw_model
    );
    println!(
        "{what}: largest gain error at {:.2} Hz, coherence {:.3}",
        c.worst.0, c.worst.1
    );
    assert!(
        c.truth.0 < 1.0 && c.truth.1 < 10.0,
        "{what}: measured vs simulator {:?}",
        c.truth
    );
    assert!(
        c.model.0 < 2.0 && c.model.1 < 15.0,
        "{what}: model vs measured {:?}",
        c.model
    );
    assert!(
        (c.bw / c.bw_truth - 1.0).abs() < 0.10,
        "{what}: bandwidth {} vs {}",
        c.bw,
        c.bw_truth
    );
    assert!(
        (c.bw_model / c.bw_truth - 1.0).abs() < 0.10,
        "{what}: model bandwidth {} vs {}",
        c.bw_model,
        c.bw_truth
    );
}

/// The roll axis of the plan and its sweep.
fn roll_axis(plan: &Plan) -> (AxisExcitation, (f64, f64)) {
    let roll = &plan.raw.axes["roll"];
    let ax = plan
        .axes
        .iter()
        .find(|a| a.axis == Axis::Roll)
        .unwrap()
        .clone();
    (ax, (roll.f_start_hz.unwrap(), roll.f_stop_hz.unwrap()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roll_chirp_flown_over_udp_matches_the_simulators_linearised_closed_loop() {
    let plan = common::plan("roll-chirp", None, None);
    let (_, swept) = roll_axis(&plan);
    let rate = plan.raw.setpoint_rate_hz;
    // Flown at 2.5× real time, not the other flight tests' 10×: a millisecond of scheduling
    // delay on a loaded machine is then 2.5 ms of simulated time (an eighth of a setpoint
    // period), not half of one, so what is compared is the closed loop, not the host's timing.
    let (r, _) = common::fly_sim_at(
        plan,
        "freq-chirp",
        3,
        2.5,
        Default::default(),
        Default::default(),
    )
    .await;
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    // The live gauge read at least once per second of the excitation and its verdict is there.
    let q = &r.record.end.as_ref().unwrap().quality;
    assert!(q.updates >= 40, "{} readings in 40 s", q.updates);
    assert!(q.max_interval_s <= 1.0, "{q:?}");
    assert!(
        q.verdicts[0].informative && q.verdicts[0].text.starts_with("roll: coherent from"),
        "{q:?}"
    );
    let data = r.dataset.expect("a dataset");
    let hold = (1.0 / (rate * CONTROL_DT)).round() as usize;
    assert_eq!(PHYSICS_SUBSTEPS, 2);
    // Where within a setpoint's hold the vehicle's clock puts the dataset's grid is not
    // recorded (it is the error of the ground station's vehicle-clock estimate when the
    // setpoint was sent): the truth is the closed loop sampled `offset` controller periods into
    // the hold, the offset (0 to one setpoint period) that fits best.
    let (offset, c) = (0..hold)
        .map(|j| {
            (
                j,
                compare(&data, swept, &closed_loop(&Airframe::quad_450(), hold, j)),
            )
        })
        .min_by(|a, b| a.1.truth.1.total_cmp(&b.1.truth.1))
        .unwrap();
    println!(
        "setpoint-to-grid offset that fits: {:.1} ms",
        1e3 * offset as f64 * CONTROL_DT
    );
    check(&c, "flown over UDP");
    identified_on_roll_alone(&data);
}

/// `fly`'s identification of a one-axis flight (the run's first 70 %, validated on the rest,
/// as `fly` does): roll is identified, and pitch and yaw, whose setpoints the plan held, are
/// the trivial model "attitude = its setpoint" — not an error about a constant input, and not
/// a warning that the mean or zero does as well as that constant.
fn identified_on_roll_alone(data: &Dataset) {
    use mavid::flight::identify::{deviations_from_trim, fly_settings, identify_and_validate};
    let whole = deviations_from_trim(data);
    let k = (whole.len() as f64 * 0.7).round() as usize;
    let part = |r0: usize, len: usize| Dataset {
        values: whole.values.rows(r0, len).into_owned(),
        start_time: whole.start_time + r0 as f64 * whole.sample_time,
        ..whole.clone()
    };
    let (train, validation) = (part(0, k), part(k, whole.len() - k));
    let fm = identify_and_validate(
        &train,
        &validation,
        &fly_settings(0),
        ident::initial::InitialState::Estimate,
    )
    .expect("a one-axis flight is identified");
    let r = &fm.identified;
    for held in ["pitch", "yaw"] {
        assert!(
            r.trivial_by_constant_setpoint(held),
            "{held}: {:?}",
            r.data_warnings
        );
    }
    assert!(!r.trivial_by_constant_setpoint("roll"));
    // The held axes are their (constant) setpoints: no verdict that a constant baseline does
    // as well as that.
    let warnings = &r.baselines.warnings;
    assert!(
        !warnings
            .iter()
            .any(|w| w.starts_with("on pitch") || w.starts_with("on yaw")),
        "{warnings:?}"
    );
    let vaf = r.held_out.as_ref().unwrap().free_run_vaf_pct();
    println!("one-axis flight: held-out free-run VAF {vaf:?} %");
    assert!(vaf[0] > 90.0, "roll VAF {} %", vaf[0]);
}
