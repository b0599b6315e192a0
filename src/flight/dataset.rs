//! The dataset of a flight: the recording on the uniform grid of vehicle time
//! ([`recorder::build_dataset`]) from the schedule start to its end (or the abort), written as
//! `dataset.csv`, with the clock alignment its `t_gcs` column comes from.

use std::path::Path;

use super::clock::{fit_line, ClockAlignment};
use super::record::DatasetRecord;
use super::recorder::{self, Recording};
use super::run::FlightError;
use crate::data::Dataset;

/// The file name of the dataset in the run folder.
pub const DATASET_FILE: &str = "dataset.csv";

/// How vehicle and ground time were related over `rec`: the least-squares line
/// `t_gcs = offset + per_boot · t_boot` over all ATTITUDE arrivals (`per_boot` = 1 /
/// `configured_scale` when there are too few), with the scales configured and measured.
pub fn clock_alignment(
    rec: &Recording,
    configured_scale: f64,
    measured_scale: f64,
) -> ClockAlignment {
    let x: Vec<f64> = rec.attitude.iter().map(|(_, a)| a.time_boot_s).collect();
    let y: Vec<f64> = rec.attitude.iter().map(|(g, _)| *g).collect();
    let (a, b, rms) = fit_line(&x, &y).unwrap_or((0.0, 1.0 / configured_scale, 0.0));
    ClockAlignment {
        method: "vehicle time = last ATTITUDE.time_boot_ms + scale × ground time since its arrival; t_gcs from a least-squares line over all ATTITUDE arrivals".into(),
        configured_scale,
        measured_scale,
        gcs_offset_s: a,
        gcs_per_boot: b,
        fit_residual_rms_ms: rms * 1e3,
    }
}

/// The end of the grid, vehicle time: the last setpoint sent, the last ATTITUDE, or the
/// scheduled end `scheduled_end`, whichever comes first (a missing one counts as `start`).
pub fn grid_end(rec: &Recording, start: f64, scheduled_end: f64) -> f64 {
    let last_cmd = rec.commands.last().map(|c| c.t_boot).unwrap_or(start);
    let last_att = rec
        .attitude
        .last()
        .map(|(_, a)| a.time_boot_s)
        .unwrap_or(start);
    last_cmd.min(last_att).min(scheduled_end)
}

/// The dataset of a flight whose schedule started at vehicle time `start` and was to end at
/// `scheduled_end`, at sample time `dt`, with `t_gcs` from `align`; written as `dataset.csv`
/// into `run_dir`. Returns it with its `run.json` entry, or `None` when nothing was recorded
/// (no file is written then).
pub fn write_dataset(
    rec: &Recording,
    start: f64,
    scheduled_end: f64,
    dt: f64,
    align: &ClockAlignment,
    run_dir: &Path,
    plan_name: &str,
) -> Result<Option<(Dataset, DatasetRecord)>, FlightError> {
    let end = grid_end(rec, start, scheduled_end);
    let (a, b) = (align.gcs_offset_s, align.gcs_per_boot);
    let provenance = format!("{} ({plan_name})", run_dir.display());
    let Some(data) = recorder::build_dataset(rec, start, end, dt, |t| a + b * t, provenance) else {
        return Ok(None);
    };
    let path = run_dir.join(DATASET_FILE);
    recorder::write_dataset_csv(&path, &data).map_err(|e| FlightError::RunFolder {
        path: path.display().to_string(),
        source: e,
    })?;
    let record = DatasetRecord::new(DATASET_FILE, &data);
    Ok(Some((data, record)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::recorder::CommandRecord;
    use crate::link::AttitudeSample;

    fn recording(att_until: f64, cmd_until: f64) -> Recording {
        let mut rec = Recording::default();
        for k in 0..=(att_until * 10.0).round() as usize {
            let t = k as f64 * 0.1;
            rec.attitude.push((
                1.0 + t / 10.0,
                AttitudeSample {
                    time_boot_s: t,
                    roll: 0.0,
                    pitch: 0.0,
                    yaw: 0.0,
                    rollspeed: 0.0,
                    pitchspeed: 0.0,
                    yawspeed: 0.0,
                },
            ));
        }
        for k in 0..=(cmd_until * 10.0).round() as usize {
            let t = k as f64 * 0.1;
            rec.commands.push(CommandRecord {
                t_boot: t,
                t_gcs: t,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
                thrust: 0.5,
                phase: 0,
            });
        }
        rec
    }

    #[test]
    fn grid_ends_at_the_first_of_commands_attitude_and_schedule() {
        assert!((grid_end(&recording(2.0, 1.5), 0.0, 3.0) - 1.5).abs() < 1e-12);
        assert!((grid_end(&recording(1.2, 1.5), 0.0, 3.0) - 1.2).abs() < 1e-12);
        assert!((grid_end(&recording(2.0, 2.0), 0.0, 1.0) - 1.0).abs() < 1e-12);
        assert_eq!(grid_end(&Recording::default(), 0.5, 3.0), 0.5);
    }

    #[test]
    fn alignment_fits_ground_time_of_vehicle_time() {
        let al = clock_alignment(&recording(2.0, 2.0), 10.0, 10.0);
        assert!((al.gcs_offset_s - 1.0).abs() < 1e-9);
        assert!((al.gcs_per_boot - 0.1).abs() < 1e-9);
        assert!(al.fit_residual_rms_ms < 1e-6);
        let none = clock_alignment(&Recording::default(), 4.0, f64::NAN);
        assert_eq!((none.gcs_offset_s, none.gcs_per_boot), (0.0, 0.25));
    }
}
