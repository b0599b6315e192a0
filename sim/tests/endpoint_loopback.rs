//! Loopback tests of the MAVLink endpoint: a ground station made of a real UDP socket and the
//! `mavlink` crate talks to the simulator over 127.0.0.1, sped up.

mod common;

use std::time::{Duration, Instant};

use common::*;
use mavid_sim::endpoint::{self, FaultSchedule, Personality, SimConfig};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MAVLinkV2MessageRaw, MavHeader};

#[tokio::test]
async fn ardupilot_guided_nogps_flow_follows_roll_and_times_out_level() {
    let (mut g, h) = Gcs::start(SimConfig::default()).await;
    let hb = wait_heartbeat(&mut g).await;
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(hb.custom_mode, 0, "starts in STABILIZE");
    assert!(!hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // SET_ATTITUDE_TARGET before GUIDED is ignored.
    g.send(&Gcs::attitude_target(0.3, 0.0, 0.0, 0.5)).await;
    let r = g
        .command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[30.0, 20_000.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let r = g
        .command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[83.0, 20_000.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let r = g
        .command(MavCmd::MAV_CMD_DO_SET_MODE, p(&[1.0, 20.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let r = g
        .command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[1.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    // Auto take-off to 2 m, then hold.
    let level = Gcs::attitude_target(0.0, 0.0, 0.0, 0.5);
    g.stream(&level, 3.0).await;
    let snap = h.snapshot();
    assert!(snap.armed);
    assert!(
        (snap.position[2] + 2.0).abs() < 0.3,
        "hover altitude after take-off: z = {}",
        snap.position[2]
    );
    // Roll step of 15 degrees.
    let roll = 15f64.to_radians();
    let a = g
        .stream(&Gcs::attitude_target(roll, 0.0, 0.0, 0.5), 1.5)
        .await
        .expect("ATTITUDE");
    assert!(
        (f64::from(a.roll) - roll).abs() < 2f64.to_radians(),
        "roll {} deg should follow 15 deg",
        f64::from(a.roll).to_degrees()
    );
    // Disarm in flight is refused.
    let r = g
        .command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[0.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_FAILED);
    // Stop streaming: GUID_TIMEOUT (3 s) levels the vehicle.
    let mid = g.idle(2.0).await.expect("ATTITUDE");
    assert!(
        f64::from(mid.roll) > 10f64.to_radians(),
        "still holding the setpoint before timeout"
    );
    let after = g.idle(2.5).await.expect("ATTITUDE");
    assert!(
        f64::from(after.roll).abs() < 2f64.to_radians(),
        "levelled after GUID_TIMEOUT, roll {} deg",
        f64::from(after.roll).to_degrees()
    );
    let stats = shutdown(h).await;
    assert_eq!(stats.stack.setpoint_timeouts, 1);
    assert!(
        stats.stack.setpoints_rejected >= 1,
        "setpoint before GUIDED ignored"
    );
    assert!(stats.stack.setpoints_accepted > 50);
}

#[tokio::test]
async fn bad_input_gets_real_autopilot_answers_and_never_crashes() {
    let (mut g, h) = Gcs::start(SimConfig::default()).await;
    wait_heartbeat(&mut g).await;
    // Unknown command → UNSUPPORTED.
    let r = g
        .command(MavCmd::MAV_CMD_DO_SET_SERVO, p(&[1.0, 1500.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_UNSUPPORTED);
    // Interval for a message the vehicle cannot stream → DENIED.
    let r = g
        .command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[9999.0, 1000.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    // Unknown ArduCopter mode → FAILED.
    let r = g
        .command(MavCmd::MAV_CMD_DO_SET_MODE, p(&[1.0, 77.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_FAILED);
    // Command for another system → no answer at all.
    let r = g
        .command_to(7, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[1.0]))
        .await;
    assert_eq!(r, None);
    // Garbage, truncated and corrupted frames.
    g.send_bytes(&[0xFD, 0x09, 0, 0, 0, 255, 190]).await;
    g.send_bytes(b"hello, not mavlink").await;
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(
        MavHeader::default(),
        &Gcs::attitude_target(0.0, 0.0, 0.0, 0.5),
    );
    let mut bad = raw.raw_bytes().to_vec();
    let n = bad.len();
    bad[n - 1] ^= 0xFF;
    g.send_bytes(&bad).await;
    // Non-unit quaternion in GUIDED_NOGPS is ignored.
    let r = g
        .command(MavCmd::MAV_CMD_DO_SET_MODE, p(&[1.0, 20.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    if let MavMessage::SET_ATTITUDE_TARGET(mut sp) = Gcs::attitude_target(0.0, 0.0, 0.0, 0.5) {
        sp.q = [0.9, 0.1, 0.0, 0.0];
        g.send(&MavMessage::SET_ATTITUDE_TARGET(sp)).await;
    }
    // Still alive and answering.
    let r = g.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, p(&[1.0])).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let stats = shutdown(h).await;
    assert!(stats.decode.malformed >= 3, "{:?}", stats.decode);
    assert_eq!(stats.stack.foreign_target, 1);
    assert_eq!(stats.stack.setpoints_rejected, 1);
    assert_eq!(stats.stack.setpoints_accepted, 0);
}

#[tokio::test]
async fn px4_offboard_needs_a_stream_and_falls_back_to_hold() {
    let cfg = SimConfig {
        personality: Personality::Px4,
        ..SimConfig::default()
    };
    let (mut g, h) = Gcs::start(cfg).await;
    let hb = wait_heartbeat(&mut g).await;
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    let offboard = p(&[1.0, 6.0]);
    let r = g.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard).await;
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    let r = g
        .command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[30.0, 20_000.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    // Take off in hold, then stream hover thrust and switch to OFFBOARD.
    let r = g
        .command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[1.0]))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let r = g
        .command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            p(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.5]),
        )
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.idle(3.0).await;
    let hover = mavid_sim::Airframe::default().hover_thrust_setpoint() as f32;
    g.stream(&Gcs::attitude_target(0.0, 0.0, 0.0, hover), 1.5)
        .await;
    let r = g.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let pitch = -10f64.to_radians();
    let a = g
        .stream(&Gcs::attitude_target(0.0, pitch, 0.0, hover + 0.01), 1.5)
        .await
        .unwrap();
    assert!(
        (f64::from(a.pitch) - pitch).abs() < 2f64.to_radians(),
        "pitch {} deg should follow -10 deg",
        f64::from(a.pitch).to_degrees()
    );
    assert_eq!(h.snapshot().custom_mode, 6 << 16);
    // Stream loss: hold (AUTO.LOITER) within COM_OF_LOSS_T, level.
    let a = g.idle(2.5).await.unwrap();
    assert_eq!(h.snapshot().custom_mode, (4 << 16) | (3 << 24));
    assert!(f64::from(a.pitch).abs() < 2f64.to_radians());
    shutdown(h).await;
}

#[tokio::test]
async fn pilot_mode_change_and_link_cut_happen_at_their_sim_times() {
    let cfg = SimConfig {
        schedule: FaultSchedule {
            pilot_mode_change_at: Some(5.0),
            cut_link_at: Some(7.0),
            cut_link_for: None,
        },
        ..SimConfig::default()
    };
    let (mut g, h) = Gcs::start(cfg).await;
    wait_heartbeat(&mut g).await;
    g.command(MavCmd::MAV_CMD_DO_SET_MODE, p(&[1.0, 20.0]))
        .await;
    g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[1.0]))
        .await;
    let mut last_mode = None;
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut last_time = 0.0;
    while Instant::now() < deadline {
        match g.recv(Duration::from_millis(300)).await {
            Some((_, MavMessage::HEARTBEAT(hb))) => {
                last_mode = Some((g.vehicle_time, hb.custom_mode))
            }
            Some(_) => last_time = g.vehicle_time,
            None => break,
        }
    }
    let (t, mode) = last_mode.unwrap();
    assert_eq!(
        mode, 0,
        "pilot switched to STABILIZE (last heartbeat at {t} s)"
    );
    assert!(
        last_time <= 7.05,
        "nothing sent after the cut at 7 s, last at {last_time}"
    );
    let stats = shutdown(h).await;
    assert!(stats.dropped_out > 0);
}

/// A ground station that sends first (`udpout:` style) to a simulator with no `out`
/// address; take-off by NAV_TAKEOFF right after arming; dropping the handle stops it.
#[tokio::test]
async fn reply_only_simulator_takes_off_to_the_commanded_altitude() {
    let sim = endpoint::spawn(SimConfig {
        out: None,
        speed: SPEED,
        ..SimConfig::default()
    })
    .await
    .unwrap();
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut g = Gcs {
        sock,
        vehicle: sim.local_addr(),
        seq: 0,
        vehicle_time: 0.0,
    };
    // Nothing arrives before we speak.
    assert!(g.recv(Duration::from_millis(150)).await.is_none());
    g.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    }))
    .await;
    wait_heartbeat(&mut g).await;
    assert_eq!(
        g.command(MavCmd::MAV_CMD_DO_SET_MODE, p(&[1.0, 20.0]))
            .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p(&[1.0]))
            .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let r = g
        .command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            p(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]),
        )
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    g.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[32.0, 50_000.0]))
        .await;
    g.idle(5.0).await;
    let z = sim.snapshot().position[2];
    assert!((z + 3.0).abs() < 0.25, "z = {z} after take-off to 3 m");
    drop(sim);
    tokio::time::sleep(Duration::from_millis(50)).await;
    while g.recv(Duration::from_millis(20)).await.is_some() {}
    assert!(
        g.recv(Duration::from_millis(200)).await.is_none(),
        "still sending after drop"
    );
}
