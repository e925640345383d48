//! Migrants between coordinator processes that share one run (`coordinator --host-islands`):
//! [`MigrantBus`] is the GA's [`MigrantExchange`] over Zenoh.
//!
//! At a migration each process publishes the emigrants of its hosted islands on
//! `dlga/<run>/migrants/<generation>/<island>` ([`MigrantBatch`], with `CongestionControl::Block`)
//! and keeps every message it published, served by a queryable on `dlga/<run>/migrants/**`, so a
//! process that subscribes late (started later, or resumed) still gets them by asking.
//!
//! Synchronous (the default): the exchange returns only once it holds, for that generation, the
//! emigrants of every island that sends to a hosted island; while some are missing it asks the
//! queryables for them again every [`QUERY_RETRY`]. So every hosted island takes in exactly the
//! immigrants it takes in a one-process run, and the run is reproducible. Asynchronous: it takes
//! whatever has arrived (the newest batch of each source not yet used), never waits, and the result
//! depends on timing.
//!
//! A batch of another spec is an error that stops the run: the processes optimise different
//! documents, and no result of theirs would mean anything.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Session;

use super::keys::RunKeys;
use super::wire::{self, Migrant, MigrantBatch, SpecReply};
use super::BusError;
use dlga_ga::island::Member;
use dlga_ga::migration::{Emigrants, ExchangeError, MigrantExchange};

/// How often a waiting process asks the other processes' queryables for missing emigrants.
pub const QUERY_RETRY: Duration = Duration::from_millis(500);

/// How a process waits for the emigrants of islands hosted elsewhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MigrationMode {
    /// Wait for every needed island's emigrants of the same generation: reproducible.
    Synchronous,
    /// Take what has arrived and go on: faster, not reproducible.
    Asynchronous,
}

#[derive(Default)]
struct Inbox {
    /// Received emigrants by (generation, source island).
    received: BTreeMap<(u64, u32), Emigrants>,
    rejected: u64,
    /// A batch of another spec arrived: the run cannot go on.
    fatal: Option<String>,
}

struct Shared {
    inbox: Mutex<Inbox>,
    arrived: Condvar,
    /// Every batch this process published, by key, for the queryable.
    published: Mutex<HashMap<String, Vec<u8>>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The migrant exchange over Zenoh; build it inside a multi-thread tokio runtime and call
/// `exchange` from a blocking thread (it blocks while it waits).
pub struct MigrantBus {
    session: Session,
    keys: RunKeys,
    spec_hash: u64,
    mode: MigrationMode,
    /// How long a synchronous exchange waits for missing emigrants before it fails (none: for
    /// ever, saying so every 30 s).
    timeout: Option<Duration>,
    shared: Arc<Shared>,
    runtime: tokio::runtime::Handle,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl MigrantBus {
    /// Declares the migrants subscriber and queryable of run `run_id` on `session`.
    pub async fn start(
        session: Session,
        run_id: &str,
        spec_hash: u64,
        mode: MigrationMode,
    ) -> Result<Self, BusError> {
        let keys = RunKeys::new(run_id)?;
        let shared = Arc::new(Shared {
            inbox: Mutex::new(Inbox::default()),
            arrived: Condvar::new(),
            published: Mutex::new(HashMap::new()),
        });
        let zerr = |what: &str, e: zenoh::Error| {
            BusError::Zenoh(format!("cannot declare the {what}: {e}"))
        };
        let mut tasks = Vec::new();

        let subscriber = session
            .declare_subscriber(keys.all_migrants())
            .await
            .map_err(|e| zerr("migrants subscriber", e))?;
        tasks.push(tokio::spawn({
            let shared = shared.clone();
            let keys = keys.clone();
            async move {
                while let Ok(sample) = subscriber.recv_async().await {
                    receive(
                        &shared,
                        &keys,
                        spec_hash,
                        sample.key_expr().as_str(),
                        &sample.payload().to_bytes(),
                    );
                }
            }
        }));

        let queryable = session
            .declare_queryable(keys.all_migrants())
            .await
            .map_err(|e| zerr("migrants queryable", e))?;
        tasks.push(tokio::spawn({
            let shared = shared.clone();
            async move {
                while let Ok(query) = queryable.recv_async().await {
                    let wanted = query.key_expr().clone();
                    let matching: Vec<(String, Vec<u8>)> = lock(&shared.published)
                        .iter()
                        .filter(|(key, _)| {
                            KeyExpr::try_from(key.as_str()).is_ok_and(|k| k.intersects(&wanted))
                        })
                        .map(|(k, v)| (k.clone(), v.clone()))
                        .collect();
                    for (key, bytes) in matching {
                        if let Err(e) = query.reply(key.as_str(), bytes).await {
                            tracing::debug!(error = %e, "migrants reply not delivered");
                        }
                    }
                }
            }
        }));

        Ok(Self {
            session,
            keys,
            spec_hash,
            mode,
            timeout: None,
            shared,
            runtime: tokio::runtime::Handle::current(),
            tasks,
        })
    }

    /// A synchronous exchange that has waited `timeout` for emigrants fails, naming the islands
    /// it waited for (`None`: it waits for ever).
    pub fn give_up_after(mut self, timeout: Option<Duration>) -> Self {
        self.timeout = timeout;
        self
    }

    /// Migrant messages refused (malformed, another run, a key that does not match its content).
    pub fn rejected(&self) -> u64 {
        lock(&self.shared.inbox).rejected
    }

    fn publish(&self, outgoing: &[Emigrants]) -> Result<(), ExchangeError> {
        for e in outgoing {
            let batch = MigrantBatch {
                header: wire::Header::new(self.keys.run_id()),
                spec_hash: self.spec_hash,
                generation: e.generation,
                island: e.island,
                migrants: e
                    .members
                    .iter()
                    .enumerate()
                    .map(|(k, (index, m))| Migrant {
                        index: *index as u32,
                        genes: m.genes.clone(),
                        bits: m.bits.clone(),
                        fitness: m.fitness,
                        further: e.further.get(k).cloned().unwrap_or_default(),
                    })
                    .collect(),
            };
            let bytes = wire::encode(&batch).map_err(|e| ExchangeError(e.to_string()))?;
            let key = self.keys.migrants(e.generation, e.island);
            // Kept before it is sent, so that a process asking right now already gets it.
            lock(&self.shared.published).insert(key.clone(), bytes.clone());
            let session = self.session.clone();
            self.runtime
                .block_on(async move {
                    session
                        .put(key.as_str(), bytes)
                        .congestion_control(CongestionControl::Block)
                        .await
                })
                .map_err(|e| ExchangeError(format!("cannot publish migrants: {e}")))?;
        }
        Ok(())
    }

    /// Asks every queryable of the run for the emigrants of `missing` sources at `generation`.
    fn ask(&self, generation: u64, missing: &[u32]) {
        for &island in missing {
            let key = self.keys.migrants(generation, island);
            let session = self.session.clone();
            let replies: Vec<(String, Vec<u8>)> = self.runtime.block_on(async move {
                let Ok(replies) = session
                    .get(key.as_str())
                    .consolidation(ConsolidationMode::None)
                    .target(QueryTarget::All)
                    .timeout(Duration::from_secs(5))
                    .await
                else {
                    return Vec::new();
                };
                let mut out = Vec::new();
                while let Ok(reply) = replies.recv_async().await {
                    if let Ok(sample) = reply.result() {
                        out.push((
                            sample.key_expr().as_str().to_string(),
                            sample.payload().to_bytes().into_owned(),
                        ));
                    }
                }
                out
            });
            for (key, bytes) in replies {
                receive(&self.shared, &self.keys, self.spec_hash, &key, &bytes);
            }
        }
    }

    /// Stops the subscriber and the queryable.
    pub fn close(self) {
        drop(self);
    }
}

impl Drop for MigrantBus {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Checks and files one migrant message (from the subscriber or a query reply).
fn receive(shared: &Shared, keys: &RunKeys, spec_hash: u64, key: &str, bytes: &[u8]) {
    let mut inbox = lock(&shared.inbox);
    let batch = match wire::decode::<MigrantBatch>(bytes) {
        Ok(b) => b,
        Err(e) => {
            inbox.rejected += 1;
            tracing::warn!(error = %e, key, "migrants refused");
            return;
        }
    };
    match batch.check(keys.run_id(), spec_hash) {
        Ok(()) => {}
        Err(wire::WireError::WrongSpec { found, expected }) => {
            inbox.fatal.get_or_insert(format!(
                "the coordinator hosting island {} runs another config (spec hash {found:016x}, this one {expected:016x}): start every --host-islands process of run {} with the same --config, --seed, --generations, --islands and --set overrides",
                batch.island,
                keys.run_id()
            ));
            shared.arrived.notify_all();
            return;
        }
        Err(e) => {
            inbox.rejected += 1;
            tracing::warn!(error = %e, key, "migrants refused");
            return;
        }
    }
    if keys.migrants_of(key) != Some((batch.generation, batch.island)) {
        inbox.rejected += 1;
        tracing::warn!(
            key,
            "migrants refused: the key does not name their island and generation"
        );
        return;
    }
    // One objective: no further values (the GA checks that a run of several has them all).
    let further = if batch.migrants.iter().all(|m| m.further.is_empty()) {
        Vec::new()
    } else {
        batch.migrants.iter().map(|m| m.further.clone()).collect()
    };
    let emigrants = Emigrants {
        island: batch.island,
        generation: batch.generation,
        members: batch
            .migrants
            .into_iter()
            .map(|m| {
                (
                    m.index as usize,
                    Member {
                        genes: m.genes,
                        bits: m.bits,
                        fitness: m.fitness,
                    },
                )
            })
            .collect(),
        further,
    };
    // The first copy wins: a batch is never changed once published, so later copies (the
    // subscriber's and a query's) are the same.
    inbox
        .received
        .entry((emigrants.generation, emigrants.island))
        .or_insert(emigrants);
    shared.arrived.notify_all();
}

impl MigrantExchange for MigrantBus {
    fn exchange(
        &mut self,
        generation: u64,
        outgoing: &[Emigrants],
        needed: &[u32],
    ) -> Result<Vec<Emigrants>, ExchangeError> {
        self.publish(outgoing)?;
        if self.mode == MigrationMode::Asynchronous {
            let mut inbox = lock(&self.shared.inbox);
            if let Some(fatal) = &inbox.fatal {
                return Err(ExchangeError(fatal.clone()));
            }
            let mut out = Vec::new();
            for &source in needed {
                let newest = inbox
                    .received
                    .range((0, source)..=(generation, source))
                    .rev()
                    .find(|((_, s), _)| *s == source)
                    .map(|(k, _)| *k);
                if let Some(k) = newest {
                    out.extend(inbox.received.get(&k).cloned());
                    // Used once: older or equal batches of this source are dropped.
                    inbox.received.retain(|(g, s), _| *s != source || *g > k.0);
                }
            }
            return Ok(out);
        }

        let started = Instant::now();
        let mut last_note = Instant::now();
        let mut asked: Option<Instant> = None;
        loop {
            let missing: Vec<u32> = {
                let inbox = lock(&self.shared.inbox);
                if let Some(fatal) = &inbox.fatal {
                    return Err(ExchangeError(fatal.clone()));
                }
                needed
                    .iter()
                    .copied()
                    .filter(|s| !inbox.received.contains_key(&(generation, *s)))
                    .collect()
            };
            if missing.is_empty() {
                break;
            }
            if let Some(timeout) = self.timeout.filter(|t| started.elapsed() >= *t) {
                return Err(ExchangeError(format!(
                    "waited {:.0} s (--migration-timeout) for the emigrants of island{} {} of generation {generation}, hosted by another coordinator process of run {}: start the process hosting them with the same --run-id, config and overrides (or give up waiting later with a larger --migration-timeout)",
                    timeout.as_secs_f64(),
                    if missing.len() == 1 { "" } else { "s" },
                    missing
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(", "),
                    self.keys.run_id()
                )));
            }
            if asked.is_none_or(|t| t.elapsed() >= QUERY_RETRY) {
                // A process that started or subscribed after the batch was published sees it
                // only by asking for it.
                self.ask(generation, &missing);
                asked = Some(Instant::now());
                continue;
            }
            if last_note.elapsed() >= Duration::from_secs(30) {
                last_note = Instant::now();
                tracing::warn!(
                    generation,
                    ?missing,
                    waited_s = started.elapsed().as_secs(),
                    "waiting for the emigrants of islands hosted elsewhere: start the coordinator hosting them with --run-id {} and the same config",
                    self.keys.run_id()
                );
            }
            let inbox = lock(&self.shared.inbox);
            let _ = self
                .shared
                .arrived
                .wait_timeout(inbox, QUERY_RETRY)
                .unwrap_or_else(|p| p.into_inner());
        }
        let mut inbox = lock(&self.shared.inbox);
        let out = needed
            .iter()
            .filter_map(|s| inbox.received.get(&(generation, *s)).cloned())
            .collect();
        // Earlier generations are never needed again.
        inbox.received.retain(|(g, _), _| *g > generation);
        Ok(out)
    }
}

/// Asks the run's spec queryables (other coordinator processes of the run) for their spec and
/// refuses to go on if one serves another document than `spec_hash`'s.
pub async fn check_peer_specs(
    session: &Session,
    run_id: &str,
    spec_hash: u64,
) -> Result<(), BusError> {
    let keys = RunKeys::new(run_id)?;
    let replies = session
        .get(keys.spec())
        .consolidation(ConsolidationMode::None)
        .target(QueryTarget::All)
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| BusError::Zenoh(format!("cannot ask for the run's spec: {e}")))?;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let Ok(spec) = wire::decode::<SpecReply>(&sample.payload().to_bytes()) else {
            continue;
        };
        if spec.header.check_run(run_id).is_ok() && spec.spec_hash != spec_hash {
            return Err(BusError::Config(format!(
                "another coordinator of run {run_id} optimises another config (spec hash {:016x}, this one {spec_hash:016x}): start every --host-islands process with the same --config, --seed, --generations, --islands and --set overrides",
                spec.spec_hash
            )));
        }
    }
    Ok(())
}
