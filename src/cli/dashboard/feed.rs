//! The dashboard's side of the bus: it only listens and asks. It subscribes to every coordinator
//! process's status (`dlga/*/status/*`) and liveliness token (`dlga/*/coordinators/*`), asks a
//! process for its history and last status (`dlga/<run>/history/<process>`) when its token
//! appears and whenever its islands lack generations its status has passed, and, outside a
//! coordinator, watches whether the session reaches anyone.
//! It publishes nothing and declares no queryable, so the observer rules of the ACL example
//! (configs/zenoh-acl-coordinator.json5) are all it needs.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::task::JoinHandle;
use zenoh::sample::SampleKind;
use zenoh::Session;

use super::board::{Connection, SharedBoard};
use crate::bus::keys::{run_and_process_of, RunKeys, ALL_COORDINATORS, ALL_PROCESS_STATUS};
use crate::bus::BusError;

/// How long a history query waits for its reply.
const HISTORY_TIMEOUT: Duration = Duration::from_secs(10);
/// Least time between two history queries to one process (one that keeps lacking generations,
/// e.g. a coordinator of another version without the queryable, is not asked on every status).
const HISTORY_RETRY: Duration = Duration::from_secs(5);
/// How often the session's connections are looked at.
const CONNECTION_CHECK: Duration = Duration::from_secs(1);

/// Where the dashboard's session comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// Its own session, connected to these endpoints (or those of its Zenoh config file).
    Remote { endpoints: Vec<String> },
    /// The session of the coordinator it runs in.
    Embedded,
}

/// Starts the tasks that feed `board` from `session`.
pub async fn start(
    session: &Session,
    board: &Arc<SharedBoard>,
    source: &Source,
) -> Result<Vec<JoinHandle<()>>, BusError> {
    let statuses = session
        .declare_subscriber(ALL_PROCESS_STATUS)
        .await
        .map_err(|e| BusError::Zenoh(format!("cannot subscribe to the runs' status: {e}")))?;
    let tokens = session
        .liveliness()
        .declare_subscriber(ALL_COORDINATORS)
        .history(true)
        .await
        .map_err(|e| BusError::Zenoh(format!("cannot follow the coordinators: {e}")))?;
    let histories = Arc::new(Histories {
        session: session.clone(),
        board: board.clone(),
        asked: Mutex::default(),
    });
    let mut tasks = vec![
        tokio::spawn(take_statuses(statuses, histories.clone())),
        tokio::spawn(follow_coordinators(tokens, histories)),
    ];
    match source {
        Source::Remote { endpoints } => tasks.push(tokio::spawn(watch_connection(
            session.clone(),
            board.clone(),
            endpoints.join(", "),
        ))),
        Source::Embedded => board.update(|b| {
            b.set_connection(Connection {
                connected: true,
                detail: "served by the coordinator process".into(),
            })
        }),
    }
    Ok(tasks)
}

/// Asks coordinator processes for their history, at most once per [`HISTORY_RETRY`] each.
struct Histories {
    session: Session,
    board: Arc<SharedBoard>,
    asked: Mutex<HashMap<(String, String), Instant>>,
}

impl Histories {
    /// Asks process `process` of run `run` for its history, unless it was asked just now.
    fn ask(self: &Arc<Self>, run: &str, process: &str) {
        let now = Instant::now();
        {
            let mut asked = self.asked.lock().unwrap_or_else(|p| p.into_inner());
            let id = (run.to_string(), process.to_string());
            if asked
                .get(&id)
                .is_some_and(|last| now.duration_since(*last) < HISTORY_RETRY)
            {
                return;
            }
            // Bounded like the board: the runs it holds, each with a few processes.
            if asked.len() >= 16 * super::board::MAX_RUNS {
                asked.clear();
            }
            asked.insert(id, now);
        }
        let this = self.clone();
        let (run, process) = (run.to_string(), process.to_string());
        tokio::spawn(async move { this.fetch(&run, &process).await });
    }

    /// Asks one coordinator process for its history and takes the reply into the board.
    async fn fetch(&self, run: &str, process: &str) {
        let Ok(key) = RunKeys::new(run).and_then(|k| k.history(process)) else {
            return;
        };
        let replies = match self
            .session
            .get(key.as_str())
            .timeout(HISTORY_TIMEOUT)
            .await
        {
            Ok(replies) => replies,
            Err(e) => {
                tracing::warn!(run = %run, error = %e, "cannot ask for the run's history");
                return;
            }
        };
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    let payload = sample.payload().to_bytes();
                    let key = sample.key_expr().as_str();
                    self.board.update(|b| b.take_history(key, &payload));
                }
                Err(e) => {
                    let text = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                    tracing::debug!(run = %run, error = %text, "no history from a coordinator");
                }
            }
        }
    }
}

async fn take_statuses(
    statuses: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    histories: Arc<Histories>,
) {
    while let Ok(sample) = statuses.recv_async().await {
        let payload = sample.payload().to_bytes();
        let key = sample.key_expr().as_str();
        let wanted = histories.board.update(|b| {
            b.take_status(key, &payload)
                .filter(|(run, process)| b.needs_history(run, process))
        });
        if let Some((run, process)) = wanted {
            histories.ask(&run, &process);
        }
    }
}

/// Follows coordinators' tokens: a new one is asked for its history and last status at once
/// (a run that stands still publishes no status), a vanished one marks its process gone.
async fn follow_coordinators(
    tokens: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    histories: Arc<Histories>,
) {
    while let Ok(sample) = tokens.recv_async().await {
        if let Some((run, process)) = run_and_process_of(sample.key_expr().as_str(), "coordinators")
        {
            let alive = sample.kind() == SampleKind::Put;
            histories
                .board
                .update(|b| b.coordinator(run, process, alive));
            if alive {
                histories.ask(run, process);
            }
        }
    }
}

/// Says on the page, and in the log when it changes, whether the session reaches anyone; Zenoh
/// meanwhile retries the configured endpoints by itself.
async fn watch_connection(session: Session, board: Arc<SharedBoard>, endpoints: String) {
    // Not at once: the session may still be completing its first connection.
    let start = tokio::time::Instant::now() + CONNECTION_CHECK;
    let mut ticker = tokio::time::interval_at(start, CONNECTION_CHECK);
    let mut was: Option<bool> = None;
    loop {
        ticker.tick().await;
        let peers = session.info().peers_zid().await.count();
        let routers = session.info().routers_zid().await.count();
        let connected = peers + routers > 0;
        let detail = if connected {
            format!("connected to the bus through {endpoints}")
        } else {
            format!("cannot reach {endpoints}; retrying (is a coordinator or router listening there? check --connect)")
        };
        if was != Some(connected) {
            if connected {
                tracing::info!(endpoints = %endpoints, "connected to the bus");
            } else {
                tracing::warn!("{detail}");
            }
            was = Some(connected);
        }
        board.update(|b| b.set_connection(Connection { connected, detail }));
    }
}
