//! A check that cannot run here (no shared data, no Python with pymavlink, no Chromium, no
//! util-linux `script`) says so instead of passing quietly. Included by the test files that
//! need it with `#[path = "common/skip.rs"] mod skip;`.
//!
//! - `MAVID_SKIP_LOG=file`: each skip appends the line `<test>\t<reason>` to `file`
//!   (`scripts/test` reads it for its summary).
//! - `MAVID_REQUIRE_ALL=1`: a skip is a failure (a machine that has everything must run
//!   everything; `.ci/run` sets it there).

use std::io::Write;

/// Record that `test` could not run because of `reason`, then the caller returns. Prints
/// `SKIP <test>: <reason>` and appends `<test>\t<reason>` to `$MAVID_SKIP_LOG` when set; panics
/// instead under `MAVID_REQUIRE_ALL=1`.
pub fn skip(test: &str, reason: &str) {
    // one line, and no tab inside the reason: the log is one `test\treason` per line
    let reason = reason.split_whitespace().collect::<Vec<_>>().join(" ");
    if std::env::var("MAVID_REQUIRE_ALL").as_deref() == Ok("1") {
        panic!("{test} is required (MAVID_REQUIRE_ALL=1) but could not run: {reason}");
    }
    println!("SKIP {test}: {reason}");
    if let Some(log) = std::env::var_os("MAVID_SKIP_LOG") {
        // one write of one line in append mode: parallel tests do not interleave their lines
        let line = format!("{test}\t{reason}\n");
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .and_then(|mut f| f.write_all(line.as_bytes()))
            .unwrap_or_else(|e| {
                panic!(
                    "cannot record the skip of {test} in MAVID_SKIP_LOG={}: {e}",
                    log.to_string_lossy()
                )
            });
    }
}
