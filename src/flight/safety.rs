//! The safety envelope, checked on every telemetry sample: maximum tilt, maximum body rate,
//! link loss (no ATTITUDE, or no HEARTBEAT, for too long), link quality (frames lost over the
//! last seconds, a telemetry radio's fade margin and transmit buffer), and pilot takeover (the
//! vehicle leaves the mode the plan flies in, or disarms).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::link::{AttitudeSample, RadioStatus, VehicleStatus};

/// The window over which the share of lost frames is measured (wall time).
pub const LOSS_WINDOW: Duration = Duration::from_secs(2);
/// Fewer frames than this (received + lost) in the window say nothing about the loss.
const LOSS_MIN_FRAMES: u64 = 20;

/// Why a flight stopped before its end.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AbortReason {
    /// |roll| or |pitch| beyond the limit.
    TiltExceeded {
        /// The angle seen, degrees.
        angle_deg: f64,
        /// The limit, degrees.
        limit_deg: f64,
    },
    /// A body rate beyond the limit.
    RateExceeded {
        /// The rate seen, degrees/s.
        rate_deg_s: f64,
        /// The limit, degrees/s.
        limit_deg_s: f64,
    },
    /// No ATTITUDE for longer than the timeout (wall time).
    LinkLost {
        /// Time since the last ATTITUDE, s.
        silent_s: f64,
        /// The configured timeout, s.
        timeout_s: f64,
    },
    /// No HEARTBEAT from the vehicle for longer than the timeout (wall time).
    HeartbeatLost {
        /// Time since the last HEARTBEAT, s.
        silent_s: f64,
        /// The configured timeout, s.
        timeout_s: f64,
    },
    /// Too many of the vehicle's frames lost (sequence gaps) over the last seconds.
    LinkQuality {
        /// Share lost in the window, %.
        loss_pct: f64,
        /// The limit, %.
        limit_pct: f64,
        /// The window, s.
        window_s: f64,
    },
    /// A telemetry radio reported a fade margin (rssi − noise) below the limit.
    RadioMargin {
        /// The smaller margin of the two ends (radio units).
        margin: f64,
        /// The limit.
        limit: f64,
    },
    /// A telemetry radio reported its transmit buffer nearly full (the link is congested).
    RadioCongested {
        /// Free transmit buffer, %.
        txbuf_pct: f64,
        /// The limit, %.
        limit_pct: f64,
    },
    /// The link cannot carry what the plan needs (measured before anything was armed).
    LinkBudget {
        /// The numbers, and what to change.
        message: String,
    },
    /// The vehicle left the expected mode (or disarmed): the pilot took over.
    PilotTakeover {
        /// Mode now.
        mode: String,
        /// Mode the plan flies in.
        expected: String,
        /// Armed now.
        armed: bool,
    },
    /// The vehicle was not in the state the plan needs; nothing was excited.
    VehicleNotReady {
        /// What was wrong and how to fix it.
        message: String,
    },
    /// The operator stopped the flight (Ctrl-C).
    Operator,
    /// The ground station failed (e.g. the disk filled up).
    GroundStation {
        /// What failed.
        message: String,
    },
}

impl std::fmt::Display for AbortReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AbortReason::TiltExceeded {
                angle_deg,
                limit_deg,
            } => write!(f, "tilt {angle_deg:.1}° exceeded the limit {limit_deg:.1}°"),
            AbortReason::RateExceeded {
                rate_deg_s,
                limit_deg_s,
            } => write!(
                f,
                "body rate {rate_deg_s:.0}°/s exceeded the limit {limit_deg_s:.0}°/s"
            ),
            AbortReason::LinkLost {
                silent_s,
                timeout_s,
            } => write!(
                f,
                "link lost: no ATTITUDE for {silent_s:.2} s (timeout {timeout_s} s)"
            ),
            AbortReason::HeartbeatLost {
                silent_s,
                timeout_s,
            } => write!(
                f,
                "link lost: no HEARTBEAT for {silent_s:.2} s (timeout {timeout_s} s)"
            ),
            AbortReason::LinkQuality {
                loss_pct,
                limit_pct,
                window_s,
            } => write!(
                f,
                "link quality: {loss_pct:.1} % of the vehicle's frames lost over the last {window_s} s (limit {limit_pct} %)"
            ),
            AbortReason::RadioMargin { margin, limit } => write!(
                f,
                "radio link weak: fade margin (rssi − noise) {margin} below the limit {limit}"
            ),
            AbortReason::RadioCongested {
                txbuf_pct,
                limit_pct,
            } => write!(
                f,
                "radio congested: {txbuf_pct} % of its transmit buffer free (limit {limit_pct} %)"
            ),
            AbortReason::LinkBudget { message } => write!(f, "link budget: {message}"),
            AbortReason::PilotTakeover {
                mode,
                expected,
                armed,
            } => write!(
                f,
                "pilot takeover: vehicle now in {mode}{} (plan flies in {expected}); setpoints stopped",
                if *armed { "" } else { ", disarmed" }
            ),
            AbortReason::VehicleNotReady { message } => write!(f, "vehicle not ready: {message}"),
            AbortReason::Operator => write!(f, "stopped by the operator (Ctrl-C)"),
            AbortReason::GroundStation { message } => {
                write!(f, "ground station failure: {message}")
            }
        }
    }
}

/// The envelope, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Maximum |roll|, |pitch|, rad.
    pub max_tilt: f64,
    /// Maximum |body rate| on any axis, rad/s.
    pub max_rate: f64,
    /// Longest tolerated silence of ATTITUDE (wall time).
    pub link_timeout: Duration,
    /// Longest tolerated silence of HEARTBEAT (wall time).
    pub heartbeat_timeout: Duration,
    /// Largest tolerated share of lost frames over [`LOSS_WINDOW`], % (100: never).
    pub max_loss_pct: f64,
    /// Smallest tolerated radio fade margin (0: off).
    pub min_radio_margin: f64,
    /// Smallest tolerated free radio transmit buffer, % (0: off).
    pub min_radio_txbuf_pct: f64,
}

impl Envelope {
    /// From a plan's `[safety]` table (degrees at the edge).
    pub fn from_plan(s: &mavid_excitation::plan::Safety) -> Envelope {
        Envelope {
            max_tilt: s.max_tilt_deg.to_radians(),
            max_rate: s.max_rate_deg_s.to_radians(),
            link_timeout: Duration::from_secs_f64(s.link_timeout_s),
            heartbeat_timeout: Duration::from_secs_f64(s.heartbeat_timeout_s),
            max_loss_pct: s.max_loss_pct,
            min_radio_margin: s.min_radio_margin,
            min_radio_txbuf_pct: s.min_radio_txbuf_pct,
        }
    }
}

/// Checks every sample against the [`Envelope`] and remembers the last ATTITUDE arrival.
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    /// The limits.
    pub envelope: Envelope,
    last_attitude: Option<Instant>,
    last_heartbeat: Option<Instant>,
    /// (arrival, frames received, frames lost) of the link over the last [`LOSS_WINDOW`].
    loss: VecDeque<(Instant, u64, u64)>,
    /// Samples checked so far.
    pub samples_checked: u64,
}

impl SafetyMonitor {
    /// A monitor with no sample seen yet.
    pub fn new(envelope: Envelope) -> SafetyMonitor {
        SafetyMonitor {
            envelope,
            last_attitude: None,
            last_heartbeat: None,
            loss: VecDeque::new(),
            samples_checked: 0,
        }
    }

    /// Check one ATTITUDE sample that arrived at `at`.
    pub fn check_attitude(&mut self, a: &AttitudeSample, at: Instant) -> Option<AbortReason> {
        self.last_attitude = Some(at);
        self.samples_checked += 1;
        // f64::max ignores NaN, so a NaN angle or rate is caught explicitly: it is unsafe.
        let tilt = if a.roll.is_nan() || a.pitch.is_nan() {
            f64::NAN
        } else {
            a.roll.abs().max(a.pitch.abs())
        };
        if tilt.is_nan() || tilt > self.envelope.max_tilt {
            return Some(AbortReason::TiltExceeded {
                angle_deg: tilt.to_degrees(),
                limit_deg: self.envelope.max_tilt.to_degrees(),
            });
        }
        let rates = [a.rollspeed, a.pitchspeed, a.yawspeed];
        let rate = if rates.iter().any(|r| r.is_nan()) {
            f64::NAN
        } else {
            rates.iter().fold(0.0f64, |m, r| m.max(r.abs()))
        };
        if rate.is_nan() || rate > self.envelope.max_rate {
            return Some(AbortReason::RateExceeded {
                rate_deg_s: rate.to_degrees(),
                limit_deg_s: self.envelope.max_rate.to_degrees(),
            });
        }
        None
    }

    /// Check a HEARTBEAT: leaving `expected_mode` (unless it is `ANY`) or disarming while
    /// `require_armed` is pilot takeover.
    pub fn check_heartbeat(
        &self,
        h: &VehicleStatus,
        expected_mode: &str,
        require_armed: bool,
    ) -> Option<AbortReason> {
        let mode_ok = expected_mode == "ANY" || h.mode == expected_mode;
        if !mode_ok || (require_armed && !h.armed) {
            return Some(AbortReason::PilotTakeover {
                mode: h.mode.clone(),
                expected: expected_mode.to_string(),
                armed: h.armed,
            });
        }
        None
    }

    /// Note that a HEARTBEAT from the vehicle arrived at `at`.
    pub fn heard_heartbeat(&mut self, at: Instant) {
        self.last_heartbeat = Some(at);
    }

    /// Check for link loss at `now`: no ATTITUDE, or no HEARTBEAT, for too long.
    pub fn check_link(&self, now: Instant) -> Option<AbortReason> {
        let silent = |last: Option<Instant>| last.map(|l| now.saturating_duration_since(l));
        if let Some(s) = silent(self.last_attitude) {
            if s > self.envelope.link_timeout {
                return Some(AbortReason::LinkLost {
                    silent_s: s.as_secs_f64(),
                    timeout_s: self.envelope.link_timeout.as_secs_f64(),
                });
            }
        }
        if let Some(s) = silent(self.last_heartbeat) {
            if s > self.envelope.heartbeat_timeout {
                return Some(AbortReason::HeartbeatLost {
                    silent_s: s.as_secs_f64(),
                    timeout_s: self.envelope.heartbeat_timeout.as_secs_f64(),
                });
            }
        }
        None
    }

    /// Check the share of lost frames over the last [`LOSS_WINDOW`], given the link's running
    /// counts at `now` (frames received from the vehicle, frames lost by sequence gaps).
    pub fn check_loss(&mut self, now: Instant, received: u64, lost: u64) -> Option<AbortReason> {
        self.loss.push_back((now, received, lost));
        while self
            .loss
            .front()
            .is_some_and(|(t, ..)| now.saturating_duration_since(*t) > LOSS_WINDOW)
        {
            self.loss.pop_front();
        }
        let (_, r0, l0) = *self.loss.front()?;
        let (dr, dl) = (received.saturating_sub(r0), lost.saturating_sub(l0));
        if dr + dl < LOSS_MIN_FRAMES || self.envelope.max_loss_pct >= 100.0 {
            return None;
        }
        let pct = 100.0 * dl as f64 / (dr + dl) as f64;
        (pct > self.envelope.max_loss_pct).then(|| AbortReason::LinkQuality {
            loss_pct: pct,
            limit_pct: self.envelope.max_loss_pct,
            window_s: LOSS_WINDOW.as_secs_f64(),
        })
    }

    /// Check a telemetry radio's RADIO_STATUS against the margin and buffer limits.
    pub fn check_radio(&self, r: &RadioStatus) -> Option<AbortReason> {
        let e = &self.envelope;
        let margin = f64::from(r.margin());
        if e.min_radio_margin > 0.0 && margin < e.min_radio_margin {
            return Some(AbortReason::RadioMargin {
                margin,
                limit: e.min_radio_margin,
            });
        }
        let txbuf = f64::from(r.txbuf);
        if e.min_radio_txbuf_pct > 0.0 && txbuf < e.min_radio_txbuf_pct {
            return Some(AbortReason::RadioCongested {
                txbuf_pct: txbuf,
                limit_pct: e.min_radio_txbuf_pct,
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(roll: f64, rate: f64) -> AttitudeSample {
        AttitudeSample {
            time_boot_s: 1.0,
            roll,
            pitch: 0.0,
            yaw: 0.0,
            rollspeed: rate,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        }
    }

    fn envelope() -> Envelope {
        Envelope {
            max_tilt: 0.5,
            max_rate: 3.0,
            link_timeout: Duration::from_millis(100),
            heartbeat_timeout: Duration::from_millis(300),
            max_loss_pct: 20.0,
            min_radio_margin: 10.0,
            min_radio_txbuf_pct: 20.0,
        }
    }

    #[test]
    fn heartbeat_loss_and_lost_frames_trip() {
        let mut m = SafetyMonitor::new(envelope());
        let t = Instant::now();
        m.heard_heartbeat(t);
        assert_eq!(m.check_link(t + Duration::from_millis(250)), None);
        assert!(matches!(
            m.check_link(t + Duration::from_millis(350)),
            Some(AbortReason::HeartbeatLost { .. })
        ));
        // 10 % lost is fine, 30 % over the window trips; old losses leave the window.
        assert_eq!(m.check_loss(t, 0, 0), None);
        assert_eq!(m.check_loss(t + Duration::from_millis(500), 90, 10), None);
        let a = m.check_loss(t + Duration::from_millis(1000), 150, 50);
        assert!(
            matches!(a, Some(AbortReason::LinkQuality { loss_pct, .. }) if (loss_pct - 25.0).abs() < 1e-9),
            "{a:?}"
        );
        let later = t + Duration::from_secs(4);
        assert_eq!(m.check_loss(later, 400, 40), None);
        assert_eq!(
            m.check_loss(later + Duration::from_millis(500), 500, 41),
            None
        );
    }

    #[test]
    fn a_weak_or_congested_radio_trips() {
        let m = SafetyMonitor::new(envelope());
        let mut r = RadioStatus {
            rssi: 120,
            remrssi: 110,
            txbuf: 90,
            noise: 40,
            remnoise: 45,
            rxerrors: 0,
            fixed: 0,
        };
        assert_eq!(m.check_radio(&r), None);
        r.remrssi = 50; // margin 5 at the far end
        assert!(matches!(
            m.check_radio(&r),
            Some(AbortReason::RadioMargin { margin, .. }) if margin == 5.0
        ));
        r.remrssi = 110;
        r.txbuf = 10;
        assert!(matches!(
            m.check_radio(&r),
            Some(AbortReason::RadioCongested { .. })
        ));
    }

    #[test]
    fn limits_trip_and_nan_is_unsafe() {
        let mut m = SafetyMonitor::new(envelope());
        let t = Instant::now();
        assert_eq!(m.check_attitude(&sample(0.4, 2.0), t), None);
        assert!(matches!(
            m.check_attitude(&sample(0.6, 0.0), t),
            Some(AbortReason::TiltExceeded { .. })
        ));
        assert!(matches!(
            m.check_attitude(&sample(0.1, -3.5), t),
            Some(AbortReason::RateExceeded { .. })
        ));
        assert!(m.check_attitude(&sample(f64::NAN, 0.0), t).is_some());
        assert!(m.check_attitude(&sample(0.0, f64::NAN), t).is_some());
        assert_eq!(m.check_link(t + Duration::from_millis(50)), None);
        assert!(matches!(
            m.check_link(t + Duration::from_millis(150)),
            Some(AbortReason::LinkLost { .. })
        ));
    }
}
