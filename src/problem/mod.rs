//! What the GA minimises: named, bounded variables and a fitness function.

use serde::{Deserialize, Serialize};

/// One design variable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variable {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    /// Only whole values are meaningful.
    pub integer: bool,
}

/// A minimisation problem. `evaluate` is a pure function of the genes (so that a run's result
/// does not depend on who evaluated what); NaN or an infinity means the evaluation failed.
pub trait Problem: Send + Sync {
    fn variables(&self) -> &[Variable];
    fn evaluate(&self, genes: &[f64]) -> f64;
}
