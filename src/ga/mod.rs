//! The genetic algorithm, without I/O: encodings, operators, islands, topologies and migration.
//! It hands out batches of genomes and takes back their fitness through [`evaluate`]; it does not
//! know who computed them. With a seed it is deterministic.
//!
//! - [`config`]: the `[ga]` and `[islands]` tables.
//! - [`encoding`]: real or binary (plain or Gray) genomes.
//! - [`selection`], [`crossover`], [`mutation`], [`bounds`]: the operators.
//! - [`island`]: one island's population and generation step (elitism, penalty for failures).
//! - [`topology`], [`migration`]: who sends migrants to whom, which leave, which they replace.
//! - [`termination`]: when a run stops.
//! - [`cache`]: the run's fitness cache.
//! - [`archipelago`]: N islands and the generation loop around one [`evaluate::BatchEvaluator`].
//! - [`records`]: per island and generation statistics, and the result (serde, no file I/O).
//! - [`pool`]: a thread-pool [`evaluate::BatchEvaluator`] for local runs.

pub mod archipelago;
pub mod bounds;
pub mod cache;
pub mod config;
pub mod crossover;
pub mod encoding;
pub mod evaluate;
pub mod island;
pub mod migration;
pub mod mutation;
pub mod pool;
pub mod records;
pub mod selection;
pub mod termination;
pub mod topology;

pub use archipelago::{Archipelago, Checkpoint, StepError};
pub use config::{GaConfig, IslandsConfig};
pub use evaluate::{BatchEvaluator, EvalRequest};
pub use pool::ThreadPoolEvaluator;
pub use records::{GenerationRecord, IslandRecord, RunResult};
pub use termination::StopReason;
