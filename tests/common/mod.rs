//! Helpers shared by the loopback flight tests (`fly_e2e.rs`, `fly_sim.rs`).

use std::path::PathBuf;

use mavid::flight::FlightResult;
use mavid_excitation::Plan;
use mavid_sim::endpoint::{self, FaultSchedule, LinkFaults, SimConfig};

/// Simulator speed of the loopback flights.
pub const SPEED: f64 = 10.0;

/// A plan of `excitation/plans/` with its seed and excitation length overridden (a multisine's
/// period follows the excitation length).
pub fn plan(name: &str, seed: Option<u64>, excite_s: Option<f64>) -> Plan {
    let path = format!(
        "{}/excitation/plans/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut raw: mavid_excitation::plan::RawPlan =
        toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    if let Some(s) = seed {
        raw.seed = s;
    }
    if let Some(e) = excite_s {
        raw.excite_s = e;
        for a in raw.axes.values_mut() {
            if a.period_s.is_some() {
                a.period_s = Some(e);
            }
        }
    }
    Plan::from_raw(raw).unwrap()
}

fn log_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mavid-fly-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Fly `plan` against a fresh simulator with `faults` and `schedule`; returns the flight and
/// the simulator's own link statistics.
pub async fn fly_sim(
    plan: Plan,
    name: &str,
    seed: u64,
    faults: LinkFaults,
    schedule: FaultSchedule,
) -> (FlightResult, endpoint::LinkStats) {
    fly_sim_at(plan, name, seed, SPEED, faults, schedule).await
}

/// [`fly_sim`] with the simulator at `speed` × real time.
pub async fn fly_sim_at(
    plan: Plan,
    name: &str,
    seed: u64,
    speed: f64,
    faults: LinkFaults,
    schedule: FaultSchedule,
) -> (FlightResult, endpoint::LinkStats) {
    let config = SimConfig {
        out: None,
        speed,
        seed,
        faults,
        schedule,
        ..SimConfig::default()
    };
    mavid::experiments::simulator::fly_bundled_sim(plan, config, log_dir(name))
        .await
        .unwrap()
}

/// The run's `run.json` as written to its folder (the documented file, not the in-memory record).
pub fn run_json(r: &FlightResult) -> serde_json::Value {
    let text = std::fs::read_to_string(r.run_dir.join("run.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}
