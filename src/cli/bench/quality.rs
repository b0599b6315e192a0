//! `mavid bench quality`: free-run model quality against published numbers — the Narendra
//! benchmark in free run ([`mavid::experiments::narendra`]), the DaISy MIMO sets
//! ([`mavid::experiments::daisy`]) and simulator flight pairs
//! ([`mavid::experiments::simulator`]). This file renders their rows.

use std::path::PathBuf;

use serde_json::json;

use crate::cli::out::say;
use crate::cli::Global;
use mavid::experiments::narendra::{self, FreeRunRows, RichRows};
use mavid::experiments::{daisy, generalise, simulator};
use mavid::ident::initial::InitialState;

/// Flags of `mavid bench quality`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder with the DaISy CSV files (default: $MAVID_SHARED_DATA/daisy or ../shared/data/daisy).
    #[arg(long)]
    pub daisy: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Pairs of simulator flights (training multisine, held-out PRBS) to fly; 0 skips them.
    #[arg(long, default_value_t = 2)]
    pub sim_pairs: usize,
    /// Seeds (1..=N) of the Narendra richer-training experiments, each identified with and
    /// without affine consequents (about 17 s per seed and variant); 0 skips them.
    #[arg(long, default_value_t = 5)]
    pub narendra_seeds: u64,
    /// Speed of the simulator flights (times real time).
    #[arg(long, default_value_t = 10.0)]
    pub sim_speed: f64,
    /// Folder with the ArduCopter DataFlash logs of the generalisation table (default:
    /// $MAVID_SHARED_DATA/flight-logs or ../shared/data/flight-logs).
    #[arg(long)]
    pub logs: Option<PathBuf>,
    /// Only the generalisation table (every DaISy set and the flight logs with the default
    /// `identify --auto`).
    #[arg(long)]
    pub generalise_only: bool,
}

/// The generalisation table's rows: DaISy (None: no folder) and flight logs (None: no folder).
type GeneraliseRows = (
    Option<Vec<generalise::DaisyRow>>,
    Option<Vec<generalise::LogRow>>,
);

fn generalise_rows(args: &Args) -> anyhow::Result<GeneraliseRows> {
    let daisy = match daisy::daisy_dir(args.daisy.as_ref()) {
        Some(dir) => Some(generalise::daisy_rows(&dir)?),
        None => None,
    };
    let logs = generalise::logs_dir(args.logs.as_deref()).map(|d| generalise::log_rows(&d));
    Ok((daisy, logs))
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "diverged".to_string(), |v| format!("{v:.2}"))
}

/// The one table: set, mavid, best linear, trivial, published.
fn print_generalise((daisy, logs): &GeneraliseRows) {
    say!("Generalisation: default `identify --auto` on data it was not developed on");
    say!("  DaISy, free-run error % on the validation part, x0 estimated there (lower is better); offset = share of the model's squared error that is a constant (mean over outputs)");
    say!(
        "  {:<22} {:>9} {:>12} {:>8} {:>10} {:>7}  structure",
        "set",
        "mavid",
        "best linear",
        "trivial",
        "published",
        "offset"
    );
    match daisy {
        None => say!("  skipped (no ../shared/data/daisy; set MAVID_SHARED_DATA or --daisy)"),
        Some(rows) => {
            for r in rows {
                let below = r.mavid_error_pct.is_some_and(|e| e < r.published_error_pct);
                say!(
                    "  {:<22} {:>9} {:>12} {:>8} {:>10.2} {:>7}  {}{}{}",
                    r.set.trim_end_matches(".csv"),
                    opt(r.mavid_error_pct),
                    opt(r.best_linear_error_pct),
                    "-",
                    r.published_error_pct,
                    r.offset_share_pct
                        .map_or_else(|| "-".to_string(), |v| format!("{v:.0} %")),
                    r.structure,
                    if below { "" } else { "  (not below published)" },
                    if r.selection_warned {
                        "  (selection warned)"
                    } else {
                        ""
                    }
                );
            }
        }
    }
    say!("  ArduCopter logs (--preset attitude --rate 20), free-run VAF % on the last 30 %, x0 estimated there (higher is better); ratio = residual variance / trivial's");
    say!(
        "  {:<22} {:<10} {:>9} {:>12} {:>8} {:>6}  chosen",
        "log",
        "axis",
        "mavid",
        "best linear",
        "trivial",
        "ratio"
    );
    match logs {
        None => say!("  skipped (no ../shared/data/flight-logs; set MAVID_SHARED_DATA or --logs)"),
        Some(rows) => {
            for r in rows {
                let name = r.log.trim_end_matches(".BIN");
                if let Some(e) = &r.error {
                    say!("  {:<22} no figures: {e}", name);
                    continue;
                }
                for a in &r.axes {
                    say!(
                        "  {:<22} {:<10} {:>9} {:>12} {:>8} {:>6}  {}{}",
                        name,
                        a.output.trim_start_matches("ATT."),
                        opt(a.mavid_vaf_pct),
                        opt(a.best_linear_vaf_pct),
                        opt(a.trivial_vaf_pct),
                        a.residual_ratio
                            .map_or_else(|| "-".into(), |x| format!("{x:.2}")),
                        if a.trivial_chosen {
                            "trivial"
                        } else {
                            r.structure.as_str()
                        },
                        if a.selection_warned {
                            "  (selection warned)"
                        } else {
                            ""
                        }
                    );
                }
            }
        }
    }
}

/// Run `mavid bench quality`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let general = generalise_rows(&args)?;
    if args.generalise_only {
        if args.json {
            say!(
                "{}",
                serde_json::to_string_pretty(&json!({
                    "generalise": { "daisy": general.0, "logs": general.1 },
                }))?
            );
        } else {
            print_generalise(&general);
        }
        return Ok(());
    }
    let narendra = narendra::free_run_rows()?;
    let narendra_rich = narendra::rich_training_rows(args.narendra_seeds)?;
    let simulator = if args.sim_pairs > 0 {
        Some(simulator::pair_rows(
            args.sim_pairs,
            args.sim_speed,
            InitialState::Estimate,
        )?)
    } else {
        None
    };
    let daisy: Option<Vec<daisy::DaisyRow>> = match daisy::daisy_dir(args.daisy.as_ref()) {
        Some(dir) => Some(
            daisy::SETS
                .iter()
                .map(|s| daisy::daisy_row(&dir, s))
                .collect::<Result<Vec<_>, _>>()?,
        ),
        None => None,
    };
    if args.json {
        say!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "narendra": narendra,
                "narendra_rich_training": narendra_rich,
                "daisy": daisy,
                "daisy_skipped": daisy.is_none(),
                "simulator": simulator,
                "simulator_target_free_run_vaf_pct": simulator::TARGET_VAF_PCT,
                "simulator_paper_ardrone_vaf_pct": simulator::PAPER_ARDRONE_VAF_PCT,
                "generalise": { "daisy": general.0, "logs": general.1 },
            }))?
        );
        return Ok(());
    }
    print_narendra(&narendra);
    print_narendra_rich(&narendra_rich, args.narendra_seeds);
    print_daisy(daisy.as_deref());
    print_simulator(simulator.as_deref());
    print_generalise(&general);
    Ok(())
}

/// `[a, b, ...]` with two decimals.
fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.2}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_narendra(n: &FreeRunRows) {
    say!(
        "Narendra (paper §3.1), VAF % [y1, y2]; target free-run >= [{}]",
        list(&n.target_free_run_vaf_pct)
    );
    for (name, r) in [
        ("paper settings", &n.paper_settings),
        ("auto structure", &n.auto.vaf),
    ] {
        say!(
            "  {name:<16} train one-step [{}] free-run [{}] | fresh input (period 17) one-step [{}] free-run [{}]",
            list(&r.train_one_step_vaf_pct),
            list(&r.train_free_run_vaf_pct),
            list(&r.fresh_one_step_vaf_pct),
            list(&r.fresh_free_run_vaf_pct)
        );
    }
    say!("  auto chose: {}", n.auto.structure);
    let f: Vec<String> = n
        .families_holdout_error_pct
        .iter()
        .map(|(name, e, _)| format!("{name} {e:.2}"))
        .collect();
    say!("  best hold-out error % per family: {}", f.join(" | "));
    say!("  best fuzzy model per antecedent candidate: hold-out error % | free-run VAF train | fresh");
    for r in &n.per_antecedent {
        say!(
            "    {} {} {:<22} {:>7.2} | [{}] | [{}]",
            r.structure,
            r.clustering,
            format!("{:?}", r.antecedent),
            r.holdout_error_pct.unwrap_or(f64::NAN),
            list(&r.train_free_run_vaf_pct),
            list(&r.fresh_free_run_vaf_pct)
        );
    }
}

fn print_narendra_rich(rich: &RichRows, seeds: u64) {
    say!(
        "Narendra trained on 1000 samples of rotating sine/cosine segments (not the paper's input), \
         structure chosen on a second experiment; free-run VAF % [y1, y2] on inputs it never saw:"
    );
    if seeds == 0 {
        say!("  skipped (--narendra-seeds 0)");
        return;
    }
    for (key, block) in [("affine", &rich.affine), ("plain", &rich.plain)] {
        for r in &block.rows {
            say!(
                "  {key:<6} seed {} | paper input [{}] | period 17 [{}] | random steps [{}] | {}",
                r.seed,
                list(&r.paper_input_free_run_vaf_pct),
                list(&r.period_17_free_run_vaf_pct),
                list(&r.random_steps_free_run_vaf_pct),
                r.structure
            );
        }
        say!(
            "  {key}: {} of {} seeds reach the target on both the paper input and period 17",
            block.seeds_meeting_target,
            block.seeds
        );
    }
}

fn print_daisy(daisy: Option<&[daisy::DaisyRow]>) {
    match daisy {
        None => {
            say!("DaISy: skipped (no ../shared/data/daisy; set MAVID_SHARED_DATA or --daisy)")
        }
        Some(rows) => {
            say!("DaISy free-run relative error % on the validation part (lower is better)");
            say!(
                "  {:<14} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}  structure (auto | oracle)",
                "set",
                "auto",
                "oracle",
                "CVA",
                "N4SID",
                "MOESP",
                "auto s"
            );
            for r in rows {
                say!(
                    "  {:<14} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>7.1}  {} | {}",
                    r.set,
                    r.auto_error_pct,
                    r.oracle_error_pct,
                    r.published[0],
                    r.published[1],
                    r.published[2],
                    r.auto_seconds,
                    r.auto_structure,
                    r.oracle_structure
                );
            }
            let d = mavid::ident::auto::AutoSettings::default();
            say!(
                "  auto: structure chosen on {} time-blocked folds over the last {:.0} % of the identification part; oracle: best grid point on the validation part (as the published table).",
                d.folds,
                100.0 * d.holdout
            );
            say!("  the auto model on the validation part alone (samples k >= s), free run from x0 estimated there / from rest:");
            let pct = |v: Option<f64>| v.map_or("diverged".to_string(), |v| format!("{v:.2}"));
            for r in rows {
                let [est, zero] = r.validation_part_error_pct;
                say!(
                    "    {:<14} x0 estimate {:>8} | x0 zero {:>8}",
                    r.set,
                    pct(est),
                    pct(zero)
                );
            }
            say!("  auto with affine consequents (identify --auto --affine), validation error %, and the better of plain and affine on the hold-out (--auto-affine):");
            for r in rows {
                say!(
                    "    {:<14} {:>8.2} | either {:>8.2}  {}",
                    r.set,
                    r.auto_affine_error_pct.unwrap_or(f64::NAN),
                    r.auto_either_error_pct.unwrap_or(f64::NAN),
                    r.auto_affine_structure
                );
            }
            print_daisy_details(rows);
        }
    }
}

/// The DaISy comparisons behind the main table: families, clusterings, state bases.
fn print_daisy_details(rows: &[daisy::DaisyRow]) {
    say!("  best hold-out error % per family of models (global LS = the paper's eq. 21-22):");
    for r in rows {
        let f: Vec<String> = r
            .families
            .iter()
            .map(|(name, e, _)| format!("{name} {e:.2}"))
            .collect();
        say!("    {:<14} {}", r.set, f.join(" | "));
    }
    say!("  unrefined fuzzy grid (2-3 rules) by clustering: best hold-out error % / best validation error % (oracle):");
    for r in rows {
        let f: Vec<String> = r
            .clustering
            .iter()
            .map(|c| {
                format!(
                    "{} {} / {}{}",
                    c.clustering,
                    c.fuzzy_holdout_error_pct
                        .map_or("-".into(), |v| format!("{v:.2}")),
                    c.fuzzy_oracle_error_pct
                        .map_or("-".into(), |v| format!("{v:.2}")),
                    c.seconds.map_or(String::new(), |v| format!(" ({v:.1} s)"))
                )
            })
            .collect();
        say!("    {:<14} {}", r.set, f.join(" | "));
    }
    say!("  per-rule ERA bases vs one common state basis, the 5 best unrefined fuzzy structures: hold-out error % per-rule / common, validation error % per-rule / common:");
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for r in rows {
        for b in &r.basis {
            say!(
                "    {:<14} {} / {}   {} / {}   {}",
                r.set,
                pct(b.per_rule_holdout_error_pct),
                pct(b.common_holdout_error_pct),
                pct(b.per_rule_validation_error_pct),
                pct(b.common_validation_error_pct),
                b.structure
            );
        }
    }
}

fn print_simulator(simulator: Option<&[simulator::SimRow]>) {
    match simulator {
        None => say!("Bundled simulator: skipped (--sim-pairs 0)"),
        Some(rows) => {
            say!("Bundled simulator: free-run VAF % on a held-out PRBS flight (roll, pitch, yaw); target >= [95, 95, 99], paper on a real AR.Drone 2.0: [86.26, 82.81, 99.98]");
            for r in rows {
                say!(
                    "  pair {}, trained on {}: free-run [{}] one-step [{}]  structure {}",
                    r.pair,
                    r.training,
                    list(&r.free_run_vaf_pct),
                    list(&r.one_step_vaf_pct),
                    serde_json::to_string(&r.structure).unwrap_or_default()
                );
            }
        }
    }
}
