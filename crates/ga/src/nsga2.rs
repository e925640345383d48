//! NSGA-II (Deb, Pratap, Agarwal and Meyarivan 2002) on one population, with the GA's own
//! variation operators.
//!
//! A generation: N parents by binary tournament on the crowded comparison (the lower
//! non-domination rank wins, of equal ranks the larger crowding distance, of equals the first
//! drawn; ranks come from constrained domination, so a feasible member beats an infeasible one);
//! N children by [`Breeding::children`], the same crossover, mutation, decoding and bounds repair
//! as the single-objective islands; the children evaluated in one batch; then (mu + lambda)
//! environmental selection: parents and children sorted into fronts, whole fronts kept while they
//! fit, the front that does not fit cut by crowding distance (largest first, ties by position).
//! Generation 0 is N random members. Ranks and crowding distances are those computed in the
//! selection, over the whole of each front.
//!
//! A failed evaluation (see [`Evaluation::has_failed`]) is recorded as [`Evaluation::failed`]:
//! it loses to every evaluation that did not fail and is counted in `failures`.
//!
//! As on the islands, all randomness comes from one ChaCha8 stream (the run seed, the population's
//! index as stream) and nothing depends on who evaluated what, so a seeded run is reproducible
//! bit for bit with any evaluator. [`Nsga2::begin_generation`] and
//! [`Nsga2::finish_generation`] serve an asynchronous caller; [`Nsga2::run`] drives N
//! generations through a [`BatchEvaluator`], keeping an [`Archive`] and the hypervolume per
//! generation.

use crate::evaluate::{BatchEvaluator, EvalRequest};
use crate::island::{island_rng, Breeding, Member};
use crate::pareto::hypervolume::check_reference;
use crate::pareto::{
    clipped_hypervolume, constrained_dominates, crowding_distance, non_dominated_sort, Archive,
    HypervolumeError, Solution,
};
use crate::problem::Evaluation;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::num::NonZeroUsize;

/// A call out of order, an evaluator's answer that does not fit the batch, or a bad reference
/// point.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Nsga2Error {
    #[error("no batch is pending: call begin_generation first")]
    NothingPending,
    #[error("the evaluator returned {got} evaluations for a batch of {expected}; it must return one per request, in order")]
    WrongCount { expected: usize, got: usize },
    #[error("evaluation {index} of the batch has {got} objectives, the problem {expected}: every evaluation must have one value per objective")]
    WrongObjectives {
        index: usize,
        got: usize,
        expected: usize,
    },
    #[error("the reference point has {got} coordinates, the problem {objectives} objectives: give one coordinate per objective")]
    ReferenceLength { got: usize, objectives: usize },
    #[error("reference point: {0}")]
    Reference(#[from] HypervolumeError),
    #[error("a batch is pending: finish the generation before taking the population's state")]
    BatchPending,
    #[error("the saved population does not fit this run: {0}")]
    State(String),
}

/// A population's whole state between two generations (for checkpoints): with the same
/// breeding settings, [`Nsga2::restore`] continues exactly where it was taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Nsga2State {
    pub generation: u64,
    pub population: Vec<Solution>,
    pub ranks: Vec<usize>,
    pub crowding: Vec<f64>,
    pub rng_word_pos: u128,
    pub evaluations: u64,
    pub failures: u64,
}

/// One NSGA-II population and its random stream.
#[derive(Debug, Clone)]
pub struct Nsga2 {
    breeding: Breeding,
    objectives: usize,
    index: u32,
    rng: ChaCha8Rng,
    generation: u64,
    population: Vec<Solution>,
    /// Per member: its front (0 = non-dominated) and crowding distance within that front.
    ranks: Vec<usize>,
    crowding: Vec<f64>,
    /// Children waiting for their evaluations.
    offspring: Vec<Member>,
    evaluations: u64,
    failures: u64,
}

/// What [`Nsga2::run`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Nsga2Run {
    /// The final population's first front, in population order.
    pub front: Vec<Solution>,
    /// The archive of everything evaluated, in the order its solutions entered.
    pub archive: Vec<Solution>,
    /// Per generation, [`Nsga2::hypervolume`] after it.
    pub hypervolume: Vec<f64>,
    pub evaluations: u64,
    pub failures: u64,
}

impl Nsga2 {
    /// Population `index` of a run `seed` (its random stream is that of island `index`), of
    /// `breeding.population` members; `objectives` is the problem's number of objectives. The
    /// breeding's `elitism` and `selection` are not used: NSGA-II keeps its elites by its
    /// environmental selection and chooses parents on rank and crowding.
    pub fn new(breeding: Breeding, objectives: usize, seed: u64, index: u32) -> Nsga2 {
        Nsga2 {
            breeding,
            objectives,
            index,
            rng: island_rng(seed, index),
            generation: 0,
            population: Vec::new(),
            ranks: Vec::new(),
            crowding: Vec::new(),
            offspring: Vec::new(),
            evaluations: 0,
            failures: 0,
        }
    }

    /// The generation that the next batch belongs to.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The current (evaluated) population, front by front.
    pub fn population(&self) -> &[Solution] {
        &self.population
    }

    /// Each member's non-domination rank (0 for the first front).
    pub fn ranks(&self) -> &[usize] {
        &self.ranks
    }

    /// Each member's crowding distance within its front.
    pub fn crowding(&self) -> &[f64] {
        &self.crowding
    }

    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// The members of the first front, in population order.
    pub fn front(&self) -> Vec<&Solution> {
        self.population
            .iter()
            .zip(&self.ranks)
            .filter(|(_, &r)| r == 0)
            .map(|(s, _)| s)
            .collect()
    }

    /// The hypervolume of the feasible members of the first front against `reference`, leaving
    /// out those beyond it ([`clipped_hypervolume`]); 0 while no member is feasible.
    pub fn hypervolume(&self, reference: &[f64]) -> Result<f64, Nsga2Error> {
        self.check_reference(reference)?;
        let points: Vec<&[f64]> = self
            .front()
            .into_iter()
            .filter(|s| s.evaluation.is_feasible())
            .map(|s| s.evaluation.objectives.as_slice())
            .collect();
        Ok(clipped_hypervolume(&points, reference)?)
    }

    fn check_reference(&self, reference: &[f64]) -> Result<(), Nsga2Error> {
        if reference.len() != self.objectives {
            return Err(Nsga2Error::ReferenceLength {
                got: reference.len(),
                objectives: self.objectives,
            });
        }
        Ok(check_reference(reference)?)
    }

    /// The state to continue from later; only between generations.
    pub fn state(&self) -> Result<Nsga2State, Nsga2Error> {
        if !self.offspring.is_empty() {
            return Err(Nsga2Error::BatchPending);
        }
        Ok(Nsga2State {
            generation: self.generation,
            population: self.population.clone(),
            ranks: self.ranks.clone(),
            crowding: self.crowding.clone(),
            rng_word_pos: self.rng.get_word_pos(),
            evaluations: self.evaluations,
            failures: self.failures,
        })
    }

    /// Continues from `state` (taken from a population of the same run and settings).
    pub fn restore(&mut self, state: Nsga2State) -> Result<(), Nsga2Error> {
        let n = state.population.len();
        let genes = self.breeding.variables.len();
        if n > self.breeding.population
            || state.ranks.len() != n
            || state.crowding.len() != n
            || state.population.iter().any(|s| {
                s.member.genes.len() != genes || s.evaluation.objectives.len() != self.objectives
            })
        {
            return Err(Nsga2Error::State(format!(
                "population {}: at most {} members of {genes} genes and {} objectives expected",
                self.index, self.breeding.population, self.objectives
            )));
        }
        self.generation = state.generation;
        self.population = state.population;
        self.ranks = state.ranks;
        self.crowding = state.crowding;
        self.rng.set_word_pos(state.rng_word_pos);
        self.evaluations = state.evaluations;
        self.failures = state.failures;
        self.offspring.clear();
        Ok(())
    }

    /// Takes `immigrants` in: they join the population (all but failed ones and genomes it already
    /// holds) and the same environmental selection as after a generation brings it back to its
    /// size, so an immigrant stays only if it is better by rank and crowding than a member it
    /// displaces. Returns how many stayed. Draws nothing from the random stream.
    pub fn immigrate(&mut self, immigrants: &[Solution]) -> usize {
        let mut pool = std::mem::take(&mut self.population);
        let residents = pool.len();
        for s in immigrants {
            let known = pool
                .iter()
                .any(|p| genes_equal(&p.member.genes, &s.member.genes));
            if !s.evaluation.has_failed() && !known {
                pool.push(s.clone());
            }
        }
        let arrived = pool[residents..].to_vec();
        (self.population, self.ranks, self.crowding) =
            environmental_selection(pool, self.breeding.population);
        arrived
            .iter()
            .filter(|a| self.population.iter().any(|p| p == *a))
            .count()
    }

    /// The `count` best members by the crowded comparison, best first: the non-dominated members
    /// (the most isolated first, so the ends of the front lead) while there are enough of them,
    /// then the next fronts'. They are copies; the population keeps its members.
    pub fn migrants(&self, count: usize) -> Vec<Solution> {
        let mut order: Vec<usize> = (0..self.population.len()).collect();
        order.sort_by(|&a, &b| self.crowded_order(a, b).then(a.cmp(&b)));
        order
            .into_iter()
            .take(count)
            .map(|i| self.population[i].clone())
            .collect()
    }

    /// `Less` when member `a` is better than `b` by the crowded comparison.
    fn crowded_order(&self, a: usize, b: usize) -> Ordering {
        self.ranks[a]
            .cmp(&self.ranks[b])
            .then(self.crowding[b].total_cmp(&self.crowding[a]))
    }

    /// Breeds the offspring of this generation (the random population for generation 0) and
    /// returns the batch to evaluate, keyed (population index, generation, child). Calling it
    /// again before [`finish_generation`](Self::finish_generation) returns the same batch.
    pub fn begin_generation(&mut self) -> Vec<EvalRequest> {
        let b = &self.breeding;
        if self.offspring.is_empty() {
            if self.population.is_empty() {
                for _ in 0..b.population {
                    self.offspring.push(b.random_member(&mut self.rng));
                }
            } else {
                let mut chosen = Vec::with_capacity(b.population + 1);
                for _ in 0..b.population.div_ceil(2) * 2 {
                    let (x, y) = (
                        self.rng.random_range(0..self.population.len()),
                        self.rng.random_range(0..self.population.len()),
                    );
                    chosen.push(if self.crowded_order(y, x).is_lt() {
                        y
                    } else {
                        x
                    });
                }
                let parents: Vec<&Member> =
                    chosen.iter().map(|&i| &self.population[i].member).collect();
                b.children(
                    &parents,
                    b.population,
                    self.generation,
                    &mut self.rng,
                    &mut self.offspring,
                );
            }
        }
        self.offspring
            .iter()
            .enumerate()
            .map(|(index, child)| EvalRequest {
                island: self.index,
                generation: self.generation,
                index: index as u32,
                genes: child.genes.clone(),
            })
            .collect()
    }

    /// Takes the batch's evaluations (one per request, in order), forms the next population by
    /// environmental selection and ends the generation. Returns the evaluated children (copies,
    /// failed ones as [`Evaluation::failed`]), for an archive of everything evaluated.
    pub fn finish_generation(
        &mut self,
        evaluations: Vec<Evaluation>,
    ) -> Result<Vec<Solution>, Nsga2Error> {
        if self.offspring.is_empty() {
            return Err(Nsga2Error::NothingPending);
        }
        if evaluations.len() != self.offspring.len() {
            return Err(Nsga2Error::WrongCount {
                expected: self.offspring.len(),
                got: evaluations.len(),
            });
        }
        if let Some((index, e)) = evaluations
            .iter()
            .enumerate()
            .find(|(_, e)| e.objectives.len() != self.objectives)
        {
            return Err(Nsga2Error::WrongObjectives {
                index,
                got: e.objectives.len(),
                expected: self.objectives,
            });
        }
        let mut pool = std::mem::take(&mut self.population);
        let parents = pool.len();
        for (member, evaluation) in self.offspring.drain(..).zip(evaluations) {
            self.evaluations += 1;
            let evaluation = if evaluation.has_failed() {
                self.failures += 1;
                Evaluation::failed(self.objectives)
            } else {
                evaluation
            };
            pool.push(Solution { member, evaluation });
        }
        let children = pool[parents..].to_vec();
        (self.population, self.ranks, self.crowding) =
            environmental_selection(pool, self.breeding.population);
        self.generation += 1;
        Ok(children)
    }

    /// Runs `generations` generations through `evaluator`, offering every evaluated child to an
    /// archive of `archive` solutions and recording [`hypervolume`](Self::hypervolume) against
    /// `reference` after each. The reference point is checked before anything is evaluated.
    pub fn run<E: BatchEvaluator<Evaluation> + ?Sized>(
        &mut self,
        generations: u64,
        reference: &[f64],
        archive: NonZeroUsize,
        evaluator: &mut E,
    ) -> Result<Nsga2Run, Nsga2Error> {
        self.check_reference(reference)?;
        let mut archive = Archive::new(archive);
        let mut hypervolume = Vec::new();
        for _ in 0..generations {
            let requests = self.begin_generation();
            let evaluations = evaluator.evaluate_batch(&requests);
            for child in self.finish_generation(evaluations)? {
                archive.offer(&child);
            }
            hypervolume.push(self.hypervolume(reference)?);
        }
        Ok(Nsga2Run {
            front: self.front().into_iter().cloned().collect(),
            archive: archive.solutions().to_vec(),
            hypervolume,
            evaluations: self.evaluations,
            failures: self.failures,
        })
    }
}

/// Bit-for-bit equal genes.
fn genes_equal(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// (mu + lambda) selection of `mu` solutions of `pool`: whole fronts while they fit, the next cut
/// by crowding distance. Returns them front by front (in pool order within a front) with their
/// ranks and crowding distances.
fn environmental_selection(
    pool: Vec<Solution>,
    mu: usize,
) -> (Vec<Solution>, Vec<usize>, Vec<f64>) {
    let fronts = non_dominated_sort(&pool, |a, b| {
        constrained_dominates(&a.evaluation, &b.evaluation)
    });
    // (position in the pool, rank, crowding distance) of the solutions kept.
    let mut chosen: Vec<(usize, usize, f64)> = Vec::with_capacity(mu);
    for (rank, front) in fronts.iter().enumerate() {
        let room = mu - chosen.len();
        if room == 0 {
            break;
        }
        let objectives: Vec<&[f64]> = front
            .iter()
            .map(|&i| pool[i].evaluation.objectives.as_slice())
            .collect();
        let mut members: Vec<(usize, f64)> = front
            .iter()
            .copied()
            .zip(crowding_distance(&objectives))
            .collect();
        if members.len() > room {
            // The largest distances, then back in pool order.
            members.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            members.truncate(room);
            members.sort_by_key(|&(i, _)| i);
        }
        chosen.extend(members.into_iter().map(|(i, d)| (i, rank, d)));
    }
    let mut pool: Vec<Option<Solution>> = pool.into_iter().map(Some).collect();
    let kept = chosen
        .iter()
        .filter_map(|&(i, _, _)| pool[i].take())
        .collect();
    let ranks = chosen.iter().map(|&(_, r, _)| r).collect();
    let crowding = chosen.iter().map(|&(_, _, d)| d).collect();
    (kept, ranks, crowding)
}
