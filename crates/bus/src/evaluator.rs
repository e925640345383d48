//! The evaluator loop: pull work from the coordinator, compute fitness on K threads, publish it.
//!
//! Three parts, so that no simulation ever runs on a Zenoh thread:
//! - a fetch task asks the work queryable for items once what the node holds would last its
//!   threads only a few round trips ([`super::pace`]; at most half its target, `threads ×
//!   prefetch_per_thread`), so the next items are already here when a thread finishes (never
//!   idle), and a fast evaluator asks more often and gets more;
//! - K plain OS threads take items (as many of one problem at a time as it evaluates together,
//!   [`Problem::batch_size`]) and run `Problem::evaluate_values_many`;
//! - a send task holds the fitness values back ([`Holding`]): it hands them to the fetch task
//!   when the node asks for more work, whose request carries them, and publishes them in one
//!   message when the node has none of that coordinator's items left (or they waited the hold).
//!
//! The problem is not configured locally: the first item with an unknown spec hash makes the
//! fetch task ask the coordinator's spec queryable for the text, check that it hashes to the
//! hash the work carries, and build it with the [`ProblemBuilder`] the caller supplied. A spec
//! that does not build, or work that does not fit it, marks that spec hash unusable here: its
//! items are given back at once (so the coordinator re-issues them) and the node keeps asking,
//! since the work and the spec may have come from a rogue queryable rather than the coordinator.
//! If the coordinator goes away the fetch task keeps asking (with a backoff), so a restarted
//! coordinator finds its evaluators still there.
//!
//! Every result batch carries the MAC keyed with the ticket of the work reply its items came in,
//! so that the coordinator keeps results only from the session it leased them to.
//!
//! Only a coordinator's permanent [`Refusal`] (another protocol version, or caught returning a
//! wrong fitness) ends a node, and only once
//! such refusals have been the *only* answers to its work queries for
//! [`EvaluatorOptions::refusal_patience`]: a round in which any coordinator served work, or a
//! queryable timed out, ends that streak. Everything else that goes wrong with a query (Zenoh's
//! `Timeout` error reply, an error reply that is not a refusal, a reply that does not decode, a
//! refusal that is not permanent) is transient: counted, logged once per burst, and asked again
//! with a bounded back-off. So without an ACL a session that answers every work query with errors
//! or forged refusals slows a node down but cannot stop it while a real coordinator answers; it can
//! stop only a node that no coordinator of the run answers, which has nothing to do anyway.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::{mpsc, oneshot, watch, Notify};
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Session;

use super::dispatcher::whole_grains;
use super::holding::Holding;
use super::keys::RunKeys;
use super::pace::{self, ItemTime, RoundTrips};
use super::wire::{
    self, Header, Refusal, ResultBatch, ResultItem, SpecReply, WorkBatch, WorkItem, WorkRequest,
};
use super::BusError;
use dlga_ga::pool::evaluate_guarded;
use dlga_ga::problem::Problem;

/// Items a node holds at most, running or queued: `prefetch_per_thread` for each thread.
fn target(threads: usize, prefetch_per_thread: usize) -> usize {
    threads * prefetch_per_thread.max(1)
}

/// Builds the problem from the spec text served by the coordinator (the project TOML). The
/// evaluator command passes the project loader's (`dlga::cli::evaluator::project_builder`); tests
/// pass their own.
pub type ProblemBuilder = Arc<dyn Fn(&str) -> Result<Arc<dyn Problem>, BuildError> + Send + Sync>;

/// Why a [`ProblemBuilder`] could not build the problem: the caller's own error, whatever its type.
pub type BuildError = Box<dyn std::error::Error + Send + Sync>;

/// How an evaluator node runs.
#[derive(Debug, Clone)]
pub struct EvaluatorOptions {
    pub run_id: String,
    /// Worker threads (one simulation at a time each).
    pub threads: usize,
    /// Items held per thread, running or queued ([`DEFAULT_PREFETCH_PER_THREAD`] by default).
    /// Raise it for very cheap objectives, where the round trip costs more than an evaluation.
    pub prefetch_per_thread: usize,
    /// How long one work query may take (the coordinator answers within its park timeout).
    pub query_timeout: Duration,
    /// How long permanent refusals must be the only answers before the node gives up.
    pub refusal_patience: Duration,
    /// Stop (rather than give the items back and go on) when a spec does not build: for the
    /// coordinator's own node, whose spec comes from its own coordinator and which is restarted.
    pub leave_on_unusable_spec: bool,
    /// The wait between work queries that nobody answered: it starts at the first and doubles
    /// up to the second. A coordinator of the run that arrives (its liveliness token) ends the
    /// wait at once, so a long wait costs nothing when a coordinator starts.
    pub backoff: (Duration, Duration),
    /// Longest a result waits for the node's next work request or its last item of that
    /// coordinator before it is sent anyway ([`DEFAULT_RESULT_HOLD`]).
    pub result_hold: Duration,
    /// Answer coordinators that ask this process for its host and threads (the status's
    /// roster, [`super::roster::serve_info`]). The queryable is declared before the node's token,
    /// so that the coordinator's first question, right after the first work request, finds it.
    /// The coordinator's own node is never asked.
    pub answer_info: bool,
}

/// Items an evaluator thread holds by default: 24 batches of the most genomes a problem
/// evaluates together (the driveline's designs stepped in four lanes). Two would do to find a
/// whole batch queued behind the one a thread runs, but every lease costs both ends their
/// messages' wake-ups: with leases of 16 instead of 4 (the node then asked when half its slots
/// were free), two evaluator processes on the paper problem kept their cores 75 to 77 % busy with
/// simulations instead of 65 to 67 %, and with 96 instead of 32 items the coordinator took about
/// a fifth less CPU and the evaluators' other threads a quarter less
/// (docs/guide/benchmarks.md#distributed-efficiency). The dispatcher's guided shares, not this,
/// bound a lease, so a small generation is still split over many evaluators.
pub const DEFAULT_PREFETCH_PER_THREAD: usize = 96;

impl EvaluatorOptions {
    pub fn new(run_id: &str, threads: usize) -> Self {
        Self {
            run_id: run_id.to_string(),
            threads: threads.max(1),
            prefetch_per_thread: DEFAULT_PREFETCH_PER_THREAD,
            query_timeout: Duration::from_secs(10),
            refusal_patience: Duration::from_secs(5),
            leave_on_unusable_spec: false,
            backoff: (Duration::from_millis(50), Duration::from_secs(1)),
            result_hold: DEFAULT_RESULT_HOLD,
            answer_info: false,
        }
    }
}

/// What an evaluator has done and refused.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct EvaluatorStats {
    pub evaluated: u64,
    pub work_replies: u64,
    pub rejected_replies: u64,
    pub rejected_items: u64,
    pub spec_fetches: u64,
    pub spec_rejected: u64,
    /// Spec hashes found unusable here (the spec does not build, or work does not fit it).
    pub spec_unusable: u64,
    /// Items given back because their spec is unusable here.
    pub declined_items: u64,
    pub unanswered_queries: u64,
    /// Work queries that failed in a way worth retrying (timeouts, error replies, refusals that
    /// are not permanent).
    pub transient_errors: u64,
    /// Permanent refusals received (each counts; only a long run of nothing else ends the node).
    pub refusals: u64,
    /// Result batches published on the results key.
    pub published: u64,
    /// Result batches carried by a work request instead (those held when the node asked).
    pub carried: u64,
}

/// Reads an [`EvaluatorNode`]'s figures from anywhere.
#[derive(Clone)]
pub struct StatsHandle(Arc<Stats>);

impl StatsHandle {
    pub fn get(&self) -> EvaluatorStats {
        self.0.snapshot()
    }
}

#[derive(Default)]
struct Stats {
    evaluated: AtomicU64,
    work_replies: AtomicU64,
    rejected_replies: AtomicU64,
    rejected_items: AtomicU64,
    spec_fetches: AtomicU64,
    spec_rejected: AtomicU64,
    spec_unusable: AtomicU64,
    declined_items: AtomicU64,
    unanswered_queries: AtomicU64,
    transient_errors: AtomicU64,
    refusals: AtomicU64,
    published: AtomicU64,
    carried: AtomicU64,
}

impl Stats {
    fn snapshot(&self) -> EvaluatorStats {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        EvaluatorStats {
            evaluated: g(&self.evaluated),
            work_replies: g(&self.work_replies),
            rejected_replies: g(&self.rejected_replies),
            rejected_items: g(&self.rejected_items),
            spec_fetches: g(&self.spec_fetches),
            spec_rejected: g(&self.spec_rejected),
            spec_unusable: g(&self.spec_unusable),
            declined_items: g(&self.declined_items),
            unanswered_queries: g(&self.unanswered_queries),
            transient_errors: g(&self.transient_errors),
            refusals: g(&self.refusals),
            published: g(&self.published),
            carried: g(&self.carried),
        }
    }
}

fn bump(counter: &AtomicU64) {
    counter.fetch_add(1, Ordering::Relaxed);
}

/// Where an item's result goes: under the spec and ticket of the coordinator whose reply it came
/// in, together with the rest of that coordinator's results held ([`Holding`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Destination {
    spec_hash: u64,
    ticket: u128,
}

/// Longest a result waits by default for the node's next work request or its last item of that
/// coordinator before it is sent anyway ([`Holding`]): slower objectives still report every
/// 200 ms, and each report extends the lease (30 s by default). Since the node asks for more work
/// only when its items would last a few round trips, a lease of the paper problem lasts 20 ms
/// and more, and a hold of 20 ms sent many of them in two halves.
pub const DEFAULT_RESULT_HOLD: Duration = Duration::from_millis(200);

/// What becomes of one leased item: its fitness, or given back.
enum Outcome {
    Fitness(ResultItem),
    Declined(wire::ItemKey),
}

/// What the send task is handed: how many items of a destination were queued (before any of
/// their outcomes); the outcomes of one worker's batch (or of items given back) and when they
/// were ready; before a work request, a call for everything it holds, encoded, for the request
/// to carry (one message instead of two, and the coordinator counts them before it sizes the
/// lease); or result batches a request could not carry after all, to publish.
enum ToSend {
    Leased(Destination, usize),
    Outcomes(Vec<(Destination, Outcome)>, Instant),
    Flush(oneshot::Sender<Vec<Vec<u8>>>),
    Publish(Vec<Vec<u8>>),
}

/// The way to the send task. While it holds outcomes back it is woken only by what it must send
/// at once (a destination's last item done, a flush, items given back) or by its hold running
/// out, and takes the rest of its messages then: a wake-up per batch done would be a context
/// switch each on cores that the workers keep busy.
#[derive(Clone)]
struct Outcomes {
    messages: mpsc::UnboundedSender<ToSend>,
    signals: Arc<SendSignals>,
}

/// What wakes the send task, and when it sends every outcome as it comes.
#[derive(Default)]
struct SendSignals {
    urgent: Notify,
    /// A work query of this node is open. The coordinator may keep it until this node's results
    /// show room (it leases no more than the node declared, counting items it has no result
    /// for), as at a generation's end, so outcomes go as they come instead of when the node
    /// runs dry.
    asking: AtomicBool,
}

impl Outcomes {
    /// Queues `message`, and wakes the send task if it is `urgent` or the node is asking for
    /// work; Err once the task is gone.
    fn send(&self, message: ToSend, urgent: bool) -> Result<(), ()> {
        self.messages.send(message).map_err(|_| ())?;
        if urgent || self.asking() {
            self.wake();
        }
        Ok(())
    }

    /// Wakes the send task for what was queued before.
    fn wake(&self) {
        self.signals.urgent.notify_one();
    }

    fn asking(&self) -> bool {
        self.signals.asking.load(Ordering::Acquire)
    }

    /// Says whether a work query of this node is open.
    fn set_asking(&self, asking: bool) {
        self.signals.asking.store(asking, Ordering::Release);
    }
}

impl Drop for Outcomes {
    /// A sender that goes may be the last: the send task then sends what it holds and ends.
    fn drop(&mut self) {
        self.wake();
    }
}

struct Job {
    problem: Arc<dyn Problem>,
    destination: Destination,
    /// Items of the destination queued or being evaluated (shared by all its jobs): the worker
    /// that takes it to zero wakes the send task, whose results for it are then due.
    unfinished: Arc<AtomicUsize>,
    item: WorkItem,
}

/// Items waiting for a worker; `closed` once the node stops (workers then return).
#[derive(Default)]
struct Jobs {
    queued: VecDeque<Job>,
    closed: bool,
}

/// The queue between the fetch task and the worker threads.
#[derive(Default)]
struct Local {
    jobs: Mutex<Jobs>,
    ready: Condvar,
    /// Items queued or being evaluated.
    outstanding: AtomicUsize,
    /// The fetch task asks for more once `outstanding` is at most this ([`pace::low_water`]).
    low_water: AtomicUsize,
    /// How long the workers take per item, for [`pace::low_water`].
    item_time: ItemTime,
    /// Signalled by a worker when the items it finished leave `outstanding` at `low_water` or
    /// below: the fetch task is woken only when it will ask, not by every batch done (each
    /// wake-up is a context switch on cores that the workers keep busy).
    room: Notify,
}

/// A running evaluator node: a liveliness token, a fetch task, K threads and a send task.
pub struct EvaluatorNode {
    id: String,
    stats: Arc<Stats>,
    local: Arc<Local>,
    stop: watch::Sender<bool>,
    fetch: tokio::task::JoinHandle<()>,
    send: tokio::task::JoinHandle<()>,
    workers: Vec<std::thread::JoinHandle<()>>,
    token: zenoh::liveliness::LivelinessToken,
    /// The task answering questions for this process's info, if it answers them.
    info: Option<tokio::task::JoinHandle<()>>,
    fatal: watch::Receiver<Option<String>>,
}

static NODE_COUNTER: AtomicU64 = AtomicU64::new(0);

/// The text of the error reply Zenoh itself gives to a query that no queryable answered in time.
const ZENOH_TIMEOUT: &str = "Timeout";

impl EvaluatorNode {
    /// Starts a node on `session` (which it shares: several nodes, or a coordinator, may use one).
    pub async fn start(
        session: Session,
        options: EvaluatorOptions,
        builder: ProblemBuilder,
    ) -> Result<Self, BusError> {
        let stats = StatsHandle(Arc::new(Stats::default()));
        Self::start_with_stats(session, options, builder, &stats).await
    }

    /// Starts a node that counts into `stats` (a restarted node keeps its predecessor's figures).
    pub(super) async fn start_with_stats(
        session: Session,
        options: EvaluatorOptions,
        builder: ProblemBuilder,
        stats: &StatsHandle,
    ) -> Result<Self, BusError> {
        let keys = RunKeys::new(&options.run_id)?;
        let id = format!(
            "{}-{}",
            session.zid(),
            NODE_COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        let info = match options.answer_info {
            true => Some(super::roster::serve_info(&session, &keys, &id, options.threads).await?),
            false => None,
        };
        let token = session
            .liveliness()
            .declare_token(keys.evaluator(&id)?)
            .await
            .map_err(|e| {
                BusError::Zenoh(format!(
                    "cannot declare the evaluator's liveliness token: {e}"
                ))
            })?;
        let publisher = session
            .declare_publisher(keys.results())
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| BusError::Zenoh(format!("cannot declare the results publisher: {e}")))?;

        let stats = stats.0.clone();
        let target = target(options.threads, options.prefetch_per_thread);
        let local = Arc::new(Local {
            low_water: AtomicUsize::new(pace::low_water(target, options.threads, 1, None, None)),
            ..Local::default()
        });
        let (stop, stop_rx) = watch::channel(false);
        let (fatal_tx, fatal) = watch::channel(None);
        let (messages, results_rx) = mpsc::unbounded_channel();
        let signals = Arc::new(SendSignals::default());
        let results_tx = Outcomes {
            messages,
            signals: signals.clone(),
        };

        let workers = (0..options.threads)
            .map(|n| {
                let local = local.clone();
                let stats = stats.clone();
                let tx = results_tx.clone();
                std::thread::Builder::new()
                    .name(format!("dlga-eval-{n}"))
                    .spawn(move || work(&local, &stats, &tx))
                    .map_err(|e| BusError::Config(format!("cannot start an evaluator thread: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;

        let send = tokio::spawn(send_results(
            publisher,
            Header::new(keys.run_id()),
            id.clone(),
            results_rx,
            signals,
            stats.clone(),
            options.result_hold,
        ));
        let fetch = tokio::spawn(
            Fetcher {
                session,
                keys,
                id: id.clone(),
                options,
                builder,
                problems: HashMap::new(),
                local: local.clone(),
                stats: stats.clone(),
                fatal: fatal_tx,
                outcomes: results_tx,
                unfinished: HashMap::new(),
                host: super::roster::host_name(),
            }
            .run(stop_rx),
        );
        tracing::info!(evaluator = %id, "evaluator started");
        Ok(Self {
            id,
            stats,
            local,
            stop,
            fetch,
            send,
            workers,
            token,
            info,
            fatal,
        })
    }

    /// Waits until this node cannot go on and returns why: the coordinator refused it for good
    /// (another protocol version, or caught by verification) or, for a node with
    /// [`EvaluatorOptions::leave_on_unusable_spec`], a spec does not build here. It has then stopped
    /// fetching; the caller should [`stop`](Self::stop) it so that its token goes and its leases
    /// are re-issued at once. Never returns for a healthy node.
    pub async fn fatal(&self) -> String {
        let mut fatal = self.fatal.clone();
        let reason = match fatal.wait_for(Option::is_some).await {
            Ok(reason) => reason.clone(),
            Err(_) => None,
        };
        match reason {
            Some(reason) => reason,
            // The fetch task ended without a reason: the node was stopped.
            None => std::future::pending().await,
        }
    }

    /// This node's evaluator id (the last chunk of its liveliness key).
    pub fn id(&self) -> &str {
        &self.id
    }

    pub fn stats(&self) -> EvaluatorStats {
        self.stats.snapshot()
    }

    /// A handle that reads this node's figures after the node has moved elsewhere.
    pub fn stats_handle(&self) -> StatsHandle {
        StatsHandle(self.stats.clone())
    }

    /// Stops cleanly: no more work is fetched, running evaluations finish and are published,
    /// queued ones are abandoned (the coordinator re-issues them when the token goes).
    pub async fn stop(self) {
        let _ = self.stop.send(true);
        let _ = self.fetch.await;
        {
            let mut jobs = lock(&self.local.jobs);
            jobs.queued.clear();
            jobs.closed = true;
        }
        self.local.ready.notify_all();
        let workers = self.workers;
        let _ = tokio::task::spawn_blocking(move || {
            for w in workers {
                let _ = w.join();
            }
        })
        .await;
        let _ = self.send.await;
        if let Err(e) = self.token.undeclare().await {
            tracing::debug!(error = %e, "liveliness token already gone");
        }
        if let Some(info) = self.info {
            info.abort();
        }
        tracing::info!(evaluator = %self.id, "evaluator stopped");
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A worker that panicked cannot leave the queue inconsistent (pushes and pops are single
    // operations), so a poisoned lock is still usable.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// One worker thread: evaluate items until told to stop, as many at a time as the problem
/// evaluates together ([`Problem::batch_size`]) when that many of one problem are queued.
fn work(local: &Local, stats: &Stats, tx: &Outcomes) {
    yield_to_messages();
    loop {
        let batch = {
            let mut jobs = lock(&local.jobs);
            loop {
                if jobs.closed {
                    return;
                }
                if let Some(job) = jobs.queued.pop_front() {
                    let mut batch = vec![job];
                    let size = batch[0].problem.batch_size();
                    while batch.len() < size
                        && (jobs.queued.front())
                            .is_some_and(|next| Arc::ptr_eq(&next.problem, &batch[0].problem))
                    {
                        batch.extend(jobs.queued.pop_front());
                    }
                    break batch;
                }
                jobs = local.ready.wait(jobs).unwrap_or_else(|p| p.into_inner());
            }
        };
        let problem = &batch[0].problem;
        let genomes: Vec<&[f64]> = batch.iter().map(|j| j.item.genes.as_slice()).collect();
        let started = Instant::now();
        // A problem that panics on some genome gives a failed evaluation, not a dead thread.
        let results = evaluate_guarded(
            &genomes,
            |g| problem.evaluate_values_many(g),
            || (f64::NAN, Vec::new()),
        );
        local.item_time.record(started.elapsed(), batch.len());
        let outcomes: Vec<(Destination, Outcome)> = (batch.iter().zip(results))
            .map(|(job, (fitness, extra))| {
                bump(&stats.evaluated);
                let key = job.item.key;
                (
                    job.destination,
                    Outcome::Fitness(ResultItem {
                        key,
                        fitness,
                        extra,
                    }),
                )
            })
            .collect();
        let message = ToSend::Outcomes(outcomes, Instant::now());
        if tx.send(message, false).is_err() {
            return;
        }
        // Counted down after the outcomes are queued, so that the send task, woken by the last
        // of a destination's items, finds every outcome of it. Every job's count goes down
        // (`count`, unlike `any`, visits them all).
        let drains_a_destination = (batch.iter())
            .filter(|job| job.unfinished.fetch_sub(1, Ordering::AcqRel) == 1)
            .count()
            > 0;
        if drains_a_destination {
            tx.wake();
        }
        let before = local.outstanding.fetch_sub(batch.len(), Ordering::AcqRel);
        if before - batch.len() <= local.low_water.load(Ordering::Relaxed) {
            local.room.notify_one();
        }
    }
}

/// Lowers the calling worker thread's priority 5 steps of niceness below the process's, so that
/// the threads moving messages (Zenoh's, the tasks') run at once when they wake instead of
/// waiting for a simulation's time slice to end: a lease request, a result or the next
/// generation's work then waits microseconds rather than milliseconds on cores that every
/// worker keeps busy. Linux only (where a thread's niceness is its own); a refusal is harmless.
fn yield_to_messages() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain system calls on the calling thread (who = 0), no memory is passed.
    unsafe {
        const WORKER_NICENESS: i32 = 5;
        *libc::__errno_location() = 0;
        let now = libc::getpriority(libc::PRIO_PROCESS, 0);
        if *libc::__errno_location() == 0 {
            let lower = (now + WORKER_NICENESS).min(19);
            let _ = libc::setpriority(libc::PRIO_PROCESS, 0, lower);
        }
    }
}

/// Sends fitness values and items given back, one result batch per destination (spec and
/// ticket), as [`Holding`] lets them go: when the node has none of the destination's items left,
/// when the first of them has waited `hold`, or when it stops (published on the results key),
/// and before the node asks for more work (handed to the request, which carries them).
async fn send_results(
    publisher: zenoh::pubsub::Publisher<'static>,
    header: Header,
    evaluator: String,
    mut rx: mpsc::UnboundedReceiver<ToSend>,
    signals: Arc<SendSignals>,
    stats: Arc<Stats>,
    hold: Duration,
) {
    let mut holding = Holding::new(hold);
    let mut ready = Vec::new();
    loop {
        let open = match holding.deadline() {
            // Nothing held: the next outcome starts a hold, so any message is worth waking for.
            None => rx.recv_many(&mut ready, 4096).await > 0,
            Some(deadline) => {
                tokio::select! {
                    () = signals.urgent.notified() => {}
                    () = tokio::time::sleep_until(deadline.into()) => {}
                }
                take_queued(&mut rx, &mut ready)
            }
        };
        let now = Instant::now();
        let mut flush = None;
        let mut to_publish = Vec::new();
        for message in ready.drain(..) {
            match message {
                ToSend::Leased(destination, items) => holding.leased(destination, items),
                ToSend::Outcomes(outcomes, at) => {
                    for (destination, outcome) in outcomes {
                        holding.push(destination, outcome, at);
                    }
                }
                // One request at a time asks: a newer call finds nothing left for an older one.
                ToSend::Flush(carry) => flush = Some(carry),
                ToSend::Publish(batches) => to_publish.extend(batches),
            }
        }
        let mut due = Vec::new();
        let all = !open || flush.is_some() || signals.asking.load(Ordering::Acquire);
        for (destination, outcomes) in holding.take_due(now, all) {
            let mut batch = ResultBatch {
                header: header.clone(),
                spec_hash: destination.spec_hash,
                evaluator: evaluator.clone(),
                results: Vec::new(),
                declined: Vec::new(),
                mac: 0,
            };
            for outcome in outcomes {
                match outcome {
                    Outcome::Fitness(item) => batch.results.push(item),
                    Outcome::Declined(key) => batch.declined.push(key),
                }
            }
            batch.mac = batch.expected_mac(destination.ticket);
            match wire::encode(&batch) {
                Ok(bytes) => due.push(bytes),
                Err(e) => tracing::error!(error = %e, "could not encode results"),
            }
        }
        match flush {
            // A fetch task that has stopped asking leaves them to be published.
            Some(carry) => {
                if let Err(batches) = carry.send(due) {
                    to_publish.extend(batches);
                }
            }
            None => to_publish.extend(due),
        }
        for bytes in to_publish {
            match publisher.put(bytes).await {
                Ok(()) => bump(&stats.published),
                Err(e) => {
                    tracing::warn!(error = %e, "could not publish results; the coordinator will re-issue them")
                }
            }
        }
        if !open {
            return;
        }
    }
}

/// Moves every message queued now into `ready`; false once every sender is gone and none is left.
fn take_queued(rx: &mut mpsc::UnboundedReceiver<ToSend>, ready: &mut Vec<ToSend>) -> bool {
    loop {
        match rx.try_recv() {
            Ok(message) => ready.push(message),
            Err(mpsc::error::TryRecvError::Empty) => return true,
            Err(mpsc::error::TryRecvError::Disconnected) => return false,
        }
    }
}

struct Fetcher {
    session: Session,
    keys: RunKeys,
    id: String,
    options: EvaluatorOptions,
    builder: ProblemBuilder,
    /// Built problems by spec hash; `None` for a spec hash found unusable here.
    problems: HashMap<u64, Option<Arc<dyn Problem>>>,
    local: Arc<Local>,
    stats: Arc<Stats>,
    /// Set once this node cannot serve the run; the fetch loop then ends.
    fatal: watch::Sender<Option<String>>,
    /// To the send task: items queued, items given back, calls for what it holds.
    outcomes: Outcomes,
    /// Items queued or being evaluated, per destination (shared with their jobs).
    unfinished: HashMap<Destination, Arc<AtomicUsize>>,
    /// This machine's name, sent with every request (for the coordinator's log and status).
    host: String,
}

/// What one work query brought back, from every queryable that answered.
#[derive(Default)]
struct Round {
    /// A valid work batch of this run came (even an empty one).
    answered: bool,
    /// Items that came.
    items: usize,
    /// The last permanent refusal of this run.
    refusal: Option<Refusal>,
    /// The last transient failure: a Zenoh error (e.g. `Timeout`), an error reply that is not a
    /// permanent refusal, a failed query.
    transient: Option<String>,
    /// The coordinator has not seen this node's token yet (it was declared a moment ago): worth
    /// a log line only if it lasts.
    no_token: bool,
}

impl Round {
    /// Only permanent refusals came: the one kind of round that counts towards giving up.
    fn only_refused(&self) -> bool {
        self.refusal.is_some() && !self.answered && self.transient.is_none()
    }
}

/// The wait after a coordinator arrived, should its work queryable not be known here yet (its
/// token can come first): short, whatever the configured back-off.
const AFTER_ARRIVAL: Duration = Duration::from_millis(50);
/// Refusals for a token the coordinator has not seen, in a row, before they are logged (about
/// 10 s of back-off).
const QUIET_NO_TOKEN: u64 = 15;

/// Returns when a coordinator of the run declares its liveliness token (never without a
/// subscriber, or once it has closed).
async fn coordinator_arrived(
    coordinators: Option<
        &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    >,
) -> bool {
    let Some(coordinators) = coordinators else {
        return std::future::pending().await;
    };
    loop {
        match coordinators.recv_async().await {
            Ok(sample) if sample.kind() == zenoh::sample::SampleKind::Put => return true,
            Ok(_) => continue,
            Err(_) => return std::future::pending().await,
        }
    }
}

impl Fetcher {
    async fn run(mut self, mut stop: watch::Receiver<bool>) {
        let target = target(self.options.threads, self.options.prefetch_per_thread);
        let mut round_trips = RoundTrips::default();
        let (first_backoff, last_backoff) = self.options.backoff;
        let mut backoff = first_backoff;
        // Coordinators of the run that arrive: each ends a back-off at once. With history: a
        // peer that connects is asked for the tokens it has, so that a coordinator whose token
        // was declared while the link came up is not missed (without, only later ones come).
        let coordinators = self
            .session
            .liveliness()
            .declare_subscriber(self.keys.all_coordinators())
            .history(true)
            .await
            .inspect_err(|e| {
                tracing::debug!(error = %e, "no subscriber to coordinators' arrival; polling only")
            })
            .ok();
        // Since when nothing but permanent refusals came back.
        let mut refused_since: Option<Instant> = None;
        // Transient failures since the last answered query (logged once per burst).
        let mut burst = 0u64;
        loop {
            // Wait for room: ask only when what is held would last a few round trips.
            let low_water = pace::low_water(
                target,
                self.options.threads,
                self.grain(),
                round_trips.typical(),
                self.local.item_time.get(),
            );
            self.local.low_water.store(low_water, Ordering::Relaxed);
            loop {
                let notified = self.local.room.notified();
                if self.local.outstanding.load(Ordering::Acquire) <= low_water {
                    break;
                }
                tokio::select! {
                    _ = notified => {}
                    _ = stop.changed() => return,
                }
            }
            if *stop.borrow() {
                return;
            }
            let want = target - self.local.outstanding.load(Ordering::Acquire).min(target);
            // Whole batches of what its threads evaluate together, where there is room for one.
            let want = whole_grains(want, self.grain());
            let asked = Instant::now();
            // Results held back go with the request, so that the coordinator counts what this
            // node really holds when it sizes the lease.
            let (carry, carried) = oneshot::channel();
            let mut results = Vec::new();
            if self.outcomes.send(ToSend::Flush(carry), true).is_ok() {
                tokio::select! {
                    batches = carried => results = batches.unwrap_or_default(),
                    _ = stop.changed() => return,
                }
            }
            // A stop before the query is sent drops the results it carries: the node's token then
            // goes, and the coordinator re-issues their items at once.
            self.outcomes.set_asking(true);
            let round = tokio::select! {
                round = self.fetch(want, results) => round,
                _ = stop.changed() => return,
            };
            self.outcomes.set_asking(false);
            if self.fatal.borrow().is_some() {
                return;
            }
            if round.answered {
                if round.items > 0 {
                    round_trips.record(asked.elapsed());
                }
                backoff = first_backoff;
                if burst > 0 {
                    tracing::info!(errors = burst, "work queries answered again");
                    burst = 0;
                }
                refused_since = None;
                continue;
            }
            if round.only_refused() {
                let refusal = round.refusal.as_ref().map_or("", |r| r.text.as_str());
                let since = *refused_since.get_or_insert_with(|| {
                    tracing::warn!(
                        reason = refusal,
                        patience = ?self.options.refusal_patience,
                        "refused by the coordinator; stopping unless work comes before the patience runs out"
                    );
                    Instant::now()
                });
                if since.elapsed() >= self.options.refusal_patience {
                    let reason = format!("refused by the coordinator: {refusal}");
                    tracing::error!("{reason}");
                    self.fatal.send_replace(Some(reason));
                    return;
                }
            } else {
                refused_since = None;
                match &round.transient {
                    Some(error) => {
                        // Right after the start the token may still be on its way: that is
                        // said only if it lasts.
                        let quiet_start = round.no_token && burst < QUIET_NO_TOKEN;
                        if burst == 0 && !quiet_start || round.no_token && burst == QUIET_NO_TOKEN {
                            if error == ZENOH_TIMEOUT {
                                tracing::warn!("work query timed out; retrying");
                            } else {
                                tracing::warn!(error = %error, "work query failed; retrying");
                            }
                        } else {
                            tracing::debug!(error = %error, burst, "work query failed again");
                        }
                        burst += 1;
                    }
                    None => {
                        // Nobody answered: no coordinator yet, or it is restarting.
                        bump(&self.stats.unanswered_queries);
                        tracing::debug!(?backoff, "no coordinator answered the work request");
                    }
                }
            }
            let arrived = tokio::select! {
                _ = tokio::time::sleep(backoff) => false,
                arrived = coordinator_arrived(coordinators.as_ref()) => arrived,
                _ = stop.changed() => return,
            };
            backoff = if arrived {
                tracing::debug!("a coordinator arrived; asking for work at once");
                AFTER_ARRIVAL.min(first_backoff)
            } else {
                (backoff * 2).min(last_backoff)
            };
        }
    }

    /// A query to every queryable of `key`, all replies unconsolidated. The replies come through
    /// a channel of ours: when the node stops with a query still open, Zenoh's later replies
    /// are dropped quietly instead of being logged as errors of a closed channel.
    async fn query_all(
        &self,
        key: String,
        payload: Option<Vec<u8>>,
    ) -> zenoh::Result<mpsc::UnboundedReceiver<zenoh::query::Reply>> {
        let (tx, rx) = mpsc::unbounded_channel();
        let get = self
            .session
            .get(key)
            .consolidation(ConsolidationMode::None)
            .target(QueryTarget::All)
            .timeout(self.options.query_timeout)
            .callback(move |reply| {
                let _ = tx.send(reply);
            });
        match payload {
            Some(payload) => get.payload(payload).await?,
            None => get.await?,
        }
        Ok(rx)
    }

    /// Hands result batches that a work request could not carry to the send task, to publish.
    fn publish_instead(&self, results: Vec<Vec<u8>>) {
        if !results.is_empty() {
            let _ = self.outcomes.send(ToSend::Publish(results), true);
        }
    }

    /// Items a thread evaluates together: the largest batch of the problems built so far (1
    /// before the first).
    fn grain(&self) -> usize {
        (self.problems.values().flatten())
            .map(|p| p.batch_size().max(1))
            .max()
            .unwrap_or(1)
    }

    /// One work query to every queryable of the work key, carrying the encoded result batches
    /// `results` (published instead if the query cannot be sent); queues the work that came.
    async fn fetch(&mut self, want: usize, results: Vec<Vec<u8>>) -> Round {
        let mut round = Round::default();
        let capacity = target(self.options.threads, self.options.prefetch_per_thread);
        let request = WorkRequest {
            header: Header::new(self.keys.run_id()),
            evaluator: self.id.clone(),
            max_items: u32::try_from(want).unwrap_or(u32::MAX),
            threads: u32::try_from(self.options.threads).unwrap_or(u32::MAX),
            capacity: u32::try_from(capacity).unwrap_or(u32::MAX),
            host: self.host.clone(),
            grain: u32::try_from(self.grain()).unwrap_or(u32::MAX),
            results,
        };
        let payload = match wire::encode(&request) {
            Ok(payload) => payload,
            Err(e) => {
                self.publish_instead(request.results);
                round.transient = Some(e.to_string());
                return round;
            }
        };
        let carried = request.results.len() as u64;
        let mut replies = match self.query_all(self.keys.work(), Some(payload)).await {
            Ok(r) => r,
            Err(e) => {
                self.publish_instead(request.results);
                bump(&self.stats.transient_errors);
                round.transient = Some(format!("the query could not be sent: {e}"));
                return round;
            }
        };
        self.stats.carried.fetch_add(carried, Ordering::Relaxed);
        while let Some(reply) = replies.recv().await {
            match reply.result() {
                Ok(sample) => {
                    let batch = wire::decode::<WorkBatch>(&sample.payload().to_bytes())
                        .and_then(|b| b.header.check_run(self.keys.run_id()).map(|()| b));
                    match batch {
                        Ok(batch) => {
                            bump(&self.stats.work_replies);
                            round.answered = true;
                            round.items += batch.items.len();
                            self.enqueue(batch).await;
                        }
                        Err(e) => {
                            bump(&self.stats.rejected_replies);
                            tracing::warn!(error = %e, "work reply refused");
                        }
                    }
                }
                Err(e) => {
                    let bytes = e.payload().to_bytes();
                    let refusal = wire::decode::<Refusal>(&bytes)
                        .and_then(|r| r.header.check_run(self.keys.run_id()).map(|()| r));
                    match refusal {
                        Ok(refusal) if refusal.reason.is_permanent() => {
                            bump(&self.stats.refusals);
                            round.refusal = Some(refusal);
                        }
                        Ok(refusal) => {
                            bump(&self.stats.transient_errors);
                            round.no_token |= refusal.reason == wire::RefusalReason::NoToken;
                            round.transient = Some(format!("not served now: {}", refusal.text));
                        }
                        Err(_) => {
                            bump(&self.stats.transient_errors);
                            round.transient = Some(String::from_utf8_lossy(&bytes).into_owned());
                        }
                    }
                }
            }
        }
        round
    }

    async fn enqueue(&mut self, batch: WorkBatch) {
        if batch.items.is_empty() {
            return;
        }
        let destination = Destination {
            spec_hash: batch.spec_hash,
            ticket: batch.ticket,
        };
        let problem = match self.problem(batch.spec_hash).await {
            Usable::Yes(problem) => problem,
            Usable::Unknown => {
                // No valid spec came (its queryable did not answer): the leases expire.
                self.stats
                    .rejected_items
                    .fetch_add(batch.items.len() as u64, Ordering::Relaxed);
                return;
            }
            Usable::No => return self.decline(destination, batch.items),
        };
        let dimension = problem.variables().len();
        if let Some(item) = batch.items.iter().find(|i| i.genes.len() != dimension) {
            let misfit = wire::WireError::WrongDimension {
                found: item.genes.len(),
                expected: dimension,
            };
            self.unusable(batch.spec_hash, format!("work does not fit it: {misfit}"));
            return self.decline(destination, batch.items);
        }
        let items = batch.items.len();
        // Counted before any job is queued, here and at the send task, so that neither finds the
        // destination drained while its items are still to come.
        let unfinished = match self.unfinished.get(&destination) {
            Some(count) => count.clone(),
            None => {
                // A new coordinator or run: those with nothing left here are forgotten, so that a
                // node serving run after run keeps only the ones it still works for.
                (self.unfinished).retain(|_, count| count.load(Ordering::Acquire) > 0);
                self.unfinished.entry(destination).or_default().clone()
            }
        };
        unfinished.fetch_add(items, Ordering::AcqRel);
        let _ = self
            .outcomes
            .send(ToSend::Leased(destination, items), false);
        let jobs: Vec<Job> = batch
            .items
            .into_iter()
            .map(|item| Job {
                problem: problem.clone(),
                destination,
                unfinished: unfinished.clone(),
                item,
            })
            .collect();
        self.local
            .outstanding
            .fetch_add(jobs.len(), Ordering::AcqRel);
        lock(&self.local.jobs).queued.extend(jobs);
        self.local.ready.notify_all();
    }

    /// Gives items back to the coordinator that leased them: their spec is unusable here.
    fn decline(&self, destination: Destination, items: Vec<WorkItem>) {
        self.stats
            .declined_items
            .fetch_add(items.len() as u64, Ordering::Relaxed);
        let outcomes = (items.into_iter())
            .map(|item| (destination, Outcome::Declined(item.key)))
            .collect();
        let _ = self
            .outcomes
            .send(ToSend::Outcomes(outcomes, Instant::now()), true);
    }

    /// Marks a spec hash unusable here, or, for the coordinator's own node, stops the node.
    fn unusable(&mut self, hash: u64, why: String) {
        bump(&self.stats.spec_unusable);
        let reason = format!("the problem spec {hash:016x} is unusable here: {why}");
        if self.options.leave_on_unusable_spec {
            tracing::error!("{reason}");
            self.fatal.send_replace(Some(reason));
        } else {
            tracing::error!("{reason}; its items are given back and this evaluator goes on asking (run the same dlga version on coordinator and evaluators)");
        }
        self.problems.insert(hash, None);
    }

    /// The problem of a spec hash, fetched and built the first time it is seen.
    async fn problem(&mut self, hash: u64) -> Usable {
        if let Some(known) = self.problems.get(&hash) {
            return known.clone().map_or(Usable::No, Usable::Yes);
        }
        bump(&self.stats.spec_fetches);
        let mut replies = match self.query_all(self.keys.spec(), None).await {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!(error = %e, "spec query failed");
                return Usable::Unknown;
            }
        };
        while let Some(reply) = replies.recv().await {
            let Ok(sample) = reply.result() else {
                bump(&self.stats.spec_rejected);
                continue;
            };
            let spec = wire::decode::<SpecReply>(&sample.payload().to_bytes())
                .and_then(|s| s.check(self.keys.run_id(), hash).map(|()| s));
            match spec {
                Ok(spec) => {
                    return match (self.builder)(&spec.text) {
                        Ok(problem) => {
                            self.problems.insert(hash, Some(problem.clone()));
                            Usable::Yes(problem)
                        }
                        Err(e) => {
                            self.unusable(hash, format!("it does not build ({e})"));
                            Usable::No
                        }
                    };
                }
                Err(e) => {
                    bump(&self.stats.spec_rejected);
                    tracing::warn!(error = %e, "spec reply refused");
                }
            }
        }
        tracing::warn!(
            spec = format!("{hash:016x}"),
            "no valid problem spec received; the work will be re-issued"
        );
        Usable::Unknown
    }
}

/// Whether the items of a spec hash can be evaluated here.
enum Usable {
    Yes(Arc<dyn Problem>),
    /// The spec does not build, or work does not fit it.
    No,
    /// No valid spec came.
    Unknown,
}
