//! What the GA minimises: named, bounded variables and a fitness function, or several objectives.
//!
//! - [`functions`]: the standard test functions in any dimension.
//! - [`multi`]: several objectives at once ([`MultiProblem`]), optionally under constraints.
//! - [`multi_functions`]: ZDT1, ZDT2, ZDT3 and DTLZ2 with their known Pareto fronts.
//! - [`config`]: the `[problem]` table.
//! - [`fields`]: typed reading of TOML tables with messages naming table, field and value.
//! - [`build`]: a problem from the document.
//!
//! - [`driveline`]: model parameters by path, minimising an objective of the simulation.
//! - [`comparison`]: the optimised design against the original (traces and every objective).

pub mod comparison;
pub mod config;
pub mod driveline;
pub mod fields;
pub mod functions;
pub mod multi;
pub mod multi_functions;

use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub use config::{DrivelineProblemSpec, Objective, ProblemSpec};
pub use fields::FieldError;
pub use functions::{Function, StandardFunction};
pub use multi::{Evaluation, MultiProblem};
pub use multi_functions::{MultiFunction, MultiFunctionProblem};

/// One design variable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variable {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    /// Only whole values are meaningful.
    pub integer: bool,
}

impl Variable {
    /// `dimension` real variables `x0`, `x1`, ... all in `[lower, upper]`: a test function's.
    pub fn numbered(dimension: usize, lower: f64, upper: f64) -> Vec<Variable> {
        (0..dimension)
            .map(|i| Variable {
                name: format!("x{i}"),
                lower,
                upper,
                integer: false,
            })
            .collect()
    }
}

/// A minimisation problem. `evaluate` is a pure function of the genes (so that a run's result
/// does not depend on who evaluated what); NaN or an infinity means the evaluation failed.
pub trait Problem: Send + Sync {
    fn variables(&self) -> &[Variable];
    fn evaluate(&self, genes: &[f64]) -> f64;

    /// One evaluation as it travels between processes: the fitness and, for a problem of several
    /// objectives ([`multi::Flattened`]), the further objectives then the constraint violation
    /// (nothing for one objective).
    fn evaluate_values(&self, genes: &[f64]) -> (f64, Vec<f64>) {
        (self.evaluate(genes), Vec::new())
    }

    /// [`Problem::evaluate_values`] of several genomes, each the same as alone: a problem whose
    /// evaluations share work when done together (the driveline's designs stepped in lanes)
    /// overrides it.
    fn evaluate_values_many(&self, genomes: &[&[f64]]) -> Vec<(f64, Vec<f64>)> {
        genomes.iter().map(|g| self.evaluate_values(g)).collect()
    }

    /// How many genomes [`Problem::evaluate_values_many`] should get at once (1: no gain).
    fn batch_size(&self) -> usize {
        1
    }
}

/// Why a problem cannot be built from the document.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    /// A field of `[problem]` is missing or out of range.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// The problem is described correctly but cannot be built (e.g. an unknown model path).
    #[error("[problem]: {0}")]
    Build(String),
}

/// Builds the problem that `[problem]` describes, for the single-objective GA.
pub fn build(doc: &toml::Table) -> Result<Arc<dyn Problem>, ProblemError> {
    let spec = ProblemSpec::from_document(doc)?;
    if let Some(names) = spec.objective_names() {
        return Err(several_objectives(&names));
    }
    match spec {
        ProblemSpec::Standard {
            function,
            dimension,
        } => Ok(Arc::new(StandardFunction::new(function, dimension))),
        ProblemSpec::Driveline(spec) => driveline::build(doc, &spec),
        ProblemSpec::MultiStandard { .. } => unreachable!("objective_names is Some"),
    }
}

/// Builds the problem of several objectives that `[problem]` describes, for NSGA-II.
pub fn build_multi(doc: &toml::Table) -> Result<Arc<dyn MultiProblem>, ProblemError> {
    match ProblemSpec::from_document(doc)? {
        ProblemSpec::MultiStandard { function, .. } => {
            Ok(Arc::new(MultiFunctionProblem::new(function)))
        }
        ProblemSpec::Driveline(
            spec @ DrivelineProblemSpec {
                objective: Objective::Several(_),
                ..
            },
        ) => driveline::build_multi(doc, &spec),
        _ => Err(ProblemError::Field(FieldError {
            table: "ga".into(),
            field: "algorithm".into(),
            value: "\"nsga2\"".into(),
            allowed: "\"nsga2\" needs two or more objectives: `[problem] objectives = [\"a\", \"b\"]` for the driveline, or kind = \"zdt1\", \"zdt2\", \"zdt3\" or \"dtlz2\"; for one objective use algorithm = \"generational\"".into(),
        })),
    }
}

/// A problem of several objectives given to the single-objective GA.
fn several_objectives(names: &[String]) -> ProblemError {
    ProblemError::Field(FieldError {
        table: "ga".into(),
        field: "algorithm".into(),
        value: "\"generational\"".into(),
        allowed: format!(
            "\"nsga2\" for a problem of {} objectives ({}); the generational GA minimises one (or a [problem.weights] sum)",
            names.len(),
            names.join(", ")
        ),
    })
}
