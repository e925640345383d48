//! N islands and the generation loop. Each generation every island breeds its offspring from its
//! own random stream; the offspring of all islands are looked up in the run's fitness cache and
//! the rest go out as ONE batch of [`EvalRequest`]s (keyed island, generation, index); the results
//! come back in request order, failed ones get the penalty, the islands form their next
//! populations, and every `interval` generations migrants move along the topology. Nothing in a
//! generation depends on who evaluated what or how fast, so a seeded run is deterministic.
//!
//! Two ways to drive it: [`Archipelago::run`] with a [`BatchEvaluator`] and a per-generation
//! callback, or, for an asynchronous caller, [`Archipelago::begin_generation`] (the batch to
//! evaluate) and [`Archipelago::finish_generation`] (its fitness, in request order).
//!
//! An archipelago may host only some of its islands ([`Archipelago::host_only`]): the others are
//! run by other processes with the same configuration, and their emigrants arrive through a
//! [`MigrantExchange`] that the caller supplies (the bus layer moves them; nothing here does I/O).
//! Every island draws only from its own stream, when it breeds and when it chooses emigrants or the
//! places immigrants take, so a hosted island evolves exactly as it does in a one-process run once
//! it is given the same immigrants.
//!
//! Between generations the whole state can be taken as a [`Checkpoint`] (serde) and a run resumed
//! from it with the same configuration; the resumed run continues exactly as the original would
//! have. Fitness values may be infinite (the default failure penalty) and statistics NaN, so store
//! checkpoints in a format that keeps non-finite floats (bincode does; plain JSON does not).

use super::cache::{FitnessCache, GenesKey, Lookup};
use super::config::{GaConfig, IslandsConfig};
use super::evaluate::{BatchEvaluator, EvalRequest};
use super::island::{Breeding, Island, Member};
use super::migration::{Emigrants, ExchangeError, MigrantExchange, Migration, Move, NoExchange};
use super::records::{GenerationRecord, IslandRecord, RunResult};
use super::split::{first_new, unread_start, Known, SplitCheckpoint};
use super::termination::{Progress, StopReason};
use super::topology::Topology;
use crate::problem::fields::FieldError;
use crate::problem::Variable;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::time::Instant;

/// A call out of order, or a batch answered with the wrong number of results.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StepError {
    #[error("no batch is pending: call begin_generation first")]
    NothingPending,
    #[error("the run has stopped ({0:?}); build a new archipelago to run again")]
    Finished(StopReason),
    #[error("the evaluator returned {got} fitness values for a batch of {expected}; it must return one per request, in order")]
    WrongCount { expected: usize, got: usize },
    #[error("a checkpoint is taken between generations: finish the pending batch first")]
    BatchPending,
    #[error("the checkpoint does not fit this configuration: {0}; resume with the configuration the run was started with")]
    Checkpoint(String),
    #[error("migration failed: {0}")]
    Exchange(#[from] ExchangeError),
    #[error("migration failed: {0}")]
    Emigrants(#[from] EmigrantError),
}

/// Emigrants from another process that cannot come from a run of this configuration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EmigrantError {
    #[error("emigrants of island {from} arrived, but only islands {needed:?} send to the islands hosted here")]
    NotASource { from: u32, needed: Vec<u32> },
    #[error("island {from} sent {sent} emigrants, the configuration allows {allowed}: every process must run the same config")]
    TooMany {
        from: u32,
        sent: usize,
        allowed: usize,
    },
    #[error("an emigrant of island {from} has {genes} genes and {bits} bits, this run {expected_genes} and {expected_bits}: every process must run the same config")]
    WrongShape {
        from: u32,
        genes: usize,
        bits: usize,
        expected_genes: usize,
        expected_bits: usize,
    },
    #[error("the emigrants of island {from} do not carry {expected} values each after their first objective (the further objectives and the violation): every process must run the same config")]
    WrongObjectives { from: u32, expected: usize },
}

/// Why a set of islands cannot be hosted by this process.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HostError {
    #[error("the hosted islands are chosen before the first generation")]
    AlreadyStarted,
    #[error("at least one island must be hosted")]
    NoIslands,
    #[error("island {island} does not exist: the run has islands 0..{last}")]
    NoSuchIsland { island: u32, last: usize },
    #[error("a run split over processes stops by [ga] generations only: remove max_evaluations, target_fitness, stagnation and time_limit from [ga]")]
    SplitNeedsGenerations,
}

/// Where an offspring's fitness comes from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// From the cache.
    Cached(f64),
    /// From this request of the batch (its first occurrence evaluates, later equal genomes hit).
    Request { index: usize, first: bool },
}

#[derive(Debug, Clone)]
struct Pending {
    requests: Vec<EvalRequest>,
    /// Per island, per offspring.
    sources: Vec<Vec<Source>>,
}

/// One island's state in a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IslandState {
    pub members: Vec<Member>,
    pub rng_word_pos: u128,
}

/// A run's whole state between two generations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub seed: u64,
    /// The islands this process runs (all of them unless the run is split over processes); the
    /// others' states are empty.
    pub hosted: Vec<u32>,
    /// The next generation to run.
    pub generation: u64,
    pub islands: Vec<IslandState>,
    /// Known genomes and their fitness, in evaluation order (empty when the cache is off), from
    /// the `cache_from`-th on.
    pub cache: Vec<(Vec<f64>, f64)>,
    /// 0 in a whole checkpoint; one from [`Archipelago::checkpoint_after`] leaves out the
    /// entries that earlier checkpoints held.
    pub cache_from: u64,
    pub best: Option<(Member, u32)>,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub generations_without_improvement: u64,
    /// Wall-clock seconds run so far (for `time_limit`).
    pub elapsed_seconds: f64,
    pub stop: Option<StopReason>,
    /// The record of every generation run, from the `history_from`-th on.
    pub history: Vec<GenerationRecord>,
    /// 0 in a whole checkpoint; one from [`Archipelago::checkpoint_after`] leaves out the
    /// records that earlier checkpoints held.
    pub history_from: u64,
}

impl SplitCheckpoint for Checkpoint {
    type Entry = (Vec<f64>, f64);
    type Record = GenerationRecord;

    fn cache_mut(&mut self) -> (&mut u64, &mut Vec<Self::Entry>) {
        (&mut self.cache_from, &mut self.cache)
    }

    fn history_mut(&mut self) -> (&mut u64, &mut Vec<Self::Record>) {
        (&mut self.history_from, &mut self.history)
    }
}

/// The island model: populations, topology, migration, cache, records.
#[derive(Debug, Clone)]
pub struct Archipelago {
    seed: u64,
    breeding: Breeding,
    islands: Vec<Island>,
    topology: Topology,
    migration: Migration,
    interval: u64,
    termination: super::termination::Termination,
    cache: Option<FitnessCache>,
    generation: u64,
    pending: Option<Pending>,
    best: Option<(Member, u32)>,
    evaluations: u64,
    cache_hits: u64,
    failures: u64,
    without_improvement: u64,
    started: Option<Instant>,
    stop: Option<StopReason>,
    history: Vec<GenerationRecord>,
    last_moves: Vec<Move>,
    /// Per island: does this archipelago run it?
    hosted: Vec<bool>,
}

impl Archipelago {
    /// Builds a run from the `[ga]` and `[islands]` tables of the document, for a problem with
    /// these variables; `seed_override` replaces `[ga] seed`.
    pub fn from_document(
        doc: &toml::Table,
        variables: &[Variable],
        seed_override: Option<u64>,
    ) -> Result<Archipelago, FieldError> {
        let ga = GaConfig::from_document(doc, seed_override)?;
        let islands = IslandsConfig::from_document(doc, ga.population)?;
        Archipelago::new(&ga, &islands, variables)
    }

    /// Builds a run from checked configurations.
    pub fn new(
        ga: &GaConfig,
        islands: &IslandsConfig,
        variables: &[Variable],
    ) -> Result<Archipelago, FieldError> {
        ga.check_variables(variables)?;
        let breeding = Breeding::new(ga, variables.into()).map_err(|e| FieldError {
            table: "ga".into(),
            field: "precision".into(),
            value: match &ga.encoding {
                super::config::EncodingConfig::Binary { precision, .. } => format!("{precision:?}"),
                super::config::EncodingConfig::Real => "(real encoding)".into(),
            },
            allowed: e.to_string(),
        })?;
        Ok(Archipelago {
            seed: ga.seed,
            islands: (0..islands.count as u32)
                .map(|i| Island::new(i, ga.seed))
                .collect(),
            topology: Topology::build(&islands.topology, islands.count, ga.seed),
            migration: Migration {
                migrants: islands.migrants,
                emigrants: islands.emigrants,
                replacement: islands.replacement,
                protected: ga.elitism,
            },
            interval: islands.interval,
            termination: ga.termination.clone(),
            cache: ga.cache.then(FitnessCache::default),
            breeding,
            generation: 0,
            pending: None,
            best: None,
            evaluations: 0,
            cache_hits: 0,
            failures: 0,
            without_improvement: 0,
            started: None,
            stop: None,
            history: Vec::new(),
            last_moves: Vec::new(),
            hosted: vec![true; islands.count],
        })
    }

    /// Runs only `islands` of the archipelago (indices in 0..N); the others are run elsewhere and
    /// their emigrants come through the [`MigrantExchange`] given to
    /// [`finish_generation_with`](Self::finish_generation_with). Call it before the first
    /// generation (or before [`resume`](Self::resume)). A split run must stop by its generation
    /// count alone: the other criteria look at the whole archipelago, which no process sees.
    pub fn host_only(&mut self, islands: &[u32]) -> Result<(), HostError> {
        if self.generation > 0 || self.pending.is_some() {
            return Err(HostError::AlreadyStarted);
        }
        self.hosted = hosted_set(self.islands.len(), islands, &self.termination)?;
        Ok(())
    }

    /// The islands this archipelago runs, in increasing order.
    pub fn hosted_islands(&self) -> Vec<u32> {
        listed(&self.hosted)
    }

    /// The islands run elsewhere that send migrants to a hosted island: the emigrants a
    /// synchronous exchange must deliver at every migration.
    pub fn needed_sources(&self) -> Vec<u32> {
        needed_sources(&self.topology, &self.hosted)
    }

    pub fn islands(&self) -> &[Island] {
        &self.islands
    }

    pub fn topology(&self) -> &Topology {
        &self.topology
    }

    pub fn variables(&self) -> &[Variable] {
        &self.breeding.variables
    }

    /// The generation that the next batch belongs to.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Why the run stopped, once it has.
    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop
    }

    pub fn history(&self) -> &[GenerationRecord] {
        &self.history
    }

    /// The migrants moved at the end of the last generation.
    pub fn last_moves(&self) -> &[Move] {
        &self.last_moves
    }

    /// Breeds every island's offspring and returns the batch that needs evaluating (possibly
    /// empty, when the cache knows them all). Calling it again before
    /// [`finish_generation`](Self::finish_generation) returns the same batch.
    pub fn begin_generation(&mut self) -> Result<&[EvalRequest], StepError> {
        if let Some(reason) = self.stop {
            return Err(StepError::Finished(reason));
        }
        if self.pending.is_none() {
            self.started.get_or_insert_with(Instant::now);
            let mut pending = Pending {
                requests: Vec::new(),
                sources: Vec::with_capacity(self.islands.len()),
            };
            let hosted = &self.hosted;
            for island in self
                .islands
                .iter_mut()
                .filter(|i| hosted[i.index() as usize])
            {
                island.breed(&self.breeding, self.generation);
                let island_index = island.index();
                let mut sources = Vec::with_capacity(island.offspring().len());
                for (index, child) in island.offspring_mut().iter_mut().enumerate() {
                    let next = pending.requests.len();
                    let source = match &mut self.cache {
                        None => Source::Request {
                            index: next,
                            first: true,
                        },
                        Some(cache) => {
                            // The child's genes serve as the lookup key without a copy.
                            let key = GenesKey(std::mem::take(&mut child.genes));
                            let source = match cache.get(&key) {
                                Lookup::Known(f) => Source::Cached(f),
                                Lookup::Pending(r) => Source::Request {
                                    index: r,
                                    first: false,
                                },
                                Lookup::Unknown => {
                                    let r = cache.reserve(key.clone());
                                    debug_assert_eq!(r, next);
                                    Source::Request {
                                        index: r,
                                        first: true,
                                    }
                                }
                            };
                            child.genes = key.0;
                            source
                        }
                    };
                    if let Source::Request { first: true, .. } = source {
                        // The genes travel in the request and come back to the child when the
                        // batch is finished (one copy fewer per evaluation).
                        pending.requests.push(EvalRequest {
                            island: island_index,
                            generation: self.generation,
                            index: index as u32,
                            genes: std::mem::take(&mut child.genes),
                        });
                    }
                    sources.push(source);
                }
                pending.sources.push(sources);
            }
            self.pending = Some(pending);
        }
        Ok(self.pending.as_ref().map_or(&[], |p| p.requests.as_slice()))
    }

    /// Takes the batch's fitness values (one per request, in order; NaN or infinite = failed),
    /// completes the generation (next populations, migration, records, termination) and returns
    /// its record.
    pub fn finish_generation(&mut self, fitness: &[f64]) -> Result<&GenerationRecord, StepError> {
        self.finish_generation_with(fitness, &mut NoExchange)
    }

    /// [`finish_generation`](Self::finish_generation) for an archipelago that hosts only some
    /// islands: at a migration the hosted islands' emigrants go to `exchange`, which returns the
    /// emigrants of the other islands to take in (those of [`needed_sources`](Self::needed_sources);
    /// a missing one is simply not applied, which only an asynchronous exchange does).
    pub fn finish_generation_with(
        &mut self,
        fitness: &[f64],
        exchange: &mut dyn MigrantExchange,
    ) -> Result<&GenerationRecord, StepError> {
        let pending = self.pending.as_ref().ok_or(StepError::NothingPending)?;
        if fitness.len() != pending.requests.len() {
            return Err(StepError::WrongCount {
                expected: pending.requests.len(),
                got: fitness.len(),
            });
        }
        let mut pending = self.pending.take().ok_or(StepError::NothingPending)?;
        let b = &self.breeding;
        let mut records = Vec::with_capacity(self.islands.len());
        let hosted = &self.hosted;
        let islands = self
            .islands
            .iter_mut()
            .filter(|i| hosted[i.index() as usize]);
        for (island, sources) in islands.zip(&pending.sources) {
            let (mut evaluations, mut hits, mut failures) = (0, 0, 0);
            for (child, source) in island.offspring_mut().iter_mut().zip(sources) {
                child.fitness = match *source {
                    Source::Cached(f) => {
                        hits += 1;
                        f
                    }
                    Source::Request { index, first } => {
                        let raw = fitness[index];
                        if first {
                            child.genes = std::mem::take(&mut pending.requests[index].genes);
                            evaluations += 1;
                            failures += u64::from(!raw.is_finite());
                        } else {
                            hits += 1;
                        }
                        b.penalised(raw)
                    }
                };
            }
            island.accept_offspring(b);
            let mut record = IslandRecord::new(
                self.generation,
                island.index(),
                island.members(),
                &b.variables,
            );
            record.evaluations = evaluations;
            record.cache_hits = hits;
            record.failures = failures;
            records.push(record);
        }
        if let Some(cache) = &mut self.cache {
            cache.complete(fitness.iter().map(|&raw| b.penalised(raw)));
        }
        for r in &records {
            self.evaluations += r.evaluations;
            self.cache_hits += r.cache_hits;
            self.failures += r.failures;
        }

        self.update_best();
        let done = self.generation + 1;
        let best_fitness = self.best.as_ref().map_or(f64::INFINITY, |(m, _)| m.fitness);
        let progress = Progress {
            generations_done: done,
            evaluations: self.evaluations,
            best_fitness,
            generations_without_improvement: self.without_improvement,
            elapsed_seconds: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        };
        self.stop = self.termination.check(&progress);

        self.last_moves.clear();
        if self.stop.is_none() && done.is_multiple_of(self.interval) {
            self.last_moves = self.migrate(exchange)?;
            for m in self.last_moves.iter().filter(|m| m.replaced.is_some()) {
                if let Some(r) = records.iter_mut().find(|r| r.island == m.to) {
                    r.immigrants += 1;
                }
            }
            // Records describe the populations that breed the next generation.
            for r in records.iter_mut() {
                let island = &self.islands[r.island as usize];
                let fresh = IslandRecord::new(
                    r.generation,
                    r.island,
                    island.members(),
                    &self.breeding.variables,
                );
                *r = IslandRecord {
                    evaluations: r.evaluations,
                    cache_hits: r.cache_hits,
                    failures: r.failures,
                    immigrants: r.immigrants,
                    ..fresh
                };
            }
        }

        let (best, island) = self.best.clone().unwrap_or_else(|| {
            (
                Member {
                    genes: Vec::new(),
                    bits: Vec::new(),
                    fitness: f64::INFINITY,
                },
                0,
            )
        });
        self.history.push(GenerationRecord {
            generation: self.generation,
            islands: records,
            best_fitness: best.fitness,
            best_genes: best.genes,
            best_island: island,
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            migrants: self
                .last_moves
                .iter()
                .filter(|m| m.replaced.is_some())
                .count() as u64,
        });
        self.generation = done;
        Ok(self.history.last().expect("just pushed"))
    }

    /// The migration at the end of this generation, for the hosted islands: their emigrants are
    /// chosen (all before any island takes immigrants in, as in [`Migration::migrate`]), those
    /// of the other islands come from `exchange`, and every hosted island takes in its sources'
    /// emigrants in increasing source order.
    fn migrate(&mut self, exchange: &mut dyn MigrantExchange) -> Result<Vec<Move>, StepError> {
        let n = self.islands.len();
        if self.migration.migrants == 0 {
            return Ok(Vec::new());
        }
        let mut chosen: Vec<Option<Vec<(usize, Member)>>> = vec![None; n];
        for island in &mut self.islands {
            let i = island.index() as usize;
            if self.hosted[i] {
                chosen[i] = Some(self.migration.emigrants_of(island, &self.topology));
            }
        }
        let outgoing: Vec<Emigrants> = (0..n)
            .filter(|&i| sends_elsewhere(&self.topology, &self.hosted, i))
            .filter_map(|i| {
                let members = chosen[i].clone()?;
                Some(Emigrants {
                    island: i as u32,
                    generation: self.generation,
                    members,
                    further: Vec::new(),
                })
            })
            .collect();
        let needed = self.needed_sources();
        if !outgoing.is_empty() || !needed.is_empty() {
            let received = exchange.exchange(self.generation, &outgoing, &needed)?;
            for e in received {
                self.check_emigrants(&e, &needed)?;
                if let Some(cache) = &mut self.cache {
                    // In one process every emigrant's genome is already in the cache (it was
                    // evaluated on its island); knowing it here too keeps the hosted islands'
                    // cache hits, and so their evaluation counts, those of the one-process run.
                    for (_, m) in &e.members {
                        cache.insert_known(&m.genes, m.fitness);
                    }
                }
                chosen[e.island as usize] = Some(e.members);
            }
        }
        let mut moves = Vec::new();
        for to in 0..n {
            if !self.hosted[to] {
                continue;
            }
            let sources: Vec<(u32, &[(usize, Member)])> = self
                .topology
                .sources(to)
                .into_iter()
                .filter_map(|from| chosen[from].as_deref().map(|c| (from as u32, c)))
                .collect();
            moves.extend(self.migration.immigrate(&mut self.islands[to], sources));
        }
        moves.sort_by_key(|m| (m.from, m.to));
        Ok(moves)
    }

    /// Refuses emigrants that cannot come from a run of this configuration.
    fn check_emigrants(&self, e: &Emigrants, needed: &[u32]) -> Result<(), EmigrantError> {
        let shape = EmigrantShape {
            migrants: self.migration.migrants,
            population: self.breeding.population,
            genes: self.breeding.variables.len(),
            bits: self.breeding.chromosome_bits(),
            further: 0,
        };
        check_emigrants(e, needed, &shape)
    }

    /// The run's best so far: strictly better replaces it (so the earliest of equals is kept).
    fn update_best(&mut self) {
        let mut improved = false;
        for island in &self.islands {
            let Some(i) = island.best() else { continue };
            let candidate = &island.members()[i];
            let better = match &self.best {
                None => true,
                Some((b, _)) => candidate.fitness < b.fitness,
            };
            if better {
                self.best = Some((candidate.clone(), island.index()));
                improved = true;
            }
        }
        self.without_improvement = if improved {
            0
        } else {
            self.without_improvement + 1
        };
    }

    /// One generation with `evaluator`.
    pub fn step<E: BatchEvaluator + ?Sized>(
        &mut self,
        evaluator: &mut E,
    ) -> Result<&GenerationRecord, StepError> {
        self.step_with(evaluator, &mut NoExchange)
    }

    /// One generation with `evaluator`, migrants to and from other processes through `exchange`.
    pub fn step_with<E: BatchEvaluator + ?Sized>(
        &mut self,
        evaluator: &mut E,
        exchange: &mut dyn MigrantExchange,
    ) -> Result<&GenerationRecord, StepError> {
        let batch = self.begin_generation()?;
        let fitness = if batch.is_empty() {
            Vec::new()
        } else {
            evaluator.evaluate_batch(batch)
        };
        self.finish_generation_with(&fitness, exchange)
    }

    /// Runs to a stopping criterion; `on_generation` sees each generation's record and may stop
    /// the run early by returning `ControlFlow::Break(())`.
    pub fn run<E, F>(
        &mut self,
        evaluator: &mut E,
        mut on_generation: F,
    ) -> Result<RunResult, StepError>
    where
        E: BatchEvaluator + ?Sized,
        F: FnMut(&GenerationRecord) -> ControlFlow<()>,
    {
        while self.stop.is_none() {
            let record = self.step(evaluator)?;
            if on_generation(record).is_break() && self.stop.is_none() {
                self.stop = Some(StopReason::Stopped);
            }
        }
        Ok(self.result())
    }

    /// The run's state, to resume from later; only between generations.
    pub fn checkpoint(&self) -> Result<Checkpoint, StepError> {
        self.checkpoint_after(Known::default())
    }

    /// [`Self::checkpoint`] without the cache entries and history records that earlier
    /// checkpoints held (`known`: a run directory appends each checkpoint's new ones to files of
    /// their own), each part whole if the run holds fewer (a replay went back to its start).
    pub fn checkpoint_after(&self, known: Known) -> Result<Checkpoint, StepError> {
        if self.pending.is_some() {
            return Err(StepError::BatchPending);
        }
        let cache_from = first_new(
            known.cache,
            self.cache.as_ref().map_or(0, FitnessCache::len),
        );
        let history_from = first_new(known.history, self.history.len());
        Ok(Checkpoint {
            seed: self.seed,
            hosted: self.hosted_islands(),
            generation: self.generation,
            islands: self
                .islands
                .iter()
                .map(|i| IslandState {
                    members: i.members().to_vec(),
                    rng_word_pos: i.rng_word_pos(),
                })
                .collect(),
            cache: self
                .cache
                .as_ref()
                .map(|cache| cache.entries_from(cache_from as usize))
                .unwrap_or_default(),
            cache_from,
            best: self.best.clone(),
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            generations_without_improvement: self.without_improvement,
            elapsed_seconds: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
            stop: self.stop,
            history: self.history[history_from as usize..].to_vec(),
            history_from,
        })
    }

    /// This (freshly built) archipelago continued from `checkpoint`, which must come from a run
    /// with the same configuration and variables.
    pub fn resume(mut self, checkpoint: Checkpoint) -> Result<Archipelago, StepError> {
        let bad = |what: String| Err(StepError::Checkpoint(what));
        if let Some(why) = unread_start(checkpoint.cache_from, checkpoint.history_from) {
            return bad(why);
        }
        if checkpoint.seed != self.seed {
            return bad(format!(
                "its seed is {}, this run's {}",
                checkpoint.seed, self.seed
            ));
        }
        if checkpoint.islands.len() != self.islands.len() {
            return bad(format!(
                "it has {} islands, this run {}",
                checkpoint.islands.len(),
                self.islands.len()
            ));
        }
        if checkpoint.hosted != self.hosted_islands() {
            return bad(format!(
                "it runs islands {:?}, this process {:?} (resume each process with the islands it ran)",
                checkpoint.hosted,
                self.hosted_islands()
            ));
        }
        let n = self.breeding.variables.len();
        let genes_fit = |m: &Member| m.genes.len() == n;
        if !checkpoint
            .islands
            .iter()
            .all(|i| i.members.len() <= self.breeding.population && i.members.iter().all(genes_fit))
            || !checkpoint.cache.iter().all(|(g, _)| g.len() == n)
            || !checkpoint.best.iter().all(|(m, _)| genes_fit(m))
        {
            return bad(format!(
                "its members do not have {n} genes or the islands are larger than the population"
            ));
        }
        if checkpoint.generation != checkpoint.history.len() as u64 {
            return bad("its history does not end at its generation".into());
        }
        for (island, state) in self.islands.iter_mut().zip(checkpoint.islands) {
            let mut restored = Island::with_members(island.index(), self.seed, state.members);
            restored.set_rng_word_pos(state.rng_word_pos);
            *island = restored;
        }
        if self.cache.is_some() {
            self.cache = Some(FitnessCache::from_entries(checkpoint.cache));
        }
        self.generation = checkpoint.generation;
        self.best = checkpoint.best;
        self.evaluations = checkpoint.evaluations;
        self.cache_hits = checkpoint.cache_hits;
        self.failures = checkpoint.failures;
        self.without_improvement = checkpoint.generations_without_improvement;
        self.started =
            super::termination::resumed_start(checkpoint.generation, checkpoint.elapsed_seconds);
        self.stop = checkpoint.stop;
        self.history = checkpoint.history;
        Ok(self)
    }

    /// The result so far (complete once the run has stopped).
    pub fn result(&self) -> RunResult {
        let (genes, fitness, island) = match &self.best {
            Some((m, i)) => (m.genes.clone(), m.fitness, *i),
            None => (Vec::new(), f64::INFINITY, 0),
        };
        RunResult {
            seed: self.seed,
            variables: self
                .breeding
                .variables
                .iter()
                .map(|v| v.name.clone())
                .collect(),
            best_fitness: fitness,
            best_genes: genes,
            best_island: island,
            generations: self.generation,
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            stop: self.stop.unwrap_or(StopReason::Stopped),
            history: self.history.clone(),
        }
    }
}

/// The islands a process hosts, as a flag per island of a run of `n`, from their list; a split
/// run must stop by its generation count alone: the other criteria look at the whole
/// archipelago, which no process sees. Shared by both archipelagos.
pub(crate) fn hosted_set(
    n: usize,
    islands: &[u32],
    termination: &super::termination::Termination,
) -> Result<Vec<bool>, HostError> {
    if islands.is_empty() {
        return Err(HostError::NoIslands);
    }
    if let Some(&island) = islands.iter().find(|&&i| i as usize >= n) {
        return Err(HostError::NoSuchIsland {
            island,
            last: n - 1,
        });
    }
    let t = termination;
    if islands.len() < n
        && (t.max_evaluations.is_some()
            || t.target_fitness.is_some()
            || t.stagnation.is_some()
            || t.time_limit.is_some())
    {
        return Err(HostError::SplitNeedsGenerations);
    }
    Ok((0..n as u32).map(|i| islands.contains(&i)).collect())
}

/// The indices of the flags that are set, in increasing order.
pub(crate) fn listed(hosted: &[bool]) -> Vec<u32> {
    (0..hosted.len() as u32)
        .filter(|&i| hosted[i as usize])
        .collect()
}

/// The islands run elsewhere that send migrants to a hosted island.
pub(crate) fn needed_sources(topology: &Topology, hosted: &[bool]) -> Vec<u32> {
    (0..hosted.len())
        .filter(|&s| !hosted[s] && topology.destinations(s).iter().any(|&d| hosted[d]))
        .map(|s| s as u32)
        .collect()
}

/// Whether island `i` sends migrants to an island hosted elsewhere.
pub(crate) fn sends_elsewhere(topology: &Topology, hosted: &[bool], i: usize) -> bool {
    topology.destinations(i).iter().any(|&d| !hosted[d])
}

/// What the emigrants of a run of one configuration look like.
#[derive(Debug, Clone)]
pub(crate) struct EmigrantShape {
    /// At most this many per island and migration.
    pub migrants: usize,
    /// Indices below this.
    pub population: usize,
    pub genes: usize,
    pub bits: usize,
    /// Values per member in [`Emigrants::further`] (0: the list is empty).
    pub further: usize,
}

/// Refuses emigrants that cannot come from a run of this configuration (`needed`: the islands
/// that send to the hosted ones).
pub(crate) fn check_emigrants(
    e: &Emigrants,
    needed: &[u32],
    shape: &EmigrantShape,
) -> Result<(), EmigrantError> {
    let from = e.island;
    if !needed.contains(&from) {
        return Err(EmigrantError::NotASource {
            from,
            needed: needed.to_vec(),
        });
    }
    if e.members.len() > shape.migrants {
        return Err(EmigrantError::TooMany {
            from,
            sent: e.members.len(),
            allowed: shape.migrants,
        });
    }
    for (index, m) in &e.members {
        if m.genes.len() != shape.genes || m.bits.len() != shape.bits || *index >= shape.population
        {
            return Err(EmigrantError::WrongShape {
                from,
                genes: m.genes.len(),
                bits: m.bits.len(),
                expected_genes: shape.genes,
                expected_bits: shape.bits,
            });
        }
    }
    let members = if shape.further == 0 {
        0
    } else {
        e.members.len()
    };
    if e.further.len() != members || e.further.iter().any(|v| v.len() != shape.further) {
        return Err(EmigrantError::WrongObjectives {
            from,
            expected: shape.further,
        });
    }
    Ok(())
}
