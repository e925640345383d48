//! # dlga: a distributed genetic-algorithm optimiser for driveline clonk and shuffle
//!
//! A vehicle driveline is modelled as a chain of lumped inertias, springs, gear ratios, lashes and
//! distributed (travelling-wave) shafts; a genetic algorithm, spread over islands and over evaluator
//! processes on the Zenoh bus, chooses the design parameters that minimise an NVH objective.
//!
//! ## Layout (a Cargo workspace whose crates are the layers, inner to outer)
//! - `dlga-model` ([`model`]): driveline physics, pure and synchronous: the component chain read
//!   from TOML and validated, derived shaft constants, time-domain simulation, frequency response,
//!   natural frequencies, spectra and objectives.
//! - `dlga-ga` ([`ga`], with [`problem`], [`project`] and [`sensitivity`]): the genetic algorithm
//!   without I/O (generational islands, and NSGA-II islands for several objectives), what it
//!   minimises (the standard and multi-objective test functions, the driveline problem), the one
//!   project-file loader, and sensitivity screening. It hands out batches of genomes and takes
//!   back their fitness.
//! - `dlga-bus` ([`bus`]): Zenoh: key expressions, wire messages, the coordinator's dispatcher,
//!   the evaluator node, migrants between coordinator processes.
//! - `dlga-plot` ([`plot`]): PNG figures with an embedded font.
//! - this crate: [`cli`], the commands' code (arguments, files written, progress, tables on
//!   stdout), one file per command (`pareto` is the coordinator's run of several objectives);
//!   `bin/` holds the thin binaries (`driveline`, `coordinator`, `evaluator`, `router`,
//!   `dashboard`, `report`, `ga-quality`).
//!
//! Cargo enforces the picture: the model and GA crates have neither zenoh nor tokio in their
//! dependency tree. This crate re-exports the layers under short names for the commands and the
//! system tests in `tests/`.

pub use dlga_bus as bus;
pub use dlga_ga as ga;
pub use dlga_ga::{problem, project, sensitivity};
pub use dlga_model as model;
pub use dlga_plot as plot;

pub mod cli;
