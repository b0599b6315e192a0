//! `mavid import` and `mavid inspect` as a user runs them: files written, `--json` keys, and a
//! one-line error with a non-zero exit on bad input.

use std::path::PathBuf;
use std::process::Command;

#[path = "common/skip.rs"]
mod skip;

fn mavid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavid"))
}

fn temp_dir() -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let d = std::env::temp_dir().join(format!("mavid-cli-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn import_writes_a_uniform_csv_and_reports_json() {
    let dir = temp_dir();
    let log = dir.join("log.csv");
    std::fs::write(&log, "time,u,y\n0,0,0\n0.5,1,5\n1,1,10\n1.5,0,15\n2,0,20\n").unwrap();
    let out = dir.join("ds.csv");
    let o = mavid()
        .args([
            "import",
            log.to_str().unwrap(),
            "--inputs",
            "u",
            "--outputs",
            "y",
        ])
        .args(["--rate", "8", "-o", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["format"], "csv");
    assert_eq!(j["samples"], 17);
    assert_eq!(j["rate_hz"], 8.0);
    assert_eq!(j["inputs"][0], "u");
    assert_eq!(j["outputs"][0], "y");
    for key in [
        "output",
        "sample_time_s",
        "start_time_s",
        "window_s",
        "channels",
        "stats",
        "notes",
    ] {
        assert!(j.get(key).is_some(), "missing key {key}");
    }
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "time,u,y");
    assert_eq!(lines.len(), 18);
    assert_eq!(lines[7], "0.75,1,7.5"); // held input, interpolated output
                                        // the dataset reads back as a CSV log
    let again = mavid()
        .args(["inspect", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(again.status.success());
    let j: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(j["topics"][0]["count"], 17);
    // existing output is not overwritten
    let o = mavid()
        .args(["import", log.to_str().unwrap(), "--outputs", "y"])
        .args(["-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_gives_one_clear_error_line() {
    let dir = temp_dir();
    let log = dir.join("log.csv");
    std::fs::write(&log, "time,u\n0,1\n1,2\n").unwrap();
    let o = mavid()
        .args([
            "import",
            log.to_str().unwrap(),
            "--outputs",
            "ATTITUDE.roll",
        ])
        .args(["-o", dir.join("x.csv").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("channel `ATTITUDE.roll` is not in the log"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [0u8; 100]).unwrap();
    let o = mavid()
        .args(["inspect", junk.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no readable messages"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn identify_reads_a_dataflash_log_directly() {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let log = base.join("flight-logs/arducopter-3.3-30-3-2015_73.BIN");
    if !log.exists() {
        skip::skip(
            "data_cli/identify_reads_a_dataflash_log_directly",
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                log.display()
            ),
        );
        return;
    }
    let o = mavid()
        .args(["identify", log.to_str().unwrap(), "--preset", "attitude"])
        .args(["--rate", "50", "--longest-clean-stretch", "--split", "0.7"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("ATT.Roll") && text.contains("held-out"),
        "{text}"
    );
}

/// The shared flight-log folder, or None after recording that `test` is skipped without it.
fn shared_logs(test: &str) -> Option<PathBuf> {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let dir = base.join("flight-logs");
    if dir.is_dir() {
        Some(dir)
    } else {
        skip::skip(
            test,
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                dir.display()
            ),
        );
        None
    }
}

/// `mavid import LOG --preset attitude --json` (plus `extra`): the summary and the stderr.
fn import_json(
    log: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> (serde_json::Value, String) {
    let o = mavid()
        .args(["import", log.to_str().unwrap(), "--preset", "attitude"])
        .args(extra)
        .args(["-o", out.to_str().unwrap(), "--force", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{}: {err}", log.display());
    (serde_json::from_slice(&o.stdout).unwrap(), err)
}

#[test]
fn import_of_each_dataflash_log_reports_the_flight_it_kept() {
    let Some(dir) = shared_logs("data_cli/import_of_each_dataflash_log_reports_the_flight_it_kept")
    else {
        return;
    };
    let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bin")))
        .collect();
    logs.sort();
    assert!(!logs.is_empty());
    let tmp = temp_dir();
    for log in &logs {
        let (j, err) = import_json(log, &tmp.join("ds.csv"), &[]);
        let notes: Vec<&str> = j["notes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        let kept = notes
            .iter()
            .find(|n| n.starts_with("kept "))
            .unwrap_or_else(|| panic!("{}: no kept-stretch note in {notes:?}", log.display()));
        assert!(kept.contains("armed and airborne"), "{kept}");
        assert!(kept.contains("NOT_LANDED event"), "{kept}");
        // the window reported is the stretch the note names (up to the activity trim)
        let w = j["window_s"].as_array().unwrap();
        let (a, b) = (w[0].as_f64().unwrap(), w[1].as_f64().unwrap());
        let span = kept["kept ".len()..].split(" s:").next().unwrap();
        let (ka, kb) = span.split_once('–').unwrap();
        let (ka, kb): (f64, f64) = (ka.parse().unwrap(), kb.parse().unwrap());
        assert!(
            a >= ka - 0.06 && b <= kb + 0.06,
            "{}: window {a}..{b}, note {kept}",
            log.display()
        );
        // each warning is printed on stderr too
        for w in j["warnings"].as_array().unwrap() {
            assert!(
                err.contains(&format!("warning: {}", w.as_str().unwrap())),
                "{err}"
            );
        }
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}

#[test]
fn import_of_the_dronekit_tlog_warns_about_its_slow_attitude() {
    let Some(dir) =
        shared_logs("data_cli/import_of_the_dronekit_tlog_warns_about_its_slow_attitude")
    else {
        return;
    };
    let tmp = temp_dir();
    let log = dir.join("arducopter-dronekit-flight.tlog");
    let (j, err) = import_json(&log, &tmp.join("ds.csv"), &["--rate", "50"]);
    let warnings: Vec<&str> = j["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    let att = warnings
        .iter()
        .find(|w| w.starts_with("ATTITUDE.roll"))
        .unwrap_or_else(|| panic!("no ATTITUDE warning in {warnings:?}"));
    // ATTITUDE is recorded at about 2.7 Hz in this log
    let hz: f64 = att
        .split(" recorded at ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((2.4..=2.9).contains(&hz), "{att}");
    assert!(
        att.contains("resampled to 50 Hz") && att.contains("use --rate 2.5 or less"),
        "{att}"
    );
    assert!(err.contains(&format!("warning: {att}")), "{err}");
    // the flight: armed by the heartbeat, airborne by its system_status
    let notes = j["notes"].as_array().unwrap();
    assert!(
        notes
            .iter()
            .any(|n| n.as_str().unwrap().starts_with("kept ")
                && n.as_str().unwrap().contains("HEARTBEAT armed flag set")),
        "{notes:?}"
    );
    // --window all keeps the whole log, as import did before windows existed
    let (all, _) = import_json(
        &log,
        &tmp.join("all.csv"),
        &["--rate", "5", "--window", "all", "--gaps", "longest"],
    );
    assert!(all["samples"].as_u64().unwrap() > 0);
    std::fs::remove_dir_all(&tmp).unwrap();
}

#[test]
fn units_survive_import_and_read_back() {
    let dir = temp_dir();
    let log = dir.join("log.csv");
    let mut text = String::from("time,roll_cmd [rad],rate [rad/s],q[0],y [rad]\n");
    for k in 0..50 {
        let t = k as f64 * 0.02;
        text.push_str(&format!(
            "{t},{},{},{},{}\n",
            (t * 7.0).sin(),
            t,
            k % 2,
            (t * 5.0).cos()
        ));
    }
    std::fs::write(&log, text).unwrap();
    let out = dir.join("ds.csv");
    let o = mavid()
        .args([
            "import",
            log.to_str().unwrap(),
            "--inputs",
            "roll_cmd,rate,q[0]",
        ])
        .args(["--outputs", "y", "-o", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["channels"][0]["unit"], "rad");
    assert_eq!(j["channels"][1]["unit"], "rad/s");
    assert_eq!(j["channels"][2]["unit"], "");
    let written = std::fs::read_to_string(&out).unwrap();
    assert_eq!(
        written.lines().next().unwrap(),
        "time,roll_cmd [rad],rate [rad/s],q[0],y [rad]"
    );
    // the dataset CSV reader (identify's) and the CSV log reader (import's) give the units back
    let d = mavid::data::csv::read_csv(&out, None).unwrap();
    let units: Vec<(&str, &str)> = d
        .channels
        .iter()
        .map(|c| (c.name.as_str(), c.unit.as_str()))
        .collect();
    assert_eq!(
        units,
        vec![
            ("roll_cmd", "rad"),
            ("rate", "rad/s"),
            ("q[0]", ""),
            ("y", "rad")
        ]
    );
    let again = mavid::data::open::open(
        &out,
        &mavid::data::open::OpenOptions {
            inputs: vec!["roll_cmd".into()],
            outputs: vec!["y".into()],
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(again.dataset.channels[0].unit, "rad");
    assert_eq!(again.dataset.channels[1].unit, "rad");
    std::fs::remove_dir_all(&dir).unwrap();
}
