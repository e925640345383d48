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
            value: readable(value.to_string()),
            allowed: allowed.into(),
        }
    }
}

/// A value's text with a number in it written by [`number`] (f64's Display writes 1e300 as 301
/// digits); any other text as it is.
fn readable(text: String) -> String {
    text.parse::<f64>().map_or(text, number)
}

/// A number as a person reads it in a message: in full where that is short, else in exponent
/// form (1e300 rather than 301 digits).
pub fn number(x: f64) -> String {
    let magnitude = x.abs();
    if x == 0.0 || (1e-4..1e9).contains(&magnitude) || !x.is_finite() {
        x.to_string()
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_far_from_one_are_written_with_an_exponent() {
        let cases = [
            (0.0, "0"),
            (0.5, "0.5"),
            (1e-4, "0.0001"),
            (123456789.0, "123456789"),
            (-2.5e-5, "-2.5e-5"),
            (1e9, "1e9"),
            (-1e300, "-1e300"),
            (f64::INFINITY, "inf"),
        ];
        for (x, written) in cases {
            assert_eq!(number(x), written);
        }
    }

    #[test]
    fn a_field_error_writes_its_number_readably_and_its_text_as_it_is() {
        let huge = ModelError::field("component 'clutch'", "stiffness", -1e300, "positive");
        assert_eq!(
            huge.to_string(),
            "component 'clutch', field `stiffness` = -1e300: positive"
        );
        let text = ModelError::field("[input]", "node", "\"hub\"", "a node's name");
        assert_eq!(
            text.to_string(),
            "[input], field `node` = \"hub\": a node's name"
        );
    }
}
