//! The identification experiment: the explicit phase state machine, the safety envelope checked
//! on every telemetry sample, and the recorder that writes a run folder as it happens.
//!
//! # Layout
//! - [`run`]: [`fly`] — the phase state machine driving a plan over a [`crate::link::Link`]
//!   (with its submodules: the message pump, the preparation before the schedule, the setpoint
//!   streamer).
//! - [`schedule`]: the setpoint schedule, a pure function of vehicle time: trim, offsets,
//!   level hold, and the phase numbers written into `dataset.csv`.
//! - [`safety`]: the envelope (tilt, rate, link and heartbeat loss, link quality, radio, pilot
//!   takeover) and [`AbortReason`].
//! - [`budget`]: the telemetry budget measured before anything is armed: rates, bytes per
//!   second, loss and gaps against what the plan needs.
//! - [`clock`]: the vehicle clock estimate that schedules setpoints in vehicle time.
//! - [`recorder`]: run folders, the uniform dataset grid, CSV and JSON files.
//! - [`dataset`]: a flight's `dataset.csv` and the clock alignment behind its `t_gcs`.
//! - [`record`]: [`RunRecord`], exactly what `run.json` holds.
//! - [`identify`]: the one place that calls the identification core after a flight.

pub mod budget;
pub mod clock;
pub mod dataset;
pub mod gauge;
pub mod identify;
pub mod record;
pub mod recorder;
pub mod run;
pub mod safety;
pub mod schedule;

pub use record::RunRecord;
pub use run::{fly, FlightError, FlightOptions, FlightResult, Outcome, Phase, Progress};
pub use safety::AbortReason;
