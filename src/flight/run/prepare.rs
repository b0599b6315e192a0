//! Everything before the schedule: stream rates, the link measurement (telemetry budget, in
//! `measure`), mode and arming (with the PX4 OFFBOARD pre-stream), take-off, the state check
//! and the trim capture.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavCmd};

use super::setpoints::{lock, StreamMode};
use super::{Flight, Phase};
use crate::flight::safety::AbortReason;
use crate::flight::schedule::{SchedulePhase, Trim};
use crate::link::telemetry::mode_number;

/// Vehicle seconds of level setpoints streamed before PX4 is asked for OFFBOARD (it needs more
/// than 2 Hz for over 1 s, docs/fly.md).
const PRE_STREAM_S: f64 = 1.5;

/// Vehicle-time age (s) beyond which the last LOCAL_POSITION_NED counts as stale when a
/// takeoff does not settle.
const TAKEOFF_HEIGHT_STALE_S: f64 = 2.0;

impl Flight<'_> {
    /// Everything before the schedule: stream rates, mode/arming, state check, trim.
    pub(super) async fn prepare(&mut self) -> Result<(), AbortReason> {
        self.request_streams().await?;
        self.measure_link().await?;
        self.configure().await?;
        self.check_state().await?;
        self.capture_trim().await
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE and ATTITUDE_TARGET at the plan's rates (an
    /// ATTITUDE_TARGET rate of 0 turns it off), and LOCAL_POSITION_NED at 10 Hz when a take-off
    /// will need it (so the link measurement sees every stream of the flight); a vehicle that
    /// refuses is noted and flown at its own rate.
    async fn request_streams(&mut self) -> Result<(), AbortReason> {
        self.enter(Phase::RequestStreams);
        let interval = |hz: f64| if hz > 0.0 { 1e6 / hz } else { -1.0 };
        let requests = [
            (30.0, "ATTITUDE", interval(self.opts.telemetry_rate_hz)),
            (
                83.0,
                "ATTITUDE_TARGET",
                interval(self.opts.attitude_target_rate_hz),
            ),
        ];
        for (k, (id, name, interval_us)) in requests.into_iter().enumerate() {
            let r = self
                .command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id, interval_us as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
                .await?;
            self.rates_accepted[k] = r.is_ok();
            if let Err(e) = r {
                let note =
                    format!("{name} rate request: {e}; continuing with the vehicle's own rate");
                tracing::warn!("{note}");
                self.notes.push(note);
            }
        }
        if self.opts.takeoff_alt_m.is_some() {
            let r = self
                .command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [32.0, 1e5, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
                .await?;
            if let Err(e) = r {
                self.notes
                    .push(format!("LOCAL_POSITION_NED rate request: {e}"));
            }
        }
        Ok(())
    }

    /// Mode, arming and take-off, when asked, in the order the autopilot needs.
    async fn configure(&mut self) -> Result<(), AbortReason> {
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
        Ok(())
    }

    /// Refuse to start unless the vehicle is in the plan's mode (and armed when required),
    /// saying what to change.
    async fn check_state(&mut self) -> Result<(), AbortReason> {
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
        if ok(self) {
            return Ok(());
        }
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
                "disarmed, the plan needs it armed and flying (arm it, or pass --arm)".to_string(),
            );
        }
        Err(AbortReason::VehicleNotReady {
            message: format!("vehicle is {}", what.join("; ")),
        })
    }

    /// Average ATTITUDE over the capture time (vehicle time) into the trim; refuse if the
    /// vehicle is tilted more than half of `max_tilt_deg`.
    async fn capture_trim(&mut self) -> Result<(), AbortReason> {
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
        let hover = self.opts.plan.raw.autopilot.hover_thrust;
        let trim = Trim::capture(&window, hover).ok_or_else(|| AbortReason::VehicleNotReady {
            message: "no ATTITUDE during trim capture".into(),
        })?;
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
        let now = self.vehicle_now();
        match self.height {
            Some((_, h, _)) if (h - alt).abs() < 0.2 => Ok(()),
            // The height stream stopped (a saturated downlink, or a stream turned off): the
            // vehicle may well be at its height; say what is missing rather than "not settled".
            Some((t, h, _)) if now - t > TAKEOFF_HEIGHT_STALE_S => {
                Err(AbortReason::VehicleNotReady {
                    message: format!(
                        "takeoff to {alt} m: no LOCAL_POSITION_NED for the last {:.1} s (last height {h:.2} m); check the link carries the position stream (its rate, the radio's bandwidth)",
                        now - t
                    ),
                })
            }
            h => Err(AbortReason::VehicleNotReady {
                message: format!(
                    "takeoff to {alt} m did not settle (height now {}); check the vehicle accepts NAV_TAKEOFF in this mode",
                    h.map(|(_, h, _)| format!("{h:.2} m"))
                        .unwrap_or_else(|| "unknown: no LOCAL_POSITION_NED".into())
                ),
            }),
        }
    }

    /// Start streaming the level setpoint (roll = pitch = 0, the current heading, hover thrust)
    /// and keep it up for [`PRE_STREAM_S`] of vehicle time: PX4 accepts OFFBOARD, or arming in
    /// it, only after a setpoint stream of more than 2 Hz has run for over a second. Recorded
    /// as phase 0 (settle-before): the same thread then streams the schedule.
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
        self.pre_stream =
            Some(self.start_streamer(StreamMode::Hold(hold, SchedulePhase::SettleBefore)));
        let until = self.vehicle_now() + PRE_STREAM_S;
        let wall = Duration::from_secs_f64(PRE_STREAM_S / self.opts.time_scale.max(1e-3) + 2.0);
        self.pump_until(Some(wall), |f| f.vehicle_now() >= until, true)
            .await
    }
}
