//! Loopback flights against an independent MAVLink vehicle written with pymavlink
//! (`scripts/checks/fly_pymavlink_vehicle.py`), over real UDP sockets on 127.0.0.1, a TCP
//! connection (pymavlink's `tcpin:` server, mavid's `tcp:` client, as with SITL's port 5760)
//! and a serial link (two pty pairs the test opens, relayed into each other: pymavlink's
//! pyserial on one slave, mavid's `serial:` on the other).
//!
//! Needs a Python with pymavlink: `MAVID_PYTHON`, else `.venv/bin/python`, else
//! `/tmp/pv/bin/python`. Each test skips when none is found (`common/skip.rs`: logged to
//! `MAVID_SKIP_LOG`, a failure under `MAVID_REQUIRE_ALL=1`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavid::flight::{fly, AbortReason, FlightOptions, Outcome};
use mavid::link::{Address, Link, LinkConfig, SigningKey};
use mavid_excitation::Plan;
use tokio::sync::watch;

#[path = "common/pty.rs"]
mod pty;
#[path = "common/skip.rs"]
mod skip;

const SPEED: f64 = 5.0;

fn python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let candidates = [
        std::env::var_os("MAVID_PYTHON").map(PathBuf::from),
        Some(root.join(".venv/bin/python")),
        Some(PathBuf::from("/tmp/pv/bin/python")),
    ];
    candidates.into_iter().flatten().find(|p| {
        Command::new(p)
            .args(["-c", "import pymavlink"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    })
}

fn plan(excite_s: f64) -> Plan {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/excitation/plans/attitude-multisine.toml"
    );
    let mut raw: mavid_excitation::plan::RawPlan =
        toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    raw.excite_s = excite_s;
    for axis in raw.axes.values_mut() {
        axis.period_s = Some(excite_s);
        axis.ramp_s = Some((excite_s / 4.0).min(1.0));
    }
    raw.settle_before_s = 2.0;
    raw.settle_after_s = 2.0;
    Plan::from_raw(raw).unwrap()
}

fn log_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-fly-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn vehicle(py: &Path, port: u16, extra: &[&str], duration_s: f64) -> Child {
    vehicle_at(py, &format!("udpout:127.0.0.1:{port}"), extra, duration_s)
}

/// The pymavlink vehicle on any pymavlink address (`tcpin:…`, a serial device).
fn vehicle_at(py: &Path, connect: &str, extra: &[&str], duration_s: f64) -> Child {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scripts/checks/fly_pymavlink_vehicle.py"
    );
    Command::new(py)
        .arg(script)
        .args(["--connect", connect])
        .args([
            "--speed",
            &SPEED.to_string(),
            "--duration",
            &duration_s.to_string(),
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the pymavlink vehicle")
}

fn vehicle_report(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim().lines().last().unwrap_or("{}")).unwrap_or_default()
}

struct Setup {
    link: Link,
    rx: tokio::sync::mpsc::UnboundedReceiver<mavid::link::Received>,
    port: u16,
}

async fn open(signing: Option<SigningKey>) -> Setup {
    let mut cfg = LinkConfig::new(Address::UdpIn("127.0.0.1:0".parse().unwrap()));
    cfg.signing = signing;
    let (link, rx) = Link::open(cfg).await.unwrap();
    let port = link.local_addr().unwrap().port();
    Setup { link, rx, port }
}

fn options(plan: Plan, name: &str) -> FlightOptions {
    let mut o = FlightOptions::new(plan);
    o.log_dir = log_dir(name);
    o.time_scale = SPEED;
    o.vehicle_timeout = Duration::from_secs(5);
    o.connection = "pymavlink vehicle".into();
    o
}

/// The Python with pymavlink, or return from the test `$test` after recording its skip.
macro_rules! need_python {
    ($test:literal) => {
        match python() {
            Some(p) => p,
            None => {
                skip::skip(
                    concat!("fly_pymavlink/", $test),
                    "no Python with pymavlink (set MAVID_PYTHON or run scripts/setup-python)",
                );
                return;
            }
        }
    };
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn completes_records_and_tracks_the_commands() {
    let py = need_python!("completes_records_and_tracks_the_commands");
    let mut s = open(None).await;
    let child = vehicle(&py, s.port, &[], 20.0);
    let (_tx, stop) = watch::channel(false);
    let r = fly(
        options(plan(8.0), "complete"),
        s.link.clone(),
        &mut s.rx,
        None,
        stop,
    )
    .await
    .unwrap();
    s.link.close();
    let v = vehicle_report(child);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.link.packets_lost, 0);
    assert_eq!(r.link.crc_errors, 0);
    // Every setpoint sent arrived at the vehicle, from 255/190.
    assert_eq!(
        v["setpoints"].as_u64(),
        Some(r.stream.sent),
        "vehicle saw {v}"
    );
    assert_eq!(
        (v["gcs_sysid"].as_u64(), v["gcs_compid"].as_u64()),
        (Some(255), Some(190))
    );
    // Schedule length in vehicle time: (2 + 8 + 2 + 1) s at 50 Hz.
    let d = r.dataset.expect("dataset");
    let rows = d.len() as f64;
    assert!((rows - 13.0 * 50.0).abs() <= 3.0, "rows {rows}");
    // The vehicle is first order (tau = 0.12 s) on roll: simulating that model on the recorded
    // roll_cmd reproduces the recorded roll, so inputs and outputs are aligned in time.
    let (rc, ro) = (d.index_of("roll_cmd").unwrap(), d.index_of("roll").unwrap());
    let dt = d.sample_time;
    let mut y = d.values[(0, ro)];
    let (mut err, mut var, mut mean) = (0.0, 0.0, 0.0);
    for k in 0..d.len() {
        mean += d.values[(k, ro)] / rows;
    }
    for k in 0..d.len() {
        err += (d.values[(k, ro)] - y).powi(2);
        var += (d.values[(k, ro)] - mean).powi(2);
        y += dt / 0.12 * (d.values[(k, rc)] - y);
    }
    let vaf = 100.0 * (1.0 - err / var);
    assert!(
        vaf > 90.0,
        "first-order model of the vehicle explains only {vaf:.1} % of roll"
    );
    // The yaw started near +π: unwrapped, it stays continuous.
    let y = d.index_of("yaw").unwrap();
    for k in 1..d.len() {
        assert!((d.values[(k, y)] - d.values[(k - 1, y)]).abs() < 0.5);
    }
    // The tlog holds every frame sent and received.
    let tlog = std::fs::metadata(r.run_dir.join("run.tlog")).unwrap().len();
    assert!(
        tlog > 8 * (r.link.frames_received + r.link.frames_sent),
        "tlog too short"
    );
    let j = &run_json(&r.run_dir);
    assert_eq!(j["outcome"], "completed");
    assert_eq!(j["vehicle"]["autopilot"], "MAV_AUTOPILOT_ARDUPILOTMEGA");
    assert!(j["stream"]["vehicle_rate_hz"].as_f64().unwrap() > 45.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_cut_aborts_within_the_timeout_and_keeps_the_data() {
    let py = need_python!("link_cut_aborts_within_the_timeout_and_keeps_the_data");
    let mut s = open(None).await;
    // The link measurement (3 s), trim capture and checks take about 4 s of vehicle time; cut
    // 5 s into the excitation.
    let child = vehicle(&py, s.port, &["--silence-at", "12"], 15.0);
    let (_tx, stop) = watch::channel(false);
    let p = plan(20.0);
    let timeout = p.raw.safety.link_timeout_s;
    let t0 = Instant::now();
    let r = fly(options(p, "cut"), s.link.clone(), &mut s.rx, None, stop)
        .await
        .unwrap();
    s.link.close();
    let _ = vehicle_report(child);
    assert_eq!(r.outcome, Outcome::Aborted);
    match &r.abort_reason {
        Some(AbortReason::LinkLost {
            silent_s,
            timeout_s,
        }) => {
            assert_eq!(*timeout_s, timeout);
            assert!(*silent_s <= timeout + 0.1, "noticed after {silent_s} s");
        }
        other => panic!("expected link loss, got {other:?}"),
    }
    assert!(t0.elapsed() < Duration::from_secs(10));
    // Data up to the cut is kept: about (12 − 4) s of vehicle time at 50 Hz.
    let d = r.dataset.expect("dataset kept");
    assert!(d.len() > 300, "only {} rows kept", d.len());
    assert!(r.run_dir.join("dataset.csv").exists() && r.run_dir.join("run.tlog").exists());
    assert_eq!(run_json(&r.run_dir)["abort_reason"]["kind"], "link_lost");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeat_loss_aborts_within_the_timeout_and_keeps_the_data() {
    let py = need_python!("heartbeat_loss_aborts_within_the_timeout_and_keeps_the_data");
    let mut s = open(None).await;
    // ATTITUDE goes on; only the HEARTBEAT stops, 5 s into the excitation.
    let child = vehicle(&py, s.port, &["--heartbeat-stop-at", "12"], 20.0);
    let (_tx, stop) = watch::channel(false);
    let p = plan(20.0);
    let timeout = p.raw.safety.heartbeat_timeout_s;
    let r = fly(
        options(p, "heartbeat"),
        s.link.clone(),
        &mut s.rx,
        None,
        stop,
    )
    .await
    .unwrap();
    s.link.close();
    let _ = vehicle_report(child);
    match &r.abort_reason {
        Some(AbortReason::HeartbeatLost {
            silent_s,
            timeout_s,
        }) => {
            assert_eq!(*timeout_s, timeout);
            assert!(*silent_s <= timeout + 0.1, "noticed after {silent_s} s");
        }
        other => panic!("expected heartbeat loss, got {other:?}"),
    }
    assert!(r.dataset.expect("dataset kept").len() > 300);
    assert_eq!(
        run_json(&r.run_dir)["abort_reason"]["kind"],
        "heartbeat_lost"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pilot_mode_change_stops_the_setpoints() {
    let py = need_python!("pilot_mode_change_stops_the_setpoints");
    let mut s = open(None).await;
    let child = vehicle(&py, s.port, &["--mode-change-at", "8"], 15.0);
    let (_tx, stop) = watch::channel(false);
    let r = fly(
        options(plan(20.0), "takeover"),
        s.link.clone(),
        &mut s.rx,
        None,
        stop,
    )
    .await
    .unwrap();
    let sent_at_abort = r.stream.sent;
    s.link.close();
    let v = vehicle_report(child);
    assert!(
        matches!(r.abort_reason, Some(AbortReason::PilotTakeover { .. })),
        "{:?}",
        r.abort_reason
    );
    // Only the setpoints already in flight when the mode changed reach the vehicle outside
    // guided mode; nothing is sent after mavid saw the new mode.
    let ignored = v["setpoints_ignored"].as_u64().unwrap();
    assert!(
        ignored <= 5,
        "{ignored} setpoints arrived after the takeover"
    );
    assert_eq!(v["setpoints"].as_u64().unwrap() + ignored, sent_at_abort);
    assert_eq!(v["final_mode"], 5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refuses_to_start_outside_guided_and_sends_no_setpoint() {
    let py = need_python!("refuses_to_start_outside_guided_and_sends_no_setpoint");
    let mut s = open(None).await;
    let child = vehicle(&py, s.port, &["--mode", "0"], 10.0);
    let (_tx, stop) = watch::channel(false);
    let r = fly(
        options(plan(5.0), "refuse"),
        s.link.clone(),
        &mut s.rx,
        None,
        stop,
    )
    .await
    .unwrap();
    s.link.close();
    let v = vehicle_report(child);
    assert_eq!(r.outcome, Outcome::Refused, "{:?}", r.abort_reason);
    let msg = r.abort_reason.unwrap().to_string();
    assert!(
        msg.contains("STABILIZE") && msg.contains("--set-mode"),
        "{msg}"
    );
    assert_eq!(
        v["setpoints"].as_u64().unwrap() + v["setpoints_ignored"].as_u64().unwrap(),
        0
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn set_mode_and_arm_only_when_asked() {
    let py = need_python!("set_mode_and_arm_only_when_asked");
    let mut s = open(None).await;
    let child = vehicle(&py, s.port, &["--mode", "0", "--disarmed"], 15.0);
    let (_tx, stop) = watch::channel(false);
    let mut o = options(plan(3.0), "setmode");
    o.set_mode = true;
    o.arm = true;
    let r = fly(o, s.link.clone(), &mut s.rx, None, stop).await.unwrap();
    s.link.close();
    let v = vehicle_report(child);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    assert_eq!(v["final_mode"], 20);
    assert_eq!(
        run_json(&r.run_dir)["vehicle"]["mode_at_start"],
        "STABILIZE"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signing_interoperates_and_rejects_a_wrong_key() {
    let py = need_python!("signing_interoperates_and_rejects_a_wrong_key");
    let key = [0x5Au8; 32];
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    let mut s = open(Some(SigningKey { key, link_id: 0 })).await;
    let child = vehicle(&py, s.port, &["--signing-key-hex", &hex], 15.0);
    let (_tx, stop) = watch::channel(false);
    let r = fly(
        options(plan(3.0), "signed"),
        s.link.clone(),
        &mut s.rx,
        None,
        stop,
    )
    .await
    .unwrap();
    s.link.close();
    let v = vehicle_report(child);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.link.bad_signatures + r.link.unsigned_rejected, 0);
    assert_eq!(
        v["setpoints"].as_u64(),
        Some(r.stream.sent),
        "pymavlink accepted our signatures"
    );

    // The vehicle signs with another key: nothing it sends is accepted.
    let mut s = open(Some(SigningKey {
        key: [1u8; 32],
        link_id: 0,
    }))
    .await;
    let child = vehicle(&py, s.port, &["--signing-key-hex", &hex], 3.0);
    let (_tx, stop) = watch::channel(false);
    let mut o = options(plan(3.0), "badsig");
    o.vehicle_timeout = Duration::from_secs(2);
    let e = fly(o, s.link.clone(), &mut s.rx, None, stop)
        .await
        .unwrap_err();
    let stats = s.link.stats();
    s.link.close();
    let _ = vehicle_report(child);
    assert!(e.to_string().contains("no vehicle heard"), "{e}");
    assert!(
        stats.bad_signatures > 0 && stats.frames_received == 0,
        "{stats:?}"
    );
}

/// Fly the short plan over `link` against the vehicle `child`; check it completed with every
/// setpoint delivered and nothing lost.
/// Fly the short plan over `link` and check the run against the vehicle's report. `drain`: our
/// end of a serial line, read and discarded once the flight is over — the vehicle streams
/// until its duration ends, and with nobody reading, the line's buffers fill and its writes
/// block, so it would never exit and report. The report is waited for off the runtime's
/// workers, which keep the relay and the drain running.
async fn fly_and_check(
    link: Link,
    mut rx: tokio::sync::mpsc::UnboundedReceiver<mavid::link::Received>,
    child: Child,
    name: &str,
    capacity: Option<f64>,
    drain: Option<tokio_serial::SerialStream>,
) {
    let (_tx, stop) = watch::channel(false);
    let mut o = options(plan(4.0), name);
    o.capacity_bytes_per_s = capacity;
    let r = fly(o, link.clone(), &mut rx, None, stop).await.unwrap();
    link.close();
    if let Some(mut line) = drain {
        tokio::spawn(async move {
            use tokio::io::AsyncReadExt;
            let mut buf = [0u8; 1024];
            while matches!(line.read(&mut buf).await, Ok(n) if n > 0) {}
        });
    }
    let v = tokio::task::spawn_blocking(move || vehicle_report(child))
        .await
        .unwrap();
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.abort_reason);
    assert_eq!(
        (r.link.packets_lost, r.link.crc_errors),
        (0, 0),
        "{:?}",
        r.link
    );
    assert_eq!(
        v["setpoints"].as_u64(),
        Some(r.stream.sent),
        "vehicle saw {v}"
    );
    let rows = r.dataset.expect("dataset").len() as f64;
    assert!((rows - 9.0 * 50.0).abs() <= 3.0, "rows {rows}");
    let j = run_json(&r.run_dir);
    assert!(j["telemetry"]["attitude_rate_hz"].as_f64().unwrap() > 45.0);
    assert!(
        j["link_budget"]["verdict"] != "refused",
        "{}",
        j["link_budget"]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_client_to_a_pymavlink_tcp_server() {
    let py = need_python!("tcp_client_to_a_pymavlink_tcp_server");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = vehicle_at(&py, &format!("tcpin:127.0.0.1:{port}"), &[], 20.0);
    let address = Address::TcpClient(format!("127.0.0.1:{port}").parse().unwrap());
    // pymavlink takes a moment to listen: connect as a user would retry.
    let t0 = Instant::now();
    let (link, rx) = loop {
        match Link::open(LinkConfig::new(address.clone())).await {
            Ok(l) => break l,
            Err(e) if t0.elapsed() < Duration::from_secs(10) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("{e}"),
        }
    };
    fly_and_check(link, rx, child, "tcp", None, None).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_link_to_a_pymavlink_vehicle_through_ptys() {
    let py = need_python!("serial_link_to_a_pymavlink_vehicle_through_ptys");
    let has_pyserial = Command::new(&py)
        .args(["-c", "import serial"])
        .status()
        .is_ok_and(|s| s.success());
    if !has_pyserial {
        skip::skip(
            "fly_pymavlink/serial_link_to_a_pymavlink_vehicle_through_ptys",
            "the Python with pymavlink has no pyserial (run scripts/setup-python)",
        );
        return;
    }
    let (ours, theirs) = (pty::open().unwrap(), pty::open().unwrap());
    let pty::Pty {
        master: a,
        path: our_path,
        slave: our_slave,
    } = ours;
    let pty::Pty {
        master: b,
        path: their_path,
        slave: their_slave,
    } = theirs;
    pty::relay(a, b, None);
    // At speed 5 the vehicle's 50 Hz streams need about 20 kB/s: 921,600 baud carries them.
    let child = vehicle_at(&py, &their_path, &["--baud", "921600"], 20.0);
    let address = Address::Serial {
        device: our_path,
        baud: 921600,
    };
    let capacity = address.capacity_bytes_per_s();
    let (link, rx) = Link::open(LinkConfig::new(address)).await.unwrap();
    fly_and_check(link, rx, child, "serial", capacity, Some(our_slave)).await;
    drop(their_slave);
}

/// The run's `run.json` as written to its folder.
fn run_json(run_dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run_dir.join("run.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}
