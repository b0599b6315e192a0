//! `mavid fly`: fly an excitation plan against a vehicle (default: the bundled simulator on
//! loopback UDP), record the run, and identify a model from it.

use crate::cli::out::say;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context};
use mavid_excitation::{Plan, Signal};
use serde_json::json;
use tokio::sync::watch;

use super::Global;

mod glue;
use mavid::flight::record::{AbortRecord, RunOutcome, StreamRecord, TelemetryRecord};
use mavid::flight::{fly, FlightOptions, FlightResult, Outcome, Progress};
use mavid::link::{Address, Link, LinkConfig, SigningKey};

/// Flags of `mavid fly`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The excitation plan (TOML), e.g. excitation/plans/attitude-multisine.toml.
    #[arg(long)]
    pub plan: PathBuf,
    /// Vehicle address: udpin:HOST:PORT (listen, e.g. udpin:0.0.0.0:14550; also udp:),
    /// udpout:HOST:PORT, tcp:HOST:PORT (e.g. ArduPilot SITL tcp:127.0.0.1:5760), tcpin:HOST:PORT,
    /// serial:DEVICE:BAUD or DEVICE:BAUD (e.g. /dev/ttyUSB0:57600). Without it, mavid starts the
    /// bundled simulator on loopback UDP and flies against it.
    #[arg(long)]
    pub connect: Option<String>,
    /// ATTITUDE rate to ask the vehicle for, Hz of vehicle time (overrides the plan's
    /// [telemetry] attitude_hz; default max(setpoint rate, 50)).
    #[arg(long)]
    pub attitude_hz: Option<f64>,
    /// ATTITUDE_TARGET rate to ask for, Hz (0: ask the vehicle to stop it; overrides the
    /// plan's [telemetry] attitude_target_hz; default the ATTITUDE rate).
    #[arg(long)]
    pub attitude_target_hz: Option<f64>,
    /// Measure the link for this many vehicle seconds (at least 1 s of wall time) before
    /// anything is armed, and refuse a plan that needs more than it gives (0: no check).
    #[arg(long, default_value_t = 3.0)]
    pub link_check_s: f64,
    /// Fly even when the link check finds the link cannot carry the plan (warnings instead).
    #[arg(long)]
    pub ignore_link_budget: bool,
    /// Only command this system id (default: the first autopilot heard).
    #[arg(long)]
    pub target: Option<u8>,
    /// Switch the vehicle to the plan's mode (MAV_CMD_DO_SET_MODE) before starting.
    #[arg(long)]
    pub set_mode: bool,
    /// Arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM) before starting.
    #[arg(long)]
    pub arm: bool,
    /// Take off to this height (m, MAV_CMD_NAV_TAKEOFF) and wait for the climb to settle before
    /// capturing trim. Default with the bundled simulator: 3 m (it starts landed).
    #[arg(long)]
    pub takeoff_alt: Option<f64>,
    /// MAVLink 2 signing key file (32 raw bytes or 64 hex digits): sign what mavid sends and
    /// drop unsigned or wrongly signed frames from the vehicle.
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
    /// Vehicle seconds per wall second of the vehicle behind --connect (e.g. a `mavid sim
    /// --speed 10`); with the bundled simulator it is --speed.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Bundled simulator: speed as a multiple of real time.
    #[arg(long, default_value_t = 10.0)]
    pub speed: f64,
    /// Bundled simulator: random seed (noise, turbulence).
    #[arg(long, default_value_t = 1)]
    pub sim_seed: u64,
    /// Bundled simulator: fraction of datagrams dropped in each direction (0..1).
    #[arg(long, default_value_t = 0.0)]
    pub sim_loss: f64,
    /// Bundled simulator: one-way delay added to every datagram, ms.
    #[arg(long, default_value_t = 0.0)]
    pub sim_delay_ms: f64,
    /// Bundled simulator: cut the link (vehicle goes silent) at this vehicle time, s.
    #[arg(long)]
    pub sim_cut_at: Option<f64>,
    /// Bundled simulator: simulated pilot switches out of guided mode at this vehicle time, s.
    #[arg(long)]
    pub sim_mode_change_at: Option<f64>,
    /// Override the plan's excitation length, s (same range check as the plan's excite_s).
    #[arg(long)]
    pub excite_s: Option<f64>,
    /// Override the plan's seed (random signals).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Parent folder of the run folders.
    #[arg(long, default_value = "logs")]
    pub log_dir: PathBuf,
    /// Identify a model after the flight (default: on with the bundled simulator, off with
    /// --connect).
    #[arg(long, overrides_with = "no_identify")]
    pub identify: bool,
    /// Do not identify after the flight.
    #[arg(long)]
    pub no_identify: bool,
    /// Fly this second plan right after the first and validate the model on it (otherwise
    /// the last 30 % of the first run is held out for validation).
    #[arg(long)]
    pub validation_plan: Option<PathBuf>,
    /// How long to wait for the vehicle, s of wall time.
    #[arg(long, default_value_t = 10.0)]
    pub vehicle_timeout_s: f64,
    /// Print the schedule and send nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the result as JSON (stable keys, see docs/fly.md) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Read, override and check a plan file.
pub fn load_plan(path: &Path, excite_s: Option<f64>, seed: Option<u64>) -> anyhow::Result<Plan> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read plan {}", path.display()))?;
    parse_plan(&text, &path.display().to_string(), excite_s, seed)
}

/// Parse, override and check a plan's TOML text; `origin` names it in errors.
pub fn parse_plan(
    text: &str,
    origin: &str,
    excite_s: Option<f64>,
    seed: Option<u64>,
) -> anyhow::Result<Plan> {
    let mut raw: mavid_excitation::plan::RawPlan = toml::from_str(text).map_err(|e| {
        anyhow::anyhow!(
            "plan {origin}: {}",
            mavid_excitation::PlanError::Toml(e.to_string())
        )
    })?;
    if let Some(e) = excite_s {
        raw.excite_s = e;
    }
    if let Some(s) = seed {
        raw.seed = s;
    }
    Plan::from_raw(raw).map_err(|e| anyhow::anyhow!("plan {origin}: {e}"))
}

fn describe_signal(s: &Signal) -> serde_json::Value {
    match s {
        Signal::Zero => json!({"signal": "none"}),
        Signal::Sine {
            amplitude,
            frequency_hz,
            phase,
        } => {
            json!({"signal": "sine", "peak": amplitude, "frequency_hz": frequency_hz, "phase_rad": phase})
        }
        Signal::Multisine(m) => {
            let f = m.frequencies_hz();
            json!({"signal": "multisine", "peak": m.amplitude, "period_s": m.period_s, "harmonics": m.harmonics.len(), "f_min_hz": f.first(), "f_max_hz": f.last()})
        }
        Signal::Prbs(p) => {
            json!({"signal": "prbs", "peak": p.amplitude, "clock_period_s": p.clock_period_s, "register_bits": p.register_bits, "seed": p.seed})
        }
        Signal::Chirp(c) => {
            json!({"signal": "chirp", "peak": c.amplitude, "f_start_hz": c.f_start_hz, "f_stop_hz": c.f_stop_hz, "record_s": c.record_s})
        }
        Signal::Doublet { amplitude, pulse_s } => {
            json!({"signal": "doublet", "peak": amplitude, "pulse_s": pulse_s})
        }
        Signal::ThreeTwoOneOne { amplitude, unit_s } => {
            json!({"signal": "3211", "peak": amplitude, "unit_s": unit_s})
        }
        Signal::Steps { levels, hold_s } => {
            json!({"signal": "steps", "peak": s.peak(), "levels": levels.len(), "hold_s": hold_s})
        }
    }
}

/// The schedule `--dry-run` prints (JSON form; keys documented in docs/fly.md).
pub fn schedule_json(plan: &Plan, hand_back_s: f64) -> serde_json::Value {
    let r = &plan.raw;
    let phases = json!([
        {"phase": "settle_before", "start_s": 0.0, "duration_s": r.settle_before_s},
        {"phase": "excite", "start_s": r.settle_before_s, "duration_s": r.excite_s},
        {"phase": "settle_after", "start_s": r.settle_before_s + r.excite_s, "duration_s": r.settle_after_s},
        {"phase": "hand_back", "start_s": plan.total_s(), "duration_s": hand_back_s},
    ]);
    let axes: Vec<serde_json::Value> = plan
        .axes
        .iter()
        .map(|a| {
            let mut d = describe_signal(&a.signal);
            d["axis"] = json!(a.axis.name());
            let unit_deg = a.axis != mavid_excitation::Axis::Thrust;
            if unit_deg {
                d["peak_deg"] = json!(a.signal.peak().to_degrees());
            }
            d["window_start_s"] = json!(a.start_s);
            d["window_length_s"] = json!(a.length_s);
            d["ramp_s"] = json!(a.ramp_s);
            d
        })
        .collect();
    let n = (r.excite_s * r.setpoint_rate_hz).round() as usize;
    let mut peak = [0.0f64; 4];
    for k in 0..=n {
        let o = plan.offsets(k as f64 / r.setpoint_rate_hz);
        for (p, v) in peak.iter_mut().zip([o.roll, o.pitch, o.yaw, o.thrust]) {
            *p = p.max(v.abs());
        }
    }
    json!({
        "plan": plan.name(),
        "setpoint_rate_hz": r.setpoint_rate_hz,
        "setpoints": ((plan.total_s() + hand_back_s) * r.setpoint_rate_hz).round() as u64,
        "total_s": plan.total_s() + hand_back_s,
        "seed": r.seed,
        "phases": phases,
        "axes": axes,
        "peak_offsets": {"roll_deg": peak[0].to_degrees(), "pitch_deg": peak[1].to_degrees(), "yaw_deg": peak[2].to_degrees(), "thrust": peak[3]},
        "safety": {"max_tilt_deg": r.safety.max_tilt_deg, "max_rate_deg_s": r.safety.max_rate_deg_s, "link_timeout_s": r.safety.link_timeout_s, "heartbeat_timeout_s": r.safety.heartbeat_timeout_s, "max_loss_pct": r.safety.max_loss_pct, "min_radio_margin": r.safety.min_radio_margin, "min_radio_txbuf_pct": r.safety.min_radio_txbuf_pct},
        "telemetry": {"attitude_hz": plan.attitude_hz(), "attitude_target_hz": plan.attitude_target_hz()},
        "autopilot": {"mode": r.autopilot.mode, "require_armed": r.autopilot.require_armed, "hover_thrust": r.autopilot.hover_thrust},
    })
}

fn print_schedule(s: &serde_json::Value) {
    say!(
        "plan {} — {} setpoints at {} Hz over {:.1} s (seed {})",
        s["plan"].as_str().unwrap_or(""),
        s["setpoints"],
        s["setpoint_rate_hz"],
        s["total_s"].as_f64().unwrap_or(0.0),
        s["seed"]
    );
    if let Some(ph) = s["phases"].as_array() {
        for p in ph {
            say!(
                "  {:>14}  from {:>7.2} s  for {:>7.2} s",
                p["phase"].as_str().unwrap_or(""),
                p["start_s"].as_f64().unwrap_or(0.0),
                p["duration_s"].as_f64().unwrap_or(0.0)
            );
        }
    }
    if let Some(ax) = s["axes"].as_array() {
        for a in ax {
            let peak = a
                .get("peak_deg")
                .and_then(|v| v.as_f64())
                .map(|d| format!("{d:.2}°"))
                .unwrap_or_else(|| format!("{:.3}", a["peak"].as_f64().unwrap_or(0.0)));
            say!(
                "  axis {:<6} {:<9} peak {peak}",
                a["axis"].as_str().unwrap_or(""),
                a["signal"].as_str().unwrap_or("")
            );
        }
    }
    say!(
        "  safety: max tilt {}°, max rate {}°/s, link timeout {} s; needs mode {}{}",
        s["safety"]["max_tilt_deg"],
        s["safety"]["max_rate_deg_s"],
        s["safety"]["link_timeout_s"],
        s["autopilot"]["mode"].as_str().unwrap_or(""),
        if s["autopilot"]["require_armed"].as_bool().unwrap_or(false) {
            ", armed"
        } else {
            ""
        }
    );
    say!("dry run: nothing was sent");
}

/// The plan with `--attitude-hz` / `--attitude-target-hz` put into its `[telemetry]`, checked
/// again as the plan's own keys are.
fn with_rates(plan: Plan, args: &Args) -> anyhow::Result<Plan> {
    if args.attitude_hz.is_none() && args.attitude_target_hz.is_none() {
        return Ok(plan);
    }
    let mut raw = plan.raw;
    if let Some(a) = args.attitude_hz {
        raw.telemetry.attitude_hz = Some(a);
    }
    if let Some(a) = args.attitude_target_hz {
        raw.telemetry.attitude_target_hz = Some(a);
    }
    Plan::from_raw(raw).map_err(|e| anyhow::anyhow!("--attitude-hz / --attitude-target-hz: {e}",))
}

/// Run `mavid fly`.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let plan = with_rates(load_plan(&args.plan, args.excite_s, args.seed)?, &args)?;
    let validation_plan = match &args.validation_plan {
        Some(p) => Some(load_plan(p, None, None)?),
        None => None,
    };
    if args.dry_run {
        return dry_run(&plan, validation_plan.as_ref(), args.json);
    }
    if !(args.time_scale.is_finite() && args.time_scale > 0.0 && args.time_scale <= 1000.0) {
        bail!(
            "--time-scale {} is out of range: allowed greater than 0 and at most 1000",
            args.time_scale
        );
    }
    if !(args.link_check_s.is_finite() && (0.0..=60.0).contains(&args.link_check_s)) {
        bail!(
            "--link-check-s {} is out of range: allowed 0 (no check) to 60 s",
            args.link_check_s
        );
    }
    if !(args.vehicle_timeout_s > 0.0 && args.vehicle_timeout_s <= 3600.0) {
        bail!(
            "--vehicle-timeout-s {} is out of range: allowed greater than 0 and at most 3600 s",
            args.vehicle_timeout_s
        );
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(run_async(args, plan, validation_plan, global))
}

/// `--dry-run`: print the schedule of the plan (and of the validation plan), send nothing.
fn dry_run(plan: &Plan, validation_plan: Option<&Plan>, json: bool) -> anyhow::Result<()> {
    let mut s = schedule_json(plan, 1.0);
    if let Some(v) = validation_plan {
        s["validation"] = schedule_json(v, 1.0);
    }
    if json {
        say!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print_schedule(&s);
        if let Some(v) = s.get("validation") {
            print_schedule(v);
        }
    }
    Ok(())
}

/// Connect, fly the plan (and the validation plan), identify, report; fails unless the first
/// flight completed.
async fn run_async(
    args: Args,
    plan: Plan,
    validation_plan: Option<Plan>,
    global: Global,
) -> anyhow::Result<()> {
    let signing = match &args.signing_key {
        Some(p) => Some(SigningKey::from_file(p)?),
        None => None,
    };
    let bundled = args.connect.is_none();
    let identify = if args.no_identify {
        false
    } else {
        args.identify || bundled
    };
    let vehicle = Vehicle::start(&args, signing.clone()).await?;
    let shutdown_rx = shutdown_on_ctrl_c();
    let mut config = LinkConfig::new(vehicle.address.clone());
    config.signing = signing;
    config.target_system = args.target;
    let (link, mut rx) = Link::open(config).await?;
    let opts = flight_options(&args, plan, &vehicle)?;
    let show = !(global.quiet || args.json);
    let first = fly_with_progress(
        opts.clone(),
        link.clone(),
        &mut rx,
        shutdown_rx.clone(),
        show,
    )
    .await?;
    let mut runs = vec![first];
    if let Some(vp) = validation_plan {
        if runs[0].outcome == Outcome::Completed {
            // Same link and socket, a new run folder.
            let mut o2 = opts.clone();
            o2.plan = vp;
            o2.plan_file = args.validation_plan.clone();
            runs.push(
                fly_with_progress(o2, link.clone(), &mut rx, shutdown_rx.clone(), show).await?,
            );
        }
    }
    link.close();
    let sim_stats = match vehicle.sim {
        Some(s) => Some(s.shutdown().await),
        None => None,
    };
    if show {
        // The verdict on the excitation before identification starts (also in run.json).
        for v in runs[0].record.end.iter().flat_map(|e| &e.quality.verdicts) {
            eprintln!("data quality: {}", v.text);
        }
    }
    let ident = if identify && runs[0].outcome == Outcome::Completed {
        Some(glue::identify_runs(&runs))
    } else {
        None
    };
    report(&args, &runs, ident.as_ref(), sim_stats.as_ref())?;
    outcome(&runs[0])
}

/// The vehicle flown against: its address, time scale and description, and the bundled
/// simulator when there is no `--connect`.
struct Vehicle {
    address: Address,
    time_scale: f64,
    extra: serde_json::Value,
    sim: Option<glue::SimHandle>,
}

impl Vehicle {
    /// Parse `--connect`, or start the bundled simulator.
    async fn start(args: &Args, signing: Option<SigningKey>) -> anyhow::Result<Vehicle> {
        Ok(match &args.connect {
            Some(c) => Vehicle {
                address: Address::parse(c)?,
                time_scale: args.time_scale,
                extra: serde_json::Value::Null,
                sim: None,
            },
            None => {
                let sim = glue::start(args, signing).await?;
                Vehicle {
                    address: sim.address.clone(),
                    time_scale: args.speed,
                    extra: sim.description.clone(),
                    sim: Some(sim),
                }
            }
        })
    }
}

/// A watch channel that turns true on Ctrl-C.
fn shutdown_on_ctrl_c() -> watch::Receiver<bool> {
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            let _ = shutdown_tx.send(true);
        }
    });
    shutdown_rx
}

/// The flight options of the first run, from the flags and the vehicle (checks --takeoff-alt).
fn flight_options(args: &Args, plan: Plan, vehicle: &Vehicle) -> anyhow::Result<FlightOptions> {
    let connection = if vehicle.sim.is_some() {
        format!("bundled simulator ({})", vehicle.address)
    } else {
        vehicle.address.to_string()
    };
    let mut opts = FlightOptions::new(plan);
    opts.plan_file = Some(args.plan.clone());
    opts.log_dir = args.log_dir.clone();
    opts.set_mode = args.set_mode;
    opts.arm = args.arm;
    opts.takeoff_alt_m = args.takeoff_alt;
    if let Some(sim) = &vehicle.sim {
        // The bundled simulator starts landed and disarmed in STABILIZE: as a simulator it is
        // put into the plan's mode, armed and taken off without being asked (documented).
        opts.set_mode = true;
        opts.arm = true;
        opts.takeoff_alt_m = Some(args.takeoff_alt.unwrap_or(sim.takeoff_alt_m));
    }
    if let Some(a) = opts.takeoff_alt_m {
        if !(a > 0.0 && a <= 100.0) {
            bail!("--takeoff-alt {a} is out of range: allowed greater than 0 and at most 100 m");
        }
    }
    opts.time_scale = vehicle.time_scale;
    opts.link_check_s = args.link_check_s;
    opts.ignore_link_budget = args.ignore_link_budget;
    opts.capacity_bytes_per_s = vehicle.address.capacity_bytes_per_s();
    opts.vehicle_timeout = Duration::from_secs_f64(args.vehicle_timeout_s);
    opts.connection = connection;
    opts.extra = vehicle.extra.clone();
    Ok(opts)
}

/// Ok when the flight completed; otherwise the error naming why and where its data is.
fn outcome(first: &FlightResult) -> anyhow::Result<()> {
    match first.outcome {
        Outcome::Completed => Ok(()),
        _ => bail!(
            "flight {}: {} (data kept in {})",
            match first.outcome {
                Outcome::Refused => "refused to start",
                _ => "aborted",
            },
            first
                .abort_reason
                .as_ref()
                .map(|r| r.to_string())
                .unwrap_or_default(),
            first.run_dir.display()
        ),
    }
}

async fn fly_with_progress(
    opts: FlightOptions,
    link: Link,
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<mavid::link::Received>,
    shutdown: watch::Receiver<bool>,
    show: bool,
) -> anyhow::Result<FlightResult> {
    let (ptx, mut prx) = watch::channel(Progress::default());
    let bar_task = if show {
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {prefix:>14} [{bar:30}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(tokio::spawn(async move {
            while prx.changed().await.is_ok() {
                let p = prx.borrow().clone();
                let frac = if p.total_s > 0.0 {
                    (p.elapsed_s / p.total_s).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                bar.set_position((frac * 1000.0) as u64);
                bar.set_prefix(p.phase.clone());
                let quality = if p.quality.is_empty() {
                    String::new()
                } else {
                    format!(" · {}", p.quality.join(" · "))
                };
                bar.set_message(format!(
                    "{:.0} s left · {} ATTITUDE · {} lost · {} CRC{quality}",
                    (p.total_s - p.elapsed_s).max(0.0),
                    p.attitude_samples,
                    p.packets_lost,
                    p.crc_errors
                ));
            }
            bar.finish_and_clear();
        }))
    } else {
        drop(prx);
        None
    };
    let r = fly(opts, link, rx, Some(ptx), shutdown).await;
    if let Some(t) = bar_task {
        let _ = t.await;
    }
    Ok(r?)
}

/// One flight in `mavid fly --json` (keys in docs/fly.md; `link`, `stream`, `telemetry` and
/// `abort_reason` as in run.json).
#[derive(serde::Serialize)]
struct RunSummary<'a> {
    run_dir: String,
    outcome: RunOutcome,
    abort_reason: Option<&'a AbortRecord>,
    dataset_rows: Option<usize>,
    link: Option<&'a mavid::link::LinkStats>,
    stream: Option<&'a StreamRecord>,
    telemetry: Option<&'a TelemetryRecord>,
    link_budget: Option<&'a mavid::flight::budget::LinkBudget>,
    radio: Option<&'a mavid::flight::budget::RadioRecord>,
    quality: Option<&'a mavid::flight::gauge::QualityRecord>,
}

fn run_summary(r: &FlightResult) -> RunSummary<'_> {
    let end = r.record.end.as_ref();
    RunSummary {
        run_dir: r.run_dir.display().to_string(),
        outcome: r.record.outcome,
        abort_reason: end.and_then(|e| e.abort_reason.as_ref()),
        dataset_rows: r.dataset.as_ref().map(|d| d.len()),
        link: end.map(|e| &e.link),
        stream: end.map(|e| &e.stream),
        telemetry: end.map(|e| &e.telemetry),
        link_budget: end.and_then(|e| e.link_budget.as_ref()),
        radio: end.and_then(|e| e.radio.as_ref()),
        quality: end.map(|e| &e.quality),
    }
}

/// The link budget's line: rates achieved of those asked for, bytes per second, loss, gaps.
fn print_budget(b: &mavid::flight::budget::LinkBudget) {
    let hz = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
    let cap = match (b.capacity_bytes_per_s, b.downlink_use_pct, b.uplink_use_pct) {
        (Some(c), Some(d), Some(u)) => format!(" of {c:.0} B/s ({d:.0} % down, {u:.0} % up)"),
        _ => String::new(),
    };
    say!(
        "  link budget: {} — ATTITUDE {}/{} Hz, ATTITUDE_TARGET {}/{} Hz (achieved/asked), {:.0} B/s down, {:.0} B/s up{cap}, {:.1} % lost, ATTITUDE gaps p99 {:.0} ms",
        b.verdict,
        hz(b.achieved.attitude_hz),
        hz(b.requested.attitude_hz),
        hz(b.achieved.attitude_target_hz),
        hz(b.requested.attitude_target_hz),
        b.downlink_bytes_per_s,
        b.uplink_bytes_per_s,
        b.loss_pct,
        b.attitude_gap_p99_ms
    );
    for w in b.problems.iter().chain(&b.warnings) {
        say!("    {w}");
    }
}

/// Print the flights and the identification: the `--json` document or the text summary.
fn report(
    args: &Args,
    runs: &[FlightResult],
    ident: Option<&Result<glue::FlightIdentification, String>>,
    sim: Option<&serde_json::Value>,
) -> anyhow::Result<()> {
    let identification = match ident {
        None => serde_json::Value::Null,
        Some(Ok(v)) => serde_json::to_value(v)?,
        Some(Err(e)) => json!({"error": e}),
    };
    if args.json {
        let v = json!({
            "flight": run_summary(&runs[0]),
            "validation_flight": runs.get(1).map(run_summary),
            "identification": identification,
            "simulator": sim,
        });
        say!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for (i, r) in runs.iter().enumerate() {
        print_run(i, r);
    }
    print_identification(ident);
    Ok(())
}

/// Text summary of flight `i` (0: the flight, 1: the validation flight).
fn print_run(i: usize, r: &FlightResult) {
    let s = &r.stream;
    let l = &r.link;
    say!(
        "{} {}: {} — {}",
        if i == 0 {
            "flight"
        } else {
            "validation flight"
        },
        r.run_dir.display(),
        r.record.outcome.as_str(),
        r.abort_reason
            .as_ref()
            .map(|a| a.to_string())
            .unwrap_or_else(|| "plan flown to the end".into())
    );
    say!(
        "  setpoints: {} sent at {:.1} Hz (target {:.1} Hz), period error p50 {:.3} ms, p99 {:.3} ms",
        s.sent,
        s.achieved_rate_hz,
        s.target_rate_hz,
        s.period_error_p50_ms,
        s.period_error_p99_ms
    );
    say!(
        "  link: {} frames in, {} out, {} lost by sequence gaps, {} CRC errors, {} bad signatures, {} unsigned dropped, {} from other systems ignored",
        l.frames_received,
        l.frames_sent,
        l.packets_lost,
        l.crc_errors,
        l.bad_signatures,
        l.unsigned_rejected,
        l.other_systems_ignored
    );
    if let Some(b) = r.record.end.as_ref().and_then(|e| e.link_budget.as_ref()) {
        print_budget(b);
    }
    if let Some(d) = &r.dataset {
        say!("  dataset.csv: {} rows at {:.3} s", d.len(), d.sample_time);
    }
    for v in r.record.end.iter().flat_map(|e| &e.quality.verdicts) {
        say!("  data quality: {}", v.text);
    }
}

/// Text summary of the identification: model file, free-run VAF, report file, or the failure.
fn print_identification(ident: Option<&Result<glue::FlightIdentification, String>>) {
    match ident {
        Some(Ok(v)) => {
            say!("model: {}", v.model_file);
            let parts: Vec<String> = v
                .outputs
                .iter()
                .zip(&v.free_run_vaf_pct)
                .map(|(o, f)| {
                    if v.not_excited.iter().any(|n| n == o) {
                        format!("{o} {f:.2} % (its setpoint, not excited)")
                    } else {
                        format!("{o} {f:.2} %")
                    }
                })
                .collect();
            say!(
                "  free-run VAF on {} (from x0 = {}): {}",
                v.validated_on,
                v.x0.as_str(),
                parts.join(", ")
            );
            for w in v.data_warnings.iter().chain(&v.baseline_warnings) {
                say!("  warning: {w}");
            }
            say!("report: {}", v.report_file);
        }
        Some(Err(e)) => say!("identification failed: {e}"),
        None => {}
    }
}
