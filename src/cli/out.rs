//! The one stdout writer of the command line. Results go to stdout through [`say!`] and
//! [`print_out`]; when the reader goes away (`mavid ... | head`), the rest of the output is
//! dropped quietly and the command carries on to its end (a flight still ends in its level
//! hold and keeps its files) instead of panicking on the broken pipe.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// Set once stdout has been found closed.
static CLOSED: AtomicBool = AtomicBool::new(false);

/// While `Some`, a copy of everything written to stdout (`bench --results`).
static CAPTURE: Mutex<Option<String>> = Mutex::new(None);

/// Start keeping a copy of the results written to stdout.
pub fn start_capture() {
    *CAPTURE.lock().unwrap_or_else(|p| p.into_inner()) = Some(String::new());
}

/// Stop keeping a copy; returns what was written since [`start_capture`].
pub fn take_capture() -> String {
    CAPTURE
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .take()
        .unwrap_or_default()
}

/// Write `text` to stdout and flush; nothing once stdout is closed. Errors other than a
/// closed pipe are returned.
pub fn print_out(text: &str) -> anyhow::Result<()> {
    Ok(write_out(text)?)
}

fn write_out(text: &str) -> std::io::Result<()> {
    if let Some(c) = CAPTURE.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
        c.push_str(text);
    }
    if CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        other => other,
    }
}

/// Write one formatted line to stdout (see [`print_out`]); a write error other than a closed
/// pipe is reported once on stderr.
pub fn line(args: std::fmt::Arguments) {
    let mut text = args.to_string();
    text.push('\n');
    if let Err(e) = write_out(&text) {
        if !CLOSED.swap(true, Ordering::Relaxed) {
            eprintln!("error: cannot write to stdout: {e}");
        }
    }
}

/// Print a line of results to stdout ([`line`]): `say!("{} samples", n)`.
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::cli::out::line(format_args!($($arg)*))
    };
}
pub(crate) use say;
