//! The two places `mavid fly` meets other parts of mavid: starting the bundled simulator, and
//! identifying a model from the flown runs.

use serde_json::json;

use super::Args;
use mavid::flight::identify::{
    deviations_from_trim, fly_settings, identify_and_validate, FlightModel, OUTPUTS,
};
use mavid::flight::FlightResult;
use mavid::ident::initial::InitialState;
use mavid::ident::IdentifySettings;
use mavid::link::{Address, SigningKey};

/// A running bundled simulator.
pub struct SimHandle {
    /// Where mavid should connect (`udpout:` to the simulator, which answers its sender).
    pub address: Address,
    /// Simulator settings for run.json (`extra`).
    pub description: serde_json::Value,
    /// Height the simulator takes off to after arming in guided mode, m.
    pub takeoff_alt_m: f64,
    handle: mavid_sim::endpoint::SimHandle,
}

impl SimHandle {
    /// Stop the simulator; returns its link statistics as JSON (datagrams dropped by the
    /// injected loss, etc.).
    pub async fn shutdown(self) -> serde_json::Value {
        match self.handle.shutdown().await {
            Ok(s) => serde_json::to_value(s).unwrap_or_default(),
            Err(e) => json!({"error": e.to_string()}),
        }
    }
}

/// Start the bundled simulator on loopback UDP (ArduCopter personality, port chosen by the OS,
/// telemetry only to whoever sends to it), with the `--speed`, `--sim-*` settings and the
/// signing key of the flight.
pub async fn start(args: &Args, signing: Option<SigningKey>) -> anyhow::Result<SimHandle> {
    use mavid_sim::endpoint::{self, FaultSchedule, LinkFaults, Signing, SimConfig};
    let airframe = mavid_sim::Airframe::default();
    let takeoff_alt_m = airframe.takeoff_altitude;
    let config = SimConfig {
        out: None,
        listen: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        speed: args.speed,
        seed: args.sim_seed,
        faults: LinkFaults {
            loss: args.sim_loss,
            delay_ms: args.sim_delay_ms,
            duplicate: 0.0,
        },
        schedule: FaultSchedule {
            cut_link_at: args.sim_cut_at,
            cut_link_for: None,
            pilot_mode_change_at: args.sim_mode_change_at,
        },
        signing: signing.map(|k| Signing {
            key: k.key,
            link_id: 1,
            allow_unsigned: false,
        }),
        airframe,
        ..SimConfig::default()
    };
    let description = json!({
        "simulator": "mavid-sim (bundled, ArduCopter personality)",
        "speed": config.speed,
        "seed": config.seed,
        "loss": config.faults.loss,
        "delay_ms": config.faults.delay_ms,
        "cut_link_at_s": config.schedule.cut_link_at,
        "pilot_mode_change_at_s": config.schedule.pilot_mode_change_at,
        "signed": config.signing.is_some(),
    });
    let handle = endpoint::spawn(config)
        .await
        .map_err(|e| anyhow::anyhow!("cannot start the bundled simulator: {e}"))?;
    Ok(SimHandle {
        address: Address::UdpOut(handle.local_addr()),
        description,
        takeoff_alt_m,
        handle,
    })
}

/// The identification after a flight, as `mavid fly --json` prints it under `identification`
/// (keys in docs/fly.md).
#[derive(Debug, serde::Serialize)]
pub struct FlightIdentification {
    /// The model file written into the first run's folder.
    pub model_file: String,
    /// The report written beside it.
    pub report_file: String,
    /// What the model was validated on.
    pub validated_on: String,
    /// Output channels, in the order of the VAF lists.
    pub outputs: [&'static str; 3],
    /// Free-run VAF per output on the validation data, % (empty when the free run diverged).
    pub free_run_vaf_pct: Vec<f64>,
    /// One-step VAF per output on the validation data, %.
    pub one_step_vaf_pct: Vec<f64>,
    /// Samples of the validation data.
    pub validation_samples: usize,
    /// The initial state of the free runs.
    pub x0: InitialState,
    /// The settings of the structure the search chose.
    pub settings: IdentifySettings,
    /// Where a baseline (the setpoint itself, the mean, the best linear model) does at least as
    /// well as the model on the validation data, one plain sentence each (docs/identification.md,
    /// "Baselines").
    pub baseline_warnings: Vec<String>,
    /// Outputs whose setpoint the plan did not move: they are the trivial model "attitude =
    /// its setpoint" (docs/identification.md, "A setpoint that never moves").
    pub not_excited: Vec<String>,
    /// What the structure search noted about the data (a setpoint left out because it did not
    /// move, a fold left out, a grid capped to short data, …), one sentence each.
    pub data_warnings: Vec<String>,
}

/// Identify from the first run; validate on the second run when there is one, else on the
/// last 30 % of the first. Writes `model.json` and `report.html` into the first run's folder.
pub fn identify_runs(runs: &[FlightResult]) -> Result<FlightIdentification, String> {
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
            // Refer the whole run to its trim first: the held-out tail has no settle rows.
            let whole = deviations_from_trim(data);
            let k = (data.len() as f64 * 0.7).round() as usize;
            let (a, b) = split_rows(&whole, k);
            (a, b, "the last 30 % of the run".to_string())
        }
    };
    let seed = first.record.header.plan.seed;
    let x0 = InitialState::Estimate;
    let fm = identify_and_validate(&train, &validation, &fly_settings(seed), x0)
        .map_err(|e| format!("identification failed: {e}"))?;
    let model = &fm.identified.model;
    let path = first.run_dir.join("model.json");
    let text = model.to_json().map_err(|e| e.to_string())?;
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    let report = write_flight_report(first, &fm, x0)?;
    let held = fm.identified.held_out.as_ref();
    Ok(FlightIdentification {
        model_file: path.display().to_string(),
        report_file: report.display().to_string(),
        validated_on: on,
        outputs: OUTPUTS,
        free_run_vaf_pct: held.map(|h| h.free_run_vaf_pct()).unwrap_or_default(),
        one_step_vaf_pct: held.map(|h| h.one_step_vaf_pct()).unwrap_or_default(),
        validation_samples: fm.validation.len(),
        x0,
        settings: model.settings.clone(),
        baseline_warnings: fm.identified.baselines.warnings.clone(),
        not_excited: OUTPUTS
            .iter()
            .filter(|o| fm.identified.trivial_by_constant_setpoint(o))
            .map(|o| o.to_string())
            .collect(),
        data_warnings: fm.identified.data_warnings.clone(),
    })
}

/// Write `report.html` into the first run's folder: the model, the training flight and the
/// validation data (both referred to their trim, as the model sees them) and the run summary.
fn write_flight_report(
    first: &FlightResult,
    fm: &FlightModel,
    x0: InitialState,
) -> Result<std::path::PathBuf, String> {
    use mavid::report::{
        utc_timestamp_now, DatasetRole, ReportContext, ReportDataset, ReportOptions,
    };
    let datasets = [
        ReportDataset {
            name: "training flight",
            role: DatasetRole::Training,
            data: &fm.train,
            validation: Some(&fm.identified.training.validation),
        },
        ReportDataset {
            name: "validation",
            role: DatasetRole::HeldOut,
            data: &fm.validation,
            validation: fm.identified.held_out.as_ref().map(|e| &e.validation),
        },
    ];
    let html = first.run_dir.join("report.html");
    let ctx = ReportContext {
        model_path: Some(first.run_dir.join("model.json").display().to_string()),
        generated_at: Some(utc_timestamp_now()),
        run_summary: serde_json::to_value(&first.record).ok(),
        notes: mavid::job::report::warning_notes(&fm.identified.data_warnings),
        x0,
        selection: fm.identified.trials.as_deref().map(|t| {
            let on = mavid::job::report::folds_description(
                mavid::flight::identify::FOLDS,
                mavid::flight::identify::HOLDOUT,
                "training flight",
            );
            mavid::job::report::selection_summary(t, &on)
        }),
        ..Default::default()
    };
    let options = ReportOptions {
        html_path: html.clone(),
        svg_dir: None,
    };
    let baselines = &fm.identified.baselines;
    mavid::job::report::write_report(
        &fm.identified.model,
        &datasets,
        baselines,
        "validation",
        &ctx,
        &options,
    )
    .map_err(|e| format!("cannot write {}: {e}", html.display()))?;
    Ok(html)
}

fn split_rows(d: &mavid::data::Dataset, k: usize) -> (mavid::data::Dataset, mavid::data::Dataset) {
    let k = k.clamp(1, d.len().saturating_sub(1).max(1));
    let mut a = d.clone();
    let mut b = d.clone();
    a.values = d.values.rows(0, k).into_owned();
    b.values = d.values.rows(k, d.len() - k).into_owned();
    b.start_time = d.start_time + k as f64 * d.sample_time;
    (a, b)
}
