//! Flight plans: which signal drives which attitude axis, at what setpoint rate, for how long,
//! inside which safety envelope, and what the autopilot is expected to be doing.
//!
//! A plan is written in TOML (`excitation/plans/*.toml`), parsed into [`RawPlan`] and checked
//! once into a [`Plan`] by [`Plan::from_toml_str`]. Every problem is a [`PlanError`] naming the
//! field (e.g. `axes.roll.amplitude_deg`) and the allowed range.
//!
//! Time in a plan runs in three phases, all in vehicle seconds: `settle_before_s` holding trim,
//! `excite_s` of excitation (signal time `t = 0` at its start), `settle_after_s` holding trim.

use serde::{Deserialize, Serialize};

use crate::signals::{ramp_envelope, Chirp, Multisine, Prbs, Signal};

/// Why a plan was refused. `field` is the TOML path of the offending key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The text is not valid TOML or has an unknown/ill-typed key.
    #[error("plan is not valid TOML or has a wrong key: {0}")]
    Toml(String),
    /// A number outside its allowed range.
    #[error("`{field}` = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// TOML path of the key.
        field: String,
        /// The value given.
        value: f64,
        /// The allowed range, in words (with unit).
        allowed: String,
    },
    /// A key that this signal or plan needs is absent.
    #[error("`{field}` is missing: {why}")]
    Missing {
        /// TOML path of the key.
        field: String,
        /// What it is needed for.
        why: String,
    },
    /// A value that is not one of the allowed choices, or an inconsistent combination.
    #[error("`{field}` is invalid: {message}")]
    Invalid {
        /// TOML path of the key.
        field: String,
        /// What is wrong and what would be accepted.
        message: String,
    },
}

/// The attitude axes (and thrust) a plan can excite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Roll angle setpoint, rad.
    Roll,
    /// Pitch angle setpoint, rad.
    Pitch,
    /// Yaw angle setpoint, rad (offset from the captured trim yaw).
    Yaw,
    /// Thrust setpoint, fraction 0..1 added to the hover thrust.
    Thrust,
}

impl Axis {
    /// All axes in canonical order.
    pub const ALL: [Axis; 4] = [Axis::Roll, Axis::Pitch, Axis::Yaw, Axis::Thrust];

    /// Lower-case name as used in plans.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
            Axis::Yaw => "yaw",
            Axis::Thrust => "thrust",
        }
    }
}

/// One axis of a plan as written in TOML (`[axes.roll]` ...). Which keys are needed depends on
/// `signal`; see `docs/fly.md`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAxis {
    /// `sine`, `cosine`, `multisine`, `prbs`, `chirp`, `doublet`, `3211`, `steps` or `none`.
    pub signal: String,
    /// Peak amplitude in degrees (roll, pitch, yaw).
    pub amplitude_deg: Option<f64>,
    /// Peak amplitude as a thrust fraction (thrust axis only).
    pub amplitude: Option<f64>,
    /// Sine/cosine frequency, Hz.
    pub frequency_hz: Option<f64>,
    /// Sine phase, degrees.
    pub phase_deg: Option<f64>,
    /// Multisine band, Hz.
    pub f_min_hz: Option<f64>,
    /// Multisine band, Hz.
    pub f_max_hz: Option<f64>,
    /// Multisine period, s (default: the excitation length).
    pub period_s: Option<f64>,
    /// PRBS clock period, s.
    pub clock_period_s: Option<f64>,
    /// PRBS register length, bits (default 9).
    pub register_bits: Option<u32>,
    /// Seed of this axis (default: plan seed + axis number).
    pub seed: Option<u64>,
    /// Chirp start frequency, Hz.
    pub f_start_hz: Option<f64>,
    /// Chirp stop frequency, Hz.
    pub f_stop_hz: Option<f64>,
    /// Chirp fade-in, s.
    pub fade_in_s: Option<f64>,
    /// Chirp fade-out, s.
    pub fade_out_s: Option<f64>,
    /// Chirp time at the start frequency, s (default two cycles).
    pub const_freq_s: Option<f64>,
    /// Doublet pulse width, s.
    pub pulse_s: Option<f64>,
    /// 3-2-1-1 unit length, s.
    pub unit_s: Option<f64>,
    /// Step levels, degrees (angle axes).
    pub levels_deg: Option<Vec<f64>>,
    /// Step levels, thrust fraction (thrust axis).
    pub levels: Option<Vec<f64>>,
    /// Step hold time, s.
    pub hold_s: Option<f64>,
    /// Raised-cosine amplitude ramp at start and end of this axis' window, s (default 0).
    pub ramp_s: Option<f64>,
    /// Delay of this axis' window after the start of the excitation, s (default 0).
    pub start_s: Option<f64>,
    /// Length of this axis' window, s (default: to the end of the excitation).
    pub length_s: Option<f64>,
}

/// `[safety]`: the envelope checked on every telemetry sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// Abort when |roll| or |pitch| exceeds this, degrees (1..=80).
    pub max_tilt_deg: f64,
    /// Abort when any body rate exceeds this, degrees/s (10..=2000).
    pub max_rate_deg_s: f64,
    /// Abort when no ATTITUDE arrives for this long, s of wall time (0.1..=10).
    pub link_timeout_s: f64,
    /// Abort when no HEARTBEAT arrives from the vehicle for this long, s of wall time
    /// (1.5..=30, default 3: three missed 1 Hz heartbeats).
    #[serde(default = "default_heartbeat_timeout_s")]
    pub heartbeat_timeout_s: f64,
    /// Abort when more than this share of the vehicle's frames is lost (sequence gaps) over
    /// the last 2 s of wall time, % (1..=100, default 20; 100 never aborts).
    #[serde(default = "default_max_loss_pct")]
    pub max_loss_pct: f64,
    /// Abort when a telemetry radio's RADIO_STATUS shows a fade margin (rssi − noise, either
    /// end, in the radio's units) below this (0..=255, default 0: off).
    #[serde(default)]
    pub min_radio_margin: f64,
    /// Abort when a telemetry radio's RADIO_STATUS shows less free transmit buffer than this, %
    /// (0..=100, default 0: off).
    #[serde(default)]
    pub min_radio_txbuf_pct: f64,
}

fn default_heartbeat_timeout_s() -> f64 {
    3.0
}

fn default_max_loss_pct() -> f64 {
    20.0
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            max_tilt_deg: 30.0,
            max_rate_deg_s: 360.0,
            link_timeout_s: 1.0,
            heartbeat_timeout_s: default_heartbeat_timeout_s(),
            max_loss_pct: default_max_loss_pct(),
            min_radio_margin: 0.0,
            min_radio_txbuf_pct: 0.0,
        }
    }
}

/// `[telemetry]`: the stream rates mavid asks the vehicle for (MAV_CMD_SET_MESSAGE_INTERVAL),
/// Hz of vehicle time. Absent keys follow the setpoint rate (see [`Plan::attitude_hz`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryRates {
    /// ATTITUDE rate, Hz (1..=500; default max(setpoint_rate_hz, 50)). Every sample is checked
    /// against the safety envelope, so it is also the safety monitor's rate.
    pub attitude_hz: Option<f64>,
    /// ATTITUDE_TARGET rate, Hz (0..=500, 0: ask the vehicle to stop sending it; default as
    /// `attitude_hz`).
    pub attitude_target_hz: Option<f64>,
}

/// `[autopilot]`: what the vehicle must be doing for the plan to start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Autopilot {
    /// Flight mode the vehicle must be in (ArduCopter `GUIDED` / `GUIDED_NOGPS`, PX4 `OFFBOARD`).
    pub mode: String,
    /// Whether the vehicle must be armed before excitation starts.
    pub require_armed: bool,
    /// Thrust sent with every setpoint (ArduCopter: 0.5 = hold altitude), fraction 0..1.
    pub hover_thrust: f64,
}

impl Default for Autopilot {
    fn default() -> Self {
        Autopilot {
            mode: "GUIDED_NOGPS".into(),
            require_armed: true,
            hover_thrust: 0.5,
        }
    }
}

/// A plan as written in TOML, before checking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlan {
    /// Short name, used in run folder names (letters, digits, `-`, `_`).
    pub name: String,
    /// One line saying what the plan is for.
    #[serde(default)]
    pub description: String,
    /// Setpoint stream rate, Hz of vehicle time (1..=500).
    pub setpoint_rate_hz: f64,
    /// Hold trim before excitation, s (0..=120).
    #[serde(default)]
    pub settle_before_s: f64,
    /// Excitation length, s (1..=1800).
    pub excite_s: f64,
    /// Hold trim after excitation, s (0..=120).
    #[serde(default)]
    pub settle_after_s: f64,
    /// Seed of every random signal (recorded in the run).
    #[serde(default)]
    pub seed: u64,
    /// Safety envelope.
    #[serde(default)]
    pub safety: Safety,
    /// Autopilot expectations.
    #[serde(default)]
    pub autopilot: Autopilot,
    /// Telemetry stream rates.
    #[serde(default)]
    pub telemetry: TelemetryRates,
    /// Per-axis excitation, keyed `roll`, `pitch`, `yaw`, `thrust`.
    pub axes: std::collections::BTreeMap<String, RawAxis>,
}

/// One excited axis of a checked plan.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisExcitation {
    /// Which setpoint this drives.
    pub axis: Axis,
    /// The signal (values in rad, or thrust fraction).
    pub signal: Signal,
    /// Amplitude ramp at each end of the window, s.
    pub ramp_s: f64,
    /// Start of the window after excitation start, s.
    pub start_s: f64,
    /// Length of the window, s.
    pub length_s: f64,
}

impl AxisExcitation {
    /// Offset from trim at excitation time `t` (s): the signal (time counted from the start
    /// of this axis' window) times the ramp envelope; zero outside the window.
    pub fn value(&self, t: f64) -> f64 {
        let local = t - self.start_s;
        ramp_envelope(local, self.length_s, self.ramp_s) * self.signal.value(local)
    }
}

/// Setpoint offsets from trim: roll, pitch, yaw in rad and thrust as a fraction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Offsets {
    /// Roll offset, rad.
    pub roll: f64,
    /// Pitch offset, rad.
    pub pitch: f64,
    /// Yaw offset, rad.
    pub yaw: f64,
    /// Thrust offset, fraction.
    pub thrust: f64,
}

/// A checked plan: every number in range, every signal built.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The plan as written (kept for `run.json`).
    pub raw: RawPlan,
    /// Excited axes, in canonical order.
    pub axes: Vec<AxisExcitation>,
}

fn in_range(field: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, PlanError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(PlanError::OutOfRange {
            field: field.into(),
            value,
            allowed: format!("{lo} to {hi} {unit}").trim_end().into(),
        })
    }
}

fn positive(field: &str, value: f64, hi: f64, unit: &str) -> Result<f64, PlanError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(value)
    } else {
        Err(PlanError::OutOfRange {
            field: field.into(),
            value,
            allowed: format!("greater than 0 and at most {hi} {unit}")
                .trim_end()
                .into(),
        })
    }
}

fn need<T: Copy>(field: String, v: Option<T>, why: &str) -> Result<T, PlanError> {
    v.ok_or(PlanError::Missing {
        field,
        why: why.into(),
    })
}

/// `[telemetry]`: rates in range, and ATTITUDE often enough that the link timeout cannot trip
/// between two samples.
fn check_telemetry(raw: &RawPlan, link_timeout_s: f64) -> Result<(), PlanError> {
    let t = &raw.telemetry;
    if let Some(a) = t.attitude_hz {
        in_range("telemetry.attitude_hz", a, 1.0, 500.0, "Hz")?;
        let least = (2.0 / link_timeout_s).ceil();
        if a < least {
            return Err(PlanError::OutOfRange {
                field: "telemetry.attitude_hz".into(),
                value: a,
                allowed: format!(
                    "at least {least} Hz (two samples per safety.link_timeout_s = {link_timeout_s} s) and at most 500 Hz"
                ),
            });
        }
    }
    if let Some(a) = t.attitude_target_hz {
        in_range("telemetry.attitude_target_hz", a, 0.0, 500.0, "Hz")?;
    }
    Ok(())
}

impl Plan {
    /// The ATTITUDE rate to ask for, Hz: `telemetry.attitude_hz`, else max(setpoint rate, 50).
    pub fn attitude_hz(&self) -> f64 {
        self.raw
            .telemetry
            .attitude_hz
            .unwrap_or(self.raw.setpoint_rate_hz.max(50.0))
    }

    /// The ATTITUDE_TARGET rate to ask for, Hz (0: off): `telemetry.attitude_target_hz`, else
    /// [`Plan::attitude_hz`].
    pub fn attitude_target_hz(&self) -> f64 {
        self.raw
            .telemetry
            .attitude_target_hz
            .unwrap_or_else(|| self.attitude_hz())
    }

    /// Parse and check a plan from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Plan, PlanError> {
        let raw: RawPlan = toml::from_str(text).map_err(|e| PlanError::Toml(e.to_string()))?;
        Plan::from_raw(raw)
    }

    /// Check a parsed plan and build its signals.
    pub fn from_raw(raw: RawPlan) -> Result<Plan, PlanError> {
        if raw.name.is_empty()
            || !raw
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(PlanError::Invalid {
                field: "name".into(),
                message: format!(
                    "{:?}: use 1 or more letters, digits, '-' or '_' (it names run folders)",
                    raw.name
                ),
            });
        }
        let rate = in_range("setpoint_rate_hz", raw.setpoint_rate_hz, 1.0, 500.0, "Hz")?;
        in_range("settle_before_s", raw.settle_before_s, 0.0, 120.0, "s")?;
        in_range("settle_after_s", raw.settle_after_s, 0.0, 120.0, "s")?;
        let excite = in_range("excite_s", raw.excite_s, 1.0, 1800.0, "s")?;
        let s = &raw.safety;
        let max_tilt = in_range("safety.max_tilt_deg", s.max_tilt_deg, 1.0, 80.0, "deg")?;
        in_range(
            "safety.max_rate_deg_s",
            s.max_rate_deg_s,
            10.0,
            2000.0,
            "deg/s",
        )?;
        let link_timeout = in_range("safety.link_timeout_s", s.link_timeout_s, 0.1, 10.0, "s")?;
        in_range(
            "safety.heartbeat_timeout_s",
            s.heartbeat_timeout_s,
            1.5,
            30.0,
            "s",
        )?;
        in_range("safety.max_loss_pct", s.max_loss_pct, 1.0, 100.0, "%")?;
        in_range(
            "safety.min_radio_margin",
            s.min_radio_margin,
            0.0,
            255.0,
            "",
        )?;
        in_range(
            "safety.min_radio_txbuf_pct",
            s.min_radio_txbuf_pct,
            0.0,
            100.0,
            "%",
        )?;
        check_telemetry(&raw, link_timeout)?;
        let hover = in_range(
            "autopilot.hover_thrust",
            raw.autopilot.hover_thrust,
            0.0,
            1.0,
            "",
        )?;
        const MODES: [&str; 4] = ["GUIDED", "GUIDED_NOGPS", "OFFBOARD", "ANY"];
        if !MODES.contains(&raw.autopilot.mode.as_str()) {
            return Err(PlanError::Invalid {
                field: "autopilot.mode".into(),
                message: format!("{:?}: allowed {}", raw.autopilot.mode, MODES.join(", ")),
            });
        }
        if raw.axes.is_empty() {
            return Err(PlanError::Missing {
                field: "axes".into(),
                why: "a plan needs at least one of [axes.roll], [axes.pitch], [axes.yaw], [axes.thrust]".into(),
            });
        }
        // Multisine axes share the harmonic grid: count them first.
        let multisine_axes: Vec<String> = Axis::ALL
            .iter()
            .filter(|a| {
                raw.axes
                    .get(a.name())
                    .is_some_and(|r| r.signal == "multisine")
            })
            .map(|a| a.name().to_string())
            .collect();
        for key in raw.axes.keys() {
            if !Axis::ALL.iter().any(|a| a.name() == key) {
                return Err(PlanError::Invalid {
                    field: format!("axes.{key}"),
                    message: "unknown axis: allowed roll, pitch, yaw, thrust".into(),
                });
            }
        }
        let mut axes = Vec::new();
        for (index, axis) in Axis::ALL.iter().enumerate() {
            let Some(r) = raw.axes.get(axis.name()) else {
                continue;
            };
            let ctx = AxisContext {
                axis: *axis,
                index: index as u64,
                rate,
                excite,
                max_tilt,
                hover,
                seed: raw.seed,
                grid: multisine_axes
                    .iter()
                    .position(|n| n == axis.name())
                    .map(|i| (i as u32, multisine_axes.len() as u32)),
            };
            if let Some(e) = build_axis(r, &ctx)? {
                axes.push(e);
            }
        }
        Ok(Plan { raw, axes })
    }

    /// Plan name.
    pub fn name(&self) -> &str {
        &self.raw.name
    }

    /// Setpoint offsets from trim at excitation time `t` (s since excitation start).
    pub fn offsets(&self, t: f64) -> Offsets {
        let mut o = Offsets::default();
        if !(0.0..=self.raw.excite_s).contains(&t) {
            return o;
        }
        for a in &self.axes {
            let v = a.value(t);
            match a.axis {
                Axis::Roll => o.roll = v,
                Axis::Pitch => o.pitch = v,
                Axis::Yaw => o.yaw = v,
                Axis::Thrust => o.thrust = v,
            }
        }
        o
    }

    /// Total length of the three phases, s.
    pub fn total_s(&self) -> f64 {
        self.raw.settle_before_s + self.raw.excite_s + self.raw.settle_after_s
    }

    /// The excited axes, in canonical order.
    pub fn excited_axes(&self) -> Vec<Axis> {
        self.axes.iter().map(|a| a.axis).collect()
    }
}

struct AxisContext {
    axis: Axis,
    index: u64,
    rate: f64,
    excite: f64,
    max_tilt: f64,
    hover: f64,
    seed: u64,
    grid: Option<(u32, u32)>,
}

fn amplitude(r: &RawAxis, c: &AxisContext) -> Result<f64, PlanError> {
    let p = c.axis.name();
    match c.axis {
        Axis::Thrust => {
            if r.amplitude_deg.is_some() {
                return Err(PlanError::Invalid {
                    field: format!("axes.{p}.amplitude_deg"),
                    message:
                        "thrust is not an angle: give `amplitude` as a fraction of full thrust"
                            .into(),
                });
            }
            let a = need(
                format!("axes.{p}.amplitude"),
                r.amplitude,
                "the thrust excitation amplitude (fraction of full thrust)",
            )?;
            let hi = c.hover.min(1.0 - c.hover).min(0.5);
            positive(
                &format!("axes.{p}.amplitude"),
                a,
                hi,
                "(thrust fraction; hover ± amplitude must stay in 0..1)",
            )
        }
        _ => {
            if r.amplitude.is_some() {
                return Err(PlanError::Invalid {
                    field: format!("axes.{p}.amplitude"),
                    message: "angle axes take `amplitude_deg`".into(),
                });
            }
            let a = need(
                format!("axes.{p}.amplitude_deg"),
                r.amplitude_deg,
                "the excitation amplitude in degrees",
            )?;
            let hi = if c.axis == Axis::Yaw {
                90.0
            } else {
                c.max_tilt
            };
            let why = if c.axis == Axis::Yaw {
                "deg"
            } else {
                "deg (safety.max_tilt_deg)"
            };
            Ok(positive(&format!("axes.{p}.amplitude_deg"), a, hi, why)?.to_radians())
        }
    }
}

/// Check one `[axes.*]` table and build its excitation; `None` for `signal = "none"`.
fn build_axis(r: &RawAxis, c: &AxisContext) -> Result<Option<AxisExcitation>, PlanError> {
    let (start_s, length_s, ramp_s) = axis_window(r, c)?;
    let seed = r.seed.unwrap_or(c.seed.wrapping_add(c.index));
    let signal = match r.signal.as_str() {
        "none" => return Ok(None),
        "sine" | "cosine" => sine_signal(r, c)?,
        "multisine" => multisine_signal(r, c, length_s)?,
        "prbs" => prbs_signal(r, c, length_s, seed)?,
        "chirp" => chirp_signal(r, c, length_s)?,
        "doublet" => doublet_signal(r, c, length_s)?,
        "3211" => three_two_one_one_signal(r, c, length_s)?,
        "steps" => steps_signal(r, c, length_s)?,
        other => {
            return Err(PlanError::Invalid {
                field: axis_field(c, "signal"),
                message: format!("{other:?}: allowed sine, cosine, multisine, prbs, chirp, doublet, 3211, steps, none"),
            });
        }
    };
    Ok(Some(AxisExcitation {
        axis: c.axis,
        signal,
        ramp_s,
        start_s,
        length_s,
    }))
}

/// TOML path of key `k` of this axis, e.g. `axes.roll.start_s`.
fn axis_field(c: &AxisContext, k: &str) -> String {
    format!("axes.{}.{k}", c.axis.name())
}

/// The axis window inside the excitation phase: (start_s, length_s, ramp_s).
fn axis_window(r: &RawAxis, c: &AxisContext) -> Result<(f64, f64, f64), PlanError> {
    let f = |k: &str| axis_field(c, k);
    let start_s = in_range(&f("start_s"), r.start_s.unwrap_or(0.0), 0.0, c.excite, "s")?;
    let length_s = positive(
        &f("length_s"),
        r.length_s.unwrap_or(c.excite - start_s),
        c.excite - start_s,
        "s (start_s + length_s must fit in excite_s)",
    )?;
    let ramp_s = in_range(
        &f("ramp_s"),
        r.ramp_s.unwrap_or(0.0),
        0.0,
        length_s / 2.0,
        "s (half the axis window)",
    )?;
    Ok((start_s, length_s, ramp_s))
}

/// `sine` or `cosine` (a sine with 90° more phase).
fn sine_signal(r: &RawAxis, c: &AxisContext) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let nyquist = c.rate / 2.0;
    let amplitude = amplitude(r, c)?;
    let fr = need(f("frequency_hz"), r.frequency_hz, "the sine frequency")?;
    let frequency_hz = positive(
        &f("frequency_hz"),
        fr,
        nyquist,
        "Hz (half the setpoint rate)",
    )?;
    let base = if r.signal == "cosine" { 90.0 } else { 0.0 };
    let phase_deg = in_range(
        &f("phase_deg"),
        r.phase_deg.unwrap_or(0.0),
        -360.0,
        360.0,
        "deg",
    )?;
    Ok(Signal::Sine {
        amplitude,
        frequency_hz,
        phase: (base + phase_deg).to_radians(),
    })
}

/// `multisine` on this axis's share of the harmonic grid.
fn multisine_signal(r: &RawAxis, c: &AxisContext, length_s: f64) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let nyquist = c.rate / 2.0;
    let amplitude = amplitude(r, c)?;
    let period_s = positive(
        &f("period_s"),
        r.period_s.unwrap_or(length_s),
        length_s,
        "s (the axis window)",
    )?;
    let f_min = need(f("f_min_hz"), r.f_min_hz, "the lowest excited frequency")?;
    let f_min = positive(&f("f_min_hz"), f_min, nyquist, "Hz")?;
    let f_max = need(f("f_max_hz"), r.f_max_hz, "the highest excited frequency")?;
    let f_max = in_range(
        &f("f_max_hz"),
        f_max,
        f_min,
        nyquist,
        "Hz (from f_min_hz to half the setpoint rate)",
    )?;
    let (gi, gc) = c.grid.unwrap_or((0, 1));
    let m = Multisine::new(amplitude, period_s, f_min, f_max, gi, gc).ok_or_else(|| PlanError::Invalid {
        field: f("period_s"),
        message: format!(
            "no harmonic of 1/period_s = {:.4} Hz falls in {f_min}..{f_max} Hz on grid {gi} of {gc}: lengthen period_s or widen the band",
            1.0 / period_s
        ),
    })?;
    Ok(Signal::Multisine(m))
}

/// `prbs` with bit time `clock_period_s` from a shift register seeded by `seed`.
fn prbs_signal(
    r: &RawAxis,
    c: &AxisContext,
    length_s: f64,
    seed: u64,
) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let amplitude = amplitude(r, c)?;
    let cp = need(f("clock_period_s"), r.clock_period_s, "the PRBS bit time")?;
    let cp = in_range(
        &f("clock_period_s"),
        cp,
        1.0 / c.rate,
        length_s,
        "s (one setpoint period to the axis window)",
    )?;
    let bits = r.register_bits.unwrap_or(9);
    let p = Prbs::new(amplitude, cp, bits, seed).ok_or_else(|| PlanError::OutOfRange {
        field: f("register_bits"),
        value: f64::from(bits),
        allowed: "5 to 16 bits".into(),
    })?;
    Ok(Signal::Prbs(p))
}

/// `chirp` from `f_start_hz` to `f_stop_hz` over the axis window.
fn chirp_signal(r: &RawAxis, c: &AxisContext, length_s: f64) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let nyquist = c.rate / 2.0;
    let amplitude = amplitude(r, c)?;
    let f0 = need(f("f_start_hz"), r.f_start_hz, "the chirp start frequency")?;
    let f0 = positive(&f("f_start_hz"), f0, nyquist, "Hz")?;
    let f1 = need(f("f_stop_hz"), r.f_stop_hz, "the chirp stop frequency")?;
    if f1.is_nan() || f1 <= f0 {
        return Err(PlanError::OutOfRange {
            field: f("f_stop_hz"),
            value: f1,
            allowed: format!("above f_start_hz = {f0} and at most {nyquist} Hz"),
        });
    }
    let f1 = in_range(
        &f("f_stop_hz"),
        f1,
        f0,
        nyquist,
        "Hz (half the setpoint rate)",
    )?;
    let fade_in_s = in_range(
        &f("fade_in_s"),
        r.fade_in_s.unwrap_or(0.0),
        0.0,
        length_s / 2.0,
        "s",
    )?;
    let fade_out_s = in_range(
        &f("fade_out_s"),
        r.fade_out_s.unwrap_or(0.0),
        0.0,
        length_s / 2.0,
        "s",
    )?;
    let const_freq_s = in_range(
        &f("const_freq_s"),
        r.const_freq_s.unwrap_or(2.0 / f0),
        0.0,
        length_s / 2.0,
        "s (half the axis window)",
    )?;
    Ok(Signal::Chirp(Chirp {
        amplitude,
        f_start_hz: f0,
        f_stop_hz: f1,
        record_s: length_s,
        fade_in_s,
        fade_out_s,
        const_freq_s,
    }))
}

/// `doublet`: two opposite pulses of `pulse_s`.
fn doublet_signal(r: &RawAxis, c: &AxisContext, length_s: f64) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let amplitude = amplitude(r, c)?;
    let w = need(f("pulse_s"), r.pulse_s, "the doublet pulse width")?;
    let pulse_s = positive(
        &f("pulse_s"),
        w,
        length_s / 2.0,
        "s (two pulses must fit the axis window)",
    )?;
    Ok(Signal::Doublet { amplitude, pulse_s })
}

/// `3211`: pulses of 3, 2, 1 and 1 units of `unit_s`.
fn three_two_one_one_signal(
    r: &RawAxis,
    c: &AxisContext,
    length_s: f64,
) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let amplitude = amplitude(r, c)?;
    let u = need(f("unit_s"), r.unit_s, "the 3-2-1-1 unit length")?;
    let unit_s = positive(
        &f("unit_s"),
        u,
        length_s / 7.0,
        "s (seven units must fit the axis window)",
    )?;
    Ok(Signal::ThreeTwoOneOne { amplitude, unit_s })
}

/// `steps`: each level held for `hold_s`.
fn steps_signal(r: &RawAxis, c: &AxisContext, length_s: f64) -> Result<Signal, PlanError> {
    let f = |k: &str| axis_field(c, k);
    let hold = need(f("hold_s"), r.hold_s, "how long each level is held")?;
    let hold_s = positive(&f("hold_s"), hold, length_s, "s")?;
    let levels = step_levels(r, c)?;
    if levels.is_empty() {
        return Err(PlanError::Missing {
            field: f("levels"),
            why: "at least one level".into(),
        });
    }
    Ok(Signal::Steps { levels, hold_s })
}

/// The step levels, checked: thrust fractions in `levels`, angles in `levels_deg` (turned into
/// rad).
fn step_levels(r: &RawAxis, c: &AxisContext) -> Result<Vec<f64>, PlanError> {
    let p = c.axis.name();
    let f = |k: &str| axis_field(c, k);
    match c.axis {
        Axis::Thrust => {
            let l = r.levels.clone().ok_or(PlanError::Missing {
                field: f("levels"),
                why: "the step levels (thrust fraction)".into(),
            })?;
            let hi = c.hover.min(1.0 - c.hover);
            for (i, v) in l.iter().enumerate() {
                in_range(
                    &format!("axes.{p}.levels[{i}]"),
                    *v,
                    -hi,
                    hi,
                    "(thrust fraction; hover + level must stay in 0..1)",
                )?;
            }
            Ok(l)
        }
        _ => {
            let l = r.levels_deg.clone().ok_or(PlanError::Missing {
                field: f("levels_deg"),
                why: "the step levels in degrees".into(),
            })?;
            let hi = if c.axis == Axis::Yaw {
                90.0
            } else {
                c.max_tilt
            };
            for (i, v) in l.iter().enumerate() {
                in_range(&format!("axes.{p}.levels_deg[{i}]"), *v, -hi, hi, "deg")?;
            }
            Ok(l.iter().map(|d| d.to_radians()).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "t"
setpoint_rate_hz = 50
settle_before_s = 1
excite_s = 20
settle_after_s = 1
[axes.roll]
signal = "multisine"
amplitude_deg = 5
f_min_hz = 0.1
f_max_hz = 2
[axes.pitch]
signal = "multisine"
amplitude_deg = 5
f_min_hz = 0.1
f_max_hz = 2
"#;

    #[test]
    fn a_good_plan_parses_and_stays_within_amplitude() {
        let p = Plan::from_toml_str(BASE).unwrap();
        assert_eq!(p.excited_axes(), vec![Axis::Roll, Axis::Pitch]);
        for i in 0..2000 {
            let o = p.offsets(i as f64 * 0.01);
            assert!(o.roll.abs() <= 5f64.to_radians() + 1e-9);
        }
        assert_eq!(p.offsets(-0.5), Offsets::default());
    }

    #[test]
    fn bad_values_name_the_field_and_range() {
        let bad = BASE.replace(
            "amplitude_deg = 5\nf_min_hz = 0.1",
            "amplitude_deg = 50\nf_min_hz = 0.1",
        );
        let e = Plan::from_toml_str(&bad).unwrap_err();
        match e {
            PlanError::OutOfRange { field, allowed, .. } => {
                assert_eq!(field, "axes.roll.amplitude_deg");
                assert!(allowed.contains("30"), "{allowed}");
            }
            other => panic!("{other:?}"),
        }
        let bad = BASE.replace("setpoint_rate_hz = 50", "setpoint_rate_hz = 0");
        assert!(Plan::from_toml_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("setpoint_rate_hz"));
        let bad = BASE.replace("f_max_hz = 2\n[axes.pitch]", "f_max_hz = 40\n[axes.pitch]");
        assert!(Plan::from_toml_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("axes.roll.f_max_hz"));
        let bad = BASE.replace(
            "signal = \"multisine\"\namplitude_deg = 5\nf_min_hz = 0.1\nf_max_hz = 2\n[axes.pitch]",
            "signal = \"square\"\n[axes.pitch]",
        );
        assert!(Plan::from_toml_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("axes.roll.signal"));
        let bad = format!("{BASE}\nbogus = 1\n");
        assert!(matches!(Plan::from_toml_str(&bad), Err(PlanError::Toml(_))));
    }
}
