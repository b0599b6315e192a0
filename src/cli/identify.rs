//! `mavid identify DATA.csv --inputs u1,u2 --outputs y1,y2 [...] -o model.json`: identify a
//! fuzzy TS model by FCM + batch fuzzy OKID/ERA, print the chosen order, the Hankel singular
//! values and the training (and, with `--split`/`--validate-on`, held-out) metrics.

use crate::cli::out::say;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use serde_json::json;

use super::data_args::DataArgs;
use super::Global;
use mavid::data::Dataset;
use mavid::ident::initial::InitialState;
use mavid::ident::{
    self, okid::LeastSquares, AntecedentSpec, AntecedentStructure, Clustering, IdentifySettings,
    OutputMetrics, SimulationMode,
};
use mavid::job::{AutoSearch, Identified, Job, Loaded, Search, Source};
use mavid::report::progress::Progress;

/// Flags of `mavid identify`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data file (CSV with a header row; a `t`/`time` column in seconds gives the sample time).
    pub data: PathBuf,
    /// Channels, and for logs (tlog, ULog, DataFlash) the preset, window, gaps and grid
    /// ([`crate::cli::data_args::DataArgs`]; docs/data.md).
    #[command(flatten)]
    pub data_args: Box<DataArgs>,
    /// Number of rules R (FCM clusters c, ≥ 2); 1 is the linear model (`--antecedent linear`).
    /// Default 2, and 1 with `--method fir`.
    #[arg(long)]
    pub rules: Option<usize>,
    /// FCM fuzziness η (> 1).
    #[arg(long, default_value_t = 1.25)]
    pub eta: f64,
    /// FCM tolerance ξ.
    #[arg(long, default_value_t = 1e-3)]
    pub tol: f64,
    /// FCM iteration cap.
    #[arg(long, default_value_t = 300)]
    pub max_iter: usize,
    /// FCM seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of observer Markov parameters s.
    #[arg(long, default_value_t = 1)]
    pub s: usize,
    /// Hankel block rows α.
    #[arg(long, default_value_t = 5)]
    pub alpha: usize,
    /// Hankel block columns β.
    #[arg(long, default_value_t = 5)]
    pub beta: usize,
    /// Model order n (default: largest gap of the Hankel singular values).
    #[arg(long)]
    pub order: Option<usize>,
    /// Antecedent: `joint[:v1,v2,..]`, `per-variable[:a,b/c,d/..]` or `linear`, optionally
    /// followed by `@fcm`, `@gk` or `@pfcm` (the clustering, overriding --clustering).
    /// Default: joint on all outputs. Variables must be inputs or outputs.
    #[arg(long)]
    pub antecedent: Option<String>,
    /// Clustering of the antecedent: `fcm` (Fuzzy C-Means, the paper), `gk`
    /// (Gustafson–Kessel: one ellipsoidal norm per fuzzy set) or `pfcm` (possibilistic FCM:
    /// centres less pulled by points far from every cluster).
    #[arg(long, default_value = "fcm")]
    pub clustering: String,
    /// Cluster raw antecedent values instead of z-scores.
    #[arg(long)]
    pub no_normalise: bool,
    /// Give every rule an affine term: adds the pseudo-input `1` (a constant one) to the
    /// inputs, so each local model is x+ = A x + B u + b, y = C x + D u + d (the usual
    /// Takagi-Sugeno form; the paper's eq. 43 has none).
    #[arg(long)]
    pub affine: bool,
    /// Accept a rank-deficient regressor and take the minimum-norm solution (the paper's Φ†).
    #[arg(long)]
    pub min_norm: bool,
    /// Realize all rules in one common state basis (joint SVD of the rules' Hankel matrices).
    #[arg(long)]
    pub common_basis: bool,
    /// How a linear model's matrices are found: `okid` (OKID/ERA, the paper), a subspace
    /// method `n4sid`, `moesp`, `cva` with --alpha block rows, or `fir`: a regularised impulse
    /// response of alpha + beta taps (order r · (taps − 1); with --order n, n / r + 1 taps; one
    /// rule, no refinement). With several rules it is the linear start of --refine-from-linear.
    #[arg(long, default_value = "okid")]
    pub method: ident::Method,
    /// Methods of the --auto linear candidates (`fir`: impulse responses on the decoupled
    /// axes of a setpoint-tracking log).
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::AutoSettings::default().methods, requires = "auto")]
    pub auto_methods: Vec<ident::Method>,
    /// After ERA, refine every consequent matrix and the initial state by Levenberg-Marquardt
    /// on the free-run (simulation) error of the training data (shared-state simulation).
    #[arg(long)]
    pub refine: bool,
    /// With --refine and several rules: start every rule from the refined linear model instead
    /// of the rules' own ERA models.
    #[arg(long)]
    pub refine_from_linear: bool,
    /// Locally weighted least squares per rule with this dimensionless ridge (e.g. 0.01)
    /// instead of the paper's global least squares.
    #[arg(long, value_name = "RIDGE")]
    pub local_ls: Option<f64>,
    /// Free-run blending: `shared-state` (eq. 5, default) or `parallel-states`.
    #[arg(long, default_value = "shared-state")]
    pub simulation: String,
    /// Identify on the first FRACTION of the samples and report metrics on the rest.
    #[arg(long, conflicts_with = "validate_on")]
    pub split: Option<f64>,
    /// Report held-out metrics on this other data file.
    #[arg(long)]
    pub validate_on: Option<PathBuf>,
    /// Where to write the model JSON.
    #[arg(short = 'o', long)]
    pub output: Option<PathBuf>,
    /// Where to write the HTML report (docs/report.md). Default with `-o M.json`: `M.report.html`
    /// beside the model; without `-o` no report unless this is given.
    #[arg(long, conflicts_with = "no_report")]
    pub report: Option<PathBuf>,
    /// Do not write the HTML report.
    #[arg(long)]
    pub no_report: bool,
    /// Choose the structure automatically by time-blocked cross-validation of the free run on
    /// the training data (docs/identification.md); prints the table of what was tried.
    #[arg(long)]
    pub auto: bool,
    /// Folds of the --auto cross-validation: the last --auto-holdout of the training data in
    /// this many contiguous blocks, each scored by models fitted on the data before it.
    #[arg(long, default_value_t = 3, requires = "auto")]
    pub auto_folds: usize,
    /// Fraction of the training data the --auto folds score (at its end).
    #[arg(long, default_value_t = 0.45, requires = "auto")]
    pub auto_holdout: f64,
    /// How --auto picks the winner: `best` (the lowest mean fold error; a fuzzy model only
    /// where it beats the best linear one by more than one standard error of the paired fold
    /// differences), `one-se` (the fewest parameters within one standard error of the best),
    /// or the information criteria `aic` / `bic` of the free run's in-sample fit (for
    /// comparison: they generalised worse, docs/identification.md).
    #[arg(long, default_value = "best", requires = "auto")]
    pub auto_choice: ident::auto::Choice,
    /// Where --auto starts each fold's free run: `model` (run on from the training start
    /// through the fold; no state is fitted on the scored samples), `estimate` (least squares
    /// on the fold's first samples, scored from sample s on, as the reported figures) or
    /// `zero` (at rest at the fold's start, scored from sample s on).
    #[arg(long, default_value = "model", requires = "auto")]
    pub auto_x0: InitialState,
    /// Signal structures --auto tries: `plain` (setpoints to attitudes), `error` (setpoints to
    /// tracking errors), `increments` (setpoint increments to tracking errors: unity DC gain);
    /// the tracking ones only where every output has its setpoint among the inputs.
    #[arg(long, value_delimiter = ',', default_values_t = ident::tracking::Signals::ALL.to_vec(), requires = "auto")]
    pub auto_signals: Vec<ident::tracking::Signals>,
    /// Keep the identified model on every output even where the trivial model (its setpoint,
    /// delayed) does as well on the --auto folds.
    #[arg(long, requires = "auto")]
    pub no_trivial_fallback: bool,
    /// Do not try linear models decoupled by axis (each output from its own setpoint alone),
    /// which --auto tries where there are two or more outputs and every one has its setpoint
    /// among the inputs.
    #[arg(long, requires = "auto")]
    pub no_auto_decoupled: bool,
    /// Rule counts tried by --auto (1 = linear).
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::AutoSettings::default().rules)]
    pub auto_rules: Vec<usize>,
    /// Observer horizons s tried by --auto.
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::AutoSettings::default().s)]
    pub auto_s: Vec<usize>,
    /// Hankel sizes alpha = beta tried by --auto.
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::AutoSettings::default().hankel)]
    pub auto_hankel: Vec<usize>,
    /// Orders tried by --auto.
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::AutoSettings::default().orders)]
    pub auto_orders: Vec<usize>,
    /// FCM fuzziness values eta tried by --auto for 2 or more rules (replaces --eta there).
    #[arg(long, value_delimiter = ',', default_values_t = ident::auto::DEFAULT_FUZZINESS.to_vec())]
    pub auto_eta: Vec<f64>,
    /// More antecedents tried by --auto for rule counts >= 2, beside --antecedent (repeat the
    /// flag; same syntax as --antecedent, e.g. `--auto-antecedent joint:y2`). The table's
    /// `antecedent` index counts --antecedent as 0.
    #[arg(long)]
    pub auto_antecedent: Vec<String>,
    /// Score the --auto candidates on this separate data set (a second experiment; same
    /// channels) instead of the last 25 % of the training data; every candidate is then
    /// identified on all the training data. Use it when the training input is periodic: the
    /// hold-out then repeats input the model was fitted on and cannot show overfitting.
    #[arg(long, requires = "auto")]
    pub auto_select: Option<PathBuf>,
    /// With --auto: run the search with linear and with affine consequents (as --affine) and
    /// keep the better on the hold-out (or the --auto-select data); twice the time.
    #[arg(long, requires = "auto", conflicts_with = "affine")]
    pub auto_affine: bool,
    /// Initial state of every free run reported on the training and held-out data:
    /// `estimate` (least squares on the first samples, as MATLAB's `compare`), `zero`, or
    /// `model` (the state estimated on the training data, for data that starts where it did).
    #[arg(long, default_value = "estimate")]
    pub x0: InitialState,
    /// Print JSON (stable keys, docs/identification.md) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Parse a clustering name (`fcm`, `gk` or `pfcm`).
pub fn parse_clustering(text: &str) -> anyhow::Result<Clustering> {
    match text.trim() {
        "fcm" => Ok(Clustering::Fcm),
        "gk" => Ok(Clustering::Gk),
        "pfcm" => Ok(Clustering::Pfcm),
        other => bail!("unknown clustering `{other}`: use fcm, gk or pfcm"),
    }
}

/// Parse `--antecedent` (`structure[:vars][@clustering]`); `clustering` applies when the text
/// names none.
pub fn parse_antecedent(
    text: Option<&str>,
    normalise: bool,
    clustering: Clustering,
) -> anyhow::Result<AntecedentSpec> {
    let Some(text) = text else {
        return Ok(AntecedentSpec {
            normalise,
            clustering,
            ..AntecedentSpec::default()
        });
    };
    let (text, clustering) = match text.rsplit_once('@') {
        Some((t, c)) => (t, parse_clustering(c)?),
        None => (text, clustering),
    };
    let (kind, vars) = match text.split_once(':') {
        Some((k, v)) => (k.trim(), Some(v)),
        None => (text.trim(), None),
    };
    let structure = match kind {
        "joint" => AntecedentStructure::Joint,
        "per-variable" => AntecedentStructure::PerVariable,
        "linear" => AntecedentStructure::Linear,
        other => bail!("unknown antecedent structure `{other}`: use joint, per-variable or linear"),
    };
    let groups: Vec<Vec<String>> = match vars {
        None => Vec::new(),
        Some(v) => v
            .split(['/', ';'])
            .map(|g| {
                g.split(',')
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .collect()
            })
            .collect(),
    };
    if groups.iter().any(|g: &Vec<String>| g.is_empty()) {
        bail!("empty antecedent group in `{text}`");
    }
    if structure == AntecedentStructure::Joint && groups.len() > 1 {
        bail!(
            "a joint antecedent takes one list of variables (`joint:y1,y2`), got {} groups",
            groups.len()
        );
    }
    Ok(AntecedentSpec {
        structure,
        groups,
        normalise,
        clustering,
    })
}

/// Turn the flags into validated settings.
pub fn settings_from(a: &Args) -> anyhow::Result<IdentifySettings> {
    let mut ante = parse_antecedent(
        a.antecedent.as_deref(),
        !a.no_normalise,
        parse_clustering(&a.clustering)?,
    )?;
    if ante.structure == AntecedentStructure::PerVariable && ante.groups.is_empty() {
        ante.groups = a
            .data_args
            .outputs
            .iter()
            .map(|o| vec![o.clone()])
            .collect();
    }
    let simulation = match a.simulation.as_str() {
        "shared-state" => SimulationMode::SharedState,
        "parallel-states" => SimulationMode::ParallelStates,
        other => bail!("unknown --simulation `{other}`: use shared-state or parallel-states"),
    };
    // An impulse response is linear: one rule unless asked otherwise (and then refused).
    let rules = a
        .rules
        .unwrap_or(if a.method == ident::Method::Fir { 1 } else { 2 });
    // One rule is the linear model: `--rules 1` alone means `--antecedent linear`.
    if rules == 1 && a.antecedent.is_none() {
        ante.structure = AntecedentStructure::Linear;
    }
    if rules < 2 && ante.structure != AntecedentStructure::Linear {
        bail!(ident::IdentError::InvalidClusters(rules));
    }
    let s = IdentifySettings {
        rules,
        fuzziness: a.eta,
        tolerance: a.tol,
        max_iterations: a.max_iter,
        seed: a.seed,
        s: a.s,
        alpha: a.alpha,
        beta: a.beta,
        order: a.order,
        antecedent: ante,
        simulation,
        // With --affine the constant input repeats at every lag of the OKID regressor, so the
        // regressor is rank-deficient by construction (for one rule): take the minimum norm.
        least_squares: if a.min_norm || a.affine {
            LeastSquares::MinimumNorm
        } else {
            LeastSquares::Strict
        },
        common_basis: a.common_basis,
        refine: a.refine.then(|| ident::refine::RefineSettings {
            start: if a.refine_from_linear {
                ident::refine::RefineStart::Linear
            } else {
                ident::refine::RefineStart::Rules
            },
            ..Default::default()
        }),
        local_ridge: a.local_ls,
        method: a.method,
    };
    s.validate()?;
    Ok(s)
}

fn metrics_json(m: &[OutputMetrics]) -> serde_json::Value {
    serde_json::to_value(m).unwrap_or(serde_json::Value::Null)
}

/// Print metrics as a small table.
pub fn print_metrics(
    title: &str,
    one: &[OutputMetrics],
    free: &[OutputMetrics],
    free_err: Option<&str>,
) {
    say!("{title}");
    say!(
        "  {:<16} {:>10} {:>10} {:>10} {:>10} {:>12}",
        "output",
        "VAF1 %",
        "fit1 %",
        "VAFsim %",
        "fitsim %",
        "RMSEsim"
    );
    for (i, o) in one.iter().enumerate() {
        match free.get(i) {
            Some(f) => say!(
                "  {:<16} {:>10.2} {:>10.2} {:>10.2} {:>10.2} {:>12.4e}",
                o.name,
                o.vaf_pct,
                o.fit_pct,
                f.vaf_pct,
                f.fit_pct,
                f.rmse
            ),
            None => say!(
                "  {:<16} {:>10.2} {:>10.2} {:>10} {:>10} {:>12}",
                o.name,
                o.vaf_pct,
                o.fit_pct,
                "-",
                "-",
                "-"
            ),
        }
    }
    if let Some(e) = free_err {
        say!("  free-run: {e}");
    }
    for n in free.iter().filter_map(|f| f.offset_note("free run")) {
        say!("  note: {n}");
    }
    say!("  (1 = one-step prediction, eq. 19; sim = free-run simulation from the inputs, eq. 5)");
}

/// The baselines table (docs/identification.md, "Baselines"): per output the model's free
/// run, then each baseline on the same data and samples; the warnings go to stderr.
pub fn print_baselines(b: &mavid::job::Baselines) {
    say!(
        "baselines on {} (metrics from sample {}; trivial delay and mean from {}):",
        b.data.phrase(),
        b.first_sample,
        match b.delay_chosen_on.as_str() {
            "training" => "the training data",
            other => other,
        }
    );
    say!(
        "  {:<16} {:<8} {:>10} {:>10} {:>12}  {}",
        "output",
        "baseline",
        "VAFsim %",
        "fitsim %",
        "RMSEsim",
        "delay / input / structure"
    );
    let mut outputs: Vec<&str> = Vec::new();
    for r in &b.rows {
        if !outputs.contains(&r.output.as_str()) {
            outputs.push(&r.output);
        }
    }
    for o in outputs {
        match b.model.iter().find(|m| m.name == o) {
            Some(m) => say!(
                "  {:<16} {:<8} {:>10.2} {:>10.2} {:>12.4e}",
                o,
                "model",
                m.vaf_pct,
                m.fit_pct,
                m.rmse
            ),
            None => say!(
                "  {:<16} {:<8} {:>10} {:>10} {:>12}  (free run gave no figures)",
                o,
                "model",
                "-",
                "-",
                "-"
            ),
        }
        for r in b.rows.iter().filter(|r| r.output == o) {
            let what = match r.baseline {
                mavid::job::baseline::Baseline::Trivial => format!(
                    "{} {}",
                    r.delay_text(),
                    r.input.as_deref().unwrap_or_default()
                ),
                _ => r.structure.clone().unwrap_or_default(),
            };
            let line = format!(
                "  {:<16} {:<8} {:>10.2} {:>10.2} {:>12.4e}  {}",
                "",
                r.baseline.as_str(),
                r.metrics.vaf_pct,
                r.metrics.fit_pct,
                r.metrics.rmse,
                what
            );
            say!("{}", line.trim_end());
        }
    }
    for n in &b.notes {
        say!("  note: {n}");
    }
    for w in &b.warnings {
        eprintln!("warning: {w}");
    }
}

/// Peak resident set size of this process (VmHWM from /proc/self/status), Linux only.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The `--auto` search the flags describe around the base `settings`.
fn auto_search(
    args: &Args,
    settings: &IdentifySettings,
    source: &Source,
    inputs: &[String],
    outputs: &[String],
) -> anyhow::Result<AutoSearch> {
    let mut antecedents = Vec::new();
    if !args.auto_antecedent.is_empty() {
        antecedents.push(settings.antecedent.clone());
        for a in &args.auto_antecedent {
            antecedents.push(parse_antecedent(
                Some(a),
                !args.no_normalise,
                parse_clustering(&args.clustering)?,
            )?);
        }
    }
    let select = match &args.auto_select {
        Some(p) => Some(
            Source {
                path: p.clone(),
                ..source.clone()
            }
            .load_channels(inputs, outputs)
            .with_context(|| format!("loading the --auto-select data {}", p.display()))?,
        ),
        None => None,
    };
    Ok(AutoSearch {
        settings: ident::auto::AutoSettings {
            rules: args.auto_rules.clone(),
            s: args.auto_s.clone(),
            hankel: args.auto_hankel.clone(),
            orders: args.auto_orders.clone(),
            fuzziness: args.auto_eta.clone(),
            antecedents,
            folds: args.auto_folds,
            methods: args.auto_methods.clone(),
            holdout: args.auto_holdout,
            choice: args.auto_choice,
            x0: args.auto_x0,
            signals: args.auto_signals.clone(),
            trivial_fallback: !args.no_trivial_fallback,
            decoupled: !args.no_auto_decoupled,
            base: settings.clone(),
            ..Default::default()
        },
        select,
        affine: args.auto_affine,
    })
}

/// Training data and held-out data (`--split` or `--validate-on`).
fn split_or_load_held_out(
    args: &Args,
    source: &Source,
    loaded: Loaded,
) -> anyhow::Result<(Dataset, Option<Dataset>)> {
    Ok(match (args.split, &args.validate_on) {
        (Some(f), _) => {
            let (a, b) = ident::split_dataset(&loaded.dataset, f)?;
            (a, Some(b))
        }
        (None, Some(p)) => {
            let held = Source {
                path: p.clone(),
                ..source.clone()
            }
            .load_channels(&loaded.inputs, &loaded.outputs)
            .with_context(|| format!("loading {}", p.display()))?;
            (loaded.dataset, Some(held))
        }
        (None, None) => (loaded.dataset, None),
    })
}

/// Run `mavid identify`.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let settings = settings_from(&args)?;
    let source = Source::new(&args.data, args.data_args.options());
    let loaded = source
        .load()
        .with_context(|| format!("loading {}", args.data.display()))?;
    for note in &loaded.notes {
        tracing::info!("{note}");
    }
    let mut inputs = loaded.inputs.clone();
    if args.affine && !inputs.iter().any(|i| i == ident::AFFINE_INPUT) {
        inputs.push(ident::AFFINE_INPUT.to_string());
    }
    let outputs = loaded.outputs.clone();
    let reader_warnings = loaded.warnings.clone();
    let (train, held) = split_or_load_held_out(&args, &source, loaded)?;
    let t_load = t0.elapsed().as_secs_f64();
    let search = if args.auto {
        Search::Auto(Box::new(auto_search(
            &args, &settings, &source, &inputs, &outputs,
        )?))
    } else {
        Search::Fixed(settings)
    };
    let job = Job {
        inputs,
        outputs,
        search,
        x0: args.x0,
    };
    let bar = if args.auto {
        Progress::bar(0, "--auto", global.quiet || args.json)
    } else {
        Progress::hidden()
    };
    let sink = |p: ident::auto::ProgressState| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        if let Some(b) = p.best_pct {
            bar.set_message(format!("best {b:.2} %"));
        }
    };
    let result = job.run_with(&train, held.as_ref(), &ident::auto::Progress::to(&sink));
    bar.clear();
    let result = result?;
    let t_ident = t0.elapsed().as_secs_f64() - t_load;
    if let (Some(p), false) = (result.holdout_input_period, args.json) {
        eprintln!(
            "warning: the input repeats with a period of {p} samples over the --auto \
             hold-out, so the hold-out only replays input the candidates were fitted \
             on and cannot show overfitting; check the model on other data \
             (--validate-on) or score the candidates on it (--auto-select)"
        );
    }
    if !args.json {
        for w in &result.data_warnings {
            eprintln!("warning: {w}");
        }
    }
    if let Some(path) = &args.output {
        std::fs::write(path, result.model.to_json()?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let report_file = report_path(&args);
    if let Some(html) = &report_file {
        write_identify_report(&result, &train, held.as_ref(), &args, html)?;
    }
    if args.json {
        let mut out = identify_json(&args, &result, report_file.as_deref(), (t_load, t_ident));
        out["reader_warnings"] = json!(reader_warnings);
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    print_identified(&args, &result, report_file.as_deref());
    Ok(())
}

/// The `--json` document of `mavid identify` (keys in docs/identification.md).
fn identify_json(
    args: &Args,
    result: &Identified,
    report_file: Option<&Path>,
    (t_load, t_ident): (f64, f64),
) -> serde_json::Value {
    let model = &result.model;
    let trials = result.trials.as_ref();
    json!({
        "model_file": args.output.as_ref().map(|p| p.display().to_string()),
        "report_file": report_file.map(|p| p.display().to_string()),
        "samples": model.training.samples,
        "rules": model.rules.len(),
        "order": model.order,
        "order_auto": model.order_auto,
        "hankel_singular_values": model.rules.iter().map(|r| r.hankel_singular_values.clone()).collect::<Vec<_>>(),
        "hankel_ranks": model.rules.iter().map(|r| r.hankel_rank).collect::<Vec<_>>(),
        "fcm_iterations": model.training.fcm_iterations,
        "refinement": model.training.refinement,
        "rcond": model.training.rcond,
        "x0": result.training.x0.as_str(),
        "training": {
            "one_step": metrics_json(&result.training.validation.one_step),
            "free_run": metrics_json(&result.training.validation.free_run),
        },
        "held_out": result.held_out.as_ref().map(|h| json!({
            "samples": h.samples,
            "one_step": metrics_json(&h.validation.one_step),
            "free_run": metrics_json(&h.validation.free_run),
            "free_run_error": h.validation.free_run_error,
        })),
        "seconds": { "load": t_load, "identify": t_ident },
        "peak_rss_bytes": peak_rss_bytes(),
        "spectral_radius": model.rules.iter().map(|r| r.state_space.spectral_radius()).collect::<Vec<_>>(),
        "blended_stability": model.training.blended,
        "stability": ident::stability::summary(model),
        "auto_trials": trials,
        "auto_selected_on": trials.map(|_| match &args.auto_select {
            Some(p) => p.display().to_string(),
            None => "holdout".to_string(),
        }),
        "auto_holdout_input_period": result.holdout_input_period,
        "trivial_outputs": result.trivial_outputs().into_iter().map(|(o, i, d)| json!({
            "reason": if result.trivial_by_constant_setpoint(&o) { "constant_setpoint" } else { "folds" },
            "output": o, "setpoint": i, "delay_samples": d,
        })).collect::<Vec<_>>(),
        "baselines": result.baselines.to_json(),
        "data_warnings": result.data_warnings,
    })
}

/// The text summary of `mavid identify`.
fn print_identified(args: &Args, result: &Identified, report_file: Option<&Path>) {
    let model = &result.model;
    let settings = &model.settings;
    say!(
        "identified {} rule(s), order n = {} ({}), from {} samples of {} (s = {}, alpha = {}, beta = {}, seed {})",
        model.rules.len(),
        model.order,
        if result.trials.is_some() { "chosen by --auto" } else if model.order_auto { "largest Hankel singular-value gap" } else { "given" },
        model.training.samples,
        args.data.display(),
        settings.s,
        settings.alpha,
        settings.beta,
        settings.seed
    );
    print_structure(model);
    if let Some(t) = &result.trials {
        print_trials(t);
    }
    for (o, i, d) in result.trivial_outputs() {
        // Scored structures that beat the trivial model on this output.
        let beaten = match (
            &result.trials,
            result.model.outputs.iter().position(|c| c.name == o),
        ) {
            (Some(t), Some(j)) => t
                .iter()
                .filter(|t| t.holdout_error_pct.is_some() && !t.trivial_outputs.contains(&j))
                .count(),
            _ => 0,
        };
        let why = if result.trivial_by_constant_setpoint(&o) {
            format!(
                "its setpoint {i} does not vary where the selection folds are fitted, so how it \
                 follows it cannot be identified (see the warning above)"
            )
        } else if beaten == 0 {
            "no identified structure beats the trivial model on the selection folds".to_string()
        } else {
            format!(
                "the chosen structure does not beat the trivial model on the selection folds \
                 ({beaten} other structure(s) do there, but deliver a higher mean error over all \
                 outputs)"
            )
        };
        say!("  {o}: {why}; the model is {o} = {i} delayed {d} sample(s) there");
    }
    let x0 = format!("free runs from x0 = {}", result.training.x0.as_str());
    print_metrics(
        &format!("training data ({x0}):"),
        &result.training.validation.one_step,
        &result.training.validation.free_run,
        None,
    );
    if let Some(h) = &result.held_out {
        print_metrics(
            &format!("held-out data ({} samples, {x0}):", h.samples),
            &h.validation.one_step,
            &h.validation.free_run,
            h.validation.free_run_error.as_deref(),
        );
    }
    print_baselines(&result.baselines);
    if let Some(p) = &args.output {
        say!("model written to {}", p.display());
    }
    if let Some(p) = report_file {
        say!("report written to {}", p.display());
    }
}

/// Hankel singular values, clustering, refinement and stability of `model`.
fn print_structure(model: &ident::FuzzyModel) {
    for (i, r) in model.rules.iter().enumerate() {
        let sv: Vec<String> = r
            .hankel_singular_values
            .iter()
            .take(12)
            .map(|v| format!("{v:.4e}"))
            .collect();
        let more = if r.hankel_singular_values.len() > 12 {
            " ..."
        } else {
            ""
        };
        say!("  rule {i}: Hankel singular values {}{more}", sv.join(" "));
    }
    say!(
        "  {} iterations {:?}, normal-matrix rcond {:.2e}",
        match model.antecedent.clustering {
            Clustering::Fcm => "FCM",
            Clustering::Gk => "Gustafson-Kessel (after FCM)",
            Clustering::Pfcm => "PFCM (after FCM)",
        },
        model.training.fcm_iterations,
        model.training.rcond
    );
    if let Some(r) = &model.training.refinement {
        say!(
            "  output-error refinement: {} parameters, {} iterations, training sum(1 - VAF) {:.4} -> {:.4} ({})",
            r.parameters, r.iterations, r.initial_cost, r.final_cost, r.stopped
        );
    }
    let radii: Vec<String> = model
        .rules
        .iter()
        .map(|r| ident::stability::format_radius(r.state_space.spectral_radius()))
        .collect();
    say!(
        "  spectral radius of A per rule: {} (>= 1: that local model is unstable)",
        radii.join(" ")
    );
    if let Some(b) = &model.training.blended {
        say!(
            "  blended model: largest spectral radius of sum(gamma_i A_i) on the training data {:.4} (sample {}); {}",
            b.max_spectral_radius_on_data,
            b.at_sample,
            match &b.lyapunov_candidate {
                Some(c) => format!("common Lyapunov function found ({c}): stable for any activations"),
                None => "no common Lyapunov function found (not a proof of instability)".into(),
            }
        );
    }
    say!(
        "  stability: {}",
        ident::stability::summary(model).description
    );
}

/// The best ten structures `--auto` tried.
fn print_trials(t: &[ident::auto::Trial]) {
    say!("  --auto tried {} structures (mean free-run relative error % over the time-blocked folds), best first:", t.len());
    if t.iter().any(|x| x.delivered_error_pct.is_some()) {
        say!("    (\"as delivered\": with the trivial model's errors on the outputs where the structure does not beat it; ranked by it)");
    }
    for tr in t.iter().take(10) {
        say!(
            "    {:<72} {}",
            tr.describe(),
            tr.holdout_error_pct.map_or_else(
                || format!("failed: {}", tr.error.clone().unwrap_or_default()),
                |e| match tr.delivered_error_pct {
                    Some(d) => format!("{e:.2} (as delivered {d:.2})"),
                    None => format!("{e:.2}"),
                }
            )
        );
        if let Some(why) = &tr.passed_over {
            say!("      passed over: its model on all the training data leaves its range ({why})");
        }
    }
    let failed = t.iter().filter(|x| x.holdout_error_pct.is_none()).count();
    if failed > 0 {
        say!("    ({failed} structures failed, e.g. order above the Hankel rank or a diverging simulation)");
    }
    if let (Some(w), Some(st)) = (
        t.iter().find(|x| x.selection.is_some()),
        mavid::job::report::selection_statement(t),
    ) {
        say!("  delivered: {} — {st}", w.describe());
    }
}

/// The report file of this run: `--report`, else `<model stem>.report.html` beside `-o`, else none.
fn report_path(args: &Args) -> Option<PathBuf> {
    if args.no_report {
        return None;
    }
    if let Some(p) = &args.report {
        return Some(p.clone());
    }
    let model = args.output.as_ref()?;
    let stem = model.file_stem()?.to_string_lossy().into_owned();
    Some(model.with_file_name(format!("{stem}.report.html")))
}

/// Write the HTML report of a freshly identified model: training data, and held-out data when
/// there is some.
fn write_identify_report(
    result: &Identified,
    train: &Dataset,
    held: Option<&Dataset>,
    args: &Args,
    html: &Path,
) -> anyhow::Result<()> {
    let (model, baselines) = (&result.model, &result.baselines);
    use mavid::report::{
        utc_timestamp_now, DatasetRole, ReportContext, ReportDataset, ReportOptions,
    };
    let mut datasets = vec![ReportDataset {
        name: "training",
        role: DatasetRole::Training,
        data: train,
        validation: Some(&result.training.validation),
    }];
    if let Some(h) = held {
        datasets.push(ReportDataset {
            name: "held-out",
            role: DatasetRole::HeldOut,
            data: h,
            validation: result.held_out.as_ref().map(|e| &e.validation),
        });
    }
    let ctx = ReportContext {
        model_path: args.output.as_ref().map(|p| p.display().to_string()),
        generated_at: Some(utc_timestamp_now()),
        notes: mavid::job::report::warning_notes(&result.data_warnings),
        x0: args.x0,
        selection: result.trials.as_deref().map(|t| {
            let on = match &args.auto_select {
                Some(p) => format!("the selection data {}", p.display()),
                None => mavid::job::report::folds_description(
                    args.auto_folds,
                    args.auto_holdout,
                    "training data",
                ),
            };
            mavid::job::report::selection_summary(t, &on)
        }),
        ..Default::default()
    };
    let options = ReportOptions {
        html_path: html.to_path_buf(),
        svg_dir: None,
    };
    let dataset = if held.is_some() {
        "held-out"
    } else {
        "training"
    };
    mavid::job::report::write_report(model, &datasets, baselines, dataset, &ctx, &options)
        .with_context(|| format!("writing the report {}", html.display()))?;
    Ok(())
}
