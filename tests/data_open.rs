//! `data::open`: channel selection, zero-order hold vs linear interpolation, windows, gaps,
//! typed errors, and the attitude preset on the shared real logs.

use mavid::data::open::{open, GapPolicy, OpenOptions, Window};
use mavid::data::DataError;
use std::path::PathBuf;

#[path = "common/skip.rs"]
mod skip;

fn temp_csv(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mavid-open-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The shared log `name`, or None after recording that `test` is skipped without it.
fn shared(test: &str, name: &str) -> Option<PathBuf> {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let p = base.join("flight-logs").join(name);
    if p.exists() {
        Some(p)
    } else {
        skip::skip(
            test,
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                p.display()
            ),
        );
        None
    }
}

fn opts(inputs: &[&str], outputs: &[&str], rate: f64) -> OpenOptions {
    OpenOptions {
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: outputs.iter().map(|s| s.to_string()).collect(),
        rate,
        min_samples: 2,
        ..OpenOptions::default()
    }
}

#[test]
fn setpoints_hold_and_measurements_interpolate() {
    let p = temp_csv("a.csv", "time,u,y\n0,0,0\n1,1,10\n2,2,20\n");
    let o = open(&p, &opts(&["u"], &["y"], 4.0)).unwrap();
    let d = &o.dataset;
    assert_eq!(d.len(), 9);
    assert_eq!(d.sample_time, 0.25);
    assert_eq!(d.channel_names(), vec!["u", "y"]);
    // t = 0.75: hold gives 0, linear 7.5; t = 1.5: hold 1, linear 15
    assert_eq!(d.values[(3, 0)], 0.0);
    assert!((d.values[(3, 1)] - 7.5).abs() < 1e-12);
    assert_eq!(d.values[(6, 0)], 1.0);
    assert!((d.values[(6, 1)] - 15.0).abs() < 1e-12);
    assert_eq!(o.inputs, vec!["u"]);
    assert_eq!(o.outputs, vec!["y"]);
}

#[test]
fn window_selects_times_after_the_log_start() {
    let mut text = String::from("time,y\n");
    for k in 0..101 {
        text.push_str(&format!("{},{}\n", 10.0 + k as f64 * 0.1, k));
    }
    let p = temp_csv("w.csv", &text);
    let mut o = opts(&[], &["y"], 10.0);
    o.window = Window::Span {
        from: Some(2.0),
        to: Some(5.0),
    };
    let r = open(&p, &o).unwrap();
    assert_eq!(r.dataset.len(), 31);
    assert!((r.dataset.start_time - 12.0).abs() < 1e-9);
    assert!((r.dataset.values[(0, 0)] - 20.0).abs() < 1e-9);
    o.window = "50..60".parse().unwrap();
    assert!(matches!(open(&p, &o), Err(DataError::BadWindow { .. })));
}

#[test]
fn gaps_are_refused_or_the_longest_clean_stretch_kept() {
    let mut text = String::from("time,y\n");
    for k in 0..50 {
        text.push_str(&format!("{},{}\n", k as f64 * 0.1, k));
    }
    for k in 0..100 {
        text.push_str(&format!("{},{}\n", 10.0 + k as f64 * 0.1, k));
    }
    let p = temp_csv("g.csv", &text);
    let mut o = opts(&[], &["y"], 10.0);
    match open(&p, &o) {
        Err(DataError::Gap {
            channel,
            at,
            length,
            ..
        }) => {
            assert_eq!(channel, "y");
            assert!(
                (at - 4.9).abs() < 1e-9 && (length - 5.1).abs() < 1e-9,
                "{at} {length}"
            );
        }
        other => panic!("expected a gap error, got {other:?}"),
    }
    o.gaps = GapPolicy::Longest;
    let r = open(&p, &o).unwrap();
    assert!((r.dataset.start_time - 10.0).abs() < 1e-9);
    assert_eq!(r.dataset.len(), 100);
}

#[test]
fn angles_unwrap_across_pi() {
    let mut v = vec![3.0, -3.0, f64::NAN, -2.9, 3.1];
    mavid::data::resample::unwrap_angle(&mut v);
    let two_pi = 2.0 * std::f64::consts::PI;
    assert!((v[1] - (-3.0 + two_pi)).abs() < 1e-12);
    assert!((v[3] - (-2.9 + two_pi)).abs() < 1e-12);
    assert!((v[4] - 3.1).abs() < 1e-12);
}

#[test]
fn a_heading_setpoint_is_put_on_its_headings_turn() {
    // The heading starts just below +π, its setpoint 0.03 rad ahead, already past it (logged
    // as −π + 0.01): unwrapped on its own, the setpoint would sit a turn below the heading.
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    let mut text = String::from("time,ATT.DesYaw [rad],ATT.Yaw [rad],ATT.DesRoll [rad]\n");
    for k in 0..40 {
        let y = 3.12 + 0.01 * k as f64;
        text += &format!(
            "{},{},{},{}\n",
            k as f64 * 0.1,
            wrap(y + 0.03),
            wrap(y),
            wrap(y + 0.03)
        );
    }
    let p = temp_csv("heading.csv", &text);
    let o = open(
        &p,
        &opts(&["ATT.DesYaw", "ATT.DesRoll"], &["ATT.Yaw"], 10.0),
    )
    .unwrap();
    let d = &o.dataset;
    for k in 0..d.len() {
        let (sp, yaw) = (d.values[(k, 0)], d.values[(k, 2)]);
        assert!(
            (sp - yaw - 0.03).abs() < 1e-9,
            "sample {k}: setpoint {sp}, heading {yaw}"
        );
    }
    assert!(
        o.notes
            .iter()
            .any(|n| n.starts_with("ATT.DesYaw: shifted by +360°")),
        "{:?}",
        o.notes
    );
    // a channel that is not the heading's setpoint keeps its own turn
    assert!(d.values[(0, 1)] < 0.0);
    // without unwrapping nothing is moved
    let raw = OpenOptions {
        unwrap_yaw: false,
        ..opts(&["ATT.DesYaw"], &["ATT.Yaw"], 10.0)
    };
    let r = open(&p, &raw).unwrap();
    assert!(r.dataset.values[(0, 0)] < 0.0);
}

#[test]
fn bad_settings_and_names_give_typed_errors() {
    let p = temp_csv("e.csv", "time,u,y\n0,0,0\n1,1,1\n");
    assert!(matches!(
        open(&p, &opts(&["u"], &["y"], 0.0)),
        Err(DataError::BadRate(_))
    ));
    assert!(matches!(
        open(&p, &opts(&["u"], &["y"], f64::NAN)),
        Err(DataError::BadRate(_))
    ));
    assert!(matches!(
        open(&p, &opts(&["nope"], &["y"], 1.0)),
        Err(DataError::ChannelNotFound { .. })
    ));
    assert!(matches!(
        open(&p, &opts(&[], &[], 1.0)),
        Err(DataError::NoChannels)
    ));
    let bad = temp_csv("bad.csv", "time,u\n0,1\n1,abc\n");
    assert!(matches!(
        open(&bad, &opts(&[], &["u"], 1.0)),
        Err(DataError::Csv { line: 3, .. })
    ));
    let missing = PathBuf::from("/nonexistent/x.tlog");
    assert!(matches!(
        open(&missing, &opts(&[], &["u"], 1.0)),
        Err(DataError::Io { .. })
    ));
}

#[test]
fn attitude_preset_on_the_dataflash_log() {
    let Some(p) = shared(
        "data_open/attitude_preset_on_the_dataflash_log",
        "arducopter-3.3-30-3-2015_73.BIN",
    ) else {
        return;
    };
    let o = OpenOptions {
        preset: Some("attitude".into()),
        gaps: GapPolicy::Longest,
        ..OpenOptions::default()
    };
    let r = open(&p, &o).unwrap();
    assert_eq!(r.inputs, vec!["ATT.DesRoll", "ATT.DesPitch", "ATT.DesYaw"]);
    assert_eq!(r.outputs, vec!["ATT.Roll", "ATT.Pitch", "ATT.Yaw"]);
    assert!(r.dataset.channels.iter().all(|c| c.unit == "rad"));
    assert!(r.dataset.len() > 1000);
    // roll and pitch in radians (not degrees): below 1.2 rad (69°); degrees would be ~10–50
    for j in [0, 1, 3, 4] {
        let max = r.dataset.values.column(j).amax();
        assert!(max < 1.2, "channel {j} max {max} rad");
    }
    // the measured attitude follows the demand (correlations measured on this log: roll 0.49,
    // yaw 0.89; unrelated or misaligned channels would give about 0)
    let corr = |i: usize, j: usize| {
        let (a, b) = (r.dataset.values.column(i), r.dataset.values.column(j));
        let (ma, mb) = (a.mean(), b.mean());
        let cov: f64 = a
            .iter()
            .zip(b.iter())
            .map(|(x, y)| (x - ma) * (y - mb))
            .sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    };
    assert!(
        corr(0, 3) > 0.4,
        "roll follows desired roll: {}",
        corr(0, 3)
    );
    assert!(corr(2, 5) > 0.8, "yaw follows desired yaw: {}", corr(2, 5));
}

#[test]
fn attitude_preset_on_the_ulogs() {
    for name in ["sample.ulg", "sample_log_small.ulg"] {
        let Some(p) = shared("data_open/attitude_preset_on_the_ulogs", name) else {
            return;
        };
        let o = OpenOptions {
            preset: Some("attitude".into()),
            window: Window::All,
            ..OpenOptions::default()
        };
        let r = open(&p, &o).unwrap();
        assert_eq!(r.dataset.channels.len(), 6);
        assert_eq!(r.outputs[0], "vehicle_attitude.roll");
        assert!(r.dataset.values.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn flight_window_on_the_ulogs() {
    let o = OpenOptions {
        preset: Some("attitude".into()),
        ..OpenOptions::default()
    };
    // sample.ulg is a bench log: vehicle_status.arming_state never ARMED
    if let Some(p) = shared("data_open/flight_window_on_the_ulogs", "sample.ulg") {
        match open(&p, &o) {
            Err(e @ DataError::NotFlown { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("--window all"), "{msg}");
                assert!(msg.contains("vehicle_status.arming_state"), "{msg}");
            }
            other => panic!("expected NotFlown, got {other:?}"),
        }
    }
    // sample_log_small.ulg: armed from the start to 5.5 s, airborne 2.4–3.5 s
    let Some(p) = shared(
        "data_open/flight_window_on_the_ulogs",
        "sample_log_small.ulg",
    ) else {
        return;
    };
    let r = open(&p, &o).unwrap();
    assert!(
        (r.window.0 - 2.4).abs() < 0.1 && (r.window.1 - 3.5).abs() < 0.1,
        "{:?}",
        r.window
    );
    let kept = r.notes.iter().find(|n| n.starts_with("kept ")).unwrap();
    assert!(kept.contains("armed and airborne"), "{kept}");
    assert!(
        kept.contains("vehicle_land_detected landed false"),
        "{kept}"
    );
}

#[test]
fn window_flag_values_parse() {
    assert_eq!("all".parse::<Window>().unwrap(), Window::All);
    assert_eq!("flight".parse::<Window>().unwrap(), Window::Flight);
    assert_eq!(
        "mode:ALT_HOLD".parse::<Window>().unwrap(),
        Window::Mode("ALT_HOLD".into())
    );
    assert_eq!(
        "12.5..318".parse::<Window>().unwrap(),
        Window::Span {
            from: Some(12.5),
            to: Some(318.0)
        }
    );
    assert_eq!(
        "..90".parse::<Window>().unwrap(),
        Window::Span {
            from: None,
            to: Some(90.0)
        }
    );
    for bad in ["", "..", "mode:", "5..2", "a..b", "takeoff"] {
        assert!(bad.parse::<Window>().is_err(), "{bad}");
    }
    assert_eq!(OpenOptions::default().window, Window::Flight);
}

#[test]
fn constant_and_barely_varying_inputs_warn() {
    let mut text = String::from("time,u_const,u_small [rad],u_cv,u_ok [rad],y\n");
    for k in 0..200 {
        let t = k as f64 * 0.02;
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        text.push_str(&format!(
            "{t},1.5,{},{},{},{}\n",
            0.001 * s,
            100.0 + 0.1 * s,
            0.2 * s,
            (t * 3.0).sin()
        ));
    }
    let p = temp_csv("const.csv", &text);
    let o = opts(&["u_const", "u_small", "u_cv", "u_ok"], &["y"], 50.0);
    let r = open(&p, &o).unwrap();
    let w = |name: &str| r.warnings.iter().filter(|w| w.contains(name)).count();
    let constant = r.warnings.iter().find(|w| w.contains("u_const")).unwrap();
    assert!(constant.contains("constant or nearly so"), "{constant}");
    assert!(
        constant.contains("1e-6") && constant.contains("1e-9"),
        "{constant}"
    );
    let small = r.warnings.iter().find(|w| w.contains("u_small")).unwrap();
    assert!(small.contains("0.0087 rad (0.5°)"), "{small}");
    let cv = r.warnings.iter().find(|w| w.contains("u_cv")).unwrap();
    assert!(
        cv.contains("coefficient of variation") && cv.contains("< 0.01"),
        "{cv}"
    );
    assert_eq!(w("u_ok"), 0, "{:?}", r.warnings);
    assert_eq!(r.warnings.len(), 3, "{:?}", r.warnings);
    // the same checks apply to a dataset read as it is (identify on a dataset CSV)
    let d = mavid::data::csv::read_csv(&p, None).unwrap();
    let again = mavid::data::open::input_warnings(&d, &["u_const".to_string()]);
    assert_eq!(again.len(), 1);
}

#[test]
fn flight_window_trims_stretches_where_every_input_is_constant() {
    // the input holds 0 for 10 s, steps about for 5 s, then holds for 10 s
    let mut text = String::from("time,u,y\n");
    for k in 0..=250 {
        let t = k as f64 * 0.1;
        let u = if (10.0..15.0).contains(&t) {
            (t * 2.0).floor()
        } else {
            0.0
        };
        text.push_str(&format!("{t},{u},{}\n", t.sin()));
    }
    let p = temp_csv("trim.csv", &text);
    let r = open(&p, &opts(&["u"], &["y"], 10.0)).unwrap();
    // first change at 10 s (0 -> 20), last at 15 s (29 -> 0); 1 s kept around them
    assert!((r.window.0 - 9.0).abs() < 1e-6, "{:?}", r.window);
    assert!((r.window.1 - 16.0).abs() < 1e-6, "{:?}", r.window);
    assert!(
        r.notes
            .iter()
            .any(|n| n.starts_with("trimmed 9.0 s at the start")),
        "{:?}",
        r.notes
    );
    assert!(r.notes.iter().any(|n| n.contains("CSV log has no arming")));
    // `all` keeps everything, as before windows existed
    let mut o = opts(&["u"], &["y"], 10.0);
    o.window = Window::All;
    assert_eq!(open(&p, &o).unwrap().window, (0.0, 25.0));
}

#[test]
fn slow_channels_warn_with_both_rates() {
    let mut text = String::from("time,u,y\n");
    for k in 0..30 {
        let t = k as f64 / 2.7;
        text.push_str(&format!("{t},{},{}\n", k % 3, t.sin()));
    }
    let p = temp_csv("slow.csv", &text);
    let r = open(&p, &opts(&["u"], &["y"], 50.0)).unwrap();
    assert_eq!(
        r.warnings,
        vec![
            "u recorded at 2.7 Hz, resampled to 50 Hz: the dataset holds each value between samples; use --rate 2.5 or less",
            "y recorded at 2.7 Hz, resampled to 50 Hz: the dataset interpolates between samples; use --rate 2.5 or less",
        ]
    );
    assert!(open(&p, &opts(&["u"], &["y"], 2.5))
        .unwrap()
        .warnings
        .is_empty());
}

#[test]
fn attitude_preset_on_the_tlog_falls_back_to_nav_controller_output() {
    let Some(p) = shared(
        "data_open/attitude_preset_on_the_tlog_falls_back_to_nav_controller_output",
        "arducopter-dronekit-flight.tlog",
    ) else {
        return;
    };
    let o = OpenOptions {
        preset: Some("attitude".into()),
        rate: 5.0,
        gaps: GapPolicy::Longest,
        ..OpenOptions::default()
    };
    let r = open(&p, &o).unwrap();
    assert_eq!(r.inputs[0], "NAV_CONTROLLER_OUTPUT.nav_roll");
    assert_eq!(r.stats.crc_failures, 1314);
}

#[test]
fn flight_mode_window_on_the_dataflash_log() {
    let Some(p) = shared(
        "data_open/flight_mode_window_on_the_dataflash_log",
        "arducopter-3.3-30-3-2015_73.BIN",
    ) else {
        return;
    };
    let mut o = OpenOptions {
        preset: Some("attitude".into()),
        gaps: GapPolicy::Longest,
        window: Window::Mode("ALT_HOLD".into()),
        ..OpenOptions::default()
    };
    let r = open(&p, &o).unwrap();
    assert!(r.notes.iter().any(|n| n.starts_with("mode ALT_HOLD")));
    o.window = Window::Mode("AUTO".into());
    assert!(matches!(open(&p, &o), Err(DataError::ModeNotFound { .. })));
}

/// `--preset attitude` on a CSV: the names of a `fly` dataset, or those `import --preset
/// attitude` writes from a log (a header with units); a CSV with neither names what it
/// looks for.
#[test]
fn attitude_preset_on_csv_datasets() {
    let rows: String = (0..40)
        .map(|k| {
            let t = k as f64 * 0.05;
            let (a, b, c) = ((t * 3.0).sin(), (t * 2.0).cos(), t);
            format!("{t},{a},{b},{c},{},{},{}\n", 0.9 * a, 0.9 * b, c)
        })
        .collect();
    let fly = temp_csv(
        "fly-preset.csv",
        &format!("time,roll_cmd,pitch_cmd,yaw_cmd,roll,pitch,yaw\n{rows}"),
    );
    let imported = temp_csv(
        "import-preset.csv",
        &format!(
            "time,ATT.DesRoll [rad],ATT.DesPitch [rad],ATT.DesYaw [rad],ATT.Roll [rad],\
             ATT.Pitch [rad],ATT.Yaw [rad]\n{rows}"
        ),
    );
    let with_preset = OpenOptions {
        preset: Some("attitude".into()),
        ..opts(&[], &[], 20.0)
    };
    let o = open(&fly, &with_preset).unwrap();
    assert_eq!(o.inputs, vec!["roll_cmd", "pitch_cmd", "yaw_cmd"]);
    assert_eq!(o.outputs, vec!["roll", "pitch", "yaw"]);
    let o = open(&imported, &with_preset).unwrap();
    assert_eq!(o.inputs, vec!["ATT.DesRoll", "ATT.DesPitch", "ATT.DesYaw"]);
    assert_eq!(o.outputs, vec!["ATT.Roll", "ATT.Pitch", "ATT.Yaw"]);
    assert_eq!(o.dataset.len(), 40);
    let other = temp_csv("other-preset.csv", "time,u,y\n0,0,0\n1,1,1\n");
    match open(&other, &with_preset) {
        Err(e @ DataError::PresetUnavailable { .. }) => {
            assert!(e.to_string().contains("roll_cmd"), "{e}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_preset_leaves_out_the_axes_a_flight_held() {
    // A roll-only flight of a simulator: pitch and yaw setpoints and attitudes exactly 0.
    let rows: String = (0..40)
        .map(|k| {
            let t = k as f64 * 0.05;
            let a = (t * 3.0).sin();
            format!("{t},{a},-0,0,{},0,0\n", 0.9 * a)
        })
        .collect();
    let path = temp_csv(
        "held-axes.csv",
        &format!("time,roll_cmd,pitch_cmd,yaw_cmd,roll,pitch,yaw\n{rows}"),
    );
    let with_preset = OpenOptions {
        preset: Some("attitude".into()),
        ..opts(&[], &[], 20.0)
    };
    let loaded = mavid::job::Source::new(&path, with_preset.clone())
        .load()
        .unwrap();
    assert_eq!(loaded.inputs, vec!["roll_cmd"]);
    assert_eq!(loaded.outputs, vec!["roll"]);
    let said: Vec<&String> = loaded
        .warnings
        .iter()
        .filter(|w| w.contains("left out"))
        .collect();
    assert_eq!(said.len(), 2, "{:?}", loaded.warnings);
    assert!(said[0].contains("`pitch_cmd` → `pitch`"), "{said:?}");
    // The reader's "does not vary" warnings for the left-out inputs are said by these.
    assert_eq!(loaded.warnings.len(), 2, "{:?}", loaded.warnings);
    // Channels named by the user are kept as named (the identification then says which one
    // is constant), and a pair whose attitude moves stays.
    let named = mavid::job::Source::new(
        &path,
        opts(&["roll_cmd", "pitch_cmd"], &["roll", "pitch"], 20.0),
    )
    .load()
    .unwrap();
    assert_eq!(named.outputs, vec!["roll", "pitch"]);
    let moving: String = (0..40)
        .map(|k| {
            let t = k as f64 * 0.05;
            let a = (t * 3.0).sin();
            format!("{t},{a},0,0,{},{},0\n", 0.9 * a, 0.01 * a)
        })
        .collect();
    let path = temp_csv(
        "pitch-moves.csv",
        &format!("time,roll_cmd,pitch_cmd,yaw_cmd,roll,pitch,yaw\n{moving}"),
    );
    let loaded = mavid::job::Source::new(&path, with_preset).load().unwrap();
    assert_eq!(loaded.outputs, vec!["roll", "pitch"]);
}
