//! Sensitivity of an objective to model parameters, without I/O: one-at-a-time changes of +-x %
//! around the nominal design, and Morris elementary effects (r random trajectories on a p-level
//! grid over given ranges). The designs go to a [`BatchEvaluator`], the same path as the GA's
//! fitness, so evaluators anywhere can compute them; with a seed a study is deterministic.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::evaluate::{BatchEvaluator, EvalRequest};
use crate::problem::Variable;

/// How the study is run.
#[derive(Debug, Clone)]
pub struct StudySettings {
    /// One-at-a-time change, a fraction of the nominal value (0.1 = +-10 %).
    pub change: f64,
    /// Morris trajectories (0 = no screening).
    pub trajectories: usize,
    /// Morris grid levels (even, >= 2).
    pub levels: usize,
    pub seed: u64,
}

impl StudySettings {
    /// Refuses settings no study can run with, before anything is evaluated.
    pub fn check(&self) -> Result<(), StudyError> {
        if !(self.change > 0.0 && self.change < 1.0) {
            return Err(StudyError::Change(self.change));
        }
        if self.levels < 2 || !self.levels.is_multiple_of(2) {
            return Err(StudyError::Levels(self.levels));
        }
        Ok(())
    }
}

/// One factor's results.
#[derive(Debug, Clone, Serialize)]
pub struct FactorResult {
    pub path: String,
    pub nominal: f64,
    pub lower: f64,
    pub upper: f64,
    /// Objective at nominal x (1 - change) and x (1 + change).
    pub oat_minus: f64,
    pub oat_plus: f64,
    /// Normalised one-at-a-time sensitivity (dy/y) / (dx/x), central difference.
    pub elasticity: f64,
    /// Morris mean of |elementary effect| and standard deviation of the effects, in objective
    /// units per whole range of the factor.
    pub morris_mu_star: f64,
    pub morris_sigma: f64,
}

/// The study's result, factors ranked by |elasticity| (then by mu*).
#[derive(Debug, Clone, Serialize)]
pub struct Study {
    pub nominal_objective: f64,
    pub evaluations: usize,
    pub failed: usize,
    pub factors: Vec<FactorResult>,
}

/// Why a study cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    #[error("--change {0}: must lie strictly between 0 and 1 (a fraction of the nominal value)")]
    Change(f64),
    #[error("--levels {0}: must be an even number of at least 2")]
    Levels(usize),
    #[error("no factors to study: every numeric parameter is zero")]
    NoFactors,
    #[error("the nominal design fails to evaluate (objective {0})")]
    Nominal(f64),
}

/// Runs the study. `factors` are the variables (model paths with their Morris ranges) and their
/// nominal values; the problem behind `evaluator` takes genes in that order.
pub fn run(
    factors: &[(Variable, f64)],
    settings: &StudySettings,
    evaluator: &mut dyn BatchEvaluator,
    mut progress: impl FnMut(usize, usize),
) -> Result<Study, StudyError> {
    settings.check()?;
    if factors.is_empty() {
        return Err(StudyError::NoFactors);
    }
    let k = factors.len();
    let nominal: Vec<f64> = factors.iter().map(|(_, v)| *v).collect();
    let mut designs = vec![nominal.clone()];
    for i in 0..k {
        for sign in [-1.0, 1.0] {
            let mut x = nominal.clone();
            x[i] *= 1.0 + sign * settings.change;
            designs.push(x);
        }
    }
    // Morris: each trajectory moves one factor at a time by delta on the unit grid.
    let p = settings.levels as f64;
    let delta = p / (2.0 * (p - 1.0));
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut trajectories = Vec::new();
    for _ in 0..settings.trajectories {
        let base: Vec<f64> = (0..k)
            .map(|_| rng.random_range(0..settings.levels / 2) as f64 / (p - 1.0))
            .collect();
        let mut order: Vec<usize> = (0..k).collect();
        order.shuffle(&mut rng);
        let first = designs.len();
        let mut unit = base;
        designs.push(to_range(factors, &unit));
        for &i in &order {
            unit[i] += delta;
            designs.push(to_range(factors, &unit));
        }
        trajectories.push((first, order));
    }

    let mut values = Vec::with_capacity(designs.len());
    let chunk = 16;
    for (c, batch) in designs.chunks(chunk).enumerate() {
        let requests: Vec<EvalRequest> = batch
            .iter()
            .enumerate()
            .map(|(j, genes)| EvalRequest {
                island: 0,
                generation: 0,
                index: (c * chunk + j) as u32,
                genes: genes.clone(),
            })
            .collect();
        values.extend(evaluator.evaluate_batch(&requests));
        progress(values.len(), designs.len());
    }
    let y0 = values[0];
    if !y0.is_finite() {
        return Err(StudyError::Nominal(y0));
    }
    let mut effects = vec![Vec::new(); k];
    for (first, order) in &trajectories {
        for (step, &i) in order.iter().enumerate() {
            let (before, after) = (values[first + step], values[first + step + 1]);
            if before.is_finite() && after.is_finite() {
                effects[i].push((after - before) / delta);
            }
        }
    }
    let mut results: Vec<FactorResult> = factors
        .iter()
        .enumerate()
        .map(|(i, (variable, nominal))| {
            let (minus, plus) = (values[1 + 2 * i], values[2 + 2 * i]);
            let e = &effects[i];
            let mean = |f: &dyn Fn(f64) -> f64| {
                e.iter().map(|&x| f(x)).sum::<f64>() / e.len().max(1) as f64
            };
            let mu = mean(&|x| x);
            FactorResult {
                path: variable.name.clone(),
                nominal: *nominal,
                lower: variable.lower,
                upper: variable.upper,
                oat_minus: minus,
                oat_plus: plus,
                elasticity: (plus - minus) / (2.0 * settings.change * y0),
                morris_mu_star: if e.is_empty() {
                    f64::NAN
                } else {
                    mean(&f64::abs)
                },
                morris_sigma: if e.len() < 2 {
                    f64::NAN
                } else {
                    mean(&|x| (x - mu).powi(2)).sqrt()
                },
            }
        })
        .collect();
    let key = |r: &FactorResult| {
        if r.elasticity.is_finite() {
            r.elasticity.abs()
        } else {
            -1.0
        }
    };
    results.sort_by(|a, b| {
        key(b)
            .total_cmp(&key(a))
            .then(b.morris_mu_star.total_cmp(&a.morris_mu_star))
    });
    Ok(Study {
        nominal_objective: y0,
        evaluations: values.len(),
        failed: values.iter().filter(|v| !v.is_finite()).count(),
        factors: results,
    })
}

fn to_range(factors: &[(Variable, f64)], unit: &[f64]) -> Vec<f64> {
    factors
        .iter()
        .zip(unit)
        .map(|((v, _), u)| v.lower + u * (v.upper - v.lower))
        .collect()
}
