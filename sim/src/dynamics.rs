//! 6-DOF rigid-body dynamics of an X quadrotor with four first-order motors. Pure and
//! steppable: [`RigidBody::step`] advances the state by `dt` seconds for given motor
//! commands and wind; no clock, no I/O.
//!
//! Frames: world is NED (x north, y east, z down, metres, origin on the ground); body is FRD
//! (x forward, y right, z down). The attitude quaternion `q` rotates body vectors into the
//! world frame (MAVLink's `q = [w, x, y, z]`, LOCAL_NED → BODY_FRD).
//!
//! Motors, ArduCopter X numbering (index 0..3 = MOT1..MOT4):
//! front-right (CCW), back-left (CCW), front-left (CW), back-right (CW) seen from above.
//!
//! Model:
//! - motor speed ω_i: first-order lag to ω_max·√((1−e)u_i + e·u_i²) (command u_i ∈ 0..1,
//!   curve exponent e = `thrust_expo`), thrust T_i = k_f ω_i², yaw torque ±(k_m/k_f)·T_i;
//! - m·v̇ = m·g·ẑ − R·(0,0,ΣT_i) − R·(D ⊙ Rᵀ(v − w));
//! - I·ω̇ = τ_thrust + τ_yaw + τ_flap − ω × (I·ω) − ω × h_rotor − D_rot ⊙ ω (midpoint rule),
//!   where h_rotor = J_r·Σ(±ω_i)·ẑ is the rotors' angular momentum (gyroscopic coupling);
//! - ground at z = 0: the body rests on it (level, no motion) until thrust exceeds weight.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::airframe::Airframe;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.80665;

/// Motor positions as (x sign, y sign) in the body FRD frame, ArduCopter X order.
pub const MOTOR_XY_SIGN: [(f64, f64); 4] = [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)];
/// Yaw reaction torque sign of each motor (+1 for CCW propellers seen from above).
pub const MOTOR_YAW_SIGN: [f64; 4] = [1.0, 1.0, -1.0, -1.0];

/// The full physical state.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyState {
    /// Position in NED, m (z negative above ground).
    pub position: Vector3<f64>,
    /// Velocity in NED, m/s.
    pub velocity: Vector3<f64>,
    /// Attitude, body FRD → world NED.
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity in the body frame, rad/s (roll, pitch, yaw rates).
    pub rates: Vector3<f64>,
    /// Motor speeds, rad/s.
    pub motor_speed: [f64; 4],
    /// Resting on the ground (z = 0, not enough thrust to lift).
    pub on_ground: bool,
}

impl BodyState {
    /// Landed, level, facing `yaw` radians (0 = north), motors stopped.
    pub fn landed(yaw: f64) -> Self {
        Self {
            position: Vector3::zeros(),
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            rates: Vector3::zeros(),
            motor_speed: [0.0; 4],
            on_ground: true,
        }
    }

    /// Roll, pitch, yaw (rad) of the attitude, ZYX Euler angles as MAVLink ATTITUDE reports.
    pub fn euler(&self) -> (f64, f64, f64) {
        self.attitude.euler_angles()
    }

    /// Altitude above the ground, m (−z).
    pub fn altitude(&self) -> f64 {
        -self.position.z
    }
}

/// Steppable rigid body with precomputed airframe constants.
#[derive(Debug, Clone)]
pub struct RigidBody {
    /// The state; read it freely, write it only to set up a scenario.
    pub state: BodyState,
    mass: f64,
    inertia: Vector3<f64>,
    arm: f64,
    k_f: f64,
    omega_max: f64,
    motor_tau: f64,
    yaw_k: f64,
    rotor_j: f64,
    drag: Vector3<f64>,
    drag_rot: Vector3<f64>,
    expo: f64,
    flap: f64,
    /// Cached (dt, 1 − e^(−dt/τ)) of the motor lag.
    lag_cache: (f64, f64),
    /// Cached (command, target speed) of each motor.
    target_cache: [(f64, f64); 4],
}

impl RigidBody {
    /// A landed body with the airframe's constants (the airframe must be validated).
    pub fn new(airframe: &Airframe) -> Self {
        let omega_max = airframe.motor_max_speed;
        Self {
            state: BodyState::landed(0.0),
            mass: airframe.mass,
            inertia: Vector3::from(airframe.inertia),
            arm: airframe.arm_length / std::f64::consts::SQRT_2,
            k_f: airframe.motor_max_thrust / (omega_max * omega_max),
            omega_max,
            motor_tau: airframe.motor_time_constant,
            yaw_k: airframe.yaw_torque_per_thrust,
            rotor_j: airframe.rotor_inertia,
            drag: Vector3::from(airframe.drag_linear),
            drag_rot: Vector3::from(airframe.drag_rotational),
            expo: airframe.thrust_expo,
            flap: airframe.flapping_moment,
            lag_cache: (f64::NAN, 0.0),
            target_cache: [(f64::NAN, 0.0); 4],
        }
    }

    /// Thrust of each motor at its current speed, N.
    pub fn motor_thrusts(&self) -> [f64; 4] {
        let mut t = [0.0; 4];
        for (ti, w) in t.iter_mut().zip(self.state.motor_speed) {
            *ti = self.k_f * w * w;
        }
        t
    }

    /// Advance by `dt` seconds with motor commands `u` (each clamped to 0..1) and wind
    /// velocity `wind` (NED, m/s). Body rates by the explicit midpoint rule, then
    /// semi-implicit Euler for attitude, velocity and position; the quaternion is advanced by the
    /// exact exponential of the body rate and renormalised, so it stays unit.
    pub fn step(&mut self, dt: f64, u: [f64; 4], wind: &Vector3<f64>) {
        // Motors: exact first-order lag (the factor and the targets are cached, since the
        // controller holds its commands over several physics steps).
        if self.lag_cache.0 != dt {
            self.lag_cache = (dt, 1.0 - (-dt / self.motor_tau).exp());
        }
        let alpha = self.lag_cache.1;
        for (i, &ui) in u.iter().enumerate() {
            let ui = if ui.is_finite() {
                ui.clamp(0.0, 1.0)
            } else {
                0.0
            };
            if self.target_cache[i].0 != ui {
                let target = self.omega_max * ((1.0 - self.expo) * ui + self.expo * ui * ui).sqrt();
                self.target_cache[i] = (ui, target);
            }
        }
        let s = &mut self.state;
        for (w, c) in s.motor_speed.iter_mut().zip(&self.target_cache) {
            *w += (c.1 - *w) * alpha;
        }
        let mut thrust = 0.0;
        let mut tau = Vector3::zeros();
        let mut h_rotor = 0.0;
        for i in 0..4 {
            let w = s.motor_speed[i];
            let t = self.k_f * w * w;
            let (sx, sy) = MOTOR_XY_SIGN[i];
            thrust += t;
            tau.x -= sy * self.arm * t;
            tau.y += sx * self.arm * t;
            tau.z += MOTOR_YAW_SIGN[i] * self.yaw_k * t;
            h_rotor -= MOTOR_YAW_SIGN[i] * self.rotor_j * w;
        }
        let r = s.attitude;
        let v_air_body = r.inverse_transform_vector(&(s.velocity - wind));
        // Blade flapping: the disc tilts away from the relative wind.
        tau.x -= self.flap * v_air_body.y;
        tau.y += self.flap * v_air_body.x;
        // Rotational dynamics by the explicit midpoint rule (second order), so the
        // gyroscopic terms conserve energy and angular momentum well when torque-free.
        let inertia = self.inertia;
        let drag_rot = self.drag_rot;
        let rotor = Vector3::new(0.0, 0.0, h_rotor);
        let om_dot = |om: &Vector3<f64>| {
            let i_om = inertia.component_mul(om);
            (tau - om.cross(&i_om) - om.cross(&rotor) - drag_rot.component_mul(om))
                .component_div(&inertia)
        };
        let om = s.rates;
        let om_mid = om + om_dot(&om) * (0.5 * dt);
        let om_new = om + om_dot(&om_mid) * dt;
        let f_body = Vector3::new(0.0, 0.0, -thrust) - self.drag.component_mul(&v_air_body);
        let acc = r.transform_vector(&f_body) / self.mass + Vector3::new(0.0, 0.0, GRAVITY);

        if s.on_ground && acc.z >= 0.0 {
            // Resting: the ground carries the weight and keeps the body level.
            let (_, _, yaw) = r.euler_angles();
            s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            s.rates = Vector3::zeros();
            s.velocity = Vector3::zeros();
            s.position.z = 0.0;
            return;
        }
        s.rates = om_new;
        // Attitude by the exponential of the step's mean body rate.
        let half = (om + om_new) * (0.25 * dt);
        let angle = half.norm();
        let dq = if angle > 1e-12 {
            let k = angle.sin() / angle;
            Quaternion::new(angle.cos(), half.x * k, half.y * k, half.z * k)
        } else {
            Quaternion::new(1.0, half.x, half.y, half.z)
        };
        s.attitude = UnitQuaternion::new_normalize(s.attitude.into_inner() * dq);
        s.velocity += acc * dt;
        s.position += s.velocity * dt;
        s.on_ground = false;
        if s.position.z >= 0.0 {
            // Touch-down: stop vertical motion, keep the body on the ground.
            s.position.z = 0.0;
            s.on_ground = true;
            s.velocity = Vector3::zeros();
        }
    }

    /// Total thrust all four motors give at full command, N.
    pub fn max_total_thrust(&self) -> f64 {
        4.0 * self.k_f * self.omega_max * self.omega_max
    }

    /// Mass, kg.
    pub fn mass(&self) -> f64 {
        self.mass
    }
}
