//! # dlga-bus: the Zenoh bus between the coordinator and its evaluators
//!
//! Submodules (inner to outer):
//! - [`keys`]: every key expression of a run, under `dlga/<run-id>/`.
//! - [`wire`]: versioned, size-limited bincode messages and the spec content hash.
//! - [`dispatcher`]: the coordinator's lease state machine (no sockets, no clock; tested in memory).
//! - [`discovery`]: the runs a session can reach (coordinators' liveliness tokens).
//! - [`session`]: opening a Zenoh session from endpoints and an optional Zenoh config file;
//!   `certificate`: when this process's own TLS certificate expires (refused before, said when).
//! - [`evaluator`]: the evaluator node: pull work, evaluate on K threads, publish fitness;
//!   `holding`: which of its results wait for its next work request or its last item, `pace`:
//!   when it asks for more work (both no I/O, no clock).
//! - [`coordinator`]: [`ZenohEvaluator`], the GA's `BatchEvaluator` over the bus; `local`: its own
//!   evaluator threads, restarted if they stop.
//! - [`migrants`]: [`MigrantBus`], migrants between coordinator processes that split a run's
//!   islands (`--host-islands`), synchronous (reproducible) or asynchronous.
//! - [`status`]: the status JSON, typed for its writer and its readers; [`roster`]: the
//!   coordinator's per-evaluator figures in it; [`history`]: the queryable that answers with a
//!   process's history so far (what a dashboard shows).
//!
//! Pattern (docs/design.md, the bus protocol): evaluators *pull* work by querying the coordinator's
//! work queryable (`ConsolidationMode::None`, all targets), so each item goes to one evaluator
//! and a fast one gets more; they publish results with `CongestionControl::Block`; their
//! liveliness tokens tell the coordinator when one is gone.

mod certificate;
pub mod coordinator;
pub mod discovery;
pub mod dispatcher;
pub mod evaluator;
pub mod history;
mod holding;
pub mod keys;
mod local;
pub mod migrants;
mod pace;
pub mod roster;
pub mod session;
pub mod status;
pub mod wire;

pub use coordinator::{BusMonitor, CoordinatorOptions, ZenohEvaluator};
pub use evaluator::{BuildError, EvaluatorNode, EvaluatorOptions, ProblemBuilder};
pub use migrants::{MigrantBus, MigrationMode};
pub use session::SessionOptions;

/// What can go wrong on the bus, worded for the user who has to fix it.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error(transparent)]
    BadId(#[from] keys::BadId),
    #[error(transparent)]
    Wire(#[from] wire::WireError),
    #[error("{0}")]
    Zenoh(String),
    #[error("{0}")]
    Config(String),
}
