//! What the setpoint streamer sends: the thread's shared state, its start, and the level hold
//! after an abort.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::{Flight, Phase};
use crate::flight::recorder::CommandRecord;
use crate::flight::safety::AbortReason;
use crate::flight::schedule::{scheduled, SchedulePhase, Trim};
use crate::link::stream::attitude_setpoint;
use crate::link::{Streamer, Tick};

/// What the streamer thread sends.
#[derive(Debug, Clone, Copy)]
pub(super) enum StreamMode {
    /// Nothing.
    Silent,
    /// A fixed setpoint (the level pre-stream before the schedule, or the level hold after an
    /// abort), recorded under the given phase.
    Hold(Trim, SchedulePhase),
    /// The plan's schedule starting at vehicle time `start` (settle-before start).
    Schedule {
        /// Vehicle time of the schedule's start, s.
        start: f64,
    },
}

/// The state the streamer thread and the state machine share.
pub(super) struct StreamShared {
    /// What to send.
    pub(super) mode: StreamMode,
    /// The vehicle clock estimate (fed by the state machine, read by the thread).
    pub(super) clock: crate::flight::clock::VehicleClock,
    /// Every setpoint sent.
    pub(super) commands: Vec<CommandRecord>,
    /// The trim the schedule is flown around.
    pub(super) trim: Trim,
    /// Target system and component.
    pub(super) target: (u8, u8),
}

/// Lock, going on after a panic elsewhere (the data stays usable).
pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Flight<'_> {
    /// Start the setpoint thread. Tick `n` is due when the vehicle clock reaches
    /// `t_start + n / setpoint_rate_hz` (vehicle time), converted to a ground instant with the
    /// current clock estimate at each tick.
    pub(super) fn start_streamer(&self, mode: StreamMode) -> Streamer {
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
                phase: phase.code(),
            });
            let ms = (t_boot * 1e3).clamp(0.0, f64::from(u32::MAX)) as u32;
            Tick::Send(Box::new(attitude_setpoint(
                s.target, ms, sp.roll, sp.pitch, sp.yaw, sp.thrust,
            )))
        })
    }

    /// After an abort before the schedule: enter the abort hold. Nothing was streamed unless a
    /// pre-stream runs (PX4 OFFBOARD): then it holds the level setpoint for the hand-back time
    /// and stops, as after an abort in the schedule.
    pub(super) async fn abort_hold(&mut self, reason: &AbortReason) {
        tracing::warn!("abort before excitation: {reason}");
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
    pub(super) async fn hold_level_after_abort(&mut self, reason: &AbortReason) {
        let silent = matches!(reason, AbortReason::PilotTakeover { .. });
        {
            let mut s = lock(&self.shared);
            s.mode = if silent {
                StreamMode::Silent
            } else {
                StreamMode::Hold(s.trim.level(), SchedulePhase::Level)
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
}
