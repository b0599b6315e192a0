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
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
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
