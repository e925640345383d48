//! # dlga: a distributed genetic-algorithm optimiser for driveline clonk and shuffle
//!
//! A vehicle driveline is modelled as a chain of lumped inertias, springs, gear ratios, lashes and
//! distributed (travelling-wave) shafts; a genetic algorithm, spread over islands and over evaluator
//! processes on the Zenoh bus, chooses the design parameters that minimise an NVH objective.
//!
//! ## Layout (inner to outer; an inner layer never imports an outer one)
//! - [`model`]: driveline physics, pure and synchronous: the component chain read from TOML and
//!   validated, derived shaft constants, time-domain simulation, frequency response, natural
//!   frequencies, spectra and objectives from a trace.
//! - [`problem`]: what the GA minimises: named bounded variables and `evaluate(genes) -> fitness`;
//!   the driveline problem and the standard test functions.
//! - [`ga`]: the genetic algorithm without I/O: encodings, operators, islands, topologies, migration.
//!   It hands out batches of genomes and takes back their fitness ([`ga::evaluate`]).
//! - [`sensitivity`]: one-at-a-time and Morris screening of model parameters, without I/O, handing
//!   its designs to the same batch evaluators as the GA.
//! - [`config`]: splits one project TOML file into its model, problem, GA and island tables.
//! - [`bus`]: Zenoh: key expressions, wire messages, the coordinator's dispatcher, the evaluator loop.
//! - [`plot`]: PNG figures (line plots and bar charts with an embedded font, so no system fonts
//!   are needed).
//! - [`cli`]: the commands' code (arguments, files written, progress, tables on stdout).
//! - `bin/`: thin command-line front ends (`driveline`, `coordinator`, `evaluator`, `ga-quality`).

pub mod bus;
pub mod cli;
pub mod config;
pub mod ga;
pub mod model;
pub mod plot;
pub mod problem;
pub mod sensitivity;
