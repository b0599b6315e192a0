//! The run folder: `logs/<UTC time>-<plan>/` holding `run.tlog` (written live by the link),
//! `dataset.csv` (the flight on a uniform grid of vehicle time) and `run.json`.
//!
//! The dataset grid runs at the plan's setpoint rate on the vehicle clock, from the start of
//! the first settle phase to the end of the flight (or the abort). At each grid time:
//! - inputs `roll_cmd`, `pitch_cmd`, `yaw_cmd` (rad), `thrust_cmd` (0..1) are the setpoints as
//!   commanded, held from the last one sent at or before it (what the vehicle holds);
//! - `roll_target`, `pitch_target`, `yaw_target` (rad) are the vehicle's ATTITUDE_TARGET echo,
//!   held likewise (present only when the vehicle sends ATTITUDE_TARGET);
//! - outputs `roll`, `pitch`, `yaw` (rad) and `rollspeed`, `pitchspeed`, `yawspeed` (rad/s)
//!   are ATTITUDE linearly interpolated in vehicle time; yaw is unwrapped (continuous, and the
//!   commanded yaw is continuous around the captured trim yaw, so the two agree);
//! - `t` is seconds since the grid start, `t_boot` the vehicle clock (s), `t_gcs` the ground
//!   clock (s since the link opened) from the fitted clock alignment, `phase` 0/1/2 for
//!   settle-before / excite / settle-after (3 for hand-back or abort hold).

use std::f64::consts::PI;
use std::io;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde::Serialize;

use crate::data::{Channel, Dataset};
use crate::link::{AttitudeSample, AttitudeTargetSample};

/// One setpoint as commanded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CommandRecord {
    /// Estimated vehicle time when it was sent, s.
    pub t_boot: f64,
    /// Ground time when it was sent, s since the link opened.
    pub t_gcs: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad, continuous (trim yaw + offset, not wrapped).
    pub yaw: f64,
    /// Thrust, 0..1.
    pub thrust: f64,
    /// Phase number ([`super::schedule::SchedulePhase::code`]: 0 settle-before, 1 excite,
    /// 2 settle-after, 3 hold).
    pub phase: u8,
}

/// Everything sampled during a flight.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// ATTITUDE samples with their ground arrival time (s since link open).
    pub attitude: Vec<(f64, AttitudeSample)>,
    /// ATTITUDE_TARGET samples.
    pub targets: Vec<AttitudeTargetSample>,
    /// Setpoints sent.
    pub commands: Vec<CommandRecord>,
}

/// Unwrap an angle sequence (rad) so consecutive values differ by less than π.
pub fn unwrap(angles: &mut [f64]) {
    let mut offset = 0.0;
    for i in 1..angles.len() {
        let raw_prev = angles[i - 1] - offset;
        let d = angles[i] - raw_prev;
        if d > PI {
            offset -= 2.0 * PI;
        } else if d < -PI {
            offset += 2.0 * PI;
        }
        angles[i] += offset;
    }
}

/// Shift every value by the multiple of 2π that brings `values[0]` within π of `reference`.
fn align_turns(values: &mut [f64], reference: f64) {
    if let Some(first) = values.first() {
        let k = ((reference - first) / (2.0 * PI)).round();
        for v in values.iter_mut() {
            *v += k * 2.0 * PI;
        }
    }
}

/// Linear interpolation of (x sorted ascending) at `t`, clamped at the ends.
fn interp(x: &[f64], y: &[f64], t: f64) -> f64 {
    match x.partition_point(|v| *v <= t) {
        0 => y[0],
        i if i >= x.len() => y[x.len() - 1],
        i => {
            let (x0, x1) = (x[i - 1], x[i]);
            let w = if x1 > x0 { (t - x0) / (x1 - x0) } else { 0.0 };
            y[i - 1] + w * (y[i] - y[i - 1])
        }
    }
}

/// Zero-order hold: the value of the last x ≤ t (the first value before it).
fn hold(x: &[f64], y: &[f64], t: f64) -> f64 {
    match x.partition_point(|v| *v <= t) {
        0 => y[0],
        i => y[i - 1],
    }
}

/// Column names of the dataset, in order (`t` comes first in the CSV, then these).
pub const CHANNELS: [(&str, &str); 16] = [
    ("t_boot", "s"),
    ("t_gcs", "s"),
    ("phase", ""),
    ("roll_cmd", "rad"),
    ("pitch_cmd", "rad"),
    ("yaw_cmd", "rad"),
    ("thrust_cmd", ""),
    ("roll_target", "rad"),
    ("pitch_target", "rad"),
    ("yaw_target", "rad"),
    ("roll", "rad"),
    ("pitch", "rad"),
    ("yaw", "rad"),
    ("rollspeed", "rad/s"),
    ("pitchspeed", "rad/s"),
    ("yawspeed", "rad/s"),
];

/// Build the uniform dataset over vehicle time `[t_start, t_end]` with step `dt` (s).
/// `gcs_of_boot` maps vehicle to ground time (the clock alignment). Returns `None` when there
/// is no ATTITUDE or no setpoint in the window (nothing to identify).
pub fn build_dataset(
    rec: &Recording,
    t_start: f64,
    t_end: f64,
    dt: f64,
    gcs_of_boot: impl Fn(f64) -> f64,
    provenance: String,
) -> Option<Dataset> {
    if rec.attitude.is_empty()
        || rec.commands.is_empty()
        || t_end.is_nan()
        || t_end <= t_start
        || dt.is_nan()
        || dt <= 0.0
    {
        return None;
    }
    let cmd = CommandSeries::of(rec);
    let att = AttitudeSeries::of(rec, &cmd);
    let targets = TargetSeries::of(rec, &cmd);
    let n = ((t_end - t_start) / dt).floor() as usize + 1;
    let channels: Vec<(&str, &str)> = CHANNELS
        .iter()
        .copied()
        .filter(|(name, _)| targets.is_some() || !name.ends_with("_target"))
        .collect();
    let mut values = DMatrix::<f64>::zeros(n, channels.len());
    for k in 0..n {
        let t = t_start + k as f64 * dt;
        let mut j = 0;
        let mut put = |v: f64| {
            values[(k, j)] = v;
            j += 1;
        };
        put(t);
        put(gcs_of_boot(t));
        cmd.put(t, &mut put);
        if let Some(tg) = &targets {
            tg.put(t, &mut put);
        }
        att.put(t, &mut put);
    }
    Some(Dataset {
        sample_time: dt,
        start_time: 0.0,
        channels: channels
            .iter()
            .map(|(n, u)| Channel {
                name: n.to_string(),
                unit: u.to_string(),
            })
            .collect(),
        values,
        provenance,
    })
}

/// Samples whose vehicle time strictly increases (duplicates and reordering dropped).
fn increasing<T: Copy>(samples: impl Iterator<Item = T>, time: impl Fn(&T) -> f64) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for s in samples {
        if out.last().is_none_or(|l| time(&s) > time(l)) {
            out.push(s);
        }
    }
    out
}

/// The setpoints sent, as columns by vehicle time (held between commands).
struct CommandSeries {
    t: Vec<f64>,
    phase: Vec<f64>,
    roll: Vec<f64>,
    pitch: Vec<f64>,
    yaw: Vec<f64>,
    thrust: Vec<f64>,
}

impl CommandSeries {
    fn of(rec: &Recording) -> Self {
        let col = |f: fn(&CommandRecord) -> f64| rec.commands.iter().map(f).collect::<Vec<f64>>();
        CommandSeries {
            t: col(|c| c.t_boot),
            phase: col(|c| f64::from(c.phase)),
            roll: col(|c| c.roll),
            pitch: col(|c| c.pitch),
            yaw: col(|c| c.yaw),
            thrust: col(|c| c.thrust),
        }
    }

    /// The commanded yaw at vehicle time `t` (the turn the measured yaw is put on).
    fn yaw_at(&self, t: f64) -> f64 {
        hold(&self.t, &self.yaw, t)
    }

    /// `phase`, `roll_cmd`, `pitch_cmd`, `yaw_cmd`, `thrust_cmd` at `t`.
    fn put(&self, t: f64, put: &mut impl FnMut(f64)) {
        for c in [
            &self.phase,
            &self.roll,
            &self.pitch,
            &self.yaw,
            &self.thrust,
        ] {
            put(hold(&self.t, c, t));
        }
    }
}

/// ATTITUDE as columns by vehicle time, yaw unwrapped onto the commanded yaw's turn.
struct AttitudeSeries {
    t: Vec<f64>,
    columns: [Vec<f64>; 6],
}

impl AttitudeSeries {
    fn of(rec: &Recording, cmd: &CommandSeries) -> Self {
        let att = increasing(
            rec.attitude.iter().map(|(_, a)| *a),
            |a: &AttitudeSample| a.time_boot_s,
        );
        let col = |f: fn(&AttitudeSample) -> f64| att.iter().map(f).collect::<Vec<f64>>();
        let t = col(|a| a.time_boot_s);
        let mut yaw = col(|a| a.yaw);
        unwrap(&mut yaw);
        // Put the measured yaw on the same turn as the commanded yaw.
        align_turns(&mut yaw, cmd.yaw_at(t[0]));
        let columns = [
            col(|a| a.roll),
            col(|a| a.pitch),
            yaw,
            col(|a| a.rollspeed),
            col(|a| a.pitchspeed),
            col(|a| a.yawspeed),
        ];
        AttitudeSeries { t, columns }
    }

    /// `roll`, `pitch`, `yaw`, `rollspeed`, `pitchspeed`, `yawspeed` at `t` (interpolated).
    fn put(&self, t: f64, put: &mut impl FnMut(f64)) {
        for c in &self.columns {
            put(interp(&self.t, c, t));
        }
    }
}

/// ATTITUDE_TARGET as columns by vehicle time (None when the vehicle sent none).
struct TargetSeries {
    t: Vec<f64>,
    columns: [Vec<f64>; 3],
}

impl TargetSeries {
    fn of(rec: &Recording, cmd: &CommandSeries) -> Option<Self> {
        let targets = increasing(rec.targets.iter().copied(), |t: &AttitudeTargetSample| {
            t.time_boot_s
        });
        if targets.is_empty() {
            return None;
        }
        let t: Vec<f64> = targets.iter().map(|t| t.time_boot_s).collect();
        let mut yaw: Vec<f64> = targets.iter().map(|t| t.yaw).collect();
        unwrap(&mut yaw);
        align_turns(&mut yaw, cmd.yaw_at(t[0]));
        let columns = [
            targets.iter().map(|t| t.roll).collect(),
            targets.iter().map(|t| t.pitch).collect(),
            yaw,
        ];
        Some(TargetSeries { t, columns })
    }

    /// `roll_target`, `pitch_target`, `yaw_target` at `t` (held).
    fn put(&self, t: f64, put: &mut impl FnMut(f64)) {
        for c in &self.columns {
            put(hold(&self.t, c, t));
        }
    }
}

/// Write `data` as CSV: a header `t,<channel>...` and one row per sample, `t` in seconds from
/// `start_time`. Fails if the file exists.
pub fn write_dataset_csv(path: &Path, data: &Dataset) -> io::Result<()> {
    use std::io::Write;
    let file = std::fs::File::options()
        .write(true)
        .create_new(true)
        .open(path)?;
    let mut w = io::BufWriter::new(file);
    let mut header = String::from("t");
    for c in &data.channels {
        header.push(',');
        header.push_str(&c.name);
    }
    writeln!(w, "{header}")?;
    let mut line = String::with_capacity(256);
    for k in 0..data.len() {
        line.clear();
        let t = data.start_time + k as f64 * data.sample_time;
        line.push_str(&format!("{t:.6}"));
        for j in 0..data.channels.len() {
            line.push_str(&format!(",{:.9}", data.values[(k, j)]));
        }
        writeln!(w, "{line}")?;
    }
    w.flush()?;
    w.get_ref().sync_data()
}

/// `YYYYMMDDTHHMMSSZ` for a UNIX time in seconds (UTC, proleptic Gregorian).
pub fn utc_stamp(unix_s: u64) -> String {
    let (date, secs) = (unix_s / 86_400, unix_s % 86_400);
    let (y, m, d) = civil_from_days(date as i64);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        (secs / 60) % 60,
        secs % 60
    )
}

/// ISO 8601 UTC time (`2026-12-14T01:50:00.123Z`) for microseconds since the epoch.
pub fn utc_iso(unix_us: u64) -> String {
    let s = unix_us / 1_000_000;
    let (date, secs) = (s / 86_400, s % 86_400);
    let (y, m, d) = civil_from_days(date as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        secs / 3600,
        (secs / 60) % 60,
        secs % 60,
        (unix_us / 1000) % 1000
    )
}

/// Days since 1970-01-01 to (year, month, day) — H. Hinnant's `civil_from_days`.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = if z >= 0 { z } else { z - 146_096 } / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Create a new run folder `<base>/<UTC time>-<plan>` (with `-2`, `-3`, ... if taken); never
/// reuses an existing folder.
pub fn create_run_dir(base: &Path, plan: &str, unix_s: u64) -> io::Result<PathBuf> {
    std::fs::create_dir_all(base)?;
    let stem = format!("{}-{plan}", utc_stamp(unix_s));
    for i in 1..1000 {
        let name = if i == 1 {
            stem.clone()
        } else {
            format!("{stem}-{i}")
        };
        let dir = base.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::new(
        io::ErrorKind::AlreadyExists,
        "999 runs with the same second and plan",
    ))
}

/// Write `value` as pretty JSON to `path` (replacing a previous run.json of the same run, via a
/// temporary file and rename so a crash never leaves half a file).
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(value).map_err(io::Error::other)?;
    std::fs::write(&tmp, text + "\n")?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_and_unwrap() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(1_781_228_000), "20260612T013320Z");
        let mut a = vec![3.0, -3.0, -2.9, 3.1];
        unwrap(&mut a);
        assert!((a[1] - (-3.0 + 2.0 * PI)).abs() < 1e-12);
        assert!(a.windows(2).all(|w| (w[1] - w[0]).abs() < PI));
    }

    #[test]
    fn dataset_holds_commands_and_interpolates_attitude() {
        let mut rec = Recording::default();
        for k in 0..=10 {
            let t = k as f64 * 0.1;
            rec.attitude.push((
                t,
                AttitudeSample {
                    time_boot_s: t,
                    roll: t,
                    pitch: 0.0,
                    yaw: if k < 5 { 3.1 } else { -3.1 },
                    rollspeed: 1.0,
                    pitchspeed: 0.0,
                    yawspeed: 0.0,
                },
            ));
            rec.commands.push(CommandRecord {
                t_boot: t,
                t_gcs: t,
                roll: k as f64,
                pitch: 0.0,
                yaw: 3.1,
                thrust: 0.5,
                phase: 1,
            });
        }
        let d = build_dataset(&rec, 0.0, 1.0, 0.05, |t| t, "test".into()).unwrap();
        assert_eq!(d.len(), 21);
        let roll = d.index_of("roll").unwrap();
        let cmd = d.index_of("roll_cmd").unwrap();
        let yaw = d.index_of("yaw").unwrap();
        assert!((d.values[(3, roll)] - 0.15).abs() < 1e-12);
        assert_eq!(d.values[(3, cmd)], 1.0);
        assert!((d.values[(20, yaw)] - (2.0 * PI - 3.1)).abs() < 1e-9);
        assert!(d.index_of("roll_target").is_none());
    }
}
