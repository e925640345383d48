//! The archive of the non-dominated set found so far, under constrained domination: once a
//! feasible solution is known, only feasible ones stay. It holds at most `capacity` solutions.
//!
//! The rule when it is full: a solution offered to a full archive first enters as to any other
//! (if nothing in it dominates or equals it, and then the solutions it dominates leave); if the
//! archive is then over its capacity, the solution with the smallest crowding distance among all
//! of them leaves (the newest of equals), so that the ends of the front, whose distance is
//! infinite, always stay and the rest stays evenly spread. One offer removes at most one solution
//! for room, at O(M K log K) for K solutions of M objectives. As in every bounded archive, a
//! solution removed for room can no longer keep out one it dominated.
//!
//! A failed evaluation is never archived.

use super::{constrained_dominates, crowding_distance, Solution};
use std::num::NonZeroUsize;

/// A bounded archive of mutually non-dominated solutions, in the order they entered.
#[derive(Debug, Clone, PartialEq)]
pub struct Archive {
    capacity: NonZeroUsize,
    solutions: Vec<Solution>,
}

impl Archive {
    pub fn new(capacity: NonZeroUsize) -> Archive {
        Archive {
            capacity,
            solutions: Vec::new(),
        }
    }

    /// An archive holding `solutions` (as [`solutions`](Self::solutions) returned them, e.g.
    /// from a checkpoint), at most `capacity` of them.
    pub fn with_solutions(capacity: NonZeroUsize, mut solutions: Vec<Solution>) -> Archive {
        solutions.truncate(capacity.get());
        Archive {
            capacity,
            solutions,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity.get()
    }

    pub fn solutions(&self) -> &[Solution] {
        &self.solutions
    }

    /// Offers a copy of `candidate`; returns whether it is in the archive afterwards.
    pub fn offer(&mut self, candidate: &Solution) -> bool {
        let e = &candidate.evaluation;
        if e.has_failed()
            || self
                .solutions
                .iter()
                .any(|s| s.evaluation == *e || constrained_dominates(&s.evaluation, e))
        {
            return false;
        }
        self.solutions
            .retain(|s| !constrained_dominates(e, &s.evaluation));
        self.solutions.push(candidate.clone());
        if self.solutions.len() <= self.capacity.get() {
            return true;
        }
        let objectives: Vec<&[f64]> = self
            .solutions
            .iter()
            .map(|s| s.evaluation.objectives.as_slice())
            .collect();
        let distance = crowding_distance(&objectives);
        // The smallest distance; `<=` makes the newest of equals leave.
        let mut most_crowded = 0;
        for (i, d) in distance.iter().enumerate() {
            if d.total_cmp(&distance[most_crowded]).is_le() {
                most_crowded = i;
            }
        }
        self.solutions.remove(most_crowded);
        most_crowded != self.solutions.len()
    }
}
