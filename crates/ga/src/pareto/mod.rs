//! Pareto dominance for minimisation and what is built on it: constrained domination, fast
//! non-dominated sorting and crowding distance (Deb, Pratap, Agarwal and Meyarivan 2002, "A fast
//! and elitist multiobjective genetic algorithm: NSGA-II"), the archive of the non-dominated set
//! found so far, and the hypervolume.
//!
//! - [`archive`]: the bounded archive and its truncation rule.
//! - [`hypervolume`](mod@hypervolume): the exact hypervolume for one to three objectives.
//!
//! Every ordering here is a function of the values and their positions alone (ties keep the
//! order of the input), so that a seeded run is reproducible bit for bit.

pub mod archive;
pub mod hypervolume;

use crate::island::Member;
use crate::problem::Evaluation;
use serde::{Deserialize, Serialize};

pub use archive::Archive;
pub use hypervolume::{clipped_hypervolume, hypervolume, HypervolumeError};

/// A member of a multi-objective population with its evaluation (the member's scalar `fitness`
/// is not used and stays NaN).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Solution {
    pub member: Member,
    pub evaluation: Evaluation,
}

/// Equal genes, chromosome and evaluation; the unused (NaN) fitness would make a derived
/// equality always false.
impl PartialEq for Solution {
    fn eq(&self, other: &Solution) -> bool {
        self.member.genes == other.member.genes
            && self.member.bits == other.member.bits
            && self.evaluation == other.evaluation
    }
}

/// Whether `a` dominates `b` (both minimised, of the same length): no objective worse and at
/// least one better. A NaN neither dominates nor is dominated.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut better = false;
    for (x, y) in a.iter().zip(b) {
        if x > y || x.is_nan() || y.is_nan() {
            return false;
        }
        better |= x < y;
    }
    better
}

/// Deb's constrained domination: a feasible evaluation dominates an infeasible one, of two
/// infeasible ones the one with the smaller violation dominates, and of two feasible ones
/// ordinary [`dominates`] decides. Without constraints it is plain dominance.
pub fn constrained_dominates(a: &Evaluation, b: &Evaluation) -> bool {
    match (a.is_feasible(), b.is_feasible()) {
        (true, true) => dominates(&a.objectives, &b.objectives),
        (true, false) => true,
        (false, true) => false,
        (false, false) => a.violation < b.violation,
    }
}

/// Fast non-dominated sorting: the items' indices in fronts, the first front the items nothing
/// dominates, each next one those dominated only by items of the fronts before it; indices
/// increase within a front. `dominates(a, b)` says whether `a` dominates `b`. O(N^2) calls of
/// it for N items (O(M N^2) for M objectives), O(N^2) memory in the worst case.
pub fn non_dominated_sort<T>(items: &[T], dominates: impl Fn(&T, &T) -> bool) -> Vec<Vec<usize>> {
    let n = items.len();
    // For each item: the items it dominates, and how many dominate it.
    let mut dominated: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut dominators = vec![0usize; n];
    for i in 0..n {
        for j in i + 1..n {
            if dominates(&items[i], &items[j]) {
                dominated[i].push(j);
                dominators[j] += 1;
            } else if dominates(&items[j], &items[i]) {
                dominated[j].push(i);
                dominators[i] += 1;
            }
        }
    }
    let mut fronts = Vec::new();
    let mut front: Vec<usize> = (0..n).filter(|&i| dominators[i] == 0).collect();
    while !front.is_empty() {
        let mut next = Vec::new();
        for &i in &front {
            for &j in &dominated[i] {
                dominators[j] -= 1;
                if dominators[j] == 0 {
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        fronts.push(std::mem::replace(&mut front, next));
    }
    fronts
}

/// The crowding distance of each point of one front: the sum over the objectives of the gap
/// between its two neighbours along that objective, divided by the front's range in it. The
/// points at either end of an objective's range get infinity, so fronts of one or two points are
/// all infinite; an objective whose range is zero or not finite adds nothing to the others.
/// Equal values keep their input order. O(M N log N).
pub fn crowding_distance<P: AsRef<[f64]>>(front: &[P]) -> Vec<f64> {
    let n = front.len();
    let mut distance = vec![0.0; n];
    if n == 0 {
        return distance;
    }
    let objectives = front[0].as_ref().len();
    let mut order: Vec<usize> = (0..n).collect();
    for k in 0..objectives {
        let value = |i: usize| front[i].as_ref()[k];
        order.sort_unstable_by(|&a, &b| value(a).total_cmp(&value(b)).then(a.cmp(&b)));
        distance[order[0]] = f64::INFINITY;
        distance[order[n - 1]] = f64::INFINITY;
        let range = value(order[n - 1]) - value(order[0]);
        if !(range.is_finite() && range > 0.0) {
            continue;
        }
        for w in order.windows(3) {
            distance[w[1]] += (value(w[2]) - value(w[0])) / range;
        }
    }
    distance
}
