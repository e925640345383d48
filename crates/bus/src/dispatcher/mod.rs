//! The coordinator's dispatcher: a state machine with no sockets and no clock of its own.
//!
//! It takes events (a batch submitted by the GA, a work request from an evaluator, a result
//! batch, an evaluator's liveliness token gone, the sessions still connected, the coordinator's
//! own evaluation of a result under verification, the passing of time) and returns the replies to
//! send, so every rule below is tested in memory with a fake clock (`tests/bus/dispatcher.rs`);
//! [`super::coordinator`] only moves bytes between it and Zenoh.
//!
//! Rules:
//! - Evaluators are sessions with a token: a work request under an id without a liveliness token
//!   is refused ([`RefusalReason::NoToken`], not permanent) and leaves nothing behind; the table
//!   of evaluators is bounded ([`evaluators`]).
//! - Pull: an evaluator asks for up to N items when it has room; it gets at most its share of what
//!   is queued (guided self-scheduling: `queued / (2 × active evaluators)`, at least one), never
//!   more in all than it declared (threads × prefetch) nor than its share of the unfinished items
//!   (half of it beside other evaluators, or two grains a thread if that is more),
//!   so a fast evaluator, which asks more often, gets more work and the last items of a batch are
//!   spread out. Only evaluators that hold leases or asked within `park_timeout` count as
//!   active: tokens that never ask do not shrink anybody's share.
//! - A request that finds nothing for it is parked until work arrives or `park_timeout` passes
//!   (long polling). One request per evaluator is parked (a newer one takes the older one's place,
//!   which is answered empty), and parked requests are served in turn, so one evaluator asking
//!   hundreds of times a second stands once in the line.
//! - Every lease has a deadline, extended whenever its holder returns a kept result; an expired
//!   lease, or any lease of an evaluator whose token or session vanished, goes back to the front of
//!   the queue, and to another evaluator than the one that let it lapse when another is waiting.
//!   An evaluator that has not returned a kept result yet in this run is on probation: a lease it
//!   has held for `probation_takeover` goes to an evaluator that has nothing else to do, and it
//!   gets no more until it answers (a late answer that agrees with the kept one counts, and so
//!   does one, under its MAC, for a batch already closed).
//! - A result is kept only from an evaluator that holds or held the item's lease in this batch,
//!   under the MAC keyed with that evaluator's ticket (sent only in replies to its own queries);
//!   exactly one fitness is kept per key (island, generation, index). Everything else is refused
//!   and counted by reason (`not_leased`, `not_holder`, `duplicates`, `stale`, `foreign`,
//!   `untrusted`), with the sender's id at debug level.
//! - Verification (`verify_fraction`): a seeded random fraction of kept results waits for the
//!   coordinator's own evaluation ([`Dispatcher::next_check`]); a fitness that differs in one bit
//!   marks its evaluator untrusted: its leases are revoked, every result it gave in the open batch
//!   is computed again by others, and its later requests are refused ([`RefusalReason::Untrusted`]).
//! - Malformed, oversized, wrong-version, wrong-run and wrong-spec messages are refused and
//!   counted. A NaN fitness is a valid answer (the evaluation failed) and goes to the GA, which
//!   penalises it.

mod evaluators;

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

pub use evaluators::{session_of, Caught, KnownIds};
use evaluators::{Declared, Evaluators, Joined};

use super::wire::{
    self, Header, ItemKey, Refusal, RefusalReason, ResultBatch, WorkBatch, WorkItem, WorkRequest,
};
use dlga_ga::evaluate::EvalRequest;

/// Tunables of the dispatcher.
#[derive(Debug, Clone)]
pub struct DispatcherConfig {
    /// How long an evaluator may hold a lease without returning any result.
    pub lease_timeout: Duration,
    /// How long a work request with nothing to hand out waits before an empty reply.
    pub park_timeout: Duration,
    /// Most items in one lease, whatever an evaluator asks for.
    pub max_items_per_lease: usize,
    /// Most evaluators (liveliness tokens) tracked at once; more tokens are counted and ignored.
    pub max_evaluators: usize,
    /// How long a lease of an evaluator on probation (no kept result yet in this run) is its
    /// alone; after that an evaluator with nothing to do takes it over.
    pub probation_takeover: Duration,
    /// Fraction of the kept results that wait for the coordinator's own evaluation (0: none).
    pub verify_fraction: f64,
    /// Seed of the choice of the results to verify (`None`: from the operating system, so that
    /// no evaluator can tell which of its results will be checked).
    pub verify_seed: Option<u64>,
}

impl Default for DispatcherConfig {
    fn default() -> Self {
        Self {
            lease_timeout: Duration::from_secs(30),
            park_timeout: Duration::from_millis(1000),
            max_items_per_lease: 4096,
            max_evaluators: 4096,
            probation_takeover: Duration::from_secs(1),
            verify_fraction: 0.0,
            verify_seed: None,
        }
    }
}

/// What the dispatcher has seen, for the status JSON and for tests.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    pub batches: u64,
    pub submitted: u64,
    pub requests: u64,
    pub leased: u64,
    pub empty_replies: u64,
    /// Results kept (less those of an evaluator later caught, which are computed again).
    pub results: u64,
    pub failed_fitness: u64,
    pub duplicates: u64,
    pub stale: u64,
    /// Results for islands another coordinator process of a split run hosts (ignored).
    pub foreign: u64,
    /// Results for items of the open batch that nobody was leased.
    pub not_leased: u64,
    /// Results for leased items from an evaluator that never held that lease, or without the
    /// MAC of the holder's ticket.
    pub not_holder: u64,
    /// Work requests under an id without a liveliness token.
    pub no_token: u64,
    /// Liveliness tokens ignored because the table of evaluators was full.
    pub table_full: u64,
    /// Requests and results of evaluators caught by verification.
    pub untrusted: u64,
    pub reissued_expired: u64,
    pub reissued_lost: u64,
    /// Items given back by an evaluator whose spec does not build, re-issued at once.
    pub declined: u64,
    /// Leases of evaluators on probation taken over by an evaluator with nothing to do.
    pub taken_over: u64,
    /// Results the coordinator evaluated again and found equal bit for bit.
    pub verified: u64,
    /// Results the coordinator evaluated again and found different (each catches an evaluator).
    pub verify_mismatches: u64,
    pub rejected: u64,
    pub rejected_dimension: u64,
}

/// How many entries each of the dispatcher's tables holds, for tests that check what a flood
/// leaves behind (see [`Dispatcher::sizes`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TableSizes {
    /// Evaluators with a token.
    pub evaluators: usize,
    /// Evaluators caught by verification.
    pub untrusted: usize,
    /// Items of the open batch.
    pub entries: usize,
    /// Keys waiting to be handed out (some may be stale).
    pub queue: usize,
    /// Parked work requests.
    pub parked: usize,
    /// Results waiting for the coordinator's own evaluation.
    pub checks: usize,
}

/// The GA submitted a batch while another one is still open.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "a batch of {open} items is still being evaluated; take its results before submitting another"
)]
pub struct BatchOpen {
    pub open: usize,
}

#[derive(Debug)]
enum State {
    Queued,
    /// Granted at `issued`; the holder's last progress extends it.
    Leased {
        holder: Arc<str>,
        issued: Instant,
    },
    /// Kept from `by`, waiting for the coordinator's own evaluation.
    Checking {
        value: Value,
        by: Arc<str>,
    },
    /// Final; `by` is `None` when the coordinator itself gave it (wrong dimension, verification).
    Done {
        value: Value,
        by: Option<Arc<str>>,
    },
}

#[derive(Debug)]
struct Entry {
    genes: Vec<f64>,
    /// Positions in the submitted batch (a key listed twice gets the same fitness twice).
    positions: Vec<usize>,
    state: State,
    /// Every evaluator that held this item's lease in this batch: any of them may answer.
    holders: Vec<Arc<str>>,
}

struct Parked<T> {
    token: T,
    evaluator: Arc<str>,
    max_items: usize,
    deadline: Instant,
}

/// The answer to one work request.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    Work(WorkBatch),
    Refused(Refusal),
}

/// A reply to send: the request's handle and what to answer.
pub type Reply<T> = (T, Answer);

/// What an evaluation gave: the fitness and, for several objectives, the rest
/// ([`ResultItem::extra`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Value {
    pub fitness: f64,
    pub extra: Vec<f64>,
}

impl Value {
    /// A fitness and nothing else.
    pub fn single(fitness: f64) -> Value {
        Value {
            fitness,
            extra: Vec::new(),
        }
    }

    /// The same bits (NaN equal to the same NaN): a pure function computed twice agrees so.
    pub fn same_bits(&self, other: &Value) -> bool {
        self.fitness.to_bits() == other.fitness.to_bits()
            && self.extra.len() == other.extra.len()
            && self
                .extra
                .iter()
                .zip(&other.extra)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

/// The value of every item of a closed batch, in submission order, and which evaluator gave
/// each (`None`: the coordinator itself).
pub struct BatchResults {
    pub values: Vec<Value>,
    pub by: Vec<Option<Arc<str>>>,
}

/// The dispatcher. `T` is the reply handle of a work request (a Zenoh `Query` in the
/// coordinator, a plain number in tests); dropping it without a reply is how a request is refused.
pub struct Dispatcher<T> {
    run_id: String,
    spec_hash: u64,
    dimension: usize,
    config: DispatcherConfig,
    entries: HashMap<ItemKey, Entry>,
    batch_len: usize,
    remaining: usize,
    /// Keys to hand out, front first; may hold keys that were leased or done since (skipped).
    queue: VecDeque<ItemKey>,
    parked: VecDeque<Parked<T>>,
    evaluators: Evaluators,
    /// Results waiting for the coordinator's own evaluation, oldest first.
    checks: VecDeque<ItemKey>,
    sampler: ChaCha8Rng,
    /// Caught since the last [`Self::take_caught`].
    newly_caught: Vec<Caught>,
    /// The islands whose results are this dispatcher's (`None`: all); see [`Self::hosting`].
    hosted_islands: Option<Vec<u32>>,
    /// Evaluators whose first work request under their token came since the last
    /// [`Self::take_newcomers`] (at most `max_evaluators`).
    newcomers: Vec<Arc<str>>,
    counters: Counters,
}

impl<T> Dispatcher<T> {
    pub fn new(run_id: &str, spec_hash: u64, dimension: usize, config: DispatcherConfig) -> Self {
        Self {
            run_id: run_id.to_string(),
            spec_hash,
            dimension,
            entries: HashMap::new(),
            batch_len: 0,
            remaining: 0,
            queue: VecDeque::new(),
            parked: VecDeque::new(),
            evaluators: Evaluators::new(config.max_evaluators),
            checks: VecDeque::new(),
            sampler: ChaCha8Rng::seed_from_u64(config.verify_seed.unwrap_or_else(rand::random)),
            newly_caught: Vec::new(),
            hosted_islands: None,
            newcomers: Vec::new(),
            counters: Counters::default(),
            config,
        }
    }

    /// Only these islands' results are this dispatcher's: in a run split over coordinator
    /// processes, an evaluator serves them all and one result batch may mix their items, so the
    /// others' results are counted as `foreign` rather than `stale`.
    pub fn hosting(mut self, islands: Option<Vec<u32>>) -> Self {
        self.hosted_islands = islands;
        self
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The ids a work request may come from to be more than refused for want of a token (live
    /// and caught evaluators), shared and kept up to date: whoever holds it can refuse every
    /// other request ([`RefusalReason::NoToken`], [`Refusal::no_token`]) without this dispatcher
    /// (and counts those refusals itself: they are not in [`Counters::no_token`]).
    pub fn known_ids(&self) -> KnownIds {
        self.evaluators.known()
    }

    /// The size of every table the dispatcher keeps.
    pub fn sizes(&self) -> TableSizes {
        TableSizes {
            evaluators: self.evaluators.len(),
            untrusted: self.evaluators.untrusted_len(),
            entries: self.entries.len(),
            queue: self.queue.len(),
            parked: self.parked.len(),
            checks: self.checks.len(),
        }
    }

    /// Evaluators currently known to be alive (liveliness token seen).
    pub fn live_evaluators(&self) -> usize {
        self.evaluators.len()
    }

    /// Worker threads of the live evaluators, as they declared them in their requests.
    pub fn evaluator_threads(&self) -> u64 {
        self.evaluators.threads()
    }

    /// The ids of the evaluators currently known to be alive, sorted.
    pub fn evaluator_ids(&self) -> Vec<String> {
        let mut ids: Vec<String> = self.evaluators.ids().map(|id| id.to_string()).collect();
        ids.sort_unstable();
        ids
    }

    /// Every evaluator caught by verification in this run, sorted by id.
    pub fn untrusted(&self) -> Vec<Caught> {
        self.evaluators.caught()
    }

    /// The evaluators caught since the last call.
    pub fn take_caught(&mut self) -> Vec<Caught> {
        std::mem::take(&mut self.newly_caught)
    }

    /// Items of the open batch leased to `evaluator` now (granted and not yet answered).
    pub fn leased_to(&self, evaluator: &str) -> usize {
        self.evaluators.get(evaluator).map_or(0, |e| e.held)
    }

    /// Items of the open batch still without a final fitness.
    pub fn remaining(&self) -> usize {
        self.remaining
    }

    /// Opens a batch. Requests of the wrong dimension are answered NaN at once (and counted),
    /// so that a bad genome can never reach an evaluator.
    pub fn submit(
        &mut self,
        requests: &[EvalRequest],
        now: Instant,
    ) -> Result<Vec<Reply<T>>, BatchOpen> {
        if self.batch_len > 0 {
            return Err(BatchOpen {
                open: self.batch_len,
            });
        }
        self.counters.batches += 1;
        self.counters.submitted += requests.len() as u64;
        self.batch_len = requests.len();
        for (position, request) in requests.iter().enumerate() {
            let key = ItemKey::of(request);
            if let Some(entry) = self.entries.get_mut(&key) {
                entry.positions.push(position);
                continue;
            }
            let state = if request.genes.len() == self.dimension {
                self.queue.push_back(key);
                self.remaining += 1;
                State::Queued
            } else {
                self.counters.rejected_dimension += 1;
                State::Done {
                    value: Value::single(f64::NAN),
                    by: None,
                }
            };
            self.entries.insert(
                key,
                Entry {
                    genes: request.genes.clone(),
                    positions: vec![position],
                    state,
                    holders: Vec::new(),
                },
            );
        }
        Ok(self.serve_parked(now))
    }

    /// True when a batch is open and every item of it has a final fitness.
    pub fn is_complete(&self) -> bool {
        self.batch_len > 0 && self.remaining == 0
    }

    /// Whether the GA's thread has something to do: take a complete batch, or verify a result.
    pub fn has_work_for_the_ga(&self) -> bool {
        self.is_complete() || !self.checks.is_empty()
    }

    /// The fitness of every item of a complete batch, in submission order; closes the batch.
    pub fn take_results(&mut self) -> Option<Vec<f64>> {
        self.take_results_with_sources()
            .map(|r| r.values.into_iter().map(|v| v.fitness).collect())
    }

    /// [`Self::take_results`] with the evaluator that gave each fitness.
    pub fn take_results_with_sources(&mut self) -> Option<BatchResults> {
        if !self.is_complete() {
            return None;
        }
        let mut values = vec![Value::single(f64::NAN); self.batch_len];
        let mut by = vec![None; self.batch_len];
        for entry in self.entries.values() {
            if let State::Done { value, by: b } = &entry.state {
                for &p in &entry.positions {
                    values[p] = value.clone();
                    by[p] = b.clone();
                }
            }
        }
        self.entries.clear();
        self.queue.clear();
        self.checks.clear();
        self.batch_len = 0;
        Some(BatchResults { values, by })
    }

    /// An evaluator's liveliness token appeared.
    pub fn on_evaluator_joined(&mut self, evaluator: &str) {
        match self.evaluators.join(evaluator) {
            Joined::New | Joined::Known => {}
            Joined::Full => {
                self.counters.table_full += 1;
                tracing::debug!(evaluator, "token ignored: the table of evaluators is full");
            }
            Joined::Untrusted => {
                tracing::debug!(evaluator, "token of an untrusted evaluator ignored");
            }
        }
    }

    /// An evaluator's liveliness token vanished: its leases go back to the queue at once.
    pub fn on_evaluator_lost(&mut self, evaluator: &str, now: Instant) -> Vec<Reply<T>> {
        if self.evaluators.remove(evaluator).is_none() {
            return Vec::new();
        }
        self.parked.retain(|p| &*p.evaluator != evaluator);
        let lost = self.revoke_leases_of(evaluator);
        self.counters.reissued_lost += lost as u64;
        self.serve_parked(now)
    }

    /// The sessions connected to the coordinator now (`alive`, by Zenoh id): every evaluator whose
    /// id names another session is lost, even if a token under its id is still declared (by
    /// someone else: liveliness is by key, not by session).
    pub fn on_sessions(&mut self, alive: &HashSet<String>, now: Instant) -> Vec<Reply<T>> {
        let gone: Vec<Arc<str>> = self
            .evaluators
            .ids()
            .filter(|id| !alive.contains(session_of(id)))
            .cloned()
            .collect();
        let mut replies = Vec::new();
        for id in gone {
            tracing::info!(evaluator = %id, "evaluator's session is gone; re-issuing its work");
            replies.extend(self.on_evaluator_lost(&id, now));
        }
        replies
    }

    /// A work request was refused before it reached the dispatcher (another protocol version).
    pub fn note_refused_request(&mut self) {
        self.counters.rejected += 1;
    }

    /// A work request (the payload of a query on the work key) arrived: the result batches it
    /// carries are taken in first, as if they had come on the results key (they count whatever
    /// the request itself gets: a refusal, a lease, a place in the line), so that the lease is
    /// sized by what the node holds. Returns the replies (those the results free for parked
    /// requests, the request's own, unless it is parked, and that of a request of the same
    /// evaluator it replaces); a malformed request drops `token` unanswered.
    pub fn on_work_request(&mut self, token: T, payload: &[u8], now: Instant) -> Vec<Reply<T>> {
        self.on_work_request_with(token, payload, now, |d, batch| d.on_results(batch, now))
    }

    /// [`Dispatcher::on_work_request`], each carried result batch taken in by `take_in` (which
    /// must pass it to [`Dispatcher::on_results`]): for the coordinator, which also notes the
    /// sender's figures and wakes the GA when a batch is complete.
    pub fn on_work_request_with(
        &mut self,
        token: T,
        payload: &[u8],
        now: Instant,
        mut take_in: impl FnMut(&mut Self, &[u8]) -> Vec<Reply<T>>,
    ) -> Vec<Reply<T>> {
        let Some(mut request) = self.decode_work_request(payload) else {
            return Vec::new();
        };
        let mut replies = Vec::new();
        for batch in std::mem::take(&mut request.results) {
            replies.extend(take_in(self, &batch));
        }
        replies.extend(self.on_request(token, request, now));
        replies
    }

    /// The work request in `payload`, if it is one of this run (else counted as rejected).
    fn decode_work_request(&mut self, payload: &[u8]) -> Option<WorkRequest> {
        match wire::decode::<WorkRequest>(payload) {
            Ok(r) if r.header.check_run(&self.run_id).is_ok() => Some(r),
            Ok(r) => {
                tracing::warn!(run = %r.header.run_id, "work request for another run refused");
                self.counters.rejected += 1;
                None
            }
            Err(e) => {
                tracing::warn!(error = %e, "work request refused");
                self.counters.rejected += 1;
                None
            }
        }
    }

    /// A decoded work request of this run, whose result batches were taken in already.
    fn on_request(&mut self, token: T, request: WorkRequest, now: Instant) -> Vec<Reply<T>> {
        let id = request.evaluator.as_str();
        if self.evaluators.is_untrusted(id) {
            self.counters.untrusted += 1;
            tracing::debug!(
                evaluator = id,
                "work request of an untrusted evaluator refused"
            );
            return vec![(token, self.refusal(RefusalReason::Untrusted, id))];
        }
        let Some(evaluator) = self.evaluators.key(id) else {
            self.counters.no_token += 1;
            tracing::debug!(
                evaluator = id,
                "work request without a liveliness token refused"
            );
            return vec![(token, self.refusal(RefusalReason::NoToken, id))];
        };
        self.counters.requests += 1;
        let first = self
            .evaluators
            .get(id)
            .is_some_and(|e| e.last_request.is_none());
        if first && self.newcomers.len() < self.config.max_evaluators {
            self.newcomers.push(evaluator.clone());
        }
        let declared = Declared {
            threads: request.threads,
            capacity: request.capacity,
            grain: request.grain,
            host: &request.host,
        };
        self.evaluators.declare(id, declared, now);
        let max_items = request.max_items.max(1) as usize;
        let items = self.lease(&evaluator, max_items, now);
        if !items.is_empty() {
            let batch = self.work_batch(&evaluator, items);
            return vec![(token, batch)];
        }
        let parked = Parked {
            token,
            evaluator,
            max_items,
            deadline: now + self.config.park_timeout,
        };
        // One parked request per evaluator, in the place of its first: asking again and again
        // neither queues it twice nor moves it ahead of the others.
        match self
            .parked
            .iter_mut()
            .find(|p| p.evaluator == parked.evaluator)
        {
            Some(older) => {
                let older = std::mem::replace(older, parked);
                self.counters.empty_replies += 1;
                let empty = self.work_batch(&older.evaluator, Vec::new());
                vec![(older.token, empty)]
            }
            None => {
                self.parked.push_back(parked);
                Vec::new()
            }
        }
    }

    /// The evaluators (with a token) whose first work request came since the last call: the
    /// coordinator asks only these for their host, so that tokens that never ask cost no
    /// question.
    pub fn take_newcomers(&mut self) -> Vec<Arc<str>> {
        std::mem::take(&mut self.newcomers)
    }

    /// The evaluator that sent result batch `payload`, if the batch carries the MAC of that
    /// evaluator's ticket: only then may anything in it be put to that evaluator's name (anyone
    /// can write any id into a batch).
    pub fn authentic_sender(&self, payload: &[u8]) -> Option<String> {
        let batch = wire::decode::<ResultBatch>(payload).ok()?;
        let evaluator = self.evaluators.get(&batch.evaluator)?;
        (batch.mac == batch.expected_mac(evaluator.ticket)).then_some(batch.evaluator)
    }

    /// A result batch (the payload of a sample on the results key) arrived. Returns the replies
    /// to parked requests that the items it frees or gives back can now serve.
    pub fn on_results(&mut self, payload: &[u8], now: Instant) -> Vec<Reply<T>> {
        let batch = match wire::decode::<ResultBatch>(payload) {
            Ok(b) => b,
            Err(e) => {
                tracing::warn!(error = %e, "result batch refused");
                self.counters.rejected += 1;
                return Vec::new();
            }
        };
        if let Err(e) = batch.header.check_run(&self.run_id) {
            tracing::warn!(error = %e, "result batch refused");
            self.counters.rejected += 1;
            return Vec::new();
        }
        if batch.spec_hash != self.spec_hash {
            tracing::warn!(
                found = batch.spec_hash,
                expected = self.spec_hash,
                "result batch for another problem spec refused"
            );
            self.counters.rejected += 1;
            return Vec::new();
        }
        let sender = batch.evaluator.as_str();
        if self.evaluators.is_untrusted(sender) {
            self.counters.untrusted += (batch.results.len() + batch.declined.len()) as u64;
            tracing::debug!(
                evaluator = sender,
                "results of an untrusted evaluator refused"
            );
            return Vec::new();
        }
        let holder = self
            .evaluators
            .get(sender)
            .filter(|e| batch.mac == batch.expected_mac(e.ticket))
            .and_then(|_| self.evaluators.key(sender));
        for result in &batch.results {
            let value = Value {
                fitness: result.fitness,
                extra: result.extra.clone(),
            };
            self.keep(result.key, value, sender, holder.as_ref(), now);
        }
        if !batch.declined.is_empty() {
            self.take_back(&batch.declined, sender, holder.as_ref());
        }
        self.serve_parked(now)
    }

    /// One result of a batch: kept if `holder` (the sender, proven by its MAC) holds or held the
    /// item's lease and the item has no final fitness yet.
    fn keep(
        &mut self,
        key: ItemKey,
        value: Value,
        sender: &str,
        holder: Option<&Arc<str>>,
        now: Instant,
    ) {
        let Some(entry) = self.entries.get_mut(&key) else {
            let hosted = self
                .hosted_islands
                .as_ref()
                .is_none_or(|h| h.contains(&key.island));
            if hosted {
                self.counters.stale += 1;
                if let Some(e) = holder.and_then(|h| self.evaluators.get_mut(h)) {
                    e.late += 1;
                }
            } else {
                self.counters.foreign += 1;
            }
            return;
        };
        let Some(holder) = holder.filter(|h| entry.holders.contains(h)) else {
            if entry.holders.is_empty() {
                self.counters.not_leased += 1;
                tracing::debug!(
                    evaluator = sender,
                    ?key,
                    "result for an item never leased refused"
                );
            } else {
                self.counters.not_holder += 1;
                tracing::debug!(
                    evaluator = sender,
                    ?key,
                    "result from an evaluator that does not hold the lease refused"
                );
            }
            return;
        };
        match &entry.state {
            State::Done { value: kept, .. } | State::Checking { value: kept, .. } => {
                self.counters.duplicates += 1;
                if kept.same_bits(&value) {
                    if let Some(e) = self.evaluators.get_mut(holder) {
                        e.agreed += 1;
                    }
                }
                return;
            }
            State::Leased {
                holder: current, ..
            } => {
                if let Some(e) = self.evaluators.get_mut(current) {
                    e.held -= 1;
                }
            }
            State::Queued => {}
        }
        let failed = !value.fitness.is_finite();
        let checked = self.config.verify_fraction > 0.0
            && self.sampler.random::<f64>() < self.config.verify_fraction;
        if checked {
            entry.state = State::Checking {
                value,
                by: holder.clone(),
            };
            self.checks.push_back(key);
        } else {
            entry.state = State::Done {
                value,
                by: Some(holder.clone()),
            };
            self.remaining -= 1;
        }
        self.counters.results += 1;
        if failed {
            self.counters.failed_fitness += 1;
        }
        // The holder is alive and working: its other leases (prefetched items) stay its own.
        if let Some(e) = self.evaluators.get_mut(holder) {
            e.kept += 1;
            e.last_progress = Some(now);
        }
    }

    /// Items an evaluator gives back (its spec does not build): queued again at once, and it gets
    /// no more leases from this dispatcher, whose spec cannot change.
    fn take_back(&mut self, keys: &[ItemKey], sender: &str, holder: Option<&Arc<str>>) {
        let Some(holder) = holder else {
            self.counters.not_holder += keys.len() as u64;
            tracing::debug!(
                evaluator = sender,
                "items given back without the holder's MAC refused"
            );
            return;
        };
        let mut back = Vec::new();
        for key in keys {
            let Some(entry) = self.entries.get_mut(key) else {
                continue;
            };
            if matches!(&entry.state, State::Leased { holder: h, .. } if h == holder) {
                entry.state = State::Queued;
                back.push(*key);
            }
        }
        if let Some(e) = self.evaluators.get_mut(holder) {
            e.held -= back.len();
            e.declined = true;
        }
        tracing::info!(evaluator = %holder, items = back.len(), "items given back; re-issuing them");
        self.counters.declined += back.len() as u64;
        self.requeue_front(back);
    }

    /// The next result to evaluate again and compare, with its genes (`verify_fraction`).
    pub fn next_check(&mut self) -> Option<(ItemKey, Vec<f64>)> {
        while let Some(key) = self.checks.pop_front() {
            if let Some(entry) = self.entries.get(&key) {
                if matches!(entry.state, State::Checking { .. }) {
                    return Some((key, entry.genes.clone()));
                }
            }
        }
        None
    }

    /// The coordinator's own value of an item taken with [`Self::next_check`]. Equal bits
    /// make the kept result final; other bits catch its evaluator. Either way the coordinator's
    /// value is final, also for an item that went back to the queue meanwhile.
    pub fn on_checked(&mut self, key: ItemKey, value: Value, now: Instant) -> Vec<Reply<T>> {
        let Some(entry) = self.entries.get_mut(&key) else {
            return Vec::new();
        };
        let liar = match &mut entry.state {
            State::Done { .. } => return Vec::new(),
            State::Checking { value: kept, by } if kept.same_bits(&value) => {
                self.counters.verified += 1;
                let (value, by) = (std::mem::take(kept), Some(by.clone()));
                entry.state = State::Done { value, by };
                self.remaining -= 1;
                return Vec::new();
            }
            State::Checking { value: kept, by } => {
                tracing::warn!(evaluator = %by, ?key, kept = ?kept, computed = ?value, "fitness differs from the coordinator's own evaluation");
                self.counters.verify_mismatches += 1;
                // Its result is not the one kept.
                self.counters.results -= 1;
                Some(by.clone())
            }
            State::Leased { holder, .. } => {
                if let Some(e) = self.evaluators.get_mut(holder) {
                    e.held -= 1;
                }
                None
            }
            State::Queued => None,
        };
        entry.state = State::Done { value, by: None };
        self.remaining -= 1;
        if let Some(liar) = liar {
            return self.untrust(&liar, now);
        }
        Vec::new()
    }

    /// Takes everything from an evaluator caught returning a wrong fitness: its leases, the
    /// results it gave in the open batch (computed again by others) and its place in the table.
    fn untrust(&mut self, liar: &Arc<str>, now: Instant) -> Vec<Reply<T>> {
        let mut replies = Vec::new();
        if let Some(at) = self.parked.iter().position(|p| &p.evaluator == liar) {
            if let Some(p) = self.parked.remove(at) {
                let refusal = self.refusal(RefusalReason::Untrusted, liar);
                replies.push((p.token, refusal));
            }
        }
        self.revoke_leases_of(liar);
        let mut again: Vec<ItemKey> = Vec::new();
        for (key, entry) in &mut self.entries {
            let given = match &entry.state {
                State::Done { by: Some(by), .. } | State::Checking { by, .. } => by == liar,
                _ => false,
            };
            if given {
                if matches!(entry.state, State::Done { .. }) {
                    self.remaining += 1;
                }
                entry.state = State::Queued;
                entry.holders.retain(|h| h != liar);
                again.push(*key);
            }
        }
        again.sort_unstable();
        self.counters.results -= again.len() as u64;
        self.requeue_front(again);
        if let Some(caught) = self.evaluators.untrust(liar) {
            tracing::error!(evaluator = %caught.evaluator, host = %caught.host, "evaluator returned a wrong fitness: its work is revoked, its results in this batch are computed again, and it gets no more work");
            self.newly_caught.push(caught);
        }
        replies.extend(self.serve_parked(now));
        replies
    }

    /// Time passed: expired leases go back to the queue, requests parked too long get an empty
    /// reply (so the evaluator asks again rather than its query timing out).
    pub fn on_tick(&mut self, now: Instant) -> Vec<Reply<T>> {
        let timeout = self.config.lease_timeout;
        let evaluators = &self.evaluators;
        let mut expired: Vec<(ItemKey, Arc<str>)> = self
            .entries
            .iter()
            .filter_map(|(k, e)| match &e.state {
                State::Leased { holder, issued } => {
                    let progress = evaluators.get(holder).and_then(|e| e.last_progress);
                    let last = progress.map_or(*issued, |p| p.max(*issued));
                    (last + timeout <= now).then(|| (*k, holder.clone()))
                }
                _ => None,
            })
            .collect();
        expired.sort_unstable();
        if !expired.is_empty() {
            tracing::info!(items = expired.len(), "leases expired; re-issuing");
        }
        self.counters.reissued_expired += expired.len() as u64;
        let mut keys = Vec::with_capacity(expired.len());
        for (key, holder) in expired {
            if let Some(e) = self.evaluators.get_mut(&holder) {
                e.held -= 1;
            }
            keys.push(key);
        }
        self.requeue_front(keys);
        let mut replies = self.serve_parked(now);
        while self.parked.front().is_some_and(|p| p.deadline <= now) {
            if let Some(p) = self.parked.pop_front() {
                self.counters.empty_replies += 1;
                let empty = self.work_batch(&p.evaluator, Vec::new());
                replies.push((p.token, empty));
            }
        }
        replies
    }

    /// Puts every item leased to `evaluator` back at the front of the queue; returns how many.
    fn revoke_leases_of(&mut self, evaluator: &str) -> usize {
        let mut keys: Vec<ItemKey> = self
            .entries
            .iter()
            .filter(
                |(_, e)| matches!(&e.state, State::Leased { holder, .. } if &**holder == evaluator),
            )
            .map(|(k, _)| *k)
            .collect();
        keys.sort_unstable();
        let n = keys.len();
        for key in &keys {
            if let Some(entry) = self.entries.get_mut(key) {
                entry.state = State::Queued;
            }
        }
        if let Some(e) = self.evaluators.get_mut(evaluator) {
            e.held = 0;
        }
        self.requeue_front(keys);
        n
    }

    fn requeue_front(&mut self, mut keys: Vec<ItemKey>) {
        // Re-issued items go first: the batch cannot complete without them.
        while let Some(key) = keys.pop() {
            if let Some(entry) = self.entries.get_mut(&key) {
                entry.state = State::Queued;
                self.queue.push_front(key);
            }
        }
    }

    /// Serves parked requests in turn, each with what it may have now.
    fn serve_parked(&mut self, now: Instant) -> Vec<Reply<T>> {
        let mut replies = Vec::new();
        let mut i = 0;
        while i < self.parked.len() && self.has_work_to_give() {
            let (evaluator, max_items) =
                (self.parked[i].evaluator.clone(), self.parked[i].max_items);
            let items = self.lease(&evaluator, max_items, now);
            if items.is_empty() {
                i += 1;
                continue;
            }
            if let Some(p) = self.parked.remove(i) {
                let batch = self.work_batch(&p.evaluator, items);
                replies.push((p.token, batch));
            }
        }
        replies
    }

    /// Something is queued, or an evaluator on probation holds leases that may be taken over.
    fn has_work_to_give(&self) -> bool {
        !self.queue.is_empty() || self.evaluators.on_probation_holding()
    }

    /// How many items `evaluator` may be granted now: what it asks, what its declared capacity
    /// leaves, its guided share of the queue and (half) its share of the unfinished items, both
    /// counted in its grains (the items a thread of it evaluates together), and whole grains of
    /// that while it may have more than one: an evaluator that steps designs in lanes of 4 and
    /// gets 3 runs two lanes and one alone, at about 1.7 times the cost of each in a full group.
    fn allowance(&self, evaluator: &Arc<str>, max_items: usize, now: Instant) -> usize {
        let Some(e) = self.evaluators.get(evaluator) else {
            return 0;
        };
        // Gave items back, or, on probation, let leases be taken over: nothing more until it
        // answers.
        if e.declined || e.on_probation() && e.taken_over > 0 {
            return 0;
        }
        let active = self.evaluators.active(now, self.config.park_timeout).max(1);
        let grain = e.grain;
        let guided = self.queue.len().div_ceil(2 * active * grain).max(1) * grain;
        // Beside other evaluators, half its share of the unfinished items, so that a batch's
        // last items wait here for whoever runs out first (a node cannot hand on what it has
        // queued, and its items may take five times as long as another's), but two grains a
        // thread, so that none of its threads waits for a round trip while its next grain is on
        // the way. Alone, its threads share its queue.
        let halves = if active > 1 { 2 } else { 1 };
        let share = self.remaining.div_ceil(halves * active * grain).max(1) * grain;
        let fair = share.max(2 * (e.threads.max(1) as usize) * grain);
        let n = max_items
            .min(e.capacity.saturating_sub(e.held))
            .min(fair.saturating_sub(e.held))
            .min(guided)
            .min(self.config.max_items_per_lease);
        whole_grains(n, grain)
    }

    fn lease(&mut self, evaluator: &Arc<str>, max_items: usize, now: Instant) -> Vec<WorkItem> {
        let n = self.allowance(evaluator, max_items, now);
        if n == 0 {
            return Vec::new();
        }
        // An item this evaluator held before (its lease expired) goes to another one if another
        // is waiting.
        let others_waiting = self.parked.iter().any(|p| &p.evaluator != evaluator);
        let mut keys = Vec::with_capacity(n);
        let mut set_aside = Vec::new();
        while keys.len() < n {
            let Some(key) = self.queue.pop_front() else {
                break;
            };
            let Some(entry) = self.entries.get(&key) else {
                continue;
            };
            if !matches!(entry.state, State::Queued) {
                continue;
            }
            if others_waiting && entry.holders.contains(evaluator) {
                set_aside.push(key);
                continue;
            }
            keys.push(key);
        }
        for key in set_aside.into_iter().rev() {
            self.queue.push_front(key);
        }
        if keys.len() < n && self.evaluators.on_probation_holding() {
            self.take_over(evaluator, n - keys.len(), now, &mut keys);
        }
        let mut items = Vec::with_capacity(keys.len());
        for key in keys {
            let Some(entry) = self.entries.get_mut(&key) else {
                continue;
            };
            entry.state = State::Leased {
                holder: evaluator.clone(),
                issued: now,
            };
            if !entry.holders.contains(evaluator) {
                entry.holders.push(evaluator.clone());
            }
            items.push(WorkItem {
                key,
                genes: entry.genes.clone(),
            });
        }
        if let Some(e) = self.evaluators.get_mut(evaluator) {
            e.held += items.len();
        }
        self.counters.leased += items.len() as u64;
        items
    }

    /// Up to `n` leases, held for `probation_takeover` by evaluators with no kept result yet,
    /// for `evaluator`, which has nothing else to do: an evaluator that takes work and never
    /// answers holds up nobody for long. The former holder may still answer (first result wins).
    fn take_over(&mut self, evaluator: &Arc<str>, n: usize, now: Instant, keys: &mut Vec<ItemKey>) {
        let patience = self.config.probation_takeover;
        let evaluators = &self.evaluators;
        let mut stuck: Vec<(Instant, ItemKey, Arc<str>)> = self
            .entries
            .iter()
            .filter_map(|(k, e)| match &e.state {
                State::Leased { holder, issued }
                    if holder != evaluator
                        && *issued + patience <= now
                        && evaluators.get(holder).is_some_and(|h| h.on_probation()) =>
                {
                    Some((*issued, *k, holder.clone()))
                }
                _ => None,
            })
            .collect();
        stuck.sort_unstable();
        for (_, key, holder) in stuck.into_iter().take(n) {
            if let Some(h) = self.evaluators.get_mut(&holder) {
                h.held -= 1;
                h.taken_over += 1;
            }
            tracing::debug!(evaluator = %holder, taken_by = %evaluator, ?key, "lease of an evaluator on probation taken over");
            self.counters.taken_over += 1;
            keys.push(key);
        }
    }

    fn work_batch(&self, evaluator: &str, items: Vec<WorkItem>) -> Answer {
        Answer::Work(WorkBatch {
            header: Header::new(&self.run_id),
            spec_hash: self.spec_hash,
            ticket: self.evaluators.get(evaluator).map_or(0, |e| e.ticket),
            items,
        })
    }

    fn refusal(&self, reason: RefusalReason, evaluator: &str) -> Answer {
        let text = match reason {
            RefusalReason::NoToken => return Answer::Refused(Refusal::no_token(&self.run_id)),
            RefusalReason::Untrusted => format!(
                "evaluator {evaluator:?} returned a fitness that differs from the coordinator's own evaluation: it gets no more work in this run"
            ),
            RefusalReason::ProtocolVersion { .. } | RefusalReason::Unavailable => {
                format!("{reason:?}")
            }
        };
        Answer::Refused(Refusal::new(&self.run_id, reason, text))
    }
}

/// `n` rounded down to whole grains while that leaves at least one (a smaller `n` stays).
pub(crate) fn whole_grains(n: usize, grain: usize) -> usize {
    if n > grain {
        n - n % grain
    } else {
        n
    }
}
