//! Every shipped plan parses, stays inside its safety envelope, and the multi-axis plans excite
//! their axes with uncorrelated inputs.

use mavid_excitation::{Axis, Plan};

fn load(name: &str) -> Plan {
    let path = format!("{}/plans/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    Plan::from_toml_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let ma = a.iter().sum::<f64>() / a.len() as f64;
    let mb = b.iter().sum::<f64>() / b.len() as f64;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn shipped_plans_parse_and_respect_their_tilt_limit() {
    for name in [
        "paper-sinusoids",
        "attitude-multisine",
        "attitude-multisine-px4",
        "roll-chirp",
        "attitude-prbs",
    ] {
        let p = load(name);
        assert_eq!(p.name(), name);
        let tilt = p.raw.safety.max_tilt_deg.to_radians();
        let n = (p.raw.excite_s * p.raw.setpoint_rate_hz) as usize;
        let mut peak: f64 = 0.0;
        for k in 0..n {
            let o = p.offsets(k as f64 / p.raw.setpoint_rate_hz);
            assert!(
                o.roll.abs() < tilt && o.pitch.abs() < tilt,
                "{name} exceeds tilt"
            );
            peak = peak.max(o.roll.abs());
        }
        assert!(peak > 0.01, "{name} excites roll");
    }
}

#[test]
fn three_axis_plans_have_uncorrelated_inputs() {
    for name in [
        "attitude-multisine",
        "attitude-multisine-px4",
        "attitude-prbs",
    ] {
        let p = load(name);
        assert_eq!(p.excited_axes(), vec![Axis::Roll, Axis::Pitch, Axis::Yaw]);
        let n = (p.raw.excite_s * p.raw.setpoint_rate_hz) as usize;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / p.raw.setpoint_rate_hz).collect();
        let r: Vec<f64> = t.iter().map(|t| p.offsets(*t).roll).collect();
        let q: Vec<f64> = t.iter().map(|t| p.offsets(*t).pitch).collect();
        let y: Vec<f64> = t.iter().map(|t| p.offsets(*t).yaw).collect();
        for (a, b, what) in [
            (&r, &q, "roll/pitch"),
            (&r, &y, "roll/yaw"),
            (&q, &y, "pitch/yaw"),
        ] {
            let c = correlation(a, b);
            assert!(c.abs() < 0.1, "{name}: {what} correlation {c}");
        }
    }
}
