//! `mavid-sim`: a quadrotor simulator that speaks MAVLink the way ArduPilot and PX4 do.
//!
//! # Layout
//! - dynamics: 6-DOF rigid body, motors, cascaded attitude controller (pure, steppable, seeded)
//! - endpoint: the MAVLink vehicle (tokio + mavlink crate) that `mavid sim` and the tests run
