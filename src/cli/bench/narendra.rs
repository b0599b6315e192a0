//! `mavid bench narendra`: the paper's §3.1 benchmark (Table 2) reproduced exactly
//! ([`mavid::experiments::narendra::measure`]), our one-step and free-run VAF beside the
//! published numbers, and the linear (R = 1) baseline.

use crate::cli::out::say;
use crate::cli::Global;
use mavid::experiments::narendra;

/// Flags of `mavid bench narendra`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// FCM seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Run `mavid bench narendra`.
pub fn run(args: Args, _global: Global) -> anyhow::Result<()> {
    let (rows, model) = narendra::measure(args.seed)?;
    if args.json {
        let out = serde_json::json!({
            "benchmark": "narendra",
            "samples": 100,
            "seed": args.seed,
            "settings": model.settings,
            "rows": rows,
            "order_used": model.order,
            "hankel_ranks": model.rules.iter().map(|r| r.hankel_rank).collect::<Vec<_>>(),
            "hankel_singular_values": model.rules.iter().map(|r| r.hankel_singular_values.clone()).collect::<Vec<_>>(),
        });
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    say!("Narendra MIMO benchmark (paper §3.1, Table 2): N = 100, c = 2, eta = 1.25, s = 1, alpha = beta = 5, n = 3, seed {}", args.seed);
    say!(
        "{:<44} {:>9} {:>9} {:>6}",
        "method",
        "VAF y1 %",
        "VAF y2 %",
        "rules"
    );
    let cell = |v: f64| {
        if v < -1000.0 {
            "diverged".to_string()
        } else {
            format!("{v:.2}")
        }
    };
    for r in &rows {
        say!(
            "{:<44} {:>9} {:>9} {:>6}",
            r.method,
            cell(r.vaf_y1_pct),
            cell(r.vaf_y2_pct),
            r.rules
        );
    }
    say!("VAF = 100(1 - var(y - yhat)/var(y)) over samples k >= s on the 100 training samples.");
    say!(
        "order used: n = {} (paper: 3; Hankel numerical ranks {:?}; one-step prediction uses the observer Markov parameters and does not depend on n)",
        model.order,
        model.rules.iter().map(|r| r.hankel_rank).collect::<Vec<_>>()
    );
    Ok(())
}
