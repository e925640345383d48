//! `router`: a Zenoh router for routed deployments (see `router --help`).
//! The command is in `dlga::cli::router`; this file only sets up logging.

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::router::{run_router, RouterArgs};

#[tokio::main(flavor = "multi_thread")]
async fn main() -> ExitCode {
    dlga::cli::logging::init("info,zenoh=warn");
    match run_router(RouterArgs::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("router: {e}");
            ExitCode::FAILURE
        }
    }
}
