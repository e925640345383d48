//! The optimised design against the original: both simulated with the model's own settings, and
//! every objective of both with its reduction, for the figures and `before_after.json` that a
//! driveline run writes (the paper's figures 7 to 14 and its table of reductions).

use std::collections::BTreeMap;

use serde::Serialize;

use super::config::ProblemSpec;
use super::driveline::DrivelineProblem;
use super::ProblemError;
use dlga_model::{objectives, simulate, Driveline, SimOptions, Trace};

/// One objective before and after; fields in this order so that the JSON reads alphabetically,
/// as every map of the run's files does.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    pub optimised: f64,
    pub original: f64,
    /// 100 (original - optimised) / original; 0 where the original is 0.
    pub reduction_percent: f64,
}

/// The original and the optimised design of a driveline run.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// The two designs, for what needs other simulations of them (spectra at a finer step).
    pub original_design: Driveline,
    pub optimised_design: Driveline,
    pub original: Trace,
    pub optimised: Trace,
    /// Every objective by name.
    pub objectives: BTreeMap<String, Change>,
}

/// The comparison for the design `genes` of the project document `doc`; `None` when the
/// problem is not the driveline.
pub fn compare(doc: &toml::Table, genes: &[f64]) -> Result<Option<Comparison>, ProblemError> {
    let Ok(ProblemSpec::Driveline(spec)) = ProblemSpec::from_document(doc) else {
        return Ok(None);
    };
    let fail = |what: &str, e: &dyn std::fmt::Display| ProblemError::Build(format!("{what}: {e}"));
    let problem = DrivelineProblem::new(doc, spec.variables, spec.objective);
    let original = Driveline::from_table(doc).map_err(|e| fail("the original design", &e))?;
    let optimised = problem
        .driveline_with(genes)
        .map_err(|e| fail("the optimised design", &e))?;
    let options = SimOptions::default();
    let before = simulate(&original, &options).map_err(|e| fail("the original design", &e))?;
    let after = simulate(&optimised, &options).map_err(|e| fail("the optimised design", &e))?;
    let drop = original.spec.objectives.first_peak_drop;
    let (a, b) = (
        objectives::compute(&before, drop),
        objectives::compute(&after, drop),
    );
    let objectives = a
        .iter()
        .filter_map(|(name, &x)| {
            let y = *b.get(name)?;
            let reduction_percent = if x != 0.0 { 100.0 * (x - y) / x } else { 0.0 };
            Some((
                name.clone(),
                Change {
                    optimised: y,
                    original: x,
                    reduction_percent,
                },
            ))
        })
        .collect();
    Ok(Some(Comparison {
        original_design: original,
        optimised_design: optimised,
        original: before,
        optimised: after,
        objectives,
    }))
}
