//! `run.json`: [`RunRecord`] is exactly what the file holds (the keys are documented in
//! docs/fly.md, "The run folder").
//!
//! The file is written twice: when the vehicle is found ([`RunRecord::in_progress`]: the
//! [`RunHeader`] and `"outcome": "in_progress"`, so a killed run still says what it was), and at
//! the end ([`RunRecord::finished`]: the header, the outcome and the [`RunEnd`]). Both are this
//! one type serialised with serde; the header's and the end's fields sit at the top level of
//! the file.

use std::io;
use std::path::Path;

use mavid_excitation::plan::RawPlan;
use serde::{Serialize, Serializer};

use super::budget::{LinkBudget, RadioRecord};
use super::clock::ClockAlignment;
use super::recorder::{self, CommandRecord, Recording};
use super::run::{FlightOptions, Outcome, Transition};
use super::safety::AbortReason;
use super::schedule::Trim;
use crate::data::Dataset;
use crate::link::{LinkStats, StreamStats, VehicleStatus};

/// `schema_version` of the run.json this module writes.
pub const SCHEMA_VERSION: u32 = 1;

/// The whole of `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRecord {
    /// What is known once the vehicle is found (top-level keys `schema_version` … `extra`).
    #[serde(flatten)]
    pub header: RunHeader,
    /// `outcome`: `in_progress` until the end is written.
    pub outcome: RunOutcome,
    /// What is known at the end (top-level keys `ended_utc` … `tlog`); `None` (no keys at all)
    /// in the file written during the flight.
    #[serde(flatten)]
    pub end: Option<RunEnd>,
}

/// `outcome`: how the flight ended, or that it has not ended yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunOutcome {
    /// Written when the vehicle is found; left so if mavid was killed.
    InProgress,
    /// [`Outcome::Completed`].
    Completed,
    /// [`Outcome::Aborted`].
    Aborted,
    /// [`Outcome::Refused`].
    Refused,
}

impl RunOutcome {
    /// The snake_case name written in `run.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            RunOutcome::InProgress => "in_progress",
            RunOutcome::Completed => "completed",
            RunOutcome::Aborted => "aborted",
            RunOutcome::Refused => "refused",
        }
    }
}

impl From<&Outcome> for RunOutcome {
    fn from(o: &Outcome) -> RunOutcome {
        match o {
            Outcome::Completed => RunOutcome::Completed,
            Outcome::Aborted => RunOutcome::Aborted,
            Outcome::Refused => RunOutcome::Refused,
        }
    }
}

/// The part of `run.json` known once the vehicle is found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunHeader {
    /// `schema_version`: [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `mavid_version`: this crate's version.
    pub mavid_version: String,
    /// `started_utc`: ISO 8601 UTC time the flight started.
    pub started_utc: String,
    /// `connection`: the connection's description (`udpin:...`, the bundled simulator).
    pub connection: String,
    /// `plan`.
    pub plan: PlanRecord,
    /// `gcs`: mavid's own ids.
    pub gcs: GcsRecord,
    /// `vehicle`: the vehicle as first heard (null if none was).
    pub vehicle: Option<VehicleRecord>,
    /// `options`: the flight's settings besides the plan.
    pub options: OptionsRecord,
    /// `extra`: anything else the caller recorded (the bundled simulator's settings), or null.
    pub extra: serde_json::Value,
}

/// `plan`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanRecord {
    /// `name`.
    pub name: String,
    /// `file`: where it was read from (null if not from a file).
    pub file: Option<String>,
    /// `seed`: the seed of every random signal.
    pub seed: u64,
    /// `definition`: the plan as parsed.
    pub definition: RawPlan,
}

/// `gcs`: the ids mavid sends with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct GcsRecord {
    /// `system_id` (255).
    pub system_id: u8,
    /// `component_id` (190).
    pub component_id: u8,
}

/// `vehicle`: the target as first heard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct VehicleRecord {
    /// `system_id`.
    pub system_id: u8,
    /// `component_id`.
    pub component_id: u8,
    /// `autopilot`: the MAV_AUTOPILOT name (`MAV_AUTOPILOT_ARDUPILOTMEGA`).
    pub autopilot: String,
    /// `mav_type`: the MAV_TYPE name (`MAV_TYPE_QUADROTOR`).
    pub mav_type: String,
    /// `mode_at_start`: the mode's name.
    pub mode_at_start: String,
    /// `armed_at_start`.
    pub armed_at_start: bool,
}

impl From<&VehicleStatus> for VehicleRecord {
    fn from(v: &VehicleStatus) -> VehicleRecord {
        VehicleRecord {
            system_id: v.system_id,
            component_id: v.component_id,
            autopilot: format!("{:?}", v.autopilot),
            mav_type: format!("{:?}", v.mav_type),
            mode_at_start: v.mode.clone(),
            armed_at_start: v.armed,
        }
    }
}

/// `options`: the flight's settings besides the plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OptionsRecord {
    /// `set_mode`: `--set-mode`.
    pub set_mode: bool,
    /// `arm`: `--arm`.
    pub arm: bool,
    /// `time_scale`: configured vehicle s per ground s.
    pub time_scale: f64,
    /// `trim_capture_s`: vehicle s.
    pub trim_capture_s: f64,
    /// `hand_back_s`: vehicle s.
    pub hand_back_s: f64,
    /// `telemetry_rate_hz`: the ATTITUDE rate requested, Hz of vehicle time.
    pub telemetry_rate_hz: f64,
    /// `attitude_target_rate_hz`: the ATTITUDE_TARGET rate requested (0: turned off).
    pub attitude_target_rate_hz: f64,
    /// `link_check_s`: how long the link was measured before arming, vehicle s (0: not).
    pub link_check_s: f64,
    /// `ignore_link_budget`: `--ignore-link-budget`.
    pub ignore_link_budget: bool,
}

impl RunHeader {
    /// The header of a flight with `opts` started at `started_us` (µs since the UNIX epoch)
    /// against `vehicle` (as first heard).
    pub fn new(opts: &FlightOptions, vehicle: Option<&VehicleStatus>, started_us: u64) -> Self {
        let plan = &opts.plan;
        RunHeader {
            schema_version: SCHEMA_VERSION,
            mavid_version: env!("CARGO_PKG_VERSION").to_string(),
            started_utc: recorder::utc_iso(started_us),
            connection: opts.connection.clone(),
            plan: PlanRecord {
                name: plan.name().to_string(),
                file: opts.plan_file.as_ref().map(|p| p.display().to_string()),
                seed: plan.raw.seed,
                definition: plan.raw.clone(),
            },
            gcs: GcsRecord {
                system_id: 255,
                component_id: 190,
            },
            vehicle: vehicle.map(VehicleRecord::from),
            options: OptionsRecord {
                set_mode: opts.set_mode,
                arm: opts.arm,
                time_scale: opts.time_scale,
                trim_capture_s: opts.trim_capture_s,
                hand_back_s: opts.hand_back_s,
                telemetry_rate_hz: opts.telemetry_rate_hz,
                attitude_target_rate_hz: opts.attitude_target_rate_hz,
                link_check_s: opts.link_check_s,
                ignore_link_budget: opts.ignore_link_budget,
            },
            extra: opts.extra.clone(),
        }
    }
}

/// The part of `run.json` written at the end of the flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunEnd {
    /// `ended_utc`: ISO 8601 UTC time the record was made.
    pub ended_utc: String,
    /// `abort_reason`: null when completed.
    pub abort_reason: Option<AbortRecord>,
    /// `trim`: the trim captured (zero if none was).
    pub trim: Trim,
    /// `phases`: every phase transition, in order.
    pub phases: Vec<Transition>,
    /// `link`: this flight's link counts.
    pub link: LinkStats,
    /// `stream`: the setpoint stream.
    pub stream: StreamRecord,
    /// `telemetry`: what was received.
    pub telemetry: TelemetryRecord,
    /// `clock`: how vehicle and ground time were related.
    pub clock: ClockAlignment,
    /// `dataset`: null if nothing was recorded.
    pub dataset: Option<DatasetRecord>,
    /// `notes`: warnings (e.g. a vehicle that ignored the rate request).
    pub notes: Vec<String>,
    /// `link_budget`: the link measured against the plan before anything was armed (null when
    /// it was not measured: `--link-check-s 0`, or the flight ended before).
    pub link_budget: Option<LinkBudget>,
    /// `radio`: what a telemetry radio reported (RADIO_STATUS; null when none did).
    pub radio: Option<RadioRecord>,
    /// `tlog`.
    pub tlog: TlogRecord,
    /// `quality`: the live data-quality gauge and the verdict per excited axis.
    pub quality: crate::flight::gauge::QualityRecord,
}

/// `abort_reason`: the reason's `kind` and fields, and `message`, the reason as text (for
/// `vehicle_not_ready` and `ground_station` that text, e.g. `vehicle not ready: …`, is the
/// `message` key: it replaces the reason's field of the same name).
#[derive(Debug, Clone, PartialEq)]
pub struct AbortRecord {
    /// The reason.
    pub reason: AbortReason,
    /// `message`: its text ([`AbortReason`]'s `Display`).
    pub message: String,
}

impl From<&AbortReason> for AbortRecord {
    fn from(reason: &AbortReason) -> AbortRecord {
        AbortRecord {
            reason: reason.clone(),
            message: reason.to_string(),
        }
    }
}

impl Serialize for AbortRecord {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::Error;
        // The reason's own keys (`kind` and its fields), then `message` over its field.
        let mut map = match serde_json::to_value(&self.reason).map_err(S::Error::custom)? {
            serde_json::Value::Object(m) => m,
            other => return Err(S::Error::custom(format!("abort reason as {other}"))),
        };
        map.insert("message".into(), self.message.clone().into());
        map.serialize(s)
    }
}

/// `stream`: the streamer's statistics and the rate achieved in vehicle time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StreamRecord {
    /// `target_rate_hz`, `sent`, … (ground-station time).
    #[serde(flatten)]
    pub stats: StreamStats,
    /// `vehicle_rate_hz`: setpoints per vehicle second, first to last.
    pub vehicle_rate_hz: f64,
}

impl StreamRecord {
    /// `stats` with the vehicle-time rate of `commands` (0 for fewer than two).
    pub fn new(stats: StreamStats, commands: &[CommandRecord]) -> StreamRecord {
        let vehicle_rate_hz = match (commands.first(), commands.last()) {
            (Some(a), Some(b)) if b.t_boot > a.t_boot => {
                (commands.len() - 1) as f64 / (b.t_boot - a.t_boot)
            }
            _ => 0.0,
        };
        StreamRecord {
            stats,
            vehicle_rate_hz,
        }
    }
}

/// `telemetry`: what was received.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TelemetryRecord {
    /// `attitude_samples`: ATTITUDE messages recorded.
    pub attitude_samples: usize,
    /// `attitude_rate_hz`: their rate in vehicle time, first to last (0 for fewer than two).
    pub attitude_rate_hz: f64,
    /// `attitude_target_samples`: ATTITUDE_TARGET messages recorded.
    pub attitude_target_samples: usize,
    /// `attitude_target_rate_hz`: their rate in vehicle time, first to last (0 for fewer than
    /// two).
    pub attitude_target_rate_hz: f64,
    /// `safety_samples_checked`: ATTITUDE samples the safety monitor checked.
    pub safety_samples_checked: u64,
}

impl TelemetryRecord {
    /// The counts of `recording`, with the safety monitor's count.
    pub fn new(recording: &Recording, safety_samples_checked: u64) -> TelemetryRecord {
        let att = &recording.attitude;
        let attitude_rate_hz = match (att.first(), att.last()) {
            (Some((_, a)), Some((_, b))) if b.time_boot_s > a.time_boot_s => {
                (att.len() - 1) as f64 / (b.time_boot_s - a.time_boot_s)
            }
            _ => 0.0,
        };
        let tg = &recording.targets;
        let attitude_target_rate_hz = match (tg.first(), tg.last()) {
            (Some(a), Some(b)) if b.time_boot_s > a.time_boot_s => {
                (tg.len() - 1) as f64 / (b.time_boot_s - a.time_boot_s)
            }
            _ => 0.0,
        };
        TelemetryRecord {
            attitude_samples: att.len(),
            attitude_rate_hz,
            attitude_target_samples: recording.targets.len(),
            attitude_target_rate_hz,
            safety_samples_checked,
        }
    }
}

/// `dataset`: the file written and what it holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetRecord {
    /// `file`: `dataset.csv`.
    pub file: String,
    /// `rows`.
    pub rows: usize,
    /// `sample_time_s`.
    pub sample_time_s: f64,
    /// `columns`: `t` then the channels, as in the CSV header.
    pub columns: Vec<String>,
    /// `inputs`: the identification inputs (`roll_cmd`, `pitch_cmd`, `yaw_cmd`).
    pub inputs: Vec<String>,
    /// `outputs`: the identification outputs (`roll`, `pitch`, `yaw`).
    pub outputs: Vec<String>,
}

impl DatasetRecord {
    /// The record of `data` written as `file`.
    pub fn new(file: &str, data: &Dataset) -> DatasetRecord {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        DatasetRecord {
            file: file.to_string(),
            rows: data.len(),
            sample_time_s: data.sample_time,
            columns: std::iter::once("t".to_string())
                .chain(data.channel_names().into_iter().map(str::to_string))
                .collect(),
            inputs: names(&["roll_cmd", "pitch_cmd", "yaw_cmd"]),
            outputs: names(&["roll", "pitch", "yaw"]),
        }
    }
}

/// `tlog`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TlogRecord {
    /// `file`: `run.tlog`.
    pub file: String,
    /// `error`: why writing it failed (null if it did not).
    pub error: Option<String>,
}

impl RunRecord {
    /// The record written when the vehicle is found.
    pub fn in_progress(header: RunHeader) -> RunRecord {
        RunRecord {
            header,
            outcome: RunOutcome::InProgress,
            end: None,
        }
    }

    /// The record written at the end.
    pub fn finished(header: RunHeader, outcome: &Outcome, end: RunEnd) -> RunRecord {
        RunRecord {
            header,
            outcome: outcome.into(),
            end: Some(end),
        }
    }

    /// Write it to `path` (pretty JSON, replacing the previous file atomically).
    pub fn write(&self, path: &Path) -> io::Result<()> {
        recorder::write_json(path, self)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;
    use crate::flight::run::Phase;
    use mavid_excitation::Plan;
    use mavlink::dialects::ardupilotmega::{MavAutopilot, MavType};

    /// The top-level keys of run.json as listed in docs/fly.md.
    const DOCUMENTED: [&str; 24] = [
        "schema_version",
        "mavid_version",
        "started_utc",
        "ended_utc",
        "connection",
        "plan",
        "gcs",
        "vehicle",
        "options",
        "extra",
        "outcome",
        "abort_reason",
        "trim",
        "phases",
        "link",
        "stream",
        "telemetry",
        "clock",
        "dataset",
        "notes",
        "link_budget",
        "radio",
        "tlog",
        "quality",
    ];
    /// The keys docs/fly.md lists only for the end of the flight.
    const END_ONLY: [&str; 14] = [
        "ended_utc",
        "abort_reason",
        "trim",
        "phases",
        "link",
        "stream",
        "telemetry",
        "clock",
        "dataset",
        "notes",
        "link_budget",
        "radio",
        "tlog",
        "quality",
    ];

    fn keys(v: &serde_json::Value) -> BTreeSet<String> {
        v.as_object()
            .unwrap_or_else(|| panic!("not an object: {v}"))
            .keys()
            .cloned()
            .collect()
    }

    fn set(k: &[&str]) -> BTreeSet<String> {
        k.iter().map(|s| s.to_string()).collect()
    }

    fn header() -> RunHeader {
        let plan = Plan::from_toml_str(
            "name = \"r\"\nsetpoint_rate_hz = 50\nexcite_s = 2\nseed = 7\n[axes.roll]\nsignal = \"doublet\"\namplitude_deg = 10\npulse_s = 0.5\n",
        )
        .unwrap();
        let mut opts = FlightOptions::new(plan);
        opts.plan_file = Some("plans/r.toml".into());
        opts.connection = "udpin:0.0.0.0:14550".into();
        let vehicle = VehicleStatus {
            system_id: 1,
            component_id: 1,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            mav_type: MavType::MAV_TYPE_QUADROTOR,
            custom_mode: 0,
            armed: true,
            mode: "GUIDED_NOGPS".into(),
        };
        RunHeader::new(&opts, Some(&vehicle), 1_781_228_000_000_000)
    }

    fn end(abort: Option<AbortReason>) -> RunEnd {
        let data = Dataset {
            sample_time: 0.02,
            start_time: 0.0,
            channels: ["t_boot", "roll_cmd", "roll"]
                .iter()
                .map(|n| crate::data::Channel {
                    name: n.to_string(),
                    unit: "rad".into(),
                })
                .collect(),
            values: nalgebra::DMatrix::zeros(4, 3),
            provenance: "test".into(),
        };
        RunEnd {
            ended_utc: recorder::utc_iso(1_781_228_100_000_000),
            abort_reason: abort.as_ref().map(AbortRecord::from),
            trim: Trim::default(),
            phases: vec![Transition {
                phase: Phase::WaitVehicle,
                t_boot_s: 0.0,
                t_gcs_s: 0.0,
            }],
            link: LinkStats::default(),
            stream: StreamRecord::new(StreamStats::default(), &[]),
            telemetry: TelemetryRecord::new(&Recording::default(), 0),
            clock: ClockAlignment::default(),
            dataset: Some(DatasetRecord::new("dataset.csv", &data)),
            notes: vec![],
            link_budget: None,
            radio: None,
            tlog: TlogRecord {
                file: "run.tlog".into(),
                error: None,
            },
            quality: Default::default(),
        }
    }

    #[test]
    fn finished_record_has_the_documented_keys_and_header() {
        let r = RunRecord::finished(header(), &Outcome::Completed, end(None));
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(keys(&v), set(&DOCUMENTED));
        assert_eq!(v["schema_version"], 1);
        assert_eq!(v["outcome"], "completed");
        assert!(v["abort_reason"].is_null());
        assert_eq!(
            keys(&v["plan"]),
            set(&["name", "file", "seed", "definition"])
        );
        assert_eq!(v["plan"]["seed"], 7);
        assert_eq!(v["plan"]["definition"]["excite_s"], 2.0);
        assert_eq!(v["gcs"]["system_id"], 255);
        assert_eq!(v["gcs"]["component_id"], 190);
        assert_eq!(
            keys(&v["vehicle"]),
            set(&[
                "system_id",
                "component_id",
                "autopilot",
                "mav_type",
                "mode_at_start",
                "armed_at_start"
            ])
        );
        assert_eq!(v["vehicle"]["autopilot"], "MAV_AUTOPILOT_ARDUPILOTMEGA");
        assert_eq!(
            keys(&v["options"]),
            set(&[
                "set_mode",
                "arm",
                "time_scale",
                "trim_capture_s",
                "hand_back_s",
                "telemetry_rate_hz",
                "attitude_target_rate_hz",
                "link_check_s",
                "ignore_link_budget"
            ])
        );
        assert_eq!(keys(&v["trim"]), set(&["roll", "pitch", "yaw", "thrust"]));
        assert_eq!(
            keys(&v["phases"][0]),
            set(&["phase", "t_boot_s", "t_gcs_s"])
        );
        assert_eq!(v["phases"][0]["phase"], "wait_vehicle");
    }

    #[test]
    fn finished_record_has_the_documented_counts_and_files() {
        let r = RunRecord::finished(header(), &Outcome::Completed, end(None));
        let v = serde_json::to_value(&r).unwrap();
        let link = keys(&v["link"]);
        for k in [
            "datagrams_received",
            "frames_received",
            "frames_sent",
            "packets_lost",
            "crc_errors",
            "unknown_messages",
            "bad_payloads",
            "truncated",
            "unsigned_rejected",
            "bad_signatures",
            "other_systems_ignored",
            "before_target_ignored",
            "send_errors",
            "bytes_received",
            "bytes_sent",
            "garbage_bytes",
            "radio_status_received",
        ] {
            assert!(link.contains(k), "link.{k} missing: {link:?}");
        }
        assert_eq!(
            keys(&v["stream"]),
            set(&[
                "target_rate_hz",
                "vehicle_rate_hz",
                "sent",
                "send_errors",
                "skipped_ticks",
                "achieved_rate_hz",
                "period_error_p50_ms",
                "period_error_p99_ms",
                "period_error_max_ms",
                "lateness_p99_ms"
            ])
        );
        assert_eq!(
            keys(&v["telemetry"]),
            set(&[
                "attitude_samples",
                "attitude_rate_hz",
                "attitude_target_samples",
                "attitude_target_rate_hz",
                "safety_samples_checked"
            ])
        );
        assert_eq!(
            keys(&v["clock"]),
            set(&[
                "method",
                "configured_scale",
                "measured_scale",
                "gcs_offset_s",
                "gcs_per_boot",
                "fit_residual_rms_ms"
            ])
        );
        assert_eq!(
            keys(&v["dataset"]),
            set(&[
                "file",
                "rows",
                "sample_time_s",
                "columns",
                "inputs",
                "outputs"
            ])
        );
        assert_eq!(v["dataset"]["rows"], 4);
        assert_eq!(
            v["dataset"]["columns"],
            serde_json::json!(["t", "t_boot", "roll_cmd", "roll"])
        );
        assert_eq!(keys(&v["tlog"]), set(&["file", "error"]));
        assert!(v["tlog"]["error"].is_null());
        assert_eq!(v["notes"], serde_json::json!([]));
    }

    /// The rows of the `run.json` table in docs/fly.md: (keys of the first cell, identifiers
    /// in backticks in the second).
    fn documented_rows() -> Vec<(Vec<String>, BTreeSet<String>)> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/fly.md");
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let ticked = |cell: &str| -> Vec<String> {
            cell.split('`')
                .skip(1)
                .step_by(2)
                .filter(|t| {
                    !t.is_empty()
                        && t.chars()
                            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
                })
                .map(str::to_string)
                .collect()
        };
        let rows: Vec<_> = text
            .lines()
            .skip_while(|l| !l.starts_with("- `run.json`"))
            .skip(1)
            .skip_while(|l| !l.trim_start().starts_with('|'))
            .take_while(|l| l.trim_start().starts_with('|'))
            .map(|l| {
                // The key, then the rest (a meaning may hold a `|`, as in |x − y|).
                l.trim()
                    .trim_matches('|')
                    .splitn(2, '|')
                    .map(str::trim)
                    .collect::<Vec<_>>()
            })
            .filter(|cells| cells.len() == 2 && !cells[0].starts_with("---") && cells[0] != "key")
            .map(|cells| (ticked(cells[0]), ticked(cells[1]).into_iter().collect()))
            .collect();
        assert!(
            rows.len() >= 15,
            "the run.json table of {path} not found: {rows:?}"
        );
        rows
    }

    #[test]
    fn matches_the_table_in_docs_fly_md() {
        let rows = documented_rows();
        let top: BTreeSet<String> = rows.iter().flat_map(|(k, _)| k.clone()).collect();
        assert_eq!(
            top,
            set(&DOCUMENTED),
            "docs/fly.md and this test's list differ"
        );
        let r = RunRecord::finished(header(), &Outcome::Completed, end(None));
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(keys(&v), top);
        // The objects whose keys the table lists in full.
        for (k, nested) in &rows {
            let [key] = k.as_slice() else { continue };
            let objects = [
                "plan",
                "gcs",
                "vehicle",
                "options",
                "trim",
                "link",
                "stream",
                "telemetry",
                "clock",
                "dataset",
                "tlog",
            ];
            if objects.contains(&key.as_str()) {
                assert_eq!(&keys(&v[key]), nested, "`{key}` differs from docs/fly.md");
            }
        }
    }

    #[test]
    fn in_progress_record_has_the_header_and_outcome_only() {
        let v = serde_json::to_value(RunRecord::in_progress(header())).unwrap();
        let expected: BTreeSet<String> = DOCUMENTED
            .iter()
            .filter(|k| !END_ONLY.contains(k))
            .map(|k| k.to_string())
            .collect();
        assert_eq!(keys(&v), expected);
        assert_eq!(v["outcome"], "in_progress");
    }

    #[test]
    fn abort_reason_has_kind_fields_and_message() {
        let tilt = AbortReason::TiltExceeded {
            angle_deg: 31.5,
            limit_deg: 30.0,
        };
        let r = RunRecord::finished(header(), &Outcome::Aborted, end(Some(tilt.clone())));
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["outcome"], "aborted");
        let a = &v["abort_reason"];
        assert_eq!(keys(a), set(&["kind", "angle_deg", "limit_deg", "message"]));
        assert_eq!(a["kind"], "tilt_exceeded");
        assert_eq!(a["message"], tilt.to_string());
        // The text replaces the reason's own `message` field: one key, the text.
        let refused = AbortReason::VehicleNotReady {
            message: "disarmed".into(),
        };
        let text = serde_json::to_string(&AbortRecord::from(&refused)).unwrap();
        assert_eq!(
            text,
            r#"{"kind":"vehicle_not_ready","message":"vehicle not ready: disarmed"}"#
        );
        let op = serde_json::to_value(AbortRecord::from(&AbortReason::Operator)).unwrap();
        assert_eq!(keys(&op), set(&["kind", "message"]));
    }
}
