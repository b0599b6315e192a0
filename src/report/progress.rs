//! Progress bars for long work (identification on large data, flights, reports), wrapping
//! indicatif.
//!
//! A [`Progress`] draws on stderr only when stderr is a terminal and `--quiet` was not given;
//! otherwise it is hidden and every method is a cheap no-op, so scripts, pipes, CI logs and
//! `--json` output stay clean. Use [`Progress::println`] instead of `eprintln!` while a bar is
//! shown, so the line does not tear the bar.
//!
//! ```
//! use mavid::report::progress::Progress;
//! let quiet = true; // from the global `--quiet` flag
//! let p = Progress::bar(1_000, "identifying", quiet);
//! for _ in 0..1_000 {
//!     p.inc(1);
//! }
//! p.finish("identified");
//! assert!(p.is_hidden());
//! ```

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Whether a progress display should be drawn: only on a terminal and never with `--quiet`.
pub fn should_draw(quiet: bool, stderr_is_terminal: bool) -> bool {
    !quiet && stderr_is_terminal
}

/// A progress bar or spinner on stderr that hides itself when it should not be seen.
#[derive(Debug, Clone)]
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    fn target(quiet: bool) -> ProgressDrawTarget {
        if should_draw(quiet, std::io::stderr().is_terminal()) {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        }
    }

    /// A bar of `total` steps labelled `message`, with elapsed time, count and time left:
    /// `identifying [00:00:03] ████████░░░░ 812/1000 (eta 1s)`.
    pub fn bar(total: u64, message: impl Into<String>, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), Self::target(quiet));
        let style = ProgressStyle::with_template(
            "{msg:>14} [{elapsed_precise}] {wide_bar:.cyan/blue} {human_pos}/{human_len} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("█▉▊▋▌▍▎▏ ");
        bar.set_style(style);
        bar.set_message(message.into());
        Self { bar }
    }

    /// A bar measured in seconds of a timed activity (e.g. a flight phase): `total_s` seconds;
    /// advance it with [`Progress::set_seconds`]. Shows the message (phase, link quality).
    pub fn timed(total_s: f64, message: impl Into<String>, quiet: bool) -> Self {
        let total_ms = (total_s.max(0.0) * 1000.0).round() as u64;
        let bar = ProgressBar::with_draw_target(Some(total_ms.max(1)), Self::target(quiet));
        let style = ProgressStyle::with_template(
            "[{elapsed_precise}] {bar:30.cyan/blue} {percent:>3}% {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("█▉▊▋▌▍▎▏ ");
        bar.set_style(style);
        bar.set_message(message.into());
        bar.enable_steady_tick(Duration::from_millis(250));
        Self { bar }
    }

    /// A spinner for work of unknown length, ticking on its own every 100 ms.
    pub fn spinner(message: impl Into<String>, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(None, Self::target(quiet));
        let style = ProgressStyle::with_template("{spinner} {msg} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_spinner());
        bar.set_style(style);
        bar.set_message(message.into());
        bar.enable_steady_tick(Duration::from_millis(100));
        Self { bar }
    }

    /// A progress that is never drawn (for library callers that have no terminal).
    pub fn hidden() -> Self {
        Self {
            bar: ProgressBar::hidden(),
        }
    }

    /// True when nothing is drawn (quiet, not a terminal, or [`Progress::hidden`]).
    pub fn is_hidden(&self) -> bool {
        self.bar.is_hidden()
    }

    /// Advance by `n` steps.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    /// Set the position to `pos` steps.
    pub fn set_position(&self, pos: u64) {
        self.bar.set_position(pos);
    }

    /// Set the length of a bar whose total grows while it runs.
    pub fn set_length(&self, total: u64) {
        self.bar.set_length(total);
    }

    /// Current position in steps (milliseconds for [`Progress::timed`]).
    pub fn position(&self) -> u64 {
        self.bar.position()
    }

    /// For [`Progress::timed`]: set the elapsed time of the activity in seconds.
    pub fn set_seconds(&self, seconds: f64) {
        self.bar
            .set_position((seconds.max(0.0) * 1000.0).round() as u64);
    }

    /// Replace the message (e.g. `excite · loss 0.3 % · 249.8 Hz`).
    pub fn set_message(&self, message: impl Into<String>) {
        self.bar.set_message(message.into());
    }

    /// Print a line on stderr above the bar. A hidden bar prints nothing, so lines that must
    /// always be seen belong in `tracing` or the command's own output instead.
    pub fn println(&self, line: impl AsRef<str>) {
        self.bar.println(line);
    }

    /// Stop and leave the bar on screen with `message`.
    pub fn finish(&self, message: impl Into<String>) {
        self.bar.finish_with_message(message.into());
    }

    /// Stop and remove the bar from the screen.
    pub fn clear(&self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawn_only_on_a_terminal_without_quiet() {
        assert!(should_draw(false, true));
        assert!(!should_draw(true, true));
        assert!(!should_draw(false, false));
        assert!(!should_draw(true, false));
    }

    #[test]
    fn quiet_bars_are_hidden_but_count() {
        let p = Progress::bar(10, "work", true);
        assert!(p.is_hidden());
        p.inc(3);
        p.inc(4);
        assert_eq!(p.position(), 7);
        let t = Progress::timed(2.5, "excite", true);
        t.set_seconds(1.25);
        assert_eq!(t.position(), 1250);
        t.clear();
        assert!(Progress::spinner("wait", true).is_hidden());
    }
}
