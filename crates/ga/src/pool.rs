//! A [`BatchEvaluator`] for local runs: K worker threads (one per core by default) evaluating an
//! `Arc<dyn Problem>`, or an `Arc<dyn MultiProblem>` for NSGA-II. Workers take requests from a
//! shared counter, as many at a time as the problem evaluates together
//! ([`Problem::batch_size`]: the driveline's designs stepped in lanes, one otherwise), so a slow
//! evaluation holds up little, and each result is written to its request's place: the output,
//! and so the run, does not depend on K (nor on which requests went together, since a problem
//! evaluates a genome the same alone or with others). A panicking evaluation counts as failed
//! (NaN, or [`Evaluation::failed`]) instead of bringing the run down.

use super::evaluate::{BatchEvaluator, EvalRequest};
use crate::problem::{Evaluation, MultiProblem, Problem};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// What a [`ThreadPoolEvaluator`] can evaluate: the result of one evaluation, and what stands for
/// one that panicked.
pub trait PoolProblem: Send + Sync {
    type Output: Send;
    /// Each genome's result, the same as evaluated alone.
    fn evaluate_genomes(&self, genomes: &[&[f64]]) -> Vec<Self::Output>;
    /// How many genomes a worker takes at once.
    fn genomes_per_call(&self) -> usize;
    fn failed(&self) -> Self::Output;
}

impl PoolProblem for dyn Problem {
    type Output = f64;

    fn evaluate_genomes(&self, genomes: &[&[f64]]) -> Vec<f64> {
        (self.evaluate_values_many(genomes).into_iter())
            .map(|(fitness, _)| fitness)
            .collect()
    }

    fn genomes_per_call(&self) -> usize {
        self.batch_size()
    }

    fn failed(&self) -> f64 {
        f64::NAN
    }
}

impl PoolProblem for dyn MultiProblem {
    type Output = Evaluation;

    fn evaluate_genomes(&self, genomes: &[&[f64]]) -> Vec<Evaluation> {
        self.evaluate_many(genomes)
    }

    fn genomes_per_call(&self) -> usize {
        self.batch_size()
    }

    fn failed(&self) -> Evaluation {
        Evaluation::failed(self.objectives())
    }
}

/// Evaluates batches on scoped worker threads; `ThreadPoolEvaluator` alone is the
/// single-objective one.
pub struct ThreadPoolEvaluator<P: ?Sized = dyn Problem> {
    problem: Arc<P>,
    threads: usize,
}

impl ThreadPoolEvaluator {
    /// `threads` workers (at least one); see [`ThreadPoolEvaluator::per_core`] for the default.
    pub fn new(problem: Arc<dyn Problem>, threads: usize) -> Self {
        Self::with_threads(problem, threads)
    }

    /// One worker per core (`std::thread::available_parallelism`, 1 if unknown).
    pub fn per_core(problem: Arc<dyn Problem>) -> Self {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(problem, threads)
    }
}

impl ThreadPoolEvaluator<dyn MultiProblem> {
    /// `threads` workers (at least one) evaluating every objective of a multi-objective problem.
    pub fn multi(problem: Arc<dyn MultiProblem>, threads: usize) -> Self {
        Self::with_threads(problem, threads)
    }
}

impl<P: ?Sized> ThreadPoolEvaluator<P> {
    fn with_threads(problem: Arc<P>, threads: usize) -> Self {
        ThreadPoolEvaluator {
            problem,
            threads: threads.max(1),
        }
    }

    pub fn threads(&self) -> usize {
        self.threads
    }
}

/// The results of `requests` evaluated together.
fn evaluate_chunk<P: PoolProblem + ?Sized>(
    problem: &P,
    requests: &[EvalRequest],
) -> Vec<P::Output> {
    let genomes: Vec<&[f64]> = requests.iter().map(|r| r.genes.as_slice()).collect();
    evaluate_guarded(
        &genomes,
        |g| problem.evaluate_genomes(g),
        || problem.failed(),
    )
}

/// `evaluate` of `genomes` together; if that panics, of each alone, so that only a genome that
/// panics fails (its result `failed()`), not the others nor the thread.
pub fn evaluate_guarded<T>(
    genomes: &[&[f64]],
    evaluate: impl Fn(&[&[f64]]) -> Vec<T>,
    failed: impl Fn() -> T,
) -> Vec<T> {
    match catch_unwind(AssertUnwindSafe(|| evaluate(genomes))) {
        Ok(results) if results.len() == genomes.len() => results,
        _ => (genomes.iter())
            .map(|&g| {
                catch_unwind(AssertUnwindSafe(|| evaluate(&[g])))
                    .ok()
                    .and_then(|mut one| one.pop())
                    .unwrap_or_else(&failed)
            })
            .collect(),
    }
}

impl<P: PoolProblem + ?Sized> BatchEvaluator<P::Output> for ThreadPoolEvaluator<P> {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<P::Output> {
        let problem = &*self.problem;
        let chunk = problem.genomes_per_call().max(1);
        let workers = self.threads.min(requests.len().div_ceil(chunk));
        if workers <= 1 {
            return (requests.chunks(chunk))
                .flat_map(|c| evaluate_chunk(problem, c))
                .collect();
        }
        let next = AtomicUsize::new(0);
        let mut out: Vec<Option<P::Output>> = (0..requests.len()).map(|_| None).collect();
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    scope.spawn(|| {
                        let mut done = Vec::new();
                        loop {
                            let first = next.fetch_add(chunk, Ordering::Relaxed);
                            let Some(rest) = requests.get(first..) else {
                                break;
                            };
                            let taken = &rest[..chunk.min(rest.len())];
                            if taken.is_empty() {
                                break;
                            }
                            let results = evaluate_chunk(problem, taken);
                            done.extend((first..).zip(results));
                        }
                        done
                    })
                })
                .collect();
            for h in handles {
                // A worker cannot panic (evaluations are caught); a join error leaves its
                // requests failed.
                for (i, f) in h.join().unwrap_or_default() {
                    out[i] = Some(f);
                }
            }
        });
        out.into_iter()
            .map(|f| f.unwrap_or_else(|| problem.failed()))
            .collect()
    }
}
