//! The coordinator's side of the bus: [`ZenohEvaluator`], a [`BatchEvaluator`] whose batches are
//! computed by evaluator nodes pulling work over Zenoh.
//!
//! It owns a [`Dispatcher`] behind a mutex, the work queryable (requests in, leases out) and the
//! results subscriber, both served on Zenoh's own threads ([`serve_work`], [`take_results`]),
//! and a few tasks that only move bytes between it and Zenoh: the liveliness
//! subscriber (an evaluator's token gone re-issues its leases, and so does its session gone: see
//! [`follow_evaluators`]), a ticker (lease expiry, parked requests) and the spec queryable. The
//! replies a request or a result batch allows go from the thread that served it ([`answer`]);
//! the others (a new batch, the ticker's, a vanished token's) through one reply task. K local
//! evaluator threads run as an [`EvaluatorNode`] on the same session and take work over the same
//! path as remote evaluators, so an in-process run exercises the distributed code; if that node
//! stops, it is restarted ([`super::local`]).
//!
//! With verification on ([`DispatcherConfig::verify_fraction`]) the thread waiting in
//! `evaluate_batch` evaluates the sampled results again itself (the coordinator is the one party
//! that cannot frame an honest evaluator), and every fitness of the run is remembered with the
//! evaluator that gave it, so that those of an evaluator caught later can be forgotten and the
//! run replayed without them ([`ZenohEvaluator::take_caught`]).

use std::collections::{HashMap, HashSet};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use zenoh::bytes::ZBytes;
use zenoh::handlers::IntoHandler;
use zenoh::query::Query;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use super::dispatcher::{
    session_of, Answer, BatchResults, Caught, Counters, Dispatcher, DispatcherConfig, KnownIds,
    Reply, Value,
};
use super::evaluator::{EvaluatorOptions, EvaluatorStats, ProblemBuilder, StatsHandle};
use super::keys::RunKeys;
use super::local::LocalEvaluators;
use super::roster::Roster;
use super::status::EvaluatorFigures;
use super::wire::{self, spec_hash, Header, Refusal, SpecReply, WorkRequest};
use super::BusError;
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga_ga::problem::{Evaluation, Problem};

/// Items per local evaluator thread held ahead (a remote evaluator's default is
/// [`super::evaluator::DEFAULT_PREFETCH_PER_THREAD`]). Local threads share the coordinator's
/// session, so a lease has no network latency to hide and its whole cost is the hand-offs
/// between threads: with 16 instead of 8 the paper run's system time fell from 4.9 % of its
/// user time to 3.5 % (seven runs each, docs/guide/benchmarks.md#solver-speed).
pub const LOCAL_PREFETCH_PER_THREAD: usize = 16;

/// How the coordinator side runs.
#[derive(Clone)]
pub struct CoordinatorOptions {
    pub run_id: String,
    /// The problem spec evaluators build from (the project TOML text); its hash is in every item.
    pub spec_text: String,
    /// Number of variables of the problem (genomes of another length are refused).
    pub dimension: usize,
    pub dispatcher: DispatcherConfig,
    /// Local evaluator threads (0: wait for remote evaluators).
    pub local_evaluators: usize,
    /// Builds the problem for the local evaluators (they fetch the spec over the bus like any),
    /// and for verification (`dispatcher.verify_fraction`), which needs it.
    pub local_builder: Option<ProblemBuilder>,
    /// Items per local thread held ahead (see [`EvaluatorOptions::prefetch_per_thread`]).
    pub local_prefetch_per_thread: usize,
    /// The islands this process runs when a run is split over coordinator processes (`None`:
    /// all). Results for the other islands belong to another coordinator on the same results
    /// key: they are counted as `foreign` and otherwise ignored.
    pub hosted_islands: Option<Vec<u32>>,
}

impl CoordinatorOptions {
    pub fn new(run_id: &str, spec_text: &str, dimension: usize) -> Self {
        Self {
            run_id: run_id.to_string(),
            spec_text: spec_text.to_string(),
            dimension,
            dispatcher: DispatcherConfig::default(),
            local_evaluators: 0,
            local_builder: None,
            local_prefetch_per_thread: LOCAL_PREFETCH_PER_THREAD,
            hosted_islands: None,
        }
    }
}

struct Shared {
    dispatcher: Mutex<Dispatcher<Query>>,
    done: Condvar,
    /// Rate of the last batch (evaluations per second) and the GA's part of the status.
    status: Mutex<(f64, serde_json::Value)>,
    roster: Arc<Roster>,
    /// Work requests without a token refused on Zenoh's thread ([`EarlyRefusal`]), which the
    /// dispatcher never saw: added to its `no_token` in every figure.
    refused_early: AtomicU64,
}

impl Shared {
    fn new(keys: &RunKeys, spec_hash: u64, options: &CoordinatorOptions, zid: &str) -> Self {
        Shared {
            dispatcher: Mutex::new(
                Dispatcher::new(
                    keys.run_id(),
                    spec_hash,
                    options.dimension,
                    options.dispatcher.clone(),
                )
                .hosting(options.hosted_islands.clone()),
            ),
            done: Condvar::new(),
            status: Mutex::new((0.0, serde_json::Value::Null)),
            roster: Arc::new(Roster::new(zid, options.local_evaluators)),
            refused_early: AtomicU64::new(0),
        }
    }

    /// The dispatcher's counters with the requests refused before they reached it.
    fn counters(&self, d: &Dispatcher<Query>) -> Counters {
        let mut counters = d.counters().clone();
        counters.no_token += self.refused_early.load(Ordering::Relaxed);
        counters
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Dispatcher<Query>> {
        // Dispatcher methods do not panic on any input, so a poisoned lock means a bug elsewhere
        // in a thread that held it; its state is still consistent enough to go on.
        self.dispatcher.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Bus figures for the status JSON.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BusStatus {
    pub run_id: String,
    pub evaluators: usize,
    /// Worker threads of those evaluators, as they declared them.
    pub evaluator_threads: u64,
    pub evaluations: u64,
    /// Evaluations per second over the last batch.
    pub rate: f64,
    pub elapsed_s: f64,
    pub counters: Counters,
    /// Evaluators caught returning a wrong fitness (`--verify`), with the host each named.
    pub untrusted: Vec<Caught>,
    pub local: Option<EvaluatorStats>,
    /// Each evaluator's figures (see [`super::roster`]).
    pub roster: Vec<EvaluatorFigures>,
}

/// Reads the dispatcher's figures and publishes the status; cheap to clone, usable from any
/// thread even while `evaluate_batch` blocks (progress bars, the GA's per-generation status).
#[derive(Clone)]
pub struct BusMonitor {
    shared: Arc<Shared>,
    status_tx: mpsc::UnboundedSender<String>,
    run_id: String,
    started: Instant,
    local: Option<StatsHandle>,
}

impl BusMonitor {
    /// The dispatcher's counters (rejected messages, duplicates, re-issues...).
    pub fn counters(&self) -> Counters {
        self.shared.counters(&self.shared.lock())
    }

    /// Evaluators currently connected (local node included).
    pub fn evaluators(&self) -> usize {
        self.shared.lock().live_evaluators()
    }

    /// The ids of the evaluators currently connected, sorted.
    pub fn evaluator_ids(&self) -> Vec<String> {
        self.shared.lock().evaluator_ids()
    }

    /// Items of the open batch leased to `evaluator` now.
    pub fn leased_to(&self, evaluator: &str) -> usize {
        self.shared.lock().leased_to(evaluator)
    }

    /// Items of the open batch still without a fitness (0 between batches).
    pub fn remaining(&self) -> usize {
        self.shared.lock().remaining()
    }

    /// The bus part of the status JSON.
    pub fn bus_status(&self) -> BusStatus {
        let rate = lock(&self.shared.status).0;
        let d = self.shared.lock();
        BusStatus {
            run_id: self.run_id.clone(),
            evaluators: d.live_evaluators(),
            evaluator_threads: d.evaluator_threads(),
            evaluations: d.counters().results,
            rate,
            elapsed_s: self.started.elapsed().as_secs_f64(),
            counters: self.shared.counters(&d),
            untrusted: d.untrusted(),
            local: self.local.as_ref().map(StatsHandle::get),
            roster: self.shared.roster.figures(Instant::now()),
        }
    }

    /// Publishes the status JSON on `dlga/<run-id>/status`: the bus figures, plus `ga` (island
    /// bests and generation, from the GA), which is kept and repeated in every per-batch status.
    pub fn publish_status(&self, ga: serde_json::Value) {
        lock(&self.shared.status).1 = ga;
        self.send_status();
    }

    fn send_status(&self) {
        let _ = self.status_tx.send(self.status_json());
    }

    /// The status JSON as it stands.
    pub fn status_json(&self) -> String {
        let mut status = serde_json::to_value(self.bus_status()).unwrap_or_default();
        if let Some(map) = status.as_object_mut() {
            map.insert("ga".into(), lock(&self.shared.status).1.clone());
        }
        status.to_string()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A [`BatchEvaluator`] over the Zenoh bus. Build it with [`ZenohEvaluator::start`] inside a
/// multi-thread tokio runtime, then call `evaluate_batch` from a blocking thread (a plain thread
/// or `spawn_blocking`): it waits on a condition variable until every result is in.
pub struct ZenohEvaluator {
    session: Session,
    keys: RunKeys,
    shared: Arc<Shared>,
    monitor: BusMonitor,
    replies: mpsc::UnboundedSender<Reply<Query>>,
    /// The work queryable and the results subscriber (`None` once closed).
    served: Option<Served>,
    tasks: Vec<JoinHandle<()>>,
    local: Option<LocalEvaluators>,
    /// The coordinator's own problem, for verification (`None`: verification off).
    verifier: Option<Arc<dyn Problem>>,
    /// With verification on: every fitness of the run by genome (its genes' bits), with the
    /// evaluator that gave it (`None`: this coordinator), so that a replayed run asks the bus
    /// only for what it has not computed, or what a caught evaluator gave.
    known: Option<Known>,
    /// Declared while this process serves the run (undeclared when it is dropped).
    _token: zenoh::liveliness::LivelinessToken,
}

/// The two declarations whose callbacks feed the dispatcher; dropping them undeclares them.
struct Served {
    _work: zenoh::query::Queryable<()>,
    _results: zenoh::pubsub::Subscriber<()>,
}

/// Values by genome (its genes' bits), with the evaluator that gave each.
type Known = HashMap<Vec<u64>, (Value, Option<Arc<str>>)>;

/// Evaluators caught by verification since the last [`ZenohEvaluator::take_caught`].
#[derive(Debug, Clone, Default)]
pub struct CaughtReport {
    pub caught: Vec<Caught>,
    /// How many of their fitness values were in batches already returned to the GA (now
    /// forgotten): if any, the generations that used them must be run again.
    pub used: usize,
}

impl ZenohEvaluator {
    /// Declares the queryables and subscribers on `session` and starts the local evaluators.
    pub async fn start(session: Session, options: CoordinatorOptions) -> Result<Self, BusError> {
        let keys = RunKeys::new(&options.run_id)?;
        let hash = spec_hash(&options.spec_text);
        let verifier = verifier(&options)?;
        let zid = session.zid().to_string();
        let shared = Arc::new(Shared::new(&keys, hash, &options, &zid));
        let (reply_tx, reply_rx) = mpsc::unbounded_channel::<Reply<Query>>();
        let (status_tx, status_rx) = mpsc::unbounded_channel::<String>();
        let wiring = Wiring {
            session: &session,
            keys: &keys,
            shared: &shared,
            reply_tx: &reply_tx,
        };
        let served = Served {
            _work: wiring.work_queryable().await?,
            _results: wiring.results_subscriber().await?,
        };
        let mut tasks = Vec::new();
        let token = wiring.coordinator_token().await?;
        tasks.push(
            wiring
                .liveliness_subscriber(options.dispatcher.park_timeout)
                .await?,
        );
        tasks.push(wiring.ticker(options.dispatcher.park_timeout));
        tasks.push(wiring.spec_queryable(hash, &options.spec_text).await?);
        tasks.push(wiring.evaluator_info_asker());
        // Replies, from every source above.
        tasks.push(tokio::spawn(reply_loop(keys.work(), reply_rx)));
        tasks.push(tokio::spawn(status_loop(
            session.clone(),
            status_keys(&keys, &zid)?,
            status_rx,
        )));
        let local = start_local_evaluators(&session, &keys, &options).await?;
        let monitor = BusMonitor {
            shared: shared.clone(),
            status_tx,
            run_id: keys.run_id().to_string(),
            started: Instant::now(),
            local: local.as_ref().map(LocalEvaluators::stats_handle),
        };
        Ok(Self {
            session,
            keys,
            shared,
            monitor,
            replies: reply_tx,
            served: Some(served),
            tasks,
            local,
            known: verifier.as_ref().map(|_| HashMap::new()),
            verifier,
            _token: token,
        })
    }

    /// The evaluators caught by verification since the last call. Their fitness values are
    /// forgotten: a replayed run (the same GA from its start) gets every other value from memory
    /// and has theirs computed again.
    pub fn take_caught(&mut self) -> CaughtReport {
        let caught = self.shared.lock().take_caught();
        let mut used = 0;
        if let Some(known) = &mut self.known {
            let ids: HashSet<&str> = caught.iter().map(|c| c.evaluator.as_str()).collect();
            let before = known.len();
            known.retain(|_, (_, by)| by.as_deref().is_none_or(|by| !ids.contains(by)));
            used = before - known.len();
        }
        CaughtReport { caught, used }
    }

    /// A handle on the figures and the status, for other threads (see [`BusMonitor`]).
    pub fn monitor(&self) -> BusMonitor {
        self.monitor.clone()
    }

    /// The dispatcher's counters (rejected messages, duplicates, re-issues...).
    pub fn counters(&self) -> Counters {
        self.monitor.counters()
    }

    /// Evaluators currently connected (local node included).
    pub fn evaluators(&self) -> usize {
        self.monitor.evaluators()
    }

    pub fn keys(&self) -> &RunKeys {
        &self.keys
    }

    /// The bus part of the status JSON.
    pub fn bus_status(&self) -> BusStatus {
        self.monitor.bus_status()
    }

    /// See [`BusMonitor::publish_status`].
    pub fn publish_status(&self, ga: serde_json::Value) {
        self.monitor.publish_status(ga);
    }

    /// Publishes the status with `ga` and returns once it is sent (the last status of a run,
    /// which must not be lost when the session closes right after). Statuses still queued may
    /// arrive after it: readers order them by `elapsed_s`.
    pub async fn publish_last_status(&self, ga: serde_json::Value) -> Result<(), BusError> {
        lock(&self.shared.status).1 = ga;
        let json = self.monitor.status_json();
        for key in status_keys(&self.keys, &self.session.zid().to_string())? {
            self.session
                .put(key, json.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .map_err(|e| BusError::Zenoh(format!("cannot publish the status: {e}")))?;
        }
        Ok(())
    }

    /// Stops the local evaluators and the tasks; undeclares everything of this run.
    pub async fn close(mut self) {
        // Queryables first: the queries they hold (the local node's parked work request among
        // them) are finished while their askers still listen; stopping the local node first
        // would drop its pending query's receiver, and Zenoh logs an ERROR for every reply it
        // then cannot deliver.
        drop(self.served.take());
        for t in self.tasks.drain(..) {
            t.abort();
            let _ = t.await;
        }
        if let Some(local) = self.local.take() {
            local.stop().await;
        }
    }

    /// The session this evaluator runs on.
    pub fn session(&self) -> &Session {
        &self.session
    }
}

impl Drop for ZenohEvaluator {
    fn drop(&mut self) {
        // Dropping the tasks' handles would leave them running; the queryables and subscribers
        // they own are undeclared when they end.
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl BatchEvaluator for ZenohEvaluator {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<f64> {
        self.evaluate_values(requests)
            .into_iter()
            .map(|v| v.fitness)
            .collect()
    }
}

/// For NSGA-II: the evaluators compute the problem flattened
/// ([`dlga_ga::problem::multi::Flattened`]), and each value becomes an [`Evaluation`] of
/// `objectives` objectives again.
pub struct MultiObjective<'a> {
    pub evaluator: &'a mut ZenohEvaluator,
    pub objectives: usize,
}

impl BatchEvaluator<Evaluation> for MultiObjective<'_> {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<Evaluation> {
        self.evaluator
            .evaluate_values(requests)
            .into_iter()
            .map(|v| Evaluation::from_values(self.objectives, v.fitness, &v.extra))
            .collect()
    }
}

impl ZenohEvaluator {
    /// Every value of `requests`, in their order: from the run's memory (with verification on),
    /// else from the bus.
    pub fn evaluate_values(&mut self, requests: &[EvalRequest]) -> Vec<Value> {
        if requests.is_empty() {
            return Vec::new();
        }
        let begun = Instant::now();
        let genomes: Vec<Vec<u64>> = match &self.known {
            Some(_) => requests.iter().map(|r| bits(&r.genes)).collect(),
            None => Vec::new(),
        };
        let mut values = vec![Value::single(f64::NAN); requests.len()];
        let mut asked = Vec::with_capacity(requests.len());
        let mut positions = Vec::with_capacity(requests.len());
        for (p, request) in requests.iter().enumerate() {
            match self.known.as_ref().and_then(|k| k.get(&genomes[p])) {
                Some((v, _)) => values[p] = v.clone(),
                None => {
                    asked.push(request.clone());
                    positions.push(p);
                }
            }
        }
        if !asked.is_empty() {
            let results = self.dispatch(&asked);
            for ((p, v), by) in positions.iter().zip(results.values).zip(results.by) {
                if let Some(known) = &mut self.known {
                    known.insert(genomes[*p].clone(), (v.clone(), by));
                }
                values[*p] = v;
            }
        }
        lock(&self.shared.status).0 =
            requests.len() as f64 / begun.elapsed().as_secs_f64().max(1e-9);
        self.monitor.send_status();
        values
    }
}

impl ZenohEvaluator {
    /// Has the bus evaluate `requests`, verifying sampled results on this thread meanwhile.
    fn dispatch(&mut self, requests: &[EvalRequest]) -> BatchResults {
        let mut d = self.shared.lock();
        match d.submit(requests, Instant::now()) {
            Ok(replies) => self.send(replies),
            Err(e) => {
                // Only reachable if a previous call was abandoned by a panic; answer failed.
                tracing::error!(error = %e, "batch refused");
                return BatchResults {
                    values: vec![Value::single(f64::NAN); requests.len()],
                    by: vec![None; requests.len()],
                };
            }
        }
        let mut last_note = Instant::now();
        let mut remaining_at_note = d.remaining();
        loop {
            if let Some(results) = d.take_results_with_sources() {
                return results;
            }
            let check = self
                .verifier
                .clone()
                .and_then(|p| Some((p, d.next_check()?)));
            if let Some((problem, (key, genes))) = check {
                drop(d);
                // As an evaluator node computes it: a panic is a failed evaluation.
                let (fitness, extra) =
                    catch_unwind(AssertUnwindSafe(|| problem.evaluate_values(&genes)))
                        .unwrap_or((f64::NAN, Vec::new()));
                d = self.shared.lock();
                let replies = d.on_checked(key, Value { fitness, extra }, Instant::now());
                self.send(replies);
                continue;
            }
            let (guard, _) = self
                .shared
                .done
                .wait_timeout(d, Duration::from_millis(500))
                .unwrap_or_else(|p| p.into_inner());
            d = guard;
            if last_note.elapsed() >= Duration::from_secs(30) {
                last_note = Instant::now();
                let remaining = d.remaining();
                if remaining < remaining_at_note {
                    // A long batch that is moving: say how far it is, with no call for help.
                    tracing::info!(
                        batch = requests.len(),
                        remaining,
                        evaluators = d.live_evaluators(),
                        "batch in progress"
                    );
                } else {
                    tracing::warn!(
                        remaining,
                        evaluators = d.live_evaluators(),
                        "no results for 30 s; start evaluators with: evaluator --connect <this coordinator's listen endpoint> --run-id {}",
                        self.keys.run_id()
                    );
                }
                remaining_at_note = remaining;
            }
        }
    }

    fn send(&self, replies: Vec<Reply<Query>>) {
        for r in replies {
            let _ = self.replies.send(r);
        }
    }
}

/// A genome's identity: the bits of its genes.
fn bits(genes: &[f64]) -> Vec<u64> {
    genes.iter().map(|g| g.to_bits()).collect()
}

/// The coordinator's own problem, when verification is on.
fn verifier(options: &CoordinatorOptions) -> Result<Option<Arc<dyn Problem>>, BusError> {
    let fraction = options.dispatcher.verify_fraction;
    if fraction == 0.0 {
        return Ok(None);
    }
    if !(fraction > 0.0 && fraction <= 1.0) {
        return Err(BusError::Config(format!(
            "verification fraction {fraction} is not in (0, 1]"
        )));
    }
    let builder = options.local_builder.as_ref().ok_or_else(|| {
        BusError::Config(
            "verification needs a problem builder (CoordinatorOptions::local_builder)".into(),
        )
    })?;
    let problem = builder(&options.spec_text).map_err(|e| {
        BusError::Config(format!(
            "the coordinator cannot build its own spec for verification: {e}"
        ))
    })?;
    Ok(Some(problem))
}

/// Awaits a declaration on the session; its failure names what could not be declared.
async fn declare<T>(
    what: &str,
    declaration: impl std::future::IntoFuture<Output = zenoh::Result<T>>,
) -> Result<T, BusError> {
    declaration
        .await
        .map_err(|e| BusError::Zenoh(format!("cannot declare the {what}: {e}")))
}

/// What the coordinator's tasks are wired to: the session they declare on, the run's keys, the
/// dispatcher and the channel to the reply task.
struct Wiring<'a> {
    session: &'a Session,
    keys: &'a RunKeys,
    shared: &'a Arc<Shared>,
    reply_tx: &'a mpsc::UnboundedSender<Reply<Query>>,
}

impl Wiring<'_> {
    /// Declares the work queryable, which serves each request on the Zenoh thread that hands
    /// it over ([`serve_work`]). A request under an id without a token is refused there before
    /// the dispatcher's lock is taken ([`EarlyRefusal`]).
    async fn work_queryable(&self) -> Result<zenoh::query::Queryable<()>, BusError> {
        let early = EarlyRefusal::new(self.keys.run_id(), self.shared)?;
        let (shared, key, run_id) = (
            self.shared.clone(),
            self.keys.work(),
            self.keys.run_id().to_string(),
        );
        let queryable =
            (self.session.declare_queryable(self.keys.work())).callback(move |query: Query| {
                if !early.refused(&query) {
                    serve_work(query, &shared, &key, &run_id);
                }
            });
        declare("work queryable", queryable).await
    }

    /// Declares the results subscriber, which takes each batch on the Zenoh thread that hands
    /// it over ([`take_results`]).
    async fn results_subscriber(&self) -> Result<zenoh::pubsub::Subscriber<()>, BusError> {
        let (shared, key) = (self.shared.clone(), self.keys.work());
        let subscriber = (self.session.declare_subscriber(self.keys.results()))
            .callback(move |sample| take_results(&sample, &shared, &key));
        declare("results subscriber", subscriber).await
    }

    /// This process serves the run: evaluators looking for runs find it by this token.
    async fn coordinator_token(&self) -> Result<zenoh::liveliness::LivelinessToken, BusError> {
        let id = self.keys.coordinator(&self.session.zid().to_string())?;
        let token = self.session.liveliness().declare_token(id);
        declare("coordinator's liveliness token", token).await
    }

    /// Declares the subscriber to every evaluator's liveliness token (those already declared
    /// included) and spawns [`follow_evaluators`] on it, checking the sessions every
    /// `park_timeout / 2`.
    async fn liveliness_subscriber(
        &self,
        park_timeout: Duration,
    ) -> Result<JoinHandle<()>, BusError> {
        // A token is expected by the early refusal as soon as Zenoh hands it over: the requests
        // its evaluator sends right behind it come on the same link, after it, and must not be
        // refused while the token waits in the channel to the dispatcher.
        let known = self.shared.lock().known_ids();
        let keys = self.keys.clone();
        let (to_dispatcher, fifo) = zenoh::handlers::FifoChannel::default().into_handler();
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(super::keys::ALL_EVALUATORS)
            .history(true)
            .with((
                move |sample: zenoh::sample::Sample| {
                    if sample.kind() == SampleKind::Put {
                        if let Some(id) = keys.evaluator_of(sample.key_expr().as_str()) {
                            known.expect(id);
                        }
                    }
                    to_dispatcher.call(sample);
                },
                fifo,
            ));
        let liveliness = declare("liveliness subscriber", subscriber).await?;
        Ok(tokio::spawn(follow_evaluators(
            liveliness,
            self.session.clone(),
            (park_timeout / 2).max(Duration::from_millis(50)),
            self.shared.clone(),
            self.reply_tx.clone(),
            self.keys.clone(),
        )))
    }

    /// Spawns the task that asks evaluators that join for their host ([`super::roster`]).
    fn evaluator_info_asker(&self) -> JoinHandle<()> {
        tokio::spawn(super::roster::ask_evaluators(
            self.session.clone(),
            self.keys.clone(),
            self.shared.roster.clone(),
        ))
    }

    /// Spawns [`tick_loop`], often enough for the dispatcher's park timeout.
    fn ticker(&self, park_timeout: Duration) -> JoinHandle<()> {
        let period =
            (park_timeout / 4).clamp(Duration::from_millis(10), Duration::from_millis(250));
        tokio::spawn(tick_loop(
            self.shared.clone(),
            self.reply_tx.clone(),
            period,
        ))
    }

    /// Declares the spec queryable and spawns [`serve_spec`] on it.
    async fn spec_queryable(
        &self,
        spec_hash: u64,
        spec_text: &str,
    ) -> Result<JoinHandle<()>, BusError> {
        let spec_bytes = wire::encode(&SpecReply {
            header: Header::new(self.keys.run_id()),
            spec_hash,
            text: spec_text.to_string(),
        })?;
        let queryable = self.session.declare_queryable(self.keys.spec());
        let spec = declare("spec queryable", queryable).await?;
        Ok(tokio::spawn(serve_spec(spec, self.keys.spec(), spec_bytes)))
    }
}

/// The local evaluator threads, when the options ask for any.
async fn start_local_evaluators(
    session: &Session,
    keys: &RunKeys,
    options: &CoordinatorOptions,
) -> Result<Option<LocalEvaluators>, BusError> {
    if options.local_evaluators == 0 {
        return Ok(None);
    }
    let builder = options.local_builder.clone().ok_or_else(|| {
        BusError::Config(
            "local evaluators need a problem builder (CoordinatorOptions::local_builder)".into(),
        )
    })?;
    let mut local_options = EvaluatorOptions::new(keys.run_id(), options.local_evaluators);
    local_options.prefetch_per_thread = options.local_prefetch_per_thread;
    // Results held for the rest of their lease save a remote evaluator's messages; on the
    // coordinator's own session a message is a hand-off between tasks, and holding them kept the
    // two cores of an in-process run 2 to 5 % idler (docs/guide/benchmarks.md#distributed-efficiency).
    local_options.result_hold = Duration::ZERO;
    // Its spec is its own coordinator's: if it does not build, the node is restarted.
    local_options.leave_on_unusable_spec = true;
    Ok(Some(
        LocalEvaluators::start(session.clone(), local_options, builder).await?,
    ))
}

/// Refuses a work request under an id that has no token (and was not caught) where Zenoh hands
/// it over, before the dispatcher: no lock of the dispatcher taken, no queueing behind or ahead
/// of honest requests, one pre-encoded reply for all. Ids made up by the thousand then cost the
/// coordinator a decode, a look-up and Zenoh's own reply each, and leave nothing behind.
/// Anything else (a known id, a request that does not decode or is of another run) goes on to
/// the dispatcher, which checks the token again under its lock.
struct EarlyRefusal {
    run_id: String,
    known: KnownIds,
    refusal: ZBytes,
    shared: Arc<Shared>,
}

impl EarlyRefusal {
    fn new(run_id: &str, shared: &Arc<Shared>) -> Result<Self, BusError> {
        Ok(Self {
            run_id: run_id.to_string(),
            known: shared.lock().known_ids(),
            refusal: ZBytes::from(wire::encode(&Refusal::no_token(run_id))?),
            shared: shared.clone(),
        })
    }

    /// True if `query` was refused here.
    fn refused(&self, query: &Query) -> bool {
        let Some(payload) = query.payload() else {
            return false;
        };
        let Ok(request) = wire::decode::<WorkRequest>(&payload.to_bytes()) else {
            return false;
        };
        if request.header.check_run(&self.run_id).is_err()
            || self.known.contains(&request.evaluator)
        {
            return false;
        }
        self.shared.refused_early.fetch_add(1, Ordering::Relaxed);
        tracing::debug!(
            evaluator = request.evaluator,
            "work request without a liveliness token refused"
        );
        if let Err(e) = query.reply_err(self.refusal.clone()).wait() {
            tracing::debug!(error = %e, "refusal not delivered");
        }
        true
    }
}

/// Answers a work query, on the Zenoh thread that hands it over: decoded and answered (or
/// parked) by the dispatcher, the replies sent from here ([`answer`]); a request of another
/// protocol version gets a [`wire::Refusal`]. Not through a channel to a task: that cost a task
/// wake-up per request and another per reply, about 12 % of the coordinator's CPU in a
/// distributed run (docs/guide/benchmarks.md#distributed-efficiency).
fn serve_work(query: Query, shared: &Shared, key: &str, run_id: &str) {
    let payload = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    // An evaluator of another protocol version is told so (both versions named) and stops,
    // rather than asking again forever for work it cannot do.
    if let Err(wire::WireError::WrongVersion { found }) = wire::check_version(&payload) {
        let refusal = wire::Refusal::wrong_version(run_id, found);
        tracing::warn!(reason = %refusal.text, "work request refused");
        shared.lock().note_refused_request();
        answer(key, query, Answer::Refused(refusal));
        return;
    }
    let now = Instant::now();
    let mut d = shared.lock();
    // The results it carries as on the results key: the sender's figures, the GA woken.
    let replies = d.on_work_request_with(query, &payload, now, |d, batch| {
        take_in(d, shared, batch, now)
    });
    let newcomers = d.take_newcomers();
    drop(d);
    for (query, reply) in replies {
        answer(key, query, reply);
    }
    for id in newcomers {
        shared.roster.asked_for_work(&id);
    }
}

/// Takes a result batch into the dispatcher, on the Zenoh thread that hands it over, and sends
/// the replies the freed items allow ([`answer`]).
fn take_results(sample: &zenoh::sample::Sample, shared: &Shared, key: &str) {
    let payload = sample.payload().to_bytes();
    let mut d = shared.lock();
    let replies = take_in(&mut d, shared, &payload, Instant::now());
    drop(d);
    for (query, reply) in replies {
        answer(key, query, reply);
    }
}

/// Result batch `payload` (published, or carried by a work request) into the locked dispatcher
/// `d` and the roster; wakes the GA when its batch is complete. Returns the replies to parked
/// requests that the freed items allow.
fn take_in(
    d: &mut Dispatcher<Query>,
    shared: &Shared,
    payload: &[u8],
    now: Instant,
) -> Vec<Reply<Query>> {
    let sender = d.authentic_sender(payload);
    let before = d.counters().clone();
    let replies = d.on_results(payload, now);
    if let Some(sender) = sender {
        shared
            .roster
            .took_results(&sender, &before, d.counters(), now);
    }
    // Only when it has something to do: a wake-up per result batch is a context switch each on
    // cores that the evaluators keep busy.
    if d.has_work_for_the_ga() {
        shared.done.notify_all();
    }
    replies
}

/// Follows evaluators' liveliness tokens: a vanished token re-issues its leases at once; tokens
/// of other runs are only noted (once per run).
///
/// Liveliness is by key, so a token declared under an honest evaluator's id by another session
/// would hide that evaluator's death. An evaluator id begins with the Zenoh id of its session, so
/// every `period` the evaluators whose session is no longer connected to this one are taken as
/// lost, token or not. That needs the evaluators to be this session's peers (peer mode, the
/// default): through a router Zenoh names only the router, so then only tokens count.
async fn follow_evaluators(
    liveliness: zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    session: Session,
    period: Duration,
    shared: Arc<Shared>,
    reply_tx: mpsc::UnboundedSender<Reply<Query>>,
    keys: RunKeys,
) {
    let mut foreign_runs = std::collections::BTreeSet::new();
    let mut check = tokio::time::interval(period);
    let own = session.zid().to_string();
    loop {
        let sample = tokio::select! {
            sample = liveliness.recv_async() => match sample {
                Ok(sample) => sample,
                Err(_) => return,
            },
            _ = check.tick() => {
                // In the same task as the tokens: every token taken in before this snapshot came
                // through a transport that the snapshot lists if it is still up.
                if session.info().routers_zid().wait().next().is_some() {
                    continue;
                }
                let mut alive: HashSet<String> =
                    session.info().peers_zid().wait().map(|z| z.to_string()).collect();
                alive.insert(own.clone());
                let replies = shared.lock().on_sessions(&alive, Instant::now());
                for r in replies {
                    let _ = reply_tx.send(r);
                }
                continue;
            }
        };
        let key = sample.key_expr().as_str();
        let Some(id) = keys.evaluator_of(key) else {
            if let Some(run) = super::keys::run_of(key, "evaluators") {
                if foreign_runs.insert(run.to_string()) {
                    tracing::warn!(
                            "evaluators of run {run:?} are connected to this coordinator of run {:?}; they serve only their own run (start them with --run-id {})",
                            keys.run_id(),
                            keys.run_id()
                        );
                }
            }
            continue;
        };
        let now = Instant::now();
        let mut d = shared.lock();
        if sample.kind() == SampleKind::Put {
            tracing::info!(evaluator = id, session = session_of(id), "evaluator joined");
            d.on_evaluator_joined(id);
            shared.roster.joined(id, now);
        } else {
            tracing::info!(evaluator = id, "evaluator left; re-issuing its work");
            shared.roster.left(id, now);
            for r in d.on_evaluator_lost(id, now) {
                let _ = reply_tx.send(r);
            }
        }
    }
}

/// Ticks the dispatcher's clock: lease expiry and parked requests.
async fn tick_loop(
    shared: Arc<Shared>,
    reply_tx: mpsc::UnboundedSender<Reply<Query>>,
    period: Duration,
) {
    let mut ticker = tokio::time::interval(period);
    loop {
        ticker.tick().await;
        let replies = shared.lock().on_tick(Instant::now());
        for r in replies {
            if reply_tx.send(r).is_err() {
                return;
            }
        }
    }
}

/// Answers spec queries, for evaluators that see its hash for the first time.
async fn serve_spec(
    spec: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    key: String,
    spec_bytes: Vec<u8>,
) {
    while let Ok(query) = spec.recv_async().await {
        if let Err(e) = query.reply(key.as_str(), spec_bytes.clone()).await {
            tracing::warn!(error = %e, "could not send the spec");
        }
    }
}

/// Sends the replies that come from elsewhere than a request or a result batch: the GA's
/// thread (a new batch), the ticker and the liveliness subscriber.
async fn reply_loop(key: String, mut rx: mpsc::UnboundedReceiver<Reply<Query>>) {
    while let Some((query, reply)) = rx.recv().await {
        answer(&key, query, reply);
    }
}

/// Sends `reply` to `query` (a work reply on `key`, or a refusal). A reply is handed to Zenoh's
/// transmission queue and does not wait, so this runs on Zenoh's threads as in the reply task.
fn answer(key: &str, query: Query, reply: Answer) {
    let sent = match reply {
        Answer::Work(batch) => wire::encode(&batch).map(|bytes| (bytes, true)),
        Answer::Refused(refusal) => wire::encode(&refusal).map(|bytes| (bytes, false)),
    };
    let delivered = match sent {
        Ok((bytes, true)) => query.reply(key, bytes).wait(),
        Ok((bytes, false)) => query.reply_err(bytes).wait(),
        Err(e) => {
            tracing::error!(error = %e, "could not encode a work reply");
            return;
        }
    };
    if let Err(e) = delivered {
        // The evaluator's query timed out or it left: its lease expires or its token goes, and
        // the items are re-issued.
        tracing::debug!(error = %e, "work reply not delivered");
    }
}

async fn status_loop(session: Session, keys: [String; 2], mut rx: mpsc::UnboundedReceiver<String>) {
    while let Some(json) = rx.recv().await {
        for key in &keys {
            // Blocking rather than Zenoh's default of dropping under congestion: a status may be
            // the only one for a long time (a run waiting for evaluators, the last generation),
            // and this task has nothing else to do.
            let put = session
                .put(key.as_str(), json.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block);
            if let Err(e) = put.await {
                tracing::debug!(error = %e, "could not publish status");
            }
        }
    }
}

/// Where the status goes: the run's key, which any client can watch, and this process's own,
/// so that a dashboard tells the processes of a split run apart.
fn status_keys(keys: &RunKeys, zid: &str) -> Result<[String; 2], BusError> {
    Ok([keys.status(), keys.process_status(zid)?])
}
