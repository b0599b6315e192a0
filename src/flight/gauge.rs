//! The live data-quality gauge of a flight and its verdict (docs/fly.md, "Data quality").
//!
//! While the excitation runs, the gauge reads the setpoints sent so far (copied from the
//! setpoint thread's record in one short lock, only the new ones) and the ATTITUDE samples
//! received, and every half second of vehicle time computes per excited axis the running
//! coherence from setpoint to attitude over the plan's band ([`crate::freq::gauge::reading`]).
//! It runs on the message pump, never on the setpoint thread. At the end, the verdict per axis
//! comes from [`crate::freq::analyze`] on the excitation phase of the dataset.

use serde::Serialize;

use super::recorder::CommandRecord;
use crate::data::Dataset;
use crate::freq::gauge::{reading, GaugeReading};
use crate::freq::{analyze, AnalyzeSettings, AxisVerdict};
use crate::link::AttitudeSample;
use mavid_excitation::plan::{Axis, AxisExcitation};
use mavid_excitation::{Plan, Signal};

/// Vehicle seconds between two readings.
pub const INTERVAL_S: f64 = 0.5;
/// The dataset's `phase` code of the excitation.
const EXCITE: u8 = 1;

/// The band an excitation signal means to cover, Hz (`None` for signals without one).
pub fn signal_band(signal: &Signal, rate_hz: f64) -> Option<(f64, f64)> {
    let nyq = 0.5 * rate_hz;
    let b = match signal {
        Signal::Chirp(c) => (c.f_start_hz, c.f_stop_hz),
        Signal::Multisine(m) => {
            let f = m.frequencies_hz();
            (*f.first()?, *f.last()?)
        }
        Signal::Sine { frequency_hz, .. } => (0.8 * frequency_hz, 1.25 * frequency_hz),
        Signal::Prbs(p) => (
            1.0 / (p.period_clocks() as f64 * p.clock_period_s),
            0.44 / p.clock_period_s,
        ),
        Signal::Doublet { pulse_s, .. } => (0.1 / pulse_s, 1.0 / pulse_s),
        Signal::ThreeTwoOneOne { unit_s, .. } => (0.05 / unit_s, 1.0 / unit_s),
        Signal::Steps { .. } | Signal::Zero => return None,
    };
    (b.0 > 0.0 && b.1 > b.0).then_some((b.0, b.1.min(nyq)))
}

/// The axis name used in readings and verdicts.
fn axis_name(a: Axis) -> Option<&'static str> {
    match a {
        Axis::Roll => Some("roll"),
        Axis::Pitch => Some("pitch"),
        Axis::Yaw => Some("yaw"),
        Axis::Thrust => None,
    }
}

/// What `run.json` holds of the gauge (`quality`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct QualityRecord {
    /// Readings made during the excitation.
    pub updates: u64,
    /// Longest vehicle time between two readings (or from the excitation's start to the
    /// first), s.
    pub max_interval_s: f64,
    /// The last reading of each excited axis.
    pub readings: Vec<GaugeReading>,
    /// The verdict of each excited axis on the recorded excitation.
    pub verdicts: Vec<AxisVerdict>,
}

/// The running state of the gauge.
#[derive(Debug, Default)]
pub struct LiveGauge {
    commands: Vec<CommandRecord>,
    last_at: Option<f64>,
    started_at: Option<f64>,
    /// The latest reading per excited axis.
    pub readings: Vec<GaugeReading>,
    /// The record so far.
    pub record: QualityRecord,
}

/// Linear interpolation of the ATTITUDE samples' `f` at vehicle time `t`.
fn attitude_at(att: &[AttitudeSample], t: f64, f: fn(&AttitudeSample) -> f64) -> Option<f64> {
    let k = att.partition_point(|a| a.time_boot_s < t);
    if k == 0 || k >= att.len() {
        return None;
    }
    let (a, b) = (&att[k - 1], &att[k]);
    let w = (t - a.time_boot_s) / (b.time_boot_s - a.time_boot_s).max(1e-9);
    Some(f(a) + w * (f(b) - f(a)))
}

impl LiveGauge {
    /// Whether a reading is due at vehicle time `now` (half a second after the last one).
    pub fn due(&self, now: f64) -> bool {
        self.last_at.is_none_or(|t| now - t >= INTERVAL_S)
    }

    /// Take in the setpoints sent since the last call (`new`: the record from index
    /// [`Self::known`] on) and, when due, make a reading from them and `attitude`.
    pub fn update(
        &mut self,
        new: &[CommandRecord],
        attitude: &[(f64, AttitudeSample)],
        plan: &Plan,
        now: f64,
    ) {
        self.commands.extend_from_slice(new);
        let excite: Vec<&CommandRecord> =
            self.commands.iter().filter(|c| c.phase == EXCITE).collect();
        let Some(first) = excite.first() else {
            return;
        };
        let start = *self.started_at.get_or_insert(first.t_boot);
        let since = now - self.last_at.unwrap_or(start);
        self.record.max_interval_s = self.record.max_interval_s.max(since);
        self.last_at = Some(now);
        let att: Vec<AttitudeSample> = attitude.iter().map(|(_, a)| *a).collect();
        let rate = plan.raw.setpoint_rate_hz;
        let mut out = Vec::new();
        for ax in &plan.axes {
            if let Some(r) = axis_reading(ax, &excite, &att, rate) {
                out.push(r);
            }
        }
        self.record.updates += 1;
        self.readings = out;
        self.record.readings = self.readings.clone();
    }

    /// Setpoints taken in so far (the index in the setpoint record to copy from next).
    pub fn known(&self) -> usize {
        self.commands.len()
    }

    /// The progress-line form: one short reading per axis.
    pub fn short(&self) -> Vec<String> {
        self.readings.iter().map(GaugeReading::short).collect()
    }
}

/// A setpoint's value on one axis.
type CommandField = fn(&CommandRecord) -> f64;
/// A measurement's value on one axis.
type AttitudeField = fn(&AttitudeSample) -> f64;

/// One axis's reading on the excitation so far.
fn axis_reading(
    ax: &AxisExcitation,
    excite: &[&CommandRecord],
    att: &[AttitudeSample],
    rate: f64,
) -> Option<GaugeReading> {
    let name = axis_name(ax.axis)?;
    let band = signal_band(&ax.signal, rate)?;
    let (cmd_f, meas_f): (CommandField, AttitudeField) = match ax.axis {
        Axis::Roll => (|c| c.roll, |a| a.roll),
        Axis::Pitch => (|c| c.pitch, |a| a.pitch),
        _ => (|c| c.yaw, |a| a.yaw),
    };
    let (mut cmd, mut meas) = (
        Vec::with_capacity(excite.len()),
        Vec::with_capacity(excite.len()),
    );
    for c in excite {
        if let Some(m) = attitude_at(att, c.t_boot, meas_f) {
            cmd.push(cmd_f(c));
            meas.push(m);
        }
    }
    if ax.axis == Axis::Yaw {
        crate::data::resample::unwrap_angle(&mut meas);
    }
    reading(name, &cmd, &meas, rate, band)
}

/// The verdict of each excited axis on the excitation phase of the flight's dataset: the
/// analysis of `<axis>_cmd` → `<axis>` with the plan's band as the intended one.
pub fn verdicts(data: &Dataset, plan: &Plan) -> Vec<AxisVerdict> {
    let Some(phase) = data.index_of("phase") else {
        return Vec::new();
    };
    let rows: Vec<usize> = (0..data.len())
        .filter(|&k| data.values[(k, phase)].round() as u8 == EXCITE)
        .collect();
    let excite = Dataset {
        values: data.values.select_rows(&rows),
        ..data.clone()
    };
    let rate = plan.raw.setpoint_rate_hz;
    let mut out = Vec::new();
    for ax in &plan.axes {
        let Some(name) = axis_name(ax.axis) else {
            continue;
        };
        let settings = AnalyzeSettings {
            intended_band_hz: signal_band(&ax.signal, rate),
            ..AnalyzeSettings::default()
        };
        let v = analyze(
            &excite,
            &[format!("{name}_cmd")],
            &[name.to_string()],
            None,
            &settings,
        );
        out.push(match v {
            Ok(a) => a
                .axes
                .into_iter()
                .next()
                .unwrap_or_else(|| no_verdict(name, "no analysis")),
            Err(e) => no_verdict(name, &e.to_string()),
        });
    }
    out
}

fn no_verdict(name: &str, why: &str) -> AxisVerdict {
    AxisVerdict {
        axis: name.to_string(),
        input: format!("{name}_cmd"),
        informative: false,
        band_hz: None,
        text: format!("{name}: not informative — {why}"),
    }
}
