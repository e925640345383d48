//! When a run stops: after a number of generations, an evaluation budget, a target fitness, a
//! number of generations without improvement (stagnation), or a wall-clock limit. All are checked
//! at generation boundaries only, so a run's history is a prefix of a longer run's with the same
//! seed. The wall-clock limit is the one criterion that depends on machine speed: a run stopped by
//! it is reproducible only by rerunning with its generation count.

use crate::problem::fields::{FieldError, Fields};
use serde::{Deserialize, Serialize};

/// The stopping criteria (the first that holds stops the run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Termination {
    /// Generations to run (generation 0 is the random initial population).
    pub generations: u64,
    /// Stop once this many fitness evaluations were made (cache hits do not count); checked after
    /// each generation, so the last generation may overshoot it by part of one batch.
    pub max_evaluations: Option<u64>,
    /// Stop once the best fitness is at or below this.
    pub target_fitness: Option<f64>,
    /// Stop after this many generations in a row without a better best.
    pub stagnation: Option<u64>,
    /// Stop once this many seconds have passed since the first generation began.
    pub time_limit: Option<f64>,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    Generations,
    Evaluations,
    Target,
    Stagnation,
    TimeLimit,
    /// The caller's per-generation callback asked to stop.
    Stopped,
}

/// What the criteria look at, after a generation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub generations_done: u64,
    pub evaluations: u64,
    pub best_fitness: f64,
    pub generations_without_improvement: u64,
    pub elapsed_seconds: f64,
}

impl Termination {
    pub(crate) fn from_fields(f: &mut Fields) -> Result<Termination, FieldError> {
        Ok(Termination {
            generations: f.u64_or("generations", 100, 1, u64::MAX)?,
            max_evaluations: f.opt_u64("max_evaluations", 1, u64::MAX)?,
            target_fitness: f.opt_f64("target_fitness", f64::MIN, f64::MAX)?,
            stagnation: f.opt_u64("stagnation", 1, u64::MAX)?,
            time_limit: f.opt_f64_above("time_limit", 0.0, f64::MAX)?,
        })
    }

    /// The first criterion that holds, if any.
    pub fn check(&self, p: &Progress) -> Option<StopReason> {
        if self.target_fitness.is_some_and(|t| p.best_fitness <= t) {
            Some(StopReason::Target)
        } else if p.generations_done >= self.generations {
            Some(StopReason::Generations)
        } else if self.max_evaluations.is_some_and(|m| p.evaluations >= m) {
            Some(StopReason::Evaluations)
        } else if self
            .stagnation
            .is_some_and(|s| p.generations_without_improvement >= s)
        {
            Some(StopReason::Stagnation)
        } else if self.time_limit.is_some_and(|t| p.elapsed_seconds >= t) {
            Some(StopReason::TimeLimit)
        } else {
            None
        }
    }
}

/// When a run resumed at `generation` after `elapsed_seconds` began, as this process's clock
/// tells it (for `time_limit`); `None` before the first generation.
pub(crate) fn resumed_start(generation: u64, elapsed_seconds: f64) -> Option<std::time::Instant> {
    let elapsed = std::time::Duration::try_from_secs_f64(elapsed_seconds).unwrap_or_default();
    (generation > 0).then(|| {
        std::time::Instant::now()
            .checked_sub(elapsed)
            .unwrap_or_else(std::time::Instant::now)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_criterion_stops() {
        let t = Termination {
            generations: 10,
            max_evaluations: Some(100),
            target_fitness: Some(0.5),
            stagnation: Some(3),
            time_limit: Some(60.0),
        };
        let p = Progress {
            generations_done: 1,
            evaluations: 10,
            best_fitness: 1.0,
            generations_without_improvement: 0,
            elapsed_seconds: 0.0,
        };
        assert_eq!(t.check(&p), None);
        assert_eq!(
            t.check(&Progress {
                best_fitness: 0.5,
                ..p
            }),
            Some(StopReason::Target)
        );
        assert_eq!(
            t.check(&Progress {
                generations_done: 10,
                ..p
            }),
            Some(StopReason::Generations)
        );
        assert_eq!(
            t.check(&Progress {
                evaluations: 100,
                ..p
            }),
            Some(StopReason::Evaluations)
        );
        assert_eq!(
            t.check(&Progress {
                generations_without_improvement: 3,
                ..p
            }),
            Some(StopReason::Stagnation)
        );
        assert_eq!(
            t.check(&Progress {
                elapsed_seconds: 61.0,
                ..p
            }),
            Some(StopReason::TimeLimit)
        );
    }
}
