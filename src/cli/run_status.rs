//! What the `coordinator` command tells the bus about its run, for dashboards and any other
//! client: the GA's part of the status after every generation, and at the end how the run
//! ended ([`StatusTracker`]), and the queryable that answers with the history so far
//! ([`HistoryServer`]).

use std::sync::{Arc, Mutex};

use anyhow::Result;

use crate::bus::history::HistoryServer;
use crate::bus::status::StatusTracker;
use crate::bus::{BusMonitor, ZenohEvaluator};
use crate::ga::{GenerationRecord, StopReason};
use crate::problem::{ProblemSpec, Variable};

/// The run's reports; clones share them (one goes to the generation loop's thread).
#[derive(Clone)]
pub struct RunReport {
    tracker: Arc<Mutex<StatusTracker>>,
    history: Arc<HistoryServer>,
    monitor: BusMonitor,
}

/// What the run is, for its status.
pub struct RunShape<'a> {
    pub doc: &'a toml::Table,
    pub variables: &'a [Variable],
    pub generations: u64,
    pub hosted: &'a [u32],
    pub island_count: usize,
    /// The generations already done (a resumed run's).
    pub history: &'a [GenerationRecord],
}

impl RunReport {
    /// Declares the history queryable and publishes a first status (the run, before its first
    /// generation), so that a dashboard lists the run at once.
    pub async fn start(
        session: &zenoh::Session,
        run_id: &str,
        shape: RunShape<'_>,
        monitor: BusMonitor,
    ) -> Result<Self> {
        let variables = shape
            .variables
            .iter()
            .map(|v| {
                let field = v.name.rsplit('.').next().unwrap_or(&v.name);
                (
                    v.name.clone(),
                    crate::model::spec::unit_of(field).to_string(),
                )
            })
            .collect();
        let tracker = StatusTracker::new(
            &problem_label(shape.doc),
            variables,
            shape.generations,
            shape.hosted,
            u32::try_from(shape.island_count).unwrap_or(u32::MAX),
        );
        let history = HistoryServer::start(session, run_id, shape.history).await?;
        let report = Self {
            tracker: Arc::new(Mutex::new(tracker)),
            history: Arc::new(history),
            monitor,
        };
        report.publish();
        Ok(report)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, StatusTracker> {
        self.tracker.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn ga_json(&self) -> serde_json::Value {
        serde_json::to_value(self.lock().status()).unwrap_or_default()
    }

    fn publish(&self) {
        self.monitor.publish_status(self.ga_json());
        self.history.set_status(&self.monitor.status_json());
    }

    /// After a generation.
    pub fn generation(&self, record: &GenerationRecord) {
        self.history.record(record);
        self.lock().generation(record);
        self.publish();
    }

    /// The run is replayed from generation `generation` (see [`HistoryServer::rewind`]).
    pub fn replayed_from(&self, generation: u64) {
        self.history.rewind(generation);
    }

    /// The run failed (its last status; the process exits right after, so it may be lost).
    pub fn failed(&self, error: &str) {
        self.lock().failed(error);
        self.publish();
    }

    /// The run ended for `reason`: the last status, sent before the session closes.
    pub async fn finished(&self, reason: StopReason, evaluator: &ZenohEvaluator) -> Result<()> {
        self.lock().finished(reason);
        evaluator.publish_last_status(self.ga_json()).await?;
        self.history.set_status(&self.monitor.status_json());
        Ok(())
    }
}

/// The problem in words: `rastrigin (6 variables)`, `driveline: gearbox_out_speed_first_peak`.
pub(super) fn problem_label(doc: &toml::Table) -> String {
    match ProblemSpec::from_document(doc) {
        Ok(ProblemSpec::Standard {
            function,
            dimension,
        }) => format!("{} ({dimension} variables)", function.name()),
        // Not "driveline: ...": the dashboard simulates a driveline run's designs.
        Ok(ProblemSpec::MultiStandard { function, .. }) => {
            format!("{} ({} variables)", function.name(), function.dimension())
        }
        Ok(spec) => format!("driveline: {}", spec.objective_label()),
        Err(_) => String::new(),
    }
}
