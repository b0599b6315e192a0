//! The plan flown against the bundled simulator over every transport mavid speaks: UDP both
//! ways (`udpout:` to the simulator, `udpin:` with the simulator sending to mavid), TCP client
//! (`tcp:` to the simulator's TCP server, as to SITL's port 5760) and server (`tcpin:`, the
//! simulator connecting), and serial (`serial:/dev/pts/N:2000000` through a pty pair the test
//! opens). Each flight must complete with the dataset of the UDP flight: same columns, same
//! rows, the same response to the same setpoints. Then a serial link throttled to 57,600 baud
//! (a pty behind a relay that passes 5,760 bytes per second each way): rates the link cannot
//! carry are refused with the numbers before anything is armed, and the budgeted rates fly to
//! the end.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use mavid::data::Dataset;
use mavid::flight::{fly, AbortReason, FlightOptions, FlightResult, Outcome};
use mavid::link::{Address, Link, LinkConfig};
use mavid_excitation::Plan;
use mavid_sim::endpoint::{self, SharedStream, SimConfig, SimTransport};
use tokio::sync::watch;

mod common;
#[path = "common/pty.rs"]
mod pty;

/// The flights are timed on the wall clock: one at a time.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Simulator speed of the unthrottled flights.
const SPEED: f64 = common::SPEED;

fn log_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-transport-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The simulator's settings for every flight (seed 1, no noise: the same vehicle each time).
fn sim_config(speed: f64, transport: SimTransport, out: Option<SocketAddr>) -> SimConfig {
    SimConfig {
        out,
        speed,
        seed: 1,
        transport,
        ..SimConfig::default()
    }
}

fn options(plan: Plan, name: &str, speed: f64, address: &Address) -> FlightOptions {
    let mut o = FlightOptions::new(plan);
    o.log_dir = log_dir(name);
    o.time_scale = speed;
    o.set_mode = true;
    o.arm = true;
    o.takeoff_alt_m = Some(mavid_sim::Airframe::default().takeoff_altitude);
    o.vehicle_timeout = Duration::from_secs(10);
    o.capacity_bytes_per_s = address.capacity_bytes_per_s();
    o.connection = address.to_string();
    o
}

/// Fly `plan` over `link` (already open) against `sim`; returns the flight and whether the
/// simulator was ever armed.
async fn fly_with(
    opts: FlightOptions,
    link: Link,
    mut rx: tokio::sync::mpsc::UnboundedReceiver<mavid::link::Received>,
    sim: endpoint::SimHandle,
) -> (FlightResult, bool) {
    let mut snapshots = sim.watch();
    let armed = tokio::spawn(async move {
        let mut ever = false;
        while snapshots.changed().await.is_ok() {
            ever |= snapshots.borrow().armed;
        }
        ever
    });
    let (_tx, stop) = watch::channel(false);
    let r = fly(opts, link.clone(), &mut rx, None, stop).await.unwrap();
    link.close();
    sim.shutdown().await.unwrap();
    (r, armed.await.unwrap())
}

/// The transports of the unthrottled flights.
#[derive(Debug, Clone, Copy)]
enum Kind {
    UdpIn,
    TcpClient,
    TcpServer,
    Serial,
}

/// Start the simulator and open mavid's link for `kind`; fly `plan`.
async fn fly_over(kind: Kind, plan: Plan) -> FlightResult {
    let loopback: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let name = format!("{kind:?}").to_lowercase();
    let (sim, address) = match kind {
        Kind::TcpClient => {
            let t = SimTransport::TcpServer;
            let sim = endpoint::spawn(sim_config(SPEED, t, None)).await.unwrap();
            let a = Address::TcpClient(sim.local_addr());
            (Some(sim), a)
        }
        Kind::UdpIn => (None, Address::UdpIn(loopback)),
        Kind::TcpServer => (None, Address::TcpServer(loopback)),
        Kind::Serial => (None, Address::UdpIn(loopback)), // replaced below
    };
    if let Kind::Serial = kind {
        let pty::Pty {
            master,
            path,
            slave,
        } = pty::open().unwrap();
        let address = Address::Serial {
            device: path,
            // A pty passes bytes as fast as they come; at speed 10 the streams need about 38
            // kB/s, which only the fastest standard rate carries (the budget checks it).
            baud: 2_000_000,
        };
        let transport = SimTransport::Stream {
            stream: SharedStream::new(master),
            baud: None,
        };
        let sim = endpoint::spawn(sim_config(SPEED, transport, None))
            .await
            .unwrap();
        let (link, rx) = Link::open(LinkConfig::new(address.clone())).await.unwrap();
        let opts = options(plan, &name, SPEED, &address);
        let r = fly_with(opts, link, rx, sim).await.0;
        drop(slave);
        return r;
    }
    let (link, rx) = Link::open(LinkConfig::new(address.clone())).await.unwrap();
    let sim = match sim {
        Some(s) => s,
        None => {
            let here = link.local_addr().unwrap();
            let (t, out) = match kind {
                Kind::UdpIn => (SimTransport::Udp, Some(here)),
                _ => (SimTransport::TcpClient(here), None),
            };
            endpoint::spawn(sim_config(SPEED, t, out)).await.unwrap()
        }
    };
    let opts = options(plan, &name, SPEED, &address);
    fly_with(opts, link, rx, sim).await.0
}

/// Largest shift, rows, between two flights' channels that [`rms_difference`] allows for: a
/// setpoint sent a moment before or after a grid instant shifts the held command by a row, and
/// at speed 10 a few wall milliseconds more latency on one transport are several rows (20 ms
/// each) of the vehicle's time.
const MAX_LAG: i64 = 5;

/// RMS of `a − b` for channel `name`, at the best of the lags −MAX_LAG..=MAX_LAG rows.
fn rms_difference(a: &Dataset, b: &Dataset, name: &str) -> f64 {
    let (ia, ib) = (a.index_of(name).unwrap(), b.index_of(name).unwrap());
    let m = MAX_LAG as usize;
    let n = a.len().min(b.len()) - m;
    (-MAX_LAG..=MAX_LAG)
        .map(|lag| {
            let s: f64 = (m..n)
                .map(|k| {
                    let j = (k as i64 + lag) as usize;
                    (a.values[(k, ia)] - b.values[(j, ib)]).powi(2)
                })
                .sum();
            (s / (n - m) as f64).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

fn rms(a: &Dataset, name: &str) -> f64 {
    let i = a.index_of(name).unwrap();
    let s: f64 = (0..a.len()).map(|k| a.values[(k, i)].powi(2)).sum();
    (s / a.len() as f64).sqrt()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_transport_flies_the_plan_with_the_dataset_of_udp() {
    let _one = SERIAL.lock().await;
    let plan = || common::plan("attitude-multisine", None, Some(8.0));
    // udpout: to the simulator, as `mavid fly` does with the bundled simulator.
    let (reference, _) = common::fly_sim(
        plan(),
        "transport-udpout",
        1,
        mavid_sim::endpoint::LinkFaults::default(),
        mavid_sim::endpoint::FaultSchedule::default(),
    )
    .await;
    assert_eq!(
        reference.outcome,
        Outcome::Completed,
        "{:?}",
        reference.abort_reason
    );
    let reference_data = reference.dataset.clone().unwrap();
    for kind in [Kind::UdpIn, Kind::TcpClient, Kind::TcpServer, Kind::Serial] {
        let r = fly_over(kind, plan()).await;
        assert_eq!(
            r.outcome,
            Outcome::Completed,
            "{kind:?}: {:?}",
            r.abort_reason
        );
        let d = r.dataset.clone().unwrap();
        let l = &r.link;
        println!(
            "{} against {}",
            r.run_dir.display(),
            reference.run_dir.display()
        );
        println!(
            "{kind:?}: {} rows, {} frames in, {} lost, {} CRC, {} garbage bytes, budget {:?}",
            d.len(),
            l.frames_received,
            l.packets_lost,
            l.crc_errors,
            l.garbage_bytes,
            r.record
                .end
                .as_ref()
                .and_then(|e| e.link_budget.as_ref())
                .map(|b| b.verdict)
        );
        assert_eq!(
            d.channel_names(),
            reference_data.channel_names(),
            "{kind:?}"
        );
        // The flights are timed on the wall clock: under load their ends differ by a few
        // samples (3 of 751 seen), so the same flight is within 1 % of its rows (at least 2).
        let tolerance = (reference_data.len() as i64 / 100).max(2);
        assert!(
            (d.len() as i64 - reference_data.len() as i64).abs() <= tolerance,
            "{kind:?}: {} rows against {} (tolerance {tolerance})",
            d.len(),
            reference_data.len()
        );
        assert_eq!((l.packets_lost, l.crc_errors), (0, 0), "{kind:?}: {l:?}");
        // The same setpoints (a pure function of vehicle time) and the same response to them:
        // what differs is only when each setpoint landed in the simulator's time.
        // Each setpoint is the schedule at the vehicle time it is sent, so the jitter of the
        // sends shows in the commands (mostly their 3 Hz content, the more the busier the
        // machine); the vehicle's response to them differs less. A transport that lost,
        // reordered or delayed data would differ by about 100 % of the RMS.
        let diffs: Vec<(&str, f64, f64, f64)> = [
            ("roll_cmd", 0.6),
            ("pitch_cmd", 0.6),
            ("roll", 0.3),
            ("pitch", 0.3),
        ]
        .into_iter()
        .map(|(ch, tolerance)| {
            let diff = rms_difference(&d, &reference_data, ch);
            let size = rms(&reference_data, ch);
            println!("  {ch}: rms difference {diff:.5} rad of {size:.4}");
            (ch, diff, size, tolerance)
        })
        .collect();
        for (ch, diff, size, tolerance) in diffs {
            assert!(diff < tolerance * size, "{kind:?} {ch}: {diff} of {size}");
        }
    }
}

/// 57,600 baud, 8N1: bytes per second each way.
const RADIO_BYTES_PER_S: f64 = 5760.0;
/// Simulator speed of the throttled flights: twice real time, so the vehicle's streams need
/// twice their rate in bytes per wall second.
const THROTTLED_SPEED: f64 = 2.0;

/// Fly `plan` over `serial:/dev/pts/N:57600`, the simulator behind a relay that passes 5,760
/// bytes per second each way (the simulator also keeps to that rate and reports RADIO_STATUS,
/// as an autopilot behind a SiK radio). Returns the flight and whether the vehicle was armed.
async fn fly_throttled(plan: Plan, name: &str) -> (FlightResult, bool) {
    let pty::Pty {
        master,
        path,
        slave,
    } = pty::open().unwrap();
    let (sim_end, relay_end) = tokio::io::duplex(1024);
    pty::relay(relay_end, master, Some(RADIO_BYTES_PER_S));
    let transport = SimTransport::Stream {
        stream: SharedStream::new(sim_end),
        baud: Some(57600),
    };
    let sim = endpoint::spawn(sim_config(THROTTLED_SPEED, transport, None))
        .await
        .unwrap();
    let address = Address::Serial {
        device: path,
        baud: 57600,
    };
    let (link, rx) = Link::open(LinkConfig::new(address.clone())).await.unwrap();
    let opts = options(plan, name, THROTTLED_SPEED, &address);
    let r = fly_with(opts, link, rx, sim).await;
    drop(slave);
    r
}

/// An ATTITUDE rate that, with 50 Hz of ATTITUDE_TARGET, is more than 57,600 baud carries.
const OVER_BUDGET_ATTITUDE_HZ: f64 = 100.0;

/// `attitude-prbs`, 8 s of excitation, at `setpoint_hz` with the given telemetry rates.
fn radio_plan(setpoint_hz: f64, attitude_hz: Option<f64>, target_hz: Option<f64>) -> Plan {
    let mut raw = common::plan("attitude-prbs", Some(3), Some(8.0)).raw;
    raw.setpoint_rate_hz = setpoint_hz;
    raw.telemetry.attitude_hz = attitude_hz;
    raw.telemetry.attitude_target_hz = target_hz;
    Plan::from_raw(raw).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_57600_baud_link_refuses_rates_it_cannot_carry_before_arming() {
    let _one = SERIAL.lock().await;
    // 100 Hz ATTITUDE and 50 Hz ATTITUDE_TARGET ask about 6,450 B/s of a 5,760 B/s link (the
    // plain 50 Hz defaults fit the simulator's few streams, at about 80 % of their rates).
    let plan = radio_plan(50.0, Some(OVER_BUDGET_ATTITUDE_HZ), None);
    let (r, armed) = fly_throttled(plan, "radio-refused").await;
    let budget = r.record.end.as_ref().unwrap().link_budget.clone().unwrap();
    println!("{budget:#?}");
    assert_eq!(r.outcome, Outcome::Refused, "{:?}", r.abort_reason);
    let Some(AbortReason::LinkBudget { message }) = &r.abort_reason else {
        panic!("expected a link_budget refusal, got {:?}", r.abort_reason);
    };
    // A stream the plan needs arrives too slowly, and the message has the link's numbers.
    assert!(message.contains("arrives at"), "{message}");
    assert!(message.contains("of 5760 B/s"), "{message}");
    assert!(!armed, "the vehicle was armed before the refusal");
    let phases: Vec<_> = r
        .record
        .end
        .as_ref()
        .unwrap()
        .phases
        .iter()
        .map(|p| p.phase)
        .collect();
    assert!(
        !phases.contains(&mavid::flight::Phase::Configure),
        "{phases:?}"
    );
    assert_eq!(budget.verdict, "refused");
    assert_eq!(budget.capacity_bytes_per_s, Some(RADIO_BYTES_PER_S));
    assert!(budget.downlink_use_pct.unwrap() > 80.0, "{budget:?}");
    // The radio's reports came through the relay and are in run.json.
    assert!(common::run_json(&r)["radio"]["samples"].as_u64().unwrap() >= 1);
    assert!(r.run_dir.join("run.tlog").exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_57600_baud_link_flies_the_budgeted_rates_to_the_end() {
    let _one = SERIAL.lock().await;
    let plan = radio_plan(25.0, Some(25.0), Some(10.0));
    let rows = (plan.total_s() + 1.0) * 25.0;
    let (r, armed) = fly_throttled(plan, "radio-budgeted").await;
    let end = r.record.end.as_ref().unwrap();
    let budget = end.link_budget.clone().unwrap();
    println!("{budget:#?}\n{:?}", r.link);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    assert!(armed);
    assert!(matches!(budget.verdict, "ok" | "warnings"), "{budget:?}");
    assert!(
        budget.achieved.attitude_hz.unwrap() > 0.95 * 25.0,
        "{budget:?}"
    );
    assert!(budget.downlink_use_pct.unwrap() < 80.0, "{budget:?}");
    let j = common::run_json(&r);
    assert_eq!(j["options"]["telemetry_rate_hz"], 25.0);
    assert_eq!(j["options"]["attitude_target_rate_hz"], 10.0);
    let achieved = j["telemetry"]["attitude_rate_hz"].as_f64().unwrap();
    assert!(
        (achieved - 25.0).abs() < 1.5,
        "ATTITUDE at {achieved} Hz over the flight"
    );
    assert!(
        j["radio"]["samples"].as_u64().unwrap() >= 5,
        "{}",
        j["radio"]
    );
    let d = r.dataset.unwrap();
    assert!(
        (d.len() as f64 - rows).abs() <= 3.0,
        "{} rows, {rows} expected",
        d.len()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lossy_link_is_refused_before_arming() {
    let _one = SERIAL.lock().await;
    // 35 % of the datagrams lost each way: more than the plan's max_loss_pct (20 %).
    let faults = mavid_sim::endpoint::LinkFaults {
        loss: 0.35,
        delay_ms: 0.0,
        duplicate: 0.0,
    };
    let (r, sim) = common::fly_sim(
        common::plan("attitude-multisine", None, Some(8.0)),
        "lossy-refused",
        5,
        faults,
        mavid_sim::endpoint::FaultSchedule::default(),
    )
    .await;
    assert_eq!(r.outcome, Outcome::Refused, "{:?}", r.abort_reason);
    let Some(AbortReason::LinkBudget { message }) = &r.abort_reason else {
        panic!("expected a link_budget refusal, got {:?}", r.abort_reason);
    };
    assert!(
        message.contains("of the vehicle's frames were lost"),
        "{message}"
    );
    let budget = r.record.end.as_ref().unwrap().link_budget.clone().unwrap();
    assert!((25.0..45.0).contains(&budget.loss_pct), "{budget:?}");
    // Nothing was armed: no setpoint ever reached the vehicle, and no configure phase ran.
    assert_eq!(sim.stack.setpoints_accepted, 0);
    assert!(!r
        .record
        .end
        .as_ref()
        .unwrap()
        .phases
        .iter()
        .any(|p| p.phase == mavid::flight::Phase::Configure));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_serial_link_at_the_wrong_baud_says_so() {
    use tokio::io::AsyncWriteExt;
    // What a port at the wrong baud rate delivers: bytes, none of them a frame.
    let pty::Pty {
        mut master,
        path,
        slave,
    } = pty::open().unwrap();
    let noise = tokio::spawn(async move {
        for k in 0..300u32 {
            let bytes: Vec<u8> = (0..64).map(|i| (k * 31 + i * 7) as u8 & 0x7F).collect();
            if master.write_all(&bytes).await.is_err() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    let address = Address::Serial {
        device: path,
        baud: 57600,
    };
    let (link, mut rx) = Link::open(LinkConfig::new(address.clone())).await.unwrap();
    let mut o = options(
        common::plan("attitude-prbs", None, Some(4.0)),
        "wrong-baud",
        1.0,
        &address,
    );
    o.vehicle_timeout = Duration::from_secs(2);
    let (_tx, stop) = watch::channel(false);
    let e = fly(o, link.clone(), &mut rx, None, stop).await.unwrap_err();
    link.close();
    noise.abort();
    drop(slave);
    let text = e.to_string();
    assert!(text.contains("no vehicle heard on serial:"), "{text}");
    assert!(text.contains("the baud rate is likely wrong"), "{text}");
    assert!(link.stats().garbage_bytes > 1000, "{:?}", link.stats());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_congested_radio_aborts_on_its_radio_status() {
    let _one = SERIAL.lock().await;
    // Rates over what 57,600 baud carries fill the radio's buffer (RADIO_STATUS txbuf near 0);
    // flown anyway, the plan's min_radio_txbuf_pct stops the excitation at the next report.
    let mut raw = radio_plan(50.0, Some(OVER_BUDGET_ATTITUDE_HZ), None).raw;
    raw.safety.min_radio_txbuf_pct = 30.0;
    // A full buffer drops frames, heartbeats among them: several in a row can trip the
    // heartbeat watch before the excitation starts (where the radio check begins). This test
    // is about the radio's report, so the heartbeat watch is widened to its plan maximum.
    raw.safety.heartbeat_timeout_s = 30.0;
    let plan = Plan::from_raw(raw).unwrap();
    let p = pty::open().unwrap();
    let (sim_end, relay_end) = tokio::io::duplex(1024);
    pty::relay(relay_end, p.master, Some(RADIO_BYTES_PER_S));
    let transport = SimTransport::Stream {
        stream: SharedStream::new(sim_end),
        baud: Some(57600),
    };
    let sim = endpoint::spawn(sim_config(THROTTLED_SPEED, transport, None))
        .await
        .unwrap();
    let address = Address::Serial {
        device: p.path.clone(),
        baud: 57600,
    };
    let (link, rx) = Link::open(LinkConfig::new(address.clone())).await.unwrap();
    let mut opts = options(plan, "radio-congested", THROTTLED_SPEED, &address);
    opts.ignore_link_budget = true;
    let (r, _) = fly_with(opts, link, rx, sim).await;
    drop(p.slave);
    let end = r.record.end.as_ref().unwrap();
    assert_eq!(end.link_budget.as_ref().unwrap().verdict, "overridden");
    assert!(
        end.notes.iter().any(|n| n.contains("--ignore-link-budget")),
        "{:?}",
        end.notes
    );
    match &r.abort_reason {
        Some(AbortReason::RadioCongested {
            txbuf_pct,
            limit_pct,
        }) => assert!(txbuf_pct < limit_pct),
        other => panic!("expected radio_congested, got {other:?}"),
    }
    assert_eq!(r.outcome, Outcome::Aborted);
    assert_eq!(
        common::run_json(&r)["abort_reason"]["kind"],
        "radio_congested"
    );
}
