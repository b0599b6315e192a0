//! Link-level loopback tests: signing, unknown command numbers, stream rates in simulated
//! time, TIMESYNC, speed, and the loss/duplicate/delay faults.

mod common;

use std::collections::HashMap;
use std::time::{Duration, Instant};

use common::*;
use mavid_sim::endpoint::{LinkFaults, Signing, SimConfig};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkReader, Message};
use mavlink::{SigningConfig, SigningData};

const KEY: [u8; 32] = [7u8; 32];

fn request_message(id: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: id,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn signed_frame(key: [u8; 32], seq: u8, msg: &MavMessage) -> Vec<u8> {
    let sd = SigningData::from_config(SigningConfig::new(key, 3, true, false));
    let mut raw = MAVLinkV2MessageRaw::new();
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: seq,
    };
    raw.serialize_message_for_signing(h, msg);
    sd.sign_message(&mut raw);
    raw.raw_bytes().to_vec()
}

/// Raw frames received within `wall` (decoded or not).
async fn raw_frames(g: &mut Gcs, wall: Duration) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut buf = [0u8; 2048];
    let deadline = Instant::now() + wall;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match tokio::time::timeout(left, g.sock.recv_from(&mut buf)).await {
            Ok(Ok((n, _))) => out.push(buf[..n].to_vec()),
            _ => break,
        }
    }
    out
}

fn acks(frames: &[Vec<u8>]) -> Vec<(MavHeader, COMMAND_ACK_DATA)> {
    frames
        .iter()
        .filter_map(|f| {
            let mut r = MavlinkReader::new(&f[..]);
            match r.read_any_message::<MavMessage>() {
                Ok((h, MavMessage::COMMAND_ACK(a))) => Some((h, a)),
                _ => None,
            }
        })
        .collect()
}

#[tokio::test]
async fn signing_accepts_signed_frames_drops_others_and_signs_replies() {
    let cfg = SimConfig {
        signing: Some(Signing {
            key: KEY,
            link_id: 1,
            allow_unsigned: false,
        }),
        ..SimConfig::default()
    };
    let (mut g, h) = Gcs::start(cfg).await;
    // Everything the vehicle sends is signed with the key.
    let frames = raw_frames(&mut g, Duration::from_millis(200)).await;
    assert!(!frames.is_empty());
    let verify = SigningData::from_config(SigningConfig::new(KEY, 0, false, false));
    for f in &frames {
        let mut r = MavlinkReader::new(&f[..]);
        match r.read_any_raw_message::<MavMessage>().unwrap() {
            MAVLinkMessageRaw::V2(m) => assert!(verify.verify_signature(&m), "bad signature"),
            MAVLinkMessageRaw::V1(_) => panic!("MAVLink 1 frame sent"),
        }
    }
    // Unsigned and wrongly signed requests are dropped, a signed one is answered.
    g.send(&request_message(1.0)).await;
    g.send_bytes(&signed_frame([9u8; 32], 1, &request_message(1.0)))
        .await;
    let none = acks(&raw_frames(&mut g, Duration::from_millis(150)).await);
    assert!(
        none.is_empty(),
        "answered an unsigned or wrongly signed command"
    );
    g.send_bytes(&signed_frame(KEY, 2, &request_message(1.0)))
        .await;
    let some = acks(&raw_frames(&mut g, Duration::from_millis(150)).await);
    assert_eq!(some.len(), 1);
    assert_eq!(some[0].1.result, MavResult::MAV_RESULT_ACCEPTED);
    let stats = shutdown(h).await;
    assert_eq!(stats.decode.bad_signature, 2);
}

#[tokio::test]
async fn a_command_number_the_dialect_lacks_gets_unsupported_with_that_number() {
    let (mut g, h) = Gcs::start(SimConfig::default()).await;
    wait_heartbeat(&mut g).await;
    let mut raw = MAVLinkV2MessageRaw::new();
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    raw.serialize_message(MavHeader::default(), &msg);
    let len = usize::from(raw.payload_length());
    let buf = raw.as_mut_slice();
    buf[10 + 28..10 + 30].copy_from_slice(&39_999u16.to_le_bytes());
    let crc = mavlink::calculate_crc(&buf[1..10 + len], MavMessage::extra_crc(76));
    buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    g.send_bytes(raw.raw_bytes()).await;
    let frames = raw_frames(&mut g, Duration::from_millis(200)).await;
    let ack = frames.iter().find_map(|f| {
        let mut r = MavlinkReader::new(&f[..]);
        match r.read_any_raw_message::<MavMessage>() {
            Ok(MAVLinkMessageRaw::V2(m)) if m.message_id() == 77 => Some(m.payload().to_vec()),
            _ => None,
        }
    });
    let ack = ack.expect("no COMMAND_ACK");
    assert_eq!(u16::from_le_bytes([ack[0], ack[1]]), 39_999);
    assert_eq!(ack[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
    shutdown(h).await;
}

/// Count messages by id over `sim_seconds` of vehicle time (by their time_boot_ms).
async fn count_over(g: &mut Gcs, sim_seconds: f64) -> HashMap<u32, Vec<u32>> {
    let mut seen: HashMap<u32, Vec<u32>> = HashMap::new();
    let mut start = None;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        let Some((_, m)) = g.recv(Duration::from_millis(500)).await else {
            break;
        };
        let Some(t) = time_boot_ms(&m) else { continue };
        let s = *start.get_or_insert(t);
        if f64::from(t - s) >= sim_seconds * 1000.0 {
            break;
        }
        seen.entry(m.message_id()).or_default().push(t);
    }
    seen
}

#[tokio::test]
async fn stream_rates_are_in_simulated_time_and_capped_at_250_hz() {
    let (mut g, h) = Gcs::start(SimConfig::default()).await;
    wait_heartbeat(&mut g).await;
    let interval = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
    assert_eq!(
        g.command(interval, p(&[30.0, 1000.0])).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        g.command(interval, p(&[31.0, 10_000.0])).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        g.command(interval, p(&[32.0, -1.0])).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let seen = count_over(&mut g, 2.0).await;
    let n30 = seen.get(&30).map_or(0, Vec::len);
    let n31 = seen.get(&31).map_or(0, Vec::len);
    let n32 = seen.get(&32).map_or(0, Vec::len);
    assert!(
        (475..=525).contains(&n30),
        "ATTITUDE {n30} in 2 s, want 250 Hz"
    );
    assert!(
        (190..=210).contains(&n31),
        "ATTITUDE_QUATERNION {n31} in 2 s, want 100 Hz"
    );
    assert_eq!(n32, 0, "LOCAL_POSITION_NED switched off");
    shutdown(h).await;
}

#[tokio::test]
async fn timestamps_and_timesync_run_in_simulated_time() {
    let (mut g, h) = Gcs::start(SimConfig::default()).await;
    wait_heartbeat(&mut g).await;
    g.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[30.0, 20_000.0]))
        .await;
    g.recv(Duration::from_millis(200)).await;
    let (w0, t0) = (Instant::now(), g.vehicle_time);
    while w0.elapsed() < Duration::from_millis(500) {
        g.recv(Duration::from_millis(100)).await;
    }
    let ratio = (g.vehicle_time - t0) / w0.elapsed().as_secs_f64();
    assert!(
        ratio > 0.5 * SPEED && ratio < 1.2 * SPEED,
        "simulated time ran {ratio:.1}x wall time at --speed {SPEED}"
    );
    g.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 123_456_789,
        target_system: 0,
        target_component: 0,
    }))
    .await;
    let mut reply = None;
    for _ in 0..50 {
        if let Some((_, MavMessage::TIMESYNC(t))) = g.recv(Duration::from_millis(100)).await {
            reply = Some(t);
            break;
        }
    }
    let t = reply.expect("no TIMESYNC reply");
    assert_eq!(t.ts1, 123_456_789);
    let vehicle_s = t.tc1 as f64 * 1e-9;
    assert!(
        (vehicle_s - g.vehicle_time).abs() < 0.5,
        "tc1 {vehicle_s} s vs time_boot_ms {} s",
        g.vehicle_time
    );
    shutdown(h).await;
}

async fn attitude_stamps(
    cfg: SimConfig,
    sim_seconds: f64,
) -> (Vec<u32>, mavid_sim::endpoint::LinkStats) {
    let (mut g, h) = Gcs::start(cfg).await;
    // Commands may be lost: retry until acknowledged.
    for _ in 0..20 {
        let r = g
            .command_to(
                1,
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                p(&[30.0, 20_000.0]),
            )
            .await;
        if r.is_some() {
            break;
        }
    }
    let seen = count_over(&mut g, sim_seconds).await;
    (
        seen.get(&30).cloned().unwrap_or_default(),
        shutdown(h).await,
    )
}

#[tokio::test]
async fn loss_and_duplicate_faults_act_on_datagrams() {
    let lossy = SimConfig {
        faults: LinkFaults {
            loss: 0.5,
            ..LinkFaults::default()
        },
        ..SimConfig::default()
    };
    let (stamps, stats) = attitude_stamps(lossy, 4.0).await;
    // 200 sent at 50 Hz in 4 s; half lost (binomial, 5 sigma ≈ ±35).
    assert!(
        (65..=135).contains(&stamps.len()),
        "{} ATTITUDE through 50 % loss",
        stamps.len()
    );
    assert!(stats.dropped_out > 0);
    let dup = SimConfig {
        faults: LinkFaults {
            duplicate: 1.0,
            ..LinkFaults::default()
        },
        ..SimConfig::default()
    };
    let (stamps, _) = attitude_stamps(dup, 1.0).await;
    let mut counts: HashMap<u32, usize> = HashMap::new();
    for s in &stamps {
        *counts.entry(*s).or_default() += 1;
    }
    assert!(counts.len() > 40);
    assert!(counts.values().all(|&c| c == 2), "every datagram twice");
}

#[tokio::test]
async fn delay_fault_delays_both_directions_in_simulated_time() {
    let cfg = SimConfig {
        faults: LinkFaults {
            delay_ms: 200.0,
            ..LinkFaults::default()
        },
        ..SimConfig::default()
    };
    let (mut g, h) = Gcs::start(cfg).await;
    wait_heartbeat(&mut g).await;
    g.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p(&[30.0, 10_000.0]))
        .await;
    for _ in 0..20 {
        g.recv(Duration::from_millis(50)).await;
    }
    let sent_at = g.vehicle_time;
    let r = g.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, p(&[1.0])).await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let round_trip = g.vehicle_time - sent_at;
    assert!(
        (0.3..=0.6).contains(&round_trip),
        "round trip {round_trip} s of simulated time with 200 ms each way"
    );
    shutdown(h).await;
}

/// A ground station flooding the vehicle cannot stop simulated time.
#[tokio::test]
async fn a_flood_of_datagrams_does_not_stall_the_simulation() {
    let (g, h) = Gcs::start(SimConfig::default()).await;
    let vehicle = g.vehicle;
    let flood = tokio::spawn(async move {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(MavHeader::default(), &request_message(9999.0));
        let start = Instant::now();
        let mut n = 0u64;
        while start.elapsed() < Duration::from_millis(400) {
            let _ = sock.send_to(raw.raw_bytes(), vehicle).await;
            n += 1;
        }
        n
    });
    let t0 = h.snapshot().time;
    let w0 = Instant::now();
    let sent = flood.await.unwrap();
    let advanced = h.snapshot().time - t0;
    let wall = w0.elapsed().as_secs_f64();
    assert!(sent > 1000, "flood of {sent} datagrams");
    assert!(
        advanced > 0.25 * SPEED * wall,
        "simulated {advanced} s in {wall} s of wall time under a flood"
    );
    let stats = shutdown(h).await;
    assert!(stats.received > 1000);
    drop(g);
}
