//! GA overhead: whole runs at the quality benchmark's budget (4 islands x 20 members x 100
//! generations, ring, 1 migrant every 10 generations, default real-coded operators), evaluated in
//! the calling thread on a trivial objective, so the time measured is the GA's own (breeding,
//! cache, records, migration). Criterion's throughput line gives individuals per second; the
//! README divides to microseconds per individual. Rastrigin-10D is timed too, for comparison with
//! the pygmo figure in the issue (about 9.6 ms for the whole run).
//!
//! `trivial_objective_cpu` is the same run timed by the benchmark thread's own CPU time (Linux
//! `/proc/thread-self/schedstat`) instead of the wall clock, so that other work on a shared machine
//! does not inflate it; elsewhere it falls back to the wall clock.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use dlga::ga::{Archipelago, ThreadPoolEvaluator};
use dlga::problem::{self, Problem, Variable};
use std::hint::black_box;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::{Duration, Instant};

const DOC: &str = r#"
[problem]
kind = "rastrigin"
dimension = 10
[ga]
population = 20
generations = 100
[islands]
count = 4
topology = "ring"
migration_interval = 10
migrants = 1
"#;

/// The cheapest objective that still depends on every gene.
struct Trivial(Vec<Variable>);

impl Problem for Trivial {
    fn variables(&self) -> &[Variable] {
        &self.0
    }
    fn evaluate(&self, genes: &[f64]) -> f64 {
        genes.iter().sum()
    }
}

fn whole_run(c: &mut Criterion) {
    let doc: toml::Table = DOC.parse().expect("benchmark TOML");
    let rastrigin = problem::build(&doc).expect("rastrigin");
    let trivial: Arc<dyn Problem> = Arc::new(Trivial(rastrigin.variables().to_vec()));
    let mut group = c.benchmark_group("ga_4x20x100_10d");
    group.throughput(Throughput::Elements(4 * 20 * 100));
    for (name, p) in [("trivial_objective", trivial), ("rastrigin", rastrigin)] {
        group.bench_function(name, |b| {
            let mut seed = 0;
            b.iter(|| {
                seed += 1;
                let mut ga =
                    Archipelago::from_document(&doc, p.variables(), Some(seed)).expect("config");
                let mut eval = ThreadPoolEvaluator::new(p.clone(), 1);
                black_box(
                    ga.run(&mut eval, |_| ControlFlow::Continue(()))
                        .expect("run")
                        .best_fitness,
                )
            })
        });
    }
    let p = trivial_problem(&doc);
    group.bench_function("trivial_objective_cpu", |b| {
        b.iter_custom(|iters| {
            let start = (thread_cpu(), Instant::now());
            for seed in 0..iters {
                let mut ga =
                    Archipelago::from_document(&doc, p.variables(), Some(seed)).expect("config");
                let mut eval = ThreadPoolEvaluator::new(p.clone(), 1);
                black_box(
                    ga.run(&mut eval, |_| ControlFlow::Continue(()))
                        .expect("run")
                        .best_fitness,
                );
            }
            match (start.0, thread_cpu()) {
                (Some(a), Some(b)) => b - a,
                _ => start.1.elapsed(),
            }
        })
    });
    group.finish();
}

fn trivial_problem(doc: &toml::Table) -> Arc<dyn Problem> {
    let rastrigin = problem::build(doc).expect("rastrigin");
    Arc::new(Trivial(rastrigin.variables().to_vec()))
}

/// CPU time of the calling thread so far: the first field of schedstat, in nanoseconds.
fn thread_cpu() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns = text.split_whitespace().next()?.parse::<u64>().ok()?;
    Some(Duration::from_nanos(ns))
}

criterion_group!(benches, whole_run);
criterion_main!(benches);
