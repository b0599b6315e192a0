//! Shared ground-station helper for the loopback tests: a real UDP socket and the `mavlink`
//! crate, nothing mocked.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use mavid_sim::endpoint::{self, LinkStats, SimConfig, SimHandle};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkReader};
use tokio::net::UdpSocket;

pub const SPEED: f64 = 20.0;

pub struct Gcs {
    pub sock: UdpSocket,
    pub vehicle: SocketAddr,
    pub seq: u8,
    /// Simulated time of the last message seen from the vehicle, s.
    pub vehicle_time: f64,
}

impl Gcs {
    pub async fn start(cfg: SimConfig) -> (Gcs, SimHandle) {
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

    pub async fn send(&mut self, msg: &MavMessage) {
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

    pub async fn send_bytes(&mut self, bytes: &[u8]) {
        self.sock.send_to(bytes, self.vehicle).await.unwrap();
    }

    /// Next message from the vehicle within `timeout` of wall time.
    pub async fn recv(&mut self, timeout: Duration) -> Option<(MavHeader, MavMessage)> {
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

    pub async fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        self.command_to(1, cmd, p).await.expect("no COMMAND_ACK")
    }

    pub async fn command_to(&mut self, target: u8, cmd: MavCmd, p: [f32; 7]) -> Option<MavResult> {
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

    pub fn attitude_target(roll: f64, pitch: f64, yaw: f64, thrust: f32) -> MavMessage {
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
    pub async fn stream(&mut self, sp: &MavMessage, seconds: f64) -> Option<ATTITUDE_DATA> {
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
    pub async fn idle(&mut self, seconds: f64) -> Option<ATTITUDE_DATA> {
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

pub fn time_boot_ms(m: &MavMessage) -> Option<u32> {
    match m {
        MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
        MavMessage::ATTITUDE_QUATERNION(a) => Some(a.time_boot_ms),
        MavMessage::LOCAL_POSITION_NED(a) => Some(a.time_boot_ms),
        MavMessage::SYSTEM_TIME(a) => Some(a.time_boot_ms),
        MavMessage::ATTITUDE_TARGET(a) => Some(a.time_boot_ms),
        _ => None,
    }
}

pub async fn wait_heartbeat(g: &mut Gcs) -> HEARTBEAT_DATA {
    for _ in 0..200 {
        if let Some((h, MavMessage::HEARTBEAT(hb))) = g.recv(Duration::from_secs(2)).await {
            assert_eq!(h.system_id, 1);
            assert_eq!(h.component_id, 1);
            return hb;
        }
    }
    panic!("no heartbeat");
}

pub async fn shutdown(h: SimHandle) -> LinkStats {
    h.shutdown().await.unwrap()
}

pub const P: [f32; 7] = [0.0; 7];

pub fn p(a: &[f32]) -> [f32; 7] {
    let mut x = P;
    x[..a.len()].copy_from_slice(a);
    x
}
