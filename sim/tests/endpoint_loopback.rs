//! Loopback tests of the MAVLink endpoint: a ground station made of a real UDP socket and the
//! `mavlink` crate talks to the simulator over 127.0.0.1, sped up.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use mavid_sim::endpoint::{self, FaultSchedule, LinkStats, Personality, SimConfig, SimHandle};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkReader};
use tokio::net::UdpSocket;

const SPEED: f64 = 20.0;

struct Gcs {
    sock: UdpSocket,
    vehicle: SocketAddr,
    seq: u8,
    /// Simulated time of the last message seen from the vehicle, s.
    vehicle_time: f64,
}

impl Gcs {
    async fn start(cfg: SimConfig) -> (Gcs, SimHandle) {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let cfg = SimConfig {
            out: Some(sock.local_addr().unwrap()),
            speed: SPEED,
            ..cfg
        };
        let handle = endpoint::spawn(cfg).await.unwrap();
        let gcs = Gcs {
            sock,
            vehicle: handle.local_addr(),
            seq: 0,
            vehicle_time: 0.0,
        };
        (gcs, handle)
    }

    async fn send(&mut self, msg: &MavMessage) {
        let mut raw = MAVLinkV2MessageRaw::new();
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        raw.serialize_message(h, msg);
        self.sock
            .send_to(raw.raw_bytes(), self.vehicle)
            .await
            .unwrap();
    }

    async fn send_bytes(&mut self, bytes: &[u8]) {
        self.sock.send_to(bytes, self.vehicle).await.unwrap();
    }

    /// Next message from the vehicle within `timeout` of wall time.
    async fn recv(&mut self, timeout: Duration) -> Option<(MavHeader, MavMessage)> {
        let mut buf = [0u8; 2048];
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let (n, _) = tokio::time::timeout(left, self.sock.recv_from(&mut buf))
                .await
                .ok()?
                .ok()?;
            let mut r = MavlinkReader::new(&buf[..n]);
            if let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                if let Some(t) = time_boot_ms(&m) {
                    self.vehicle_time = f64::from(t) / 1000.0;
                }
                return Some((h, m));
            }
        }
    }

    async fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        self.command_to(1, cmd, p).await.expect("no COMMAND_ACK")
    }

    async fn command_to(&mut self, target: u8, cmd: MavCmd, p: [f32; 7]) -> Option<MavResult> {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: target,
            target_component: 1,
            confirmation: 0,
        }))
        .await;
        let deadline = Instant::now() + Duration::from_millis(500);
        while Instant::now() < deadline {
            if let Some((_, MavMessage::COMMAND_ACK(a))) =
                self.recv(Duration::from_millis(100)).await
            {
                if a.command == cmd {
                    return Some(a.result);
                }
            }
        }
        None
    }

    fn attitude_target(roll: f64, pitch: f64, yaw: f64, thrust: f32) -> MavMessage {
        let q = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw).into_inner();
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
            thrust_body: [0.0; 3],
        })
    }

    /// Stream a setpoint at 20 Hz (simulated) for `seconds` of simulated time; returns the
    /// last ATTITUDE seen.
    async fn stream(&mut self, sp: &MavMessage, seconds: f64) -> Option<ATTITUDE_DATA> {
        let end = self.vehicle_time + seconds;
        let period = Duration::from_secs_f64(0.05 / SPEED);
        let mut last = None;
        let mut next_send = Instant::now();
        while self.vehicle_time < end {
            if Instant::now() >= next_send {
                self.send(sp).await;
                next_send += period;
            }
            if let Some((_, MavMessage::ATTITUDE(a))) = self.recv(period).await {
                last = Some(a);
            }
        }
        last
    }

    /// Wait (without setpoints) for `seconds` of simulated time; returns the last ATTITUDE.
    async fn idle(&mut self, seconds: f64) -> Option<ATTITUDE_DATA> {
        let end = self.vehicle_time + seconds;
        let mut last = None;
        while self.vehicle_time < end {
            match self.recv(Duration::from_secs(2)).await {
                Some((_, MavMessage::ATTITUDE(a))) => last = Some(a),
                Some(_) => {}
                None => break,
            }
        }
        last
    }
}

fn time_boot_ms(m: &MavMessage) -> Option<u32> {
    match m {
        MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
        MavMessage::LOCAL_POSITION_NED(a) => Some(a.time_boot_ms),
        MavMessage::SYSTEM_TIME(a) => Some(a.time_boot_ms),
        MavMessage::ATTITUDE_TARGET(a) => Some(a.time_boot_ms),
        _ => None,
    }
}

async fn wait_heartbeat(g: &mut Gcs) -> HEARTBEAT_DATA {
    for _ in 0..200 {
        if let Some((h, MavMessage::HEARTBEAT(hb))) = g.recv(Duration::from_secs(2)).await {
            assert_eq!(h.system_id, 1);
            assert_eq!(h.component_id, 1);
            return hb;
        }
    }
    panic!("no heartbeat");
}

async fn shutdown(h: SimHandle) -> LinkStats {
    h.shutdown().await.unwrap()
}

const P: [f32; 7] = [0.0; 7];

fn p(a: &[f32]) -> [f32; 7] {
    let mut x = P;
    x[..a.len()].copy_from_slice(a);
    x
}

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
    let hover = mavid_sim::Airframe::default().hover_thrust_fraction() as f32;
    g.stream(&Gcs::attitude_target(0.0, 0.0, 0.0, hover), 1.5)
        .await;
    let r = g.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let pitch = -10f64.to_radians();
    let a = g
        .stream(&Gcs::attitude_target(0.0, pitch, 0.0, hover + 0.03), 1.5)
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
