//! The MAVLink edge of mavid: connection, heartbeat, commands with ack and retry, setpoint
//! stream, telemetry decoding. Conversion from the wire's f32 to f64 and to SI units happens
//! only here.
//!
//! # Layout
//! - [`codec`]: frames in and out of UDP datagrams and byte streams, byte-exact, with CRC and
//!   signature checks counted (the `mavlink` crate serialises; we keep the bytes for the tlog).
//! - [`transport`]: connection strings ([`Address`]: `udpin:`, `udpout:`, `tcp:`, `tcpin:`,
//!   `serial:`) and the TCP / serial byte streams.
//! - [`connection`]: [`Link`] — socket, receiver task, target filtering, sequence-gap and
//!   error statistics, tlog logging of both directions, 1 Hz GCS heartbeat, COMMAND_LONG with
//!   COMMAND_ACK and retry.
//! - [`stream`]: the drift-free setpoint streamer thread and SET_ATTITUDE_TARGET building.
//! - [`telemetry`]: ATTITUDE / ATTITUDE_TARGET / HEARTBEAT / RADIO_STATUS decoded into SI f64;
//!   mode names.

pub mod codec;
pub mod connection;
pub mod stream;
pub mod telemetry;
pub mod transport;

pub use connection::{Address, Link, LinkConfig, LinkError, LinkStats, Received, SigningKey};
pub use stream::{StreamStats, Streamer, Tick};
pub use telemetry::{AttitudeSample, AttitudeTargetSample, RadioStatus, Telemetry, VehicleStatus};
pub use transport::AddressError;
