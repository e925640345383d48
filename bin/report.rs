//! `report`: writes REPORT.md from the output directory of scripts/reproduce-paper.sh.

use clap::Parser;

fn main() -> std::process::ExitCode {
    dlga::cli::exit_code(dlga::cli::report::run(dlga::cli::report::Cli::parse()))
}
