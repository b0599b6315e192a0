//! `mavid bench stream`: setpoint stream timing over loopback UDP.
//!
//! For each rate (50 Hz and 250 Hz by default) it streams SET_ATTITUDE_TARGET for `--seconds`
//! to an in-process vehicle built on the `mavlink` crate's own async UDP connection (a
//! different code path from mavid's link), which streams ATTITUDE back at the same rate and
//! timestamps every setpoint it receives. Two streamers are measured in the same command:
//! - `mavid`: the drift-free streamer thread of `mavid::link::stream` (absolute schedule);
//! - `baseline`: the common naive loop, a tokio task that sends and then sleeps one period.
//!
//! Reported per streamer and rate: achieved rate, p50/p99 period error at the sender and at the
//! vehicle (ms), drift (how far the last send is from where the schedule says, ms), and for the
//! ATTITUDE stream back: messages received and lost by sequence gaps.

use crate::cli::out::say;
use std::time::{Duration, Instant};

use anyhow::Context;
use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, ATTITUDE_DATA, HEARTBEAT_DATA,
};
use mavlink::{AsyncMavConnection, MavHeader};
use serde::Serialize;
use serde_json::json;

use crate::cli::Global;
use mavid::link::stream::{attitude_setpoint, percentile};
use mavid::link::{Address, Link, LinkConfig, Streamer, Tick};

/// Flags of `mavid bench stream`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seconds streamed per rate and streamer.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Rates to measure, Hz.
    #[arg(long, value_delimiter = ',', default_values_t = vec![50.0, 250.0])]
    pub rates: Vec<f64>,
    /// Print JSON (keys documented in docs/fly.md).
    #[arg(long)]
    pub json: bool,
}

/// One measurement.
#[derive(Debug, Clone, Serialize)]
pub struct StreamMeasurement {
    /// `mavid` or `baseline`.
    pub streamer: String,
    /// Requested rate, Hz.
    pub rate_hz: f64,
    /// Setpoints sent.
    pub sent: u64,
    /// Setpoints the vehicle received.
    pub received_by_vehicle: u64,
    /// Achieved send rate, Hz.
    pub achieved_rate_hz: f64,
    /// Median |period − nominal| at the sender, ms.
    pub sender_p50_ms: f64,
    /// 99th percentile |period − nominal| at the sender, ms.
    pub sender_p99_ms: f64,
    /// Median |period − nominal| between arrivals at the vehicle, ms.
    pub vehicle_p50_ms: f64,
    /// 99th percentile at the vehicle, ms.
    pub vehicle_p99_ms: f64,
    /// Last send minus its place on the ideal schedule `t_first + (n_last − n_first)·period`, ms.
    pub drift_ms: f64,
    /// ATTITUDE messages the vehicle sent.
    pub attitude_sent: u64,
    /// ATTITUDE messages mavid received.
    pub attitude_received: u64,
    /// ATTITUDE messages lost by sequence gaps.
    pub attitude_lost: u64,
}

fn period_errors(times: &[Instant], period: f64) -> (f64, f64) {
    let mut e: Vec<f64> = times
        .windows(2)
        .map(|w| ((w[1] - w[0]).as_secs_f64() - period).abs() * 1e3)
        .collect();
    (percentile(&mut e, 50.0), percentile(&mut e, 99.0))
}

struct VehicleResult {
    arrivals: Vec<Instant>,
    attitude_sent: u64,
}

/// The bench vehicle: mavlink crate connection, ATTITUDE at `rate_hz`, timestamps setpoints.
async fn vehicle(
    port: u16,
    rate_hz: f64,
    stop: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<VehicleResult> {
    let conn = mavlink::connect_async::<MavMessage>(&format!("udpout:127.0.0.1:{port}"))
        .await
        .context("bench vehicle: connect")?;
    let conn = std::sync::Arc::new(conn);
    let rx_conn = conn.clone();
    let mut stop_rx = stop.clone();
    let receiver = tokio::spawn(async move {
        let mut arrivals = Vec::new();
        loop {
            tokio::select! {
                r = rx_conn.recv() => match r {
                    Ok((_, MavMessage::SET_ATTITUDE_TARGET(_))) => arrivals.push(Instant::now()),
                    Ok(_) => {}
                    Err(_) => tokio::time::sleep(Duration::from_millis(1)).await,
                },
                _ = stop_rx.changed() => break,
            }
        }
        arrivals
    });
    let header = |seq: u8| MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    };
    let mut seq: u8 = 0;
    let mut sent = 0u64;
    let t0 = Instant::now();
    let mut n: u64 = 0;
    let mut next_hb = t0;
    let mut stop = stop;
    loop {
        if *stop.borrow() {
            break;
        }
        let now = Instant::now();
        if now >= next_hb {
            next_hb += Duration::from_secs(1);
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 20,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            let _ = conn.send(&header(seq), &hb).await;
            seq = seq.wrapping_add(1);
        }
        let msg = MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: (now - t0).as_millis() as u32,
            ..Default::default()
        });
        if conn.send(&header(seq), &msg).await.is_ok() {
            sent += 1;
        }
        seq = seq.wrapping_add(1);
        n += 1;
        let due = t0 + Duration::from_secs_f64(n as f64 / rate_hz);
        tokio::select! {
            _ = tokio::time::sleep_until(due.into()) => {}
            _ = stop.changed() => break,
        }
    }
    let arrivals = receiver.await.unwrap_or_default();
    Ok(VehicleResult {
        arrivals,
        attitude_sent: sent,
    })
}

async fn measure(streamer: &str, rate_hz: f64, seconds: f64) -> anyhow::Result<StreamMeasurement> {
    let (link, mut rx) =
        Link::open(LinkConfig::new(Address::UdpIn("127.0.0.1:0".parse()?))).await?;
    let port = link.local_addr()?.port();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let veh = tokio::spawn(vehicle(port, rate_hz, stop_rx));
    // Wait for the vehicle's first message (its address becomes our peer).
    let first = tokio::time::timeout(Duration::from_secs(5), rx.recv()).await;
    if !matches!(first, Ok(Some(_))) {
        anyhow::bail!("bench vehicle did not start");
    }
    let counter = tokio::spawn(async move {
        let mut n = 0u64;
        while let Some(r) = rx.recv().await {
            if matches!(r.msg, MavMessage::ATTITUDE(_)) {
                n += 1;
            }
        }
        n
    });
    let before = link.stats();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let count = (seconds * rate_hz).round() as u64;
    let msg = attitude_setpoint((1, 1), 0, 0.0, 0.0, 0.0, 0.5);
    // (tick index, send instant): drift is measured against the ideal schedule of the ticks.
    let ticks: Vec<(u64, Instant)> = if streamer == "mavid" {
        let (tx, rxs) = std::sync::mpsc::channel();
        let m = msg.clone();
        let s = Streamer::spawn(link.clone(), period, move |n, at| {
            if n >= count {
                return Tick::Stop;
            }
            let _ = tx.send((n, at));
            Tick::Send(Box::new(m.clone()))
        });
        while !s.is_finished() {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let _ = s.stop();
        rxs.try_iter().collect()
    } else {
        let mut v = Vec::with_capacity(count as usize);
        for n in 0..count {
            let at = Instant::now();
            if link.send(&msg).is_ok() {
                v.push((n, at));
            }
            tokio::time::sleep(period).await;
        }
        v
    };
    let sends: Vec<Instant> = ticks.iter().map(|(_, t)| *t).collect();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _ = stop_tx.send(true);
    let v = veh.await.context("bench vehicle task")??;
    let after = link.stats();
    link.close();
    drop(link);
    let attitude_received = tokio::time::timeout(Duration::from_secs(1), counter)
        .await
        .ok()
        .and_then(|r| r.ok())
        .unwrap_or(0);
    let p = period.as_secs_f64();
    let (s50, s99) = period_errors(&sends, p);
    let (v50, v99) = period_errors(&v.arrivals, p);
    let drift_ms = match (ticks.first(), ticks.last()) {
        (Some((na, a)), Some((nb, b))) => ((*b - *a).as_secs_f64() - (nb - na) as f64 * p) * 1e3,
        _ => 0.0,
    };
    let span = match (sends.first(), sends.last()) {
        (Some(a), Some(b)) if sends.len() > 1 => (*b - *a).as_secs_f64(),
        _ => 0.0,
    };
    Ok(StreamMeasurement {
        streamer: streamer.into(),
        rate_hz,
        sent: sends.len() as u64,
        received_by_vehicle: v.arrivals.len() as u64,
        achieved_rate_hz: if span > 0.0 {
            (sends.len() - 1) as f64 / span
        } else {
            0.0
        },
        sender_p50_ms: s50,
        sender_p99_ms: s99,
        vehicle_p50_ms: v50,
        vehicle_p99_ms: v99,
        drift_ms,
        attitude_sent: v.attitude_sent,
        attitude_received,
        attitude_lost: after.packets_lost - before.packets_lost,
    })
}

/// Run `mavid bench stream`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    if !(args.seconds > 0.5 && args.seconds <= 600.0) {
        anyhow::bail!(
            "--seconds {} is out of range: allowed more than 0.5 and at most 600",
            args.seconds
        );
    }
    if let Some(r) = args.rates.iter().find(|r| !(**r >= 1.0 && **r <= 1000.0)) {
        anyhow::bail!("--rates: {r} Hz is out of range: allowed 1 to 1000 Hz");
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let mut results = Vec::new();
    for &rate in &args.rates {
        for streamer in ["mavid", "baseline"] {
            results.push(rt.block_on(measure(streamer, rate, args.seconds))?);
        }
    }
    if args.json {
        let ratios: Vec<serde_json::Value> = args
            .rates
            .iter()
            .filter_map(|r| {
                let m = results.iter().find(|x| x.rate_hz == *r && x.streamer == "mavid")?;
                let b = results.iter().find(|x| x.rate_hz == *r && x.streamer == "baseline")?;
                Some(json!({"rate_hz": r, "vehicle_p99_ratio": b.vehicle_p99_ms / m.vehicle_p99_ms.max(1e-6), "drift_ratio": b.drift_ms.abs() / m.drift_ms.abs().max(1e-6)}))
            })
            .collect();
        say!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"seconds": args.seconds, "measurements": results, "baseline_over_mavid": ratios})
            )?
        );
        return Ok(());
    }
    say!(
        "setpoint stream over loopback UDP, {} s per run (period errors |Δt − T| in ms)",
        args.seconds
    );
    say!(
        "{:>8} {:>9} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>13}",
        "rate Hz",
        "streamer",
        "sent",
        "rate",
        "send p50",
        "send p99",
        "veh p50",
        "veh p99",
        "drift ms",
        "ATTITUDE lost"
    );
    for m in &results {
        say!(
            "{:>8.0} {:>9} {:>7} {:>9.2} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>10.2} {:>7}/{:<6}",
            m.rate_hz,
            m.streamer,
            m.sent,
            m.achieved_rate_hz,
            m.sender_p50_ms,
            m.sender_p99_ms,
            m.vehicle_p50_ms,
            m.vehicle_p99_ms,
            m.drift_ms,
            m.attitude_lost,
            m.attitude_received
        );
    }
    for r in &args.rates {
        if let (Some(m), Some(b)) = (
            results
                .iter()
                .find(|x| x.rate_hz == *r && x.streamer == "mavid"),
            results
                .iter()
                .find(|x| x.rate_hz == *r && x.streamer == "baseline"),
        ) {
            say!(
                "{r:.0} Hz: baseline/mavid vehicle-side p99 {:.2}×, drift {:.2} ms vs {:.2} ms",
                b.vehicle_p99_ms / m.vehicle_p99_ms.max(1e-6),
                b.drift_ms,
                m.drift_ms
            );
        }
    }
    Ok(())
}
