//! `driveline`: simulate, frequency response, modes, spectra and shaft constants of a driveline.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = dlga::cli::driveline::Cli::parse();
    match dlga::cli::driveline::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
