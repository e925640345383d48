//! An archipelago split over two "processes" (here two threads, each hosting half the islands,
//! exchanging emigrants through memory) gives every island exactly the history of the one-process
//! run (populations, statistics, immigrants; only the split of offspring between evaluations and
//! cache hits may differ), for several migration policies, including those that draw random
//! numbers, and for the binary encoding; and the same for NSGA-II islands (several objectives),
//! a half resumed from its checkpoint midway included, whose two archives together hold the
//! one-process run's front.

use dlga_ga::migration::{Emigrants, ExchangeError, MigrantExchange};
use dlga_ga::pareto::constrained_dominates;
use dlga_ga::pareto_archipelago::{ParetoError, ParetoIslandRecord};
use dlga_ga::problem;
use dlga_ga::problem::{MultiFunction, MultiFunctionProblem, MultiProblem};
use dlga_ga::{Archipelago, GaConfig, IslandRecord, IslandsConfig, ParetoArchipelago};
use dlga_ga::{ParetoResult, ThreadPoolEvaluator};
use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex};

/// Every emigrant message ever sent, keyed (generation, island), shared by the threads.
#[derive(Clone, Default)]
struct Board(Arc<(Mutex<Sent>, Condvar)>);

type Sent = HashMap<(u64, u32), Emigrants>;

impl MigrantExchange for Board {
    fn exchange(
        &mut self,
        generation: u64,
        outgoing: &[Emigrants],
        needed: &[u32],
    ) -> Result<Vec<Emigrants>, ExchangeError> {
        let (map, cv) = &*self.0;
        let mut m = map.lock().unwrap();
        for e in outgoing {
            m.insert((generation, e.island), e.clone());
        }
        cv.notify_all();
        loop {
            if needed.iter().all(|s| m.contains_key(&(generation, *s))) {
                return Ok(needed
                    .iter()
                    .map(|s| m[&(generation, *s)].clone())
                    .collect());
            }
            m = cv.wait(m).unwrap();
        }
    }
}

fn doc(variant: &str) -> toml::Table {
    format!(
        r#"
[problem]
kind = "rastrigin"
dimension = 5
[ga]
population = 10
generations = 25
seed = 3
{variant}
[islands]
count = 4
migration_interval = 2
migrants = 2
"#
    )
    .parse()
    .unwrap()
}

fn rows(text: &toml::Table, hosted: Option<&[u32]>, board: Board) -> Vec<IslandRecord> {
    let p = problem::build(text).unwrap();
    let mut ga = Archipelago::from_document(text, p.variables(), None).unwrap();
    if let Some(h) = hosted {
        ga.host_only(h).unwrap();
    }
    let mut pool = ThreadPoolEvaluator::new(p, 1);
    let mut exchange = board;
    while ga.stop_reason().is_none() {
        ga.step_with(&mut pool, &mut exchange).unwrap();
    }
    ga.result().island_rows().cloned().collect()
}

/// The record without the two columns that depend on which genomes the process's cache has seen:
/// a genome bred independently on islands of two processes is evaluated by both, while one
/// process evaluates it once and counts a cache hit (fitness and everything else are the same).
fn without_counts(r: &IslandRecord) -> IslandRecord {
    IslandRecord {
        evaluations: 0,
        cache_hits: 0,
        ..r.clone()
    }
}

#[test]
fn two_halves_give_the_one_process_history() {
    // ([ga] additions, [islands] additions)
    let cases = [
        ("", "topology = \"ring\""),
        (
            "",
            "topology = \"fully_connected\"\nemigrants = \"random\"\nreplacement = \"random\"",
        ),
        (
            "encoding = \"binary\"\nprecision = 1e-2",
            "topology = \"random\"\nrandom_degree = 2\nemigrants = \"tournament\"\nreplacement = \"if_better\"",
        ),
    ];
    for (ga, islands) in cases {
        let mut text = doc(ga);
        let extra: toml::Table = islands.parse().unwrap();
        let t = text.get_mut("islands").unwrap().as_table_mut().unwrap();
        t.extend(extra);
        let whole = rows(&text, None, Board::default());
        let board = Board::default();
        let (a, b) = std::thread::scope(|s| {
            let ha = s.spawn(|| rows(&text, Some(&[0, 1]), board.clone()));
            let hb = s.spawn(|| rows(&text, Some(&[2, 3]), board.clone()));
            (ha.join().unwrap(), hb.join().unwrap())
        });
        let mut split: Vec<IslandRecord> = a.into_iter().chain(b).collect();
        split.sort_by_key(|r| (r.generation, r.island));
        assert_eq!(whole.len(), split.len(), "{islands}");
        for (w, s) in whole.iter().zip(&split) {
            assert_eq!(
                serde_json::to_string(&without_counts(w)).unwrap(),
                serde_json::to_string(&without_counts(s)).unwrap(),
                "{islands}"
            );
            assert_eq!(
                w.evaluations + w.cache_hits,
                s.evaluations + s.cache_hits,
                "the same offspring"
            );
            assert!(s.evaluations >= w.evaluations, "a split cache knows less");
        }
        assert!(whole.iter().any(|r| r.immigrants > 0), "migration happened");
    }
}

#[test]
fn bad_host_lists_and_split_termination_are_refused() {
    let text = doc("");
    let p = problem::build(&text).unwrap();
    let mut ga = Archipelago::from_document(&text, p.variables(), None).unwrap();
    assert!(ga.host_only(&[4]).unwrap_err().to_string().contains("0..3"));
    assert!(ga.host_only(&[]).is_err());
    let text = doc("stagnation = 5");
    let mut ga = Archipelago::from_document(&text, p.variables(), None).unwrap();
    assert!(ga
        .host_only(&[0, 1])
        .unwrap_err()
        .to_string()
        .contains("stagnation"));
    assert!(
        ga.host_only(&[0, 1, 2, 3]).is_ok(),
        "hosting all is a one-process run"
    );
}

/// A ZDT1 run of NSGA-II islands (`text`: its `[ga]` and `[islands]`), hosting `hosted` only,
/// against the reference point (1, 1); with `restart`, taken as a checkpoint after that
/// generation and resumed into a new archipelago, as a killed process is.
fn pareto_run(
    text: &str,
    hosted: Option<&[u32]>,
    board: Board,
    restart: Option<u64>,
) -> ParetoResult {
    let doc: toml::Table = text.parse().unwrap();
    let problem: Arc<dyn MultiProblem> = Arc::new(MultiFunctionProblem::new(MultiFunction::Zdt1));
    let ga = GaConfig::from_document(&doc, None).unwrap();
    let islands = IslandsConfig::from_document(&doc, ga.population).unwrap();
    let fresh = || {
        let mut run = ParetoArchipelago::new(
            &ga,
            &islands,
            problem.variables(),
            problem.objectives(),
            Some(vec![1.0, 1.0]),
        )
        .unwrap();
        if let Some(h) = hosted {
            run.host_only(h).unwrap();
        }
        run
    };
    let mut run = fresh();
    let mut pool = ThreadPoolEvaluator::multi(problem.clone(), 1);
    let mut exchange = board;
    while run.stop_reason().is_none() {
        run.step_with(&mut pool, &mut exchange).unwrap();
        if restart == Some(run.generation()) {
            run = fresh().resume(run.checkpoint().unwrap()).unwrap();
        }
    }
    run.result()
}

/// As [`without_counts`], for an NSGA-II island.
fn pareto_without_counts(r: &ParetoIslandRecord) -> ParetoIslandRecord {
    ParetoIslandRecord {
        evaluations: 0,
        cache_hits: 0,
        ..r.clone()
    }
}

/// The objective vectors (as bits) of the designs of `solutions` that no other one dominates.
fn non_dominated(solutions: &[&dlga_ga::pareto::Solution]) -> std::collections::BTreeSet<Vec<u64>> {
    solutions
        .iter()
        .filter(|s| {
            !solutions
                .iter()
                .any(|o| constrained_dominates(&o.evaluation, &s.evaluation))
        })
        .map(|s| {
            s.evaluation
                .objectives
                .iter()
                .map(|x| x.to_bits())
                .collect()
        })
        .collect()
}

const PARETO: &str = "[ga]\nalgorithm = \"nsga2\"\npopulation = 20\ngenerations = 30\nseed = 3\n\
                      [islands]\ncount = 4\nmigration_interval = 5\nmigrants = 2\n";

#[test]
fn two_halves_of_nsga2_islands_one_resumed_give_the_one_process_islands_and_front() {
    let whole = pareto_run(PARETO, None, Board::default(), None);
    let board = Board::default();
    // The first half is also checkpointed and resumed midway, between two migrations.
    let (a, b) = std::thread::scope(|s| {
        let ha = s.spawn(|| pareto_run(PARETO, Some(&[0, 1]), board.clone(), Some(12)));
        let hb = s.spawn(|| pareto_run(PARETO, Some(&[2, 3]), board.clone(), None));
        (ha.join().unwrap(), hb.join().unwrap())
    });
    assert_eq!(
        (a.hosted.clone(), b.hosted.clone()),
        (vec![0, 1], vec![2, 3])
    );
    for (g, w) in whole.history.iter().enumerate() {
        let split: Vec<&ParetoIslandRecord> = a.history[g]
            .islands
            .iter()
            .chain(&b.history[g].islands)
            .collect();
        assert_eq!(w.islands.len(), split.len());
        for (w, s) in w.islands.iter().zip(split) {
            assert_eq!(
                pareto_without_counts(w),
                pareto_without_counts(s),
                "generation {g}"
            );
            assert_eq!(w.evaluations + w.cache_hits, s.evaluations + s.cache_hits);
        }
    }
    assert!(
        whole.history.iter().any(|g| g.migrants > 0),
        "migration happened"
    );
    // Each process's archive holds its islands' non-dominated designs; together (what neither
    // dominates) they are the one-process archive, which never had to drop a design for room.
    assert!(whole.front.len() < 1000, "{}", whole.front.len());
    let both: Vec<_> = a.front.iter().chain(&b.front).collect();
    let one: Vec<_> = whole.front.iter().collect();
    assert_eq!(non_dominated(&both), non_dominated(&one));
    assert!(a.front.len() < whole.front.len() || b.front.len() < whole.front.len());
}

#[test]
fn a_split_nsga2_run_needs_a_reference_point_and_generations_only() {
    let doc: toml::Table = PARETO.parse().unwrap();
    let ga = GaConfig::from_document(&doc, None).unwrap();
    let islands = IslandsConfig::from_document(&doc, ga.population).unwrap();
    let problem = MultiFunctionProblem::new(MultiFunction::Zdt1);
    let build = |ga: &GaConfig, reference| {
        ParetoArchipelago::new(ga, &islands, problem.variables(), 2, reference).unwrap()
    };
    let err = build(&ga, None).host_only(&[0, 1]).unwrap_err();
    assert_eq!(err, ParetoError::SplitNeedsReferencePoint);
    assert!(
        err.to_string().contains("[problem] reference_point"),
        "{err}"
    );
    // Hosting every island is no split: the point may be derived.
    build(&ga, None).host_only(&[0, 1, 2, 3]).unwrap();
    let err = build(&ga, Some(vec![1.0, 1.0]))
        .host_only(&[4])
        .unwrap_err();
    assert!(err.to_string().contains("island 4 does not exist"), "{err}");
    let doc: toml::Table = PARETO
        .replace("seed = 3", "seed = 3\nmax_evaluations = 500")
        .parse()
        .unwrap();
    let limited = GaConfig::from_document(&doc, None).unwrap();
    let err = build(&limited, Some(vec![1.0, 1.0]))
        .host_only(&[0])
        .unwrap_err();
    assert!(err.to_string().contains("[ga] generations only"), "{err}");
}
