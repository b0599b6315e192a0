//! ArduCopter-like cascaded attitude controller, vertical controller and X-quad mixer. Pure:
//! [`Controller::update`] maps a demand and a measurement to four motor commands.
//!
//! Loops (per axis roll, pitch, yaw):
//! - the target attitude is limited to the lean angle `angle_max_deg` like ArduCopter's
//!   guided mode: roll and pitch scaled together when √(roll² + pitch²) exceeds it, yaw kept;
//! - angle P: rate target = `angle_p` ⊙ e + feed-forward rate, where e is the rotation vector of
//!   q_meas⁻¹·q_target (body frame, rad), limited to `rate_max`;
//! - rate PID on the body-rate error with integrator limit `rate_imax` and a first-order
//!   D-term filter, output in normalised torque (1 = half the motor range differential);
//! - vertical: climb-rate demand → altitude target (integrated) → velocity P/I → acceleration
//!   → collective thrust, boosted by 1/cos(tilt) up to 1/cos(45°) (ArduCopter's angle boost).
//!   Or the collective thrust fraction is given directly (PX4 offboard semantics);
//! - mixer: motor thrust fraction f_i = throttle + ½(±roll ±pitch ±yaw); roll/pitch are scaled
//!   down when their spread exceeds the motor range, the throttle gives way to keep attitude
//!   authority, yaw gets what headroom is left (at least `yaw_headroom`);
//! - thrust linearisation: the command u solves (1−e)u + e·u² = f with the assumed exponent
//!   `ctrl_thrust_expo`, floored at `spin_min` while armed.

use nalgebra::{UnitQuaternion, Vector3};

use crate::airframe::Airframe;
use crate::dynamics::{GRAVITY, MOTOR_XY_SIGN, MOTOR_YAW_SIGN};

/// Cosine of the tilt (angle between body z and world z) of `q`: R₃₃ = 1 − 2(x² + y²),
/// which equals cos(roll)·cos(pitch).
pub fn cos_tilt(q: &UnitQuaternion<f64>) -> f64 {
    let q = q.as_ref();
    1.0 - 2.0 * (q.i * q.i + q.j * q.j)
}

/// What the vertical channel is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vertical {
    /// Climb rate up, m/s (positive climbs); the altitude is held when it is 0.
    ClimbRate(f64),
    /// Collective thrust as a fraction 0..1 of the four motors' maximum.
    Thrust(f64),
}

/// The demand the controller tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demand {
    /// Target attitude, body FRD → NED.
    pub attitude: UnitQuaternion<f64>,
    /// Feed-forward body rates added to the angle loop output, rad/s.
    pub rate_feedforward: Vector3<f64>,
    /// Vertical demand.
    pub vertical: Vertical,
}

impl Demand {
    /// Level at heading `yaw` (rad), holding altitude.
    pub fn level_hold(yaw: f64) -> Self {
        Self {
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            rate_feedforward: Vector3::zeros(),
            vertical: Vertical::ClimbRate(0.0),
        }
    }

    /// Attitude from roll, pitch, yaw (rad) with a vertical demand.
    pub fn from_euler(roll: f64, pitch: f64, yaw: f64, vertical: Vertical) -> Self {
        Self {
            attitude: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            rate_feedforward: Vector3::zeros(),
            vertical,
        }
    }
}

/// What the controller measured (possibly noisy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// Attitude estimate.
    pub attitude: UnitQuaternion<f64>,
    /// Body rates, rad/s.
    pub rates: Vector3<f64>,
    /// Altitude above ground, m.
    pub altitude: f64,
    /// Climb rate (up positive), m/s.
    pub climb_rate: f64,
}

/// Cascaded controller state (integrators, filters, altitude target).
#[derive(Debug, Clone)]
pub struct Controller {
    af: Airframe,
    max_total_thrust: f64,
    rate_i: Vector3<f64>,
    d_filt: Vector3<f64>,
    prev_err: Vector3<f64>,
    alt_target: f64,
    vel_i: f64,
    d_alpha_cache: (f64, f64),
    lean_cache: Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)>,
    /// Target attitude after the lean-angle limit (as used), updated by `update`.
    pub used_attitude: UnitQuaternion<f64>,
    /// Rate target of the last update, rad/s.
    pub rate_target: Vector3<f64>,
    /// Collective thrust fraction of the last update.
    pub collective: f64,
}

impl Controller {
    /// A controller for a validated airframe.
    pub fn new(af: &Airframe) -> Self {
        Self {
            max_total_thrust: 4.0 * af.motor_max_thrust,
            af: af.clone(),
            rate_i: Vector3::zeros(),
            d_filt: Vector3::zeros(),
            prev_err: Vector3::zeros(),
            alt_target: 0.0,
            vel_i: 0.0,
            d_alpha_cache: (f64::NAN, 0.0),
            lean_cache: None,
            used_attitude: UnitQuaternion::identity(),
            rate_target: Vector3::zeros(),
            collective: 0.0,
        }
    }

    /// Reset integrators and set the altitude target to `altitude` (on the ground, at arming).
    pub fn reset(&mut self, altitude: f64) {
        self.rate_i = Vector3::zeros();
        self.d_filt = Vector3::zeros();
        self.prev_err = Vector3::zeros();
        self.alt_target = altitude;
        self.vel_i = 0.0;
    }

    fn d_alpha(&mut self, dt: f64) -> f64 {
        if self.d_alpha_cache.0 != dt {
            let rc = 1.0 / (2.0 * std::f64::consts::PI * self.af.rate_d_filter_hz);
            self.d_alpha_cache = (dt, dt / (dt + rc));
        }
        self.d_alpha_cache.1
    }

    /// Current altitude target of the vertical loop, m.
    pub fn altitude_target(&self) -> f64 {
        self.alt_target
    }

    /// Limit the lean of `q` the way ArduCopter's guided angle control does: when
    /// √(roll² + pitch²) of its ZYX Euler angles exceeds `angle_max` (rad), roll and pitch are
    /// scaled by the same factor; yaw is kept. The true tilt then never exceeds `angle_max`
    /// (on the sphere, acos(cos r·cos p) ≤ √(r² + p²)).
    pub fn limit_lean(q: &UnitQuaternion<f64>, angle_max: f64) -> UnitQuaternion<f64> {
        let (r, p, y) = q.euler_angles();
        let n = r.hypot(p);
        if n <= angle_max {
            return *q;
        }
        let k = angle_max / n;
        UnitQuaternion::from_euler_angles(r * k, p * k, y)
    }

    /// One control period of `dt` s: motor commands 0..1 for MOT1..MOT4. `armed == false`
    /// gives zero commands; `on_ground` keeps integrators reset.
    pub fn update(
        &mut self,
        dt: f64,
        m: &Measured,
        d: &Demand,
        armed: bool,
        on_ground: bool,
    ) -> [f64; 4] {
        if !armed {
            self.reset(m.altitude);
            self.collective = 0.0;
            return [0.0; 4];
        }
        let alpha = self.d_alpha(dt);
        let af = &self.af;
        // The demand changes only when a new setpoint arrives: reuse the limited target.
        let target = match self.lean_cache {
            Some((input, limited)) if input == d.attitude => limited,
            _ => {
                let limited = Self::limit_lean(&d.attitude, af.angle_max_deg.to_radians());
                self.lean_cache = Some((d.attitude, limited));
                limited
            }
        };
        self.used_attitude = target;
        // Angle loop.
        let q_err = m.attitude.inverse() * target;
        let e = q_err.scaled_axis();
        let mut rate_t = Vector3::zeros();
        for i in 0..3 {
            rate_t[i] = (af.angle_p[i] * e[i] + d.rate_feedforward[i])
                .clamp(-af.rate_max[i], af.rate_max[i]);
        }
        self.rate_target = rate_t;
        // Rate loop.
        let err = rate_t - m.rates;
        let raw_d = (err - self.prev_err) / dt;
        self.prev_err = err;
        self.d_filt += (raw_d - self.d_filt) * alpha;
        let mut out = [0.0; 3];
        for i in 0..3 {
            if !on_ground {
                self.rate_i[i] = (self.rate_i[i] + af.rate_i[i] * err[i] * dt)
                    .clamp(-af.rate_imax, af.rate_imax);
            }
            out[i] = af.rate_p[i] * err[i] + self.rate_i[i] + af.rate_d[i] * self.d_filt[i];
        }
        // Vertical loop.
        let cos_tilt = cos_tilt(&m.attitude).max(std::f64::consts::FRAC_1_SQRT_2);
        let collective = match d.vertical {
            Vertical::Thrust(f) => {
                self.alt_target = m.altitude;
                if f.is_finite() {
                    f.clamp(0.0, 1.0)
                } else {
                    0.0
                }
            }
            Vertical::ClimbRate(c) => {
                let c = c.clamp(-af.descent_rate_max, af.climb_rate_max);
                self.alt_target =
                    (self.alt_target + c * dt).clamp(m.altitude - 2.0, m.altitude + 2.0);
                if on_ground && self.alt_target < 0.0 {
                    self.alt_target = 0.0;
                }
                let vz_t = (c + af.pos_z_p * (self.alt_target - m.altitude))
                    .clamp(-af.descent_rate_max, af.climb_rate_max);
                let ev = vz_t - m.climb_rate;
                if !on_ground {
                    self.vel_i = (self.vel_i + af.vel_z_i * ev * dt).clamp(-4.0, 4.0);
                }
                let acc = (af.vel_z_p * ev + self.vel_i).clamp(-0.8 * GRAVITY, GRAVITY);
                if on_ground && c <= 0.0 {
                    // Landed and not asked to climb: motors at idle.
                    0.0
                } else {
                    af.mass * (GRAVITY + acc) / (self.max_total_thrust * cos_tilt)
                }
            }
        };
        if on_ground {
            self.rate_i = Vector3::zeros();
            self.vel_i = 0.0;
        }
        self.collective = collective;
        self.mix(collective, out)
    }

    /// X-quad mixer with attitude priority and thrust linearisation (see the module docs).
    fn mix(&self, collective: f64, out: [f64; 3]) -> [f64; 4] {
        let (mut roll, mut pitch, yaw) = (out[0], out[1], out[2]);
        let rp = |roll: f64, pitch: f64| {
            let mut v = [0.0; 4];
            for (i, vi) in v.iter_mut().enumerate() {
                let (sx, sy) = MOTOR_XY_SIGN[i];
                *vi = 0.5 * (-sy * roll + sx * pitch);
            }
            v
        };
        let mut v = rp(roll, pitch);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for &x in &v {
            lo = lo.min(x);
            hi = hi.max(x);
        }
        if hi - lo > 1.0 {
            let k = 1.0 / (hi - lo);
            roll *= k;
            pitch *= k;
            v = rp(roll, pitch);
            lo *= k;
            hi *= k;
        }
        let thr = collective.clamp(-lo, 1.0 - hi);
        // Yaw gets the room left, but at least the headroom.
        let mut room = f64::MAX;
        for (i, &vi) in v.iter().enumerate() {
            let m = thr + vi;
            let r = if MOTOR_YAW_SIGN[i] * yaw >= 0.0 {
                1.0 - m
            } else {
                m
            };
            room = room.min(r);
        }
        let ymax = 2.0 * room.max(self.af.yaw_headroom * 0.5);
        let yaw = yaw.clamp(-ymax, ymax);
        let e = self.af.ctrl_thrust_expo;
        let mut u = [0.0; 4];
        for i in 0..4 {
            let f = (thr + v[i] + 0.5 * MOTOR_YAW_SIGN[i] * yaw).clamp(0.0, 1.0);
            let lin = if e > 1e-6 {
                (-(1.0 - e) + ((1.0 - e) * (1.0 - e) + 4.0 * e * f).sqrt()) / (2.0 * e)
            } else {
                f
            };
            u[i] = lin.clamp(self.af.spin_min, 1.0);
        }
        u
    }
}
