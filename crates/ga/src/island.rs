//! One island: its population, its own random stream, and its generation step. A step makes the
//! offspring (selection, crossover with probability Pc, mutation with probability Pm, bounds
//! repair), leaves their fitness to the archipelago (which evaluates every island's offspring in
//! one batch, through the fitness cache), then forms the next population from the `elitism` best
//! members of the old one, intact, and the offspring.
//!
//! A failed evaluation (NaN or an infinity) gets the configured penalty as fitness (`inf` by
//! default: it loses every tournament and rank, and roulette and SUS never pick it) and is
//! counted in the island's `failures`; the run goes on.

use super::bounds::BoundsPolicy;
use super::config::{CrossoverConfig, GaConfig, MutationConfig};
use super::encoding::{BinaryCode, CodeError, Encoding};
use super::selection::{ranked, Selection};
use crate::problem::Variable;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The random stream of island `index` for a run `seed`: one ChaCha8 stream per island, so an
/// island's draws do not depend on how many islands there are or in which order they are served.
pub fn island_rng(seed: u64, index: u32) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// One individual. `genes` are the decoded variable values; `bits` the chromosome when the
/// encoding is binary (empty otherwise); `fitness` is NaN until evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    pub genes: Vec<f64>,
    pub bits: Vec<bool>,
    pub fitness: f64,
}

/// Everything a generation step needs that is the same on every island.
#[derive(Debug, Clone)]
pub struct Breeding {
    pub variables: Arc<[Variable]>,
    pub encoding: Encoding,
    pub population: usize,
    pub elitism: usize,
    pub selection: Selection,
    pub crossover: CrossoverConfig,
    pub crossover_rate: f64,
    pub mutation: MutationConfig,
    /// Per gene or per bit, resolved from the configuration's default.
    pub mutation_rate: f64,
    pub bounds: BoundsPolicy,
    pub failure_penalty: f64,
    /// The last generation's index, for the non-uniform mutation's progress.
    pub last_generation: u64,
}

impl Breeding {
    /// The step's settings from `[ga]` (assumed checked, see [`GaConfig::check_variables`]).
    pub fn new(config: &GaConfig, variables: Arc<[Variable]>) -> Result<Breeding, CodeError> {
        let encoding = match &config.encoding {
            super::config::EncodingConfig::Real => Encoding::Real,
            super::config::EncodingConfig::Binary { precision, gray } => {
                let precision: Vec<f64> = if precision.is_empty() {
                    // 16 bits per variable.
                    variables
                        .iter()
                        .map(|v| (v.upper - v.lower) / 65535.0)
                        .collect()
                } else {
                    precision.clone()
                };
                Encoding::Binary(BinaryCode::new(&variables, &precision, *gray)?)
            }
        };
        let length = match &encoding {
            Encoding::Real => variables.len(),
            Encoding::Binary(code) => code.total_bits(),
        };
        Ok(Breeding {
            mutation_rate: config.mutation_rate.unwrap_or(1.0 / length.max(1) as f64),
            encoding,
            variables,
            population: config.population,
            elitism: config.elitism,
            selection: config.selection,
            crossover: config.crossover,
            crossover_rate: config.crossover_rate,
            mutation: config.mutation,
            bounds: config.bounds,
            failure_penalty: config.failure_penalty,
            last_generation: config.termination.generations.saturating_sub(1),
        })
    }

    /// The fitness recorded for an evaluation result: the result, or the penalty if it failed.
    pub fn penalised(&self, result: f64) -> f64 {
        if result.is_finite() {
            result
        } else {
            self.failure_penalty
        }
    }

    /// A member drawn uniformly from the search box (or a random chromosome), not yet evaluated.
    /// Bits of a member's chromosome (0 for the real encoding).
    pub fn chromosome_bits(&self) -> usize {
        match &self.encoding {
            Encoding::Real => 0,
            Encoding::Binary(code) => code.total_bits(),
        }
    }

    pub fn random_member<R: Rng + ?Sized>(&self, rng: &mut R) -> Member {
        let mut m = Member {
            genes: Vec::with_capacity(self.variables.len()),
            bits: Vec::new(),
            fitness: f64::NAN,
        };
        match &self.encoding {
            Encoding::Real => {
                for v in self.variables.iter() {
                    m.genes
                        .push(v.lower + rng.random::<f64>() * (v.upper - v.lower));
                }
            }
            Encoding::Binary(code) => {
                m.bits = (0..code.total_bits())
                    .map(|_| rng.random::<bool>())
                    .collect();
            }
        }
        finish_child(&mut m, self);
        m
    }

    /// Appends `count` children of `generation` to `out`, two from each consecutive pair of
    /// `parents` (`count` rounded up to even of them): crossover with probability Pc, mutation,
    /// decoding and bounds repair; when `count` is odd the last pair's second child is dropped
    /// (after its mutation, so that the draws do not depend on it). How the parents were chosen
    /// is the caller's: the single-objective island selects on fitness, NSGA-II on rank and
    /// crowding.
    pub fn children<R: Rng + ?Sized>(
        &self,
        parents: &[&Member],
        count: usize,
        generation: u64,
        rng: &mut R,
        out: &mut Vec<Member>,
    ) {
        let start = out.len();
        let progress = generation as f64 / self.last_generation.max(1) as f64;
        for pair in parents.chunks_exact(2).take(count.div_ceil(2)) {
            let mut c1 = pair[0].clone();
            let mut c2 = pair[1].clone();
            if rng.random::<f64>() < self.crossover_rate {
                match self.crossover {
                    CrossoverConfig::Real(x) => {
                        x.cross(&mut c1.genes, &mut c2.genes, &self.variables, rng)
                    }
                    CrossoverConfig::Binary(x) => x.cross(&mut c1.bits, &mut c2.bits, rng),
                }
            }
            for c in [&mut c1, &mut c2] {
                match self.mutation {
                    MutationConfig::Real(m) => {
                        m.mutate(
                            &mut c.genes,
                            &self.variables,
                            self.mutation_rate,
                            progress,
                            rng,
                        );
                    }
                    MutationConfig::BitFlip => {
                        super::mutation::bit_flip(&mut c.bits, self.mutation_rate, rng);
                    }
                }
                finish_child(c, self);
            }
            out.push(c1);
            if out.len() - start < count {
                out.push(c2);
            }
        }
    }
}

/// One island of the archipelago.
#[derive(Debug, Clone)]
pub struct Island {
    index: u32,
    rng: ChaCha8Rng,
    members: Vec<Member>,
    offspring: Vec<Member>,
}

impl Island {
    pub fn new(index: u32, seed: u64) -> Island {
        Island {
            index,
            rng: island_rng(seed, index),
            members: Vec::new(),
            offspring: Vec::new(),
        }
    }

    /// An island with a given (evaluated) population, e.g. restored from a checkpoint or built
    /// by a test.
    pub fn with_members(index: u32, seed: u64, members: Vec<Member>) -> Island {
        Island {
            members,
            ..Island::new(index, seed)
        }
    }

    pub fn index(&self) -> u32 {
        self.index
    }

    /// The current (evaluated) population.
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    pub(crate) fn members_mut(&mut self) -> &mut Vec<Member> {
        &mut self.members
    }

    /// How far the island's random stream has been used (for checkpoints).
    pub fn rng_word_pos(&self) -> u128 {
        self.rng.get_word_pos()
    }

    /// Continues the random stream from a checkpoint's position.
    pub fn set_rng_word_pos(&mut self, pos: u128) {
        self.rng.set_word_pos(pos);
    }

    pub(crate) fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    /// Offspring waiting for their fitness (while a batch is out, the genes of those being
    /// evaluated travel in the batch's requests).
    pub(crate) fn offspring(&self) -> &[Member] {
        &self.offspring
    }

    pub(crate) fn offspring_mut(&mut self) -> &mut [Member] {
        &mut self.offspring
    }

    /// Makes the offspring of `generation`: the random initial population for generation 0, else
    /// `population - elitism` children of the current members.
    pub fn breed(&mut self, b: &Breeding, generation: u64) {
        self.offspring.clear();
        if generation == 0 || self.members.is_empty() {
            for _ in 0..b.population {
                self.offspring.push(b.random_member(&mut self.rng));
            }
            return;
        }
        let children = b.population - b.elitism.min(b.population);
        let fitness: Vec<f64> = self.members.iter().map(|m| m.fitness).collect();
        let mut chosen = Vec::with_capacity(children + 1);
        b.selection.select(
            &fitness,
            children.div_ceil(2) * 2,
            &mut self.rng,
            &mut chosen,
        );
        let parents: Vec<&Member> = chosen.iter().map(|&i| &self.members[i]).collect();
        b.children(
            &parents,
            children,
            generation,
            &mut self.rng,
            &mut self.offspring,
        );
    }

    /// The next population: the `elitism` best current members, then the (evaluated) offspring.
    pub fn accept_offspring(&mut self, b: &Breeding) {
        let elites = if self.members.is_empty() {
            0
        } else {
            b.elitism
        };
        let mut next: Vec<Member> = Vec::with_capacity(b.population);
        for &i in ranked(&self.fitness()).iter().take(elites) {
            next.push(self.members[i].clone());
        }
        next.append(&mut self.offspring);
        self.members = next;
    }

    pub fn fitness(&self) -> Vec<f64> {
        self.members.iter().map(|m| m.fitness).collect()
    }

    /// The index of the best member (the first of equals), if any.
    pub fn best(&self) -> Option<usize> {
        (0..self.members.len())
            .min_by(|&a, &b| self.members[a].fitness.total_cmp(&self.members[b].fitness))
    }
}

/// Decodes a binary chromosome, repairs bounds and rounds integer variables; the fitness is unknown.
fn finish_child(m: &mut Member, b: &Breeding) {
    if let Encoding::Binary(code) = &b.encoding {
        code.decode(&m.bits, &mut m.genes);
    }
    b.bounds.repair_all(&mut m.genes, &b.variables);
    m.fitness = f64::NAN;
}
