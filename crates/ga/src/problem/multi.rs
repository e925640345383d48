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

    /// The evaluation of `objectives` objectives that [`Flattened`] sent as `fitness` and `rest`;
    /// values of another shape (a failed or foreign evaluation) give [`Evaluation::failed`].
    pub fn from_values(objectives: usize, fitness: f64, rest: &[f64]) -> Evaluation {
        match rest.split_last() {
            Some((&violation, further)) if further.len() + 1 == objectives => Evaluation {
                objectives: std::iter::once(fitness)
                    .chain(further.iter().copied())
                    .collect(),
                violation,
            },
            _ => Evaluation::failed(objectives),
        }
    }

    /// The evaluation as it travels between processes (the inverse of
    /// [`Evaluation::from_values`]): the first objective, then the others and the violation.
    pub fn into_values(self) -> (f64, Vec<f64>) {
        let mut values = self.objectives.into_iter();
        let fitness = values.next().unwrap_or(f64::NAN);
        (fitness, values.chain([self.violation]).collect())
    }
}

/// A [`MultiProblem`] seen as a [`Problem`], so that the evaluators that compute fitness for the
/// single-objective GA compute evaluations of several objectives with the same code: the fitness
/// is the first objective, and [`Problem::evaluate_values`] gives the others and the violation
/// ([`Evaluation::from_values`] is the inverse).
pub struct Flattened(pub std::sync::Arc<dyn MultiProblem>);

impl super::Problem for Flattened {
    fn variables(&self) -> &[Variable] {
        self.0.variables()
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        self.evaluate_values(genes).0
    }

    fn evaluate_values(&self, genes: &[f64]) -> (f64, Vec<f64>) {
        self.0.evaluate(genes).into_values()
    }

    fn evaluate_values_many(&self, genomes: &[&[f64]]) -> Vec<(f64, Vec<f64>)> {
        self.0
            .evaluate_many(genomes)
            .into_iter()
            .map(Evaluation::into_values)
            .collect()
    }

    fn batch_size(&self) -> usize {
        self.0.batch_size()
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

    /// [`MultiProblem::evaluate`] of several genomes, each the same as alone (see
    /// [`super::Problem::evaluate_values_many`]).
    fn evaluate_many(&self, genomes: &[&[f64]]) -> Vec<Evaluation> {
        genomes.iter().map(|g| self.evaluate(g)).collect()
    }

    /// How many genomes [`MultiProblem::evaluate_many`] should get at once (1: no gain).
    fn batch_size(&self) -> usize {
        1
    }
}
