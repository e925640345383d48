//! `coordinator`: runs the GA's islands and has their individuals evaluated over Zenoh, by
//! local evaluator threads and by any `evaluator` processes that connect (see `--help`).

use std::process::ExitCode;

use clap::Parser;
use dlga::cli::coordinator::{run, Args};

// The simulations' many small allocations cost a tenth less CPU with mimalloc than with glibc's
// malloc (docs/guide/benchmarks.md#solver-speed).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Zenoh's runtimes are chosen from the environment, which is set before any thread starts.
fn main() -> ExitCode {
    if let Err(e) = dlga_bus::session::choose_zenoh_runtime() {
        eprintln!("coordinator: {e}");
        return ExitCode::FAILURE;
    }
    run_command()
}

// One worker: the coordinator's own async work (work replies, the dispatcher behind its mutex,
// the ticker, Zenoh's hand-offs) is light and serial, while the GA runs on a blocking thread and
// the simulations on the evaluators' threads; a second worker only added wake-ups between the
// two (the paper run: a quarter fewer context switches, system time 3.8 to 4.7 % of user instead
// of 5.0 to 6.7 %, docs/guide/benchmarks.md#solver-speed).
#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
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
