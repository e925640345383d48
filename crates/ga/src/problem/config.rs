//! The `[problem]` table: which function to minimise. Either a standard function in some
//! dimension (`kind = "rastrigin"`, `dimension = 10`), a multi-objective test problem
//! (`kind = "zdt1"`), or the driveline (`kind = "driveline"`, an objective, weighted objectives or
//! several objectives minimised together, constraints, and `[[problem.variable]]` entries naming
//! model parameters by path). Only the shape is checked here; whether a path or objective exists
//! is for the driveline problem, which knows the model.

use super::fields::{quoted, table, FieldError, Fields};
use super::functions::Function;
use super::multi_functions::MultiFunction;
use super::Variable;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Largest dimension accepted for a standard function (a guard against typos such as 10000000).
pub const MAX_DIMENSION: usize = 100_000;

/// What `[problem]` describes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ProblemSpec {
    Standard {
        function: Function,
        dimension: usize,
    },
    /// A multi-objective test problem in its standard dimension.
    MultiStandard {
        function: MultiFunction,
        /// `[problem] reference_point`: where the hypervolume is measured from.
        reference_point: Option<Vec<f64>>,
    },
    Driveline(DrivelineProblemSpec),
}

/// The driveline problem's shape, checked but not yet resolved against the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrivelineProblemSpec {
    pub objective: Objective,
    /// One per `[[problem.variable]]`; `name` is the model path (`flywheel.inertia`).
    pub variables: Vec<Variable>,
    /// `[[problem.constraint]]`: objectives that must stay at or below a bound.
    pub constraints: Vec<Constraint>,
    /// `[problem] reference_point` (several objectives only).
    pub reference_point: Option<Vec<f64>>,
}

/// One named objective, a weighted sum of named objectives, or several objectives minimised
/// together (`objectives = [...]`, for NSGA-II).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Objective {
    Single(String),
    Weighted(BTreeMap<String, f64>),
    Several(Vec<String>),
}

/// `objective <= max`, for every design the run may return as feasible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Constraint {
    pub objective: String,
    pub max: f64,
}

impl ProblemSpec {
    /// What is minimised, in words for a progress display: the function or objective name.
    pub fn objective_label(&self) -> String {
        match self {
            ProblemSpec::Standard { function, .. } => function.name().to_string(),
            ProblemSpec::MultiStandard { function, .. } => function.name().to_string(),
            ProblemSpec::Driveline(spec) => match &spec.objective {
                Objective::Single(name) => name.clone(),
                Objective::Weighted(terms) => format!(
                    "weighted sum of {}",
                    terms.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
                Objective::Several(names) => names.join(" and "),
            },
        }
    }

    /// The names of the objectives minimised together, when there are several (else `None`: one
    /// fitness).
    pub fn objective_names(&self) -> Option<Vec<String>> {
        match self {
            ProblemSpec::MultiStandard { function, .. } => Some(
                (1..=function.objectives())
                    .map(|i| format!("f{i}"))
                    .collect(),
            ),
            ProblemSpec::Driveline(DrivelineProblemSpec {
                objective: Objective::Several(names),
                ..
            }) => Some(names.clone()),
            _ => None,
        }
    }

    /// `[problem] reference_point`, if given.
    pub fn reference_point(&self) -> Option<&[f64]> {
        match self {
            ProblemSpec::MultiStandard {
                reference_point, ..
            } => reference_point.as_deref(),
            ProblemSpec::Driveline(spec) => spec.reference_point.as_deref(),
            ProblemSpec::Standard { .. } => None,
        }
    }

    /// Reads `[problem]` from the whole document.
    pub fn from_document(doc: &toml::Table) -> Result<ProblemSpec, FieldError> {
        let empty = toml::Table::new();
        let t = table(doc, "problem", &empty)?;
        let mut f = Fields::new("problem", t);
        let mut kinds: Vec<&str> = Function::ALL.iter().map(|k| k.name()).collect();
        kinds.extend(MultiFunction::ALL.iter().map(|k| k.name()));
        kinds.push("driveline");
        let kind = match f.opt_str("kind")? {
            Some(k) => k,
            None => {
                return Err(f.error(
                    "kind",
                    format!(
                        "required: the problem to minimise, one of {}",
                        quoted(&kinds)
                    ),
                ))
            }
        };
        if let Some(function) = Function::from_name(kind) {
            let dimension = f
                .opt_u64("dimension", 1, MAX_DIMENSION as u64)?
                .ok_or_else(|| {
                    f.error(
                        "dimension",
                        "required for a standard function: the number of variables, e.g. 10",
                    )
                })?;
            f.finish()?;
            return Ok(ProblemSpec::Standard {
                function,
                dimension: dimension as usize,
            });
        }
        if let Some(function) = MultiFunction::ALL.into_iter().find(|m| m.name() == kind) {
            let reference_point = reference_point(&mut f, function.objectives())?;
            f.finish()?;
            return Ok(ProblemSpec::MultiStandard {
                function,
                reference_point,
            });
        }
        if kind != "driveline" {
            return Err(f.error("kind", format!("one of {}", quoted(&kinds))));
        }
        let objective = driveline_objective(&mut f)?;
        let variables = driveline_variables(&mut f)?;
        let constraints = constraints(&mut f)?;
        let reference_point = match &objective {
            Objective::Several(names) => reference_point(&mut f, names.len())?,
            _ if f.raw("reference_point").is_some() => {
                return Err(f.error(
                    "reference_point",
                    "only with several objectives (`objectives = [...]`): one objective has no hypervolume",
                ))
            }
            _ => None,
        };
        if !constraints.is_empty() && !matches!(objective, Objective::Several(_)) {
            return Err(f.error(
                "constraint",
                "only with several objectives (`objectives = [...]`, [ga] algorithm = \"nsga2\"), which handle constraints by constrained domination",
            ));
        }
        f.finish()?;
        Ok(ProblemSpec::Driveline(DrivelineProblemSpec {
            objective,
            variables,
            constraints,
            reference_point,
        }))
    }
}

/// `reference_point = [...]`: one finite number per objective.
fn reference_point(f: &mut Fields, objectives: usize) -> Result<Option<Vec<f64>>, FieldError> {
    let Some(value) = f.raw("reference_point") else {
        return Ok(None);
    };
    let allowed = format!(
        "an array of {objectives} finite numbers, one per objective (each worse than every design of interest)"
    );
    let point: Option<Vec<f64>> = value.as_array().and_then(|items| {
        items
            .iter()
            .map(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .collect()
    });
    match point {
        Some(p) if p.len() == objectives && p.iter().all(|x| x.is_finite()) => Ok(Some(p)),
        _ => Err(f.error("reference_point", allowed)),
    }
}

/// `[[problem.constraint]]` entries: `objective` and `max`.
fn constraints(f: &mut Fields) -> Result<Vec<Constraint>, FieldError> {
    let items = match f.raw("constraint") {
        None => return Ok(Vec::new()),
        Some(toml::Value::Array(items)) => items,
        Some(_) => {
            return Err(f.error(
                "constraint",
                "[[problem.constraint]] entries with objective and max",
            ))
        }
    };
    let mut out = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let place = format!("problem.constraint #{}", i + 1);
        let Some(t) = item.as_table() else {
            return Err(FieldError {
                table: place,
                field: "(entry)".into(),
                value: item.to_string(),
                allowed: "a table with objective and max".into(),
            });
        };
        let mut cf = Fields::new(place, t);
        let objective = cf
            .opt_str("objective")?
            .filter(|o| !o.trim().is_empty())
            .ok_or_else(|| {
                cf.error(
                    "objective",
                    "required: the objective to bound, e.g. \"lash_torque_peak\"",
                )
            })?
            .to_string();
        let max = cf.opt_f64("max", -1e300, 1e300)?.ok_or_else(|| {
            cf.error(
                "max",
                "required: the largest value allowed, a finite number",
            )
        })?;
        cf.finish()?;
        out.push(Constraint { objective, max });
    }
    Ok(out)
}

fn driveline_objective(f: &mut Fields) -> Result<Objective, FieldError> {
    let single = f.opt_str("objective")?;
    let weights = f.raw("weights");
    if let Some(several) = f.raw("objectives") {
        if single.is_some() || weights.is_some() {
            return Err(f.error(
                "objectives",
                "give one of `objective`, a [problem.weights] table or `objectives`, not two: `objectives` minimises each of them, a weighted sum one",
            ));
        }
        let names: Option<Vec<String>> = several.as_array().and_then(|items| {
            items
                .iter()
                .map(|v| v.as_str().map(str::to_string))
                .collect()
        });
        return match names {
            Some(names)
                if names.len() >= 2
                    && names.iter().all(|n| !n.trim().is_empty())
                    && (1..names.len()).all(|i| !names[..i].contains(&names[i])) =>
            {
                Ok(Objective::Several(names))
            }
            _ => Err(f.error(
                "objectives",
                "an array of two or more different objective names, e.g. [\"gearbox_out_speed_first_peak\", \"gearbox_out_accel_peak\"]",
            )),
        };
    }
    match (single, weights) {
        (Some(name), None) if !name.trim().is_empty() => Ok(Objective::Single(name.to_string())),
        (None, Some(toml::Value::Table(w))) => {
            let mut wf = Fields::new("problem.weights", w);
            let mut out = BTreeMap::new();
            for name in w.keys() {
                let weight = wf
                    .opt_f64(name, -1e12, 1e12)?
                    .filter(|x| *x != 0.0)
                    .ok_or_else(|| wf.error(name, "a non-zero number (the weight of this objective in the sum)"))?;
                out.insert(name.clone(), weight);
            }
            wf.finish()?;
            if out.is_empty() {
                return Err(f.error("weights", "at least one objective = weight"));
            }
            Ok(Objective::Weighted(out))
        }
        (Some(_), Some(_)) => Err(f.error(
            "weights",
            "give either `objective` or a [problem.weights] table, not both",
        )),
        (None, Some(_)) => Err(f.error(
            "weights",
            "a table: [problem.weights] followed by objective_name = weight lines",
        )),
        _ => Err(f.error(
            "objective",
            "required for the driveline: an objective name, e.g. \"gearbox_out_speed_first_peak\", or a [problem.weights] table",
        )),
    }
}

fn driveline_variables(f: &mut Fields) -> Result<Vec<Variable>, FieldError> {
    let items = match f.raw("variable") {
        Some(toml::Value::Array(items)) if !items.is_empty() => items,
        _ => {
            return Err(f.error(
                "variable",
                "at least one [[problem.variable]] with path, lower and upper",
            ))
        }
    };
    let mut out: Vec<Variable> = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let place = format!("problem.variable #{}", i + 1);
        let Some(t) = item.as_table() else {
            return Err(FieldError {
                table: place,
                field: "(entry)".into(),
                value: item.to_string(),
                allowed: "a table with path, lower and upper".into(),
            });
        };
        let mut vf = Fields::new(place, t);
        let path = vf.opt_str("path")?.unwrap_or("");
        if path.split('.').count() != 2 || path.split('.').any(|p| p.trim().is_empty()) {
            return Err(vf.error(
                "path",
                "required: <component>.<field>, e.g. \"flywheel.inertia\"",
            ));
        }
        if out.iter().any(|v| v.name == path) {
            return Err(vf.error("path", "each path at most once"));
        }
        let lower = vf
            .opt_f64("lower", -1e300, 1e300)?
            .ok_or_else(|| vf.error("lower", "required: a finite number"))?;
        let upper = vf
            .opt_f64("upper", -1e300, 1e300)?
            .ok_or_else(|| vf.error("upper", "required: a finite number"))?;
        if upper <= lower {
            return Err(vf.error("upper", format!("a number greater than lower = {lower}")));
        }
        let integer = vf.bool_or("integer", false)?;
        if integer && lower.ceil() > upper.floor() {
            return Err(vf.error(
                "upper",
                "an integer variable needs a whole number between lower and upper",
            ));
        }
        vf.finish()?;
        out.push(Variable {
            name: path.to_string(),
            lower,
            upper,
            integer,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<ProblemSpec, FieldError> {
        ProblemSpec::from_document(&text.parse::<toml::Table>().unwrap())
    }

    #[test]
    fn standard_function() {
        let s = spec("[problem]\nkind = \"rastrigin\"\ndimension = 10").unwrap();
        assert_eq!(
            s,
            ProblemSpec::Standard {
                function: Function::Rastrigin,
                dimension: 10
            }
        );
    }

    #[test]
    fn driveline_shapes() {
        let s = spec(
            "[problem]\nkind = \"driveline\"\nobjective = \"gearbox_out_speed_first_peak\"\n\
             [[problem.variable]]\npath = \"flywheel.inertia\"\nlower = 0.2\nupper = 0.4\n",
        )
        .unwrap();
        let ProblemSpec::Driveline(d) = s else {
            panic!()
        };
        assert_eq!(
            d.objective,
            Objective::Single("gearbox_out_speed_first_peak".into())
        );
        assert_eq!(d.variables[0].name, "flywheel.inertia");
        let w = spec(
            "[problem]\nkind = \"driveline\"\n[problem.weights]\na = 1.0\nb = 2\n\
             [[problem.variable]]\npath = \"lash.gap\"\nlower = 0.02\nupper = 0.06\n",
        )
        .unwrap();
        let ProblemSpec::Driveline(d) = w else {
            panic!()
        };
        assert_eq!(
            d.objective,
            Objective::Weighted([("a".into(), 1.0), ("b".into(), 2.0)].into())
        );
    }

    #[test]
    fn bad_values_are_named() {
        for (text, field) in [
            ("[problem]\ndimension = 3", "kind"),
            ("[problem]\nkind = \"rastrign\"\ndimension = 3", "kind"),
            ("[problem]\nkind = \"sphere\"", "dimension"),
            ("[problem]\nkind = \"sphere\"\ndimension = 0", "dimension"),
            ("[problem]\nkind = \"sphere\"\ndimension = 2\ndimensions = 3", "dimensions"),
            ("[problem]\nkind = \"driveline\"\n[[problem.variable]]\npath = \"a.b\"\nlower = 0\nupper = 1", "objective"),
            ("[problem]\nkind = \"driveline\"\nobjective = \"x\"", "variable"),
            ("[problem]\nkind = \"driveline\"\nobjective = \"x\"\n[[problem.variable]]\npath = \"ab\"\nlower = 0\nupper = 1", "path"),
            ("[problem]\nkind = \"driveline\"\nobjective = \"x\"\n[[problem.variable]]\npath = \"a.b\"\nlower = 1\nupper = 1", "upper"),
            ("[problem]\nkind = \"driveline\"\nobjective = \"x\"\n[problem.weights]\na = 1", "weights"),
            ("[problem]\nkind = \"driveline\"\n[problem.weights]\na = 0\n[[problem.variable]]\npath = \"a.b\"\nlower = 0\nupper = 1", "a"),
        ] {
            let e = spec(text).unwrap_err();
            assert_eq!(e.field, field, "{text}: {e}");
            assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
        }
    }
}
