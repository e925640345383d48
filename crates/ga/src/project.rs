//! The one loader of project files, used by every command (`driveline`, `coordinator`, the
//! evaluator's spec from the coordinator, `ga-quality`), so that a file is refused or accepted the
//! same way everywhere.
//!
//! One project TOML file holds the model (`[[component]]`, `[input]`, `[simulation]`,
//! `[objectives]`) and the optimisation (`[problem]`, `[ga]`, `[islands]`). This module reads the
//! file, applies `--set` overrides to the whole document, rejects unknown top-level keys, and
//! hands each layer its tables (each layer refuses unknown fields of its own). The paper preset
//! is built in, so commands run without a file.

use std::path::Path;

use crate::problem::{Problem, ProblemError};
use dlga_model::document::{self, Override};
use dlga_model::spec::MODEL_TABLES;
use dlga_model::ModelError;

/// Top-level tables of the optimisation layers.
pub const OPTIMISATION_TABLES: [&str; 3] = ["problem", "ga", "islands"];

/// The paper's driveline and GA settings (`configs/paper.toml`), built into the binaries.
pub const PAPER_PRESET: &str = include_str!("../../../configs/paper.toml");

/// A project document after overrides, with where it came from (for messages).
#[derive(Debug, Clone)]
pub struct Project {
    pub source: String,
    /// The text as read, before overrides (copied beside a run's results).
    pub text: String,
    pub doc: toml::Table,
}

impl Project {
    /// Reads `path` (or the built-in paper preset when `None`) and applies `overrides`.
    pub fn load(path: Option<&Path>, overrides: &[Override]) -> Result<Self, ModelError> {
        let (source, text) = match path {
            Some(path) => (
                path.display().to_string(),
                std::fs::read_to_string(path).map_err(|e| {
                    ModelError::Request(format!(
                        "cannot read the config file {}: {e}",
                        path.display()
                    ))
                })?,
            ),
            None => (
                "the built-in paper preset".to_string(),
                PAPER_PRESET.to_string(),
            ),
        };
        Self::from_text(&source, &text, overrides)
    }

    /// Parses project text, applies overrides and checks the top-level keys.
    pub fn from_text(source: &str, text: &str, overrides: &[Override]) -> Result<Self, ModelError> {
        let mut doc = document::parse(text).map_err(|e| in_source(source, e))?;
        for key in doc.keys() {
            if !MODEL_TABLES.contains(&key.as_str()) && !OPTIMISATION_TABLES.contains(&key.as_str())
            {
                return Err(ModelError::Shape {
                    place: source.to_string(),
                    message: format!(
                        "unknown top-level key `{key}`; allowed: {}, {}",
                        MODEL_TABLES.join(", "),
                        OPTIMISATION_TABLES.join(", ")
                    ),
                });
            }
        }
        document::apply(&mut doc, overrides)?;
        Ok(Project {
            source: source.to_string(),
            text: text.to_string(),
            doc,
        })
    }

    /// The document as TOML text (what travels to evaluators and is copied into results).
    pub fn to_text(&self) -> String {
        toml::to_string(&self.doc).unwrap_or_default()
    }

    /// Builds the problem of `[problem]` (and of the model tables, for the driveline).
    pub fn problem(&self) -> Result<std::sync::Arc<dyn Problem>, ProblemError> {
        crate::problem::build(&self.doc)
    }

    /// The problem an evaluator computes for this document: [`problem`](Self::problem), or for
    /// several objectives the problem [`Flattened`](crate::problem::multi::Flattened).
    pub fn evaluated_problem(&self) -> Result<std::sync::Arc<dyn Problem>, ProblemError> {
        let several = crate::problem::ProblemSpec::from_document(&self.doc)?
            .objective_names()
            .is_some();
        if several {
            let problem = crate::problem::build_multi(&self.doc)?;
            Ok(std::sync::Arc::new(crate::problem::multi::Flattened(
                problem,
            )))
        } else {
            self.problem()
        }
    }

    /// Builds the driveline of the model tables, naming the file in any error.
    pub fn driveline(&self) -> Result<dlga_model::Driveline, ModelError> {
        dlga_model::Driveline::from_table(&self.doc).map_err(|e| in_source(&self.source, e))
    }
}

fn in_source(source: &str, error: ModelError) -> ModelError {
    match error {
        ModelError::Toml(message) => ModelError::Toml(format!("{source}: {message}")),
        ModelError::Chain(message) => ModelError::Chain(format!("{message} (in {source})")),
        other => other,
    }
}
