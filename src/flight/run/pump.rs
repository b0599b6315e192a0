//! While a phase waits: every received message (clock, safety, recording), the link-loss
//! timer, the operator's stop, and commands with ack and retry run through here.

use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavCmd;

use super::setpoints::lock;
use super::{Flight, Phase};
use crate::flight::safety::AbortReason;
use crate::link::{LinkError, Received, Telemetry};

impl Flight<'_> {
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
                self.monitor.heard_heartbeat(r.at);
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
            Telemetry::Radio(radio) => {
                self.radio.observe(&radio);
                if self.schedule_start.is_some() {
                    self.monitor.check_radio(&radio)
                } else {
                    None
                }
            }
            Telemetry::CommandAck { .. } => None,
        }
    }

    /// Pump messages and timers for `wall` time or until `done` says so. Returns an abort.
    pub(super) async fn pump_until(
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
                        let now = Instant::now();
                        if let Some(a) = self.monitor.check_link(now) { return Err(a); }
                        // Before the link measurement has judged the loss, it is the budget's to
                        // refuse, with the numbers (nothing is armed until then).
                        let judged = !matches!(self.phase, Phase::WaitVehicle | Phase::RequestStreams | Phase::MeasureLink);
                        let st = self.link.stats();
                        if let Some(a) = self.monitor.check_loss(now, st.frames_received, st.packets_lost).filter(|_| judged) {
                            return Err(a);
                        }
                    }
                    if let Some(e) = self.link.tlog_error() {
                        return Err(AbortReason::GroundStation { message: format!("run.tlog: {e}") });
                    }
                    // Due every half second of vehicle time: checked on every tick, so a
                    // simulator at 10× real time still gets a reading per second of its flight.
                    self.update_gauge();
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

    /// At the end of the flight: take in the received frames up to `last` (the count when the
    /// tlog was closed), so the recording holds exactly the frames in the tlog. The reader
    /// forwards a frame right after logging it, so the last one is at most a moment behind: it
    /// is waited for up to 200 ms; frames after the detach are left out.
    pub(super) async fn take_in_logged_frames(&mut self, last: u64) {
        let deadline = tokio::time::Instant::now() + Duration::from_millis(200);
        while self.last_frame < last && tokio::time::Instant::now() < deadline {
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(r)) => {
                    if r.index <= last {
                        let _ = self.handle(r);
                    }
                }
                // The channel is closed and empty, or the wait is over.
                Ok(None) | Err(_) => break,
            }
        }
    }

    /// A command with ack and retry while still pumping telemetry (safety stays live).
    pub(super) async fn command(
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
}
