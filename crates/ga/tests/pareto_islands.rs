//! NSGA-II on islands (`[ga] algorithm = "nsga2"`): quality on ZDT1 against its analytic
//! hypervolume with migration, bit-for-bit determinism with 1 or 3 evaluator threads and with
//! or without the cache, exact resume from a checkpoint, islands without migration evolving as
//! lone populations, the derived reference point, and the `[problem]`/`[ga]` fields' bad input.

use dlga_ga::nsga2::Nsga2;
use dlga_ga::problem::{self, Evaluation, MultiFunction, MultiFunctionProblem, MultiProblem};
use dlga_ga::{island::Breeding, ThreadPoolEvaluator};
use dlga_ga::{GaConfig, IslandsConfig, ParetoArchipelago, ParetoCheckpoint, ParetoResult};
use std::sync::Arc;

fn doc(text: &str) -> toml::Table {
    text.parse().expect("test TOML")
}

fn zdt1() -> Arc<dyn MultiProblem> {
    Arc::new(MultiFunctionProblem::new(MultiFunction::Zdt1))
}

/// A run of `problem` from the `[ga]`/`[islands]` of `text`.
fn archipelago(
    text: &str,
    problem: &dyn MultiProblem,
    reference: Option<Vec<f64>>,
) -> ParetoArchipelago {
    let d = doc(text);
    let ga = GaConfig::from_document(&d, None).expect("valid [ga]");
    let islands = IslandsConfig::from_document(&d, ga.population).expect("valid [islands]");
    ParetoArchipelago::new(
        &ga,
        &islands,
        problem.variables(),
        problem.objectives(),
        reference,
    )
    .expect("valid run")
}

const FOUR_ISLANDS: &str =
    "[ga]\nalgorithm = \"nsga2\"\npopulation = 20\ngenerations = 250\nseed = 3\n\
     [islands]\ncount = 4\nmigration_interval = 5\nmigrants = 2\n";

/// Every bit of a result that a run's behaviour decides (not its wall-clock time).
fn fingerprint(r: &ParetoResult) -> Vec<u64> {
    let mut bits = Vec::new();
    for s in &r.front {
        bits.extend(s.member.genes.iter().map(|g| g.to_bits()));
        bits.extend(s.evaluation.objectives.iter().map(|f| f.to_bits()));
    }
    for g in &r.history {
        bits.extend([g.hypervolume.to_bits(), g.front as u64, g.migrants]);
        for i in &g.islands {
            bits.extend([i.hypervolume.to_bits(), i.front as u64, i.immigrants]);
        }
    }
    bits.extend(r.reference_point.iter().flatten().map(|x| x.to_bits()));
    bits
}

#[test]
fn four_islands_of_twenty_reach_zdt1s_front_and_exchange_non_dominated_members() {
    let problem = zdt1();
    let mut run = archipelago(FOUR_ISLANDS, &*problem, Some(vec![1.0, 1.0]));
    let r = run
        .run(&mut ThreadPoolEvaluator::multi(problem, 2))
        .expect("run");
    assert_eq!(r.generations, 250);
    assert_eq!(r.evaluations + r.cache_hits, 4 * 20 * 250);
    let last = r.history.last().expect("history").hypervolume;
    // 2/3 is the whole area under ZDT1's front; the archive (up to 1,000 designs) of four
    // 20-member islands comes within 0.0075 of it (measured 0.66266 with 261 designs for this
    // seed), the bound a single population of 100 meets with the same number of evaluations.
    assert!(
        last < 2.0 / 3.0 && 2.0 / 3.0 - last < 0.0075,
        "hypervolume {last}"
    );
    for s in &r.front {
        let d = MultiFunction::Zdt1.front_distance(&s.evaluation.objectives);
        assert!((0.0..0.02).contains(&d), "distance {d}");
    }
    // Migration every 5 generations, and some immigrants stay.
    assert!(r.history.iter().map(|g| g.migrants).sum::<u64>() > 0);
    assert!(r
        .history
        .iter()
        .filter(|g| (g.generation + 1) % 5 != 0)
        .all(|g| g.migrants == 0));
    // The hypervolume of the archive never falls (it only gains non-dominated designs, and a
    // design leaves only for one that dominates it or for room, at the crowded middle).
    let hv: Vec<f64> = r.history.iter().map(|g| g.hypervolume).collect();
    assert!(hv[249] >= hv[100] && hv[100] >= hv[10], "{:?}", &hv[..12]);
}

#[test]
fn a_seeded_run_is_the_same_with_one_or_three_threads_and_with_or_without_the_cache() {
    let text = FOUR_ISLANDS.replace("generations = 250", "generations = 30");
    let problem = zdt1();
    let with = |text: &str, threads| {
        archipelago(text, &*problem, None)
            .run(&mut ThreadPoolEvaluator::multi(problem.clone(), threads))
            .expect("run")
    };
    let one = with(&text, 1);
    let three = with(&text, 3);
    assert_eq!(fingerprint(&one), fingerprint(&three));
    assert_eq!(one.evaluations, three.evaluations);
    let uncached = with(&text.replace("[islands]", "cache = false\n[islands]"), 3);
    assert_eq!(fingerprint(&one), fingerprint(&uncached));
    assert_eq!(uncached.cache_hits, 0);
    assert_eq!(uncached.evaluations, one.evaluations + one.cache_hits);
    // Another seed is another run.
    let other = with(&text.replace("seed = 3", "seed = 4"), 1);
    assert_ne!(fingerprint(&one), fingerprint(&other));
}

#[test]
fn a_run_resumed_from_its_checkpoint_ends_bit_for_bit_as_the_whole_run() {
    let text = FOUR_ISLANDS.replace("generations = 250", "generations = 25");
    let problem = zdt1();
    let mut pool = ThreadPoolEvaluator::multi(problem.clone(), 2);
    let whole = archipelago(&text, &*problem, None)
        .run(&mut pool)
        .expect("run");
    let mut first = archipelago(&text, &*problem, None);
    for _ in 0..12 {
        first.step(&mut pool).expect("generation");
    }
    let checkpoint = first.checkpoint().expect("between generations");
    // Through bincode, as the coordinator stores it (failed evaluations are infinite).
    let bytes = bincode::serde::encode_to_vec(&checkpoint, bincode::config::standard()).unwrap();
    let (read, _): (ParetoCheckpoint, usize) =
        bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
    assert_eq!(read, checkpoint);
    let resumed = archipelago(&text, &*problem, None)
        .resume(read)
        .expect("same run")
        .run(&mut pool)
        .expect("rest of the run");
    assert_eq!(fingerprint(&resumed), fingerprint(&whole));
    assert_eq!(
        (resumed.evaluations, resumed.cache_hits),
        (whole.evaluations, whole.cache_hits)
    );
    // Another run's checkpoint is refused with what differs.
    let other = archipelago(&text.replace("seed = 3", "seed = 9"), &*problem, None);
    let e = other.resume(checkpoint).unwrap_err();
    assert!(e.to_string().contains("seed is 3"), "{e}");
}

#[test]
fn without_migration_each_island_evolves_as_a_lone_nsga2_population() {
    let text =
        "[ga]\nalgorithm = \"nsga2\"\npopulation = 12\ngenerations = 15\nseed = 5\ncache = false\n\
                [islands]\ncount = 3\nmigrants = 0\n";
    let problem = zdt1();
    let mut pool = ThreadPoolEvaluator::multi(problem.clone(), 2);
    let mut run = archipelago(text, &*problem, None);
    run.run(&mut pool).expect("run");
    let config = GaConfig::from_document(&doc(text), None).unwrap();
    for index in 0..3 {
        let breeding = Breeding::new(&config, problem.variables().into()).unwrap();
        let mut alone = Nsga2::new(breeding, 2, 5, index);
        for _ in 0..15 {
            let batch = alone.begin_generation();
            let evaluations = dlga_ga::BatchEvaluator::evaluate_batch(&mut pool, &batch);
            alone.finish_generation(evaluations).unwrap();
        }
        assert_eq!(
            alone.population(),
            run.islands()[index as usize].population(),
            "island {index}"
        );
    }
}

#[test]
fn the_derived_reference_point_is_generation_zeros_worst_plus_a_tenth_of_the_range() {
    let text =
        "[ga]\nalgorithm = \"nsga2\"\npopulation = 10\ngenerations = 3\n[islands]\ncount = 2\n";
    let problem = zdt1();
    let mut run = archipelago(text, &*problem, None);
    assert_eq!(run.reference_point(), None);
    let batch = run.begin_generation().unwrap().to_vec();
    let evaluations: Vec<Evaluation> = batch.iter().map(|r| problem.evaluate(&r.genes)).collect();
    run.finish_generation(&evaluations).unwrap();
    let expected: Vec<f64> = (0..2)
        .map(|k| {
            let values = evaluations.iter().map(|e| e.objectives[k]);
            let hi = values.clone().fold(f64::NEG_INFINITY, f64::max);
            let lo = values.fold(f64::INFINITY, f64::min);
            hi + 0.1 * (hi - lo)
        })
        .collect();
    assert_eq!(run.reference_point(), Some(expected.as_slice()));
    // It stays for the run and is in the result, said to be derived.
    run.run(&mut ThreadPoolEvaluator::multi(problem, 1))
        .unwrap();
    let r = run.result();
    assert_eq!(r.reference_point, Some(expected));
    assert!(r.reference_derived);
    assert!(r.history.iter().all(|g| g.hypervolume > 0.0));
}

#[test]
fn bad_multi_objective_settings_name_the_field_and_what_is_allowed() {
    let driveline = "[problem]\nkind = \"driveline\"\n[[problem.variable]]\npath = \"lash.gap\"\nlower = 0.02\nupper = 0.06\n";
    for (text, field, says) in [
        (
            driveline.to_string(),
            "objective",
            "required for the driveline",
        ),
        (
            driveline.replace(
                "kind = \"driveline\"",
                "kind = \"driveline\"\nobjectives = [\"a\"]",
            ),
            "objectives",
            "two or more different",
        ),
        (
            driveline.replace(
                "kind = \"driveline\"",
                "kind = \"driveline\"\nobjectives = [\"a\", \"b\"]\nobjective = \"a\"",
            ),
            "objectives",
            "not two",
        ),
        (
            driveline.replace(
                "kind = \"driveline\"",
                "kind = \"driveline\"\nobjectives = [\"a\", \"b\"]\nreference_point = [1.0]",
            ),
            "reference_point",
            "2 finite numbers",
        ),
        (
            driveline.replace(
                "kind = \"driveline\"",
                "kind = \"driveline\"\nobjective = \"a\"\nreference_point = [1.0]",
            ),
            "reference_point",
            "only with several objectives",
        ),
        (
            format!(
                "{}[[problem.constraint]]\nobjective = \"a\"\nmax = 1\n",
                driveline.replace(
                    "kind = \"driveline\"",
                    "kind = \"driveline\"\nobjective = \"a\""
                )
            ),
            "constraint",
            "only with several objectives",
        ),
        (
            format!(
                "{}[[problem.constraint]]\nmax = 1\n",
                driveline.replace(
                    "kind = \"driveline\"",
                    "kind = \"driveline\"\nobjectives = [\"a\", \"b\"]"
                )
            ),
            "objective",
            "the objective to bound",
        ),
        (
            "[problem]\nkind = \"zdt1\"\nreference_point = [1, 2, 3]\n".to_string(),
            "reference_point",
            "2 finite numbers",
        ),
    ] {
        let e = problem::ProblemSpec::from_document(&doc(&text)).unwrap_err();
        assert_eq!(e.field, field, "{text}: {e}");
        assert!(e.to_string().contains(says), "{text}: {e}");
    }
    // NSGA-II needs several objectives, and the generational GA refuses them.
    let e = match problem::build_multi(&doc("[problem]\nkind = \"sphere\"\ndimension = 3\n")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("sphere has one objective"),
    };
    assert!(
        e.contains("`algorithm`") && e.contains("two or more objectives"),
        "{e}"
    );
    let e = match problem::build(&doc("[problem]\nkind = \"zdt2\"\n")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("zdt2 has two objectives"),
    };
    assert!(e.contains("\"nsga2\" for a problem of 2 objectives"), "{e}");
    // Criteria that need one best fitness.
    for field in ["target_fitness = 1.0", "stagnation = 5"] {
        let e = GaConfig::from_document(
            &doc(&format!("[ga]\nalgorithm = \"nsga2\"\n{field}\n")),
            None,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("not with algorithm = \"nsga2\""),
            "{e}"
        );
    }
    let e = GaConfig::from_document(&doc("[ga]\nalgorithm = \"moead\"\n"), None).unwrap_err();
    assert!(e.to_string().contains("\"nsga2\""), "{e}");
}
