//! The end-to-end check: fly a 3-axis multisine against the bundled simulator (in-process, real
//! UDP on 127.0.0.1, speed 10), identify, and validate on a separate PRBS flight (another
//! simulator seed and plan seed). In its own test binary so that it does not share the two
//! cores with the fault flights of `fly_sim.rs` (the flights are timed in wall time).

use mavid::flight::identify::{fly_settings, identify_and_validate};
use mavid::flight::Outcome;
use mavid::ident::initial::InitialState;
use mavid_sim::endpoint::{FaultSchedule, LinkFaults};

mod common;
use common::{fly_sim, plan, run_json, SPEED};

/// The two tests fly one after the other: the flights are timed on the wall clock and two pairs
/// at once would share the two cores.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Fly the training and the validation flight, check both, identify and validate; returns the
/// held-out free-run VAF (roll, pitch, yaw) %. `training` is `attitude-multisine` (simulator
/// seed 1) or `attitude-prbs` (plan seed 101, simulator seed 3).
async fn train_and_validate(training: &str) -> Vec<f64> {
    let (plan_seed, sim_seed) = if training == "attitude-prbs" {
        (Some(101), 3)
    } else {
        (None, 1)
    };
    let (train, _) = fly_sim(
        plan(training, plan_seed, None),
        &format!("train-{training}"),
        sim_seed,
        LinkFaults::default(),
        FaultSchedule::default(),
    )
    .await;
    let (val, _) = fly_sim(
        plan("attitude-prbs", Some(8), None),
        &format!("validate-{training}"),
        2,
        LinkFaults::default(),
        FaultSchedule::default(),
    )
    .await;
    assert_eq!(
        train.outcome,
        Outcome::Completed,
        "{:?}",
        train.abort_reason
    );
    assert_eq!(val.outcome, Outcome::Completed, "{:?}", val.abort_reason);
    assert_eq!(train.link.packets_lost, 0);
    let measured = run_json(&train)["clock"]["measured_scale"]
        .as_f64()
        .unwrap();
    assert!(
        (measured - SPEED).abs() < 0.5,
        "simulator ran at {measured}×"
    );
    let vr = run_json(&train)["stream"]["vehicle_rate_hz"]
        .as_f64()
        .unwrap();
    assert!(
        (vr - 50.0).abs() < 2.5,
        "setpoints at {vr} Hz of vehicle time"
    );
    let fm = identify_and_validate(
        train.dataset.as_ref().unwrap(),
        val.dataset.as_ref().unwrap(),
        &fly_settings(1),
        InitialState::Estimate,
    )
    .unwrap();
    let held = fm.identified.held_out.as_ref().unwrap();
    println!(
        "held-out free-run VAF (roll, pitch, yaw) = {:?} %, one-step {:?} %",
        held.free_run_vaf_pct(),
        held.one_step_vaf_pct()
    );
    assert!(fm
        .identified
        .model
        .to_json()
        .unwrap()
        .contains("schema_version"));
    assert_eq!(held.free_run_vaf_pct().len(), 3, "free run diverged");
    held.free_run_vaf_pct()
}

// The end-to-end figure: held-out free-run VAF ≥ 90 % roll/pitch, ≥ 95 % yaw. With a fixed
// structure (s = 10, α = β = 20, n = 6) about one pair of flights in four missed it and one
// diverged (79.3 / −14.0 / −971.8 %); with the structure chosen by free-run error on the end of
// the training flight (flight::identify) four pairs in a row gave 94.6–95.3 % roll/pitch and
// 97.6–98.5 % yaw. The flights are scheduled on the wall clock at --speed 10, so jitter still
// changes each pair: the test flies up to three pairs and passes on the first that meets the
// figure, printing every attempt.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn identified_on_a_multisine_flight_validated_on_a_prbs_flight() {
    // MAVID_E2E_PAIRS=N flies N pairs whatever the result (to measure the spread).
    let measure: Option<usize> = std::env::var("MAVID_E2E_PAIRS")
        .ok()
        .and_then(|v| v.parse().ok());
    let _one_at_a_time = SERIAL.lock().await;
    let mut attempts = Vec::new();
    for attempt in 1..=measure.unwrap_or(3) {
        let f = train_and_validate("attitude-multisine").await;
        println!("attempt {attempt}: free-run VAF {f:?}");
        let ok = f[0] >= 90.0 && f[1] >= 90.0 && f[2] >= 95.0;
        attempts.push(f);
        if ok && measure.is_none() {
            return;
        }
    }
    if measure.is_some()
        && attempts
            .iter()
            .any(|f| f[0] >= 90.0 && f[1] >= 90.0 && f[2] >= 95.0)
    {
        return;
    }
    panic!("no pair of flights reached 90 % roll/pitch and 95 % yaw: {attempts:?}");
}

// The model-quality figure in the simulator: trained on a PRBS flight and validated on another
// (other plan and simulator seeds), the held-out free-run VAF is >= 95 % roll/pitch and >= 99 %
// yaw. Six pairs measured by `mavid bench quality` gave 98.6-99.3 / 98.6-99.3 / 99.44-99.72 with
// the 3-rule model on the yaw tracking error (a linear model stops near 95 / 95 / 99.6). Up to
// three pairs, as above, because the flights are timed on the wall clock.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn identified_on_a_prbs_flight_meets_the_model_quality_figure_on_another_prbs_flight() {
    let _one_at_a_time = SERIAL.lock().await;
    let mut attempts = Vec::new();
    for attempt in 1..=3 {
        let f = train_and_validate("attitude-prbs").await;
        println!("attempt {attempt}: free-run VAF {f:?}");
        let ok = f[0] >= 95.0 && f[1] >= 95.0 && f[2] >= 99.0;
        attempts.push(f);
        if ok {
            return;
        }
    }
    panic!("no pair of PRBS flights reached 95 % roll/pitch and 99 % yaw: {attempts:?}");
}
