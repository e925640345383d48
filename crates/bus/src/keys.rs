//! Key expressions of one run, all under `dlga/<run-id>/`.
//!
//! One place builds every key, so that the coordinator and the evaluators cannot drift apart and a
//! run id that would make an invalid or wildcard key is refused before any session is opened.

use std::fmt;

/// The prefix shared by every key of this project.
pub const ROOT: &str = "dlga";

/// Every coordinator's liveliness token of every run: how an evaluator finds the runs it can reach.
pub const ALL_COORDINATORS: &str = "dlga/*/coordinators/*";

/// Every evaluator's liveliness token of every run: how a coordinator notices evaluators of
/// another run connected to it.
pub const ALL_EVALUATORS: &str = "dlga/*/evaluators/*";

/// Every coordinator process's status of every run (`dlga/<run-id>/status/<process>`): what a
/// dashboard subscribes to. The run-level key `dlga/<run-id>/status` carries the same messages
/// for clients that watch one run.
pub const ALL_PROCESS_STATUS: &str = "dlga/*/status/*";

/// The run id of a key under `dlga/<run-id>/<kind>/...`, if the key is of that kind.
pub fn run_of<'a>(key: &'a str, kind: &str) -> Option<&'a str> {
    let mut chunks = key.strip_prefix(ROOT)?.strip_prefix('/')?.splitn(3, '/');
    let run = chunks.next()?;
    (chunks.next()? == kind && check_id("run id", run).is_ok()).then_some(run)
}

/// The run id and process id of a key `dlga/<run-id>/<kind>/<process>`, both valid ids.
pub fn run_and_process_of<'a>(key: &'a str, kind: &str) -> Option<(&'a str, &'a str)> {
    let run = run_of(key, kind)?;
    // `dlga/` + run + `/` + kind + `/`; what follows must be one plain chunk.
    let process = key.get(ROOT.len() + run.len() + kind.len() + 3..)?;
    check_id("coordinator id", process)
        .is_ok()
        .then_some((run, process))
}

/// Why a run id or evaluator id cannot be used as one chunk of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what} {value:?} is not usable in a Zenoh key: use 1 to 64 characters from A-Z a-z 0-9 - _ ."
)]
pub struct BadId {
    pub what: &'static str,
    pub value: String,
}

/// Checks that `value` is one plain key chunk (no `/`, no wildcard or verbatim characters).
pub fn check_id(what: &'static str, value: &str) -> Result<(), BadId> {
    let ok = !value.is_empty()
        && value.len() <= 64
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(BadId {
            what,
            value: value.to_string(),
        })
    }
}

/// The keys of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    run_id: String,
}

impl RunKeys {
    pub fn new(run_id: &str) -> Result<Self, BadId> {
        check_id("run id", run_id)?;
        Ok(Self {
            run_id: run_id.to_string(),
        })
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The coordinator's queryable that hands out leases of work (evaluators pull).
    pub fn work(&self) -> String {
        format!("{ROOT}/{}/work", self.run_id)
    }

    /// Where evaluators publish fitness values; the coordinator subscribes.
    pub fn results(&self) -> String {
        format!("{ROOT}/{}/results", self.run_id)
    }

    /// The coordinator's queryable that serves the problem spec (the project TOML text).
    pub fn spec(&self) -> String {
        format!("{ROOT}/{}/spec", self.run_id)
    }

    /// JSON status, published by the coordinator every batch.
    pub fn status(&self) -> String {
        format!("{ROOT}/{}/status", self.run_id)
    }

    /// The status of one coordinator process of the run (the same JSON as [`Self::status`]; a
    /// run split over processes has one such key per process, so that a dashboard sees them all).
    pub fn process_status(&self, process_id: &str) -> Result<String, BadId> {
        check_id("coordinator id", process_id)?;
        Ok(format!("{ROOT}/{}/status/{process_id}", self.run_id))
    }

    /// The coordinator process's queryable that answers with its islands' history so far.
    pub fn history(&self, process_id: &str) -> Result<String, BadId> {
        check_id("coordinator id", process_id)?;
        Ok(format!("{ROOT}/{}/history/{process_id}", self.run_id))
    }

    /// The evaluator process's queryable that says which host it runs on (a JSON
    /// [`EvaluatorInfo`]); the coordinator asks it when the evaluator's token appears.
    ///
    /// [`EvaluatorInfo`]: crate::status::EvaluatorInfo
    pub fn evaluator_info(&self, evaluator_id: &str) -> Result<String, BadId> {
        check_id("evaluator id", evaluator_id)?;
        Ok(format!(
            "{ROOT}/{}/evaluators/{evaluator_id}/info",
            self.run_id
        ))
    }

    /// The evaluator id of an info key of this run.
    pub fn evaluator_of_info<'a>(&self, key: &'a str) -> Option<&'a str> {
        self.evaluator_of(key.strip_suffix("/info")?)
    }

    /// The emigrants one island sends at the migration at the end of `generation` (published by
    /// the coordinator process hosting it, and served by its queryable for late joiners).
    pub fn migrants(&self, generation: u64, island: u32) -> String {
        format!("{ROOT}/{}/migrants/{generation}/{island}", self.run_id)
    }

    /// Every migrant message of the run (subscriber and queryable of each coordinator process).
    pub fn all_migrants(&self) -> String {
        format!("{ROOT}/{}/migrants/**", self.run_id)
    }

    /// (generation, island) of a migrants key of this run.
    pub fn migrants_of(&self, key: &str) -> Option<(u64, u32)> {
        let prefix = format!("{ROOT}/{}/migrants/", self.run_id);
        let (generation, island) = key.strip_prefix(prefix.as_str())?.split_once('/')?;
        Some((generation.parse().ok()?, island.parse().ok()?))
    }

    /// The liveliness token of one evaluator.
    pub fn evaluator(&self, evaluator_id: &str) -> Result<String, BadId> {
        check_id("evaluator id", evaluator_id)?;
        Ok(format!("{ROOT}/{}/evaluators/{evaluator_id}", self.run_id))
    }

    /// The liveliness token a coordinator process declares while it serves the run.
    pub fn coordinator(&self, process_id: &str) -> Result<String, BadId> {
        check_id("coordinator id", process_id)?;
        Ok(format!("{ROOT}/{}/coordinators/{process_id}", self.run_id))
    }

    /// Every coordinator process's liveliness token of this run.
    pub fn all_coordinators(&self) -> String {
        format!("{ROOT}/{}/coordinators/*", self.run_id)
    }

    /// Every evaluator's liveliness token of this run.
    pub fn evaluators(&self) -> String {
        format!("{ROOT}/{}/evaluators/*", self.run_id)
    }

    /// The evaluator id at the end of a liveliness key, if the key is one of this run's.
    pub fn evaluator_of<'a>(&self, key: &'a str) -> Option<&'a str> {
        let prefix = format!("{ROOT}/{}/evaluators/", self.run_id);
        key.strip_prefix(prefix.as_str())
            .filter(|id| check_id("evaluator id", id).is_ok())
    }
}

impl fmt::Display for RunKeys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{ROOT}/{}", self.run_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_run() {
        let k = RunKeys::new("r1").unwrap();
        assert_eq!(k.work(), "dlga/r1/work");
        assert_eq!(k.evaluator("e-1").unwrap(), "dlga/r1/evaluators/e-1");
        assert_eq!(k.evaluator_of("dlga/r1/evaluators/e-1"), Some("e-1"));
        assert_eq!(k.evaluator_of("dlga/r2/evaluators/e-1"), None);
        assert_eq!(k.migrants(9, 2), "dlga/r1/migrants/9/2");
        assert_eq!(k.migrants_of("dlga/r1/migrants/9/2"), Some((9, 2)));
        assert_eq!(k.migrants_of("dlga/r1/migrants/9/x"), None);
        assert_eq!(k.migrants_of("dlga/r2/migrants/9/2"), None);
        assert_eq!(k.coordinator("z1").unwrap(), "dlga/r1/coordinators/z1");
        assert_eq!(
            run_of("dlga/r1/coordinators/z1", "coordinators"),
            Some("r1")
        );
        assert_eq!(run_of("dlga/r1/evaluators/e-1", "evaluators"), Some("r1"));
        assert_eq!(run_of("dlga/r1/evaluators/e-1", "coordinators"), None);
        assert_eq!(run_of("other/r1/evaluators/e-1", "evaluators"), None);
        assert_eq!(k.process_status("z1").unwrap(), "dlga/r1/status/z1");
        assert_eq!(k.history("z1").unwrap(), "dlga/r1/history/z1");
        assert_eq!(
            run_and_process_of("dlga/r1/status/z1", "status"),
            Some(("r1", "z1"))
        );
        assert_eq!(run_and_process_of("dlga/r1/status", "status"), None);
        assert_eq!(run_and_process_of("dlga/r1/status/z1/x", "status"), None);
        assert_eq!(run_and_process_of("dlga/r1/status/<b>", "status"), None);
        assert_eq!(
            k.evaluator_info("e-1").unwrap(),
            "dlga/r1/evaluators/e-1/info"
        );
        assert_eq!(
            k.evaluator_of_info("dlga/r1/evaluators/e-1/info"),
            Some("e-1")
        );
        assert_eq!(k.evaluator_of_info("dlga/r1/evaluators/e-1"), None);
    }

    #[test]
    fn wildcards_and_slashes_are_refused() {
        for bad in ["", "a/b", "*", "a**", "$x", "a?b", "a#b"] {
            assert!(RunKeys::new(bad).is_err(), "{bad:?}");
        }
    }
}
