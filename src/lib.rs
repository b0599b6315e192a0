//! mavid: a ground station that identifies the dynamics of drones.
//!
//! Data flows one way:
//!
//! ```text
//! excitation plan ─▶ fly (MAVLink over UDP) ─▶ recorded run ─▶ dataset ─▶ identify ─▶ model ─▶ validate / report
//!                      ▲                                        ▲
//!              vehicle or `mavid sim`                 saved logs: tlog, ULog, DataFlash, CSV
//! ```
//!
//! # Layout
//! - [`ident`]: the pure numeric core (Fuzzy C-Means, batch fuzzy OKID, ERA, the fuzzy TS model,
//!   metrics). No tokio, no mavlink, no files, no clock.
//! - [`data`]: [`data::Dataset`] (uniform sample time, named channels with units) and its
//!   readers/writers: CSV, tlog, PX4 ULog, ArduPilot DataFlash; resampling and alignment.
//! - [`link`]: the MAVLink edge: connection over UDP, TCP or a serial port, heartbeat, commands
//!   with ack and retry, setpoint stream, telemetry decoding. f32→f64 and unit conversion
//!   happen only here.
//! - [`flight`]: the experiment: phase state machine, safety envelope, telemetry budget,
//!   recorder.
//! - [`freq`]: frequency-domain analysis: Welch H1 and coherence, multisine lines, model
//!   frequency responses, bandwidth/phase/delay figures, the flight's data-quality gauge. Pure.
//! - [`report`]: SVG plots and the self-contained HTML report.
//! - [`job`]: the identification job (data source → model, structure, trials, figures), the
//!   one place identification is wired for `identify`, `fly` and `bench`.
//! - [`experiments`]: the benchmark plants, protocols and simulator flights of `mavid bench`
//!   and the tests, with typed rows.
//!
//! The command line (`src/cli`) belongs to the `mavid` binary alone: nothing in the library
//! or the tests imports it.

pub mod data;
pub mod experiments;
pub mod flight;
pub mod freq;
pub mod ident;
pub mod job;
pub mod link;
pub mod report;
