//! `evaluator`: computes fitness for a dlga coordinator over Zenoh (see `evaluator --help`).
//! The command is in `dlga::cli::evaluator`; this file only sets up logging.

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::evaluator::{project_builder, run_evaluator, EvaluatorArgs};

// The simulations' many small allocations cost a tenth less CPU with mimalloc than with glibc's
// malloc (docs/guide/benchmarks.md#solver-speed).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Zenoh's runtimes are chosen from the environment, which is set before any thread starts.
fn main() -> ExitCode {
    if let Err(e) = dlga_bus::session::choose_zenoh_runtime() {
        eprintln!("evaluator: {e}");
        return ExitCode::FAILURE;
    }
    run_command()
}

// One worker: the node's async work (the fetch and send tasks) is light and serial, and the
// simulations run on their own threads; a second worker only woke beside them (two evaluator
// processes on 2 cores, scripts/bench-distributed.sh 150 4, alternated: 3.26 to 3.74 s against
// 3.47 to 3.82 s with two).
#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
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
