//! Recombination of two parents into two children, in place. Real-coded: one- and multi-point
//! exchange of the genes after the cross-site (the paper's FGA crossover), whole arithmetic,
//! BLX-alpha and simulated binary crossover (SBX). Binary: one-point, two-point and uniform.
//! Whether a pair is crossed at all (probability Pc) is decided by the island; children of BLX can
//! leave the bounds and are repaired by [`crate::bounds`] afterwards, SBX's stay inside them.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::problem::Variable;

/// Crossover of real-valued genomes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RealCrossover {
    /// Genes after one random cross-site are exchanged.
    OnePoint,
    /// `points` distinct cross-sites; every other segment is exchanged.
    MultiPoint { points: usize },
    /// `c1 = a x + (1 - a) y`, `c2 = (1 - a) x + a y`, one uniform `a` per pair.
    Arithmetic,
    /// Each child gene uniform in `[min - alpha d, max + alpha d]`, `d = |x - y|`.
    Blx { alpha: f64 },
    /// Deb and Agrawal's SBX with distribution index `eta` in the bounded form of Deb's NSGA-II
    /// code (which DEAP's `cxSimulatedBinaryBounded` and pygmo's SBX follow): each gene crossed
    /// with probability 1/2, its two children's values spread around the parents' within the
    /// variable's bounds and given to the two children in a random order.
    Sbx { eta: f64 },
}

impl RealCrossover {
    /// Crosses `a` and `b` gene by gene; `variables` are their bounds, which only SBX reads.
    pub fn cross<R: Rng + ?Sized>(
        &self,
        a: &mut [f64],
        b: &mut [f64],
        variables: &[Variable],
        rng: &mut R,
    ) {
        let n = a.len().min(b.len());
        match *self {
            RealCrossover::OnePoint => exchange_segments(a, b, 1, rng),
            RealCrossover::MultiPoint { points } => exchange_segments(a, b, points, rng),
            RealCrossover::Arithmetic => {
                let w = rng.random::<f64>();
                for i in 0..n {
                    let (x, y) = (a[i], b[i]);
                    a[i] = w * x + (1.0 - w) * y;
                    b[i] = (1.0 - w) * x + w * y;
                }
            }
            RealCrossover::Blx { alpha } => {
                for i in 0..n {
                    let (lo, hi) = (a[i].min(b[i]), a[i].max(b[i]));
                    let d = hi - lo;
                    let (lo, hi) = (lo - alpha * d, hi + alpha * d);
                    a[i] = lo + rng.random::<f64>() * (hi - lo);
                    b[i] = lo + rng.random::<f64>() * (hi - lo);
                }
            }
            RealCrossover::Sbx { eta } => {
                for (i, v) in variables.iter().enumerate().take(n) {
                    // Up to three draws per gene, in the order of Deb's code: whether it is
                    // crossed, the spread, which child gets which value.
                    if rng.random::<f64>() >= 0.5 || (a[i] - b[i]).abs() <= 1e-14 {
                        continue;
                    }
                    let (lo, hi) = (a[i].min(b[i]), a[i].max(b[i]));
                    let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                    let u = rng.random::<f64>();
                    // The spread on each side is cut off where that child would cross its bound,
                    // so the lower child stays above `v.lower` and the upper one below `v.upper`.
                    let below = sbx_spread(u, eta, 1.0 + (lo - v.lower) / half);
                    let above = sbx_spread(u, eta, 1.0 + (v.upper - hi) / half);
                    let low_child = (mid - below * half).clamp(v.lower, v.upper);
                    let high_child = (mid + above * half).clamp(v.lower, v.upper);
                    // Which child gets which value is a coin toss, as in Deb's code: SBX is then
                    // also a uniform exchange of genes, not only a perturbation of each parent.
                    if rng.random::<bool>() {
                        (a[i], b[i]) = (high_child, low_child);
                    } else {
                        (a[i], b[i]) = (low_child, high_child);
                    }
                }
            }
        }
    }
}

/// SBX's spread factor (the children's distance over the parents') for a uniform `u` in [0, 1).
/// Its density is `0.5 (eta + 1) beta^eta` for `beta <= 1` and `0.5 (eta + 1) / beta^(eta + 2)`
/// beyond, so children are near their parents for a large `eta`; Deb's bounded form cuts it off
/// at `limit` (the spread that puts a child on its bound, at least 1) and scales the rest to a
/// whole distribution. `limit = inf` is the unbounded distribution.
pub fn sbx_spread(u: f64, eta: f64, limit: f64) -> f64 {
    // Twice the unbounded distribution function at `limit`: 1 <= alpha <= 2.
    let alpha = 2.0 - limit.powf(-(eta + 1.0));
    if u * alpha <= 1.0 {
        (u * alpha).powf(1.0 / (eta + 1.0))
    } else {
        (1.0 / (2.0 - u * alpha)).powf(1.0 / (eta + 1.0))
    }
}

/// Chooses `points` distinct cross-sites in `1..n` (fewer when the genome is too short) and swaps
/// every other segment, starting with the one after the first site.
fn exchange_segments<T, R: Rng + ?Sized>(a: &mut [T], b: &mut [T], points: usize, rng: &mut R) {
    let n = a.len().min(b.len());
    if n < 2 {
        return;
    }
    let points = points.clamp(1, n - 1);
    let mut sites = rand::seq::index::sample(rng, n - 1, points).into_vec();
    sites.sort_unstable();
    let mut swap = false;
    let mut next = 0;
    for i in 0..n {
        while next < sites.len() && sites[next] + 1 == i {
            swap = !swap;
            next += 1;
        }
        if swap {
            std::mem::swap(&mut a[i], &mut b[i]);
        }
    }
}

/// Crossover of binary chromosomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BinaryCrossover {
    OnePoint,
    TwoPoint,
    /// Each bit exchanged with probability 1/2.
    Uniform,
}

impl BinaryCrossover {
    pub fn cross<R: Rng + ?Sized>(&self, a: &mut [bool], b: &mut [bool], rng: &mut R) {
        match self {
            BinaryCrossover::OnePoint => exchange_segments(a, b, 1, rng),
            BinaryCrossover::TwoPoint => exchange_segments(a, b, 2, rng),
            BinaryCrossover::Uniform => {
                for (x, y) in a.iter_mut().zip(b.iter_mut()) {
                    if rng.random::<bool>() {
                        std::mem::swap(x, y);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn one_point_exchanges_a_tail() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let mut a = [0.0; 6];
            let mut b = [1.0; 6];
            RealCrossover::OnePoint.cross(&mut a, &mut b, &unbounded(6), &mut rng);
            let site = a
                .iter()
                .position(|&x| x == 1.0)
                .expect("something is exchanged");
            assert!(site >= 1, "the first gene stays");
            assert!(a[site..].iter().all(|&x| x == 1.0) && b[site..].iter().all(|&x| x == 0.0));
            assert!(a[..site].iter().all(|&x| x == 0.0));
        }
    }

    #[test]
    fn multi_point_alternates_segments() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..100 {
            let mut a = [false; 12];
            let mut b = [true; 12];
            BinaryCrossover::TwoPoint.cross(&mut a, &mut b, &mut rng);
            let changes = a.windows(2).filter(|w| w[0] != w[1]).count();
            assert!((1..=2).contains(&changes) && !a[0], "{a:?}");
            assert!(
                a.iter().zip(&b).all(|(x, y)| x != y),
                "genes are exchanged, never lost"
            );
        }
    }

    #[test]
    fn arithmetic_children_lie_between_parents() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut a = [0.0, 10.0];
        let mut b = [1.0, 20.0];
        RealCrossover::Arithmetic.cross(&mut a, &mut b, &unbounded(2), &mut rng);
        assert!((0.0..=1.0).contains(&a[0]) && (10.0..=20.0).contains(&b[1]));
        assert!((a[0] + b[0] - 1.0).abs() < 1e-12, "the sum is kept");
    }

    fn unbounded(n: usize) -> Vec<Variable> {
        Variable::numbered(n, f64::NEG_INFINITY, f64::INFINITY)
    }

    #[test]
    fn sbx_gives_each_crossed_gene_to_either_child() {
        // With a large eta the two values stay near the parents', so which parent a child's gene
        // came from is plain: half the genes are crossed, and of those half change sides.
        let n = 20;
        let trials = 2000;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut untouched, mut from_b) = (0usize, 0usize);
        for _ in 0..trials {
            let mut a = vec![0.0; n];
            let mut b = vec![1.0; n];
            RealCrossover::Sbx { eta: 100.0 }.cross(&mut a, &mut b, &unbounded(n), &mut rng);
            for (&x, &y) in a.iter().zip(&b) {
                if x == 0.0 && y == 1.0 {
                    untouched += 1;
                } else if x > 0.5 {
                    assert!(y < 0.5, "the children's values are the two sides: {x} {y}");
                    from_b += 1;
                }
            }
        }
        let genes = (n * trials) as f64;
        let crossed = genes - untouched as f64;
        // Binomial counts within 5 standard deviations.
        assert!((untouched as f64 - genes / 2.0).abs() < 5.0 * (genes / 4.0).sqrt());
        assert!(
            (from_b as f64 - crossed / 2.0).abs() < 5.0 * (crossed / 4.0).sqrt(),
            "{from_b} of {crossed} crossed genes of child a from around parent b"
        );
    }

    #[test]
    fn sbx_keeps_the_parents_mean_without_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for eta in [0.0, 2.0, 15.0] {
            for _ in 0..1000 {
                let p: Vec<f64> = (0..8).map(|_| rng.random_range(-10.0..10.0)).collect();
                let q: Vec<f64> = (0..8).map(|_| rng.random_range(-10.0..10.0)).collect();
                let (mut a, mut b) = (p.clone(), q.clone());
                RealCrossover::Sbx { eta }.cross(&mut a, &mut b, &unbounded(8), &mut rng);
                for i in 0..8 {
                    let drift = (a[i] + b[i] - p[i] - q[i]).abs();
                    assert!(drift < 1e-9 * (1.0 + p[i].abs() + q[i].abs()), "eta {eta}");
                }
            }
        }
    }

    #[test]
    fn sbx_spreads_children_within_the_bounds() {
        // Parents near the lower bound and eta 0 (the widest spread): the unbounded spread would
        // put about 40 % of the lower children past 0, to be clamped onto it; the bounded one
        // cuts the distribution off there, so the bound itself is (almost) never hit.
        let vars = Variable::numbered(1, 0.0, 1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let (mut crossed, mut on_bound) = (0, 0);
        for _ in 0..20_000 {
            let mut a = [0.05];
            let mut b = [0.5];
            RealCrossover::Sbx { eta: 0.0 }.cross(&mut a, &mut b, &vars, &mut rng);
            for x in [a[0], b[0]] {
                assert!((0.0..=1.0).contains(&x), "{x}");
                on_bound += usize::from(x == 0.0 || x == 1.0);
            }
            crossed += usize::from(a[0] != 0.05);
        }
        assert!(crossed > 9000);
        assert!(on_bound < 20, "{on_bound} children on a bound");
    }
}
