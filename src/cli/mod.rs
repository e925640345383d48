//! Command-line front ends' shared code (an outer layer: files, terminal output): the `driveline`
//! command's subcommands and the writers of CSV, JSON and plots that every command uses.

mod checkpoints;
pub mod coordinator;
pub mod dashboard;
pub mod driveline;
pub mod evaluator;
pub mod figures;
pub mod ga_quality;
pub mod logging;
pub mod output;
pub mod pareto;
pub mod report;
pub mod router;
pub mod run_status;

/// The exit status of a synchronous command: success, or the error with its causes on stderr
/// and failure (the one ending the `driveline`, `report` and `ga-quality` binaries share).
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
