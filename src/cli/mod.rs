//! Command-line front ends' shared code (an outer layer: files, terminal output): the `driveline`
//! command's subcommands and the writers of CSV, JSON and plots that every command uses.

pub mod coordinator;
pub mod dashboard;
pub mod driveline;
pub mod evaluator;
pub mod figures;
pub mod logging;
pub mod output;
pub mod report;
pub mod run_status;
