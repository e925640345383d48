//! Per-evaluator figures for the status (`roster`): who is connected, on which host, with how many
//! threads, how fast its results come, when it was last heard from and how many of its results
//! were refused.
//!
//! The roster is kept beside the dispatcher, not in it: it reads the same events (liveliness
//! tokens, result batches, with the counters before and after the dispatcher took a batch) and
//! adds what only a display needs, the host of each evaluator process, which the coordinator asks
//! it for ([`ask_evaluators`]) on its info queryable ([`serve_info`]) once it has asked for work
//! under its token. Everything in it comes from the bus, so it is bounded: only evaluators whose
//! liveliness token was seen get an entry, at most [`MAX_LIVE`] of them, and of those that left
//! the last [`MAX_GONE`] are kept. The questions are bounded too: tokens that never ask for work
//! get none (each question to a key nobody serves costs Zenoh a walk of its whole routing table:
//! asking every token of a flood of 10,000 starved the run), at most [`MAX_ASKING`] evaluators
//! are being asked at once, and at most [`MAX_WAITING`] wait their turn (more are not asked).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use zenoh::Session;

use super::dispatcher::Counters;
use super::keys::RunKeys;
use super::status::{EvaluatorFigures, EvaluatorInfo};

/// Evaluators with a token that get an entry; more are served but not listed.
pub const MAX_LIVE: usize = 4096;
/// Evaluators that left and are still listed (the most recent).
pub const MAX_GONE: usize = 64;
/// Entries in one status message: live ones first, then those that left most recently.
pub const MAX_LISTED: usize = 256;
/// Evaluators being asked for their info at once.
pub const MAX_ASKING: usize = 8;
/// Evaluators waiting to be asked for their info; more are not asked (their host stays unknown).
pub const MAX_WAITING: usize = 64;
/// Longest host name kept from an info message.
const MAX_HOST: usize = 128;
/// Largest info message read.
const MAX_INFO_BYTES: usize = 4096;
/// Pauses before each question to a new evaluator for its info. An evaluator declares its
/// queryable before its token and its first work request, so the first question normally finds
/// it; the later ones are for answers lost on the way (a router restarting, a link cut).
const ASK_AFTER: [Duration; 5] = [
    Duration::ZERO,
    Duration::from_millis(500),
    Duration::from_secs(1),
    Duration::from_secs(2),
    Duration::from_secs(4),
];
/// How long one question waits.
const ASK_TIMEOUT: Duration = Duration::from_secs(2);
/// Shortest window the results-per-second figure is taken over.
const RATE_WINDOW: Duration = Duration::from_secs(1);

#[derive(Debug)]
struct Entry {
    host: Option<String>,
    threads: u32,
    live: bool,
    last_seen: Instant,
    results: u64,
    refused: u64,
    /// Results at the start of the current rate window.
    mark: (Instant, u64),
    rate: f64,
    /// Put in line to be asked for its info since its token last appeared.
    asked: bool,
}

#[derive(Debug)]
struct Inner {
    entries: BTreeMap<String, Entry>,
}

/// The roster of one coordinator process.
#[derive(Debug)]
pub struct Roster {
    /// Ids of this process's own evaluator nodes start with this (its session id and a dash).
    local_prefix: String,
    host: String,
    local_threads: u32,
    inner: Mutex<Inner>,
    /// Where the ids of remote evaluators that asked for work go to be asked for their info.
    to_ask: Mutex<Option<mpsc::Sender<String>>>,
}

impl Roster {
    /// The roster of the coordinator on session `zid`, whose own evaluator nodes run
    /// `local_threads` threads on this host.
    pub fn new(zid: &str, local_threads: usize) -> Self {
        Self {
            local_prefix: format!("{zid}-"),
            host: host_name(),
            local_threads: u32::try_from(local_threads).unwrap_or(u32::MAX),
            inner: Mutex::new(Inner {
                entries: BTreeMap::new(),
            }),
            to_ask: Mutex::new(None),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// An evaluator's liveliness token appeared.
    pub fn joined(&self, id: &str, now: Instant) {
        let mut inner = self.lock();
        if let Some(entry) = inner.entries.get_mut(id) {
            entry.live = true;
            entry.last_seen = now;
            return;
        }
        if inner.entries.values().filter(|e| e.live).count() >= MAX_LIVE {
            return;
        }
        let local = id.starts_with(&self.local_prefix);
        inner.entries.insert(
            id.to_string(),
            Entry {
                host: local.then(|| self.host.clone()),
                threads: if local { self.local_threads } else { 0 },
                live: true,
                last_seen: now,
                results: 0,
                refused: 0,
                mark: (now, 0),
                rate: 0.0,
                asked: false,
            },
        );
    }

    /// Evaluator `id` asked for work under its token for the first time since it joined: a
    /// remote one whose host is not known yet is put in line to be asked for its info (if the
    /// line has room).
    pub fn asked_for_work(&self, id: &str) {
        let mut inner = self.lock();
        let Some(entry) = inner.entries.get_mut(id) else {
            return;
        };
        if entry.asked || !entry.live || entry.host.is_some() || id.starts_with(&self.local_prefix)
        {
            return;
        }
        if let Some(tx) = &*self.to_ask.lock().unwrap_or_else(|p| p.into_inner()) {
            entry.asked = tx.try_send(id.to_string()).is_ok();
        }
    }

    /// An evaluator's liveliness token vanished.
    pub fn left(&self, id: &str, now: Instant) {
        let mut inner = self.lock();
        if let Some(entry) = inner.entries.get_mut(id) {
            entry.live = false;
            entry.last_seen = now;
            entry.rate = 0.0;
            entry.asked = false;
        }
        let mut gone: Vec<(Instant, String)> = inner
            .entries
            .iter()
            .filter(|(_, e)| !e.live)
            .map(|(id, e)| (e.last_seen, id.clone()))
            .collect();
        if gone.len() > MAX_GONE {
            gone.sort_unstable();
            for (_, id) in &gone[..gone.len() - MAX_GONE] {
                inner.entries.remove(id);
            }
        }
    }

    /// The dispatcher took a result batch from `sender`, whose MAC proved it
    /// ([`super::dispatcher::Dispatcher::authentic_sender`]): the change of its counters from
    /// `before` to `after` is that evaluator's. Forged batches are never put to an evaluator's
    /// name; the bus counters count them.
    pub fn took_results(&self, sender: &str, before: &Counters, after: &Counters, now: Instant) {
        let refused = |c: &Counters| c.duplicates + c.stale + c.rejected;
        let mut inner = self.lock();
        let Some(entry) = inner.entries.get_mut(sender) else {
            return;
        };
        entry.results += after.results.saturating_sub(before.results);
        entry.refused += refused(after).saturating_sub(refused(before));
        entry.last_seen = now;
    }

    /// True while evaluator `id` is there and has not said who it is.
    fn lacks_info(&self, id: &str) -> bool {
        self.lock()
            .entries
            .get(id)
            .is_some_and(|e| e.live && e.host.is_none())
    }

    /// An evaluator process said who it is.
    pub fn info(&self, id: &str, info: EvaluatorInfo) {
        let mut inner = self.lock();
        if let Some(entry) = inner.entries.get_mut(id) {
            entry.host = Some(info.host.chars().take(MAX_HOST).collect());
            entry.threads = info.threads;
        }
    }

    /// The figures for a status message: live evaluators first (by id), then those that left,
    /// most recent first, at most [`MAX_LISTED`].
    pub fn figures(&self, now: Instant) -> Vec<EvaluatorFigures> {
        let mut inner = self.lock();
        for entry in inner.entries.values_mut().filter(|e| e.live) {
            let (since, results) = entry.mark;
            let window = now.saturating_duration_since(since);
            if window >= RATE_WINDOW {
                entry.rate = (entry.results - results) as f64 / window.as_secs_f64();
                entry.mark = (now, entry.results);
            }
        }
        let mut listed: Vec<(&String, &Entry)> = inner.entries.iter().collect();
        listed.sort_by_key(|(id, e)| {
            let gone_since = (!e.live).then_some(std::cmp::Reverse(e.last_seen));
            (!e.live, gone_since, *id)
        });
        listed
            .into_iter()
            .take(MAX_LISTED)
            .map(|(id, e)| EvaluatorFigures {
                id: id.clone(),
                host: e.host.clone(),
                threads: e.threads,
                local: id.starts_with(&self.local_prefix),
                live: e.live,
                items_per_s: e.rate,
                results: e.results,
                refused: e.refused,
                last_seen_s: now.saturating_duration_since(e.last_seen).as_secs_f64(),
            })
            .collect()
    }

    /// Takes an info message (`payload` on `key`) of run `keys`; anything malformed is dropped.
    pub fn take_info(&self, keys: &RunKeys, key: &str, payload: &[u8]) {
        let Some(id) = keys.evaluator_of_info(key) else {
            return;
        };
        if payload.len() > MAX_INFO_BYTES {
            return;
        }
        if let Ok(info) = serde_json::from_slice::<EvaluatorInfo>(payload) {
            self.info(id, info);
        }
    }
}

/// This machine's host name (`unknown` where it cannot be read).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .or_else(|| std::env::var("COMPUTERNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// Asks every remote evaluator of `roster` put in line ([`Roster::asked_for_work`]) for its
/// info, [`MAX_ASKING`] at a time, until `roster` is gone.
pub async fn ask_evaluators(session: Session, keys: RunKeys, roster: Arc<Roster>) {
    let (tx, mut line) = mpsc::channel(MAX_WAITING);
    *roster.to_ask.lock().unwrap_or_else(|p| p.into_inner()) = Some(tx);
    let asking = Arc::new(tokio::sync::Semaphore::new(MAX_ASKING));
    while let Some(id) = line.recv().await {
        let Ok(permit) = asking.clone().acquire_owned().await else {
            return;
        };
        let (session, keys, roster) = (session.clone(), keys.clone(), Arc::downgrade(&roster));
        tokio::spawn(async move {
            ask_info(session, keys, id, roster).await;
            drop(permit);
        });
    }
}

/// Asks evaluator `id` for its info until it answers, leaves, or [`ASK_AFTER`] is through.
async fn ask_info(session: Session, keys: RunKeys, id: String, roster: std::sync::Weak<Roster>) {
    let Ok(key) = keys.evaluator_info(&id) else {
        return;
    };
    for pause in ASK_AFTER {
        tokio::time::sleep(pause).await;
        let Some(roster) = roster.upgrade().filter(|r| r.lacks_info(&id)) else {
            return;
        };
        let Ok(replies) = session.get(key.as_str()).timeout(ASK_TIMEOUT).await else {
            continue;
        };
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let payload = sample.payload().to_bytes();
                roster.take_info(&keys, sample.key_expr().as_str(), &payload);
            }
        }
    }
}

/// Answers coordinators that ask evaluator `evaluator_id` (an evaluator process with `threads`
/// threads) for its info, until the returned task is aborted.
pub async fn serve_info(
    session: &Session,
    keys: &RunKeys,
    evaluator_id: &str,
    threads: usize,
) -> Result<tokio::task::JoinHandle<()>, super::BusError> {
    let key = keys.evaluator_info(evaluator_id)?;
    let info = EvaluatorInfo {
        host: host_name(),
        threads: u32::try_from(threads).unwrap_or(u32::MAX),
    };
    let payload = serde_json::to_string(&info).unwrap_or_default();
    let queryable = session
        .declare_queryable(key.as_str())
        .await
        .map_err(|e| super::BusError::Zenoh(format!("cannot declare the info queryable: {e}")))?;
    Ok(tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            if let Err(e) = query.reply(key.as_str(), payload.clone()).await {
                tracing::debug!(error = %e, "could not send the evaluator's info");
            }
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn results_and_refusals_go_to_their_sender_and_only_known_evaluators_are_listed() {
        let roster = Roster::new("z0", 2);
        let t0 = Instant::now();
        roster.joined("z0-0", t0);
        roster.joined("remote-1", t0);
        roster.info(
            "remote-1",
            EvaluatorInfo {
                host: "box".into(),
                threads: 8,
            },
        );
        let before = Counters::default();
        let after = Counters {
            results: 30,
            duplicates: 2,
            ..Counters::default()
        };
        roster.took_results("remote-1", &before, &after, t0);
        // An id without a token is not listed, whatever it sends.
        roster.took_results("phantom", &before, &after, t0);
        roster.info("phantom", EvaluatorInfo::default());
        let figures = roster.figures(t0 + Duration::from_secs(2));
        assert_eq!(figures.len(), 2);
        let remote = figures.iter().find(|f| f.id == "remote-1").unwrap();
        assert_eq!((remote.results, remote.refused), (30, 2));
        assert_eq!(
            (remote.host.as_deref(), remote.threads, remote.local),
            (Some("box"), 8, false)
        );
        assert!((remote.items_per_s - 15.0).abs() < 1e-9, "{remote:?}");
        let local = figures.iter().find(|f| f.id == "z0-0").unwrap();
        assert!(local.local && local.threads == 2 && local.host.is_some());
    }

    #[test]
    fn only_evaluators_that_asked_for_work_are_asked_for_their_info_and_the_line_is_bounded() {
        let roster = Roster::new("z0", 1);
        let (tx, mut line) = mpsc::channel(MAX_WAITING);
        *roster.to_ask.lock().unwrap() = Some(tx);
        let t0 = Instant::now();
        // 10,000 tokens that never ask for work: no question.
        for i in 0..10_000 {
            roster.joined(&format!("phantom-{i}"), t0);
        }
        assert!(line.try_recv().is_err());
        // The local node is never asked; a remote one once, however often it asks for work; an
        // id without an entry not at all.
        roster.joined("z0-0", t0);
        roster.asked_for_work("z0-0");
        roster.asked_for_work("no-token");
        for _ in 0..3 {
            roster.asked_for_work("phantom-0");
        }
        assert_eq!(line.try_recv().unwrap(), "phantom-0");
        assert!(line.try_recv().is_err());
        // At most MAX_WAITING wait in line.
        for i in 1..1000 {
            roster.asked_for_work(&format!("phantom-{i}"));
        }
        let mut waiting = 0;
        while line.try_recv().is_ok() {
            waiting += 1;
        }
        assert_eq!(waiting, MAX_WAITING);
    }

    #[test]
    fn evaluators_that_left_are_bounded() {
        let roster = Roster::new("z0", 1);
        let t0 = Instant::now();
        for i in 0..(MAX_GONE + 10) {
            let id = format!("e{i}");
            let t = t0 + Duration::from_millis(i as u64);
            roster.joined(&id, t);
            roster.left(&id, t);
        }
        let figures = roster.figures(t0 + Duration::from_secs(1));
        assert_eq!(figures.len(), MAX_GONE);
        assert!(figures.iter().all(|f| !f.live));
        // The most recent are kept, most recent first.
        assert_eq!(figures[0].id, format!("e{}", MAX_GONE + 9));
    }

    #[test]
    fn a_malformed_info_is_dropped() {
        let roster = Roster::new("z0", 1);
        let keys = RunKeys::new("r").unwrap();
        roster.joined("e1", Instant::now());
        roster.take_info(&keys, "dlga/r/evaluators/e1/info", b"{not json");
        roster.take_info(&keys, "dlga/r/evaluators/e1/info", &[b' '; 5000]);
        roster.take_info(
            &keys,
            "dlga/r/evaluators/e1/info",
            br#"{"host": "h", "threads": 3}"#,
        );
        let f = roster.figures(Instant::now());
        assert_eq!((f[0].host.as_deref(), f[0].threads), (Some("h"), 3));
    }
}
