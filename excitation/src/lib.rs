//! `mavid-excitation`: excitation signals for identification flights as pure functions of
//! time, and the TOML flight plans (`plans/*.toml`) that combine them per axis.
//!
//! Nothing here does I/O beyond parsing a plan from a string; nothing reads a clock.
//!
//! # Layout
//! - [`signals`]: sine/cosine (paper eq. 42), Schroeder multisine on disjoint harmonic grids,
//!   PRBS, logarithmic chirp (as ArduCopter's SystemId), doublet, 3-2-1-1, steps, ramps.
//! - [`plan`]: the plan file format, its checking ([`plan::PlanError`] names the field and the
//!   allowed range) and the per-axis setpoint offsets at a given excitation time.
//!
//! ```
//! let plan = mavid_excitation::plan::Plan::from_toml_str(
//!     "name = \"demo\"\nsetpoint_rate_hz = 50\nexcite_s = 10\n\
//!      [axes.roll]\nsignal = \"doublet\"\namplitude_deg = 5\npulse_s = 1\n",
//! ).unwrap();
//! assert!((plan.offsets(0.5).roll - 5f64.to_radians()).abs() < 1e-12);
//! assert!((plan.offsets(1.5).roll + 5f64.to_radians()).abs() < 1e-12);
//! ```

pub mod plan;
pub mod signals;

pub use plan::{Axis, Offsets, Plan, PlanError};
pub use signals::Signal;
