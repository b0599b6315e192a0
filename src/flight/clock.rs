//! The vehicle clock as seen from the ground station.
//!
//! Phases, setpoint times and the dataset grid run on the vehicle's clock (`time_boot_ms` of
//! ATTITUDE), so that a simulator running K times faster than real time gets its setpoints at
//! the plan's rate in *its* time. Between two ATTITUDE messages the vehicle time is
//! extrapolated as `t_boot(now) = t_boot_last + K · (now − arrival_last)` and never goes
//! backwards. `K` is the rate observed over the last two seconds of ATTITUDE arrivals once at
//! least half a second of them is in hand, and until then the configured time scale (1 for a
//! real vehicle, the simulator's speed for `mavid sim --speed K`). So a vehicle that runs slower
//! than it claims (a loaded simulator) still gets its setpoints at the plan's rate of its own
//! time. The scale observed over the whole run is written into `run.json`.

use std::time::Instant;

use serde::Serialize;

/// Vehicle-time estimator (see the module documentation).
#[derive(Debug, Clone)]
pub struct VehicleClock {
    /// Configured vehicle seconds per ground-station second.
    pub scale: f64,
    window: std::collections::VecDeque<(f64, Instant)>,
    last: Option<(f64, Instant)>,
    first: Option<(f64, Instant)>,
    latest_returned: f64,
}

/// How the two clocks were related over a run (`run.json` → `clock`).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ClockAlignment {
    /// How vehicle time was estimated between ATTITUDE messages.
    pub method: String,
    /// Configured scale, vehicle s per ground s.
    pub configured_scale: f64,
    /// Scale observed from the first to the last ATTITUDE (arrival times), vehicle s per ground s.
    pub measured_scale: f64,
    /// Least-squares fit `t_gcs = offset_s + t_boot · slope` over all ATTITUDE arrivals.
    pub gcs_offset_s: f64,
    /// Slope of that fit (≈ 1 / scale).
    pub gcs_per_boot: f64,
    /// RMS residual of the fit (arrival jitter + latency variation), ms of ground time.
    pub fit_residual_rms_ms: f64,
}

impl VehicleClock {
    /// A clock with the given scale and no observation yet.
    pub fn new(scale: f64) -> VehicleClock {
        VehicleClock {
            scale,
            window: Default::default(),
            last: None,
            first: None,
            latest_returned: f64::NEG_INFINITY,
        }
    }

    /// Record an ATTITUDE with `time_boot_s` that arrived at `at`.
    pub fn observe(&mut self, time_boot_s: f64, at: Instant) {
        if self.first.is_none() {
            self.first = Some((time_boot_s, at));
        }
        match self.last {
            // A vehicle reboot (clock going back by more than a second) restarts the estimate.
            Some((t, _)) if time_boot_s + 1.0 < t => {
                self.latest_returned = f64::NEG_INFINITY;
                self.last = Some((time_boot_s, at));
            }
            Some((t, _)) if time_boot_s < t => {}
            _ => {
                self.last = Some((time_boot_s, at));
                self.window.push_back((time_boot_s, at));
                while self
                    .window
                    .front()
                    .is_some_and(|(_, a)| at.saturating_duration_since(*a).as_secs_f64() > 2.0)
                {
                    self.window.pop_front();
                }
            }
        }
    }

    /// The scale in use: observed over the last 2 s of arrivals when at least 0.5 s of them
    /// is available and plausible (within 0.1–10 × the configured one), else the configured one.
    pub fn current_scale(&self) -> f64 {
        if let (Some((t0, a0)), Some((t1, a1))) = (self.window.front(), self.window.back()) {
            let wall = a1.saturating_duration_since(*a0).as_secs_f64();
            if wall >= 0.5 {
                let k = (t1 - t0) / wall;
                if k > 0.1 * self.scale && k < 10.0 * self.scale {
                    return k;
                }
            }
        }
        self.scale
    }

    /// The ground instant at which the vehicle clock is expected to read `t_boot`
    /// (`None` before any observation).
    pub fn instant_of(&self, t_boot: f64) -> Option<Instant> {
        let (t, at) = self.last?;
        let dt = (t_boot - t) / self.current_scale();
        Some(if dt >= 0.0 {
            at + std::time::Duration::from_secs_f64(dt)
        } else {
            at.checked_sub(std::time::Duration::from_secs_f64(-dt))
                .unwrap_or(at)
        })
    }

    /// Whether any ATTITUDE was seen.
    pub fn is_synced(&self) -> bool {
        self.last.is_some()
    }

    /// Estimated vehicle time at `now`, s (0 before any observation). Monotonic.
    pub fn now(&mut self, now: Instant) -> f64 {
        let Some((t, at)) = self.last else {
            return 0.0;
        };
        let dt = if now >= at {
            (now - at).as_secs_f64()
        } else {
            -(at - now).as_secs_f64()
        };
        let est = (t + self.current_scale() * dt).max(self.latest_returned);
        self.latest_returned = est;
        est
    }

    /// Scale observed between the first and last observation (None if too short).
    pub fn measured_scale(&self) -> Option<f64> {
        let ((t0, a0), (t1, a1)) = (self.first?, self.last?);
        let wall = (a1 - a0).as_secs_f64();
        (wall > 0.5).then(|| (t1 - t0) / wall)
    }
}

/// Least-squares line `y = a + b x`; returns (a, b, rms residual). `None` for fewer than two
/// distinct x.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<(f64, f64, f64)> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for i in 0..n {
        sxx += (x[i] - mx) * (x[i] - mx);
        sxy += (x[i] - mx) * (y[i] - my);
    }
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    let a = my - b * mx;
    let rss: f64 = (0..n).map(|i| (y[i] - a - b * x[i]).powi(2)).sum();
    Some((a, b, (rss / n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn extrapolates_with_scale_and_stays_monotonic() {
        let t0 = Instant::now();
        let mut c = VehicleClock::new(10.0);
        assert_eq!(c.now(t0), 0.0);
        c.observe(5.0, t0);
        assert!((c.now(t0 + Duration::from_millis(100)) - 6.0).abs() < 1e-9);
        // A late sample older than the estimate does not pull time back.
        c.observe(5.5, t0 + Duration::from_millis(100));
        assert!(c.now(t0 + Duration::from_millis(100)) >= 6.0);
        let (a, b, r) = fit_line(&[0.0, 1.0, 2.0], &[1.0, 3.0, 5.0]).unwrap();
        assert!((a - 1.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12 && r < 1e-12);
    }
}
