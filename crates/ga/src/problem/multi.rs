//! Problems with several objectives, all minimised together, optionally under constraints: the
//! multi-objective counterpart of [`Problem`](super::Problem), which stays the single-objective
//! interface. One evaluation gives every objective and the total constraint violation at once,
//! since for the driveline both come from the same simulation.

use super::Variable;
use serde::{Deserialize, Serialize};

/// What one evaluation of a [`MultiProblem`] gives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// One value per objective, each minimised.
    pub objectives: Vec<f64>,
    /// The total amount by which the constraints are exceeded: 0 when the point is feasible
    /// (always, for an unconstrained problem), positive otherwise.
    pub violation: f64,
}

impl Evaluation {
    /// A feasible evaluation of an unconstrained problem.
    pub fn unconstrained(objectives: Vec<f64>) -> Evaluation {
        Evaluation {
            objectives,
            violation: 0.0,
        }
    }

    /// What a failed evaluation is recorded as: every objective and the violation infinite, so
    /// that it is worse under constrained domination than any evaluation that did not fail and
    /// adds nothing to a hypervolume.
    pub fn failed(objectives: usize) -> Evaluation {
        Evaluation {
            objectives: vec![f64::INFINITY; objectives],
            violation: f64::INFINITY,
        }
    }

    /// Whether the evaluation failed: an objective that is NaN or infinite, or a violation that is
    /// NaN, infinite or negative (a problem never returns one).
    pub fn has_failed(&self) -> bool {
        !(self.violation.is_finite() && self.violation >= 0.0)
            || self.objectives.iter().any(|f| !f.is_finite())
    }

    pub fn is_feasible(&self) -> bool {
        self.violation == 0.0
    }
}

/// A multi-objective minimisation problem. `evaluate` is a pure function of the genes, as for
/// [`Problem`](super::Problem); an evaluation with a NaN or infinite objective counts as failed
/// ([`Evaluation::has_failed`]).
pub trait MultiProblem: Send + Sync {
    fn variables(&self) -> &[Variable];
    /// How many objectives every evaluation has.
    fn objectives(&self) -> usize;
    fn evaluate(&self, genes: &[f64]) -> Evaluation;
}
