//! Operator properties with fixed seeds: children inside the bounds, bit-flip rate, SBX spread
//! factor distribution (unbounded and bounded), binary decoding round trip.

use dlga_ga::bounds::BoundsPolicy;
use dlga_ga::crossover::{BinaryCrossover, RealCrossover};
use dlga_ga::encoding::BinaryCode;
use dlga_ga::mutation::{bit_flip, RealMutation};
use dlga_ga::problem::Variable;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn variables(rng: &mut ChaCha8Rng, n: usize) -> Vec<Variable> {
    (0..n)
        .map(|i| {
            let lower = rng.random_range(-100.0..100.0);
            Variable {
                name: format!("v{i}"),
                lower,
                upper: lower + rng.random_range(1e-3..50.0),
                integer: i % 4 == 3,
            }
        })
        .map(|mut v| {
            if v.integer {
                v.upper = v.upper.max(v.lower.ceil() + 1.0);
            }
            v
        })
        .collect()
}

fn random_genes(rng: &mut ChaCha8Rng, vars: &[Variable]) -> Vec<f64> {
    vars.iter()
        .map(|v| rng.random_range(v.lower..=v.upper))
        .collect()
}

fn inside(genes: &[f64], vars: &[Variable]) -> bool {
    genes
        .iter()
        .zip(vars)
        .all(|(x, v)| (v.lower..=v.upper).contains(x) && (!v.integer || x.fract() == 0.0))
}

#[test]
fn real_operators_keep_children_within_bounds() {
    let crossovers = [
        RealCrossover::OnePoint,
        RealCrossover::MultiPoint { points: 3 },
        RealCrossover::Arithmetic,
        RealCrossover::Blx { alpha: 0.5 },
        RealCrossover::Blx { alpha: 5.0 },
        RealCrossover::Sbx { eta: 0.0 },
        RealCrossover::Sbx { eta: 15.0 },
    ];
    let mutations = [
        RealMutation::Uniform,
        RealMutation::Gaussian { sigma: 3.0 },
        RealMutation::NonUniform { b: 5.0 },
        RealMutation::Polynomial { eta: 0.0 },
        RealMutation::Polynomial { eta: 20.0 },
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for policy in [BoundsPolicy::Clamp, BoundsPolicy::Reflect] {
        for c in crossovers {
            for m in mutations {
                for _ in 0..200 {
                    let vars = variables(&mut rng, 8);
                    let mut a = random_genes(&mut rng, &vars);
                    let mut b = random_genes(&mut rng, &vars);
                    policy.repair_all(&mut a, &vars);
                    policy.repair_all(&mut b, &vars);
                    c.cross(&mut a, &mut b, &vars, &mut rng);
                    let progress = rng.random::<f64>();
                    m.mutate(&mut a, &vars, 0.5, progress, &mut rng);
                    m.mutate(&mut b, &vars, 1.0, progress, &mut rng);
                    policy.repair_all(&mut a, &vars);
                    policy.repair_all(&mut b, &vars);
                    assert!(
                        inside(&a, &vars) && inside(&b, &vars),
                        "{policy:?} {c:?} {m:?}: {a:?} {b:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn mutations_that_need_no_repair_stay_inside() {
    // Uniform, non-uniform and polynomial mutation are bounded by construction.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for m in [
        RealMutation::Uniform,
        RealMutation::NonUniform { b: 2.0 },
        RealMutation::Polynomial { eta: 5.0 },
    ] {
        for _ in 0..2000 {
            let mut vars = variables(&mut rng, 5);
            vars.iter_mut().for_each(|v| v.integer = false);
            let mut g = random_genes(&mut rng, &vars);
            m.mutate(&mut g, &vars, 1.0, rng.random(), &mut rng);
            assert!(inside(&g, &vars), "{m:?} {g:?}");
        }
    }
}

#[test]
fn binary_operators_keep_decoded_children_within_bounds() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for gray in [false, true] {
        for x in [
            BinaryCrossover::OnePoint,
            BinaryCrossover::TwoPoint,
            BinaryCrossover::Uniform,
        ] {
            for _ in 0..200 {
                let mut vars = variables(&mut rng, 6);
                vars.iter_mut().for_each(|v| v.integer = false);
                let code = BinaryCode::new(&vars, &[1e-3], gray).unwrap();
                let mut a: Vec<bool> = (0..code.total_bits()).map(|_| rng.random()).collect();
                let mut b: Vec<bool> = (0..code.total_bits()).map(|_| rng.random()).collect();
                x.cross(&mut a, &mut b, &mut rng);
                bit_flip(&mut a, 0.3, &mut rng);
                let mut genes = Vec::new();
                code.decode(&a, &mut genes);
                assert!(inside(&genes, &vars));
            }
        }
    }
}

#[test]
fn bit_flip_rate_matches_probability() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for rate in [0.001, 0.05, 0.5] {
        let n = 400_000;
        let mut bits = vec![false; n];
        let flipped = bit_flip(&mut bits, rate, &mut rng);
        assert_eq!(flipped, bits.iter().filter(|&&b| b).count());
        let sigma = (n as f64 * rate * (1.0 - rate)).sqrt();
        let expected = n as f64 * rate;
        assert!(
            (flipped as f64 - expected).abs() < 5.0 * sigma,
            "rate {rate}: {flipped} vs {expected}"
        );
    }
}

/// The SBX spread factor's distribution function: 0.5 b^(eta+1) up to 1, 1 - 0.5 b^-(eta+1)
/// beyond; cut off at `limit` (infinite for no bound) and scaled to end at 1.
fn sbx_cdf(b: f64, eta: f64, limit: f64) -> f64 {
    let unbounded = |b: f64| {
        if b <= 1.0 {
            0.5 * b.powf(eta + 1.0)
        } else {
            1.0 - 0.5 * b.powf(-(eta + 1.0))
        }
    };
    unbounded(b.min(limit)) / unbounded(limit)
}

/// Largest distance between the empirical distribution function of `xs` and `cdf`
/// (Kolmogorov-Smirnov), against its 1 % critical value.
fn assert_distributed(mut xs: Vec<f64>, cdf: impl Fn(f64) -> f64, what: &str) {
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    let d = xs
        .iter()
        .enumerate()
        .map(|(i, &x)| (cdf(x) - (i as f64 + 0.5) / n).abs())
        .fold(0.0, f64::max);
    assert!(d < 1.63 / n.sqrt() + 1.0 / n, "{what}: KS distance {d}");
}

#[test]
fn sbx_spread_factor_follows_its_distribution() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let free = Variable::numbered(1, f64::NEG_INFINITY, f64::INFINITY);
    for eta in [1.0, 2.0, 15.0] {
        let (p1, p2) = (0.4, 0.6);
        let mut betas = Vec::new();
        let mut untouched = 0;
        let trials = 100_000;
        for _ in 0..trials {
            let mut a = [p1];
            let mut b = [p2];
            RealCrossover::Sbx { eta }.cross(&mut a, &mut b, &free, &mut rng);
            assert!(
                (a[0] + b[0] - (p1 + p2)).abs() < 1e-12,
                "unbounded SBX keeps the parents' mean"
            );
            if a[0] == p1 && b[0] == p2 {
                untouched += 1;
            } else {
                betas.push((a[0] - b[0]).abs() / (p2 - p1));
            }
        }
        // Each gene is crossed with probability 1/2.
        let half = trials as f64 / 2.0;
        assert!(
            (untouched as f64 - half).abs() < 5.0 * half.sqrt() / 1.4,
            "{untouched}"
        );
        assert_distributed(
            betas,
            |b| sbx_cdf(b, eta, f64::INFINITY),
            &format!("eta {eta}"),
        );
    }
}

#[test]
fn bounded_sbx_cuts_each_side_off_at_its_bound() {
    // Parents 0.1 and 0.3 in [0, 1]: the lower child may spread to at most 2 half-distances
    // below the middle (onto 0), the upper one to 8 above it (onto 1), each side's spread
    // following the unbounded distribution cut off there.
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let vars = Variable::numbered(1, 0.0, 1.0);
    let (p1, p2) = (0.1, 0.3);
    let (mid, half) = (0.2, 0.1);
    for eta in [0.0, 2.0, 15.0] {
        let (mut below, mut above) = (Vec::new(), Vec::new());
        for _ in 0..100_000 {
            let mut a = [p1];
            let mut b = [p2];
            RealCrossover::Sbx { eta }.cross(&mut a, &mut b, &vars, &mut rng);
            if a[0] != p1 {
                below.push((mid - a[0].min(b[0])) / half);
                above.push((a[0].max(b[0]) - mid) / half);
            }
        }
        assert_distributed(below, |b| sbx_cdf(b, eta, 2.0), &format!("eta {eta} below"));
        assert_distributed(above, |b| sbx_cdf(b, eta, 8.0), &format!("eta {eta} above"));
    }
}

#[test]
fn binary_decoding_round_trips_within_precision() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for gray in [false, true] {
        for _ in 0..200 {
            let mut vars = variables(&mut rng, 5);
            vars.iter_mut().for_each(|v| v.integer = false);
            let precision: Vec<f64> = vars
                .iter()
                .map(|v| (v.upper - v.lower) * 10f64.powf(-rng.random_range(1.0..6.0)))
                .collect();
            let code = BinaryCode::new(&vars, &precision, gray).unwrap();
            for i in 0..vars.len() {
                assert!(code.step(i) <= precision[i] * (1.0 + 1e-12));
                // The fewest bits: one bit less would be too coarse.
                let coarser = (vars[i].upper - vars[i].lower)
                    / ((1u64 << (code.bits()[i] - 1)) - 1).max(1) as f64;
                assert!(code.bits()[i] == 1 || coarser > precision[i]);
            }
            let genes = random_genes(&mut rng, &vars);
            let mut back = Vec::new();
            code.decode(&code.encode(&genes), &mut back);
            for i in 0..vars.len() {
                assert!(
                    (back[i] - genes[i]).abs() <= precision[i] / 2.0 + 1e-9 * precision[i].max(1.0),
                    "{} vs {}",
                    back[i],
                    genes[i]
                );
            }
            // And a chromosome decodes to itself after encoding.
            let bits: Vec<bool> = (0..code.total_bits()).map(|_| rng.random()).collect();
            code.decode(&bits, &mut back);
            assert_eq!(code.encode(&back), bits);
        }
    }
}
