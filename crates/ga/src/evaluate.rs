//! The seam between the GA and whoever computes fitness (worker threads here, evaluators on the
//! Zenoh bus elsewhere): a batch of keyed genomes in, one fitness (or one evaluation of several
//! objectives) per genome out, in order.

use serde::{Deserialize, Serialize};

/// One individual to evaluate, keyed so that a result can be matched (and a duplicate dropped)
/// whatever path it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRequest {
    pub island: u32,
    pub generation: u64,
    pub index: u32,
    /// Decoded variable values, in the problem's variable order.
    pub genes: Vec<f64>,
}

/// Computes the fitness of every request of a batch. A failed evaluation is returned as NaN (or
/// an infinity) and the GA gives it its documented penalty; it is never an error of the batch.
///
/// `F` is what one evaluation gives: a fitness for the single-objective GA (the default), an
/// [`Evaluation`](crate::problem::Evaluation) of every objective and the constraint violation
/// for NSGA-II ([`crate::nsga2`]), with the same requests and the same rules.
pub trait BatchEvaluator<F = f64> {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<F>;
}
