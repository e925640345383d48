//! A [`BatchEvaluator`] for local runs: K worker threads (one per core by default) evaluating an
//! `Arc<dyn Problem>`, or an `Arc<dyn MultiProblem>` for NSGA-II. Workers take requests one at a
//! time from a shared counter, so a slow evaluation does not hold up a whole chunk, and each
//! result is written to its request's place: the output, and so the run, does not depend on K. A
//! panicking evaluation counts as failed (NaN, or [`Evaluation::failed`]) instead of bringing the
//! run down.

use super::evaluate::{BatchEvaluator, EvalRequest};
use crate::problem::{Evaluation, MultiProblem, Problem};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// What a [`ThreadPoolEvaluator`] can evaluate: the result of one evaluation, and what stands for
/// one that panicked.
pub trait PoolProblem: Send + Sync {
    type Output: Send;
    fn evaluate_genes(&self, genes: &[f64]) -> Self::Output;
    fn failed(&self) -> Self::Output;
}

impl PoolProblem for dyn Problem {
    type Output = f64;

    fn evaluate_genes(&self, genes: &[f64]) -> f64 {
        self.evaluate(genes)
    }

    fn failed(&self) -> f64 {
        f64::NAN
    }
}

impl PoolProblem for dyn MultiProblem {
    type Output = Evaluation;

    fn evaluate_genes(&self, genes: &[f64]) -> Evaluation {
        self.evaluate(genes)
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

fn evaluate_one<P: PoolProblem + ?Sized>(problem: &P, genes: &[f64]) -> P::Output {
    catch_unwind(AssertUnwindSafe(|| problem.evaluate_genes(genes)))
        .unwrap_or_else(|_| problem.failed())
}

impl<P: PoolProblem + ?Sized> BatchEvaluator<P::Output> for ThreadPoolEvaluator<P> {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<P::Output> {
        let workers = self.threads.min(requests.len());
        let problem = &*self.problem;
        if workers <= 1 {
            return requests
                .iter()
                .map(|r| evaluate_one(problem, &r.genes))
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
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            let Some(r) = requests.get(i) else { break };
                            done.push((i, evaluate_one(problem, &r.genes)));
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
