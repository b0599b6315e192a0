//! The setpoint schedule: what is streamed at each instant of vehicle time once the schedule
//! runs, as a pure function of that time.
//!
//! From the schedule start: the trim for `settle_before_s` ([`SchedulePhase::SettleBefore`]),
//! trim + the plan's offsets for `excite_s` ([`SchedulePhase::Excite`]), the trim for
//! `settle_after_s` ([`SchedulePhase::SettleAfter`]), then the level, holding setpoint
//! (roll = pitch = 0, the trim's heading, hover thrust; [`SchedulePhase::Level`]) for the
//! hand-back. [`SchedulePhase::code`] is the number written into `dataset.csv`'s `phase`
//! column.

use mavid_excitation::plan::Offsets;
use mavid_excitation::Plan;
use serde::Serialize;

use crate::link::AttitudeSample;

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

impl Trim {
    /// The trim of an ATTITUDE window: mean roll and pitch, circular mean yaw, and `thrust`.
    /// `None` for an empty window.
    pub fn capture(window: &[AttitudeSample], thrust: f64) -> Option<Trim> {
        if window.is_empty() {
            return None;
        }
        let n = window.len() as f64;
        Some(Trim {
            roll: window.iter().map(|a| a.roll).sum::<f64>() / n,
            pitch: window.iter().map(|a| a.pitch).sum::<f64>() / n,
            yaw: circular_mean(&window.iter().map(|a| a.yaw).collect::<Vec<_>>()),
            thrust,
        })
    }

    /// This trim plus the plan's offsets (thrust clamped to 0..1).
    pub fn offset_by(&self, o: &Offsets) -> Trim {
        Trim {
            roll: self.roll + o.roll,
            pitch: self.pitch + o.pitch,
            yaw: self.yaw + o.yaw,
            thrust: (self.thrust + o.thrust).clamp(0.0, 1.0),
        }
    }

    /// The level, holding setpoint: roll = pitch = 0, this trim's heading and thrust.
    pub fn level(&self) -> Trim {
        Trim {
            roll: 0.0,
            pitch: 0.0,
            ..*self
        }
    }
}

/// The segments of the schedule, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SchedulePhase {
    /// The trim, before the excitation.
    SettleBefore,
    /// Trim + the plan's offsets.
    Excite,
    /// The trim, after the excitation.
    SettleAfter,
    /// The level, holding setpoint: the hand-back, or the hold after an abort.
    Level,
}

impl SchedulePhase {
    /// The number written into `dataset.csv`'s `phase` column: 0 settle-before, 1 excite,
    /// 2 settle-after, 3 level (hand-back / abort hold).
    pub fn code(self) -> u8 {
        match self {
            SchedulePhase::SettleBefore => 0,
            SchedulePhase::Excite => 1,
            SchedulePhase::SettleAfter => 2,
            SchedulePhase::Level => 3,
        }
    }
}

/// The setpoint of the schedule started at vehicle time `start`, at vehicle time `t_boot`:
/// its segment and the attitude / thrust to send.
pub fn scheduled(plan: &Plan, trim: &Trim, start: f64, t_boot: f64) -> (SchedulePhase, Trim) {
    let r = &plan.raw;
    let t = t_boot - start;
    let ex = t - r.settle_before_s;
    if t < r.settle_before_s {
        (SchedulePhase::SettleBefore, *trim)
    } else if ex <= r.excite_s {
        (SchedulePhase::Excite, trim.offset_by(&plan.offsets(ex)))
    } else if ex <= r.excite_s + r.settle_after_s {
        (SchedulePhase::SettleAfter, *trim)
    } else {
        (SchedulePhase::Level, trim.level())
    }
}

/// Circular mean of angles (rad), in (−π, π].
pub fn circular_mean(angles: &[f64]) -> f64 {
    let (s, c) = angles
        .iter()
        .fold((0.0, 0.0), |(s, c), a| (s + a.sin(), c + a.cos()));
    s.atan2(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        Plan::from_toml_str(
            "name = \"s\"\nsetpoint_rate_hz = 50\nsettle_before_s = 1\nexcite_s = 2\nsettle_after_s = 1\n[axes.roll]\nsignal = \"doublet\"\namplitude_deg = 10\npulse_s = 0.5\n",
        )
        .unwrap()
    }

    const TRIM: Trim = Trim {
        roll: 0.01,
        pitch: 0.02,
        yaw: 1.0,
        thrust: 0.5,
    };

    #[test]
    fn schedule_is_trim_then_offsets_then_level() {
        let plan = plan();
        let trim = TRIM;
        assert_eq!(
            scheduled(&plan, &trim, 10.0, 10.5),
            (SchedulePhase::SettleBefore, trim)
        );
        let (p, sp) = scheduled(&plan, &trim, 10.0, 11.25);
        assert_eq!(p, SchedulePhase::Excite);
        assert!((sp.roll - (0.01 + 10f64.to_radians())).abs() < 1e-12);
        assert_eq!(
            scheduled(&plan, &trim, 10.0, 13.5).0,
            SchedulePhase::SettleAfter
        );
        let (p, sp) = scheduled(&plan, &trim, 10.0, 14.5);
        assert_eq!(
            (p, sp.roll, sp.pitch, sp.yaw),
            (SchedulePhase::Level, 0.0, 0.0, 1.0)
        );
    }

    #[test]
    fn segment_edges_and_codes() {
        let plan = plan();
        let at = |t: f64| scheduled(&plan, &TRIM, 10.0, 10.0 + t).0;
        // The excitation includes both of its ends; the settle-after includes its end.
        assert_eq!(at(0.999), SchedulePhase::SettleBefore);
        assert_eq!(at(1.0), SchedulePhase::Excite);
        assert_eq!(at(3.0), SchedulePhase::Excite);
        assert_eq!(at(3.5), SchedulePhase::SettleAfter);
        assert_eq!(at(4.0), SchedulePhase::SettleAfter);
        assert_eq!(at(4.001), SchedulePhase::Level);
        let codes = [
            SchedulePhase::SettleBefore,
            SchedulePhase::Excite,
            SchedulePhase::SettleAfter,
            SchedulePhase::Level,
        ]
        .map(SchedulePhase::code);
        assert_eq!(codes, [0, 1, 2, 3]);
    }

    #[test]
    fn trim_arithmetic() {
        let o = Offsets {
            roll: 0.1,
            pitch: -0.2,
            yaw: 0.3,
            thrust: 0.7,
        };
        let sp = TRIM.offset_by(&o);
        assert!((sp.roll - 0.11).abs() < 1e-12 && (sp.pitch + 0.18).abs() < 1e-12);
        assert!((sp.yaw - 1.3).abs() < 1e-12);
        assert_eq!(sp.thrust, 1.0, "thrust is clamped to 0..1");
        assert_eq!(
            TRIM.level(),
            Trim {
                roll: 0.0,
                pitch: 0.0,
                ..TRIM
            }
        );
        // Yaw across ±π averages to π, not 0.
        let sample = |yaw: f64| AttitudeSample {
            time_boot_s: 0.0,
            roll: 0.02,
            pitch: -0.04,
            yaw,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        };
        let t = Trim::capture(&[sample(3.1), sample(-3.1)], 0.5).unwrap();
        assert!((t.yaw.abs() - std::f64::consts::PI).abs() < 1e-9, "{t:?}");
        assert!((t.roll - 0.02).abs() < 1e-12 && (t.pitch + 0.04).abs() < 1e-12);
        assert_eq!(t.thrust, 0.5);
        assert!(Trim::capture(&[], 0.5).is_none());
    }
}
