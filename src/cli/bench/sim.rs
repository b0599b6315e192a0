//! `mavid bench sim`: how many times faster than real time the simulator runs in-process.
//!
//! Two measurements in the same command, each over `--seconds` of simulated flight with a
//! seeded random attitude excitation, sensor noise and gusts on:
//! - `quadrotor`: dynamics + controller stepped at 400 Hz (what identification tests use);
//! - `flight_stack`: the endpoint's flight stack (personality rules, streams of ATTITUDE,
//!   ATTITUDE_TARGET, ATTITUDE_QUATERNION, LOCAL_POSITION_NED at 50 Hz) with every message
//!   encoded to MAVLink 2 bytes, no socket.
//!
//! The figure is simulated seconds per wall second (×real time); the target is ≥ 1000.

use crate::cli::out::say;
use std::time::Instant;

use mavid_sim::endpoint::stack::{FlightStack, Personality};
use mavid_sim::endpoint::wire::Codec;
use mavid_sim::rng::Rng;
use mavid_sim::vehicle::CONTROL_DT;
use mavid_sim::{Airframe, Demand, Environment, Quadrotor, Vertical};

use crate::cli::Global;

/// Flags of `mavid bench sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Simulated flight per measurement, s.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Seed of the excitation, noise and gusts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// On-CPU time of the calling thread, s (Linux `/proc/thread-self/schedstat`), so the figure
/// can be read on a loaded machine; None elsewhere.
fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns as f64 * 1e-9)
}

/// Target speed, × real time.
const TARGET: f64 = 1000.0;

fn env(seed: u64) -> Environment {
    Environment {
        seed,
        noise: true,
        gust_std: 1.0,
        mean_wind: [2.0, 0.0, 0.0],
    }
}

fn excitation(rng: &mut Rng) -> Demand {
    let r = (rng.uniform() - 0.5) * 40f64.to_radians();
    let p = (rng.uniform() - 0.5) * 40f64.to_radians();
    let y = (rng.uniform() - 0.5) * 2.0;
    Demand::from_euler(r, p, y, Vertical::ClimbRate((rng.uniform() - 0.5) * 0.5))
}

fn bench_quadrotor(seconds: f64, seed: u64) -> anyhow::Result<(f64, f64, Option<f64>)> {
    let mut q = Quadrotor::new(Airframe::default(), env(seed))?;
    q.set_armed(true);
    let mut rng = Rng::new(seed);
    let n = (seconds / CONTROL_DT) as usize;
    let mut d = Demand::level_hold(0.0);
    d.vertical = Vertical::ClimbRate(1.0);
    let cpu0 = thread_cpu_s();
    let start = Instant::now();
    for i in 0..n {
        if i % 200 == 0 && i > 800 {
            d = excitation(&mut rng);
        }
        q.step(&d);
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = thread_cpu_s().zip(cpu0).map(|(a, b)| a - b);
    std::hint::black_box(q.state());
    Ok((wall, q.time(), cpu))
}

fn bench_flight_stack(seconds: f64, seed: u64) -> anyhow::Result<(f64, f64, Option<f64>, u64)> {
    let quad = Quadrotor::new(Airframe::default(), env(seed))?;
    let mut stack = FlightStack::new(Personality::ArduPilot, quad, 1, 1, 0);
    let mut codec = Codec::new(1, 1, None, true);
    let gcs = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    use mavlink::dialects::ardupilotmega::*;
    let cmd = |command, p1: f32, p2: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    for id in [30.0, 31.0, 32.0, 83.0] {
        stack.handle(
            &gcs,
            &cmd(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, id, 20_000.0),
        );
    }
    stack.handle(&gcs, &cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0));
    stack.handle(&gcs, &cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    let mut rng = Rng::new(seed);
    let n = (seconds / CONTROL_DT) as usize;
    let mut out = Vec::new();
    let mut bytes = 0u64;
    let cpu0 = thread_cpu_s();
    let start = Instant::now();
    for i in 0..n {
        if i % 20 == 0 {
            // A 20 Hz setpoint stream.
            let d = if i > 1600 {
                excitation(&mut rng)
            } else {
                Demand::level_hold(0.0)
            };
            let q = d.attitude.into_inner();
            let sp = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                thrust: 0.5,
                target_system: 1,
                target_component: 1,
                type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
                ..Default::default()
            });
            for r in stack.handle(&gcs, &sp) {
                bytes += codec.encode(&r).len() as u64;
            }
        }
        stack.step(&mut out);
        for m in out.drain(..) {
            bytes += codec.encode(&m).len() as u64;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = thread_cpu_s().zip(cpu0).map(|(a, b)| a - b);
    Ok((wall, stack.quad.time(), cpu, bytes))
}

/// Run `mavid bench sim`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds >= 1.0 && args.seconds <= 1.0e6,
        "--seconds {} must be within 1..1e6 simulated seconds",
        args.seconds
    );
    let (w1, s1, c1) = bench_quadrotor(args.seconds, args.seed)?;
    let (w2, s2, c2, bytes) = bench_flight_stack(args.seconds, args.seed)?;
    let x = |s: f64, w: f64| s / w.max(1e-9);
    let rows = [
        ("quadrotor", w1, s1, c1, None),
        ("flight_stack", w2, s2, c2, Some(bytes)),
    ];
    if args.json {
        let runs: Vec<_> = rows
            .iter()
            .map(|&(name, w, s, c, b)| {
                let mut v = serde_json::json!({
                    "name": name, "wall_s": w, "simulated_s": s, "x_real_time": x(s, w),
                    "meets_target": x(s, w) >= TARGET,
                    "cpu_s": c, "x_real_time_cpu": c.map(|c| x(s, c)),
                });
                if let Some(b) = b {
                    v["mavlink_bytes"] = serde_json::json!(b);
                }
                v
            })
            .collect();
        let v = serde_json::json!({
            "benchmark": "sim",
            "simulated_s": args.seconds,
            "seed": args.seed,
            "target_x_real_time": TARGET,
            "runs": runs,
        });
        say!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        say!(
            "mavid bench sim: {:.0} s simulated per run, seed {}, target ≥ {TARGET:.0}× real time",
            args.seconds,
            args.seed
        );
        say!(
            "{:<14} {:>10} {:>14} {:>10} {:>14} {:>8}",
            "run",
            "wall s",
            "× real time",
            "cpu s",
            "× (cpu time)",
            "target"
        );
        for &(name, w, s, c, _) in &rows {
            let ok = if x(s, w) >= TARGET { "met" } else { "MISSED" };
            let (cs, cx) = match c {
                Some(c) => (format!("{c:.3}"), format!("{:.0}", x(s, c))),
                None => ("-".into(), "-".into()),
            };
            say!(
                "{name:<14} {w:>10.3} {:>14.0} {cs:>10} {cx:>14} {ok:>8}",
                x(s, w)
            );
        }
    }
    Ok(())
}
