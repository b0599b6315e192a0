//! Property tests of the pure simulator (proptest): invariants that must hold for any demand,
//! seed and airframe preset.

use mavid_sim::control::{cos_tilt, Controller, Demand, Measured, Vertical};
use mavid_sim::endpoint::stack::{FlightStack, Personality};
use mavid_sim::{Airframe, Environment, Quadrotor};
use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;

fn angle() -> impl Strategy<Value = f64> {
    -3.0f64..3.0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Motor commands stay within [spin_min, 1] whatever the demand and measurement.
    #[test]
    fn mixer_outputs_stay_in_range(
        r in angle(), p in -1.5f64..1.5, y in angle(),
        mr in -1.0f64..1.0, mp in -1.0f64..1.0,
        rates in prop::array::uniform3(-20.0f64..20.0),
        climb in -10.0f64..10.0, thrust in -1.0f64..2.0, use_thrust in any::<bool>(),
    ) {
        let af = Airframe::default();
        let mut c = Controller::new(&af);
        let vertical = if use_thrust { Vertical::Thrust(thrust) } else { Vertical::ClimbRate(climb) };
        let d = Demand::from_euler(r, p, y, vertical);
        let m = Measured {
            attitude: UnitQuaternion::from_euler_angles(mr, mp, 0.0),
            rates: Vector3::from(rates),
            altitude: 5.0,
            climb_rate: 0.0,
        };
        for _ in 0..10 {
            let u = c.update(1.0 / 400.0, &m, &d, true, false);
            for ui in u {
                prop_assert!(ui.is_finite() && ui >= af.spin_min - 1e-12 && ui <= 1.0 + 1e-12, "u = {ui}");
            }
        }
        prop_assert_eq!(c.update(1.0 / 400.0, &m, &d, false, false), [0.0; 4]);
    }

    /// The lean-angle limit never lets a target tilt past angle_max and keeps the heading.
    #[test]
    fn lean_limit_caps_tilt_and_keeps_heading(r in -1.5f64..1.5, p in -1.4f64..1.4, y in angle()) {
        let max = 30f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(r, p, y);
        let l = Controller::limit_lean(&q, max);
        prop_assert!(cos_tilt(&l) >= max.cos() - 1e-9);
        let (_, _, yl) = l.euler_angles();
        let (_, _, yq) = q.euler_angles();
        prop_assert!((yl - yq).abs() < 1e-9);
    }

    /// Unit quaternion, finite state and bounded rates for random demands, seeds and presets.
    #[test]
    fn random_flights_keep_invariants(
        seed in any::<u64>(), small in any::<bool>(),
        demands in prop::collection::vec((-0.8f64..0.8, -0.8f64..0.8, angle(), -3.0f64..3.0), 1..6),
    ) {
        let af = if small { Airframe::quad_250() } else { Airframe::quad_450() };
        let env = Environment { seed, noise: true, gust_std: 1.5, mean_wind: [1.0, 0.0, 0.0] };
        let mut q = Quadrotor::new(af, env).unwrap();
        q.set_armed(true);
        let mut climb = Demand::level_hold(0.0);
        climb.vertical = Vertical::ClimbRate(2.0);
        q.run_for(2.0, &climb);
        for (r, p, y, c) in demands {
            q.run_for(0.5, &Demand::from_euler(r, p, y, Vertical::ClimbRate(c)));
            let s = q.state();
            prop_assert!((s.attitude.into_inner().norm() - 1.0).abs() < 1e-12);
            prop_assert!(s.position.iter().chain(s.velocity.iter()).all(|v| v.is_finite()));
            prop_assert!(s.rates.norm() < 30.0, "rates {}", s.rates);
            prop_assert!(s.position.z <= 0.0, "below ground");
        }
    }

    /// Any COMMAND_LONG to the flight stack gets exactly one COMMAND_ACK for that command and
    /// never panics, whatever the parameters (NaN and infinities included).
    #[test]
    fn every_command_gets_one_ack(
        cmd in prop::sample::select(vec![
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavCmd::MAV_CMD_DO_SET_MODE,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, MavCmd::MAV_CMD_REQUEST_MESSAGE,
            MavCmd::MAV_CMD_NAV_TAKEOFF, MavCmd::MAV_CMD_NAV_LAND, MavCmd::MAV_CMD_DO_SET_SERVO,
        ]),
        params in prop::array::uniform7(prop_oneof![
            Just(f32::NAN), Just(f32::INFINITY), Just(-1.0f32), Just(0.0f32), Just(1.0f32),
            Just(6.0f32), Just(20.0f32), Just(30.0f32), -1.0e6f32..1.0e6,
        ]),
        px4 in any::<bool>(),
    ) {
        let quad = Quadrotor::new(Airframe::default(), Environment::default()).unwrap();
        let personality = if px4 { Personality::Px4 } else { Personality::ArduPilot };
        let mut stack = FlightStack::new(personality, quad, 1, 1, 0);
        let from = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: params[0], param2: params[1], param3: params[2], param4: params[3],
            param5: params[4], param6: params[5], param7: params[6],
            command: cmd, target_system: 1, target_component: 1, confirmation: 0,
        });
        let replies = stack.handle(&from, &msg);
        let acks: Vec<_> = replies.iter().filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.command),
            _ => None,
        }).collect();
        prop_assert_eq!(acks, vec![cmd]);
        let mut out = Vec::new();
        for _ in 0..400 {
            stack.step(&mut out);
        }
        let s = stack.quad.state();
        prop_assert!(s.position.iter().all(|v| v.is_finite()));
    }
}
