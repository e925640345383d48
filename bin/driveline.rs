//! `driveline`: simulate, frequency response, modes, spectra and shaft constants of a driveline.

use clap::Parser;

fn main() -> std::process::ExitCode {
    dlga::cli::exit_code(dlga::cli::driveline::run(dlga::cli::driveline::Cli::parse()))
}
