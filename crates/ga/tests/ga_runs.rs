//! Whole runs: determinism with 1 or 4 worker threads, elitism, cache, failures, termination,
//! and the begin/finish protocol for asynchronous callers.

use dlga_ga::problem::{self, Problem, Variable};
use dlga_ga::{
    Archipelago, BatchEvaluator, EvalRequest, Known, StepError, StopReason, ThreadPoolEvaluator,
};
use std::collections::HashSet;
use std::ops::ControlFlow;
use std::sync::Arc;

fn doc(text: &str) -> toml::Table {
    text.parse().expect("test TOML")
}

const RASTRIGIN: &str = r#"
[problem]
kind = "rastrigin"
dimension = 6
[ga]
population = 12
generations = 30
[islands]
count = 4
topology = "ring_two_way"
migration_interval = 3
migrants = 2
"#;

fn run(text: &str, threads: usize, seed: u64) -> dlga_ga::RunResult {
    let d = doc(text);
    let p = problem::build(&d).unwrap();
    let mut ga = Archipelago::from_document(&d, p.variables(), Some(seed)).unwrap();
    let mut pool = ThreadPoolEvaluator::new(p, threads);
    ga.run(&mut pool, |_| ControlFlow::Continue(())).unwrap()
}

#[test]
fn same_seed_same_history_with_1_or_4_threads() {
    let variants = [
        RASTRIGIN.to_string(),
        RASTRIGIN.replace("population = 12", "population = 12\nencoding = \"binary\"\nprecision = 1e-3\nselection = \"sus\""),
        RASTRIGIN.replace("population = 12", "population = 12\ncrossover = \"sbx\"\nselection = \"roulette\"\nmutation = \"gaussian\"")
            .replace("migrants = 2", "migrants = 2\ntopology = \"random\"\nrandom_degree = 2\nemigrants = \"random\"\nreplacement = \"random\"")
            .replace("topology = \"ring_two_way\"\n", ""),
    ];
    for text in &variants {
        let one = run(text, 1, 7);
        let four = run(text, 4, 7);
        // Bit for bit: compare the serialised form (serde_json writes f64 round-trip exactly).
        assert_eq!(
            serde_json::to_string(&one).unwrap(),
            serde_json::to_string(&four).unwrap()
        );
        assert_eq!(one.best_fitness.to_bits(), four.best_fitness.to_bits());
        assert_eq!(one.history.len(), 30);
        let other = run(text, 1, 8);
        assert_ne!(one.best_genes, other.best_genes, "the seed matters");
    }
}

#[test]
fn with_elitism_the_best_never_gets_worse() {
    for selection in ["tournament", "roulette", "sus", "ranking"] {
        for replacement in ["worst", "random", "if_better"] {
            let text = RASTRIGIN
                .replace(
                    "population = 12",
                    &format!("population = 12\nselection = \"{selection}\"\nmutation_rate = 0.5"),
                )
                .replace(
                    "migrants = 2",
                    &format!("migrants = 2\nreplacement = \"{replacement}\""),
                );
            let r = run(&text, 2, 3);
            for pair in r.history.windows(2) {
                assert!(pair[1].best_fitness <= pair[0].best_fitness);
                for (a, b) in pair[0].islands.iter().zip(&pair[1].islands) {
                    assert!(
                        b.best <= a.best,
                        "{selection}/{replacement}: island {} got worse at generation {}",
                        a.island,
                        b.generation
                    );
                }
            }
        }
    }
}

/// Counts every genome it is asked about, to check the cache.
struct Recording {
    problem: Arc<dyn Problem>,
    seen: Vec<Vec<u64>>,
    batches: usize,
}

impl BatchEvaluator for Recording {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<f64> {
        self.batches += 1;
        requests
            .iter()
            .map(|r| {
                self.seen
                    .push(r.genes.iter().map(|g| g.to_bits()).collect());
                self.problem.evaluate(&r.genes)
            })
            .collect()
    }
}

#[test]
fn cache_never_evaluates_a_genome_twice_and_counts_hits() {
    // A coarse binary code makes duplicates common.
    let text = RASTRIGIN.replace(
        "population = 12",
        "population = 12\nencoding = \"binary\"\nprecision = 1.0",
    );
    let d = doc(&text);
    let p = problem::build(&d).unwrap();
    let mut ga = Archipelago::from_document(&d, p.variables(), None).unwrap();
    let mut rec = Recording {
        problem: p,
        seen: Vec::new(),
        batches: 0,
    };
    let r = ga.run(&mut rec, |_| ControlFlow::Continue(())).unwrap();
    let distinct: HashSet<_> = rec.seen.iter().collect();
    assert_eq!(distinct.len(), rec.seen.len(), "a genome went out twice");
    assert_eq!(r.evaluations as usize, rec.seen.len());
    assert!(r.cache_hits > 0);
    assert!(rec.batches <= 30, "one batch per generation at most");
    // Every offspring is either evaluated or a hit: 4 x 12 at first, 4 x 11 after (elitism 1).
    assert_eq!(r.evaluations + r.cache_hits, 4 * 12 + 29 * 4 * 11);
    let per_island: u64 = r.island_rows().map(|i| i.evaluations + i.cache_hits).sum();
    assert_eq!(per_island, r.evaluations + r.cache_hits);
    // The requests carry their keys.
    let mut again = Archipelago::from_document(&d, rec.problem.variables(), None).unwrap();
    let batch = again.begin_generation().unwrap().to_vec();
    assert!(batch
        .iter()
        .all(|q| q.generation == 0 && q.island < 4 && q.index < 12));
    let keys: HashSet<_> = batch.iter().map(|q| (q.island, q.index)).collect();
    assert_eq!(keys.len(), batch.len());
}

/// Fails (NaN) on half the domain and panics on a small part of it.
struct Fragile(Vec<Variable>);

impl Problem for Fragile {
    fn variables(&self) -> &[Variable] {
        &self.0
    }
    fn evaluate(&self, genes: &[f64]) -> f64 {
        if genes[0] > 0.9 {
            panic!("simulated solver crash");
        }
        if genes[1] < 0.0 {
            f64::NAN
        } else {
            genes.iter().map(|g| g * g).sum()
        }
    }
}

#[test]
fn failed_evaluations_get_the_penalty_and_are_counted() {
    let vars: Vec<Variable> = (0..3)
        .map(|i| Variable {
            name: format!("x{i}"),
            lower: -1.0,
            upper: 1.0,
            integer: false,
        })
        .collect();
    let problem: Arc<dyn Problem> = Arc::new(Fragile(vars.clone()));
    // The solver crashes print a panic message; the pool turns them into failures.
    for penalty in ["", "failure_penalty = 1e6"] {
        let d = doc(&format!(
            "[ga]\npopulation = 10\ngenerations = 15\n{penalty}\n[islands]\ncount = 2"
        ));
        let mut ga = Archipelago::from_document(&d, &vars, None).unwrap();
        let mut pool = ThreadPoolEvaluator::new(problem.clone(), 2);
        let r = ga.run(&mut pool, |_| ControlFlow::Continue(())).unwrap();
        assert!(r.failures > 0);
        assert_eq!(r.failures, r.island_rows().map(|i| i.failures).sum::<u64>());
        assert!(r.best_fitness.is_finite() && r.best_genes[1] >= 0.0 && r.best_genes[0] <= 0.9);
        for island in ga.islands() {
            for m in island.members() {
                assert!(!m.fitness.is_nan());
                if m.genes[1] < 0.0 || m.genes[0] > 0.9 {
                    assert_eq!(
                        m.fitness,
                        if penalty.is_empty() {
                            f64::INFINITY
                        } else {
                            1e6
                        }
                    );
                }
            }
        }
    }
}

#[test]
fn termination_criteria() {
    let base = RASTRIGIN.replace("generations = 30", "generations = 1000");
    let r = run(
        &base.replace("population = 12", "population = 12\nmax_evaluations = 500"),
        1,
        1,
    );
    assert_eq!(r.stop, StopReason::Evaluations);
    assert!(r.evaluations >= 500 && r.evaluations < 500 + 48);
    let r = run(
        &base.replace("population = 12", "population = 12\ntarget_fitness = 20.0"),
        1,
        1,
    );
    assert_eq!(r.stop, StopReason::Target);
    assert!(r.best_fitness <= 20.0);
    let r = run(
        &base.replace("population = 12", "population = 12\nstagnation = 5"),
        1,
        1,
    );
    assert_eq!(r.stop, StopReason::Stagnation);
    let n = r.history.len();
    assert!(r.history[n - 6..]
        .iter()
        .all(|g| g.best_fitness == r.best_fitness));
    let r = run(
        &base.replace("population = 12", "population = 12\ntime_limit = 1e-9"),
        1,
        1,
    );
    assert_eq!((r.stop, r.generations), (StopReason::TimeLimit, 1));
    let r = run(RASTRIGIN, 1, 1);
    assert_eq!((r.stop, r.generations), (StopReason::Generations, 30));

    // The callback can stop a run; the history is a prefix of the full run's.
    let d = doc(RASTRIGIN);
    let p = problem::build(&d).unwrap();
    let mut ga = Archipelago::from_document(&d, p.variables(), Some(1)).unwrap();
    let mut pool = ThreadPoolEvaluator::new(p, 1);
    let short = ga
        .run(&mut pool, |g| {
            if g.generation == 9 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!((short.stop, short.generations), (StopReason::Stopped, 10));
    assert_eq!(short.history[..], r.history[..10]);
    assert!(matches!(
        ga.begin_generation(),
        Err(StepError::Finished(StopReason::Stopped))
    ));
}

#[test]
fn begin_finish_protocol_checks_its_caller() {
    let d = doc(RASTRIGIN);
    let p = problem::build(&d).unwrap();
    let mut ga = Archipelago::from_document(&d, p.variables(), None).unwrap();
    assert_eq!(
        ga.finish_generation(&[]).unwrap_err(),
        StepError::NothingPending
    );
    let n = ga.begin_generation().unwrap().len();
    assert_eq!(n, 48);
    assert_eq!(
        ga.begin_generation().unwrap().len(),
        n,
        "asking again gives the same batch"
    );
    assert_eq!(
        ga.finish_generation(&[1.0]).unwrap_err(),
        StepError::WrongCount {
            expected: 48,
            got: 1
        }
    );
    let fitness: Vec<f64> = ga
        .begin_generation()
        .unwrap()
        .iter()
        .map(|r| p.evaluate(&r.genes))
        .collect();
    let record = ga.finish_generation(&fitness).unwrap();
    assert_eq!((record.generation, record.evaluations), (0, 48));
    assert_eq!(ga.generation(), 1);
}

#[test]
fn binary_ga_and_integer_variables_run() {
    let vars = vec![
        Variable {
            name: "n".into(),
            lower: -10.0,
            upper: 10.0,
            integer: true,
        },
        Variable {
            name: "x".into(),
            lower: -5.0,
            upper: 5.0,
            integer: false,
        },
    ];
    for encoding in ["real", "binary"] {
        let d = doc(&format!(
            "[ga]\nencoding = \"{encoding}\"\npopulation = 20\ngenerations = 40"
        ));
        let mut ga = Archipelago::from_document(&d, &vars, None).unwrap();
        let p: Arc<dyn Problem> = Arc::new(Sphere2(vars.clone()));
        let r = ga
            .run(&mut ThreadPoolEvaluator::new(p, 1), |_| {
                ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(r.best_genes[0].fract(), 0.0, "{encoding}");
        assert!(r.best_fitness < 0.5, "{encoding}: {}", r.best_fitness);
    }
}

struct Sphere2(Vec<Variable>);

impl Problem for Sphere2 {
    fn variables(&self) -> &[Variable] {
        &self.0
    }
    fn evaluate(&self, genes: &[f64]) -> f64 {
        genes.iter().map(|g| g * g).sum()
    }
}

#[test]
fn a_resumed_run_continues_exactly() {
    for text in [
        RASTRIGIN.to_string(),
        RASTRIGIN.replace("population = 12", "population = 12\nencoding = \"binary\""),
    ] {
        let full = run(&text, 1, 5);
        let d = doc(&text);
        let p = problem::build(&d).unwrap();
        let mut pool = ThreadPoolEvaluator::new(p.clone(), 2);
        let mut first = Archipelago::from_document(&d, p.variables(), Some(5)).unwrap();
        // Stop after generation 10 (11 done, between two migrations) and resume from there.
        first
            .run(&mut pool, |g| {
                if g.generation == 10 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        let mut checkpoint = first.checkpoint().unwrap();
        checkpoint.stop = None; // it was stopped by the callback; resume as if it had not been
        let bytes =
            bincode::serde::encode_to_vec(&checkpoint, bincode::config::standard()).unwrap();
        let (restored, _): (dlga_ga::Checkpoint, _) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
        assert_eq!(
            serde_json::to_string(&restored).unwrap(),
            serde_json::to_string(&checkpoint).unwrap()
        );
        let mut second = Archipelago::from_document(&d, p.variables(), Some(5))
            .unwrap()
            .resume(restored)
            .unwrap();
        let resumed = second
            .run(&mut pool, |_| ControlFlow::Continue(()))
            .unwrap();
        assert_eq!(
            serde_json::to_string(&resumed).unwrap(),
            serde_json::to_string(&full).unwrap()
        );

        // A checkpoint after an earlier one holds only the cache's entries and the history's
        // records since; resumed alone it is refused, and each part of one after more than the
        // run holds is whole.
        let known = Known {
            cache: checkpoint.cache.len() as u64 / 2,
            history: 4,
        };
        assert!(known.cache > 0 && checkpoint.history.len() == 11);
        let later = first.checkpoint_after(known).unwrap();
        assert_eq!((later.cache_from, later.history_from), (known.cache, 4));
        assert_eq!(later.cache, checkpoint.cache[known.cache as usize..]);
        assert_eq!(
            serde_json::to_string(&later.history).unwrap(),
            serde_json::to_string(&checkpoint.history[4..]).unwrap()
        );
        for partial in [
            Known {
                history: 0,
                ..known
            },
            Known { cache: 0, ..known },
            known,
        ] {
            assert!(matches!(
                Archipelago::from_document(&d, p.variables(), Some(5))
                    .unwrap()
                    .resume(first.checkpoint_after(partial).unwrap()),
                Err(StepError::Checkpoint(_))
            ));
        }
        let beyond = first
            .checkpoint_after(Known {
                cache: checkpoint.cache.len() as u64 + 5,
                history: 12,
            })
            .unwrap();
        assert_eq!(
            (beyond.cache_from, beyond.cache.len()),
            (0, checkpoint.cache.len())
        );
        assert_eq!((beyond.history_from, beyond.history.len()), (0, 11));

        // Checkpoints are refused mid-batch and from another configuration.
        let mut busy = Archipelago::from_document(&d, p.variables(), Some(5)).unwrap();
        busy.begin_generation().unwrap();
        assert_eq!(busy.checkpoint().unwrap_err(), StepError::BatchPending);
        let other = Archipelago::from_document(&d, p.variables(), Some(6)).unwrap();
        assert!(matches!(
            other.resume(checkpoint.clone()),
            Err(StepError::Checkpoint(_))
        ));
    }
}
