//! The data flags every command that reads a dataset or a log shares.

use mavid::data::log::Format;
use mavid::data::open::{GapPolicy, OpenOptions, Window};

/// Channel selection, windowing and resampling flags: the one set of data flags of
/// `mavid import`, `identify`, `validate` and `report`, mapped to [`OpenOptions`] in one place.
#[derive(Debug, Clone, clap::Args)]
pub struct DataArgs {
    /// Log channel preset: `attitude` (reference → attitude for roll, pitch, yaw) or `sysid`
    /// (ArduPilot SYSTEMID mode: injected chirp SIDD.Targ → the excited axis); --inputs and
    /// --outputs are added after the preset's channels.
    #[arg(long)]
    pub preset: Option<String>,
    /// Input channels u, comma-separated: columns of a dataset CSV, or `TOPIC.FIELD` of a log
    /// (setpoints; carried by zero-order hold).
    #[arg(long, value_delimiter = ',')]
    pub inputs: Vec<String>,
    /// Output channels y, comma-separated: columns of a dataset CSV, or `TOPIC.FIELD` of a log
    /// (measurements; linearly interpolated).
    #[arg(long, value_delimiter = ',')]
    pub outputs: Vec<String>,
    /// Rate of the uniform grid, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Part of the log to keep: `flight` (default: the armed and airborne stretch, trimmed to
    /// the inputs' activity; the whole log when it has no arming or landing signal), `all`,
    /// `mode:NAME` (longest stretch flown in that mode) or `FROM..TO` (seconds after the
    /// log's first message; `30..` and `..90` leave an end open).
    #[arg(long, value_parser = parse_window, conflicts_with_all = ["from", "to", "mode"])]
    pub window: Option<Window>,
    /// Window start, seconds after the first message of the log (the same as --window FROM..).
    #[arg(long, conflicts_with = "mode")]
    pub from: Option<f64>,
    /// Window end, seconds after the first message of the log (the same as --window ..TO).
    #[arg(long, conflicts_with = "mode")]
    pub to: Option<f64>,
    /// Keep only the longest stretch flown in this flight mode, e.g. STABILIZE, OFFBOARD (the
    /// same as --window mode:NAME).
    #[arg(long)]
    pub mode: Option<String>,
    /// Longest allowed stretch without a sample in a selected channel, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub max_gap: f64,
    /// What to do with longer gaps: `refuse` (error) or `longest` (keep the longest clean stretch).
    #[arg(long, default_value = "refuse", value_parser = parse_gaps)]
    pub gaps: GapPolicy,
    /// Do not unwrap yaw-like angles.
    #[arg(long)]
    pub no_unwrap: bool,
    /// Force the log format: tlog, ulog, dataflash, csv.
    #[arg(long, value_parser = crate::cli::inspect::parse_format)]
    pub format: Option<Format>,
    /// CSV input: name of the time column (seconds).
    #[arg(long)]
    pub time_column: Option<String>,
    /// CSV without a time column (`t`/`time`): the fixed sample time, seconds.
    #[arg(long)]
    pub sample_time: Option<f64>,
    /// The same as `--gaps longest` (kept for scripts that use it).
    #[arg(long, hide = true)]
    pub longest_clean_stretch: bool,
}

fn parse_window(s: &str) -> Result<Window, String> {
    s.parse()
}

fn parse_gaps(s: &str) -> Result<GapPolicy, String> {
    match s {
        "refuse" => Ok(GapPolicy::Refuse),
        "longest" | "split" => Ok(GapPolicy::Longest),
        other => Err(format!("unknown gap policy `{other}` (refuse, longest)")),
    }
}

impl DataArgs {
    /// The window: `--window`, else `--from`/`--to` (a span) or `--mode`, else `flight`.
    pub fn window(&self) -> Window {
        if let Some(w) = &self.window {
            return w.clone();
        }
        if let Some(m) = &self.mode {
            return Window::Mode(m.clone());
        }
        if self.from.is_some() || self.to.is_some() {
            return Window::Span {
                from: self.from,
                to: self.to,
            };
        }
        Window::Flight
    }

    /// The validated [`OpenOptions`].
    pub fn options(&self) -> OpenOptions {
        OpenOptions {
            format: self.format,
            preset: self.preset.clone(),
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            rate: self.rate,
            window: self.window(),
            max_gap: self.max_gap,
            gaps: if self.longest_clean_stretch {
                GapPolicy::Longest
            } else {
                self.gaps
            },
            unwrap_yaw: !self.no_unwrap,
            csv_time_column: self.time_column.clone(),
            csv_sample_time: self.sample_time,
            ..OpenOptions::default()
        }
    }
}
