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
//! - [`link`]: the MAVLink edge: connection, heartbeat, commands with ack and retry, setpoint
//!   stream, telemetry decoding. f32→f64 and unit conversion happen only here.
//! - [`flight`]: the experiment: phase state machine, safety envelope, recorder.
//! - [`report`]: SVG plots and the self-contained HTML report.
//! - [`cli`]: one module per subcommand; the only place besides `main.rs` that uses anyhow.

pub mod cli;
pub mod data;
pub mod flight;
pub mod ident;
pub mod link;
pub mod report;
