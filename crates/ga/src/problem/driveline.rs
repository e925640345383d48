//! The driveline problem: the GA's genes are model parameters named by path
//! (`flywheel.inertia`, `clutch.stiffness`, `lash.gap`, any numeric field of any component or of
//! `[input]`), and the fitness is one named objective of the simulated trace or a weighted sum;
//! or, for NSGA-II, several objectives and constraints from the same simulation
//! ([`MultiProblem`]).
//!
//! The model is read once: each evaluation sets the genes straight into a copy of the parsed
//! specification, checks its ranges with the same code (and so the same messages) as reading a
//! file, builds the chain and runs the fast solver, which computes only the objectives asked for
//! while stepping: a pure function of (model, genes). A gene on a field that is not a plain
//! number of the specification (an integer count) goes through the TOML document as before. A
//! genome the model rejects or a simulation that does not stay finite is a failed evaluation
//! (NaN), which the GA penalises and counts.

use std::sync::Arc;

use super::config::{Constraint, DrivelineProblemSpec, Objective};
use super::multi::{Evaluation, MultiProblem};
use super::{Problem, ProblemError, Variable};
use dlga_model::objectives::{self, Term};
use dlga_model::spec::{ComponentKind, DrivelineSpec as ModelSpec, Solver, MODEL_TABLES};
use dlga_model::{document, fast, simulate, Driveline, ModelError, SimOptions};

/// Minimises an objective of the driveline simulation over model parameters.
pub struct DrivelineProblem {
    model: toml::Table,
    variables: Vec<Variable>,
    /// The model tables read once (or why they cannot be), where the genes are set.
    spec: Result<ModelSpec, ModelError>,
    /// Where each gene goes in `spec`; None: only through the document.
    fields: Vec<Option<Field>>,
    /// The objective resolved against the chain's outputs (or why it cannot be): the terms of
    /// the objectives, then those of the constraints.
    terms: Result<Vec<Term>, ModelError>,
    /// How many terms are objectives (several only for [`Objective::Several`]).
    objectives: usize,
    /// The bound of each constraint, in the order of its term.
    limits: Vec<f64>,
}

/// A plain number of the parsed specification.
#[derive(Clone, Copy)]
enum Field {
    Component(usize, ComponentField),
    Input(InputField),
}

#[derive(Clone, Copy)]
enum ComponentField {
    Inertia,
    Damping,
    Ratio,
    Stiffness,
    Gap,
    Length,
    OuterDiameter,
    InnerDiameter,
    Wall,
    PolarMoment,
    ShearModulus,
    Density,
    Impedance,
    Delay,
}

#[derive(Clone, Copy)]
enum InputField {
    Torque,
    Duration,
    Start,
    RiseTime,
    FallTime,
}

impl Field {
    /// The field a `<component or table>.<field>` path names in `spec`, if it is a plain number
    /// that the file has written (so that setting it is what writing it in the file would do).
    fn find(spec: &ModelSpec, path: &str) -> Option<Field> {
        use ComponentField as C;
        let (target, field) = path.split_once('.')?;
        if let Some(index) = spec.components.iter().position(|c| c.name == target) {
            let kind = &spec.components[index].kind;
            let found = match (kind, field) {
                (ComponentKind::Inertia(_) | ComponentKind::Gear(_), "inertia") => C::Inertia,
                (
                    ComponentKind::Inertia(_)
                    | ComponentKind::Gear(_)
                    | ComponentKind::Joint(_)
                    | ComponentKind::SpringDamper(_)
                    | ComponentKind::Lash(_),
                    "damping",
                ) => C::Damping,
                (ComponentKind::Gear(_), "ratio") => C::Ratio,
                (ComponentKind::SpringDamper(_) | ComponentKind::Lash(_), "stiffness") => {
                    C::Stiffness
                }
                (ComponentKind::Lash(_), "gap") => C::Gap,
                (ComponentKind::Shaft(s), _) => {
                    let (found, present) = match field {
                        "length" => (C::Length, s.length),
                        "outer_diameter" => (C::OuterDiameter, s.outer_diameter),
                        "inner_diameter" => (C::InnerDiameter, s.inner_diameter),
                        "wall" => (C::Wall, s.wall),
                        "polar_moment" => (C::PolarMoment, s.polar_moment),
                        "shear_modulus" => (C::ShearModulus, s.shear_modulus),
                        "density" => (C::Density, s.density),
                        "impedance" => (C::Impedance, s.impedance),
                        "delay" => (C::Delay, s.delay),
                        _ => return None,
                    };
                    present?;
                    found
                }
                _ => return None,
            };
            return Some(Field::Component(index, found));
        }
        let found = match (target, field) {
            ("input", "torque") => InputField::Torque,
            ("input", "duration") => InputField::Duration,
            ("input", "start") => InputField::Start,
            ("input", "rise_time") => InputField::RiseTime,
            ("input", "fall_time") => InputField::FallTime,
            _ => return None,
        };
        Some(Field::Input(found))
    }

    fn set(self, spec: &mut ModelSpec, value: f64) {
        use ComponentField as C;
        match self {
            Field::Input(field) => {
                let input = &mut spec.input;
                *match field {
                    InputField::Torque => &mut input.torque,
                    InputField::Duration => &mut input.duration,
                    InputField::Start => &mut input.start,
                    InputField::RiseTime => &mut input.rise_time,
                    InputField::FallTime => &mut input.fall_time,
                } = value;
            }
            Field::Component(index, field) => {
                let slot: &mut f64 = match (&mut spec.components[index].kind, field) {
                    (ComponentKind::Inertia(s), C::Inertia) => &mut s.inertia,
                    (ComponentKind::Inertia(s), C::Damping) => &mut s.damping,
                    (ComponentKind::Gear(s), C::Inertia) => &mut s.inertia,
                    (ComponentKind::Gear(s), C::Damping) => &mut s.damping,
                    (ComponentKind::Gear(s), C::Ratio) => &mut s.ratio,
                    (ComponentKind::Joint(s), C::Damping) => &mut s.damping,
                    (ComponentKind::SpringDamper(s), C::Stiffness) => &mut s.stiffness,
                    (ComponentKind::SpringDamper(s), C::Damping) => &mut s.damping,
                    (ComponentKind::Lash(s), C::Gap) => &mut s.gap,
                    (ComponentKind::Lash(s), C::Stiffness) => &mut s.stiffness,
                    (ComponentKind::Lash(s), C::Damping) => &mut s.damping,
                    (ComponentKind::Shaft(s), field) => {
                        let option = match field {
                            C::Length => &mut s.length,
                            C::OuterDiameter => &mut s.outer_diameter,
                            C::InnerDiameter => &mut s.inner_diameter,
                            C::Wall => &mut s.wall,
                            C::PolarMoment => &mut s.polar_moment,
                            C::ShearModulus => &mut s.shear_modulus,
                            C::Density => &mut s.density,
                            C::Impedance => &mut s.impedance,
                            _ => &mut s.delay,
                        };
                        option.insert(value)
                    }
                    _ => unreachable!("Field::find pairs fields with their component kinds"),
                };
                *slot = value;
            }
        }
    }
}

impl DrivelineProblem {
    /// A problem over `variables` (model paths with bounds) of the model tables of `doc`.
    pub fn new(doc: &toml::Table, variables: Vec<Variable>, objective: Objective) -> Self {
        Self::constrained(doc, variables, objective, &[])
    }

    /// [`new`](Self::new) with constraints (for several objectives).
    pub fn constrained(
        doc: &toml::Table,
        variables: Vec<Variable>,
        objective: Objective,
        constraints: &[Constraint],
    ) -> Self {
        let model: toml::Table = doc
            .iter()
            .filter(|(key, _)| MODEL_TABLES.contains(&key.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let spec = ModelSpec::from_table(&model);
        let fields = variables
            .iter()
            .map(|v| {
                let spec = spec.as_ref().ok()?;
                document::get_number(&model, &v.name)?;
                Field::find(spec, &v.name)
            })
            .collect();
        let mut weights: Vec<(String, f64)> = match &objective {
            Objective::Single(name) => vec![(name.clone(), 1.0)],
            Objective::Weighted(map) => map.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            Objective::Several(names) => names.iter().map(|n| (n.clone(), 1.0)).collect(),
        };
        let objectives = match &objective {
            Objective::Several(names) => names.len(),
            _ => 1,
        };
        weights.extend(constraints.iter().map(|c| (c.objective.clone(), 1.0)));
        let terms = spec
            .clone()
            .and_then(Driveline::from_spec)
            .and_then(|driveline| objectives::plan_for(&driveline, &weights));
        DrivelineProblem {
            model,
            variables,
            spec,
            fields,
            terms,
            objectives,
            limits: constraints.iter().map(|c| c.max).collect(),
        }
    }

    /// The objective value of the model with the genes set (the weighted sum of the terms, added
    /// in their order as the solver's own sum is), or an error saying why not.
    pub fn objective_of(&self, genes: &[f64]) -> Result<f64, ModelError> {
        self.objective_from(self.values_of(genes))
    }

    /// The weighted sum of one simulation's values.
    fn objective_from(&self, values: Result<Vec<f64>, ModelError>) -> Result<f64, ModelError> {
        let terms = self.terms.as_ref().map_err(Clone::clone)?;
        let mut values = values?.into_iter();
        Ok(objectives::sum_terms(terms, |_| {
            values.next().unwrap_or(f64::NAN)
        }))
    }

    /// Every term's value (objectives, then constrained objectives) from one simulation.
    pub fn values_of(&self, genes: &[f64]) -> Result<Vec<f64>, ModelError> {
        let mut values = self.values_of_many(&[genes]);
        values.pop().expect("one genome, one result")
    }

    /// [`DrivelineProblem::values_of`] of several genomes, the same values as one by one: the
    /// fast solver's designs are stepped together ([`fast::evaluate_each_many`]).
    pub fn values_of_many(&self, genomes: &[&[f64]]) -> Vec<Result<Vec<f64>, ModelError>> {
        let terms = match &self.terms {
            Ok(terms) => terms,
            Err(e) => return genomes.iter().map(|_| Err(e.clone())).collect(),
        };
        let drivelines: Vec<Result<Driveline, ModelError>> =
            genomes.iter().map(|g| self.driveline_with(g)).collect();
        let fast_ones: Vec<&Driveline> = (drivelines.iter().flatten())
            .filter(|d| d.spec.simulation.solver == Solver::Fast)
            .collect();
        let mut fast_values = fast::evaluate_each_many(&fast_ones, terms).into_iter();
        drivelines
            .into_iter()
            .map(|driveline| {
                let driveline = driveline?;
                match driveline.spec.simulation.solver {
                    Solver::Fast => fast_values.next().expect("one result per fast design"),
                    Solver::Reference => {
                        let trace = simulate(&driveline, &SimOptions::default())?;
                        let drop = driveline.spec.objectives.first_peak_drop;
                        Ok(terms
                            .iter()
                            .map(|t| objectives::term_of_trace(&trace, t, drop))
                            .collect())
                    }
                }
            })
            .collect()
    }

    /// The fitness of one simulation's values: the weighted sum, NaN if it failed.
    fn fitness(&self, values: Result<Vec<f64>, ModelError>) -> f64 {
        match self.objective_from(values) {
            Ok(value) if value.is_finite() => value,
            _ => f64::NAN,
        }
    }

    /// The objectives and the violation of one simulation's values (NaN if it failed).
    fn evaluation(&self, values: Result<Vec<f64>, ModelError>) -> Evaluation {
        match values {
            Ok(values) if values.iter().all(|v| v.is_finite()) => {
                let (objectives, constrained) = values.split_at(self.objectives);
                let violation = constrained
                    .iter()
                    .zip(&self.limits)
                    .fold(0.0, |sum, (v, max)| sum + (v - max).max(0.0));
                Evaluation {
                    objectives: objectives.to_vec(),
                    violation,
                }
            }
            _ => Evaluation {
                objectives: vec![f64::NAN; self.objectives],
                violation: f64::NAN,
            },
        }
    }

    /// The validated driveline with the genes set.
    pub fn driveline_with(&self, genes: &[f64]) -> Result<Driveline, ModelError> {
        match &self.spec {
            Ok(base) if self.fields.iter().all(Option::is_some) => {
                let mut spec = base.clone();
                for (field, &gene) in self.fields.iter().flatten().zip(genes) {
                    field.set(&mut spec, gene);
                }
                spec.check_ranges()?;
                Driveline::from_spec(spec)
            }
            _ => {
                let mut doc = self.model.clone();
                for (variable, &gene) in self.variables.iter().zip(genes) {
                    document::set(&mut doc, &variable.name, toml::Value::Float(gene))?;
                }
                Driveline::from_table(&doc)
            }
        }
    }
}

impl Problem for DrivelineProblem {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        self.fitness(self.values_of(genes))
    }

    fn evaluate_values_many(&self, genomes: &[&[f64]]) -> Vec<(f64, Vec<f64>)> {
        (self.values_of_many(genomes).into_iter())
            .map(|values| (self.fitness(values), Vec::new()))
            .collect()
    }

    fn batch_size(&self) -> usize {
        fast::LANES
    }
}

impl MultiProblem for DrivelineProblem {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }

    fn objectives(&self) -> usize {
        self.objectives
    }

    /// The objectives, and as violation the sum of the amounts by which the constrained
    /// objectives exceed their bounds; NaN objectives when the evaluation failed.
    fn evaluate(&self, genes: &[f64]) -> Evaluation {
        self.evaluation(self.values_of(genes))
    }

    fn evaluate_many(&self, genomes: &[&[f64]]) -> Vec<Evaluation> {
        (self.values_of_many(genomes).into_iter())
            .map(|values| self.evaluation(values))
            .collect()
    }

    fn batch_size(&self) -> usize {
        fast::LANES
    }
}

/// Builds the driveline problem, checking that every variable names a numeric model field that
/// the model accepts at both bounds, and that the objective exists.
pub fn build(
    doc: &toml::Table,
    spec: &DrivelineProblemSpec,
) -> Result<Arc<dyn Problem>, ProblemError> {
    Ok(Arc::new(checked(doc, spec)?))
}

/// [`build`] for a problem of several objectives and its constraints.
pub fn build_multi(
    doc: &toml::Table,
    spec: &DrivelineProblemSpec,
) -> Result<Arc<dyn MultiProblem>, ProblemError> {
    Ok(Arc::new(checked(doc, spec)?))
}

fn checked(
    doc: &toml::Table,
    spec: &DrivelineProblemSpec,
) -> Result<DrivelineProblem, ProblemError> {
    let problem = DrivelineProblem::constrained(
        doc,
        spec.variables.clone(),
        spec.objective.clone(),
        &spec.constraints,
    );
    Driveline::from_table(&problem.model)
        .map_err(|e| ProblemError::Build(format!("the model is not valid: {e}")))?;
    for variable in &problem.variables {
        if document::get_number(&problem.model, &variable.name).is_none() {
            return Err(ProblemError::Build(format!(
                "variable '{}' names no numeric field of the model; give a path such as flywheel.inertia, clutch.stiffness or lash.gap, whose field is written in the file",
                variable.name
            )));
        }
    }
    for (label, pick) in [("lower", 0usize), ("upper", 1)] {
        let genes: Vec<f64> = problem
            .variables
            .iter()
            .map(|v| if pick == 0 { v.lower } else { v.upper })
            .collect();
        problem.driveline_with(&genes).map_err(|e| {
            ProblemError::Build(format!(
                "the model rejects the {label} bounds of the variables: {e}"
            ))
        })?;
    }
    let middle: Vec<f64> = problem
        .variables
        .iter()
        .map(|v| 0.5 * (v.lower + v.upper))
        .collect();
    problem
        .values_of(&middle)
        .map_err(|e| ProblemError::Build(format!("objective: {e}")))?;
    Ok(problem)
}
