//! `evaluator`: computes fitness for a dlga coordinator over Zenoh (see `evaluator --help`).
//! The command is in `dlga::cli::evaluator`; this file only sets up logging.

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::evaluator::{project_builder, run_evaluator, EvaluatorArgs};

// The simulations' many small allocations cost a tenth less CPU with mimalloc than with glibc's
// malloc (docs/guide/benchmarks.md#solver-speed).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Zenoh's runtimes are chosen from the environment, which is set before any thread starts. The
// node's async work (the fetch and send tasks) is light and serial, and the simulations run on
// their own threads: it runs on Zenoh's one worker, beside the messages it takes and sends.
fn main() -> ExitCode {
    if let Err(e) = dlga_bus::session::choose_zenoh_runtime() {
        eprintln!("evaluator: {e}");
        return ExitCode::FAILURE;
    }
    dlga_bus::session::block_on_zenoh_runtime(run_command())
}

async fn run_command() -> ExitCode {
    dlga::cli::logging::init("info,zenoh=warn");
    let args = EvaluatorArgs::parse();
    match run_evaluator(args, project_builder()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evaluator: {e}");
            ExitCode::FAILURE
        }
    }
}
