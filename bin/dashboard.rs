//! `dashboard`: a live web page of every run on the Zenoh bus (see `dashboard --help`). The
//! command is in `dlga::cli::dashboard`; this file only sets up logging.

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::dashboard::{run_dashboard, DashboardArgs};

#[tokio::main(flavor = "multi_thread")]
async fn main() -> ExitCode {
    dlga::cli::logging::init("info,zenoh=warn");
    match run_dashboard(DashboardArgs::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dashboard: {e:#}");
            ExitCode::FAILURE
        }
    }
}
