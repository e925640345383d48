//! `coordinator`: runs the GA's islands and has their individuals evaluated over Zenoh, by
//! local evaluator threads and by any `evaluator` processes that connect (see `--help`).

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::coordinator::{run, Args};

// The simulations' many small allocations cost a tenth less CPU with mimalloc than with glibc's
// malloc (docs/guide/benchmarks.md#solver-speed).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Zenoh's runtimes are chosen from the environment, which is set before any thread starts. The
// coordinator's own async work (work replies, the dispatcher behind its mutex, the ticker) is
// light and serial, while the GA runs on a blocking thread and the simulations on the evaluators'
// threads: it runs on Zenoh's one worker, beside the messages it takes and sends (a second
// worker only added wake-ups: docs/guide/benchmarks.md#solver-speed).
fn main() -> ExitCode {
    if let Err(e) = dlga_bus::session::choose_zenoh_runtime() {
        eprintln!("coordinator: {e}");
        return ExitCode::FAILURE;
    }
    dlga_bus::session::block_on_zenoh_runtime(run_command())
}

async fn run_command() -> ExitCode {
    dlga::cli::logging::init("warn");
    match run(Args::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: {e:#}");
            ExitCode::FAILURE
        }
    }
}
