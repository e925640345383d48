//! # dlga-ga: the genetic algorithm and what it minimises, without I/O
//!
//! Encodings, operators, islands, topologies and migration. The GA hands out batches of genomes
//! and takes back their fitness through [`evaluate`]; it does not know who computed them. With a
//! seed it is deterministic.
//!
//! - [`problem`]: what the GA minimises ([`problem::Problem`]): the standard test functions and
//!   the driveline problem over the model of `dlga-model`; several objectives at once
//!   ([`problem::MultiProblem`]) and the multi-objective test problems ZDT1-3 and DTLZ2.
//! - [`project`]: the one loader of project files (model tables and `[problem]`, `[ga]`,
//!   `[islands]`), used by every command.
//! - [`sensitivity`]: one-at-a-time and Morris screening of model parameters, on the same batch
//!   evaluators as the GA.
//! - [`config`]: the `[ga]` and `[islands]` tables.
//! - [`encoding`]: real or binary (plain or Gray) genomes.
//! - [`selection`], [`crossover`], [`mutation`], [`bounds`]: the operators.
//! - [`island`]: one island's population and generation step (elitism, penalty for failures).
//! - [`topology`], [`policies`], [`migration`]: who sends migrants to whom, which leave, which
//!   they replace.
//! - [`termination`]: when a run stops.
//! - [`cache`]: the run's fitness cache.
//! - [`split`]: the parts of a checkpoint that grow with the run (cache, history), stored apart.
//! - [`archipelago`]: N islands and the generation loop around one [`evaluate::BatchEvaluator`].
//! - [`pareto`]: Pareto dominance (constrained), non-dominated sorting, crowding distance, the
//!   archive of the non-dominated set and the hypervolume.
//! - [`nsga2`]: NSGA-II on one population with the operators above, and a driver of N
//!   generations through a [`evaluate::BatchEvaluator`].
//! - [`pareto_archipelago`]: N NSGA-II islands (`[ga] algorithm = "nsga2"`) with migration of
//!   non-dominated members, the run's archive and its hypervolume per generation.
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
pub mod nsga2;
pub mod pareto;
pub mod pareto_archipelago;
pub mod policies;
pub mod pool;
pub mod problem;
pub mod project;
pub mod records;
pub mod selection;
pub mod sensitivity;
pub mod split;
pub mod termination;
pub mod topology;

pub use archipelago::{Archipelago, Checkpoint, StepError};
pub use config::{Algorithm, GaConfig, IslandsConfig};
pub use evaluate::{BatchEvaluator, EvalRequest};
pub use pareto_archipelago::{ParetoArchipelago, ParetoCheckpoint, ParetoRecord, ParetoResult};
pub use pool::ThreadPoolEvaluator;
pub use records::{GenerationRecord, IslandRecord, RunResult};
pub use split::{Known, SplitCheckpoint};
pub use termination::StopReason;
