//! The telemetry budget: before anything is armed, mavid measures for a few seconds what the
//! link actually delivers (the stream rates achieved, the bytes per second, the loss, the gaps
//! between ATTITUDE samples, a telemetry radio's RADIO_STATUS) and compares it with what the
//! plan needs (its stream rates; its setpoint stream uplink; a serial link's baud rate). A plan
//! that needs more than the link gives is refused with the numbers (`link_budget` abort), or
//! flown with warnings (`--ignore-link-budget`); `run.json` `link_budget` keeps them.
//!
//! Pure: [`assess`] turns a [`BudgetRequest`] and a [`LinkMeasurement`] into a [`LinkBudget`].

use serde::Serialize;

use crate::link::RadioStatus;

/// Achieved below this share of a requested rate: refused.
pub const RATE_REFUSE: f64 = 0.8;
/// Achieved below this share of a requested rate: a warning.
pub const RATE_WARN: f64 = 0.95;
/// A serial downlink at or above this share of its capacity is full: refused.
pub const DOWNLINK_REFUSE: f64 = 0.95;
/// A serial downlink at or above this share of its capacity: a warning (latency grows).
pub const DOWNLINK_WARN: f64 = 0.8;
/// The setpoint uplink needs more than this share of a serial link's capacity: refused.
pub const UPLINK_REFUSE: f64 = 0.9;
/// The setpoint uplink needs more than this share: a warning.
pub const UPLINK_WARN: f64 = 0.7;
/// ATTITUDE gaps (99th percentile) shorter than this are never called uneven, ms.
pub const UNEVEN_GAP_MS: f64 = 25.0;
/// Bytes per wall second of mavid's 1 Hz HEARTBEAT (a 9-byte payload in a MAVLink 2 frame).
pub const HEARTBEAT_BYTES_PER_S: f64 = 21.0;

/// What the plan asks of the link.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetRequest {
    /// ATTITUDE rate asked for, Hz of vehicle time (`None`: the vehicle refused the request
    /// and is flown at its own rate, nothing to compare).
    pub attitude_hz: Option<f64>,
    /// ATTITUDE_TARGET rate asked for, Hz of vehicle time (`None` as above; 0: turned off).
    pub attitude_target_hz: Option<f64>,
    /// Setpoint rate, Hz of vehicle time.
    pub setpoint_hz: f64,
    /// Vehicle seconds per wall second.
    pub time_scale: f64,
    /// Bytes of one SET_ATTITUDE_TARGET frame as sent (signature included).
    pub setpoint_frame_bytes: usize,
    /// The link's capacity each way, bytes per wall second (a serial port's baud / 10).
    pub capacity_bytes_per_s: Option<f64>,
    /// The plan's `safety.max_loss_pct`.
    pub max_loss_pct: f64,
    /// The plan's `safety.link_timeout_s`.
    pub link_timeout_s: f64,
}

/// What was measured over the window.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkMeasurement {
    /// Window length, wall s.
    pub wall_s: f64,
    /// ATTITUDE `time_boot` values received in the window, s.
    pub attitude_boot_s: Vec<f64>,
    /// ATTITUDE arrival times in the window, wall s.
    pub attitude_arrival_s: Vec<f64>,
    /// ATTITUDE_TARGET `time_boot` values received in the window, s.
    pub target_boot_s: Vec<f64>,
    /// Bytes received in the window.
    pub rx_bytes: u64,
    /// Frames received from the vehicle in the window.
    pub frames: u64,
    /// Frames lost (sequence gaps) in the window.
    pub lost: u64,
    /// The last RADIO_STATUS heard, if any.
    pub radio: Option<RadioStatus>,
}

/// Requested rates, Hz of vehicle time (`run.json` `link_budget.requested`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rates {
    /// ATTITUDE (null: not requested or refused by the vehicle).
    pub attitude_hz: Option<f64>,
    /// ATTITUDE_TARGET (null as above).
    pub attitude_target_hz: Option<f64>,
}

/// `run.json` `link_budget`: what was measured, compared with what the plan needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkBudget {
    /// `ok`, `warnings`, `refused`, or `overridden` (refused, flown anyway with
    /// `--ignore-link-budget`).
    pub verdict: &'static str,
    /// Measurement window, wall s.
    pub measured_s: f64,
    /// Rates asked for, Hz of vehicle time.
    pub requested: Rates,
    /// Rates achieved in the window, Hz of vehicle time (null: fewer than two samples).
    pub achieved: Rates,
    /// Setpoint rate, Hz of vehicle time.
    pub setpoint_hz: f64,
    /// Bytes per wall second received (everything the vehicle and the radio sent).
    pub downlink_bytes_per_s: f64,
    /// Bytes per wall second the setpoint stream and heartbeat will need.
    pub uplink_bytes_per_s: f64,
    /// The link's capacity each way, bytes per wall s (serial: baud / 10; null otherwise).
    pub capacity_bytes_per_s: Option<f64>,
    /// Downlink use, % of capacity (null without a capacity).
    pub downlink_use_pct: Option<f64>,
    /// Uplink need, % of capacity (null without a capacity).
    pub uplink_use_pct: Option<f64>,
    /// Frames lost (sequence gaps) in the window, % of those sent.
    pub loss_pct: f64,
    /// 99th percentile of the wall time between ATTITUDE arrivals, ms.
    pub attitude_gap_p99_ms: f64,
    /// Longest wall time between ATTITUDE arrivals, ms.
    pub attitude_gap_max_ms: f64,
    /// The last RADIO_STATUS heard in the window (null: no radio reported).
    pub radio: Option<RadioStatus>,
    /// What the link cannot carry (each a sentence with the numbers).
    pub problems: Vec<String>,
    /// What is close to the limit.
    pub warnings: Vec<String>,
}

impl LinkBudget {
    /// The measured link in one clause: bytes per second each way (of the capacity), loss.
    pub fn summary(&self) -> String {
        let of = |v: f64, pct: Option<f64>| match (self.capacity_bytes_per_s, pct) {
            (Some(c), Some(p)) => format!("{v:.0} of {c:.0} B/s ({p:.0} %)"),
            _ => format!("{v:.0} B/s"),
        };
        format!(
            "measured over {:.1} s: {} down, {} up needed, {:.1} % lost",
            self.measured_s,
            of(self.downlink_bytes_per_s, self.downlink_use_pct),
            of(self.uplink_bytes_per_s, self.uplink_use_pct),
            self.loss_pct
        )
    }

    /// The refusal's text: the problems, the measured link, and what to change.
    pub fn refusal(&self) -> String {
        format!(
            "{} ({}); lower the plan's [telemetry] attitude_hz / attitude_target_hz (--attitude-hz, --attitude-target-hz), its setpoint rate, or the autopilot's other streams (ArduPilot SRn_* parameters), or use a faster link; --ignore-link-budget flies anyway",
            self.problems.join("; "),
            self.summary()
        )
    }
}

/// Rate of `times` (s), first to last; `None` for fewer than two or no time between.
fn rate(times: &[f64]) -> Option<f64> {
    match (times.first(), times.last()) {
        (Some(a), Some(b)) if times.len() > 1 && b > a => Some((times.len() - 1) as f64 / (b - a)),
        _ => None,
    }
}

/// Compare `achieved` with `requested` (Hz) of stream `name`.
fn check_rate(name: &str, requested: Option<f64>, achieved: Option<f64>, b: &mut LinkBudget) {
    let Some(req) = requested.filter(|r| *r > 0.0) else {
        return;
    };
    let got = achieved.unwrap_or(0.0);
    let share = got / req;
    let text = format!(
        "{name} arrives at {got:.1} Hz of the {req:.1} Hz asked for ({:.0} %)",
        100.0 * share
    );
    if share < RATE_REFUSE {
        b.problems.push(text);
    } else if share < RATE_WARN {
        b.warnings.push(text);
    }
}

/// Compare the byte rates with a serial link's capacity.
fn check_capacity(b: &mut LinkBudget) {
    let Some(cap) = b.capacity_bytes_per_s else {
        return;
    };
    let down = b.downlink_bytes_per_s / cap;
    let up = b.uplink_bytes_per_s / cap;
    b.downlink_use_pct = Some(100.0 * down);
    b.uplink_use_pct = Some(100.0 * up);
    let down_text = format!(
        "the vehicle sends {:.0} B/s on a link that carries {cap:.0} B/s ({:.0} %)",
        b.downlink_bytes_per_s,
        100.0 * down
    );
    if down >= DOWNLINK_REFUSE {
        b.problems.push(down_text);
    } else if down >= DOWNLINK_WARN {
        b.warnings.push(down_text);
    }
    let up_text = format!(
        "the setpoint stream needs {:.0} B/s of the {cap:.0} B/s the link carries ({:.0} %)",
        b.uplink_bytes_per_s,
        100.0 * up
    );
    if up > UPLINK_REFUSE {
        b.problems.push(up_text);
    } else if up > UPLINK_WARN {
        b.warnings.push(up_text);
    }
}

/// Loss, ATTITUDE gaps and the radio's report against the plan's limits.
fn check_quality(req: &BudgetRequest, b: &mut LinkBudget) {
    let loss = format!(
        "{:.1} % of the vehicle's frames were lost (safety.max_loss_pct = {})",
        b.loss_pct, req.max_loss_pct
    );
    if b.loss_pct > req.max_loss_pct {
        b.problems.push(loss);
    } else if b.loss_pct > req.max_loss_pct / 2.0 {
        b.warnings.push(loss);
    }
    let timeout_ms = req.link_timeout_s * 1e3;
    if b.attitude_gap_max_ms > timeout_ms / 2.0 {
        b.problems.push(format!(
            "ATTITUDE gaps reach {:.0} ms, more than half the link timeout of {timeout_ms:.0} ms (safety.link_timeout_s)",
            b.attitude_gap_max_ms
        ));
    }
    if let Some(att) = b.requested.attitude_hz.filter(|r| *r > 0.0) {
        let nominal_ms = 1e3 / (att * req.time_scale);
        if b.attitude_gap_p99_ms > (3.0 * nominal_ms).max(UNEVEN_GAP_MS) {
            b.warnings.push(format!(
                "ATTITUDE arrives unevenly: 99 % of gaps within {:.0} ms, nominal {nominal_ms:.0} ms",
                b.attitude_gap_p99_ms
            ));
        }
    }
    if let Some(r) = &b.radio {
        if r.txbuf < 50 {
            b.warnings.push(format!(
                "the radio's transmit buffer is {} % free (it fills when the link is over-used)",
                r.txbuf
            ));
        }
        if r.margin() < 10 {
            b.warnings.push(format!(
                "the radio's fade margin (rssi − noise) is {}",
                r.margin()
            ));
        }
    }
}

/// Compare what was measured with what the plan needs. `override_refusal`: report problems
/// but fly anyway (verdict `overridden`).
pub fn assess(req: &BudgetRequest, m: &LinkMeasurement, override_refusal: bool) -> LinkBudget {
    let mut gaps: Vec<f64> = m
        .attitude_arrival_s
        .windows(2)
        .map(|w| (w[1] - w[0]) * 1e3)
        .collect();
    let gap_max = gaps.iter().fold(0.0f64, |a, b| a.max(*b));
    let gap_p99 = crate::link::stream::percentile(&mut gaps, 99.0);
    let wall = m.wall_s.max(1e-9);
    let sent = m.frames + m.lost;
    let mut b = LinkBudget {
        verdict: "ok",
        measured_s: m.wall_s,
        requested: Rates {
            attitude_hz: req.attitude_hz,
            attitude_target_hz: req.attitude_target_hz,
        },
        achieved: Rates {
            attitude_hz: rate(&m.attitude_boot_s),
            attitude_target_hz: rate(&m.target_boot_s),
        },
        setpoint_hz: req.setpoint_hz,
        downlink_bytes_per_s: m.rx_bytes as f64 / wall,
        uplink_bytes_per_s: req.setpoint_hz * req.time_scale * req.setpoint_frame_bytes as f64
            + HEARTBEAT_BYTES_PER_S,
        capacity_bytes_per_s: req.capacity_bytes_per_s,
        downlink_use_pct: None,
        uplink_use_pct: None,
        loss_pct: if sent > 0 {
            100.0 * m.lost as f64 / sent as f64
        } else {
            0.0
        },
        attitude_gap_p99_ms: gap_p99,
        attitude_gap_max_ms: gap_max,
        radio: m.radio,
        problems: Vec::new(),
        warnings: Vec::new(),
    };
    check_rate("ATTITUDE", req.attitude_hz, b.achieved.attitude_hz, &mut b);
    check_rate(
        "ATTITUDE_TARGET",
        req.attitude_target_hz,
        b.achieved.attitude_target_hz,
        &mut b,
    );
    check_capacity(&mut b);
    check_quality(req, &mut b);
    b.verdict = match (b.problems.is_empty(), b.warnings.is_empty()) {
        (false, _) if override_refusal => "overridden",
        (false, _) => "refused",
        (true, false) => "warnings",
        (true, true) => "ok",
    };
    b
}

/// `run.json` `radio`: what a telemetry radio reported over the whole flight (RADIO_STATUS).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RadioRecord {
    /// RADIO_STATUS messages heard.
    pub samples: u64,
    /// The last one.
    pub last: RadioStatus,
    /// Lowest `rssi` and `remrssi` (radio units).
    pub min_rssi: u8,
    /// Lowest `remrssi`.
    pub min_remrssi: u8,
    /// Lowest free transmit buffer, %.
    pub min_txbuf: u8,
    /// Highest `noise` and `remnoise`.
    pub max_noise: u8,
    /// Highest `remnoise`.
    pub max_remnoise: u8,
    /// Smallest fade margin (rssi − noise, either end).
    pub min_margin: i32,
}

/// The running summary behind [`RadioRecord`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RadioSummary {
    record: Option<RadioRecord>,
}

impl RadioSummary {
    /// Take in one RADIO_STATUS.
    pub fn observe(&mut self, r: &RadioStatus) {
        let rec = self.record.get_or_insert(RadioRecord {
            samples: 0,
            last: *r,
            min_rssi: u8::MAX,
            min_remrssi: u8::MAX,
            min_txbuf: u8::MAX,
            max_noise: 0,
            max_remnoise: 0,
            min_margin: i32::MAX,
        });
        rec.samples += 1;
        rec.last = *r;
        rec.min_rssi = rec.min_rssi.min(r.rssi);
        rec.min_remrssi = rec.min_remrssi.min(r.remrssi);
        rec.min_txbuf = rec.min_txbuf.min(r.txbuf);
        rec.max_noise = rec.max_noise.max(r.noise);
        rec.max_remnoise = rec.max_remnoise.max(r.remnoise);
        rec.min_margin = rec.min_margin.min(r.margin());
    }

    /// The summary so far (`None` when no radio reported).
    pub fn record(&self) -> Option<RadioRecord> {
        self.record
    }

    /// The last RADIO_STATUS heard.
    pub fn last(&self) -> Option<RadioStatus> {
        self.record.map(|r| r.last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(capacity: Option<f64>) -> BudgetRequest {
        BudgetRequest {
            attitude_hz: Some(50.0),
            attitude_target_hz: Some(50.0),
            setpoint_hz: 50.0,
            time_scale: 1.0,
            setpoint_frame_bytes: 51,
            capacity_bytes_per_s: capacity,
            max_loss_pct: 20.0,
            link_timeout_s: 1.0,
        }
    }

    /// `n` seconds of ATTITUDE at `att` Hz and ATTITUDE_TARGET at `tgt` Hz, `bytes_s` B/s.
    fn measured(att: f64, tgt: f64, bytes_s: f64, n: f64) -> LinkMeasurement {
        let times = |hz: f64| (0..(hz * n) as usize).map(|k| k as f64 / hz).collect();
        LinkMeasurement {
            wall_s: n,
            attitude_boot_s: times(att),
            attitude_arrival_s: times(att),
            target_boot_s: times(tgt),
            rx_bytes: (bytes_s * n) as u64,
            frames: (att + tgt) as u64 * n as u64,
            lost: 0,
            radio: None,
        }
    }

    #[test]
    fn a_link_that_delivers_the_rates_is_ok() {
        let b = assess(&request(None), &measured(50.0, 50.0, 4500.0, 3.0), false);
        assert_eq!(b.verdict, "ok", "{b:?}");
        assert!((b.achieved.attitude_hz.unwrap() - 50.0).abs() < 1e-9);
        assert!((b.uplink_bytes_per_s - (50.0 * 51.0 + 21.0)).abs() < 1e-9);
        assert!(b.downlink_use_pct.is_none());
    }

    #[test]
    fn a_full_57600_baud_link_is_refused_with_the_numbers() {
        // The radio carries 5760 B/s; the vehicle fills it and ATTITUDE gets 30 of 50 Hz.
        let b = assess(
            &request(Some(5760.0)),
            &measured(30.0, 28.0, 5700.0, 3.0),
            false,
        );
        assert_eq!(b.verdict, "refused");
        let text = b.refusal();
        assert!(
            text.contains("ATTITUDE arrives at 30.0 Hz of the 50.0 Hz"),
            "{text}"
        );
        assert!(
            text.contains("5700 B/s on a link that carries 5760 B/s (99 %)"),
            "{text}"
        );
        let o = assess(
            &request(Some(5760.0)),
            &measured(30.0, 28.0, 5700.0, 3.0),
            true,
        );
        assert_eq!(o.verdict, "overridden");
    }

    #[test]
    fn near_limits_warn_and_loss_refuses() {
        let b = assess(
            &request(Some(5760.0)),
            &measured(49.0, 46.0, 4900.0, 3.0),
            false,
        );
        assert_eq!(b.verdict, "warnings", "{b:?}");
        assert_eq!(b.warnings.len(), 2, "{:?}", b.warnings); // target 92 %, downlink 85 %
        let mut m = measured(50.0, 50.0, 4000.0, 3.0);
        m.lost = m.frames / 3;
        let b = assess(&request(None), &m, false);
        assert_eq!(b.verdict, "refused");
        assert!(
            b.problems[0].contains("25.0 % of the vehicle's frames"),
            "{:?}",
            b.problems
        );
    }
}
