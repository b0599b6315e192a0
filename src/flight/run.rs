//! The flight itself: the phase state machine that drives a plan against one vehicle.
//!
//! ```text
//! WaitVehicle ─▶ RequestStreams ─▶ Configure (only with --set-mode/--arm) ─▶ Takeoff (only
//!   with --takeoff-alt) ─▶ CheckState ─▶ CaptureTrim ─▶ SettleBefore ─▶ Excite ─▶ SettleAfter
//!   ─▶ HandBack ─▶ Done
//!          any phase ─▶ AbortHold (level, holding setpoint; silent on pilot takeover) ─▶ Aborted
//! ```
//!
//! Tasks: the link's receiver task (socket → decoded messages), the 1 Hz heartbeat task, the
//! setpoint streamer thread (drift-free, on the vehicle clock), and this state machine, which
//! consumes every telemetry message: it feeds the vehicle clock, runs the safety monitor on
//! every sample, records the samples, and moves between phases.
//!
//! The setpoint is a pure function of vehicle time once the schedule starts: trim during the
//! settle phases, trim + plan offsets during the excitation, level (roll = pitch = 0, trim yaw,
//! hover thrust) during hand-back and after an abort.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavid_excitation::Plan;
use mavlink::dialects::ardupilotmega::{MavAutopilot, MavCmd};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{mpsc, watch};

use super::clock::{fit_line, ClockAlignment, VehicleClock};
use super::recorder::{self, CommandRecord, Recording};
use super::safety::{AbortReason, Envelope, SafetyMonitor};
use crate::data::tlog::TlogWriter;
use crate::data::Dataset;
use crate::link::stream::attitude_setpoint;
use crate::link::telemetry::mode_number;
use crate::link::{
    Link, LinkError, LinkStats, Received, StreamStats, Streamer, Telemetry, Tick, VehicleStatus,
};

/// The phases of a flight, in order (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for the vehicle's HEARTBEAT and first ATTITUDE.
    WaitVehicle,
    /// Asking for ATTITUDE / ATTITUDE_TARGET rates (MAV_CMD_SET_MESSAGE_INTERVAL).
    RequestStreams,
    /// Mode change and arming (only when asked).
    Configure,
    /// Taking off to `--takeoff-alt` and waiting until the climb has settled (only when asked).
    Takeoff,
    /// Refusing to start unless the vehicle is in the plan's mode (and armed if required).
    CheckState,
    /// Averaging the current attitude into the trim.
    CaptureTrim,
    /// Holding trim before the excitation.
    SettleBefore,
    /// Trim + excitation offsets.
    Excite,
    /// Holding trim after the excitation.
    SettleAfter,
    /// Level, holding setpoint before handing the vehicle back.
    HandBack,
    /// Level, holding setpoint after an abort (silent after pilot takeover).
    AbortHold,
    /// The flight ended (completed or aborted).
    Done,
}

/// One logged phase transition.
#[derive(Debug, Clone, Serialize)]
pub struct Transition {
    /// Phase entered.
    pub phase: Phase,
    /// Vehicle time at entry, s (estimated).
    pub t_boot_s: f64,
    /// Ground time at entry, s since the link opened.
    pub t_gcs_s: f64,
}

/// Trim captured before the excitation: the attitude the offsets are added to.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Trim {
    /// Mean roll over the capture window, rad.
    pub roll: f64,
    /// Mean pitch, rad.
    pub pitch: f64,
    /// Circular mean yaw, rad.
    pub yaw: f64,
    /// Thrust sent throughout (the plan's hover thrust), 0..1.
    pub thrust: f64,
}

/// Settings of a flight besides the plan.
#[derive(Debug, Clone)]
pub struct FlightOptions {
    /// The checked plan.
    pub plan: Plan,
    /// Where it was read from (for run.json).
    pub plan_file: Option<PathBuf>,
    /// Parent of the run folders (`logs`).
    pub log_dir: PathBuf,
    /// Send MAV_CMD_DO_SET_MODE to the plan's mode first.
    pub set_mode: bool,
    /// Send MAV_CMD_COMPONENT_ARM_DISARM first.
    pub arm: bool,
    /// Take off to this height (m) with MAV_CMD_NAV_TAKEOFF and wait for the climb to end
    /// before capturing trim (None: the vehicle is already flying).
    pub takeoff_alt_m: Option<f64>,
    /// Vehicle seconds per ground second (1 for real vehicles; the sim's speed).
    pub time_scale: f64,
    /// How long to wait for the vehicle (wall time).
    pub vehicle_timeout: Duration,
    /// Trim capture length, vehicle s.
    pub trim_capture_s: f64,
    /// Level hold at the end or after an abort, vehicle s.
    pub hand_back_s: f64,
    /// ATTITUDE / ATTITUDE_TARGET rate to request, Hz.
    pub telemetry_rate_hz: f64,
    /// Tries and wait per try for each command.
    pub command_tries: u32,
    /// Wait per command try (wall).
    pub command_timeout: Duration,
    /// Description of the connection (`udpin:...`, `sim`), for run.json.
    pub connection: String,
    /// Anything else to record under `extra` in run.json (e.g. simulator settings).
    pub extra: serde_json::Value,
}

impl FlightOptions {
    /// Defaults for a plan: log into `logs/`, no mode change, no arming, time scale 1.
    pub fn new(plan: Plan) -> FlightOptions {
        let rate = plan.raw.setpoint_rate_hz.max(50.0);
        FlightOptions {
            plan,
            plan_file: None,
            log_dir: PathBuf::from("logs"),
            set_mode: false,
            arm: false,
            takeoff_alt_m: None,
            time_scale: 1.0,
            vehicle_timeout: Duration::from_secs(10),
            trim_capture_s: 1.0,
            hand_back_s: 1.0,
            telemetry_rate_hz: rate,
            command_tries: 3,
            command_timeout: Duration::from_millis(1500),
            connection: String::new(),
            extra: serde_json::Value::Null,
        }
    }
}

/// Live state for a progress display.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Progress {
    /// Current phase (snake_case name).
    pub phase: String,
    /// Vehicle seconds into the schedule (settle-before start = 0).
    pub elapsed_s: f64,
    /// Length of the schedule, vehicle s.
    pub total_s: f64,
    /// Packets lost so far.
    pub packets_lost: u64,
    /// CRC errors so far.
    pub crc_errors: u64,
    /// ATTITUDE messages received so far.
    pub attitude_samples: u64,
}

/// How a flight ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The whole plan was flown.
    Completed,
    /// Stopped early; the reason is in `abort_reason`.
    Aborted,
    /// Refused to start (vehicle not ready); nothing was excited.
    Refused,
}

/// What a flight produced.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// The run folder.
    pub run_dir: PathBuf,
    /// How it ended.
    pub outcome: Outcome,
    /// Why, when not completed.
    pub abort_reason: Option<AbortReason>,
    /// The dataset written to `dataset.csv` (None when nothing was recorded).
    pub dataset: Option<Dataset>,
    /// The contents of `run.json`.
    pub run_json: serde_json::Value,
    /// Link statistics.
    pub link: LinkStats,
    /// Setpoint stream statistics.
    pub stream: StreamStats,
}

/// Failures that leave no flight to report.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The run folder or its files could not be created.
    #[error("cannot write the run folder {path}: {source}")]
    RunFolder {
        /// The folder.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// No vehicle answered.
    #[error(
        "no vehicle heard on {connection} within {waited_s:.1} s ({datagrams} datagrams, {frames} frames from the target): check the address/port, that the vehicle sends HEARTBEAT and ATTITUDE, and the signing key"
    )]
    NoVehicle {
        /// Connection description.
        connection: String,
        /// How long we waited, s.
        waited_s: f64,
        /// Datagrams received at all.
        datagrams: u64,
        /// Frames accepted from a target.
        frames: u64,
    },
    /// A link failure.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// What the streamer thread sends.
#[derive(Debug, Clone, Copy)]
enum StreamMode {
    /// Nothing.
    Silent,
    /// The fixed setpoint (trim during start-up checks, or level after an abort).
    Hold(Trim, u8),
    /// The plan's schedule starting at vehicle time `start` (settle-before start).
    Schedule { start: f64 },
}

struct StreamShared {
    mode: StreamMode,
    clock: VehicleClock,
    commands: Vec<CommandRecord>,
    trim: Trim,
    target: (u8, u8),
}

/// Vehicle seconds of level setpoints streamed before PX4 is asked for OFFBOARD (it needs more
/// than 2 Hz for over 1 s, docs/fly.md).
const PRE_STREAM_S: f64 = 1.5;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The setpoint of the schedule at vehicle time `t_boot` (phase, roll, pitch, yaw, thrust).
fn scheduled(plan: &Plan, trim: &Trim, start: f64, t_boot: f64) -> (u8, Trim) {
    let r = &plan.raw;
    let t = t_boot - start;
    let ex = t - r.settle_before_s;
    if t < r.settle_before_s {
        (0, *trim)
    } else if ex <= r.excite_s {
        let o = plan.offsets(ex);
        (
            1,
            Trim {
                roll: trim.roll + o.roll,
                pitch: trim.pitch + o.pitch,
                yaw: trim.yaw + o.yaw,
                thrust: (trim.thrust + o.thrust).clamp(0.0, 1.0),
            },
        )
    } else if ex <= r.excite_s + r.settle_after_s {
        (2, *trim)
    } else {
        (3, level(trim))
    }
}

fn level(trim: &Trim) -> Trim {
    Trim {
        roll: 0.0,
        pitch: 0.0,
        ..*trim
    }
}

fn circular_mean(angles: &[f64]) -> f64 {
    let (s, c) = angles
        .iter()
        .fold((0.0, 0.0), |(s, c), a| (s + a.sin(), c + a.cos()));
    s.atan2(c)
}

struct Flight<'a> {
    opts: FlightOptions,
    link: Link,
    rx: &'a mut mpsc::UnboundedReceiver<Received>,
    shared: Arc<Mutex<StreamShared>>,
    monitor: SafetyMonitor,
    recording: Recording,
    transitions: Vec<Transition>,
    phase: Phase,
    vehicle: Option<VehicleStatus>,
    vehicle_at_start: Option<VehicleStatus>,
    height: Option<(f64, f64, f64)>,
    progress: Option<watch::Sender<Progress>>,
    shutdown: watch::Receiver<bool>,
    /// False once the operator's stop has been acted on (or no stop can come any more): the
    /// abort hold that follows must not be cut short by the same Ctrl-C.
    shutdown_armed: bool,
    /// The level setpoint streamed before the schedule, for a mode that needs a stream before
    /// it can be entered (PX4 OFFBOARD); the schedule takes this streamer over.
    pre_stream: Option<Streamer>,
    notes: Vec<String>,
    schedule_start: Option<f64>,
    stats_at_start: LinkStats,
    /// The highest [`Received::index`] handled so far.
    last_frame: u64,
}

/// Fly `opts.plan` on an open `link` (with its message channel, which can be reused for a
/// further flight). Creates the run folder, records everything, and returns how it ended; an
/// abort is a normal result, not an error. `shutdown` becoming true aborts cleanly (Ctrl-C).
pub async fn fly(
    opts: FlightOptions,
    link: Link,
    rx: &mut mpsc::UnboundedReceiver<Received>,
    progress: Option<watch::Sender<Progress>>,
    shutdown: watch::Receiver<bool>,
) -> Result<FlightResult, FlightError> {
    let started_us = crate::link::connection::unix_time_us();
    let run_dir = recorder::create_run_dir(&opts.log_dir, opts.plan.name(), started_us / 1_000_000)
        .map_err(|e| FlightError::RunFolder {
            path: opts.log_dir.display().to_string(),
            source: e,
        })?;
    let tlog =
        TlogWriter::create(&run_dir.join("run.tlog")).map_err(|e| FlightError::RunFolder {
            path: run_dir.display().to_string(),
            source: e,
        })?;
    let stats_at_start = link.attach_tlog(tlog);
    let (hb_stop_tx, hb_stop_rx) = watch::channel(false);
    let heartbeat = link.spawn_heartbeat(hb_stop_rx);
    let shared = Arc::new(Mutex::new(StreamShared {
        mode: StreamMode::Silent,
        clock: VehicleClock::new(opts.time_scale),
        commands: Vec::new(),
        trim: Trim::default(),
        target: (1, 1),
    }));
    let envelope = Envelope::from_plan(&opts.plan.raw.safety);
    let mut f = Flight {
        opts,
        link: link.clone(),
        rx,
        shared,
        monitor: SafetyMonitor::new(envelope),
        recording: Recording::default(),
        transitions: Vec::new(),
        phase: Phase::WaitVehicle,
        vehicle: None,
        vehicle_at_start: None,
        height: None,
        progress,
        shutdown,
        shutdown_armed: true,
        pre_stream: None,
        notes: Vec::new(),
        schedule_start: None,
        last_frame: stats_at_start.frames_received,
        stats_at_start,
    };
    let result = f.execute(&run_dir, started_us).await;
    let _ = hb_stop_tx.send(true);
    let _ = heartbeat.await;
    result
}

impl Flight<'_> {
    fn vehicle_now(&self) -> f64 {
        lock(&self.shared).clock.now(Instant::now())
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        let t_boot_s = self.vehicle_now();
        let t_gcs_s = self.link.gcs_time(Instant::now());
        tracing::info!("phase {phase:?} at vehicle t = {t_boot_s:.3} s");
        self.transitions.push(Transition {
            phase,
            t_boot_s,
            t_gcs_s,
        });
        self.report_progress();
    }

    fn report_progress(&self) {
        if let Some(p) = &self.progress {
            let st = self.link.stats().since(&self.stats_at_start);
            let elapsed = self
                .schedule_start
                .map(|s| (self.vehicle_now() - s).max(0.0))
                .unwrap_or(0.0);
            let name = serde_json::to_value(self.phase)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            let _ = p.send(Progress {
                phase: name,
                elapsed_s: elapsed,
                total_s: self.opts.plan.total_s() + self.opts.hand_back_s,
                packets_lost: st.packets_lost,
                crc_errors: st.crc_errors,
                attitude_samples: self.recording.attitude.len() as u64,
            });
        }
    }

    /// Handle one message: clock, safety, recording. Returns an abort reason if the envelope
    /// was left or the pilot took over (the latter only once the schedule runs).
    fn handle(&mut self, r: Received) -> Option<AbortReason> {
        self.last_frame = self.last_frame.max(r.index);
        let t_gcs = self.link.gcs_time(r.at);
        match r.telemetry? {
            Telemetry::Attitude(a) => {
                lock(&self.shared).clock.observe(a.time_boot_s, r.at);
                self.recording.attitude.push((t_gcs, a));
                let abort = self.monitor.check_attitude(&a, r.at);
                if self.schedule_start.is_some() {
                    abort
                } else {
                    None
                }
            }
            Telemetry::AttitudeTarget(t) => {
                self.recording.targets.push(t);
                None
            }
            Telemetry::Heartbeat(h) => {
                let check = if self.schedule_start.is_some() {
                    let ap = &self.opts.plan.raw.autopilot;
                    self.monitor.check_heartbeat(&h, &ap.mode, ap.require_armed)
                } else {
                    None
                };
                self.vehicle = Some(h);
                check
            }
            Telemetry::StatusText(s) => {
                tracing::info!("vehicle: {s}");
                None
            }
            Telemetry::Position {
                time_boot_s,
                height,
                climb_rate,
            } => {
                self.height = Some((time_boot_s, height, climb_rate));
                None
            }
            Telemetry::CommandAck { .. } => None,
        }
    }

    /// Pump messages and timers for `wall` time or until `done` says so. Returns an abort.
    async fn pump_until(
        &mut self,
        wall: Option<Duration>,
        mut done: impl FnMut(&mut Self) -> bool,
        check_link: bool,
    ) -> Result<(), AbortReason> {
        let deadline = wall.map(|w| tokio::time::Instant::now() + w);
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        let mut last_progress = Instant::now();
        loop {
            if done(self) {
                return Ok(());
            }
            if let Some(d) = deadline {
                if tokio::time::Instant::now() >= d {
                    return Ok(());
                }
            }
            tokio::select! {
                m = self.rx.recv() => match m {
                    Some(r) => if let Some(a) = self.handle(r) { return Err(a); },
                    None => return Err(AbortReason::LinkLost { silent_s: 0.0, timeout_s: self.monitor.envelope.link_timeout.as_secs_f64() }),
                },
                _ = tick.tick() => {
                    if check_link {
                        if let Some(a) = self.monitor.check_link(Instant::now()) { return Err(a); }
                    }
                    if let Some(e) = self.link.tlog_error() {
                        return Err(AbortReason::GroundStation { message: format!("run.tlog: {e}") });
                    }
                    if last_progress.elapsed() > Duration::from_millis(100) {
                        last_progress = Instant::now();
                        self.report_progress();
                    }
                }
                r = self.shutdown.changed(), if self.shutdown_armed => {
                    if *self.shutdown.borrow() {
                        self.shutdown_armed = false;
                        return Err(AbortReason::Operator);
                    }
                    if r.is_err() {
                        // The Ctrl-C listener is gone without a stop: none can come.
                        self.shutdown_armed = false;
                    }
                }
            }
        }
    }

    async fn execute(
        &mut self,
        run_dir: &std::path::Path,
        started_us: u64,
    ) -> Result<FlightResult, FlightError> {
        self.enter(Phase::WaitVehicle);
        let wait = self.opts.vehicle_timeout;
        let t0 = Instant::now();
        let waited = self
            .pump_until(
                Some(wait),
                |f| f.vehicle.is_some() && lock(&f.shared).clock.is_synced(),
                false,
            )
            .await;
        if self.vehicle.is_none() || !lock(&self.shared).clock.is_synced() {
            let st = self.link.stats();
            let reason = match waited {
                Err(a) => a,
                Ok(()) => AbortReason::VehicleNotReady {
                    message: "no vehicle heard".into(),
                },
            };
            let res = self.finish(
                run_dir,
                started_us,
                None,
                Outcome::Refused,
                Some(reason.clone()),
            );
            if reason == AbortReason::Operator {
                return res;
            }
            return Err(FlightError::NoVehicle {
                connection: self.opts.connection.clone(),
                waited_s: t0.elapsed().as_secs_f64(),
                datagrams: st.datagrams_received,
                frames: st.frames_received,
            });
        }
        if let Some(t) = self.link.target() {
            lock(&self.shared).target = t;
        }
        self.vehicle_at_start = self.vehicle.clone();
        self.write_progress_json(run_dir, started_us);

        match self.prepare().await {
            Ok(()) => {}
            Err(reason) => {
                let outcome = if matches!(reason, AbortReason::VehicleNotReady { .. }) {
                    Outcome::Refused
                } else {
                    Outcome::Aborted
                };
                self.abort_hold(&reason).await;
                return self.finish(run_dir, started_us, None, outcome, Some(reason));
            }
        }

        // The schedule: settle-before, excite, settle-after, hand-back — all vehicle time.
        let start = self.vehicle_now();
        self.schedule_start = Some(start);
        let streamer = match self.pre_stream.take() {
            // The same thread goes on from the level hold into the schedule: no gap the
            // vehicle's offboard-loss failsafe could see.
            Some(s) => {
                lock(&self.shared).mode = StreamMode::Schedule { start };
                s
            }
            None => self.start_streamer(StreamMode::Schedule { start }),
        };
        let r = self.opts.plan.raw.clone();
        let marks = [
            (Phase::Excite, r.settle_before_s),
            (Phase::SettleAfter, r.settle_before_s + r.excite_s),
            (
                Phase::HandBack,
                r.settle_before_s + r.excite_s + r.settle_after_s,
            ),
        ];
        self.enter(Phase::SettleBefore);
        let end = start + self.opts.plan.total_s() + self.opts.hand_back_s;
        let mut abort = None;
        for (next, at) in marks {
            let until = start + at;
            if let Err(a) = self
                .pump_until(None, |f| f.vehicle_now() >= until, true)
                .await
            {
                abort = Some(a);
                break;
            }
            self.enter(next);
        }
        if abort.is_none() {
            if let Err(a) = self
                .pump_until(None, |f| f.vehicle_now() >= end, true)
                .await
            {
                abort = Some(a);
            }
        }
        let stream_stats = match &abort {
            None => streamer.stop(),
            Some(reason) => {
                tracing::warn!("abort: {reason}");
                self.hold_level_after_abort(reason).await;
                streamer.stop()
            }
        };
        let outcome = if abort.is_some() {
            Outcome::Aborted
        } else {
            Outcome::Completed
        };
        self.finish(run_dir, started_us, Some(stream_stats), outcome, abort)
    }

    /// Start the setpoint thread. Tick `n` is due when the vehicle clock reaches
    /// `t_start + n / setpoint_rate_hz` (vehicle time), converted to a ground instant with the
    /// current clock estimate at each tick.
    fn start_streamer(&self, mode: StreamMode) -> Streamer {
        let t_start = {
            let mut s = lock(&self.shared);
            s.mode = mode;
            s.clock.now(Instant::now())
        };
        let period_v = 1.0 / self.opts.plan.raw.setpoint_rate_hz;
        let period = Duration::from_secs_f64(period_v / self.opts.time_scale);
        let shared = self.shared.clone();
        let shared_due = self.shared.clone();
        let plan = self.opts.plan.clone();
        let link = self.link.clone();
        let due = move |n: u64| {
            let s = lock(&shared_due);
            s.clock
                .instant_of(t_start + n as f64 * period_v)
                .unwrap_or_else(Instant::now)
        };
        Streamer::spawn_scheduled(link.clone(), period, due, move |_, at| {
            let mut s = lock(&shared);
            let t_boot = s.clock.now(at);
            let (phase, sp) = match s.mode {
                StreamMode::Silent => return Tick::Skip,
                StreamMode::Hold(t, phase) => (phase, t),
                StreamMode::Schedule { start } => scheduled(&plan, &s.trim, start, t_boot),
            };
            let t_gcs = link.gcs_time(at);
            s.commands.push(CommandRecord {
                t_boot,
                t_gcs,
                roll: sp.roll,
                pitch: sp.pitch,
                yaw: sp.yaw,
                thrust: sp.thrust,
                phase,
            });
            let ms = (t_boot * 1e3).clamp(0.0, f64::from(u32::MAX)) as u32;
            Tick::Send(Box::new(attitude_setpoint(
                s.target, ms, sp.roll, sp.pitch, sp.yaw, sp.thrust,
            )))
        })
    }

    /// Everything before the schedule: stream rates, trim, mode/arming, state check.
    async fn prepare(&mut self) -> Result<(), AbortReason> {
        self.enter(Phase::RequestStreams);
        let interval_us = 1e6 / self.opts.telemetry_rate_hz;
        for (id, name) in [(30.0, "ATTITUDE"), (83.0, "ATTITUDE_TARGET")] {
            let r = self
                .command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id, interval_us as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
                .await?;
            if let Err(e) = r {
                let note =
                    format!("{name} rate request: {e}; continuing with the vehicle's own rate");
                tracing::warn!("{note}");
                self.notes.push(note);
            }
        }
        let ap = self.opts.plan.raw.autopilot.clone();
        let autopilot = self.vehicle.as_ref().map(|v| v.autopilot);
        // PX4's OFFBOARD is entered (and armed in) only with a setpoint stream running, and a
        // take-off switches PX4 to AUTO.TAKEOFF: so arm, take off, start the level stream, and
        // switch to OFFBOARD last. ArduCopter: mode, arm, take-off (it takes off in GUIDED).
        let needs_stream =
            autopilot == Some(MavAutopilot::MAV_AUTOPILOT_PX4) && ap.mode == "OFFBOARD";
        let set_mode = self.opts.set_mode && ap.mode != "ANY";
        if set_mode || self.opts.arm {
            self.enter(Phase::Configure);
        }
        if set_mode && !needs_stream {
            self.set_plan_mode(&ap.mode).await?;
        }
        if self.opts.arm {
            if needs_stream && self.vehicle.as_ref().is_some_and(|v| v.mode == ap.mode) {
                self.start_pre_stream().await?;
            }
            self.command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await?
            .map_err(|e| AbortReason::VehicleNotReady {
                message: format!("--arm: {e}"),
            })?;
        }
        if let Some(alt) = self.opts.takeoff_alt_m {
            self.takeoff(alt).await?;
        }
        if set_mode && needs_stream {
            if self.phase != Phase::Configure {
                self.enter(Phase::Configure); // back from the take-off
            }
            // After a take-off the heading may have changed: restart the hold at the new one.
            if let Some(s) = self.pre_stream.take() {
                s.stop();
            }
            self.start_pre_stream().await?;
            self.set_plan_mode(&ap.mode).await?;
        }

        self.enter(Phase::CheckState);
        let ap = self.opts.plan.raw.autopilot.clone();
        let ok = |f: &mut Self| {
            f.vehicle.as_ref().is_some_and(|v| {
                (ap.mode == "ANY" || v.mode == ap.mode) && (!ap.require_armed || v.armed)
            })
        };
        // Give a fresh heartbeat up to 3 s (mode changes show in the next one).
        self.pump_until(Some(Duration::from_secs(3)), ok, true)
            .await?;
        if !ok(self) {
            let (mode, armed) = self
                .vehicle
                .as_ref()
                .map(|v| (v.mode.clone(), v.armed))
                .unwrap_or_default();
            let mut what = Vec::new();
            if ap.mode != "ANY" && mode != ap.mode {
                what.push(format!(
                    "in mode {mode}, the plan needs {} (switch it, or pass --set-mode)",
                    ap.mode
                ));
            }
            if ap.require_armed && !armed {
                what.push(
                    "disarmed, the plan needs it armed and flying (arm it, or pass --arm)"
                        .to_string(),
                );
            }
            return Err(AbortReason::VehicleNotReady {
                message: format!("vehicle is {}", what.join("; ")),
            });
        }
        self.enter(Phase::CaptureTrim);
        let from = self.recording.attitude.len();
        let until = self.vehicle_now() + self.opts.trim_capture_s;
        let wall = Duration::from_secs_f64(
            self.opts.trim_capture_s / self.opts.time_scale.max(1e-3) + 2.0,
        );
        self.pump_until(Some(wall), |f| f.vehicle_now() >= until, true)
            .await?;
        let window: Vec<_> = self.recording.attitude[from..]
            .iter()
            .map(|(_, a)| *a)
            .collect();
        if window.is_empty() {
            return Err(AbortReason::VehicleNotReady {
                message: "no ATTITUDE during trim capture".into(),
            });
        }
        let n = window.len() as f64;
        let trim = Trim {
            roll: window.iter().map(|a| a.roll).sum::<f64>() / n,
            pitch: window.iter().map(|a| a.pitch).sum::<f64>() / n,
            yaw: circular_mean(&window.iter().map(|a| a.yaw).collect::<Vec<_>>()),
            thrust: self.opts.plan.raw.autopilot.hover_thrust,
        };
        let half = self.monitor.envelope.max_tilt / 2.0;
        if trim.roll.abs() > half || trim.pitch.abs() > half {
            return Err(AbortReason::VehicleNotReady {
                message: format!(
                    "vehicle not near level: trim roll {:.1}°, pitch {:.1}° (more than half of max_tilt_deg); level it first",
                    trim.roll.to_degrees(),
                    trim.pitch.to_degrees()
                ),
            });
        }
        lock(&self.shared).trim = trim;

        Ok(())
    }

    /// MAV_CMD_DO_SET_MODE to the plan's mode `name` (custom mode; PX4 takes the main mode).
    async fn set_plan_mode(&mut self, name: &str) -> Result<(), AbortReason> {
        let autopilot = self.vehicle.as_ref().map(|v| v.autopilot);
        let Some(number) = autopilot.and_then(|a| mode_number(a, name)) else {
            return Err(AbortReason::VehicleNotReady {
                message: format!("this autopilot has no mode {name}"),
            });
        };
        let p2 = if (number >> 16) > 0 {
            (number >> 16) as f32
        } else {
            number as f32
        };
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, p2, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await?
        .map_err(|e| AbortReason::VehicleNotReady {
            message: format!("--set-mode {name}: {e}"),
        })
    }

    /// NAV_TAKEOFF to `alt` m, then wait (vehicle time) until the height is within 0.2 m of it
    /// and the climb rate below 0.2 m/s for 1 s.
    async fn takeoff(&mut self, alt: f64) -> Result<(), AbortReason> {
        self.enter(Phase::Takeoff);
        let interval = 1e6 / 10.0;
        if let Err(e) = self
            .command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [32.0, interval as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await?
        {
            self.notes
                .push(format!("LOCAL_POSITION_NED rate request: {e}"));
        }
        if let Err(e) = self
            .command(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, alt as f32],
            )
            .await?
        {
            self.notes.push(format!(
                "takeoff command: {e}; waiting for the climb anyway"
            ));
        }
        let mut settled_since: Option<f64> = None;
        let limit = Duration::from_secs_f64((30.0 + 3.0 * alt) / self.opts.time_scale.max(1e-3));
        self.pump_until(
            Some(limit),
            |f| match f.height {
                Some((t, h, c)) if (h - alt).abs() < 0.2 && c.abs() < 0.2 => {
                    let since = *settled_since.get_or_insert(t);
                    t - since >= 1.0
                }
                _ => {
                    settled_since = None;
                    false
                }
            },
            true,
        )
        .await?;
        match self.height {
            Some((_, h, _)) if (h - alt).abs() < 0.2 => Ok(()),
            h => Err(AbortReason::VehicleNotReady {
                message: format!(
                    "takeoff to {alt} m did not settle (height now {}); check the vehicle accepts NAV_TAKEOFF in this mode",
                    h.map(|(_, h, _)| format!("{h:.2} m"))
                        .unwrap_or_else(|| "unknown: no LOCAL_POSITION_NED".into())
                ),
            }),
        }
    }

    /// A command with ack and retry while still pumping telemetry (safety stays live).
    async fn command(
        &mut self,
        cmd: MavCmd,
        params: [f32; 7],
    ) -> Result<Result<(), LinkError>, AbortReason> {
        let link = self.link.clone();
        let (tries, timeout) = (self.opts.command_tries, self.opts.command_timeout);
        let task =
            tokio::spawn(async move { link.command_long(cmd, params, tries, timeout).await });
        let mut task = Some(task);
        let mut result = None;
        let slot = &mut result;
        self.pump_until(
            None,
            |_| {
                if let Some(t) = task.as_ref() {
                    if t.is_finished() {
                        *slot = task.take();
                        return true;
                    }
                }
                false
            },
            true,
        )
        .await?;
        match result {
            Some(t) => Ok(t.await.unwrap_or(Err(LinkError::Closed))),
            None => Ok(Err(LinkError::Closed)),
        }
    }

    async fn abort_hold(&mut self, reason: &AbortReason) {
        tracing::warn!("abort before excitation: {reason}");
        // Nothing was streamed unless a pre-stream runs (PX4 OFFBOARD): then it holds the level
        // setpoint for the hand-back time and stops, as after an abort in the schedule.
        match self.pre_stream.take() {
            None => self.enter(Phase::AbortHold),
            Some(streamer) => {
                self.hold_level_after_abort(reason).await;
                streamer.stop();
            }
        }
    }

    /// On a running streamer after an abort: the level, holding setpoint (roll = pitch = 0, the
    /// trim's heading, hover thrust) for the hand-back time — or silence at once after a pilot
    /// takeover (the pilot has the vehicle).
    async fn hold_level_after_abort(&mut self, reason: &AbortReason) {
        let silent = matches!(reason, AbortReason::PilotTakeover { .. });
        {
            let mut s = lock(&self.shared);
            s.mode = if silent {
                StreamMode::Silent
            } else {
                StreamMode::Hold(level(&s.trim), 3)
            };
        }
        self.enter(Phase::AbortHold);
        if !silent {
            let hold_until = self.vehicle_now() + self.opts.hand_back_s;
            let wall =
                Duration::from_secs_f64(self.opts.hand_back_s / self.opts.time_scale.max(1e-3));
            let _ = self
                .pump_until(
                    Some(wall + Duration::from_millis(200)),
                    |f| f.vehicle_now() >= hold_until,
                    false,
                )
                .await;
        }
    }

    /// Start streaming the level setpoint (roll = pitch = 0, the current heading, hover thrust)
    /// and keep it up for [`PRE_STREAM_S`] of vehicle time: PX4 accepts OFFBOARD, or arming in
    /// it, only after a setpoint stream of more than 2 Hz has run for over a second.
    async fn start_pre_stream(&mut self) -> Result<(), AbortReason> {
        if self.pre_stream.is_some() {
            return Ok(());
        }
        let yaw = self
            .recording
            .attitude
            .last()
            .map(|(_, a)| a.yaw)
            .unwrap_or(0.0);
        let hold = Trim {
            roll: 0.0,
            pitch: 0.0,
            yaw,
            thrust: self.opts.plan.raw.autopilot.hover_thrust,
        };
        lock(&self.shared).trim = hold;
        self.pre_stream = Some(self.start_streamer(StreamMode::Hold(hold, 0)));
        let until = self.vehicle_now() + PRE_STREAM_S;
        let wall = Duration::from_secs_f64(PRE_STREAM_S / self.opts.time_scale.max(1e-3) + 2.0);
        self.pump_until(Some(wall), |f| f.vehicle_now() >= until, true)
            .await
    }

    fn alignment(&self) -> ClockAlignment {
        let x: Vec<f64> = self
            .recording
            .attitude
            .iter()
            .map(|(_, a)| a.time_boot_s)
            .collect();
        let y: Vec<f64> = self.recording.attitude.iter().map(|(g, _)| *g).collect();
        let (a, b, rms) = fit_line(&x, &y).unwrap_or((0.0, 1.0 / self.opts.time_scale, 0.0));
        ClockAlignment {
            method: "vehicle time = last ATTITUDE.time_boot_ms + scale × ground time since its arrival; t_gcs from a least-squares line over all ATTITUDE arrivals".into(),
            configured_scale: self.opts.time_scale,
            measured_scale: lock(&self.shared).clock.measured_scale().unwrap_or(f64::NAN),
            gcs_offset_s: a,
            gcs_per_boot: b,
            fit_residual_rms_ms: rms * 1e3,
        }
    }

    fn base_json(&self, started_us: u64) -> serde_json::Value {
        let plan = &self.opts.plan;
        let v = self.vehicle_at_start.as_ref().or(self.vehicle.as_ref());
        json!({
            "schema_version": 1,
            "mavid_version": env!("CARGO_PKG_VERSION"),
            "started_utc": recorder::utc_iso(started_us),
            "connection": self.opts.connection,
            "plan": {
                "name": plan.name(),
                "file": self.opts.plan_file.as_ref().map(|p| p.display().to_string()),
                "seed": plan.raw.seed,
                "definition": serde_json::to_value(&plan.raw).unwrap_or_default(),
            },
            "gcs": {"system_id": 255, "component_id": 190},
            "vehicle": v.map(|v| json!({
                "system_id": v.system_id,
                "component_id": v.component_id,
                "autopilot": format!("{:?}", v.autopilot),
                "mav_type": format!("{:?}", v.mav_type),
                "mode_at_start": v.mode,
                "armed_at_start": v.armed,
            })),
            "options": {
                "set_mode": self.opts.set_mode,
                "arm": self.opts.arm,
                "time_scale": self.opts.time_scale,
                "trim_capture_s": self.opts.trim_capture_s,
                "hand_back_s": self.opts.hand_back_s,
                "telemetry_rate_hz": self.opts.telemetry_rate_hz,
            },
            "extra": self.opts.extra,
        })
    }

    fn write_progress_json(&self, run_dir: &std::path::Path, started_us: u64) {
        let mut v = self.base_json(started_us);
        v["outcome"] = json!("in_progress");
        if let Err(e) = recorder::write_json(&run_dir.join("run.json"), &v) {
            tracing::error!("cannot write run.json: {e}");
        }
    }

    fn finish(
        &mut self,
        run_dir: &std::path::Path,
        started_us: u64,
        stream: Option<StreamStats>,
        outcome: Outcome,
        abort: Option<AbortReason>,
    ) -> Result<FlightResult, FlightError> {
        self.enter(Phase::Done);
        let commands = std::mem::take(&mut lock(&self.shared).commands);
        self.recording.commands = commands;
        let (_tlog, stats_at_end) = self.link.detach_tlog();
        // The recording holds exactly the frames in the tlog: those counted up to the detach.
        // The reader forwards a frame right after logging it, so the last one is at most a
        // moment behind; frames after the detach are left out.
        let last = stats_at_end.frames_received;
        let deadline = Instant::now() + Duration::from_millis(200);
        while self.last_frame < last && Instant::now() < deadline {
            match self.rx.try_recv() {
                Ok(r) => {
                    if r.index <= last {
                        let _ = self.handle(r);
                    }
                }
                Err(mpsc::error::TryRecvError::Empty) => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                Err(mpsc::error::TryRecvError::Disconnected) => break,
            }
        }
        let link_stats = stats_at_end.since(&self.stats_at_start);
        let stream = stream.unwrap_or_default();
        let align = self.alignment();
        let dt = 1.0 / self.opts.plan.raw.setpoint_rate_hz;
        let dataset = self.schedule_start.and_then(|start| {
            let last_cmd = self
                .recording
                .commands
                .last()
                .map(|c| c.t_boot)
                .unwrap_or(start);
            let last_att = self
                .recording
                .attitude
                .last()
                .map(|(_, a)| a.time_boot_s)
                .unwrap_or(start);
            let end = last_cmd
                .min(last_att)
                .min(start + self.opts.plan.total_s() + self.opts.hand_back_s);
            let (a, b) = (align.gcs_offset_s, align.gcs_per_boot);
            recorder::build_dataset(
                &self.recording,
                start,
                end,
                dt,
                |t| a + b * t,
                format!("{} ({})", run_dir.display(), self.opts.plan.name()),
            )
        });
        let mut dataset_json = serde_json::Value::Null;
        if let Some(d) = &dataset {
            let path = run_dir.join("dataset.csv");
            if let Err(e) = recorder::write_dataset_csv(&path, d) {
                return Err(FlightError::RunFolder {
                    path: path.display().to_string(),
                    source: e,
                });
            }
            dataset_json = json!({
                "file": "dataset.csv",
                "rows": d.len(),
                "sample_time_s": d.sample_time,
                "columns": std::iter::once("t").chain(d.channel_names()).collect::<Vec<_>>(),
                "inputs": ["roll_cmd", "pitch_cmd", "yaw_cmd"],
                "outputs": ["roll", "pitch", "yaw"],
            });
        }
        let att_n = self.recording.attitude.len();
        let att_rate = match (
            self.recording.attitude.first(),
            self.recording.attitude.last(),
        ) {
            (Some((_, a)), Some((_, b))) if b.time_boot_s > a.time_boot_s => {
                (att_n - 1) as f64 / (b.time_boot_s - a.time_boot_s)
            }
            _ => 0.0,
        };
        let mut v = self.base_json(started_us);
        v["ended_utc"] = json!(recorder::utc_iso(crate::link::connection::unix_time_us()));
        v["outcome"] = serde_json::to_value(&outcome).unwrap_or_default();
        v["abort_reason"] = match &abort {
            Some(a) => {
                let mut j = serde_json::to_value(a).unwrap_or_default();
                j["message"] = json!(a.to_string());
                j
            }
            None => serde_json::Value::Null,
        };
        v["trim"] = serde_json::to_value(lock(&self.shared).trim).unwrap_or_default();
        v["phases"] = serde_json::to_value(&self.transitions).unwrap_or_default();
        v["link"] = serde_json::to_value(&link_stats).unwrap_or_default();
        v["stream"] = serde_json::to_value(&stream).unwrap_or_default();
        let cmds = &self.recording.commands;
        v["stream"]["vehicle_rate_hz"] = json!(match (cmds.first(), cmds.last()) {
            (Some(a), Some(b)) if b.t_boot > a.t_boot =>
                (cmds.len() - 1) as f64 / (b.t_boot - a.t_boot),
            _ => 0.0,
        });
        v["telemetry"] = json!({
            "attitude_samples": att_n,
            "attitude_rate_hz": att_rate,
            "attitude_target_samples": self.recording.targets.len(),
            "safety_samples_checked": self.monitor.samples_checked,
        });
        v["clock"] = serde_json::to_value(&align).unwrap_or_default();
        v["dataset"] = dataset_json;
        v["notes"] = json!(self.notes);
        v["tlog"] = json!({"file": "run.tlog", "error": self.link.tlog_error()});
        recorder::write_json(&run_dir.join("run.json"), &v).map_err(|e| {
            FlightError::RunFolder {
                path: run_dir.display().to_string(),
                source: e,
            }
        })?;
        Ok(FlightResult {
            run_dir: run_dir.to_path_buf(),
            outcome,
            abort_reason: abort,
            dataset,
            run_json: v,
            link: link_stats,
            stream,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_is_trim_then_offsets_then_level() {
        let plan = Plan::from_toml_str(
            "name = \"s\"\nsetpoint_rate_hz = 50\nsettle_before_s = 1\nexcite_s = 2\nsettle_after_s = 1\n[axes.roll]\nsignal = \"doublet\"\namplitude_deg = 10\npulse_s = 0.5\n",
        )
        .unwrap();
        let trim = Trim {
            roll: 0.01,
            pitch: 0.02,
            yaw: 1.0,
            thrust: 0.5,
        };
        assert_eq!(scheduled(&plan, &trim, 10.0, 10.5), (0, trim));
        let (p, sp) = scheduled(&plan, &trim, 10.0, 11.25);
        assert_eq!(p, 1);
        assert!((sp.roll - (0.01 + 10f64.to_radians())).abs() < 1e-12);
        assert_eq!(scheduled(&plan, &trim, 10.0, 13.5).0, 2);
        let (p, sp) = scheduled(&plan, &trim, 10.0, 14.5);
        assert_eq!((p, sp.roll, sp.pitch, sp.yaw), (3, 0.0, 0.0, 1.0));
    }
}
