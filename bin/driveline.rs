//! `driveline`: simulate, frequency response, modes, spectra and shaft constants of a driveline.

use clap::Parser;

// The simulations' many small allocations cost a tenth less CPU with mimalloc than with glibc's
// malloc (docs/guide/benchmarks.md#solver-speed).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    dlga::cli::exit_code(dlga::cli::driveline::run(dlga::cli::driveline::Cli::parse()))
}
