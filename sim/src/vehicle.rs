//! The simulated quadrotor: rigid body + controller + sensors + wind, stepped at the
//! controller rate. Pure and seeded: the same seed, settings and demands give the same run.

use nalgebra::{UnitQuaternion, Vector3};

use crate::airframe::{Airframe, AirframeError};
use crate::control::{Controller, Demand, Measured};
use crate::dynamics::{BodyState, RigidBody};
use crate::rng::Rng;

/// Controller period, s (400 Hz, ArduCopter's main loop rate).
pub const CONTROL_DT: f64 = 1.0 / 400.0;
/// Physics sub-steps per controller period.
pub const PHYSICS_SUBSTEPS: usize = 2;

/// Disturbance and sensor settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Environment {
    /// Seed of every random draw (noise and gusts).
    pub seed: u64,
    /// Sensor noise on (gyro and attitude noise of the airframe).
    pub noise: bool,
    /// Gust intensity: standard deviation of each horizontal wind component, m/s (vertical
    /// 0.3×), first-order Gauss–Markov with a 2 s correlation time. 0 = still air.
    pub gust_std: f64,
    /// Mean wind, NED m/s (the velocity of the air).
    pub mean_wind: [f64; 3],
}

impl Default for Environment {
    fn default() -> Self {
        Self {
            seed: 1,
            noise: false,
            gust_std: 0.0,
            mean_wind: [0.0; 3],
        }
    }
}

/// Gust correlation time, s.
const GUST_TAU: f64 = 2.0;

/// A steppable quadrotor with its controller.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    /// Physics.
    pub body: RigidBody,
    /// Controller (its `used_attitude` is the setpoint as used).
    pub controller: Controller,
    airframe: Airframe,
    env: Environment,
    rng: Rng,
    gust: Vector3<f64>,
    armed: bool,
    time: f64,
    measured: Measured,
    motor_cmd: [f64; 4],
}

impl Quadrotor {
    /// A landed, disarmed quadrotor. Fails if the airframe is invalid or the environment has
    /// a non-finite or negative gust intensity.
    pub fn new(airframe: Airframe, env: Environment) -> Result<Self, AirframeError> {
        airframe.validate()?;
        if !(env.gust_std.is_finite() && env.gust_std >= 0.0) {
            return Err(AirframeError::Invalid {
                name: "gust_std",
                value: env.gust_std,
                reason: "wind gust intensity must be a finite number >= 0 m/s",
            });
        }
        for &w in &env.mean_wind {
            if !w.is_finite() {
                return Err(AirframeError::Invalid {
                    name: "mean_wind",
                    value: w,
                    reason: "mean wind must be finite m/s",
                });
            }
        }
        let body = RigidBody::new(&airframe);
        let controller = Controller::new(&airframe);
        let measured = Measured {
            attitude: body.state.attitude,
            rates: Vector3::zeros(),
            altitude: 0.0,
            climb_rate: 0.0,
        };
        Ok(Self {
            body,
            controller,
            rng: Rng::new(env.seed),
            airframe,
            env,
            gust: Vector3::zeros(),
            armed: false,
            time: 0.0,
            measured,
            motor_cmd: [0.0; 4],
        })
    }

    /// Simulated time since start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The airframe.
    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// Armed (motors may spin).
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Arm or disarm. Arming resets the controller at the current altitude.
    pub fn set_armed(&mut self, armed: bool) {
        if armed && !self.armed {
            self.controller.reset(self.body.state.altitude());
        }
        self.armed = armed;
    }

    /// True state.
    pub fn state(&self) -> &BodyState {
        &self.body.state
    }

    /// The last measurement (what the controller and the telemetry see; noisy when noise is on).
    pub fn measured(&self) -> &Measured {
        &self.measured
    }

    /// Motor commands of the last control period, 0..1.
    pub fn motor_commands(&self) -> [f64; 4] {
        self.motor_cmd
    }

    /// Current wind velocity (mean + gust), NED m/s.
    pub fn wind(&self) -> Vector3<f64> {
        Vector3::from(self.env.mean_wind) + self.gust
    }

    fn measure(&mut self) {
        let s = &self.body.state;
        let mut m = Measured {
            attitude: s.attitude,
            rates: s.rates,
            altitude: s.altitude(),
            climb_rate: -s.velocity.z,
        };
        if self.env.noise {
            let an = self.airframe.attitude_noise;
            let gn = self.airframe.gyro_noise;
            let rot = Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * an;
            m.attitude = s.attitude * UnitQuaternion::from_scaled_axis(rot);
            m.rates += Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * gn;
            m.altitude += 0.01 * self.rng.normal();
            m.climb_rate += 0.02 * self.rng.normal();
        }
        self.measured = m;
    }

    /// One controller period ([`CONTROL_DT`]) with `demand`: measure, control, then
    /// [`PHYSICS_SUBSTEPS`] physics steps.
    pub fn step(&mut self, demand: &Demand) {
        self.measure();
        let on_ground = self.body.state.on_ground;
        self.motor_cmd =
            self.controller
                .update(CONTROL_DT, &self.measured, demand, self.armed, on_ground);
        if self.env.gust_std > 0.0 {
            let k = (2.0 * CONTROL_DT / GUST_TAU).sqrt();
            let sd = [
                self.env.gust_std,
                self.env.gust_std,
                0.3 * self.env.gust_std,
            ];
            for (i, &sdi) in sd.iter().enumerate() {
                self.gust[i] += -self.gust[i] * CONTROL_DT / GUST_TAU + sdi * k * self.rng.normal();
            }
        }
        let wind = self.wind();
        let h = CONTROL_DT / PHYSICS_SUBSTEPS as f64;
        for _ in 0..PHYSICS_SUBSTEPS {
            self.body.step(h, self.motor_cmd, &wind);
        }
        self.time += CONTROL_DT;
    }

    /// Run for `duration` s (rounded to whole controller periods) with a fixed demand.
    pub fn run_for(&mut self, duration: f64, demand: &Demand) {
        let n = (duration / CONTROL_DT).round().max(0.0) as usize;
        for _ in 0..n {
            self.step(demand);
        }
    }
}
