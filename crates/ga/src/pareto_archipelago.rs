//! N islands of NSGA-II ([`crate::nsga2`]) and their generation loop, the multi-objective
//! counterpart of [`crate::archipelago`]. Each generation every island breeds its children from
//! its own random stream; the children of all islands are looked up in the run's cache and the
//! rest go out as ONE batch of [`EvalRequest`]s (keyed island, generation, index); their
//! [`Evaluation`]s come back in request order; each island forms its next population by
//! environmental selection, every child is offered to the run's [`Archive`] of non-dominated
//! designs, and every `interval` generations each island sends its `migrants` best by the crowded
//! comparison (its non-dominated members first) along the topology. An island takes immigrants in
//! as NSGA-II takes children: they join the population and the environmental selection brings it
//! back to size, so an immigrant stays only where it is better by rank and crowding. Nothing in a
//! generation depends on who evaluated what, so a seeded run is deterministic.
//!
//! The hypervolume of the archive is recorded after every generation against the reference point
//! of `[problem] reference_point` or, when none is given, one derived from generation 0 and kept
//! for the run: per objective, the worst value of that generation's feasible evaluations (of all
//! that did not fail, when none is feasible) plus a tenth of the range (plus 1 where the range is
//! 0). It is in the result, so that a later run can be measured against the same point.
//!
//! Between generations the whole state can be taken as a [`ParetoCheckpoint`] and a run resumed
//! from it with the same configuration, continuing exactly as the original would have.
//!
//! A process may run only some of the islands ([`ParetoArchipelago::host_only`]): emigrants to
//! and from the others cross through a [`MigrantExchange`], each with its evaluation flattened
//! as it travels, and every hosted island has the history it has in one process. The archive
//! (and so the front and the run's hypervolume) is then of the hosted islands' children.

use crate::archipelago::{
    check_emigrants, hosted_set, listed, needed_sources, sends_elsewhere, EmigrantError,
    EmigrantShape, HostError,
};
use crate::cache::{FitnessCache, GenesKey, Lookup};
use crate::config::{GaConfig, IslandsConfig};
use crate::evaluate::{BatchEvaluator, EvalRequest};
use crate::island::{Breeding, Member};
use crate::migration::{Emigrants, ExchangeError, MigrantExchange, NoExchange};
use crate::nsga2::{Nsga2, Nsga2Error, Nsga2State};
use crate::pareto::{clipped_hypervolume, Archive, Solution};
use crate::problem::fields::FieldError;
use crate::problem::{Evaluation, Variable};
use crate::records::diversity;
use crate::split::{first_new, unread_start, Known, SplitCheckpoint};
use crate::termination::{Progress, StopReason, Termination};
use crate::topology::Topology;
use serde::{Deserialize, Serialize};
use std::num::NonZeroUsize;
use std::time::Instant;

/// A call out of order, a batch answered with the wrong number or shape of evaluations, or a
/// checkpoint of another run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParetoError {
    #[error("the run has already stopped ({0:?})")]
    Finished(StopReason),
    #[error("no batch is pending: call begin_generation first")]
    NothingPending,
    #[error("a batch is pending: finish the generation before taking a checkpoint")]
    BatchPending,
    #[error("the evaluator returned {got} evaluations for a batch of {expected}; it must return one per request, in order")]
    WrongCount { expected: usize, got: usize },
    #[error(transparent)]
    Island(#[from] Nsga2Error),
    #[error("the checkpoint does not belong to this run: {0}")]
    Checkpoint(String),
    #[error(transparent)]
    Host(#[from] HostError),
    #[error("a run of several objectives split over processes needs [problem] reference_point: each process would derive its own from its islands' generation 0 (a run in one process prints the point it derives)")]
    SplitNeedsReferencePoint,
    #[error(transparent)]
    Exchange(#[from] ExchangeError),
    #[error(transparent)]
    Emigrants(#[from] EmigrantError),
}

/// One island in one generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoIslandRecord {
    pub generation: u64,
    pub island: u32,
    /// Members of the island's first front.
    pub front: usize,
    /// Of its first front's feasible members, against the run's reference point (0 before there
    /// is one).
    pub hypervolume: f64,
    /// As [`crate::records::IslandRecord::diversity`].
    pub diversity: f64,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    /// Immigrants that stayed at the end of this generation.
    pub immigrants: u64,
}

/// One generation of the whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoRecord {
    pub generation: u64,
    pub islands: Vec<ParetoIslandRecord>,
    /// Designs in the run's archive after this generation.
    pub front: usize,
    /// The archive's hypervolume against the reference point.
    pub hypervolume: f64,
    /// Totals since the start of the run.
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub migrants: u64,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoResult {
    pub seed: u64,
    /// Variable names, in gene order.
    pub variables: Vec<String>,
    /// The archive: every non-dominated design found (feasible ones, once one was found), in the
    /// order they entered.
    pub front: Vec<Solution>,
    pub reference_point: Option<Vec<f64>>,
    /// Whether the reference point was derived from generation 0 (else it was given).
    pub reference_derived: bool,
    pub generations: u64,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub stop: StopReason,
    pub history: Vec<ParetoRecord>,
    /// The islands this process ran (all of them unless the run is split over processes); the
    /// front is theirs.
    pub hosted: Vec<u32>,
}

/// A run's whole state between two generations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoCheckpoint {
    pub seed: u64,
    pub generation: u64,
    pub islands: Vec<Nsga2State>,
    /// Known genomes and their evaluations, in evaluation order (empty when the cache is off),
    /// from the `cache_from`-th on.
    pub cache: Vec<(Vec<f64>, Evaluation)>,
    /// 0 in a whole checkpoint; one from [`ParetoArchipelago::checkpoint_after`] leaves out the
    /// entries that earlier checkpoints held.
    pub cache_from: u64,
    pub archive: Vec<Solution>,
    pub reference_point: Option<Vec<f64>>,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub elapsed_seconds: f64,
    pub stop: Option<StopReason>,
    /// The record of every generation run, from the `history_from`-th on.
    pub history: Vec<ParetoRecord>,
    /// 0 in a whole checkpoint; one from [`ParetoArchipelago::checkpoint_after`] leaves out the
    /// records that earlier checkpoints held.
    pub history_from: u64,
    /// The islands this process ran (all of them unless the run is split over processes).
    pub hosted: Vec<u32>,
}

impl SplitCheckpoint for ParetoCheckpoint {
    type Entry = (Vec<f64>, Evaluation);
    type Record = ParetoRecord;

    fn cache_mut(&mut self) -> (&mut u64, &mut Vec<Self::Entry>) {
        (&mut self.cache_from, &mut self.cache)
    }

    fn history_mut(&mut self) -> (&mut u64, &mut Vec<Self::Record>) {
        (&mut self.history_from, &mut self.history)
    }
}

/// Where a child's evaluation comes from.
#[derive(Debug, Clone)]
enum Source {
    Cached(Evaluation),
    /// Request `index` of the batch; `first` if this child is the one that sent it.
    Request {
        index: usize,
        first: bool,
    },
}

#[derive(Debug, Clone)]
struct Pending {
    requests: Vec<EvalRequest>,
    /// Per island, per child.
    sources: Vec<Vec<Source>>,
}

/// The island model of NSGA-II populations.
#[derive(Debug, Clone)]
pub struct ParetoArchipelago {
    seed: u64,
    variables: Vec<Variable>,
    objectives: usize,
    islands: Vec<Nsga2>,
    topology: Topology,
    migrants: usize,
    interval: u64,
    termination: Termination,
    cache: Option<FitnessCache<Evaluation>>,
    archive: Archive,
    reference: Option<Vec<f64>>,
    reference_derived: bool,
    generation: u64,
    pending: Option<Pending>,
    evaluations: u64,
    cache_hits: u64,
    failures: u64,
    started: Option<Instant>,
    stop: Option<StopReason>,
    history: Vec<ParetoRecord>,
    /// Per island, whether this process runs it (see [`ParetoArchipelago::host_only`]).
    hosted: Vec<bool>,
    /// What emigrants from another process must look like.
    emigrant_shape: EmigrantShape,
}

impl ParetoArchipelago {
    /// A run of `objectives` objectives over `variables` from checked configurations;
    /// `reference_point` (one coordinate per objective) or, if `None`, one derived from
    /// generation 0.
    pub fn new(
        ga: &GaConfig,
        islands: &IslandsConfig,
        variables: &[Variable],
        objectives: usize,
        reference_point: Option<Vec<f64>>,
    ) -> Result<ParetoArchipelago, FieldError> {
        ga.check_variables(variables)?;
        let breeding = Breeding::new(ga, variables.into()).map_err(|e| FieldError {
            table: "ga".into(),
            field: "precision".into(),
            value: "(the precision list)".into(),
            allowed: e.to_string(),
        })?;
        if let Some(point) = &reference_point {
            crate::pareto::hypervolume::check_reference(point).map_err(|e| FieldError {
                table: "problem".into(),
                field: "reference_point".into(),
                value: format!("{point:?}"),
                allowed: e.to_string(),
            })?;
            if point.len() != objectives {
                return Err(FieldError {
                    table: "problem".into(),
                    field: "reference_point".into(),
                    value: format!("{point:?}"),
                    allowed: format!("{objectives} coordinates, one per objective"),
                });
            }
        }
        let archive = NonZeroUsize::new(ga.archive).unwrap_or(NonZeroUsize::MIN);
        let emigrant_shape = EmigrantShape {
            migrants: islands.migrants,
            population: breeding.population,
            genes: variables.len(),
            bits: breeding.chromosome_bits(),
            further: objectives,
        };
        Ok(ParetoArchipelago {
            seed: ga.seed,
            variables: variables.to_vec(),
            objectives,
            islands: (0..islands.count as u32)
                .map(|i| Nsga2::new(breeding.clone(), objectives, ga.seed, i))
                .collect(),
            topology: Topology::build(&islands.topology, islands.count, ga.seed),
            migrants: islands.migrants,
            interval: islands.interval,
            termination: ga.termination.clone(),
            cache: ga.cache.then(FitnessCache::default),
            archive: Archive::new(archive),
            reference_derived: reference_point.is_none(),
            reference: reference_point,
            generation: 0,
            pending: None,
            evaluations: 0,
            cache_hits: 0,
            failures: 0,
            started: None,
            stop: None,
            history: Vec::new(),
            hosted: vec![true; islands.count],
            emigrant_shape,
        })
    }

    /// Runs only `islands` of the archipelago (indices in 0..N); the others are run elsewhere and
    /// their emigrants come through the [`MigrantExchange`] given to
    /// [`step_with`](Self::step_with), as in [`crate::Archipelago::host_only`]. Call it before the
    /// first generation (or before [`resume`](Self::resume)). A split run stops by its generation
    /// count alone and needs a reference point given: each process sees only its islands.
    pub fn host_only(&mut self, islands: &[u32]) -> Result<(), ParetoError> {
        if self.generation > 0 || self.pending.is_some() {
            return Err(HostError::AlreadyStarted.into());
        }
        let hosted = hosted_set(self.islands.len(), islands, &self.termination)?;
        if hosted.contains(&false) && self.reference_derived {
            return Err(ParetoError::SplitNeedsReferencePoint);
        }
        self.hosted = hosted;
        Ok(())
    }

    /// The islands this archipelago runs, in increasing order.
    pub fn hosted_islands(&self) -> Vec<u32> {
        listed(&self.hosted)
    }

    /// The islands run elsewhere that send migrants to a hosted island.
    pub fn needed_sources(&self) -> Vec<u32> {
        needed_sources(&self.topology, &self.hosted)
    }

    pub fn islands(&self) -> &[Nsga2] {
        &self.islands
    }

    pub fn variables(&self) -> &[Variable] {
        &self.variables
    }

    pub fn objectives(&self) -> usize {
        self.objectives
    }

    /// The next generation to run.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop
    }

    pub fn history(&self) -> &[ParetoRecord] {
        &self.history
    }

    /// The run's non-dominated designs so far.
    pub fn archive(&self) -> &[Solution] {
        self.archive.solutions()
    }

    /// The reference point of the hypervolume (none before generation 0 when it is derived).
    pub fn reference_point(&self) -> Option<&[f64]> {
        self.reference.as_deref()
    }

    /// Breeds every island's children and returns the batch that needs evaluating (possibly
    /// empty, when the cache knows them all). Calling it again before
    /// [`finish_generation`](Self::finish_generation) returns the same batch.
    pub fn begin_generation(&mut self) -> Result<&[EvalRequest], ParetoError> {
        if let Some(reason) = self.stop {
            return Err(ParetoError::Finished(reason));
        }
        if self.pending.is_none() {
            self.started.get_or_insert_with(Instant::now);
            let mut pending = Pending {
                requests: Vec::new(),
                sources: Vec::with_capacity(self.islands.len()),
            };
            for (island, &hosted) in self.islands.iter_mut().zip(&self.hosted) {
                let mut sources = Vec::new();
                if !hosted {
                    pending.sources.push(sources);
                    continue;
                }
                for request in island.begin_generation() {
                    let next = pending.requests.len();
                    let source = match &mut self.cache {
                        None => Source::Request {
                            index: next,
                            first: true,
                        },
                        Some(cache) => {
                            let key = GenesKey(request.genes.clone());
                            match cache.get(&key) {
                                Lookup::Known(e) => Source::Cached(e),
                                Lookup::Pending(index) => Source::Request {
                                    index,
                                    first: false,
                                },
                                Lookup::Unknown => Source::Request {
                                    index: cache.reserve(key),
                                    first: true,
                                },
                            }
                        }
                    };
                    if let Source::Request { first: true, .. } = source {
                        pending.requests.push(request);
                    }
                    sources.push(source);
                }
                pending.sources.push(sources);
            }
            self.pending = Some(pending);
        }
        Ok(self.pending.as_ref().map_or(&[], |p| p.requests.as_slice()))
    }

    /// Takes the batch's evaluations (one per request, in order; a NaN or infinite objective =
    /// failed), completes the generation (next populations, archive, migration, records,
    /// termination) and returns its record.
    pub fn finish_generation(
        &mut self,
        evaluations: &[Evaluation],
    ) -> Result<&ParetoRecord, ParetoError> {
        self.finish_generation_with(evaluations, &mut NoExchange)
    }

    /// As [`finish_generation`](Self::finish_generation), for a run split over processes: at a
    /// migration the hosted islands' emigrants go to `exchange`, which returns those of the
    /// islands hosted elsewhere that send to them.
    pub fn finish_generation_with(
        &mut self,
        evaluations: &[Evaluation],
        exchange: &mut dyn MigrantExchange,
    ) -> Result<&ParetoRecord, ParetoError> {
        let pending = self.pending.as_ref().ok_or(ParetoError::NothingPending)?;
        if evaluations.len() != pending.requests.len() {
            return Err(ParetoError::WrongCount {
                expected: pending.requests.len(),
                got: evaluations.len(),
            });
        }
        let pending = self.pending.take().ok_or(ParetoError::NothingPending)?;
        let mut records = Vec::with_capacity(self.islands.len());
        let mut fresh: Vec<&Evaluation> = Vec::new();
        let islands = self.islands.iter_mut().zip(&pending.sources).enumerate();
        for (index, (island, sources)) in islands.filter(|(i, _)| self.hosted[*i]) {
            let (mut evaluated, mut hits, mut failures) = (0, 0, 0);
            let batch: Vec<Evaluation> = sources
                .iter()
                .map(|source| match source {
                    Source::Cached(e) => {
                        hits += 1;
                        e.clone()
                    }
                    Source::Request { index, first } => {
                        let e = &evaluations[*index];
                        if *first {
                            evaluated += 1;
                            failures += u64::from(e.has_failed());
                            fresh.push(e);
                        } else {
                            hits += 1;
                        }
                        e.clone()
                    }
                })
                .collect();
            for child in island.finish_generation(batch)? {
                self.archive.offer(&child);
            }
            records.push(ParetoIslandRecord {
                generation: self.generation,
                island: index as u32,
                front: 0,
                hypervolume: 0.0,
                diversity: 0.0,
                evaluations: evaluated,
                cache_hits: hits,
                failures,
                immigrants: 0,
            });
        }
        if self.reference.is_none() {
            self.reference = derived_reference(&fresh, self.objectives);
        }
        if let Some(cache) = &mut self.cache {
            cache.complete(evaluations.iter().cloned());
        }
        for r in &records {
            self.evaluations += r.evaluations;
            self.cache_hits += r.cache_hits;
            self.failures += r.failures;
        }
        let done = self.generation + 1;
        let progress = Progress {
            generations_done: done,
            evaluations: self.evaluations,
            best_fitness: f64::INFINITY,
            generations_without_improvement: 0,
            elapsed_seconds: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        };
        self.stop = self.termination.check(&progress);
        let mut migrants = 0;
        if self.stop.is_none() && self.migrants > 0 && done.is_multiple_of(self.interval) {
            migrants = self.migrate(&mut records, exchange)?;
        }
        for record in &mut records {
            let island = &self.islands[record.island as usize];
            record.front = island.front().len();
            record.hypervolume = self.reference.as_deref().map_or(0.0, |reference| {
                island.hypervolume(reference).unwrap_or(0.0)
            });
            let genes: Vec<&[f64]> = island
                .population()
                .iter()
                .map(|s| s.member.genes.as_slice())
                .collect();
            record.diversity = diversity(&genes, &self.variables);
        }
        let hypervolume = self.archive_hypervolume();
        self.history.push(ParetoRecord {
            generation: self.generation,
            islands: records,
            front: self.archive.solutions().len(),
            hypervolume,
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            migrants,
        });
        self.generation = done;
        Ok(self.history.last().expect("just pushed"))
    }

    /// Every hosted island's emigrants are chosen before any island takes immigrants in; those
    /// of the islands hosted elsewhere come from `exchange`; each hosted island then takes those
    /// of its sources, in increasing source order. Returns the immigrants that stayed.
    fn migrate(
        &mut self,
        records: &mut [ParetoIslandRecord],
        exchange: &mut dyn MigrantExchange,
    ) -> Result<u64, ParetoError> {
        let mut chosen: Vec<Vec<Solution>> = self
            .islands
            .iter()
            .enumerate()
            .map(|(i, island)| {
                if !self.hosted[i] || self.topology.destinations(i).is_empty() {
                    Vec::new()
                } else {
                    island.migrants(self.migrants)
                }
            })
            .collect();
        let outgoing: Vec<Emigrants> = (0..self.islands.len())
            .filter(|&i| self.hosted[i] && sends_elsewhere(&self.topology, &self.hosted, i))
            .map(|i| self.emigrants(i as u32, &chosen[i]))
            .collect();
        let needed = self.needed_sources();
        if !outgoing.is_empty() || !needed.is_empty() {
            for e in exchange.exchange(self.generation, &outgoing, &needed)? {
                check_emigrants(&e, &needed, &self.emigrant_shape)?;
                let solutions = self.solutions(e);
                if let Some(cache) = &mut self.cache {
                    // In one process every emigrant's genome is already in the cache (it was
                    // evaluated on its island); knowing it here too keeps the hosted islands'
                    // cache hits, and so their evaluation counts, those of the one-process run.
                    for s in &solutions.1 {
                        cache.insert_known(&s.member.genes, s.evaluation.clone());
                    }
                }
                chosen[solutions.0 as usize] = solutions.1;
            }
        }
        let mut stayed = 0;
        for record in records.iter_mut() {
            let to = record.island as usize;
            let incoming: Vec<Solution> = self
                .topology
                .sources(to)
                .into_iter()
                .flat_map(|from| chosen[from].iter().cloned())
                .collect();
            if incoming.is_empty() {
                continue;
            }
            let kept = self.islands[to].immigrate(&incoming) as u64;
            record.immigrants = kept;
            stayed += kept;
        }
        Ok(stayed)
    }

    /// Island `island`'s emigrants as they travel: each evaluation flattened into the member's
    /// fitness and the further values.
    fn emigrants(&self, island: u32, chosen: &[Solution]) -> Emigrants {
        let (members, further) = chosen
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let (first, further) = s.evaluation.clone().into_values();
                let member = Member {
                    fitness: first,
                    ..s.member.clone()
                };
                ((k, member), further)
            })
            .unzip();
        Emigrants {
            island,
            generation: self.generation,
            members,
            further,
        }
    }

    /// Emigrants from another process as the solutions they were there (checked already).
    fn solutions(&self, e: Emigrants) -> (u32, Vec<Solution>) {
        let solutions = e
            .members
            .into_iter()
            .zip(&e.further)
            .map(|((_, member), further)| Solution {
                evaluation: Evaluation::from_values(self.objectives, member.fitness, further),
                member: Member {
                    fitness: f64::NAN,
                    ..member
                },
            })
            .collect();
        (e.island, solutions)
    }

    /// The hypervolume of the archive's feasible designs (0 before there is a reference point).
    fn archive_hypervolume(&self) -> f64 {
        let Some(reference) = &self.reference else {
            return 0.0;
        };
        let points: Vec<&[f64]> = self
            .archive
            .solutions()
            .iter()
            .filter(|s| s.evaluation.is_feasible())
            .map(|s| s.evaluation.objectives.as_slice())
            .collect();
        clipped_hypervolume(&points, reference).unwrap_or(0.0)
    }

    /// One generation with `evaluator`.
    pub fn step<E: BatchEvaluator<Evaluation> + ?Sized>(
        &mut self,
        evaluator: &mut E,
    ) -> Result<&ParetoRecord, ParetoError> {
        self.step_with(evaluator, &mut NoExchange)
    }

    /// One generation with `evaluator`, migrants to and from other processes through `exchange`.
    pub fn step_with<E: BatchEvaluator<Evaluation> + ?Sized>(
        &mut self,
        evaluator: &mut E,
        exchange: &mut dyn MigrantExchange,
    ) -> Result<&ParetoRecord, ParetoError> {
        let batch = self.begin_generation()?;
        let evaluations = if batch.is_empty() {
            Vec::new()
        } else {
            evaluator.evaluate_batch(batch)
        };
        self.finish_generation_with(&evaluations, exchange)
    }

    /// Runs to a stopping criterion.
    pub fn run<E: BatchEvaluator<Evaluation> + ?Sized>(
        &mut self,
        evaluator: &mut E,
    ) -> Result<ParetoResult, ParetoError> {
        while self.stop.is_none() {
            self.step(evaluator)?;
        }
        Ok(self.result())
    }

    /// The run's state, to resume from later; only between generations.
    pub fn checkpoint(&self) -> Result<ParetoCheckpoint, ParetoError> {
        self.checkpoint_after(Known::default())
    }

    /// [`Self::checkpoint`] without the cache entries and history records that earlier
    /// checkpoints held (`known`: a run directory appends each checkpoint's new ones to files of
    /// their own), each part whole if the run holds fewer (a replay went back to its start).
    pub fn checkpoint_after(&self, known: Known) -> Result<ParetoCheckpoint, ParetoError> {
        if self.pending.is_some() {
            return Err(ParetoError::BatchPending);
        }
        let cache_from = first_new(
            known.cache,
            self.cache.as_ref().map_or(0, FitnessCache::len),
        );
        let history_from = first_new(known.history, self.history.len());
        Ok(ParetoCheckpoint {
            seed: self.seed,
            generation: self.generation,
            islands: self
                .islands
                .iter()
                .map(Nsga2::state)
                .collect::<Result<_, _>>()?,
            cache: self
                .cache
                .as_ref()
                .map(|cache| cache.entries_from(cache_from as usize))
                .unwrap_or_default(),
            cache_from,
            archive: self.archive.solutions().to_vec(),
            reference_point: self.reference.clone(),
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            elapsed_seconds: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
            stop: self.stop,
            history: self.history[history_from as usize..].to_vec(),
            history_from,
            hosted: self.hosted_islands(),
        })
    }

    /// This (freshly built) run continued from `checkpoint`, which must come from a run with the
    /// same configuration and variables.
    pub fn resume(
        mut self,
        checkpoint: ParetoCheckpoint,
    ) -> Result<ParetoArchipelago, ParetoError> {
        let bad = |what: String| Err(ParetoError::Checkpoint(what));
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
        if checkpoint.generation != checkpoint.history.len() as u64 {
            return bad("its history does not end at its generation".into());
        }
        let n = self.variables.len();
        let fits = |genes: &[f64], e: &Evaluation| {
            genes.len() == n && e.objectives.len() == self.objectives
        };
        if !checkpoint.cache.iter().all(|(g, e)| fits(g, e))
            || !checkpoint
                .archive
                .iter()
                .all(|s| fits(&s.member.genes, &s.evaluation))
            || checkpoint
                .reference_point
                .as_ref()
                .is_some_and(|r| r.len() != self.objectives)
        {
            return bad(format!(
                "its designs do not have {n} genes and {} objectives",
                self.objectives
            ));
        }
        if !self.reference_derived && checkpoint.reference_point != self.reference {
            return bad("it was measured against another reference point".into());
        }
        for (island, state) in self.islands.iter_mut().zip(checkpoint.islands) {
            island.restore(state)?;
        }
        if self.cache.is_some() {
            self.cache = Some(FitnessCache::from_entries(checkpoint.cache));
        }
        let capacity = NonZeroUsize::new(self.archive.capacity()).unwrap_or(NonZeroUsize::MIN);
        self.archive = Archive::with_solutions(capacity, checkpoint.archive);
        self.reference = checkpoint.reference_point;
        self.generation = checkpoint.generation;
        self.evaluations = checkpoint.evaluations;
        self.cache_hits = checkpoint.cache_hits;
        self.failures = checkpoint.failures;
        self.started =
            crate::termination::resumed_start(checkpoint.generation, checkpoint.elapsed_seconds);
        self.stop = checkpoint.stop;
        self.history = checkpoint.history;
        Ok(self)
    }

    /// The result so far (complete once the run has stopped).
    pub fn result(&self) -> ParetoResult {
        ParetoResult {
            seed: self.seed,
            variables: self.variables.iter().map(|v| v.name.clone()).collect(),
            front: self.archive.solutions().to_vec(),
            reference_point: self.reference.clone(),
            reference_derived: self.reference_derived,
            generations: self.generation,
            evaluations: self.evaluations,
            cache_hits: self.cache_hits,
            failures: self.failures,
            stop: self.stop.unwrap_or(StopReason::Stopped),
            history: self.history.clone(),
            hosted: self.hosted_islands(),
        }
    }
}

/// The reference point derived from one generation's evaluations (see the module's doc): `None`
/// when every one of them failed.
fn derived_reference(evaluations: &[&Evaluation], objectives: usize) -> Option<Vec<f64>> {
    let usable: Vec<&Evaluation> = evaluations
        .iter()
        .copied()
        .filter(|e| !e.has_failed())
        .collect();
    let feasible: Vec<&Evaluation> = usable.iter().copied().filter(|e| e.is_feasible()).collect();
    let from = if feasible.is_empty() {
        usable
    } else {
        feasible
    };
    if from.is_empty() {
        return None;
    }
    Some(
        (0..objectives)
            .map(|k| {
                let (lo, hi) = from
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), e| {
                        (lo.min(e.objectives[k]), hi.max(e.objectives[k]))
                    });
                let range = hi - lo;
                hi + if range > 0.0 { 0.1 * range } else { 1.0 }
            })
            .collect(),
    )
}
