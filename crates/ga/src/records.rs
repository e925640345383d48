//! What a run reports: per island and generation the best, mean and standard deviation of the
//! fitness, a diversity measure, evaluations, cache hits and failures; per generation the run's
//! best so far; and the final result. All serde-serialisable, so the outer layers write CSV and
//! JSON; nothing here touches a file. No field depends on timing, so the history of a seeded run
//! is identical bit for bit however and wherever it was evaluated.

use super::island::Member;
use super::termination::StopReason;
use crate::problem::Variable;
use serde::{Deserialize, Serialize};

/// One island after one generation (and the migration at its end, if any). Mean and standard
/// deviation are over the members with a finite fitness (NaN when there are none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IslandRecord {
    pub generation: u64,
    pub island: u32,
    pub best: f64,
    pub mean: f64,
    pub std: f64,
    /// Mean over the variables of the population's standard deviation of that variable divided
    /// by its range: 0 when all members are equal, about 0.29 for a uniform spread.
    pub diversity: f64,
    /// Fitness evaluations made for this island in this generation.
    pub evaluations: u64,
    /// Offspring whose fitness came from the cache (or from an equal genome in the same batch).
    pub cache_hits: u64,
    /// Evaluations that failed and got the penalty.
    pub failures: u64,
    /// Immigrants that took a place here at the end of this generation.
    pub immigrants: u64,
}

impl IslandRecord {
    pub(crate) fn new(
        generation: u64,
        island: u32,
        members: &[Member],
        variables: &[Variable],
    ) -> IslandRecord {
        let best = members
            .iter()
            .map(|m| m.fitness)
            .fold(f64::INFINITY, f64::min);
        let (mean, std) = mean_std(members.iter().map(|m| m.fitness).filter(|f| f.is_finite()));
        let genes: Vec<&[f64]> = members.iter().map(|m| m.genes.as_slice()).collect();
        let diversity = diversity(&genes, variables);
        IslandRecord {
            generation,
            island,
            best,
            mean,
            std,
            diversity,
            evaluations: 0,
            cache_hits: 0,
            failures: 0,
            immigrants: 0,
        }
    }
}

/// Mean and population standard deviation, two passes over a re-iterable sequence (NaN when
/// empty).
pub fn mean_std<I: Iterator<Item = f64> + Clone>(xs: I) -> (f64, f64) {
    let (n, sum) = xs.clone().fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = sum / n as f64;
    let var = xs.map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

/// Mean over the variables of the standard deviation of that variable over `genes` divided by its
/// range (see [`IslandRecord::diversity`]); 0 for no members.
pub(crate) fn diversity(genes: &[&[f64]], variables: &[Variable]) -> f64 {
    if genes.is_empty() {
        return 0.0;
    }
    let per_variable = variables
        .iter()
        .enumerate()
        .map(|(k, v)| mean_std(genes.iter().map(|g| g[k])).1 / (v.upper - v.lower));
    per_variable.sum::<f64>() / variables.len().max(1) as f64
}

/// One generation of the whole archipelago.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: u64,
    pub islands: Vec<IslandRecord>,
    /// The best fitness found so far in the run, its genes and its island.
    pub best_fitness: f64,
    pub best_genes: Vec<f64>,
    pub best_island: u32,
    /// Totals since the start of the run.
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    /// Migrants that took a place at the end of this generation.
    pub migrants: u64,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub seed: u64,
    /// Variable names, in gene order.
    pub variables: Vec<String>,
    pub best_fitness: f64,
    pub best_genes: Vec<f64>,
    pub best_island: u32,
    /// Generations completed.
    pub generations: u64,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub stop: StopReason,
    pub history: Vec<GenerationRecord>,
}

impl RunResult {
    /// Every island record of the history, in generation then island order: the rows of a CSV.
    pub fn island_rows(&self) -> impl Iterator<Item = &IslandRecord> {
        self.history.iter().flat_map(|g| g.islands.iter())
    }
}
