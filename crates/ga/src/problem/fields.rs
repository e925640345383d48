//! Typed reading of one TOML table (`[problem]`, `[ga]`, `[islands]`) with errors that name the
//! table, the field, the value found and what is allowed, so that a user can fix the file at once.
//! Shared by [`crate::problem::config`] and the GA's [`crate::config`].

use std::collections::BTreeSet;

use dlga_model::error::number;

/// A value in a configuration table that is missing, of the wrong type or out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("[{table}] field `{field}` = {value}: {allowed}")]
pub struct FieldError {
    /// The table, as written in the file (`ga`, `islands`, `problem.variable`).
    pub table: String,
    pub field: String,
    /// The value found, as TOML text, or `(missing)`.
    pub value: String,
    /// What is allowed, written as advice.
    pub allowed: String,
}

impl FieldError {
    /// The same error with more advice after what is allowed.
    pub fn hint(mut self, more: impl std::fmt::Display) -> FieldError {
        self.allowed = format!("{} {more}", self.allowed);
        self
    }
}

/// One table being read. Every field read is remembered so that [`Fields::finish`] can reject
/// misspelt keys (a silently ignored `mutaton_rate` would be worse than an error).
pub struct Fields<'a> {
    table_name: String,
    table: &'a toml::Table,
    seen: BTreeSet<String>,
}

impl<'a> Fields<'a> {
    pub fn new(table_name: impl Into<String>, table: &'a toml::Table) -> Self {
        Fields {
            table_name: table_name.into(),
            table,
            seen: BTreeSet::new(),
        }
    }

    /// An error about `field` with the value currently in the table.
    pub fn error(&self, field: &str, allowed: impl Into<String>) -> FieldError {
        FieldError {
            table: self.table_name.clone(),
            field: field.to_string(),
            value: match self.table.get(field) {
                None => "(missing)".to_string(),
                Some(toml::Value::Float(x)) => number(*x),
                Some(v) => v.to_string(),
            },
            allowed: allowed.into(),
        }
    }

    /// The raw value, marking the field as known.
    pub fn raw(&mut self, field: &str) -> Option<&'a toml::Value> {
        self.seen.insert(field.to_string());
        self.table.get(field)
    }

    /// A number (integers are accepted) in `[min, max]`; `None` when absent.
    pub fn opt_f64(&mut self, field: &str, min: f64, max: f64) -> Result<Option<f64>, FieldError> {
        let Some(value) = self.raw(field) else {
            return Ok(None);
        };
        let allowed = || format!("a number from {} to {}", number(min), number(max));
        let x = value
            .as_float()
            .or_else(|| value.as_integer().map(|i| i as f64))
            .ok_or_else(|| self.error(field, allowed()))?;
        if !(min..=max).contains(&x) {
            return Err(self.error(field, allowed()));
        }
        Ok(Some(x))
    }

    /// A number in `[min, max]`, `default` when absent.
    pub fn f64_or(
        &mut self,
        field: &str,
        default: f64,
        min: f64,
        max: f64,
    ) -> Result<f64, FieldError> {
        Ok(self.opt_f64(field, min, max)?.unwrap_or(default))
    }

    /// A number strictly greater than `min` and at most `max`; `None` when absent.
    pub fn opt_f64_above(
        &mut self,
        field: &str,
        min: f64,
        max: f64,
    ) -> Result<Option<f64>, FieldError> {
        let x = self.opt_f64(field, min, max)?;
        if x == Some(min) {
            return Err(self.error(
                field,
                format!("a number above {}, at most {}", number(min), number(max)),
            ));
        }
        Ok(x)
    }

    /// A whole number in `[min, max]`; `None` when absent.
    pub fn opt_u64(&mut self, field: &str, min: u64, max: u64) -> Result<Option<u64>, FieldError> {
        let Some(value) = self.raw(field) else {
            return Ok(None);
        };
        let allowed = || format!("a whole number from {min} to {max}");
        let i = value
            .as_integer()
            .ok_or_else(|| self.error(field, allowed()))?;
        match u64::try_from(i) {
            Ok(u) if (min..=max).contains(&u) => Ok(Some(u)),
            _ => Err(self.error(field, allowed())),
        }
    }

    /// A whole number in `[min, max]`, `default` when absent.
    pub fn u64_or(
        &mut self,
        field: &str,
        default: u64,
        min: u64,
        max: u64,
    ) -> Result<u64, FieldError> {
        Ok(self.opt_u64(field, min, max)?.unwrap_or(default))
    }

    /// A whole number in `[min, max]` as `usize`, `default` when absent.
    pub fn usize_or(
        &mut self,
        field: &str,
        default: usize,
        min: usize,
        max: usize,
    ) -> Result<usize, FieldError> {
        // usize -> u64 is lossless on every supported target; the bound keeps it in range back.
        Ok(self
            .opt_u64(field, min as u64, max as u64)?
            .map_or(default, |u| u as usize))
    }

    /// A boolean, `default` when absent.
    pub fn bool_or(&mut self, field: &str, default: bool) -> Result<bool, FieldError> {
        match self.raw(field) {
            None => Ok(default),
            Some(v) => v
                .as_bool()
                .ok_or_else(|| self.error(field, "true or false")),
        }
    }

    /// A string; `None` when absent.
    pub fn opt_str(&mut self, field: &str) -> Result<Option<&'a str>, FieldError> {
        match self.raw(field) {
            None => Ok(None),
            Some(v) => v
                .as_str()
                .map(Some)
                .ok_or_else(|| self.error(field, "a quoted string")),
        }
    }

    /// One of `choices`, `default` when absent.
    pub fn choice_or(
        &mut self,
        field: &str,
        default: &'a str,
        choices: &[&str],
    ) -> Result<&'a str, FieldError> {
        let s = self.opt_str(field)?.unwrap_or(default);
        if choices.contains(&s) {
            Ok(s)
        } else {
            Err(self.error(field, format!("one of {}", quoted(choices))))
        }
    }

    /// Rejects keys that were never read: they are misspellings or belong elsewhere.
    pub fn finish(self) -> Result<(), FieldError> {
        match self.table.keys().find(|k| !self.seen.contains(*k)) {
            None => Ok(()),
            Some(unknown) => Err(FieldError {
                table: self.table_name.clone(),
                field: unknown.clone(),
                value: self.table[unknown].to_string(),
                allowed: format!(
                    "unknown field; the fields of [{}] are {}",
                    self.table_name,
                    self.seen
                        .iter()
                        .map(|s| format!("`{s}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        }
    }
}

/// `"a", "b" or "c"`, for messages.
pub fn quoted(choices: &[&str]) -> String {
    let q: Vec<String> = choices.iter().map(|c| format!("\"{c}\"")).collect();
    match q.split_last() {
        None => String::new(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// The sub-table `name` of `doc`, an empty table when absent, an error when it is not a table.
pub fn table<'a>(
    doc: &'a toml::Table,
    name: &str,
    empty: &'a toml::Table,
) -> Result<&'a toml::Table, FieldError> {
    match doc.get(name) {
        None => Ok(empty),
        Some(toml::Value::Table(t)) => Ok(t),
        Some(other) => Err(FieldError {
            table: name.to_string(),
            field: "(the table itself)".to_string(),
            value: other.to_string(),
            allowed: format!("write it as a table: [{name}] followed by its fields"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_huge_bound_is_named_in_a_few_characters() {
        let table: toml::Table = toml::from_str("upper = 1e308").unwrap();
        let mut f = Fields::new("problem.variable #1", &table);
        let message = f.opt_f64("upper", -1e300, 1e300).unwrap_err().to_string();
        assert_eq!(
            message,
            "[problem.variable #1] field `upper` = 1e308: a number from -1e300 to 1e300"
        );
    }
}
