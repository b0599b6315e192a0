//! Ctrl-C during an excitation, on the real binary: `mavid fly` against its bundled simulator
//! (real UDP on 127.0.0.1) gets SIGINT while it is exciting the vehicle. It must stop the
//! excitation, end in the level, holding setpoint (roll = pitch = 0, the trim's yaw and hover
//! thrust) for the abort hold, keep everything recorded up to then, and say why it stopped.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavid::data::tlog::{TlogItem, TlogReader};
use mavlink::dialects::ardupilotmega::MavMessage;

/// Roll and pitch (rad) of a SET_ATTITUDE_TARGET quaternion [w, x, y, z].
fn roll_pitch(q: [f32; 4]) -> (f64, f64) {
    let [w, x, y, z] = q.map(f64::from);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Setpoints mavid sent (system 255 in the tlog), in file order: (roll, pitch, thrust).
fn sent_setpoints(tlog: &Path) -> Vec<(f64, f64, f32)> {
    let Ok(bytes) = std::fs::read(tlog) else {
        return Vec::new();
    };
    TlogReader::new(&bytes)
        .filter_map(|item| match item {
            TlogItem::Message(m) => match &m.message {
                MavMessage::SET_ATTITUDE_TARGET(d) if m.header.system_id == 255 => {
                    let (r, p) = roll_pitch(d.q);
                    Some((r, p, d.thrust))
                }
                _ => None,
            },
            TlogItem::Bad(_) => None,
        })
        .collect()
}

/// The one run folder under `log_dir` (None until the flight has created it).
fn run_dir(log_dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(log_dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.is_dir())
}

#[test]
fn ctrl_c_mid_excitation_ends_level_and_keeps_the_data() {
    let log_dir = std::env::temp_dir().join(format!("mavid-ctrl-c-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&log_dir);
    let plan = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/excitation/plans/attitude-multisine.toml"
    );
    let mut child = Command::new(env!("CARGO_BIN_EXE_mavid"))
        .args(["fly", "--plan", plan, "--no-identify", "--json", "-q"])
        .arg("--log-dir")
        .arg(&log_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the excitation is well under way: the tlog (written as the flight goes) holds
    // a hundred tilted setpoints (at speed 10: about 2 s of vehicle time of excitation).
    let t0 = Instant::now();
    let tilted = |s: &[(f64, f64, f32)]| {
        s.iter()
            .filter(|(r, p, _)| r.abs().max(p.abs()) > 1f64.to_radians())
            .count()
    };
    loop {
        let n = run_dir(&log_dir)
            .map(|d| tilted(&sent_setpoints(&d.join("run.tlog"))))
            .unwrap_or(0);
        if n >= 100 {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            panic!(
                "mavid fly ended ({status}) before the excitation: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no excitation after 60 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // The shell's builtin `kill` (a bare machine may have no /bin/kill).
    let sigint = Command::new("sh")
        .args(["-c", &format!("kill -INT {}", child.id())])
        .status()
        .unwrap();
    assert!(sigint.success());
    let t_int = Instant::now();
    let out = child.wait_with_output().unwrap();
    // The flight would have taken 66 s of vehicle time (6.6 s wall at speed 10) from the start
    // of the excitation; it stops within the abort hold (1 s of vehicle time) plus the wrap-up.
    assert!(
        t_int.elapsed() < Duration::from_secs(10),
        "took {:?} to stop",
        t_int.elapsed()
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "an aborted flight exits non-zero");
    assert!(stderr.contains("operator"), "stderr: {stderr}");
    let j: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {stderr}"));
    let run = &j["flight"];
    assert_eq!(run["outcome"], "aborted", "{j}");
    assert_eq!(run["abort_reason"]["kind"], "operator", "{j}");

    // Everything recorded is kept: the dataset, the run summary and the tlog.
    let dir = run_dir(&log_dir).unwrap();
    let csv = std::fs::read_to_string(dir.join("dataset.csv")).unwrap();
    assert!(
        csv.lines().count() > 100,
        "dataset.csv has {} lines",
        csv.lines().count()
    );
    let rj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let phases: Vec<&str> = rj["phases"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p["phase"].as_str())
        .collect();
    assert!(phases.contains(&"excite"), "{phases:?}");
    assert!(phases.contains(&"abort_hold"), "{phases:?}");
    assert!(
        !phases.contains(&"settle_after") && !phases.contains(&"hand_back"),
        "{phases:?}"
    );

    // The setpoints: tilted during the excitation, then a level hold of about one second of
    // vehicle time (50 setpoints at 50 Hz) at the hover thrust — the last thing sent.
    let sp = sent_setpoints(&dir.join("run.tlog"));
    assert!(tilted(&sp) >= 100);
    let level = sp
        .iter()
        .rev()
        .take_while(|(r, p, _)| r.abs().max(p.abs()) < 1e-4)
        .count();
    assert!(
        (40..=70).contains(&level),
        "{level} level setpoints at the end (of {})",
        sp.len()
    );
    eprintln!(
        "{} setpoints, {} tilted, {level} level at the end",
        sp.len(),
        tilted(&sp)
    );
    let thrust = sp.last().unwrap().2;
    assert!((thrust - 0.5).abs() < 1e-6, "hold thrust {thrust}");
    let _ = std::fs::remove_dir_all(&log_dir);
}
