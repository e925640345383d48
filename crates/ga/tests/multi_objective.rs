//! The multi-objective engine against hand-made sets and analytic results: dominance and
//! constrained domination, non-dominated sorting, crowding distance, the archive, the hypervolume
//! (hand-computed, inclusion-exclusion, the analytic fronts of ZDT1-3 and DTLZ2), the test
//! problems' fronts, and NSGA-II: quality on ZDT1, constraints, failures, migrants, the
//! begin/finish protocol, and bit-for-bit determinism with 1 or several evaluator threads.

use dlga_ga::island::{Breeding, Member};
use dlga_ga::nsga2::{Nsga2, Nsga2Error, Nsga2Run};
use dlga_ga::pareto::hypervolume::check_reference;
use dlga_ga::pareto::{
    clipped_hypervolume, constrained_dominates, crowding_distance, dominates, hypervolume,
    non_dominated_sort, Archive, HypervolumeError, Solution,
};
use dlga_ga::problem::multi_functions::ZDT3_PIECES;
use dlga_ga::problem::{Evaluation, MultiFunction, MultiFunctionProblem, MultiProblem, Variable};
use dlga_ga::{GaConfig, ThreadPoolEvaluator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use std::num::NonZeroUsize;
use std::sync::Arc;

fn feasible(objectives: &[f64]) -> Evaluation {
    Evaluation::unconstrained(objectives.to_vec())
}

fn infeasible(objectives: &[f64], violation: f64) -> Evaluation {
    Evaluation {
        objectives: objectives.to_vec(),
        violation,
    }
}

fn solution(evaluation: Evaluation) -> Solution {
    Solution {
        member: Member {
            genes: evaluation.objectives.clone(),
            bits: Vec::new(),
            fitness: f64::NAN,
        },
        evaluation,
    }
}

fn objectives_of(solutions: &[Solution]) -> Vec<Vec<f64>> {
    solutions
        .iter()
        .map(|s| s.evaluation.objectives.clone())
        .collect()
}

/// The `[ga]` defaults but for population and generations.
fn breeding(problem: &dyn MultiProblem, population: usize, generations: u64) -> Breeding {
    let doc: toml::Table = format!("[ga]\npopulation = {population}\ngenerations = {generations}")
        .parse()
        .expect("test TOML");
    let config = GaConfig::from_document(&doc, None).expect("valid [ga]");
    Breeding::new(&config, problem.variables().into()).expect("real coding")
}

fn run(
    problem: Arc<dyn MultiProblem>,
    population: usize,
    generations: u64,
    seed: u64,
    threads: usize,
) -> Nsga2Run {
    let objectives = problem.objectives();
    let mut ga = Nsga2::new(
        breeding(&*problem, population, generations),
        objectives,
        seed,
        0,
    );
    ga.run(
        generations,
        &vec![1.0; objectives],
        NonZeroUsize::new(population).expect("population > 0"),
        &mut ThreadPoolEvaluator::multi(problem, threads),
    )
    .expect("run")
}

#[test]
fn dominance_and_constrained_domination() {
    assert!(dominates(&[1.0, 2.0], &[1.0, 3.0]));
    assert!(!dominates(&[1.0, 3.0], &[1.0, 2.0]));
    assert!(
        !dominates(&[1.0, 2.0], &[1.0, 2.0]),
        "equal points do not dominate"
    );
    assert!(!dominates(&[0.0, 3.0], &[1.0, 2.0]), "a trade-off");
    assert!(!dominates(&[f64::NAN, 0.0], &[1.0, 1.0]) && !dominates(&[0.0, 0.0], &[f64::NAN, 1.0]));

    // Feasible beats infeasible whatever the objectives.
    let good = feasible(&[5.0, 5.0]);
    let bad = infeasible(&[0.0, 0.0], 0.1);
    assert!(constrained_dominates(&good, &bad) && !constrained_dominates(&bad, &good));
    // Of two infeasible ones the smaller violation, whatever the objectives.
    let worse = infeasible(&[0.0, 0.0], 0.5);
    assert!(constrained_dominates(&bad, &worse) && !constrained_dominates(&worse, &bad));
    assert!(
        !constrained_dominates(&bad, &infeasible(&[9.0, 9.0], 0.1)),
        "equal violation"
    );
    // Of two feasible ones plain dominance.
    assert!(constrained_dominates(
        &feasible(&[1.0, 1.0]),
        &feasible(&[1.0, 2.0])
    ));
    assert!(!constrained_dominates(
        &feasible(&[0.0, 2.0]),
        &feasible(&[1.0, 1.0])
    ));
    // A failed evaluation loses to everything that did not fail.
    let failed = Evaluation::failed(2);
    assert!(failed.has_failed() && !good.has_failed() && !bad.has_failed());
    assert!(constrained_dominates(&worse, &failed));
    for e in [
        infeasible(&[1.0, 1.0], f64::NAN),
        infeasible(&[1.0, 1.0], -1.0),
        feasible(&[1.0, f64::INFINITY]),
    ] {
        assert!(e.has_failed(), "{e:?}");
    }
}

#[test]
fn non_dominated_sort_on_a_hand_made_set() {
    let points: Vec<Vec<f64>> = [
        [1.0, 5.0], // 0: front 0
        [2.0, 3.0], // 1: front 0
        [4.0, 1.0], // 2: front 0
        [3.0, 4.0], // 3: dominated by 1
        [5.0, 5.0], // 4: dominated by 3 and 6
        [2.0, 3.0], // 5: equal to 1, so front 0 too
        [4.0, 2.0], // 6: dominated by 2
        [6.0, 1.0], // 7: dominated by 2
    ]
    .iter()
    .map(|p| p.to_vec())
    .collect();
    let fronts = non_dominated_sort(&points, |a, b| dominates(a, b));
    assert_eq!(fronts, vec![vec![0, 1, 2, 5], vec![3, 6, 7], vec![4]]);
    assert!(non_dominated_sort(&Vec::<Vec<f64>>::new(), |a, b| dominates(a, b)).is_empty());

    // Under constraints: the feasible ones by dominance first, then by violation.
    let evaluations = [
        infeasible(&[0.0, 0.0], 2.0),
        feasible(&[3.0, 3.0]),
        infeasible(&[0.0, 0.0], 1.0),
        feasible(&[1.0, 4.0]),
        feasible(&[4.0, 4.0]),
        infeasible(&[5.0, 5.0], 1.0),
    ];
    let fronts = non_dominated_sort(&evaluations, constrained_dominates);
    assert_eq!(fronts, vec![vec![1, 3], vec![4], vec![2, 5], vec![0]]);
}

#[test]
fn crowding_distance_on_hand_made_fronts() {
    // Ranges 4 and 5. (1, 3) has neighbours (0, 5) and (2, 2): 2/4 + 3/5; (2, 2) has (1, 3) and
    // (4, 0): 3/4 + 3/5.
    let front = [[0.0, 5.0], [2.0, 2.0], [1.0, 3.0], [4.0, 0.0]];
    let d = crowding_distance(&front);
    assert_eq!(d[0], f64::INFINITY);
    assert_eq!(d[3], f64::INFINITY);
    assert!(
        (d[2] - 1.1).abs() < 1e-15 && (d[1] - 1.35).abs() < 1e-15,
        "{d:?}"
    );

    // Three objectives: the middle point adds (2 - 0)/2 per objective.
    let d = crowding_distance(&[[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [2.0, 0.0, 2.0]]);
    assert!(
        d[0].is_infinite() && d[2].is_infinite() && d[1].is_infinite(),
        "{d:?}"
    );
    let d = crowding_distance(&[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]);
    assert_eq!(d[1], 3.0);

    // One or two points are all boundary; a zero range adds nothing; equal values keep order.
    assert_eq!(crowding_distance(&[[1.0, 1.0]]), vec![f64::INFINITY]);
    assert_eq!(
        crowding_distance(&[[1.0, 2.0], [2.0, 1.0]]),
        vec![f64::INFINITY; 2]
    );
    assert_eq!(
        crowding_distance(&[[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]),
        vec![f64::INFINITY, 0.0, f64::INFINITY]
    );
    assert!(crowding_distance(&Vec::<[f64; 2]>::new()).is_empty());
}

#[test]
fn archive_keeps_the_non_dominated_set_and_its_ends() {
    let mut a = Archive::new(NonZeroUsize::new(4).expect("4"));
    assert!(a.offer(&solution(feasible(&[0.0, 10.0]))));
    assert!(a.offer(&solution(feasible(&[10.0, 0.0]))));
    assert!(!a.offer(&solution(feasible(&[10.0, 1.0]))), "dominated");
    assert!(!a.offer(&solution(feasible(&[10.0, 0.0]))), "already there");
    assert!(!a.offer(&solution(Evaluation::failed(2))), "failed");
    assert!(a.offer(&solution(feasible(&[5.0, 6.0]))));
    assert!(
        a.offer(&solution(feasible(&[4.0, 4.0]))),
        "dominates (5, 6)"
    );
    assert_eq!(
        objectives_of(a.solutions()),
        vec![vec![0.0, 10.0], vec![10.0, 0.0], vec![4.0, 4.0]]
    );
    assert!(a.offer(&solution(feasible(&[6.0, 2.0]))));
    assert_eq!(a.solutions().len(), 4);
    // Full: (5, 3) enters, then the most crowded interior point leaves. Sorted by f1: (0, 10),
    // (4, 4), (5, 3), (6, 2), (10, 0); distances (ranges 10 and 10): (4, 4) 5/10 + 7/10,
    // (5, 3) 2/10 + 2/10, (6, 2) 5/10 + 3/10. So the newcomer leaves again.
    assert!(!a.offer(&solution(feasible(&[5.0, 3.0]))));
    assert_eq!(a.solutions().len(), 4);
    // (2, 7) enters: (0, 10), (2, 7), (4, 4), (6, 2), (10, 0); (2, 7) 4/10 + 6/10 = 1.0,
    // (4, 4) 4/10 + 5/10 = 0.9, (6, 2) 6/10 + 4/10 = 1.0: (4, 4) leaves, the ends stay.
    assert!(a.offer(&solution(feasible(&[2.0, 7.0]))));
    assert_eq!(
        objectives_of(a.solutions()),
        vec![
            vec![0.0, 10.0],
            vec![10.0, 0.0],
            vec![6.0, 2.0],
            vec![2.0, 7.0]
        ]
    );
    // Under constraints: infeasible ones stay only until a feasible one comes.
    let mut a = Archive::new(NonZeroUsize::new(10).expect("10"));
    assert!(a.offer(&solution(infeasible(&[1.0, 1.0], 2.0))));
    assert!(
        a.offer(&solution(infeasible(&[5.0, 5.0], 1.0))),
        "smaller violation"
    );
    assert_eq!(a.solutions().len(), 1);
    assert!(a.offer(&solution(feasible(&[9.0, 9.0]))));
    assert!(!a.offer(&solution(infeasible(&[0.0, 0.0], 0.5))));
    assert_eq!(objectives_of(a.solutions()), vec![vec![9.0, 9.0]]);
    assert_eq!(a.capacity(), 10);
}

#[test]
fn hypervolume_of_hand_made_sets() {
    let hv = |points: &[&[f64]], r: &[f64]| hypervolume(points, r).expect("valid input");
    // A staircase: 3 x 1 + 2 x 1 + 1 x 1.
    assert_eq!(
        hv(&[&[1.0, 3.0], &[2.0, 2.0], &[3.0, 1.0]], &[4.0, 4.0]),
        6.0
    );
    // A dominated point, a duplicate, and a point on the reference's edge add nothing.
    assert_eq!(
        hv(
            &[
                &[3.0, 1.0],
                &[1.0, 3.0],
                &[2.0, 2.0],
                &[3.0, 3.0],
                &[2.0, 2.0],
                &[0.0, 4.0]
            ],
            &[4.0, 4.0]
        ),
        6.0
    );
    assert_eq!(hv(&[], &[1.0, 1.0]), 0.0);
    assert_eq!(hv(&[&[2.0], &[0.5]], &[3.0]), 2.5);
    // Boxes in 3-D: one of 1 x 2 x 3; two of 4 and 2 overlapping in 1.
    assert_eq!(hv(&[&[0.0, 0.0, 0.0]], &[1.0, 2.0, 3.0]), 6.0);
    assert_eq!(
        hv(&[&[0.0, 0.0, 1.0], &[1.0, 1.0, 0.0]], &[2.0, 2.0, 2.0]),
        5.0
    );
    // Three boxes of 2: 3 x 2, less the three pairwise overlaps of 1, plus the triple one of 1.
    assert_eq!(
        hv(
            &[&[0.0, 1.0, 1.0], &[1.0, 0.0, 1.0], &[1.0, 1.0, 0.0]],
            &[2.0, 2.0, 2.0]
        ),
        4.0
    );
    // Negative objectives are fine.
    assert_eq!(hv(&[&[-1.0, -1.0]], &[1.0, 0.0]), 2.0);
}

/// The exact hypervolume by inclusion-exclusion over every subset: an independent algorithm.
fn inclusion_exclusion(points: &[Vec<f64>], r: &[f64]) -> f64 {
    let mut total = 0.0;
    for subset in 1u32..(1 << points.len()) {
        let mut corner = vec![f64::NEG_INFINITY; r.len()];
        for (i, p) in points.iter().enumerate() {
            if subset & (1 << i) != 0 {
                for (c, v) in corner.iter_mut().zip(p) {
                    *c = c.max(*v);
                }
            }
        }
        let volume: f64 = corner.iter().zip(r).map(|(c, r)| r - c).product();
        total += if subset.count_ones() % 2 == 1 {
            volume
        } else {
            -volume
        };
    }
    total
}

#[test]
fn hypervolume_matches_inclusion_exclusion_on_random_sets() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for objectives in [2, 3] {
        for trial in 0..60 {
            let n = 1 + trial % 10;
            // Coarse values make ties and duplicates common.
            let points: Vec<Vec<f64>> = (0..n)
                .map(|_| {
                    (0..objectives)
                        .map(|_| rng.random_range(0..8) as f64 / 4.0)
                        .collect()
                })
                .collect();
            let r = vec![2.0; objectives];
            let exact = inclusion_exclusion(&points, &r);
            let got = hypervolume(&points, &r).expect("inside");
            assert!(
                (got - exact).abs() <= 1e-12 * exact.max(1.0),
                "{objectives}-D {points:?}: {got} vs {exact}"
            );
        }
    }
}

#[test]
fn hypervolume_refuses_bad_input_with_a_message() {
    let err = |points: &[&[f64]], r: &[f64]| hypervolume(points, r).expect_err("bad input");
    let e = err(&[&[0.0; 4]], &[1.0; 4]);
    assert_eq!(e, HypervolumeError::Objectives(4));
    assert!(e.to_string().contains("1, 2 or 3 objectives"), "{e}");
    assert_eq!(err(&[], &[]), HypervolumeError::Objectives(0));
    let e = err(&[&[0.0, 0.0]], &[1.0, f64::NAN]);
    assert!(
        matches!(e, HypervolumeError::Reference { index: 1, .. }),
        "{e}"
    );
    let e = err(&[&[0.0, 0.0], &[0.0, 0.0, 0.0]], &[1.0, 1.0]);
    assert_eq!(
        e,
        HypervolumeError::Length {
            point: 1,
            got: 3,
            expected: 2
        }
    );
    assert!(e.to_string().contains("one value per objective"), "{e}");
    let e = err(&[&[0.5, 0.5], &[0.5, 1.5]], &[1.0, 1.0]);
    assert_eq!(
        e,
        HypervolumeError::Beyond {
            point: 1,
            objective: 1,
            value: 1.5,
            reference: 1.0
        }
    );
    assert!(e.to_string().contains("at most the reference point"), "{e}");
    for bad in [f64::NAN, f64::NEG_INFINITY] {
        let e = err(&[&[0.5, bad]], &[1.0, 1.0]);
        assert!(
            matches!(
                e,
                HypervolumeError::Invalid {
                    point: 0,
                    objective: 1,
                    ..
                }
            ),
            "{e}"
        );
    }
    // Clipped: points beyond the reference in any objective are left out, an infinite one too.
    let points: [&[f64]; 3] = [&[0.5, 0.5], &[0.0, 1.5], &[f64::INFINITY, 0.0]];
    assert_eq!(clipped_hypervolume(&points, &[1.0, 1.0]), Ok(0.25));
    assert!(clipped_hypervolume(&[[f64::NAN, 0.0]], &[1.0, 1.0]).is_err());
    assert!(check_reference(&[1.0, 1.0, 1.0]).is_ok());
}

/// Points of each problem's front from its optimal genes: `k` positions along a ZDT front, a
/// `k` x `k` grid of angles on DTLZ2's.
fn front_sample(f: MultiFunction, k: usize) -> Vec<Vec<f64>> {
    let t = |i: usize| i as f64 / (k - 1) as f64;
    if f == MultiFunction::Dtlz2 {
        (0..k * k)
            .map(|n| f.value(&f.optimal_genes(&[t(n / k), t(n % k)])))
            .collect()
    } else {
        (0..k).map(|i| f.value(&f.optimal_genes(&[t(i)]))).collect()
    }
}

#[test]
fn hypervolume_of_sampled_fronts_converges_to_the_analytic_value() {
    assert_eq!(MultiFunction::Zdt1.front_hypervolume(), 2.0 / 3.0);
    assert_eq!(MultiFunction::Zdt2.front_hypervolume(), 1.0 / 3.0);
    assert_eq!(MultiFunction::Dtlz2.front_hypervolume(), 1.0 - PI / 6.0);
    // ZDT3 by an independent route: the midpoint rule on the running minimum of the curve.
    let steps = 200_000;
    let (mut lowest, mut integral) = (1.0f64, 0.0);
    for i in 0..steps {
        let x = (i as f64 + 0.5) / steps as f64;
        lowest = lowest.min(1.0 - x.sqrt() - x * (10.0 * PI * x).sin());
        integral += (1.0 - lowest) / steps as f64;
    }
    let zdt3 = MultiFunction::Zdt3.front_hypervolume();
    assert!((zdt3 - integral).abs() < 1e-6, "{zdt3} vs {integral}");
    assert!((zdt3 - 1.044_426).abs() < 1e-6);

    for f in MultiFunction::ALL {
        let k = if f == MultiFunction::Dtlz2 { 41 } else { 101 };
        let r = vec![1.0; f.objectives()];
        let coarse = hypervolume(&front_sample(f, k), &r).expect("inside");
        let fine = hypervolume(&front_sample(f, 2 * k - 1), &r).expect("inside");
        let exact = f.front_hypervolume();
        // A sample of the front dominates part of what the front does.
        assert!(
            coarse < fine && fine < exact,
            "{}: {coarse} {fine} {exact}",
            f.name()
        );
        // The staircase misses about half a grid step times the front's extent: the error halves
        // with the step, and the extrapolation 2 fine - coarse removes that first-order term
        // (measured: within 7.4e-5 of the exact value for all four).
        let extrapolated = 2.0 * fine - coarse;
        assert!(
            (extrapolated - exact).abs() < 2e-4,
            "{}: {extrapolated} vs {exact}",
            f.name()
        );
        let ratio = (exact - coarse) / (exact - fine);
        assert!((1.9..2.1).contains(&ratio), "{}: ratio {ratio}", f.name());
    }
    // ZDT1: the missed area is at most step x total drop, 1/(k - 1).
    let k = 1000;
    let gap =
        2.0 / 3.0 - hypervolume(&front_sample(MultiFunction::Zdt1, k), &[1.0, 1.0]).expect("in");
    assert!(gap > 0.0 && gap <= 1.0 / (k - 1) as f64, "{gap}");
}

#[test]
fn optimal_solutions_lie_on_the_analytic_fronts() {
    for f in MultiFunction::ALL {
        let p = MultiFunctionProblem::new(f);
        assert_eq!(p.variables().len(), f.dimension());
        assert_eq!(p.objectives(), f.objectives());
        let front = front_sample(f, 37);
        for objectives in &front {
            assert!(
                f.front_distance(objectives).abs() < 1e-12,
                "{} {objectives:?}",
                f.name()
            );
            assert!(objectives.iter().all(|v| (-1.0..=1.0).contains(v)));
        }
        // The sample is one front: no optimal solution dominates another.
        let fronts = non_dominated_sort(&front, |a, b| dominates(a, b));
        assert_eq!(fronts.len(), 1, "{}", f.name());
        // Anything else lies above the front.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let x: Vec<f64> = (0..f.dimension()).map(|_| rng.random::<f64>()).collect();
            let e = p.evaluate(&x);
            assert!(!e.has_failed() && e.is_feasible());
            assert!(f.front_distance(&e.objectives) > 1e-3, "{} {x:?}", f.name());
        }
    }
    // The analytic fronts, written out.
    let zdt = |f: MultiFunction, f1: f64| {
        let mut x = vec![0.0; 30];
        x[0] = f1;
        f.value(&x)
    };
    assert_eq!(zdt(MultiFunction::Zdt1, 0.25), vec![0.25, 0.5]);
    assert_eq!(zdt(MultiFunction::Zdt2, 0.5), vec![0.5, 0.75]);
    let mut x = vec![0.5; 12];
    x[0] = 1.0 / 3.0; // f3 = sin(pi/6) = 1/2, f1 = cos(pi/6), f2 = 0
    x[1] = 0.0;
    let d = MultiFunction::Dtlz2.value(&x);
    assert!(
        (d[2] - 0.5).abs() < 1e-15 && (d[0] - 0.75f64.sqrt()).abs() < 1e-15,
        "{d:?}"
    );

    // ZDT3's pieces: each ends at a local minimum of the curve and the next starts at that value;
    // the curve in a gap lies above the front and is dominated by the piece's end.
    let curve = |x: f64| 1.0 - x.sqrt() - x * (10.0 * PI * x).sin();
    for (k, &(start, end)) in ZDT3_PIECES.iter().enumerate() {
        let h = 1e-6;
        assert!(
            curve(end - h) > curve(end) && curve(end + h) > curve(end),
            "piece {k}"
        );
        if let Some(&(next, _)) = ZDT3_PIECES.get(k + 1) {
            assert!((curve(next) - curve(end)).abs() < 1e-12, "piece {}", k + 1);
            let gap = zdt(MultiFunction::Zdt3, (end + next) / 2.0);
            assert!(MultiFunction::Zdt3.front_distance(&gap) > 0.01);
            assert!(dominates(&zdt(MultiFunction::Zdt3, end), &gap));
        }
        assert!(start < end);
    }
}

#[test]
fn nsga2_on_zdt1_reaches_the_analytic_hypervolume() {
    let problem = Arc::new(MultiFunctionProblem::new(MultiFunction::Zdt1));
    let r = run(problem, 100, 250, 1, 2);
    assert_eq!(r.hypervolume.len(), 250);
    assert_eq!(r.evaluations, 25_000);
    assert_eq!((r.front.len(), r.archive.len()), (100, 100));
    let last = r.hypervolume[249];
    // Measured with the single-objective [ga] defaults (three-point gene exchange, Pc 0.9,
    // polynomial mutation): 0.660288 for this seed, 0.66029 to 0.66102 over seeds 1 to 20. No
    // front of 100 points reaches 2/3: an optimised placement of 100 points on the true front
    // gives 0.66173, 0.0049 short, so the bound is 1.5 times that floor. After 100 generations
    // this run is 0.025 short (0.641222); with the same budget BLX-alpha (0.013 short) fails it
    // and SBX only just meets it (0.659260, 0.0074 short).
    assert!(
        (2.0 / 3.0 - last) < 0.0075 && last < 2.0 / 3.0,
        "hypervolume {last}"
    );
    assert!(
        r.hypervolume[99] < 2.0 / 3.0 - 0.0075,
        "{}",
        r.hypervolume[99]
    );
    // Near the front: the largest vertical distance of a front member, measured 0.0133.
    for s in &r.front {
        let d = MultiFunction::Zdt1.front_distance(&s.evaluation.objectives);
        assert!((0.0..0.02).contains(&d), "{d}");
    }
    // The archive is one front and no worse than the population's (measured 0.661500).
    let archive = objectives_of(&r.archive);
    assert_eq!(
        non_dominated_sort(&archive, |a, b| dominates(a, b)).len(),
        1
    );
    let archived = hypervolume(&archive, &[1.0, 1.0]).expect("inside");
    assert!(archived >= last && archived < 2.0 / 3.0, "{archived}");
}

/// ZDT1 with its evaluation altered by a function of the genes and the evaluation.
struct AlteredZdt1(MultiFunctionProblem, fn(&[f64], Evaluation) -> Evaluation);

impl AlteredZdt1 {
    fn new(alter: fn(&[f64], Evaluation) -> Evaluation) -> Arc<AlteredZdt1> {
        Arc::new(AlteredZdt1(
            MultiFunctionProblem::new(MultiFunction::Zdt1),
            alter,
        ))
    }
}

impl MultiProblem for AlteredZdt1 {
    fn variables(&self) -> &[Variable] {
        self.0.variables()
    }

    fn objectives(&self) -> usize {
        2
    }

    fn evaluate(&self, genes: &[f64]) -> Evaluation {
        (self.1)(genes, self.0.evaluate(genes))
    }
}

/// ZDT1 under the constraint f1 >= 0.5: the front is ZDT1's for f1 in [0.5, 1], whose
/// hypervolume against (1, 1) is the integral of sqrt(f1) from 0.5 to 1, 2/3 (1 - 0.5^1.5).
#[test]
fn nsga2_respects_constraints() {
    let problem = AlteredZdt1::new(|_, e| Evaluation {
        violation: (0.5 - e.objectives[0]).max(0.0),
        ..e
    });
    let r = run(problem, 100, 250, 1, 1);
    let exact = 2.0 / 3.0 * (1.0 - 0.5f64.powf(1.5));
    let last = r.hypervolume[249];
    // Measured 0.429268, 0.0017 short of 0.430964 (the 100 members cover half of ZDT1's front,
    // so they crowd it twice as densely); the bound is 1.8 times that.
    assert!(exact - last < 0.003 && last < exact, "{last} vs {exact}");
    for s in r.front.iter().chain(&r.archive) {
        assert!(s.evaluation.is_feasible() && s.evaluation.objectives[0] >= 0.5);
    }
}

/// ZDT1 whose evaluation fails (NaN) where x0 > 0.8 and panics where x0 < 0.05.
#[test]
fn failed_evaluations_are_counted_and_never_kept_on_the_front() {
    let problem = AlteredZdt1::new(|genes, mut e| {
        assert!(genes[0] >= 0.05, "a panicking evaluation");
        if genes[0] > 0.8 {
            e.objectives[1] = f64::NAN;
        }
        e
    });
    let r = run(problem, 20, 15, 4, 2);
    assert!(
        r.failures > 0 && r.failures < r.evaluations,
        "{}",
        r.failures
    );
    for s in r.front.iter().chain(&r.archive) {
        assert!(!s.evaluation.has_failed());
        assert!(
            (0.05..=0.8).contains(&s.member.genes[0]),
            "{:?}",
            s.member.genes
        );
    }
}

fn fingerprint(r: &Nsga2Run) -> String {
    // Debug prints every f64 exactly (shortest round trip), so equal strings are equal bits.
    format!("{r:?}")
}

#[test]
fn seeded_runs_are_bit_for_bit_the_same_with_1_or_3_threads() {
    for f in [MultiFunction::Zdt3, MultiFunction::Dtlz2] {
        let problem: Arc<dyn MultiProblem> = Arc::new(MultiFunctionProblem::new(f));
        let one = run(problem.clone(), 24, 30, 9, 1);
        let again = run(problem.clone(), 24, 30, 9, 1);
        let three = run(problem.clone(), 24, 30, 9, 3);
        assert_eq!(fingerprint(&one), fingerprint(&again), "{}", f.name());
        assert_eq!(fingerprint(&one), fingerprint(&three), "{}", f.name());
        let other = run(problem, 24, 30, 10, 1);
        assert_ne!(fingerprint(&one), fingerprint(&other), "{}", f.name());
        // The hypervolume never exceeds the front's, and grows over the run.
        let hv = &one.hypervolume;
        assert!(
            hv[29] <= f.front_hypervolume() && hv[29] > hv[0],
            "{}: {hv:?}",
            f.name()
        );
    }
}

#[test]
fn begin_finish_protocol_and_migrants() {
    let problem = MultiFunctionProblem::new(MultiFunction::Zdt1);
    let mut ga = Nsga2::new(breeding(&problem, 10, 5), 2, 3, 7);
    assert_eq!(
        ga.finish_generation(Vec::new()),
        Err(Nsga2Error::NothingPending)
    );
    let batch = ga.begin_generation();
    assert_eq!(
        batch,
        ga.begin_generation(),
        "the same batch until it is finished"
    );
    assert_eq!(batch.len(), 10);
    assert!(batch.iter().all(|r| r.island == 7 && r.generation == 0));
    assert_eq!(
        ga.finish_generation(vec![feasible(&[0.0, 0.0])]),
        Err(Nsga2Error::WrongCount {
            expected: 10,
            got: 1
        })
    );
    let mut evaluations: Vec<Evaluation> =
        batch.iter().map(|r| problem.evaluate(&r.genes)).collect();
    evaluations[3].objectives.push(0.0);
    let e = ga
        .finish_generation(evaluations.clone())
        .expect_err("three objectives");
    assert_eq!(
        e,
        Nsga2Error::WrongObjectives {
            index: 3,
            got: 3,
            expected: 2
        }
    );
    assert!(e.to_string().contains("one value per objective"), "{e}");
    evaluations[3].objectives.pop();
    let children = ga.finish_generation(evaluations.clone()).expect("fits");
    assert_eq!(
        objectives_of(&children),
        evaluations
            .iter()
            .map(|e| e.objectives.clone())
            .collect::<Vec<_>>()
    );
    assert_eq!(ga.generation(), 1);
    assert_eq!(ga.population().len(), 10);

    // Ranks agree with a fresh sort, crowding with the fronts' distances.
    let objectives = objectives_of(ga.population());
    let fronts = non_dominated_sort(&objectives, |a, b| dominates(a, b));
    for (rank, front) in fronts.iter().enumerate() {
        for &i in front {
            assert_eq!(ga.ranks()[i], rank);
        }
    }
    // Migrants: the first front, most isolated first; more than the front continues with the
    // next front; never more than the population.
    let first = fronts[0].len();
    assert!(first >= 2, "seed 3 gives a first front of {first}");
    let migrants = ga.migrants(first);
    assert!(migrants.iter().all(|m| ga.front().contains(&m)));
    let distances: Vec<f64> = migrants
        .iter()
        .map(|m| {
            let i = ga
                .population()
                .iter()
                .position(|s| s == m)
                .expect("a member");
            ga.crowding()[i]
        })
        .collect();
    assert!(distances.windows(2).all(|w| w[0] >= w[1]), "{distances:?}");
    assert_eq!((distances[0], distances[1]), (f64::INFINITY, f64::INFINITY));
    if first < 10 {
        let more = ga.migrants(first + 1);
        let last = ga
            .population()
            .iter()
            .position(|s| *s == more[first])
            .expect("member");
        assert_eq!(ga.ranks()[last], 1);
    }
    assert_eq!(ga.migrants(50).len(), 10);

    // A reference point of the wrong length or with a NaN is refused before anything runs.
    let mut pool = ThreadPoolEvaluator::multi(Arc::new(problem), 1);
    let capacity = NonZeroUsize::new(10).expect("10");
    let e = ga
        .run(3, &[1.0, 1.0, 1.0], capacity, &mut pool)
        .expect_err("3 coordinates");
    assert_eq!(
        e,
        Nsga2Error::ReferenceLength {
            got: 3,
            objectives: 2
        }
    );
    assert!(
        e.to_string().contains("one coordinate per objective"),
        "{e}"
    );
    let e = ga
        .run(3, &[1.0, f64::NAN], capacity, &mut pool)
        .expect_err("NaN");
    assert!(matches!(
        e,
        Nsga2Error::Reference(HypervolumeError::Reference { index: 1, .. })
    ));
    assert_eq!(ga.generation(), 1, "nothing ran");
    let r = ga
        .run(3, &[1.0, 1.0], capacity, &mut pool)
        .expect("runs on");
    assert_eq!(
        (ga.generation(), r.evaluations, r.hypervolume.len()),
        (4, 40, 3)
    );
}
