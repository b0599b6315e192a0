//! The safety envelope, checked on every telemetry sample: maximum tilt, maximum body rate,
//! link loss (no ATTITUDE for too long), and pilot takeover (the vehicle leaves the mode the
//! plan flies in, or disarms).

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::link::{AttitudeSample, VehicleStatus};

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
}

impl Envelope {
    /// From a plan's `[safety]` table (degrees at the edge).
    pub fn from_plan(s: &mavid_excitation::plan::Safety) -> Envelope {
        Envelope {
            max_tilt: s.max_tilt_deg.to_radians(),
            max_rate: s.max_rate_deg_s.to_radians(),
            link_timeout: Duration::from_secs_f64(s.link_timeout_s),
        }
    }
}

/// Checks every sample against the [`Envelope`] and remembers the last ATTITUDE arrival.
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    /// The limits.
    pub envelope: Envelope,
    last_attitude: Option<Instant>,
    /// Samples checked so far.
    pub samples_checked: u64,
}

impl SafetyMonitor {
    /// A monitor with no sample seen yet.
    pub fn new(envelope: Envelope) -> SafetyMonitor {
        SafetyMonitor {
            envelope,
            last_attitude: None,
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

    /// Check for link loss at `now`.
    pub fn check_link(&self, now: Instant) -> Option<AbortReason> {
        let last = self.last_attitude?;
        let silent = now.saturating_duration_since(last);
        if silent > self.envelope.link_timeout {
            return Some(AbortReason::LinkLost {
                silent_s: silent.as_secs_f64(),
                timeout_s: self.envelope.link_timeout.as_secs_f64(),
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

    #[test]
    fn limits_trip_and_nan_is_unsafe() {
        let mut m = SafetyMonitor::new(Envelope {
            max_tilt: 0.5,
            max_rate: 3.0,
            link_timeout: Duration::from_millis(100),
        });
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
