//! The `mavid` command: parse flags, set up tracing, hand over to [`mavid::cli::run`].

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = mavid::cli::Cli::parse();
    mavid::cli::init_tracing(cli.verbose, cli.quiet);
    match mavid::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
