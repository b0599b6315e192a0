//! The telemetry budget's measurement, after the stream rates are asked for and before anything
//! changes mode or arms: a few seconds of what the link delivers, assessed by
//! [`crate::flight::budget::assess`].

use std::time::{Duration, Instant};

use mavlink::MavHeader;

use super::{Flight, Phase};
use crate::flight::budget::{assess, BudgetRequest, LinkMeasurement};
use crate::flight::safety::AbortReason;
use crate::link::codec::encode;
use crate::link::stream::attitude_setpoint;

/// Bytes a MAVLink 2 signature adds to a frame.
const SIGNATURE_BYTES: usize = 13;

impl Flight<'_> {
    /// Measure the link for `link_check_s` of vehicle time (at least 1 s of wall time), then
    /// refuse (an abort of kind `link_budget`, nothing armed yet) when the plan needs more than
    /// the link gives, or note the warnings. Skipped when `link_check_s` is 0.
    pub(super) async fn measure_link(&mut self) -> Result<(), AbortReason> {
        if self.opts.link_check_s <= 0.0 {
            return Ok(());
        }
        self.enter(Phase::MeasureLink);
        let (n_att, n_tgt) = (self.recording.attitude.len(), self.recording.targets.len());
        let before = self.link.stats();
        let t0 = Instant::now();
        let until = self.vehicle_now() + self.opts.link_check_s;
        let scale = self.opts.time_scale.max(1e-3);
        let longest = Duration::from_secs_f64(self.opts.link_check_s / scale + 5.0);
        self.pump_until(
            Some(longest),
            |f| f.vehicle_now() >= until && t0.elapsed() >= Duration::from_secs(1),
            true,
        )
        .await?;
        let st = self.link.stats().since(&before);
        let att = &self.recording.attitude[n_att..];
        let m = LinkMeasurement {
            wall_s: t0.elapsed().as_secs_f64(),
            attitude_boot_s: att.iter().map(|(_, a)| a.time_boot_s).collect(),
            attitude_arrival_s: att.iter().map(|(t, _)| *t).collect(),
            target_boot_s: self.recording.targets[n_tgt..]
                .iter()
                .map(|t| t.time_boot_s)
                .collect(),
            rx_bytes: st.bytes_received,
            frames: st.frames_received,
            lost: st.packets_lost,
            radio: self.radio.last(),
        };
        let b = assess(&self.budget_request(), &m, self.opts.ignore_link_budget);
        tracing::info!(
            "link budget {}: {:.0} B/s down, {:.0} B/s up needed",
            b.verdict,
            b.downlink_bytes_per_s,
            b.uplink_bytes_per_s
        );
        for w in &b.warnings {
            self.notes.push(format!("link budget: {w}"));
        }
        if b.verdict == "overridden" {
            for p in &b.problems {
                self.notes.push(format!(
                    "link budget (ignored by --ignore-link-budget): {p}"
                ));
            }
        }
        let refused = (b.verdict == "refused").then(|| b.refusal());
        self.link_budget = Some(b);
        match refused {
            Some(message) => Err(AbortReason::LinkBudget { message }),
            None => Ok(()),
        }
    }

    /// What the plan asks of the link.
    fn budget_request(&self) -> BudgetRequest {
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let sample = attitude_setpoint((1, 1), 123_456, 0.1, -0.1, 1.0, 0.5);
        let signature = if self.link.is_signed() {
            SIGNATURE_BYTES
        } else {
            0
        };
        let accepted = |k: usize, hz: f64| self.rates_accepted[k].then_some(hz);
        let raw = &self.opts.plan.raw;
        BudgetRequest {
            attitude_hz: accepted(0, self.opts.telemetry_rate_hz),
            attitude_target_hz: accepted(1, self.opts.attitude_target_rate_hz),
            setpoint_hz: raw.setpoint_rate_hz,
            time_scale: self.opts.time_scale,
            setpoint_frame_bytes: encode(header, &sample, None).len() + signature,
            capacity_bytes_per_s: self.opts.capacity_bytes_per_s,
            max_loss_pct: raw.safety.max_loss_pct,
            link_timeout_s: raw.safety.link_timeout_s,
        }
    }
}
