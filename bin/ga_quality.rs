//! `ga-quality`: the GA quality benchmark (median best fitness over seeds; `--suite` for every
//! standard function against the peers). The code is in `dlga::cli::ga_quality`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    dlga::cli::exit_code(dlga::cli::ga_quality::run(
        dlga::cli::ga_quality::Cli::parse(),
    ))
}
