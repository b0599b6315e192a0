//! The two places `mavid fly` meets other parts of mavid: starting the bundled simulator, and
//! identifying a model from the flown runs.

use serde_json::json;

use super::Args;
use crate::flight::identify::{identify_and_validate, OUTPUTS};
use crate::flight::FlightResult;
use crate::link::{Address, SigningKey};

/// A running bundled simulator.
pub struct SimHandle {
    /// Where mavid should connect (the simulator sends to it / answers it).
    pub address: Address,
    /// Simulator settings for run.json.
    pub description: serde_json::Value,
}

/// Start the bundled simulator on loopback UDP.
pub async fn start(_args: &Args, _signing: Option<SigningKey>) -> anyhow::Result<SimHandle> {
    anyhow::bail!(
        "the bundled simulator is not part of this build yet; pass --connect udpin:0.0.0.0:14550 to fly a vehicle"
    )
}

/// Identify from the first run; validate on the second run when there is one, else on the
/// last 30 % of the first. Writes `model.json` into the first run's folder.
pub fn identify_runs(runs: &[FlightResult]) -> Result<serde_json::Value, String> {
    let first = runs.first().ok_or("no flight")?;
    let data = first
        .dataset
        .as_ref()
        .ok_or("the flight recorded no dataset")?;
    let (train, validation, on) = match runs.get(1).and_then(|r| r.dataset.as_ref()) {
        Some(v) => (
            data.clone(),
            v.clone(),
            format!("{}/dataset.csv", runs[1].run_dir.display()),
        ),
        None => {
            let k = (data.len() as f64 * 0.7).round() as usize;
            let (a, b) = split_rows(data, k);
            (a, b, "the last 30 % of the run".to_string())
        }
    };
    let seed = first.run_json["plan"]["seed"].as_u64().unwrap_or(0);
    let (model_json, vaf) =
        identify_and_validate(&train, &validation, 4, seed).map_err(|e| e.to_string())?;
    let path = first.run_dir.join("model.json");
    std::fs::write(&path, model_json)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(json!({
        "model_file": path.display().to_string(),
        "validated_on": on,
        "outputs": OUTPUTS,
        "free_run_vaf_pct": vaf.free_run_vaf_pct,
        "one_step_vaf_pct": vaf.one_step_vaf_pct,
    }))
}

fn split_rows(d: &crate::data::Dataset, k: usize) -> (crate::data::Dataset, crate::data::Dataset) {
    let k = k.clamp(1, d.len().saturating_sub(1).max(1));
    let mut a = d.clone();
    let mut b = d.clone();
    a.values = d.values.rows(0, k).into_owned();
    b.values = d.values.rows(k, d.len() - k).into_owned();
    b.start_time = d.start_time + k as f64 * d.sample_time;
    (a, b)
}
