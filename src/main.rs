//! The `mavid` command: parse flags, set up tracing, hand over to [`cli::run`].

use clap::Parser;

mod cli;

fn main() -> std::process::ExitCode {
    one_malloc_arena();
    let cli = cli::Cli::parse();
    cli::init_tracing(cli.verbose, cli.quiet);
    match cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", message(&err));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, joined by ": " as `{:#}` does, leaving out a cause whose text the
/// message already ends with (an error that prints its source, as "cannot read F: {source}"
/// does, would otherwise show it twice).
fn message(err: &anyhow::Error) -> String {
    let mut out = err.to_string();
    for cause in err.chain().skip(1) {
        let c = cause.to_string();
        if !out.ends_with(&c) {
            out.push_str(": ");
            out.push_str(&c);
        }
    }
    out
}

/// One malloc arena for every thread. glibc gives each thread that allocates its own arena and
/// keeps what a thread frees in that thread's arena: when the identification's phases run on
/// different threads (the model's evaluation beside the linear baseline, rayon's workers), the
/// process holds every phase's buffers at once. With one arena a freed buffer is reused by the
/// next phase whatever thread runs it (measured on the 150,000-sample benchmark file: peak
/// memory 85 → 55 MiB, no slower; small allocations still come from per-thread caches).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn one_malloc_arena() {
    // SAFETY: `mallopt` only sets an allocator parameter; it is called before any other
    // thread exists and its result (0 when refused) needs no handling: the default stays.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn one_malloc_arena() {}

#[cfg(test)]
mod tests {
    use super::message;

    #[derive(Debug)]
    struct Inner;
    impl std::fmt::Display for Inner {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("no such file")
        }
    }
    impl std::error::Error for Inner {}

    #[derive(Debug)]
    struct Outer(Inner);
    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "cannot read a.csv: {}", self.0)
        }
    }
    impl std::error::Error for Outer {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_cause_the_message_already_shows_is_not_repeated() {
        let err = anyhow::Error::new(Outer(Inner)).context("loading a.csv");
        assert_eq!(
            message(&err),
            "loading a.csv: cannot read a.csv: no such file"
        );
        let plain = anyhow::Error::new(Inner).context("loading b.csv");
        assert_eq!(message(&plain), "loading b.csv: no such file");
    }
}
