//! The flight itself: the phase state machine that drives a plan against one vehicle.
//!
//! ```text
//! WaitVehicle ─▶ RequestStreams ─▶ MeasureLink ─▶ Configure (only with --set-mode/--arm) ─▶ Takeoff (only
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
//! The setpoint is a pure function of vehicle time once the schedule starts
//! ([`super::schedule`]): trim during the settle phases, trim + plan offsets during the
//! excitation, level (roll = pitch = 0, trim yaw, hover thrust) during hand-back and after an
//! abort.
//!
//! Here: the phases from the wait for the vehicle to the end of the schedule, and the end of
//! the flight (dataset, `run.json`). In submodules: `pump` (every message and timer while a
//! phase waits, commands with ack), `prepare` (everything before the schedule: stream rates,
//! mode, arming, take-off, state check, trim), `setpoints` (the streamer thread and what it
//! sends, the level hold after an abort).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavid_excitation::Plan;
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use super::budget::{LinkBudget, RadioSummary};
use super::clock::{ClockAlignment, VehicleClock};
use super::dataset;
use super::record::{
    AbortRecord, RunEnd, RunHeader, RunRecord, StreamRecord, TelemetryRecord, TlogRecord,
};
use super::recorder::{self, Recording};
use super::safety::{AbortReason, Envelope, SafetyMonitor};
use crate::data::tlog::TlogWriter;
use crate::data::Dataset;
use crate::link::{Link, LinkError, LinkStats, Received, StreamStats, Streamer, VehicleStatus};
use setpoints::{lock, StreamMode, StreamShared};

mod measure;
mod prepare;
mod pump;
mod setpoints;

pub use super::schedule::Trim;

/// The run record's file in the run folder.
const RUN_JSON: &str = "run.json";
/// The telemetry log's file in the run folder.
const RUN_TLOG: &str = "run.tlog";

/// The phases of a flight, in order (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for the vehicle's HEARTBEAT and first ATTITUDE.
    WaitVehicle,
    /// Asking for ATTITUDE / ATTITUDE_TARGET rates (MAV_CMD_SET_MESSAGE_INTERVAL).
    RequestStreams,
    /// Measuring what the link delivers against what the plan needs (the telemetry budget).
    MeasureLink,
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
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    /// Phase entered.
    pub phase: Phase,
    /// Vehicle time at entry, s (estimated).
    pub t_boot_s: f64,
    /// Ground time at entry, s since the link opened.
    pub t_gcs_s: f64,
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
    /// ATTITUDE rate to request, Hz of vehicle time (the plan's [`Plan::attitude_hz`]).
    pub telemetry_rate_hz: f64,
    /// ATTITUDE_TARGET rate to request, Hz of vehicle time (0: ask the vehicle to stop it).
    pub attitude_target_rate_hz: f64,
    /// How long to measure the link before anything is armed, vehicle s (at least 1 s of wall
    /// time; 0: no measurement, no budget).
    pub link_check_s: f64,
    /// Fly even when the budget says the link cannot carry the plan (warn instead).
    pub ignore_link_budget: bool,
    /// The link's capacity each way, bytes per wall second (a serial port's baud / 10).
    pub capacity_bytes_per_s: Option<f64>,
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
        let rate = plan.attitude_hz();
        let target_rate = plan.attitude_target_hz();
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
            attitude_target_rate_hz: target_rate,
            link_check_s: 3.0,
            ignore_link_budget: false,
            capacity_bytes_per_s: None,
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
    /// The data-quality gauge, one short reading per excited axis (e.g. `roll γ² 0.20–3.1 Hz
    /// (64 %)`), updated every half second of vehicle time during the excitation.
    pub quality: Vec<String>,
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
    /// What `run.json` holds.
    pub record: RunRecord,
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
        "no vehicle heard on {connection} within {waited_s:.1} s ({datagrams} datagrams or reads, {frames} frames from the target, {garbage_bytes} bytes that were no frame): check the address/port, that the vehicle sends HEARTBEAT and ATTITUDE, and the signing key{hint}"
    )]
    NoVehicle {
        /// Connection description.
        connection: String,
        /// How long we waited, s.
        waited_s: f64,
        /// Datagrams (or byte-stream reads) received at all.
        datagrams: u64,
        /// Frames accepted from a target.
        frames: u64,
        /// Bytes of a TCP or serial stream that were not frames.
        garbage_bytes: u64,
        /// A hint for a byte stream of garbage (a serial port at the wrong baud rate).
        hint: &'static str,
    },
    /// A link failure.
    #[error(transparent)]
    Link(#[from] LinkError),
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
    /// What a telemetry radio reported (RADIO_STATUS).
    radio: RadioSummary,
    /// The telemetry budget, once measured.
    link_budget: Option<LinkBudget>,
    /// Whether the vehicle accepted the ATTITUDE and ATTITUDE_TARGET rate requests.
    rates_accepted: [bool; 2],
    /// The live data-quality gauge.
    gauge: crate::flight::gauge::LiveGauge,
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
    let tlog = TlogWriter::create(&run_dir.join(RUN_TLOG)).map_err(|e| FlightError::RunFolder {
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
        radio: RadioSummary::default(),
        link_budget: None,
        rates_accepted: [false; 2],
        gauge: Default::default(),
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

    /// Feed the data-quality gauge: copy the setpoints sent since the last time (one short
    /// lock of the setpoint record) and, when half a second of vehicle time has passed, read
    /// the coherence so far (off the setpoint thread).
    fn update_gauge(&mut self) {
        let now = self.vehicle_now();
        if self.schedule_start.is_none() || !self.gauge.due(now) {
            return;
        }
        let from = self.gauge.known();
        let new: Vec<_> = {
            let s = lock(&self.shared);
            if s.commands.is_empty() && !self.recording.commands.is_empty() {
                self.recording
                    .commands
                    .get(from..)
                    .unwrap_or_default()
                    .to_vec()
            } else {
                s.commands.get(from..).unwrap_or_default().to_vec()
            }
        };
        self.gauge
            .update(&new, &self.recording.attitude, &self.opts.plan, now);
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
                quality: self.gauge.short(),
            });
        }
    }

    async fn execute(
        &mut self,
        run_dir: &Path,
        started_us: u64,
    ) -> Result<FlightResult, FlightError> {
        if let Some(ended) = self.wait_vehicle(run_dir, started_us).await {
            return ended;
        }
        if let Some(t) = self.link.target() {
            lock(&self.shared).target = t;
        }
        self.vehicle_at_start = self.vehicle.clone();
        self.write_progress_record(run_dir, started_us);

        if let Err(reason) = self.prepare().await {
            let outcome = if matches!(
                reason,
                AbortReason::VehicleNotReady { .. } | AbortReason::LinkBudget { .. }
            ) {
                Outcome::Refused
            } else {
                Outcome::Aborted
            };
            self.abort_hold(&reason).await;
            return self
                .finish(run_dir, started_us, None, outcome, Some(reason))
                .await;
        }

        let (stream_stats, abort) = self.run_schedule().await;
        let outcome = if abort.is_some() {
            Outcome::Aborted
        } else {
            Outcome::Completed
        };
        self.finish(run_dir, started_us, Some(stream_stats), outcome, abort)
            .await
    }

    /// Wait for the vehicle's HEARTBEAT and first ATTITUDE. `Some` when the flight ends here:
    /// the refused result after a Ctrl-C, else [`FlightError::NoVehicle`] (the run folder is
    /// finished either way).
    async fn wait_vehicle(
        &mut self,
        run_dir: &Path,
        started_us: u64,
    ) -> Option<Result<FlightResult, FlightError>> {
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
        if self.vehicle.is_some() && lock(&self.shared).clock.is_synced() {
            return None;
        }
        let st = self.link.stats();
        let reason = match waited {
            Err(a) => a,
            Ok(()) => AbortReason::VehicleNotReady {
                message: "no vehicle heard".into(),
            },
        };
        let res = self
            .finish(
                run_dir,
                started_us,
                None,
                Outcome::Refused,
                Some(reason.clone()),
            )
            .await;
        if reason == AbortReason::Operator {
            return Some(res);
        }
        Some(Err(FlightError::NoVehicle {
            connection: self.opts.connection.clone(),
            waited_s: t0.elapsed().as_secs_f64(),
            datagrams: st.datagrams_received,
            frames: st.frames_received,
            garbage_bytes: st.garbage_bytes,
            hint: if st.garbage_bytes > 0 && st.frames_received == 0 {
                "; bytes arrive but none is a MAVLink frame: on a serial link the baud rate is likely wrong (a SiK radio's default is 57600; an autopilot's USB port accepts any), or the port speaks another protocol (SERIALn_PROTOCOL)"
            } else {
                ""
            },
        }))
    }

    /// The schedule: settle-before, excite, settle-after, hand-back — all vehicle time; after
    /// an abort, the level hold. Returns the stream's statistics and the abort, if any.
    async fn run_schedule(&mut self) -> (StreamStats, Option<AbortReason>) {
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
        let abort = self.follow_schedule(start).await.err();
        let stream_stats = match &abort {
            None => streamer.stop(),
            Some(reason) => {
                tracing::warn!("abort: {reason}");
                self.hold_level_after_abort(reason).await;
                streamer.stop()
            }
        };
        (stream_stats, abort)
    }

    /// Enter each phase of the schedule started at vehicle time `start` when it is due, up to
    /// the end of the hand-back.
    async fn follow_schedule(&mut self, start: f64) -> Result<(), AbortReason> {
        let r = &self.opts.plan.raw;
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
        for (next, at) in marks {
            let until = start + at;
            self.pump_until(None, |f| f.vehicle_now() >= until, true)
                .await?;
            self.enter(next);
        }
        self.pump_until(None, |f| f.vehicle_now() >= end, true)
            .await
    }

    fn alignment(&self) -> ClockAlignment {
        let measured = lock(&self.shared).clock.measured_scale();
        dataset::clock_alignment(
            &self.recording,
            self.opts.time_scale,
            measured.unwrap_or(f64::NAN),
        )
    }

    /// The header of `run.json`, with the vehicle as first heard.
    fn header(&self, started_us: u64) -> RunHeader {
        let vehicle = self.vehicle_at_start.as_ref().or(self.vehicle.as_ref());
        RunHeader::new(&self.opts, vehicle, started_us)
    }

    /// `run.json` while flying (`"outcome": "in_progress"`); a failure is logged, not fatal.
    fn write_progress_record(&self, run_dir: &Path, started_us: u64) {
        let record = RunRecord::in_progress(self.header(started_us));
        if let Err(e) = record.write(&run_dir.join(RUN_JSON)) {
            tracing::error!("cannot write run.json: {e}");
        }
    }

    /// End the flight: take in the frames logged up to the tlog's close, write `dataset.csv`
    /// and the final `run.json`.
    async fn finish(
        &mut self,
        run_dir: &Path,
        started_us: u64,
        stream: Option<StreamStats>,
        outcome: Outcome,
        abort: Option<AbortReason>,
    ) -> Result<FlightResult, FlightError> {
        self.enter(Phase::Done);
        let commands = std::mem::take(&mut lock(&self.shared).commands);
        self.recording.commands = commands;
        let (_tlog, stats_at_end) = self.link.detach_tlog();
        self.take_in_logged_frames(stats_at_end.frames_received)
            .await;
        let link_stats = stats_at_end.since(&self.stats_at_start);
        let stream = stream.unwrap_or_default();
        let align = self.alignment();
        let written = match self.schedule_start {
            Some(start) => dataset::write_dataset(
                &self.recording,
                start,
                start + self.opts.plan.total_s() + self.opts.hand_back_s,
                1.0 / self.opts.plan.raw.setpoint_rate_hz,
                &align,
                run_dir,
                self.opts.plan.name(),
            )?,
            None => None,
        };
        let (dataset, dataset_record) = written.unzip();
        self.update_gauge();
        let mut quality = self.gauge.record.clone();
        if let Some(d) = &dataset {
            quality.verdicts = crate::flight::gauge::verdicts(d, &self.opts.plan);
        }
        let end = RunEnd {
            ended_utc: recorder::utc_iso(crate::link::connection::unix_time_us()),
            abort_reason: abort.as_ref().map(AbortRecord::from),
            trim: lock(&self.shared).trim,
            phases: self.transitions.clone(),
            link: link_stats.clone(),
            stream: StreamRecord::new(stream.clone(), &self.recording.commands),
            telemetry: TelemetryRecord::new(&self.recording, self.monitor.samples_checked),
            clock: align,
            dataset: dataset_record,
            notes: self.notes.clone(),
            link_budget: self.link_budget.clone(),
            radio: self.radio.record(),
            tlog: TlogRecord {
                file: RUN_TLOG.into(),
                error: self.link.tlog_error(),
            },
            quality,
        };
        let record = RunRecord::finished(self.header(started_us), &outcome, end);
        record
            .write(&run_dir.join(RUN_JSON))
            .map_err(|e| FlightError::RunFolder {
                path: run_dir.display().to_string(),
                source: e,
            })?;
        Ok(FlightResult {
            run_dir: run_dir.to_path_buf(),
            outcome,
            abort_reason: abort,
            dataset,
            record,
            link: link_stats,
            stream,
        })
    }
}
