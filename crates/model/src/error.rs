//! Errors of the model layer: every one names what was wrong and what is allowed, so that the
//! command-line front ends can print them as they are.

use thiserror::Error;

/// Anything wrong with a driveline description, an override, or a request made of the model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The text is not valid TOML.
    #[error("not valid TOML: {0}")]
    Toml(String),
    /// A numeric or textual field has a value outside what is allowed.
    #[error("{place}, field `{field}` = {value}: {allowed}")]
    Field {
        place: String,
        field: String,
        value: String,
        allowed: String,
    },
    /// A component (or table) cannot be read: unknown keys, missing keys, wrong types.
    #[error("{place}: {message}")]
    Shape { place: String, message: String },
    /// The chain as a whole is not a driveline the solvers can handle.
    #[error("driveline chain: {0}")]
    Chain(String),
    /// A `--set path=value` override cannot be applied.
    #[error("--set {spec}: {message}")]
    Override { spec: String, message: String },
    /// A request to a solver (frequency range, number of points, ...) is out of range.
    #[error("{0}")]
    Request(String),
    /// An objective asked for by name is none of those the chain's trace has.
    #[error("unknown objective '{name}'; available: {}", available.join(", "))]
    UnknownObjective {
        name: String,
        available: Vec<String>,
    },
}

impl ModelError {
    pub(crate) fn field(
        place: impl Into<String>,
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        ModelError::Field {
            place: place.into(),
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}
