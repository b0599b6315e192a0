//! Flights against an in-process bundled simulator on loopback UDP (real sockets, the real
//! `mavlink` crate on both sides), and the simulator flight pairs of `mavid bench quality`.

use std::path::PathBuf;
use std::time::Duration;

use mavid_excitation::Plan;
use serde::Serialize;
use tokio::sync::watch;

use super::{During, ExperimentError, Result};
use crate::flight::{fly, FlightOptions, FlightResult, Outcome};
use crate::ident::initial::InitialState;
use crate::link::{Address, Link, LinkConfig};

/// Fly `plan` against a fresh in-process bundled simulator (real UDP on 127.0.0.1) configured
/// by `sim`, at its speed, switching mode, arming and taking off as `mavid fly` does with the
/// bundled simulator; the run folder goes under `log_dir`. Returns the flight (whatever its
/// outcome) and the simulator's own link statistics.
pub async fn fly_bundled_sim(
    plan: Plan,
    sim: mavid_sim::endpoint::SimConfig,
    log_dir: PathBuf,
) -> Result<(FlightResult, mavid_sim::endpoint::LinkStats)> {
    let speed = sim.speed;
    let sim = mavid_sim::endpoint::spawn(sim)
        .await
        .during("starting the bundled simulator")?;
    let (link, mut rx) = Link::open(LinkConfig::new(Address::UdpOut(sim.local_addr())))
        .await
        .map_err(crate::flight::FlightError::from)?;
    let mut o = FlightOptions::new(plan);
    o.log_dir = log_dir;
    o.time_scale = speed;
    o.set_mode = true;
    o.arm = true;
    o.takeoff_alt_m = Some(mavid_sim::Airframe::default().takeoff_altitude);
    o.vehicle_timeout = Duration::from_secs(5);
    o.connection = "bundled simulator".into();
    let (_tx, stop) = watch::channel(false);
    let flown = fly(o, link.clone(), &mut rx, None, stop).await;
    link.close();
    let stats = sim
        .shutdown()
        .await
        .during("stopping the bundled simulator")?;
    Ok((flown?, stats))
}

/// A built-in plan's TOML text with its seed replaced.
fn plan_with_seed(text: &str, seed: u64) -> Result<Plan> {
    let mut raw: mavid_excitation::plan::RawPlan =
        toml::from_str(text).map_err(|e| mavid_excitation::PlanError::Toml(e.to_string()))?;
    raw.seed = seed;
    Ok(Plan::from_raw(raw)?)
}

/// The structure `fly` chose for one pair.
#[derive(Debug, Clone, Serialize)]
pub struct Structure {
    /// Observer Markov parameters s.
    pub s: usize,
    /// Hankel block rows α (= β).
    pub alpha: usize,
    /// Model order n.
    pub order: usize,
    /// Number of rules.
    pub rules: usize,
    /// Antecedent variables per group.
    pub antecedent: Vec<Vec<String>>,
    /// Whether output-error refinement ran.
    pub refined: bool,
}

impl Structure {
    /// The structure of `m`.
    pub fn of(m: &crate::ident::FuzzyModel) -> Structure {
        Structure {
            s: m.settings.s,
            alpha: m.settings.alpha,
            order: m.order,
            rules: m.rules.len(),
            antecedent: m
                .antecedent
                .groups
                .iter()
                .map(|g| g.variables.clone())
                .collect(),
            refined: m.training.refinement.is_some(),
        }
    }
}

/// One simulator pair: free-run VAF (roll, pitch, yaw) % on the held-out flight.
#[derive(Debug, Clone, Serialize)]
pub struct SimRow {
    /// Pair number (1-based).
    pub pair: usize,
    /// The training flight's plan: `attitude-prbs` (another seed than the held-out flight) or
    /// `attitude-multisine` (a different kind of signal: the harder test).
    pub training: String,
    /// Free-run VAF on the held-out PRBS flight, roll / pitch / yaw, percent.
    pub free_run_vaf_pct: Vec<f64>,
    /// One-step VAF on the held-out flight, percent.
    pub one_step_vaf_pct: Vec<f64>,
    /// The structure `fly` chose.
    pub structure: Structure,
}

/// The simulator's free-run target on a held-out flight, % roll / pitch / yaw.
pub const TARGET_VAF_PCT: [f64; 3] = [95.0, 95.0, 99.0];
/// The paper's figures on a real AR.Drone 2.0, % roll / pitch / yaw.
pub const PAPER_ARDRONE_VAF_PCT: [f64; 3] = [86.26, 82.81, 99.98];

/// One flight of a pair: `plan_text` with `plan_seed`, simulator seed `sim_seed`.
async fn pair_flight(
    plan_text: &str,
    plan_seed: u64,
    sim_seed: u64,
    speed: f64,
    dir: PathBuf,
) -> Result<crate::data::Dataset> {
    let plan = plan_with_seed(plan_text, plan_seed)?;
    let config = mavid_sim::endpoint::SimConfig {
        out: None,
        speed,
        seed: sim_seed,
        ..Default::default()
    };
    let (r, _) = fly_bundled_sim(plan, config, dir).await?;
    if r.outcome != Outcome::Completed {
        return Err(ExperimentError::Empty(format!(
            "simulator flight did not complete: {:?}",
            r.abort_reason
        )));
    }
    r.dataset
        .ok_or_else(|| ExperimentError::Empty("the simulator flight recorded no dataset".into()))
}

/// The simulator figure: `pairs` times, a held-out PRBS flight and two training flights with
/// other seeds — a PRBS one (same kind of signal, another realisation) and a multisine one (a
/// different signal) — each identified the way `mavid fly` does and validated on the held-out
/// flight.
/// The held-out free runs start from the initial state `x0` chooses.
pub fn pair_rows(pairs: usize, speed: f64, x0: InitialState) -> Result<Vec<SimRow>> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let base = std::env::temp_dir().join(format!("mavid-bench-quality-{}", std::process::id()));
    let multisine = include_str!("../../excitation/plans/attitude-multisine.toml");
    let prbs = include_str!("../../excitation/plans/attitude-prbs.toml");
    let mut rows = Vec::new();
    for pair in 1..=pairs {
        let p = pair as u64;
        let (val, train_prbs, train_ms) = rt.block_on(async {
            let v = pair_flight(
                prbs,
                8 + p,
                3 * p - 1,
                speed,
                base.join(format!("val{pair}")),
            );
            let v = v.await?;
            let tp = pair_flight(
                prbs,
                100 + p,
                3 * p,
                speed,
                base.join(format!("prbs{pair}")),
            );
            let tp = tp.await?;
            let tm = pair_flight(
                multisine,
                1,
                3 * p - 2,
                speed,
                base.join(format!("ms{pair}")),
            );
            Ok::<_, ExperimentError>((v, tp, tm.await?))
        })?;
        for (training, td) in [
            (format!("attitude-prbs (seed {})", 100 + p), &train_prbs),
            ("attitude-multisine".to_string(), &train_ms),
        ] {
            let fm = crate::flight::identify::identify_and_validate(
                td,
                &val,
                &crate::flight::identify::fly_settings(1),
                x0,
            )
            .during(format!("identifying pair {pair}"))?;
            let held = fm.identified.held_out.as_ref();
            rows.push(SimRow {
                pair,
                training,
                free_run_vaf_pct: held.map(|h| h.free_run_vaf_pct()).unwrap_or_default(),
                one_step_vaf_pct: held.map(|h| h.one_step_vaf_pct()).unwrap_or_default(),
                structure: Structure::of(&fm.identified.model),
            });
        }
    }
    let _ = std::fs::remove_dir_all(&base);
    Ok(rows)
}
