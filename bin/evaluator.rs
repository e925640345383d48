//! `evaluator`: computes fitness for a dlga coordinator over Zenoh (see `evaluator --help`).
//! The bus work is in `dlga::bus::cli`; this file only plugs in the project's problem builder.

use std::process::ExitCode;

use clap::Parser;
use dlga::bus::cli::{run_evaluator, EvaluatorArgs};
use dlga::bus::evaluator::toml_builder;

#[tokio::main(flavor = "multi_thread")]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = EvaluatorArgs::parse();
    match run_evaluator(args, toml_builder(dlga::problem::build)).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evaluator: {e}");
            ExitCode::FAILURE
        }
    }
}
