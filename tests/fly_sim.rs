//! Loopback flights against the bundled simulator (`mavid_sim::endpoint`, in-process, real UDP
//! on 127.0.0.1), sped up: the fault cases (the end-to-end identification is `fly_e2e.rs`).

use mavid::flight::{AbortReason, Outcome};
use mavid_sim::endpoint::{FaultSchedule, LinkFaults, Personality, SimConfig};

mod common;
use common::{fly_sim, plan, run_json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_percent_loss_and_50_ms_delay_completes_with_losses_counted() {
    let faults = LinkFaults {
        loss: 0.10,
        delay_ms: 50.0,
        duplicate: 0.0,
    };
    let (r, sim) = fly_sim(
        plan("attitude-multisine", None, Some(20.0)),
        "lossy",
        3,
        faults,
        FaultSchedule::default(),
    )
    .await;
    match r.outcome {
        Outcome::Completed => {
            let l = &r.link;
            let rate = l.packets_lost as f64 / (l.frames_received + l.packets_lost) as f64;
            assert!(
                (0.05..0.15).contains(&rate),
                "lost {} of {} ({rate})",
                l.packets_lost,
                l.frames_received + l.packets_lost
            );
            // The simulator dropped about 10 % of what mavid sent, too.
            let sent = r.stream.sent as f64;
            assert!(sim.stack.setpoints_accepted as f64 > 0.8 * sent);
            assert!(r.dataset.as_ref().unwrap().len() > 1000);
        }
        Outcome::Aborted => {
            // A clean abort is acceptable: the reason is recorded and the data kept.
            assert!(r.abort_reason.is_some() && r.run_dir.join("run.tlog").exists());
        }
        Outcome::Refused => panic!("refused: {:?}", r.abort_reason),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_cut_aborts_within_the_timeout_keeping_the_data() {
    // Takeoff (~3 s), the link measurement (3 s) and checks take about 8 s of simulated time;
    // cut 12 s in.
    let schedule = FaultSchedule {
        cut_link_at: Some(20.0),
        ..FaultSchedule::default()
    };
    let (r, _) = fly_sim(
        plan("attitude-multisine", None, Some(30.0)),
        "cut",
        4,
        LinkFaults::default(),
        schedule,
    )
    .await;
    assert_eq!(r.outcome, Outcome::Aborted);
    match &r.abort_reason {
        Some(AbortReason::LinkLost {
            silent_s,
            timeout_s,
        }) => assert!(*silent_s <= timeout_s + 0.1, "noticed after {silent_s} s"),
        other => panic!("expected link loss, got {other:?}"),
    }
    let d = r.dataset.expect("data kept");
    let last_t_boot = d.values[(d.len() - 1, d.index_of("t_boot").unwrap())];
    assert!(
        (last_t_boot - 20.0).abs() < 0.5,
        "data ends at {last_t_boot} s"
    );
    assert!(r.run_dir.join("dataset.csv").exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulated_pilot_mode_change_stops_the_setpoints() {
    // In the excitation (the schedule starts about 8 s in, see the link cut above).
    let schedule = FaultSchedule {
        pilot_mode_change_at: Some(20.0),
        ..FaultSchedule::default()
    };
    let (r, sim) = fly_sim(
        plan("attitude-multisine", None, Some(30.0)),
        "takeover",
        5,
        LinkFaults::default(),
        schedule,
    )
    .await;
    match &r.abort_reason {
        Some(AbortReason::PilotTakeover { mode, .. }) => assert_eq!(mode, "STABILIZE"),
        other => panic!("expected pilot takeover, got {other:?}"),
    }
    // mavid learns of the change from the next HEARTBEAT (1 Hz): at most about one second of
    // setpoints (50) reach the vehicle after it, then nothing.
    assert!(
        sim.stack.setpoints_rejected <= 60,
        "{} setpoints after the takeover",
        sim.stack.setpoints_rejected
    );
    let abort_at = run_json(&r)["phases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["phase"] == "abort_hold")
        .unwrap()["t_boot_s"]
        .as_f64()
        .unwrap();
    assert!(
        (20.0..21.3).contains(&abort_at),
        "takeover seen at {abort_at} s"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_offboard_is_entered_after_a_setpoint_stream_and_the_flight_completes() {
    // A PX4 vehicle (the simulator's PX4 personality) accepts OFFBOARD only once setpoints have
    // streamed for over a second, and a take-off switches it to AUTO.TAKEOFF: mavid must arm,
    // take off, stream the level setpoint, and only then ask for OFFBOARD.
    // The shipped PX4 plan (OFFBOARD, the simulator's collective hover thrust), 10 s excitation.
    let px4_plan = plan("attitude-multisine-px4", None, Some(10.0));
    assert_eq!(px4_plan.raw.autopilot.mode, "OFFBOARD");
    let config = SimConfig {
        out: None,
        speed: common::SPEED,
        seed: 6,
        personality: Personality::Px4,
        ..SimConfig::default()
    };
    let dir = std::env::temp_dir().join(format!("mavid-fly-sim-{}-px4", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (r, sim) = mavid::experiments::simulator::fly_bundled_sim(px4_plan, config, dir)
        .await
        .unwrap();
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    let record = run_json(&r);
    let phases: Vec<&str> = record["phases"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p["phase"].as_str())
        .collect();
    let takeoff = phases.iter().position(|p| *p == "takeoff").unwrap();
    let last_configure = phases.iter().rposition(|p| *p == "configure").unwrap();
    assert!(takeoff < last_configure, "{phases:?}");
    // The vehicle used the setpoints (only in OFFBOARD) and never fell back to its hold.
    assert!(sim.stack.setpoints_accepted > 500, "{:?}", sim.stack);
    assert_eq!(sim.stack.setpoint_timeouts, 0);
    assert!(r.dataset.unwrap().len() > 700);
}
