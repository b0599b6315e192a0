//! Airframe and controller parameters: a plain struct with documented units, loadable from
//! TOML, checked once by [`Airframe::validate`] before it is used.
//!
//! Two presets: [`Airframe::quad_450`] (default, about 1.5 kg on a 450 mm X frame) and
//! [`Airframe::quad_250`] (a 0.6 kg, 250 mm racer: lighter, faster, less inertia).

use serde::{Deserialize, Serialize};

/// Errors of an airframe description.
#[derive(Debug, thiserror::Error)]
pub enum AirframeError {
    /// A parameter is outside the range where the model makes sense.
    #[error("airframe parameter `{name}` = {value} is invalid: {reason}")]
    Invalid {
        /// Parameter name as in the TOML file.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
    /// The TOML text could not be parsed into an airframe.
    #[error("airframe TOML is malformed: {0} (see docs/sim.md, \"Airframe parameters\")")]
    Toml(#[from] toml::de::Error),
    /// No preset of that name.
    #[error("unknown airframe preset `{0}`: use `quad-450` or `quad-250`, or a TOML file path")]
    UnknownPreset(String),
}

/// Physical parameters of an X quadrotor and the gains of its ArduCopter-like controller.
/// All SI units (kg, m, s, N, rad); angles that users set are named `_deg`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Airframe {
    /// Name of the preset or file.
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Distance from the centre to each motor, m (half the motor-to-motor diagonal).
    pub arm_length: f64,
    /// Principal moments of inertia about body x (forward), y (right), z (down), kg·m².
    pub inertia: [f64; 3],
    /// Maximum static thrust of one motor at full command, N.
    pub motor_max_thrust: f64,
    /// Motor speed at full command, rad/s (thrust = k_f·ω², k_f = max_thrust/ω_max²).
    pub motor_max_speed: f64,
    /// First-order time constant of motor speed, s.
    pub motor_time_constant: f64,
    /// Reaction (yaw) torque per newton of thrust, m (k_m / k_f).
    pub yaw_torque_per_thrust: f64,
    /// Rotor + motor bell moment of inertia about the spin axis, kg·m² (gyroscopic coupling).
    pub rotor_inertia: f64,
    /// Linear translational drag, N per (m/s) of air-relative velocity, body x/y/z.
    pub drag_linear: [f64; 3],
    /// Rotational drag, N·m per (rad/s), body x/y/z.
    pub drag_rotational: [f64; 3],
    /// Actual thrust curve exponent mix: thrust ∝ (1−e)·u + e·u² of the command u. The
    /// controller linearises with `ctrl_thrust_expo`; a mismatch makes the gain nonlinear.
    pub thrust_expo: f64,
    /// Thrust-curve exponent the controller assumes (ArduPilot MOT_THST_EXPO).
    pub ctrl_thrust_expo: f64,
    /// Motor command while armed and idle (ArduPilot MOT_SPIN_ARM / SPIN_MIN), 0..1.
    pub spin_min: f64,
    /// Largest lean angle the controller will command, degrees (ArduPilot ANGLE_MAX/100).
    pub angle_max_deg: f64,
    /// Angle loop P gains roll/pitch/yaw, (rad/s) per rad (ATC_ANG_RLL_P etc.).
    pub angle_p: [f64; 3],
    /// Rate target limits roll/pitch/yaw, rad/s.
    pub rate_max: [f64; 3],
    /// Rate loop P gains, normalised torque per (rad/s) (ATC_RAT_RLL_P etc.).
    pub rate_p: [f64; 3],
    /// Rate loop I gains, normalised torque per rad.
    pub rate_i: [f64; 3],
    /// Rate loop D gains, normalised torque per (rad/s²).
    pub rate_d: [f64; 3],
    /// Rate loop integrator limit, normalised torque.
    pub rate_imax: f64,
    /// Rate D-term low-pass cut-off, Hz.
    pub rate_d_filter_hz: f64,
    /// Fraction of the motor range kept for yaw at most (MOT_YAW_HEADROOM / 1000 analogue).
    pub yaw_headroom: f64,
    /// Vertical position P gain, (m/s) per m (PSC_POSZ_P).
    pub pos_z_p: f64,
    /// Vertical velocity P gain, (m/s²) per (m/s) (PSC_VELZ_P).
    pub vel_z_p: f64,
    /// Vertical velocity I gain, (m/s²) per m.
    pub vel_z_i: f64,
    /// Largest climb rate demanded by thrust = 1, m/s (PILOT_SPEED_UP).
    pub climb_rate_max: f64,
    /// Largest descent rate demanded by thrust = 0, m/s (PILOT_SPEED_DN).
    pub descent_rate_max: f64,
    /// Altitude of the automatic take-off after arming in a guided mode, m.
    pub takeoff_altitude: f64,
    /// Climb rate of the automatic take-off, m/s.
    pub takeoff_speed: f64,
    /// Gyro white noise standard deviation when noise is on, rad/s.
    pub gyro_noise: f64,
    /// Attitude estimate noise standard deviation when noise is on, rad.
    pub attitude_noise: f64,
    /// Rolling/pitching moment from air-relative horizontal speed (blade flapping), N·m per (m/s).
    pub flapping_moment: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Self::quad_450()
    }
}

impl Airframe {
    /// Default airframe: 1.5 kg, 450 mm X quadrotor, thrust-to-weight ≈ 2.2, 30° lean limit.
    pub fn quad_450() -> Self {
        Self {
            name: "quad-450".into(),
            mass: 1.5,
            arm_length: 0.225,
            inertia: [0.029, 0.029, 0.055],
            motor_max_thrust: 8.1,
            motor_max_speed: 1100.0,
            motor_time_constant: 0.03,
            yaw_torque_per_thrust: 0.016,
            rotor_inertia: 3.0e-5,
            drag_linear: [0.25, 0.25, 0.35],
            drag_rotational: [0.01, 0.01, 0.015],
            thrust_expo: 0.8,
            ctrl_thrust_expo: 0.65,
            spin_min: 0.12,
            angle_max_deg: 30.0,
            angle_p: [4.5, 4.5, 2.0],
            rate_max: [3.5, 3.5, 1.5],
            rate_p: [0.25, 0.25, 1.0],
            rate_i: [0.25, 0.25, 0.1],
            rate_d: [0.004, 0.004, 0.0],
            rate_imax: 0.3,
            rate_d_filter_hz: 20.0,
            yaw_headroom: 0.2,
            pos_z_p: 1.0,
            vel_z_p: 5.0,
            vel_z_i: 2.0,
            climb_rate_max: 2.5,
            descent_rate_max: 1.5,
            takeoff_altitude: 2.0,
            takeoff_speed: 1.5,
            gyro_noise: 0.01,
            attitude_noise: 0.002,
            flapping_moment: 0.02,
        }
    }

    /// Second preset: 0.6 kg, 250 mm racer, thrust-to-weight ≈ 4, 45° lean limit.
    pub fn quad_250() -> Self {
        Self {
            name: "quad-250".into(),
            mass: 0.6,
            arm_length: 0.125,
            inertia: [0.0035, 0.0035, 0.0065],
            motor_max_thrust: 6.0,
            motor_max_speed: 2800.0,
            motor_time_constant: 0.02,
            yaw_torque_per_thrust: 0.012,
            rotor_inertia: 5.0e-6,
            drag_linear: [0.12, 0.12, 0.18],
            drag_rotational: [0.002, 0.002, 0.003],
            angle_max_deg: 45.0,
            rate_p: [0.12, 0.12, 0.6],
            rate_i: [0.12, 0.12, 0.06],
            rate_d: [0.002, 0.002, 0.0],
            rate_max: [6.0, 6.0, 3.0],
            flapping_moment: 0.006,
            ..Self::quad_450()
        }
    }

    /// A preset by name (`quad-450`, `quad-250`).
    pub fn preset(name: &str) -> Result<Self, AirframeError> {
        match name {
            "quad-450" | "default" => Ok(Self::quad_450()),
            "quad-250" => Ok(Self::quad_250()),
            other => Err(AirframeError::UnknownPreset(other.to_string())),
        }
    }

    /// Parse an airframe from TOML; missing keys take the `quad-450` values. Validated.
    pub fn from_toml(text: &str) -> Result<Self, AirframeError> {
        let a: Self = toml::from_str(text)?;
        a.validate()?;
        Ok(a)
    }

    /// Collective thrust fraction (0..1 of all four motors at full command) that balances
    /// gravity: m·g / (4·T_max).
    pub fn hover_thrust_fraction(&self) -> f64 {
        self.mass * crate::dynamics::GRAVITY / (4.0 * self.motor_max_thrust)
    }

    /// The collective thrust setpoint (PX4 SET_ATTITUDE_TARGET `thrust`, 0..1) that holds a
    /// level hover: the controller maps a setpoint f to the command u solving
    /// (1−e_c)u + e_c·u² = f, while the motors give (1−e)u + e·u² of full thrust, so the
    /// setpoint is f = (1−e_c)u_h + e_c·u_h² with u_h solving (1−e)u + e·u² = m·g/(4·T_max).
    pub fn hover_thrust_setpoint(&self) -> f64 {
        let f = self.hover_thrust_fraction();
        let e = self.thrust_expo;
        let u = if e > 1e-9 {
            (-(1.0 - e) + ((1.0 - e) * (1.0 - e) + 4.0 * e * f).sqrt()) / (2.0 * e)
        } else {
            f
        };
        let ec = self.ctrl_thrust_expo;
        (1.0 - ec) * u + ec * u * u
    }

    /// Check every parameter once; the simulator assumes a validated airframe.
    pub fn validate(&self) -> Result<(), AirframeError> {
        fn pos(name: &'static str, v: f64) -> Result<(), AirframeError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(AirframeError::Invalid {
                    name,
                    value: v,
                    reason: "must be a finite number > 0",
                })
            }
        }
        fn nonneg(name: &'static str, v: f64) -> Result<(), AirframeError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(AirframeError::Invalid {
                    name,
                    value: v,
                    reason: "must be a finite number >= 0",
                })
            }
        }
        fn unit(name: &'static str, v: f64) -> Result<(), AirframeError> {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(AirframeError::Invalid {
                    name,
                    value: v,
                    reason: "must be within 0..1",
                })
            }
        }
        pos("mass", self.mass)?;
        pos("arm_length", self.arm_length)?;
        for &i in &self.inertia {
            pos("inertia", i)?;
        }
        pos("motor_max_thrust", self.motor_max_thrust)?;
        pos("motor_max_speed", self.motor_max_speed)?;
        pos("motor_time_constant", self.motor_time_constant)?;
        nonneg("yaw_torque_per_thrust", self.yaw_torque_per_thrust)?;
        nonneg("rotor_inertia", self.rotor_inertia)?;
        for &d in self.drag_linear.iter().chain(&self.drag_rotational) {
            nonneg("drag", d)?;
        }
        unit("thrust_expo", self.thrust_expo)?;
        unit("ctrl_thrust_expo", self.ctrl_thrust_expo)?;
        if !(self.spin_min.is_finite() && (0.0..0.5).contains(&self.spin_min)) {
            return Err(AirframeError::Invalid {
                name: "spin_min",
                value: self.spin_min,
                reason: "must be within 0..0.5",
            });
        }
        if !(self.angle_max_deg.is_finite()
            && self.angle_max_deg > 1.0
            && self.angle_max_deg <= 80.0)
        {
            return Err(AirframeError::Invalid {
                name: "angle_max_deg",
                value: self.angle_max_deg,
                reason: "must be within 1..80 degrees",
            });
        }
        for i in 0..3 {
            pos("angle_p", self.angle_p[i])?;
            pos("rate_max", self.rate_max[i])?;
            nonneg("rate_p", self.rate_p[i])?;
            nonneg("rate_i", self.rate_i[i])?;
            nonneg("rate_d", self.rate_d[i])?;
        }
        nonneg("rate_imax", self.rate_imax)?;
        pos("rate_d_filter_hz", self.rate_d_filter_hz)?;
        unit("yaw_headroom", self.yaw_headroom)?;
        pos("pos_z_p", self.pos_z_p)?;
        pos("vel_z_p", self.vel_z_p)?;
        nonneg("vel_z_i", self.vel_z_i)?;
        pos("climb_rate_max", self.climb_rate_max)?;
        pos("descent_rate_max", self.descent_rate_max)?;
        pos("takeoff_altitude", self.takeoff_altitude)?;
        pos("takeoff_speed", self.takeoff_speed)?;
        nonneg("gyro_noise", self.gyro_noise)?;
        nonneg("attitude_noise", self.attitude_noise)?;
        nonneg("flapping_moment", self.flapping_moment)?;
        let hover = self.hover_thrust_fraction();
        if hover >= 0.9 {
            return Err(AirframeError::Invalid {
                name: "motor_max_thrust",
                value: self.motor_max_thrust,
                reason: "too weak: the motors must be able to lift the mass with margin (hover thrust fraction < 0.9)",
            });
        }
        Ok(())
    }
}
