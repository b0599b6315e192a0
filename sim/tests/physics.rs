//! Physics checks of the pure simulator: hover equilibrium, the roll step the default gains
//! promise (docs/sim.md), invariants over long runs, nonlinearity in the large, determinism.

use mavid_sim::dynamics::{RigidBody, GRAVITY};
use mavid_sim::vehicle::CONTROL_DT;
use mavid_sim::{Airframe, Demand, Environment, Quadrotor, Vertical};
use nalgebra::Vector3;

fn hovering(af: Airframe, env: Environment) -> Quadrotor {
    let mut q = Quadrotor::new(af, env).unwrap();
    q.set_armed(true);
    let mut climb = Demand::level_hold(0.0);
    climb.vertical = Vertical::ClimbRate(1.5);
    q.run_for(2.0, &climb);
    q.run_for(6.0, &Demand::level_hold(0.0));
    q
}

#[test]
fn open_loop_hover_is_an_equilibrium() {
    let af = Airframe::default();
    let mut b = RigidBody::new(&af);
    b.state.position.z = -10.0;
    b.state.on_ground = false;
    // Motor command whose steady thrust is exactly m·g/4 per motor.
    let per_motor = af.mass * GRAVITY / 4.0 / af.motor_max_thrust; // (1-e)u + e u² = f
    let e = af.thrust_expo;
    let u = (-(1.0 - e) + ((1.0 - e).powi(2) + 4.0 * e * per_motor).sqrt()) / (2.0 * e);
    let w = af.motor_max_speed * per_motor.sqrt();
    b.state.motor_speed = [w; 4];
    let still = Vector3::zeros();
    for _ in 0..(60.0 / 0.001) as usize {
        b.step(0.001, [u; 4], &still);
    }
    let s = &b.state;
    assert!(
        (s.position.z + 10.0).abs() < 1e-6,
        "z drifted to {}",
        s.position.z
    );
    assert!(s.velocity.norm() < 1e-7, "v = {}", s.velocity);
    assert!(s.rates.norm() < 1e-9, "rates = {}", s.rates);
    assert!(s.attitude.angle() < 1e-9);
}

#[test]
fn closed_loop_hover_holds_altitude_and_attitude() {
    let mut q = hovering(Airframe::default(), Environment::default());
    let z_climb = q.state().position.z;
    assert!(
        (z_climb + 3.0).abs() < 0.2,
        "climbed 2 s at 1.5 m/s: z = {z_climb}"
    );
    q.run_for(30.0, &Demand::level_hold(0.0));
    let z0 = q.state().position.z;
    assert!(
        (z0 - z_climb).abs() < 0.05,
        "settled {} m away",
        z0 - z_climb
    );
    q.run_for(30.0, &Demand::level_hold(0.0));
    let s = q.state();
    assert!(
        (s.position.z - z0).abs() < 0.002,
        "altitude drift {}",
        s.position.z - z0
    );
    assert!(s.velocity.norm() < 1e-3, "v = {}", s.velocity);
    assert!(s.attitude.angle() < 1e-4, "tilt {}", s.attitude.angle());
}

/// Roll step of 10°: the promise in docs/sim.md ("Default gains").
#[test]
fn roll_step_settles_as_the_default_gains_promise() {
    let mut q = hovering(Airframe::default(), Environment::default());
    let target = 10f64.to_radians();
    let step = Demand::from_euler(target, 0.0, 0.0, Vertical::ClimbRate(0.0));
    let mut t90 = None;
    let mut peak: f64 = 0.0;
    let mut worst_late: f64 = 0.0;
    let n = (2.0 / CONTROL_DT) as usize;
    for i in 0..n {
        q.step(&step);
        let t = (i + 1) as f64 * CONTROL_DT;
        let roll = q.state().euler().0;
        peak = peak.max(roll);
        if t90.is_none() && roll >= 0.9 * target {
            t90 = Some(t);
        }
        if t >= 1.0 {
            worst_late = worst_late.max((roll - target).abs());
        }
    }
    let t90 = t90.expect("never reached 90 %");
    eprintln!(
        "roll step 10 deg: t90 {t90:.4} s, overshoot {:.2} %, worst error after 1 s {:.3} deg",
        100.0 * (peak / target - 1.0),
        worst_late.to_degrees()
    );
    assert!(t90 <= 0.5, "90 % rise at {t90} s, promised ≤ 0.5 s");
    assert!(
        t90 >= 0.15,
        "90 % rise at {t90} s is faster than the angle P allows"
    );
    assert!(
        peak <= 1.10 * target,
        "overshoot {} %",
        100.0 * (peak / target - 1.0)
    );
    assert!(
        worst_late <= 0.6f64.to_radians(),
        "error after 1 s up to {} deg, promised ≤ 0.6 deg",
        worst_late.to_degrees()
    );
}

#[test]
fn quaternion_stays_unit_and_state_finite_over_ten_minutes_of_excitation() {
    let env = Environment {
        seed: 7,
        noise: true,
        gust_std: 2.0,
        mean_wind: [3.0, -1.0, 0.0],
    };
    let mut q = hovering(Airframe::default(), env);
    let mut rng = mavid_sim::rng::Rng::new(42);
    let mut d = Demand::level_hold(0.0);
    let n = (600.0 / CONTROL_DT) as usize;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        if i % 200 == 0 {
            // New random attitude every 0.5 s, up to 35° (beyond the 30° lean limit).
            let r = (rng.uniform() - 0.5) * 70f64.to_radians();
            let p = (rng.uniform() - 0.5) * 70f64.to_radians();
            let y = (rng.uniform() - 0.5) * 6.0;
            let c = (rng.uniform() - 0.5) * 2.0;
            d = Demand::from_euler(r, p, y, Vertical::ClimbRate(c));
        }
        q.step(&d);
        let qq = q.state().attitude.into_inner();
        worst = worst.max((qq.norm() - 1.0).abs());
    }
    let s = q.state();
    assert!(worst < 1e-12, "|q| deviated by {worst}");
    assert!(s
        .position
        .iter()
        .chain(s.velocity.iter())
        .all(|v| v.is_finite()));
    assert!(s.rates.norm() < 20.0, "rates {}", s.rates);
    let (r, p, _) = s.euler();
    assert!(
        r.abs() < 0.8 && p.abs() < 0.8,
        "lost control: roll {r} pitch {p}"
    );
}

/// Response shapes of a small and a large roll step, normalised by the step size, differ:
/// the closed loop is not linear in the large (rate limit, mixer saturation, thrust loss
/// with tilt, the 30° lean limit).
#[test]
fn large_steps_are_not_scaled_small_steps() {
    let run = |deg: f64| -> (Vec<f64>, f64) {
        let mut q = hovering(Airframe::default(), Environment::default());
        let z0 = q.state().position.z;
        let d = Demand::from_euler(deg.to_radians(), 0.0, 0.0, Vertical::ClimbRate(0.0));
        let mut out = Vec::new();
        let mut max_drop: f64 = 0.0;
        for _ in 0..400 {
            q.step(&d);
            out.push(q.state().euler().0 / deg.to_radians());
            max_drop = max_drop.max(q.state().position.z - z0);
        }
        (out, max_drop)
    };
    let (small, drop_small) = run(3.0);
    let (large, drop_large) = run(40.0);
    let diff = small
        .iter()
        .zip(&large)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff > 0.1, "normalised responses differ by only {diff}");
    // Altitude loss grows faster than linearly with the lean angle.
    assert!(
        drop_large > 13.3 * 3.0 * drop_small.max(1e-6),
        "altitude loss {drop_small} m at 3°, {drop_large} m at 40°"
    );
}

#[test]
fn same_seed_same_run_other_seed_other_noise() {
    let env = |seed| Environment {
        seed,
        noise: true,
        gust_std: 1.0,
        mean_wind: [0.0; 3],
    };
    let a = hovering(Airframe::default(), env(3));
    let b = hovering(Airframe::default(), env(3));
    let c = hovering(Airframe::default(), env(4));
    assert_eq!(a.state(), b.state());
    assert_ne!(a.state(), c.state());
}

#[test]
fn the_second_preset_flies_too() {
    let mut q = hovering(Airframe::quad_250(), Environment::default());
    let z0 = q.state().position.z;
    let d = Demand::from_euler(0.0, 20f64.to_radians(), 0.0, Vertical::ClimbRate(0.0));
    q.run_for(1.0, &d);
    let (_, p, _) = q.state().euler();
    assert!(
        (p - 20f64.to_radians()).abs() < 1f64.to_radians(),
        "pitch {p}"
    );
    assert!((q.state().position.z - z0).abs() < 0.5);
}

#[test]
fn airframe_toml_round_trip_and_bad_values_are_named() {
    let text = "mass = 2.0\nangle_max_deg = 35.0\n";
    let af = Airframe::from_toml(text).unwrap();
    assert_eq!(af.mass, 2.0);
    assert_eq!(af.arm_length, Airframe::default().arm_length);
    let err = Airframe::from_toml("mass = -1.0").unwrap_err().to_string();
    assert!(err.contains("mass"), "{err}");
    let err = Airframe::from_toml("mass = 20.0").unwrap_err().to_string();
    assert!(err.contains("too weak"), "{err}");
    let err = Airframe::from_toml("masss = 1.0").unwrap_err().to_string();
    assert!(err.contains("masss"), "{err}");
}

#[test]
fn px4_hover_thrust_setpoint_holds_altitude() {
    let af = Airframe::default();
    let f = af.hover_thrust_setpoint();
    assert!((0.4..0.6).contains(&f), "hover setpoint {f}");
    let mut q = hovering(af, Environment::default());
    let z0 = q.state().position.z;
    q.run_for(5.0, &Demand::from_euler(0.0, 0.0, 0.0, Vertical::Thrust(f)));
    let s = q.state();
    assert!(
        s.velocity.z.abs() < 0.01,
        "vz {} at the hover setpoint",
        s.velocity.z
    );
    assert!((s.position.z - z0).abs() < 0.05);
}

/// Torque-free tumbling (motors off, no drag, no ground): rotational kinetic energy
/// ½ωᵀIω and the magnitude of the world-frame angular momentum are conserved, and the
/// centre of mass falls freely (v_z = g·t).
#[test]
fn torque_free_motion_conserves_energy_and_angular_momentum() {
    let af = Airframe {
        inertia: [0.02, 0.03, 0.05],
        drag_linear: [0.0; 3],
        drag_rotational: [0.0; 3],
        flapping_moment: 0.0,
        ..Airframe::default()
    };
    let mut b = RigidBody::new(&af);
    b.state.position.z = -1.0e6;
    b.state.on_ground = false;
    b.state.rates = Vector3::new(1.0, 0.5, 2.0);
    let i = Vector3::from(af.inertia);
    let energy = |b: &RigidBody| 0.5 * b.state.rates.dot(&i.component_mul(&b.state.rates));
    let momentum = |b: &RigidBody| {
        b.state
            .attitude
            .transform_vector(&i.component_mul(&b.state.rates))
    };
    let (e0, h0) = (energy(&b), momentum(&b));
    let dt = 1.0 / 800.0;
    let n = (20.0 / dt) as usize;
    for _ in 0..n {
        b.step(dt, [0.0; 4], &Vector3::zeros());
    }
    let (e1, h1) = (energy(&b), momentum(&b));
    eprintln!(
        "energy drift {:.2e}, momentum drift {:.2e}",
        (e1 - e0) / e0,
        (h1 - h0).norm() / h0.norm()
    );
    assert!(((e1 - e0) / e0).abs() < 1e-6, "energy {e0} -> {e1}");
    assert!((h1 - h0).norm() / h0.norm() < 1e-4, "momentum {h0} -> {h1}");
    let t = n as f64 * dt;
    assert!((b.state.velocity.z - GRAVITY * t).abs() < 1e-6 * GRAVITY * t);
}
