//! The `sysid` preset: ArduPilot's onboard system-identification mode (Copter `SYSTEMID`,
//! mode 25; QuadPlane `Q_SYSID`), which injects a logarithmic chirp and logs
//!
//! - `SIDS` once per run: `Ax` the axis excited (1–3 attitude input roll/pitch/yaw, 4–6 the
//!   same in recovery, 7–9 rate roll/pitch/yaw, 10–13 mixer roll/pitch/yaw/throttle), `Mag`,
//!   `FSt`/`FSp` (start/stop frequency, Hz), `TFin`, `TC`, `TR`, `TFout` (s);
//! - `SIDD` at the fast attitude rate: `Time` (s into the waveform), `Targ` (the waveform
//!   sample: degrees for attitude axes, deg/s for rate axes, a fraction for mixer axes), `F`
//!   (its frequency, Hz), `Gx`, `Gy`, `Gz` (body rates, deg/s), `Ax`, `Ay`, `Az` (m/s²).
//!
//! The preset pairs the injected waveform `SIDD.Targ` (converted to rad or rad/s) with the
//! response of the excited axis: `ATT.Roll`/`Pitch`/`Yaw` for attitude axes, the body rate
//! `SIDD.Gx`/`Gy`/`Gz` for rate and mixer axes (field names and units from ArduPilot's
//! `AP_Logger/LogStructure.h` and `ArduCopter/mode_systemid.cpp`).

use crate::data::log::Log;
use crate::data::DataError;

/// The topics the preset reads.
pub const TOPICS: [&str; 3] = ["SIDD", "SIDS", "ATT"];

/// The injected waveform's channel.
pub const TARGET: &str = "SIDD.Targ";

/// The axis excited, from `SIDS.Ax` (the first run's when the log has several).
fn axis(log: &Log) -> Result<u8, DataError> {
    let unavailable = |missing: &str| DataError::PresetUnavailable {
        preset: "sysid".into(),
        format: log.format.name(),
        missing: missing.into(),
    };
    if log.series(TARGET).is_none() {
        return Err(unavailable(
            "SIDD.Targ (the log has no SYSTEMID-mode flight)",
        ));
    }
    let (_, ax, _) = log
        .series("SIDS.Ax")
        .ok_or_else(|| unavailable("SIDS.Ax (the settings of the SYSTEMID run)"))?;
    let a = ax.first().copied().unwrap_or(0.0).round();
    if !(1.0..=13.0).contains(&a) {
        return Err(unavailable(&format!(
            "a supported SIDS.Ax (got {a}; 1-13: attitude, recovery, rate or mixer roll/pitch/yaw/throttle)"
        )));
    }
    Ok(a as u8)
}

/// Channel names chosen by the preset and notes on the choice.
pub type Choice = (Vec<String>, Vec<String>, Vec<String>);

/// (inputs, outputs, notes) of the preset on `log`.
pub fn channels(log: &Log) -> Result<Choice, DataError> {
    let a = axis(log)?;
    let output = match a {
        1 | 4 => "ATT.Roll",
        2 | 5 => "ATT.Pitch",
        3 | 6 => "ATT.Yaw",
        7 | 10 => "SIDD.Gx",
        8 | 11 => "SIDD.Gy",
        9 | 12 => "SIDD.Gz",
        _ => "SIDD.Az",
    };
    let mut notes = vec![format!(
        "preset sysid: SIDS.Ax = {a} ({}): {TARGET} → {output}",
        axis_name(a)
    )];
    if let Some((_, ax, _)) = log.series("SIDS.Ax") {
        if ax.iter().any(|v| v.round() as u8 != a) {
            notes.push(
                "preset sysid: the log has SYSTEMID runs on several axes; the first one's axis is used (pick a run with --window)"
                    .into(),
            );
        }
    }
    Ok((vec![TARGET.to_string()], vec![output.to_string()], notes))
}

fn axis_name(a: u8) -> &'static str {
    match a {
        1..=3 => "attitude input",
        4..=6 => "attitude recovery",
        7..=9 => "rate",
        _ => "mixer",
    }
}

/// The factor and unit that turn `SIDD.Targ` into SI: degrees → rad for attitude axes, deg/s →
/// rad/s for rate axes, unchanged (a fraction) for mixer axes.
pub fn target_scale(log: &Log) -> (f64, &'static str) {
    match axis(log) {
        Ok(1..=6) => (std::f64::consts::PI / 180.0, "rad"),
        Ok(7..=9) => (std::f64::consts::PI / 180.0, "rad/s"),
        _ => (1.0, ""),
    }
}
