//! Opens the report in headless Chromium and checks the screenshot is a real page: mostly white
//! background, but with plenty of drawn pixels in many colours spread down the page.
//!
//! Skips when no Chromium is installed (`common/skip.rs`: logged to `MAVID_SKIP_LOG`, a failure
//! under `MAVID_REQUIRE_ALL=1`). `MAVID_CHROMIUM` names the binary;
//! `MAVID_KEEP_SCREENSHOT=path.png` keeps the screenshot and `MAVID_KEEP_REPORT=path.html` the
//! page, for a human to look at.

mod report_common;
#[path = "common/skip.rs"]
mod skip;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavid::report::{write_report, ReportOptions};

fn find_chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("MAVID_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for name in [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Run Chromium headless on `html`, writing `png`. Gives up after 90 s.
fn screenshot(chromium: &Path, html: &Path, png: &Path, profile: &Path) -> Result<(), String> {
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", png.display()))
        .arg("--window-size=1280,4000")
        .arg(format!("file://{}", html.display()))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", chromium.display()))?;
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if start.elapsed() > Duration::from_secs(90) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err("chromium did not finish within 90 s".into());
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => return Err(e.to_string()),
        }
    }
    if png.is_file() {
        Ok(())
    } else {
        let mut err = String::new();
        if let Some(mut s) = child.stderr.take() {
            use std::io::Read;
            let _ = s.read_to_string(&mut err);
        }
        Err(format!("chromium wrote no screenshot; stderr:\n{err}"))
    }
}

struct Stats {
    width: usize,
    height: usize,
    non_white_fraction: f64,
    distinct_colours: usize,
    bands_with_ink: usize,
    bands: usize,
    coloured_pixels: usize,
}

fn analyse(png_path: &Path) -> Stats {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(png_path).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    let mut non_white = 0usize;
    let mut coloured = 0usize;
    let mut colours = std::collections::HashSet::new();
    let band = 200;
    let bands = h.div_ceil(band);
    let mut band_ink = vec![0usize; bands];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * channels;
            let (r, g, b) = if channels >= 3 {
                (buf[i], buf[i + 1], buf[i + 2])
            } else {
                (buf[i], buf[i], buf[i])
            };
            if r < 245 || g < 245 || b < 245 {
                non_white += 1;
                band_ink[y / band] += 1;
            }
            let max = r.max(g).max(b) as i32;
            let min = r.min(g).min(b) as i32;
            if max - min > 60 {
                coloured += 1;
            }
            colours.insert((r >> 3, g >> 3, b >> 3));
        }
    }
    Stats {
        width: w,
        height: h,
        non_white_fraction: non_white as f64 / (w * h) as f64,
        distinct_colours: colours.len(),
        bands_with_ink: band_ink.iter().filter(|n| **n > w).count(),
        bands,
        coloured_pixels: coloured,
    }
}

#[test]
fn report_renders_in_headless_chromium() {
    let Some(chromium) = find_chromium() else {
        skip::skip(
            "report_screenshot/report_renders_in_headless_chromium",
            "no chromium found (install Debian's `chromium` or set MAVID_CHROMIUM)",
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("mavid-report-shot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let html = dir.join("report.html");
    write_report(
        &report_common::sample_input(false),
        &ReportOptions {
            html_path: html.clone(),
            svg_dir: None,
        },
    )
    .unwrap();
    let png_path = dir.join("shot.png");
    if let Err(e) = screenshot(&chromium, &html, &png_path, &dir.join("profile")) {
        panic!("{e}");
    }
    if let Ok(keep) = std::env::var("MAVID_KEEP_REPORT") {
        std::fs::copy(&html, keep).unwrap();
    }
    if let Ok(keep) = std::env::var("MAVID_KEEP_SCREENSHOT") {
        std::fs::copy(&png_path, keep).unwrap();
    }
    let s = analyse(&png_path);
    println!(
        "screenshot {}x{}: {:.1} % non-white, {} colours, {} coloured pixels, ink in {}/{} bands",
        s.width,
        s.height,
        100.0 * s.non_white_fraction,
        s.distinct_colours,
        s.coloured_pixels,
        s.bands_with_ink,
        s.bands
    );
    assert_eq!((s.width, s.height), (1280, 4000));
    // A blank page is 0 % non-white; a page that failed to lay out is a few % at the top.
    assert!(s.non_white_fraction > 0.03, "page looks blank");
    assert!(
        s.non_white_fraction < 0.6,
        "page is mostly dark: broken styling?"
    );
    assert!(s.distinct_colours > 50, "too few colours: plots missing?");
    // The coloured lines of the plots (blue, vermillion, green, ...).
    assert!(s.coloured_pixels > 5_000, "no coloured plot lines");
    // Content all the way down the 4000 px viewport, not just a header.
    assert!(
        s.bands_with_ink * 10 >= s.bands * 8,
        "large empty stretches"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
