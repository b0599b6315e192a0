//! `mavid-sim`: a quadrotor simulator that speaks MAVLink the way ArduPilot and PX4 do.
//!
//! # Layout
//! - [`airframe`]: physical parameters and controller gains (TOML, presets, validation)
//! - [`dynamics`]: 6-DOF rigid body with four lagged motors (pure, steppable)
//! - [`control`]: ArduCopter-like cascaded attitude and vertical controller, X mixer (pure)
//! - [`vehicle`]: body + controller + sensors + wind, stepped at 400 Hz (pure, seeded)
//! - [`rng`]: the seeded random generator
//! - [`endpoint`]: the MAVLink vehicle (tokio + mavlink crate) that `mavid sim` and the tests run

pub mod airframe;
pub mod control;
pub mod dynamics;
pub mod endpoint;
pub mod rng;
pub mod vehicle;

pub use airframe::Airframe;
pub use control::{Demand, Vertical};
pub use vehicle::{Environment, Quadrotor};
