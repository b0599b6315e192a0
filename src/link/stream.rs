//! The drift-free setpoint streamer: a dedicated OS thread that sends one message per tick on
//! the absolute schedule `t₀ + n·period` (never "sleep one period after the last send", which
//! drifts), and measures what it achieved.
//!
//! Ticks that are already more than one period late when the thread wakes (a loaded machine)
//! are skipped and counted, instead of being sent in a burst.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavMessage, SET_ATTITUDE_TARGET_DATA,
};
use serde::Serialize;

use super::connection::Link;
use super::telemetry::euler_to_quaternion;

/// What the streamer's source wants done at a tick.
#[derive(Debug, Clone)]
pub enum Tick {
    /// Send this message now.
    Send(Box<MavMessage>),
    /// Send nothing this tick.
    Skip,
    /// End the stream.
    Stop,
}

/// Timing achieved by a stream, as written into `run.json` under `stream`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct StreamStats {
    /// Requested rate, Hz of ground-station time.
    pub target_rate_hz: f64,
    /// Messages sent.
    pub sent: u64,
    /// Sends that failed at the socket.
    pub send_errors: u64,
    /// Ticks skipped because the thread woke more than one period late.
    pub skipped_ticks: u64,
    /// Sent messages / time from first to last send, Hz.
    pub achieved_rate_hz: f64,
    /// Median |actual period − nominal period|, ms.
    pub period_error_p50_ms: f64,
    /// 99th percentile |actual period − nominal period|, ms.
    pub period_error_p99_ms: f64,
    /// Largest |actual period − nominal period|, ms.
    pub period_error_max_ms: f64,
    /// 99th percentile lateness of a send after its scheduled instant, ms.
    pub lateness_p99_ms: f64,
}

/// Percentile `p` (0..=100) of `v` (sorted in place), nearest-rank; 0 for an empty slice.
pub fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((p / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

/// Summarise send instants against their scheduled instants: the period error of send `k` is
/// `|(sent_k − sent_{k−1}) − (due_k − due_{k−1})|`; `period` is the nominal one (for the rate).
pub fn stream_stats(
    period: Duration,
    sends: &[Instant],
    dues: &[Instant],
    send_errors: u64,
    skipped: u64,
) -> StreamStats {
    let p = period.as_secs_f64();
    let mut errs: Vec<f64> = (1..sends.len().min(dues.len()))
        .map(|k| {
            let actual = (sends[k] - sends[k - 1]).as_secs_f64();
            let nominal = dues[k].saturating_duration_since(dues[k - 1]).as_secs_f64();
            (actual - nominal).abs() * 1e3
        })
        .collect();
    let mut late: Vec<f64> = sends
        .iter()
        .zip(dues)
        .map(|(s, d)| s.saturating_duration_since(*d).as_secs_f64() * 1e3)
        .collect();
    let span = match (sends.first(), sends.last()) {
        (Some(a), Some(b)) if sends.len() > 1 => (*b - *a).as_secs_f64(),
        _ => 0.0,
    };
    StreamStats {
        target_rate_hz: 1.0 / p,
        sent: sends.len() as u64,
        send_errors,
        skipped_ticks: skipped,
        achieved_rate_hz: if span > 0.0 {
            (sends.len() - 1) as f64 / span
        } else {
            0.0
        },
        period_error_p50_ms: percentile(&mut errs, 50.0),
        period_error_p99_ms: percentile(&mut errs, 99.0),
        period_error_max_ms: errs.iter().fold(0.0, |a: f64, b| a.max(*b)),
        lateness_p99_ms: percentile(&mut late, 99.0),
    }
}

/// A running stream; [`Streamer::stop`] ends it and returns its statistics.
pub struct Streamer {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<StreamStats>>,
}

impl Streamer {
    /// Start streaming on `link` every `period` of wall time. At each tick `source(n, now)`
    /// says what to send; it runs on the streamer thread, so keep it short.
    pub fn spawn<F>(link: Link, period: Duration, source: F) -> Streamer
    where
        F: FnMut(u64, Instant) -> Tick + Send + 'static,
    {
        let t0 = Instant::now();
        Streamer::spawn_scheduled(link, period, move |n| t0 + period.mul_f64(n as f64), source)
    }

    /// Start streaming on an arbitrary absolute schedule: tick `n` is due at `due(n)` (e.g. the
    /// ground instant at which the vehicle clock reaches `start + n · period`). `period` is the
    /// nominal spacing, used to detect oversleeping and for the statistics.
    pub fn spawn_scheduled<D, F>(
        link: Link,
        period: Duration,
        mut due: D,
        mut source: F,
    ) -> Streamer
    where
        D: FnMut(u64) -> Instant + Send + 'static,
        F: FnMut(u64, Instant) -> Tick + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("mavid-setpoints".into())
            .spawn(move || {
                let mut sends = Vec::with_capacity(4096);
                let mut dues = Vec::with_capacity(4096);
                let (mut errors, mut skipped) = (0u64, 0u64);
                let mut n: u64 = 0;
                while !flag.load(Ordering::SeqCst) {
                    let at_due = due(n);
                    let now = Instant::now();
                    if at_due > now {
                        // Sleep in slices so a stop request is seen within 50 ms.
                        let wait = (at_due - now).min(Duration::from_millis(50));
                        std::thread::sleep(wait);
                        if Instant::now() < at_due {
                            continue;
                        }
                    } else if now - at_due > period {
                        skipped += 1;
                        n += 1;
                        continue;
                    }
                    if flag.load(Ordering::SeqCst) {
                        break;
                    }
                    let at = Instant::now();
                    match source(n, at) {
                        Tick::Send(msg) => match link.send(&msg) {
                            Ok(()) => {
                                sends.push(at);
                                dues.push(at_due);
                            }
                            Err(_) => errors += 1,
                        },
                        Tick::Skip => {}
                        Tick::Stop => break,
                    }
                    n += 1;
                }
                stream_stats(period, &sends, &dues, errors, skipped)
            });
        match handle {
            Ok(h) => Streamer {
                stop,
                handle: Some(h),
            },
            Err(e) => {
                tracing::error!("cannot start the setpoint thread: {e}");
                Streamer { stop, handle: None }
            }
        }
    }

    /// Whether the stream has ended on its own (source returned [`Tick::Stop`]).
    pub fn is_finished(&self) -> bool {
        self.handle.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Ask the thread to stop after the current tick (returns at once).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Stop the stream and return its statistics.
    pub fn stop(mut self) -> StreamStats {
        self.stop.store(true, Ordering::SeqCst);
        self.handle
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Streamer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// SET_ATTITUDE_TARGET (#82) for an attitude setpoint: Euler angles in rad turned into `q`,
/// body rates ignored (type_mask 0b111), `thrust` 0..1 (ArduCopter: 0.5 holds altitude),
/// `time_boot_ms` our estimate of the vehicle clock.
pub fn attitude_setpoint(
    target: (u8, u8),
    time_boot_ms: u32,
    roll: f64,
    pitch: f64,
    yaw: f64,
    thrust: f64,
) -> MavMessage {
    let q = euler_to_quaternion(roll, pitch, yaw);
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: q.map(|v| v as f32),
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: thrust.clamp(0.0, 1.0) as f32,
        target_system: target.0,
        target_component: target.1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        thrust_body: [0.0; 3],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_stats() {
        let mut v = vec![5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&mut v, 50.0), 3.0);
        assert_eq!(percentile(&mut v, 100.0), 5.0);
        let t0 = Instant::now();
        let p = Duration::from_millis(10);
        let sends: Vec<Instant> = (0..11).map(|k| t0 + p * k).collect();
        let s = stream_stats(p, &sends, &sends, 0, 0);
        assert!((s.achieved_rate_hz - 100.0).abs() < 1e-6);
        assert!(s.period_error_max_ms < 1e-6);
    }
}
