//! The dispatcher's table of evaluators: who holds a liveliness token, what each declared, the
//! secret ticket its results must be keyed with, what it holds and whether it has proved itself.
//!
//! The table is bounded ([`super::DispatcherConfig::max_evaluators`]): a work request under an id
//! with no token is refused without leaving anything behind, and tokens beyond the bound are
//! counted and ignored, so that ids made up by the thousand cost the coordinator no memory.
//! Evaluators that were caught returning a wrong fitness are kept apart (bounded the same way),
//! so that their later requests are refused by name.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// Tokens on their way to the table that [`KnownIds`] holds beyond the table's own ids.
const MAX_EXPECTED: usize = 1024;

/// Longest host name kept from a work request (it is self-declared and only shown).
const MAX_HOST_CHARS: usize = 64;

/// Largest grain taken from a work request: a problem's batches are a few designs (4 lanes), and
/// a made-up one must not make every lease of a queue a single huge one.
const MAX_GRAIN: usize = 64;

/// What an evaluator says of itself in each work request.
#[derive(Debug, Clone, Copy)]
pub(super) struct Declared<'a> {
    pub threads: u32,
    pub capacity: u32,
    pub grain: u32,
    pub host: &'a str,
}

/// One evaluator with a liveliness token.
#[derive(Debug)]
pub(super) struct Evaluator {
    /// Worker threads, as declared in its last request (0 before it asked).
    pub threads: u32,
    /// Items it may hold at once, as declared (threads x prefetch).
    pub capacity: usize,
    /// Items a thread of it evaluates together, as declared (bounded: see `MAX_GRAIN`).
    pub grain: usize,
    pub host: String,
    /// The key of the MAC its result batches carry; sent only in replies to its own queries.
    pub ticket: u128,
    /// Items leased to it now (granted and not answered).
    pub held: usize,
    /// Results kept from it in this run; 0 means on probation (see `DispatcherConfig`).
    pub kept: u64,
    /// When it last returned a kept result: renews all its leases at once.
    pub last_progress: Option<Instant>,
    /// When it last asked for work.
    pub last_request: Option<Instant>,
    /// It gave items back because the spec does not build there: it gets no more leases.
    pub declined: bool,
    /// Its leases taken over while it was on probation.
    pub taken_over: u64,
    /// Results from it that came after another's for the same item and agreed bit for bit: not
    /// kept, but proof that it works (a slow start whose leases were taken over).
    pub agreed: u64,
    /// Results from it, under its valid MAC, for a batch already closed: not kept and not
    /// comparable any more, but proof that it is alive and computing (a slow start whose
    /// taken-over items were all answered by others before its answers came).
    pub late: u64,
}

impl Evaluator {
    /// No result of it kept or confirmed yet in this run.
    pub fn on_probation(&self) -> bool {
        self.kept == 0 && self.agreed == 0 && self.late == 0
    }
}

/// An evaluator caught by `--verify`: its id and the host it said it runs on.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Caught {
    pub evaluator: String,
    pub host: String,
}

/// Why a token was not taken into the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Joined {
    New,
    Known,
    Full,
    Untrusted,
}

/// The ids of the table (live and caught), readable without the dispatcher: a copy kept beside
/// it behind a lock of its own, so that the coordinator refuses a work request under any other
/// id on Zenoh's thread, without the dispatcher's lock and without queueing it behind honest
/// requests ([`super::Dispatcher::known_ids`]). Bounded: the table's ids, and at most
/// [`MAX_EXPECTED`] tokens on their way to it.
#[derive(Debug, Clone, Default)]
pub struct KnownIds {
    ids: Arc<RwLock<HashSet<Arc<str>>>>,
    /// Most ids held: the table's two bounds, and room for tokens on their way to it.
    bound: usize,
}

impl KnownIds {
    /// A request under `id` must go to the dispatcher: it has a token, or was caught.
    pub fn contains(&self, id: &str) -> bool {
        self.ids
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .contains(id)
    }

    /// A token under `id` has just appeared and is on its way to the dispatcher, which takes it
    /// or forgets it: requests under `id` go to the dispatcher from now on (a request may come
    /// right behind its token, before the dispatcher has it). Ignored beyond the bound.
    pub fn expect(&self, id: &str) {
        let mut ids = self.ids.write().unwrap_or_else(|p| p.into_inner());
        if ids.len() < self.bound && !ids.contains(id) {
            ids.insert(Arc::from(id));
        }
    }

    fn insert(&self, id: Arc<str>) {
        self.ids
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .insert(id);
    }

    fn remove(&self, id: &str) {
        self.ids
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .remove(id);
    }

    pub fn len(&self) -> usize {
        self.ids.read().unwrap_or_else(|p| p.into_inner()).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The live evaluators, and the ones caught lying.
#[derive(Debug, Default)]
pub(super) struct Evaluators {
    live: HashMap<Arc<str>, Evaluator>,
    untrusted: HashMap<Arc<str>, String>,
    max: usize,
    /// The keys of `live` and `untrusted`, kept in step with them.
    known: KnownIds,
}

impl Evaluators {
    pub fn new(max: usize) -> Self {
        let max = max.max(1);
        Self {
            max,
            known: KnownIds {
                ids: Arc::default(),
                bound: 2 * max + MAX_EXPECTED,
            },
            ..Self::default()
        }
    }

    pub fn join(&mut self, id: &str) -> Joined {
        if self.untrusted.contains_key(id) {
            return Joined::Untrusted;
        }
        if self.live.contains_key(id) {
            return Joined::Known;
        }
        if self.live.len() >= self.max {
            // It may have been expected (`KnownIds::expect`): it is not in the table after all.
            self.known.remove(id);
            return Joined::Full;
        }
        let id: Arc<str> = Arc::from(id);
        self.known.insert(id.clone());
        self.live.insert(
            id,
            Evaluator {
                threads: 0,
                capacity: 1,
                grain: 1,
                host: String::new(),
                // Unpredictable (the thread RNG is seeded from the OS): a session that never
                // received this evaluator's work reply cannot guess it.
                ticket: rand::random(),
                held: 0,
                kept: 0,
                last_progress: None,
                last_request: None,
                declined: false,
                taken_over: 0,
                agreed: 0,
                late: 0,
            },
        );
        Joined::New
    }

    pub fn remove(&mut self, id: &str) -> Option<Evaluator> {
        let removed = self.live.remove(id)?;
        if !self.untrusted.contains_key(id) {
            self.known.remove(id);
        }
        Some(removed)
    }

    /// The ids of the table, shared (see [`KnownIds`]).
    pub fn known(&self) -> KnownIds {
        self.known.clone()
    }

    pub fn get(&self, id: &str) -> Option<&Evaluator> {
        self.live.get(id)
    }

    pub fn get_mut(&mut self, id: &str) -> Option<&mut Evaluator> {
        self.live.get_mut(id)
    }

    /// The table's own copy of an id, so that leases share it instead of copying the string.
    pub fn key(&self, id: &str) -> Option<Arc<str>> {
        self.live.get_key_value(id).map(|(k, _)| k.clone())
    }

    pub fn is_untrusted(&self, id: &str) -> bool {
        self.untrusted.contains_key(id)
    }

    /// Moves a live evaluator to the untrusted ones (bounded: the oldest are not evicted, the
    /// newest beyond the bound are not remembered, and it is still refused while it has no token).
    pub fn untrust(&mut self, id: &str) -> Option<Caught> {
        let (key, evaluator) = self.live.remove_entry(id)?;
        if self.untrusted.len() < self.max {
            self.untrusted.insert(key, evaluator.host.clone());
        } else {
            self.known.remove(id);
        }
        Some(Caught {
            evaluator: id.to_string(),
            host: evaluator.host,
        })
    }

    /// Records what a request declared, and when it came.
    pub fn declare(&mut self, id: &str, declared: Declared<'_>, now: Instant) {
        if let Some(e) = self.live.get_mut(id) {
            let Declared {
                threads,
                capacity,
                grain,
                host,
            } = declared;
            e.last_request = Some(now);
            e.threads = threads;
            e.capacity = (capacity as usize).max(1);
            e.grain = (grain as usize).clamp(1, MAX_GRAIN);
            if e.host.is_empty() {
                e.host = host.chars().take(MAX_HOST_CHARS).collect();
            }
        }
    }

    pub fn len(&self) -> usize {
        self.live.len()
    }

    pub fn untrusted_len(&self) -> usize {
        self.untrusted.len()
    }

    pub fn threads(&self) -> u64 {
        self.live.values().map(|e| u64::from(e.threads)).sum()
    }

    pub fn ids(&self) -> impl Iterator<Item = &Arc<str>> {
        self.live.keys()
    }

    /// Evaluators holding leases now or asking for work within `recent`: the ones that share
    /// the work (a token that never asks is not one of them).
    pub fn active(&self, now: Instant, recent: Duration) -> usize {
        self.live
            .values()
            .filter(|e| e.held > 0 || e.last_request.is_some_and(|t| t + recent > now))
            .count()
    }

    /// Some evaluator with no kept result yet holds leases (which may be taken over).
    pub fn on_probation_holding(&self) -> bool {
        self.live.values().any(|e| e.on_probation() && e.held > 0)
    }

    /// The caught evaluators, sorted by id.
    pub fn caught(&self) -> Vec<Caught> {
        let mut all: Vec<Caught> = self
            .untrusted
            .iter()
            .map(|(id, host)| Caught {
                evaluator: id.to_string(),
                host: host.clone(),
            })
            .collect();
        all.sort_by(|a, b| a.evaluator.cmp(&b.evaluator));
        all
    }
}

/// The session part of an evaluator id (`<session zid>-<node number>`), or the whole id.
pub fn session_of(id: &str) -> &str {
    id.rsplit_once('-').map_or(id, |(session, _)| session)
}
