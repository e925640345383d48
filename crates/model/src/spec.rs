//! The driveline as the user writes it: typed component specifications read from the model tables
//! of a TOML document (`[[component]]`, `[input]`, `[simulation]`, `[objectives]`), each field
//! checked for range with an error that names the component, the field, the value and what is allowed.
//!
//! Units are SI throughout: kg m^2, N m/rad, N m s/rad, rad, m, m^4, N/m^2, kg/m^3, s.

use serde::{Deserialize, Serialize};

use super::error::ModelError;

/// Model tables a document may hold; anything else at top level belongs to outer layers.
pub const MODEL_TABLES: [&str; 4] = ["component", "input", "simulation", "objectives"];

/// One `[[component]]` entry: a name and what it is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComponentSpec {
    pub name: String,
    pub kind: ComponentKind,
}

/// The kinds of component a chain is made of. Stations (inertia, gear, joint, ground) are nodes;
/// couplings (spring-damper, lash, shaft) join the station before them to the station after them.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ComponentKind {
    Inertia(InertiaSpec),
    Gear(GearSpec),
    Joint(JointSpec),
    Ground,
    SpringDamper(SpringDamperSpec),
    Lash(LashSpec),
    Shaft(ShaftSpec),
}

impl ComponentKind {
    pub fn type_name(&self) -> &'static str {
        match self {
            ComponentKind::Inertia(_) => "inertia",
            ComponentKind::Gear(_) => "gear",
            ComponentKind::Joint(_) => "joint",
            ComponentKind::Ground => "ground",
            ComponentKind::SpringDamper(_) => "spring_damper",
            ComponentKind::Lash(_) => "lash",
            ComponentKind::Shaft(_) => "shaft",
        }
    }

    /// Couplings join two stations; stations are nodes of the chain.
    pub fn is_coupling(&self) -> bool {
        matches!(
            self,
            ComponentKind::SpringDamper(_) | ComponentKind::Lash(_) | ComponentKind::Shaft(_)
        )
    }
}

const TYPE_NAMES: &str = "inertia, gear, joint, ground, spring_damper, lash, shaft";

/// A rigid disk: inertia and viscous damping to ground (bearing and windage losses).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InertiaSpec {
    /// kg m^2, > 0.
    pub inertia: f64,
    /// N m s/rad to ground, >= 0. Values so large that the node relaxes in under a nanosecond
    /// (damping / inertia > 1e9 1/s) mean "held to the ground", as the paper's wheels (1e15).
    #[serde(default)]
    pub damping: f64,
}

/// A rigid gear pair of ratio `ratio` = input speed / output speed. Its two sides are the nodes
/// `<name>_in` and `<name>_out`; the inertia and damping given are on the input side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearSpec {
    pub ratio: f64,
    #[serde(default)]
    pub inertia: f64,
    #[serde(default)]
    pub damping: f64,
}

/// A massless node, such as the universal joint between two driveshaft pieces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSpec {
    #[serde(default)]
    pub damping: f64,
}

/// A linear torsional spring and viscous damper in parallel (the clutch).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringDamperSpec {
    /// N m/rad, > 0.
    pub stiffness: f64,
    /// N m s/rad, >= 0.
    #[serde(default)]
    pub damping: f64,
}

/// Where the lash sits when the simulation starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LashStart {
    /// On the coast flank: a positive (drive) torque must cross the whole gap before contact,
    /// which is the tip-in clonk case of the paper.
    #[default]
    Coast,
    /// In the middle of the gap.
    Centre,
    /// On the drive flank, just touching.
    Drive,
}

/// Backlash with an elastic, damped mesh: the ElastoBacklash law of the Modelica Standard Library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LashSpec {
    /// Total free play b, rad, >= 0 (0 = no lash: a plain spring-damper).
    pub gap: f64,
    /// Mesh stiffness in contact, N m/rad, > 0.
    pub stiffness: f64,
    /// Mesh damping in contact, N m s/rad, >= 0.
    #[serde(default)]
    pub damping: f64,
    #[serde(default)]
    pub start: LashStart,
}

/// A uniform, lossless distributed shaft. Give either geometry and material (length, then
/// `polar_moment` or `outer_diameter` with `inner_diameter` or `wall`, plus `shear_modulus` and
/// `density`), or the wave constants directly (`impedance` and `delay`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ShaftSpec {
    pub length: Option<f64>,
    pub outer_diameter: Option<f64>,
    pub inner_diameter: Option<f64>,
    pub wall: Option<f64>,
    pub polar_moment: Option<f64>,
    pub shear_modulus: Option<f64>,
    pub density: Option<f64>,
    /// Characteristic impedance xi, N m s/rad.
    pub impedance: Option<f64>,
    /// One-way wave delay tau, s.
    pub delay: Option<f64>,
    /// Identical shafts in parallel (the two axle half-shafts), >= 1.
    #[serde(default = "one")]
    pub count: u32,
}

fn one() -> u32 {
    1
}

/// Shape of the input torque on its node: a trapezoid (a rectangle when both ramps are zero).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// Node the torque acts on (a station's name, or `<gear>_in` / `<gear>_out`).
    pub node: String,
    /// Plateau torque, N m.
    pub torque: f64,
    /// Time from the start of the rise to the start of the fall, s (> 0).
    pub duration: f64,
    #[serde(default)]
    pub start: f64,
    #[serde(default)]
    pub rise_time: f64,
    #[serde(default)]
    pub fall_time: f64,
}

impl InputSpec {
    /// Input torque at time t.
    pub fn torque_at(&self, t: f64) -> f64 {
        let local = t - self.start;
        if local <= 0.0 {
            return 0.0;
        }
        let rise = if self.rise_time > 0.0 {
            (local / self.rise_time).min(1.0)
        } else {
            1.0
        };
        let after_fall_start = local - self.duration;
        let fall = if after_fall_start <= 0.0 {
            1.0
        } else if self.fall_time > 0.0 {
            (1.0 - after_fall_start / self.fall_time).max(0.0)
        } else {
            0.0
        };
        self.torque * rise.min(fall)
    }

    /// Time after which the input is zero for good.
    pub fn end_time(&self) -> f64 {
        self.start + self.duration + self.fall_time
    }
}

/// How the time-domain simulation runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// Simulated window, s.
    #[serde(default = "default_window")]
    pub duration: f64,
    /// Integration step, s; chosen from the model when absent.
    #[serde(default)]
    pub step: Option<f64>,
    /// Interval between rows of the written trace, s; every step when absent.
    #[serde(default)]
    pub output_interval: Option<f64>,
    /// Which time-domain solver runs the simulation.
    #[serde(default)]
    pub solver: Solver,
}

/// The time-domain solvers: the fast one is the default, the reference checks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Trapezoidal companion models with Bergeron travelling-wave shafts (`model::fast`).
    #[default]
    Fast,
    /// Runge-Kutta 4 with exact wave shafts (`model::simulate`), slower, kept to check the fast one.
    Reference,
}

fn default_window() -> f64 {
    0.5
}

impl Default for SimulationSpec {
    fn default() -> Self {
        SimulationSpec {
            duration: default_window(),
            step: None,
            output_interval: None,
            solver: Solver::default(),
        }
    }
}

/// Settings of the objectives computed from a trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectivesSpec {
    /// A first peak ends when |x| has fallen this fraction below its running maximum (default
    /// 0.5: the dip of a lash impact and the clonk ripple ride on the first shuffle swing).
    #[serde(default = "default_peak_drop")]
    pub first_peak_drop: f64,
}

fn default_peak_drop() -> f64 {
    0.5
}

impl Default for ObjectivesSpec {
    fn default() -> Self {
        ObjectivesSpec {
            first_peak_drop: default_peak_drop(),
        }
    }
}

/// Everything the model tables of a document say, typed and range-checked field by field.
#[derive(Debug, Clone, PartialEq)]
pub struct DrivelineSpec {
    pub components: Vec<ComponentSpec>,
    pub input: InputSpec,
    pub simulation: SimulationSpec,
    pub objectives: ObjectivesSpec,
}

impl DrivelineSpec {
    /// Reads the model tables of `doc`; other top-level tables are the caller's business.
    pub fn from_table(doc: &toml::Table) -> Result<Self, ModelError> {
        let components = match doc.get("component") {
            None => {
                return Err(ModelError::Chain(
                    "no [[component]] entries: describe the driveline as a list of components"
                        .into(),
                ))
            }
            Some(toml::Value::Array(items)) => items
                .iter()
                .enumerate()
                .map(|(index, item)| parse_component(index, item))
                .collect::<Result<Vec<_>, _>>()?,
            Some(_) => {
                return Err(ModelError::Shape {
                    place: "`component`".into(),
                    message: "must be an array of tables, written [[component]]".into(),
                })
            }
        };
        let input: InputSpec = match doc.get("input") {
            None => {
                return Err(ModelError::Chain(
                    "no [input] table: name the node the torque acts on, e.g. [input] node = \"flywheel\", torque = 150.0, duration = 0.04".into(),
                ))
            }
            Some(value) => typed(value, "[input]")?,
        };
        let simulation: SimulationSpec = match doc.get("simulation") {
            None => SimulationSpec::default(),
            Some(value) => typed(value, "[simulation]")?,
        };
        let objectives: ObjectivesSpec = match doc.get("objectives") {
            None => ObjectivesSpec::default(),
            Some(value) => typed(value, "[objectives]")?,
        };
        let spec = DrivelineSpec {
            components,
            input,
            simulation,
            objectives,
        };
        spec.check_ranges()?;
        Ok(spec)
    }

    /// Checks every field's range, as reading a document does (the driveline problem sets genes
    /// straight into a parsed specification and checks it again with this).
    pub fn check_ranges(&self) -> Result<(), ModelError> {
        let mut names = std::collections::BTreeSet::new();
        for component in &self.components {
            let place = format!("component '{}'", component.name);
            if component.name.is_empty()
                || !component
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                return Err(ModelError::field(
                    place,
                    "name",
                    format!("{:?}", component.name),
                    "must be a non-empty name of letters, digits and '_'",
                ));
            }
            if MODEL_TABLES.contains(&component.name.as_str())
                || ["problem", "ga", "islands"].contains(&component.name.as_str())
            {
                return Err(ModelError::field(
                    place,
                    "name",
                    format!("{:?}", component.name),
                    "is the name of a table of the file; choose another name",
                ));
            }
            if !names.insert(component.name.clone()) {
                return Err(ModelError::field(
                    place,
                    "name",
                    format!("{:?}", component.name),
                    "is used by another component: names must be unique",
                ));
            }
            check_component(&place, &component.kind)?;
        }
        let input = &self.input;
        positive_or_zero("[input]", "start", input.start)?;
        finite("[input]", "torque", input.torque)?;
        positive("[input]", "duration", input.duration)?;
        positive_or_zero("[input]", "rise_time", input.rise_time)?;
        positive_or_zero("[input]", "fall_time", input.fall_time)?;
        if input.rise_time > input.duration {
            return Err(ModelError::field(
                "[input]",
                "rise_time",
                input.rise_time,
                format!("must not exceed duration ({} s)", input.duration),
            ));
        }
        let sim = &self.simulation;
        positive("[simulation]", "duration", sim.duration)?;
        if let Some(step) = sim.step {
            positive("[simulation]", "step", step)?;
            if step > sim.duration {
                return Err(ModelError::field(
                    "[simulation]",
                    "step",
                    step,
                    format!(
                        "must be shorter than the window duration ({} s)",
                        sim.duration
                    ),
                ));
            }
        }
        if let Some(interval) = sim.output_interval {
            positive("[simulation]", "output_interval", interval)?;
        }
        let drop = self.objectives.first_peak_drop;
        if !(drop > 0.0 && drop < 1.0) {
            return Err(ModelError::field(
                "[objectives]",
                "first_peak_drop",
                drop,
                "must lie strictly between 0 and 1",
            ));
        }
        Ok(())
    }
}

fn parse_component(index: usize, item: &toml::Value) -> Result<ComponentSpec, ModelError> {
    let place = format!("component #{}", index + 1);
    let table = item.as_table().ok_or_else(|| ModelError::Shape {
        place: place.clone(),
        message: "must be a table with `name` and `type`".into(),
    })?;
    let mut rest = table.clone();
    let name = match rest.remove("name") {
        Some(toml::Value::String(name)) => name,
        Some(other) => return Err(ModelError::field(place, "name", other, "must be a string")),
        None => {
            return Err(ModelError::Shape {
                place,
                message: "has no `name`".into(),
            })
        }
    };
    let place = format!("component '{name}'");
    let type_name = match rest.remove("type") {
        Some(toml::Value::String(type_name)) => type_name,
        Some(other) => {
            return Err(ModelError::field(
                place,
                "type",
                other,
                format!("must be one of: {TYPE_NAMES}"),
            ))
        }
        None => {
            return Err(ModelError::Shape {
                place,
                message: format!("has no `type`; give one of: {TYPE_NAMES}"),
            })
        }
    };
    let rest = toml::Value::Table(rest);
    let kind = match type_name.as_str() {
        "inertia" => ComponentKind::Inertia(typed(&rest, &place)?),
        "gear" => ComponentKind::Gear(typed(&rest, &place)?),
        "joint" => ComponentKind::Joint(typed(&rest, &place)?),
        "spring_damper" => ComponentKind::SpringDamper(typed(&rest, &place)?),
        "lash" => ComponentKind::Lash(typed(&rest, &place)?),
        "shaft" => ComponentKind::Shaft(typed(&rest, &place)?),
        "ground" => {
            if let Some((key, _)) = rest.as_table().and_then(|t| t.iter().next()) {
                return Err(ModelError::Shape {
                    place,
                    message: format!(
                        "unknown field `{key}`: a ground takes only `name` and `type`"
                    ),
                });
            }
            ComponentKind::Ground
        }
        other => {
            return Err(ModelError::field(
                place,
                "type",
                format!("{other:?}"),
                format!("must be one of: {TYPE_NAMES}"),
            ))
        }
    };
    Ok(ComponentSpec { name, kind })
}

/// Deserialises one table, turning serde's message into one that names the place and, where the
/// parser can point at it, the field.
fn typed<T: serde::de::DeserializeOwned>(
    value: &toml::Value,
    place: &str,
) -> Result<T, ModelError> {
    let text = match value {
        toml::Value::Table(table) => toml::to_string(table).unwrap_or_default(),
        _ => {
            return Err(ModelError::Shape {
                place: place.to_string(),
                message: format!("must be a table, found {}", value.type_str()),
            })
        }
    };
    toml::from_str(&text).map_err(|e: toml::de::Error| {
        let field = e.span().and_then(|span| {
            let line_start = text[..span.start.min(text.len())]
                .rfind('\n')
                .map_or(0, |i| i + 1);
            let line = text[line_start..].lines().next()?;
            let key = line.split_once('=')?.0.trim();
            (!key.is_empty()).then(|| key.to_string())
        });
        let message = e.message().trim().to_string();
        ModelError::Shape {
            place: place.to_string(),
            message: match field {
                Some(field) if !message.contains(&format!("`{field}`")) => {
                    format!("field `{field}`: {message}")
                }
                _ => message,
            },
        }
    })
}

fn check_component(place: &str, kind: &ComponentKind) -> Result<(), ModelError> {
    match kind {
        ComponentKind::Inertia(s) => {
            positive(place, "inertia", s.inertia)?;
            positive_or_zero(place, "damping", s.damping)?;
        }
        ComponentKind::Gear(s) => {
            positive(place, "ratio", s.ratio)?;
            positive_or_zero(place, "inertia", s.inertia)?;
            positive_or_zero(place, "damping", s.damping)?;
        }
        ComponentKind::Joint(s) => positive_or_zero(place, "damping", s.damping)?,
        ComponentKind::Ground => {}
        ComponentKind::SpringDamper(s) => {
            positive(place, "stiffness", s.stiffness)?;
            positive_or_zero(place, "damping", s.damping)?;
        }
        ComponentKind::Lash(s) => {
            positive_or_zero(place, "gap", s.gap)?;
            positive(place, "stiffness", s.stiffness)?;
            positive_or_zero(place, "damping", s.damping)?;
        }
        ComponentKind::Shaft(s) => check_shaft(place, s)?,
    }
    Ok(())
}

fn check_shaft(place: &str, s: &ShaftSpec) -> Result<(), ModelError> {
    let optional = |field: &str, value: Option<f64>| match value {
        Some(v) => positive(place, field, v),
        None => Ok(()),
    };
    optional("length", s.length)?;
    optional("outer_diameter", s.outer_diameter)?;
    optional("wall", s.wall)?;
    optional("polar_moment", s.polar_moment)?;
    optional("shear_modulus", s.shear_modulus)?;
    optional("density", s.density)?;
    optional("impedance", s.impedance)?;
    optional("delay", s.delay)?;
    if let Some(inner) = s.inner_diameter {
        positive_or_zero(place, "inner_diameter", inner)?;
    }
    if s.count == 0 {
        return Err(ModelError::field(
            place,
            "count",
            0,
            "must be at least 1 (shafts in parallel)",
        ));
    }
    let direct = s.impedance.is_some() || s.delay.is_some();
    let geometric = s.outer_diameter.is_some()
        || s.inner_diameter.is_some()
        || s.wall.is_some()
        || s.polar_moment.is_some()
        || s.shear_modulus.is_some()
        || s.density.is_some();
    if direct {
        if s.impedance.is_none() || s.delay.is_none() {
            return Err(ModelError::Shape {
                place: place.into(),
                message:
                    "give both `impedance` and `delay` when giving the wave constants directly"
                        .into(),
            });
        }
        if geometric {
            return Err(ModelError::Shape {
                place: place.into(),
                message: "give either `impedance` and `delay`, or geometry and material, not both"
                    .into(),
            });
        }
        return Ok(());
    }
    if s.length.is_none() {
        return Err(ModelError::Shape {
            place: place.into(),
            message: "has no `length` (m); or give `impedance` and `delay` directly".into(),
        });
    }
    for (field, value) in [("shear_modulus", s.shear_modulus), ("density", s.density)] {
        if value.is_none() {
            return Err(ModelError::Shape {
                place: place.into(),
                message: format!("has no `{field}` ({})", unit_of(field)),
            });
        }
    }
    match (s.polar_moment, s.outer_diameter) {
        (Some(_), Some(_)) => Err(ModelError::Shape {
            place: place.into(),
            message: "give either `polar_moment` or diameters, not both".into(),
        }),
        (None, None) => Err(ModelError::Shape {
            place: place.into(),
            message: "has no section: give `polar_moment` (m^4) or `outer_diameter` (m) with `inner_diameter` or `wall` for a tube".into(),
        }),
        (Some(_), None) => {
            if s.inner_diameter.is_some() || s.wall.is_some() {
                return Err(ModelError::Shape {
                    place: place.into(),
                    message: "`inner_diameter` and `wall` need `outer_diameter`, not `polar_moment`".into(),
                });
            }
            Ok(())
        }
        (None, Some(outer)) => {
            if s.inner_diameter.is_some() && s.wall.is_some() {
                return Err(ModelError::Shape {
                    place: place.into(),
                    message: "give either `inner_diameter` or `wall`, not both".into(),
                });
            }
            let inner = s.inner_diameter.or(s.wall.map(|w| outer - 2.0 * w));
            if let Some(inner) = inner {
                if inner < 0.0 || inner >= outer {
                    let (field, value) = match s.wall {
                        Some(w) => ("wall", w),
                        None => ("inner_diameter", inner),
                    };
                    return Err(ModelError::field(
                        place,
                        field,
                        value,
                        format!("leaves no tube: the inner diameter must lie in [0, outer_diameter = {outer}) m"),
                    ));
                }
            }
            Ok(())
        }
    }
}

/// The unit of a numeric field of a component, `[input]` or `[simulation]`, by the field's name
/// (the last part of a path such as `clutch.stiffness`); SI throughout. One table for the
/// messages that refuse a value and for whatever shows a value with its unit (the dashboard's
/// best genes); empty for a name that is not such a field.
pub fn unit_of(field: &str) -> &'static str {
    match field {
        "inertia" => "kg m^2",
        "damping" | "impedance" => "N m s/rad",
        "stiffness" => "N m/rad",
        "ratio" => "input speed / output speed",
        "gap" => "rad",
        "length" | "outer_diameter" | "inner_diameter" | "wall" => "m",
        "polar_moment" => "m^4",
        "shear_modulus" => "N/m^2",
        "density" => "kg/m^3",
        "torque" => "N m",
        "delay" | "start" | "duration" | "rise_time" | "fall_time" | "step" | "output_interval" => {
            "s"
        }
        _ => "",
    }
}

pub(crate) fn finite(place: &str, field: &str, value: f64) -> Result<(), ModelError> {
    let unit = unit_of(field);
    if value.is_finite() {
        Ok(())
    } else {
        Err(ModelError::field(
            place,
            field,
            value,
            format!("must be a finite number ({unit})"),
        ))
    }
}

pub(crate) fn positive(place: &str, field: &str, value: f64) -> Result<(), ModelError> {
    let unit = unit_of(field);
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ModelError::field(
            place,
            field,
            value,
            format!("must be positive and finite ({unit})"),
        ))
    }
}

pub(crate) fn positive_or_zero(place: &str, field: &str, value: f64) -> Result<(), ModelError> {
    let unit = unit_of(field);
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::field(
            place,
            field,
            value,
            format!("must be zero or positive and finite ({unit})"),
        ))
    }
}
