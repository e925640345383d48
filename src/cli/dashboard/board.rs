//! What the dashboard knows: every run seen on the bus, merged from the statuses and histories of
//! its coordinator processes, and the JSON a page is sent, whole or as what changed since that
//! page's last update. No I/O here: the feed puts bus messages in, the web side takes JSON out.
//!
//! Everything comes from the bus and is untrusted: a message is refused (and counted) when it is
//! too large, not JSON of the expected shape, or on a key whose ids are not plain ids; strings are
//! clipped and lists capped before they are kept; at most [`MAX_RUNS`] runs and [`MAX_POINTS`]
//! points of history per run are held. The page shows every string as text.

use std::collections::{BTreeMap, HashMap};

use serde_json::{json, Value};

use crate::bus::history::HistoryReply;
use crate::bus::keys::{check_id, run_and_process_of};
use crate::bus::status::{CounterView, EvaluatorFigures, GaStatus, RunState, StatusView};

/// Runs held; beyond it the run heard from least recently is forgotten.
pub const MAX_RUNS: usize = 32;
/// Points (island x generation) of history held per run; later ones are dropped and the run is
/// marked truncated.
pub const MAX_POINTS: usize = 200_000;
/// Largest status message read (a status of 1,000 islands and 256 evaluators is far smaller).
pub const MAX_STATUS_BYTES: usize = 1 << 20;
/// Largest history reply read (about 12 MiB for [`MAX_POINTS`] points).
pub const MAX_HISTORY_BYTES: usize = 32 << 20;
/// Longest string kept (names, hosts, reasons), and longest error text.
const MAX_TEXT: usize = 200;
const MAX_ERROR: usize = 2000;
/// Most islands, genes and evaluators kept from one status.
const MAX_ISLANDS: usize = 1024;
const MAX_GENES: usize = 256;
const MAX_ROSTER: usize = crate::bus::roster::MAX_LISTED;

/// One island's figures at one generation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Point {
    best: Option<f64>,
    mean: Option<f64>,
    diversity: Option<f64>,
}

#[derive(Debug, Default)]
struct Process {
    status: Option<StatusView>,
    /// Its coordinator's liveliness token is there (assumed so from its first status on).
    alive: bool,
}

#[derive(Debug, Default)]
struct Run {
    processes: BTreeMap<String, Process>,
    /// Island -> generation -> figures.
    history: BTreeMap<u32, BTreeMap<u64, Point>>,
    points: usize,
    truncated: bool,
    /// The board's version when this run last changed.
    version: u64,
    /// Bumped when points were added before an island's last one: pages then take the whole
    /// history again instead of appending.
    epoch: u64,
}

/// How the dashboard is connected to the bus, as the page shows it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Connection {
    pub connected: bool,
    pub detail: String,
}

/// Bus messages refused, by reason, and the last reason in words.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Ignored {
    pub malformed: u64,
    pub oversized: u64,
    pub last: Option<String>,
}

/// Where one page is: what it has been sent.
#[derive(Debug, Default)]
pub struct Cursor {
    /// Nothing sent yet.
    started: bool,
    version: u64,
    /// Per run: its version, history epoch and last generation sent per island.
    runs: HashMap<String, (u64, u64, BTreeMap<u32, u64>)>,
}

/// Every run on the bus.
#[derive(Debug, Default)]
pub struct Board {
    runs: BTreeMap<String, Run>,
    version: u64,
    connection: Connection,
    ignored: Ignored,
}

impl Board {
    /// The version, bumped by every change.
    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn set_connection(&mut self, connection: Connection) {
        if self.connection != connection {
            self.connection = connection;
            self.version += 1;
        }
    }

    pub fn ignored(&self) -> &Ignored {
        &self.ignored
    }

    fn refuse(&mut self, oversized: bool, reason: String) {
        if oversized {
            self.ignored.oversized += 1;
        } else {
            self.ignored.malformed += 1;
        }
        tracing::debug!(%reason, "bus message ignored");
        self.ignored.last = Some(clipped(reason, MAX_TEXT));
        self.version += 1;
    }

    /// The run `id`, created if new (forgetting the least recent run beyond [`MAX_RUNS`]).
    fn run_mut(&mut self, id: &str) -> &mut Run {
        if !self.runs.contains_key(id) && self.runs.len() >= MAX_RUNS {
            let oldest = self
                .runs
                .iter()
                .min_by_key(|(_, r)| (r.processes.values().any(|p| p.alive), r.version))
                .map(|(id, _)| id.clone());
            if let Some(oldest) = oldest {
                self.runs.remove(&oldest);
            }
        }
        self.version += 1;
        let version = self.version;
        let run = self.runs.entry(id.to_string()).or_default();
        run.version = version;
        run
    }

    /// A status message on `key` (`dlga/<run>/status/<process>`). Returns the run and process
    /// if it was taken.
    pub fn take_status(&mut self, key: &str, payload: &[u8]) -> Option<(String, String)> {
        let Some((run_id, process_id)) = run_and_process_of(key, "status") else {
            self.refuse(
                false,
                format!("status on a key that names no run and process: {key}"),
            );
            return None;
        };
        if payload.len() > MAX_STATUS_BYTES {
            let reason = format!(
                "status of run {run_id} of {} bytes (the limit is {MAX_STATUS_BYTES})",
                payload.len()
            );
            self.refuse(true, reason);
            return None;
        }
        let view = match serde_json::from_slice::<StatusView>(payload) {
            Ok(view) => view,
            Err(e) => {
                self.refuse(false, format!("status of run {run_id}: {e}"));
                return None;
            }
        };
        let (run_id, process_id) = (run_id.to_string(), process_id.to_string());
        self.apply_status(&run_id, &process_id, view)
            .then_some((run_id, process_id))
    }

    /// Takes a process's status; false if it is older than the one held.
    fn apply_status(&mut self, run_id: &str, process_id: &str, mut view: StatusView) -> bool {
        sanitise(&mut view);
        let run = self.run_mut(run_id);
        let process = run.processes.entry(process_id.to_string()).or_default();
        if process.status.is_none() {
            process.alive = true;
        }
        // Statuses queued in the coordinator may overtake one another; the later one wins.
        if process
            .status
            .as_ref()
            .is_some_and(|s| s.elapsed_s > view.elapsed_s)
        {
            return false;
        }
        if let Some(ga) = &view.ga {
            if let Some(generation) = ga.generation {
                for i in &ga.islands {
                    let point = Point {
                        best: i.best,
                        mean: i.mean,
                        diversity: i.diversity,
                    };
                    run.add_point(i.island, generation, point);
                }
            }
        }
        run.processes
            .get_mut(process_id)
            .expect("inserted above")
            .status = Some(view);
        true
    }

    /// True when the process's islands lack generations its status has passed (the dashboard
    /// started late, or missed statuses): its history should be fetched.
    pub fn needs_history(&self, run_id: &str, process_id: &str) -> bool {
        let Some(run) = self.runs.get(run_id) else {
            return false;
        };
        let Some(ga) = run
            .processes
            .get(process_id)
            .and_then(|p| p.status.as_ref())
            .and_then(|s| s.ga.as_ref())
        else {
            return false;
        };
        let Some(generation) = ga.generation else {
            return false;
        };
        !run.truncated
            && ga.islands.iter().any(|i| {
                run.history.get(&i.island).is_none_or(|h| {
                    h.first_key_value().map(|(g, _)| *g) != Some(0)
                        || (h.len() as u64) < generation + 1
                })
            })
    }

    /// A history reply on `key` (`dlga/<run>/history/<process>`): the process's generations so
    /// far and its last status.
    pub fn take_history(&mut self, key: &str, payload: &[u8]) {
        let Some((run_id, process_id)) = run_and_process_of(key, "history") else {
            self.refuse(
                false,
                format!("history on a key that names no run and process: {key}"),
            );
            return;
        };
        let (run_id, process_id) = (run_id.to_string(), process_id.to_string());
        if payload.len() > MAX_HISTORY_BYTES {
            let reason = format!(
                "history of run {run_id} of {} bytes (the limit is {MAX_HISTORY_BYTES})",
                payload.len()
            );
            self.refuse(true, reason);
            return;
        }
        let reply = match serde_json::from_slice::<HistoryReply>(payload) {
            Ok(reply) => reply,
            Err(e) => {
                self.refuse(false, format!("history of run {run_id}: {e}"));
                return;
            }
        };
        if let Some(view) = reply.status {
            self.apply_status(&run_id, &process_id, view);
        }
        let run = self.run_mut(&run_id);
        for island in reply.islands.iter().take(MAX_ISLANDS) {
            let columns = island.best.iter().zip(&island.mean).zip(&island.diversity);
            for (k, ((best, mean), diversity)) in columns.enumerate() {
                let point = Point {
                    best: *best,
                    mean: *mean,
                    diversity: *diversity,
                };
                run.add_point(island.island, island.first_generation + k as u64, point);
                if run.truncated {
                    return;
                }
            }
        }
    }

    /// A coordinator's liveliness token of run `run_id` appeared or went.
    pub fn coordinator(&mut self, run_id: &str, process_id: &str, alive: bool) {
        if check_id("run id", run_id).is_err() || check_id("coordinator id", process_id).is_err() {
            return;
        }
        let run = self.run_mut(run_id);
        run.processes
            .entry(process_id.to_string())
            .or_default()
            .alive = alive;
    }

    /// True once run `run_id` has finished or failed.
    pub fn has_ended(&self, run_id: &str) -> bool {
        self.runs
            .get(run_id)
            .is_some_and(|run| matches!(state_of(run), "finished" | "failed"))
    }

    /// The best design of a run and its problem, for the time history.
    pub fn best_of(&self, run_id: &str) -> Option<(Vec<f64>, String)> {
        let run = self.runs.get(run_id)?;
        let best = best_process(run)?;
        let genes = best.best_genes.iter().map(|g| g.value).collect();
        Some((genes, best.problem.clone()))
    }

    /// The JSON for a page at `cursor`, which it moves on: everything at first, then what
    /// changed; `None` if nothing did.
    pub fn update_since(&self, cursor: &mut Cursor) -> Option<Value> {
        if cursor.started && cursor.version == self.version {
            return None;
        }
        cursor.started = true;
        cursor.version = self.version;
        let mut runs = Vec::new();
        for (id, run) in &self.runs {
            let sent = cursor.runs.entry(id.clone()).or_default();
            if sent.0 == run.version && sent.0 != 0 {
                continue;
            }
            let reset = sent.1 != run.epoch || sent.0 == 0;
            if reset {
                sent.2.clear();
            }
            sent.0 = run.version;
            sent.1 = run.epoch;
            let history = history_json(run, &mut sent.2, reset);
            let mut summary = run_json(id, run);
            summary["history"] = history;
            runs.push(summary);
        }
        cursor.runs.retain(|id, _| self.runs.contains_key(id));
        Some(json!({
            "connection": {
                "connected": self.connection.connected,
                "detail": self.connection.detail,
            },
            "ignored": {
                "malformed": self.ignored.malformed,
                "oversized": self.ignored.oversized,
                "last": self.ignored.last,
            },
            "run_ids": self.runs.keys().collect::<Vec<_>>(),
            "runs": runs,
        }))
    }
}

/// The board shared by the feed and the pages: changes go through [`SharedBoard::update`],
/// which tells the pages' streams when the version moved.
#[derive(Debug)]
pub struct SharedBoard {
    board: std::sync::Mutex<Board>,
    changed: tokio::sync::watch::Sender<u64>,
}

impl Default for SharedBoard {
    fn default() -> Self {
        Self {
            board: std::sync::Mutex::new(Board::default()),
            changed: tokio::sync::watch::channel(0).0,
        }
    }
}

impl SharedBoard {
    /// Runs `f` on the board; pages are told if it changed anything.
    pub fn update<R>(&self, f: impl FnOnce(&mut Board) -> R) -> R {
        let mut board = self.lock();
        let result = f(&mut board);
        let version = board.version();
        drop(board);
        self.changed.send_if_modified(|v| {
            let moved = *v != version;
            *v = version;
            moved
        });
        result
    }

    /// Reads the board.
    pub fn read<R>(&self, f: impl FnOnce(&Board) -> R) -> R {
        f(&self.lock())
    }

    /// Wakes whenever the board changed.
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<u64> {
        self.changed.subscribe()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Board> {
        // Board methods do not panic on any input; a poisoned lock means a bug elsewhere in a
        // thread that held it, and the board is still consistent enough to show.
        self.board.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Run {
    fn add_point(&mut self, island: u32, generation: u64, point: Point) {
        let series = self.history.entry(island).or_default();
        if series.contains_key(&generation) {
            return;
        }
        if self.points >= MAX_POINTS {
            self.truncated = true;
            return;
        }
        if series
            .last_key_value()
            .is_some_and(|(last, _)| *last > generation)
        {
            self.epoch += 1;
        }
        series.insert(generation, point);
        self.points += 1;
    }
}

/// Strings clipped, lists capped.
fn sanitise(view: &mut StatusView) {
    view.roster.truncate(MAX_ROSTER);
    view.untrusted.truncate(MAX_ROSTER);
    for c in &mut view.untrusted {
        clip(&mut c.evaluator, MAX_TEXT);
        clip(&mut c.host, MAX_TEXT);
    }
    for e in &mut view.roster {
        clip(&mut e.id, MAX_TEXT);
        if let Some(host) = &mut e.host {
            clip(host, MAX_TEXT);
        }
    }
    if let Some(ga) = &mut view.ga {
        clip(&mut ga.problem, MAX_TEXT);
        if let Some(reason) = &mut ga.stop_reason {
            clip(reason, MAX_TEXT);
        }
        if let Some(error) = &mut ga.error {
            clip(error, MAX_ERROR);
        }
        ga.islands.truncate(MAX_ISLANDS);
        ga.hosted_islands.truncate(MAX_ISLANDS);
        ga.best_genes.truncate(MAX_GENES);
        for gene in &mut ga.best_genes {
            clip(&mut gene.name, MAX_TEXT);
            clip(&mut gene.unit, MAX_TEXT);
        }
    }
}

fn clip(text: &mut String, max: usize) {
    if text.chars().count() > max {
        *text = clipped(std::mem::take(text), max);
    }
}

fn clipped(text: String, max: usize) -> String {
    if text.chars().count() <= max {
        return text;
    }
    let mut cut: String = text.chars().take(max).collect();
    cut.push('…');
    cut
}

/// The GA parts of a run's processes.
fn ga_parts(run: &Run) -> impl Iterator<Item = &GaStatus> {
    run.processes
        .values()
        .filter_map(|p| p.status.as_ref()?.ga.as_ref())
}

/// The process holding the run's best fitness.
fn best_process(run: &Run) -> Option<&GaStatus> {
    ga_parts(run)
        .filter(|g| g.best_fitness.is_some())
        .min_by(|a, b| {
            a.best_fitness
                .partial_cmp(&b.best_fitness)
                .unwrap_or(std::cmp::Ordering::Equal)
        })
}

/// Where the run is, over its processes: failed if one failed, finished when all finished, lost
/// when a process still running has lost its coordinator, waiting before any GA part.
fn state_of(run: &Run) -> &'static str {
    let mut any = false;
    let mut all_finished = true;
    let mut lost = false;
    for p in run.processes.values() {
        let Some(ga) = p.status.as_ref().and_then(|s| s.ga.as_ref()) else {
            continue;
        };
        any = true;
        match ga.state {
            RunState::Failed => return "failed",
            RunState::Finished => {}
            RunState::Running => {
                all_finished = false;
                lost |= !p.alive;
            }
        }
    }
    match (any, all_finished, lost) {
        (false, _, _) => "waiting",
        (true, true, _) => "finished",
        (true, false, true) => "lost",
        (true, false, false) => "running",
    }
}

/// A run's summary: its processes merged (islands are each process's own, evaluators serve all).
fn run_json(id: &str, run: &Run) -> Value {
    let views: Vec<&StatusView> = run
        .processes
        .values()
        .filter_map(|p| p.status.as_ref())
        .collect();
    let parts: Vec<&GaStatus> = ga_parts(run).collect();
    let best = best_process(run);
    let mut islands: Vec<_> = parts.iter().flat_map(|g| g.islands.iter()).collect();
    islands.sort_by_key(|i| i.island);
    islands.dedup_by_key(|i| i.island);
    let sum = |f: fn(&GaStatus) -> u64| parts.iter().map(|g| f(g)).sum::<u64>();
    let counters = views.iter().fold(CounterView::default(), |mut c, v| {
        let k = &v.counters;
        c.results += k.results;
        c.failed_fitness += k.failed_fitness;
        c.duplicates += k.duplicates;
        c.stale += k.stale;
        c.foreign += k.foreign;
        c.reissued_expired += k.reissued_expired;
        c.reissued_lost += k.reissued_lost;
        c.rejected += k.rejected;
        c.rejected_dimension += k.rejected_dimension;
        c.not_leased += k.not_leased;
        c.not_holder += k.not_holder;
        c.no_token += k.no_token;
        c.untrusted += k.untrusted;
        c.verified += k.verified;
        c.verify_mismatches += k.verify_mismatches;
        c
    });
    let roster = merged_roster(&views);
    let mut untrusted: Vec<String> = views
        .iter()
        .flat_map(|v| v.untrusted.iter())
        .map(|c| format!("{} on {}", c.evaluator, c.host))
        .collect();
    untrusted.sort_unstable();
    untrusted.dedup();
    let problem = parts
        .iter()
        .map(|g| g.problem.as_str())
        .find(|p| !p.is_empty());
    let first_error = parts.iter().find_map(|g| g.error.as_deref());
    let stop_reason = parts.iter().find_map(|g| g.stop_reason.as_deref());
    let processes: Vec<Value> = run
        .processes
        .iter()
        .map(|(pid, p)| {
            let ga = p.status.as_ref().and_then(|s| s.ga.as_ref());
            json!({
                "id": pid,
                "alive": p.alive,
                "state": ga.map(|g| g.state),
                "generation": ga.and_then(|g| g.generation),
                "hosted_islands": ga.map(|g| g.hosted_islands.clone()).unwrap_or_default(),
                "elapsed_s": p.status.as_ref().map(|s| s.elapsed_s),
            })
        })
        .collect();
    json!({
        "id": id,
        "problem": problem.unwrap_or(""),
        "driveline": problem.is_some_and(|p| p.starts_with("driveline")),
        "state": state_of(run),
        "stop_reason": stop_reason,
        "error": first_error,
        "started_unix_s": parts.iter().map(|g| g.started_unix_s).filter(|t| *t > 0.0).reduce(f64::min),
        "generation": parts.iter().filter_map(|g| g.generation).min(),
        "generations": parts.iter().map(|g| g.generations).max(),
        "eta_s": parts.iter().filter_map(|g| g.eta_s).reduce(f64::max),
        "best_fitness": best.and_then(|b| b.best_fitness),
        "best_island": best.and_then(|b| b.best_island),
        "best_genes": best.map(|b| b.best_genes.iter().map(|g| json!({"name": g.name, "value": g.value, "unit": g.unit})).collect::<Vec<_>>()).unwrap_or_default(),
        "evaluations": sum(|g| g.evaluations),
        "cache_hits": sum(|g| g.cache_hits),
        "failures": sum(|g| g.failures),
        // Measured by each process over its last second (a status's own `rate` is of its last
        // batch alone, which a fast problem makes meaningless).
        "rate": roster.iter().filter(|e| e.live).fold(0.0, |sum, e| sum + e.items_per_s),
        "island_count": parts.iter().map(|g| g.island_count).max(),
        "islands": islands.iter().map(|i| json!({
            "island": i.island, "best": i.best, "mean": i.mean, "diversity": i.diversity,
            "evaluations": i.evaluations, "cache_hits": i.cache_hits,
        })).collect::<Vec<_>>(),
        "evaluators": roster.iter().filter(|e| e.live).count(),
        "roster": roster.iter().map(|e| json!({
            "id": e.id, "host": e.host, "threads": e.threads, "local": e.local, "live": e.live,
            "items_per_s": e.items_per_s, "results": e.results, "refused": e.refused,
            "last_seen_s": e.last_seen_s,
        })).collect::<Vec<_>>(),
        "counters": {
            "results": counters.results,
            "reissued_expired": counters.reissued_expired,
            "reissued_lost": counters.reissued_lost,
            "late_copies": counters.duplicates + counters.stale,
            // Malformed, for another run or spec, from no evaluator or not the lease holder, or
            // from an evaluator caught lying.
            "refused": counters.rejected + counters.rejected_dimension + counters.not_leased
                + counters.not_holder + counters.no_token + counters.untrusted,
            "verified": counters.verified,
            "failed_fitness": counters.failed_fitness,
            "foreign": counters.foreign,
        },
        "untrusted": untrusted,
        "processes": processes,
        "points": run.points,
        "truncated": run.truncated,
    })
}

/// Every process's roster merged by evaluator id: an evaluator of a split run serves all its
/// processes, each of which counts the results for its own islands.
fn merged_roster(views: &[&StatusView]) -> Vec<EvaluatorFigures> {
    let mut merged: BTreeMap<&str, EvaluatorFigures> = BTreeMap::new();
    for e in views.iter().flat_map(|v| v.roster.iter()) {
        match merged.get_mut(e.id.as_str()) {
            None => {
                merged.insert(&e.id, e.clone());
            }
            Some(m) => {
                m.host = m.host.take().or_else(|| e.host.clone());
                m.threads = m.threads.max(e.threads);
                m.local |= e.local;
                m.live |= e.live;
                m.items_per_s += e.items_per_s;
                m.results += e.results;
                m.refused += e.refused;
                m.last_seen_s = m.last_seen_s.min(e.last_seen_s);
            }
        }
    }
    let mut list: Vec<_> = merged.into_values().collect();
    list.sort_by(|a, b| b.live.cmp(&a.live).then_with(|| a.id.cmp(&b.id)));
    list.truncate(MAX_ROSTER);
    list
}

/// The run's history for a page that has `sent` (last generation per island), which moves on:
/// columns of generations and figures per island.
fn history_json(run: &Run, sent: &mut BTreeMap<u32, u64>, reset: bool) -> Value {
    let islands: Vec<Value> = run
        .history
        .iter()
        .filter_map(|(island, series)| {
            let after = sent.get(island).copied();
            let new: Vec<(&u64, &Point)> = match after {
                Some(last) => series.range(last + 1..).collect(),
                None => series.iter().collect(),
            };
            let (last, _) = new.last()?;
            sent.insert(*island, **last);
            Some(json!({
                "island": island,
                "g": new.iter().map(|(g, _)| **g).collect::<Vec<_>>(),
                "best": new.iter().map(|(_, p)| p.best).collect::<Vec<_>>(),
                "mean": new.iter().map(|(_, p)| p.mean).collect::<Vec<_>>(),
                "diversity": new.iter().map(|(_, p)| p.diversity).collect::<Vec<_>>(),
            }))
        })
        .collect();
    json!({"reset": reset, "islands": islands})
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::history::IslandHistory;
    use crate::bus::status::{Gene, IslandStatus};

    fn status(generation: u64, islands: &[u32], elapsed: f64) -> Vec<u8> {
        let ga = GaStatus {
            problem: "rastrigin".into(),
            generation: Some(generation),
            generations: 10,
            best_fitness: Some(10.0 - generation as f64),
            best_genes: vec![Gene {
                name: "x0".into(),
                value: 0.5,
                unit: String::new(),
            }],
            islands: islands
                .iter()
                .map(|&island| IslandStatus {
                    island,
                    best: Some(10.0 - generation as f64),
                    ..IslandStatus::default()
                })
                .collect(),
            ..GaStatus::default()
        };
        let view = StatusView {
            elapsed_s: elapsed,
            ga: Some(ga),
            ..StatusView::default()
        };
        serde_json::to_vec(&view).unwrap()
    }

    fn full(board: &Board) -> Value {
        board.update_since(&mut Cursor::default()).unwrap()
    }

    #[test]
    fn a_late_history_fills_the_generations_before_the_first_status() {
        let mut board = Board::default();
        let taken = board.take_status("dlga/r/status/p1", &status(3, &[0, 1], 1.0));
        assert_eq!(taken, Some(("r".into(), "p1".into())));
        assert!(board.needs_history("r", "p1"));
        let column = |n: usize| vec![Some(1.0); n];
        let reply = HistoryReply {
            islands: [0, 1]
                .iter()
                .map(|&island| IslandHistory {
                    island,
                    first_generation: 0,
                    best: column(3),
                    mean: column(3),
                    diversity: column(3),
                })
                .collect(),
            status: None,
        };
        board.take_history("dlga/r/history/p1", &serde_json::to_vec(&reply).unwrap());
        assert!(!board.needs_history("r", "p1"));
        let state = full(&board);
        let history = &state["runs"][0]["history"];
        assert_eq!(history["reset"], true);
        assert_eq!(history["islands"][1]["g"], json!([0, 1, 2, 3]));
    }

    #[test]
    fn a_history_reply_alone_shows_a_run_that_stands_still() {
        let mut board = Board::default();
        let view: StatusView = serde_json::from_slice(&status(1, &[0], 3.0)).unwrap();
        let reply = HistoryReply {
            islands: vec![IslandHistory {
                island: 0,
                first_generation: 0,
                best: vec![Some(2.0), Some(1.0)],
                mean: vec![None; 2],
                diversity: vec![None; 2],
            }],
            status: Some(view),
        };
        board.take_history("dlga/r/history/p1", &serde_json::to_vec(&reply).unwrap());
        let run = &full(&board)["runs"][0];
        assert_eq!(
            (run["id"].clone(), run["generation"].clone()),
            (json!("r"), json!(1))
        );
        assert_eq!(run["history"]["islands"][0]["g"], json!([0, 1]));
        assert!(!board.needs_history("r", "p1"));
    }

    #[test]
    fn a_page_is_sent_what_changed_and_the_whole_history_after_an_insert() {
        let mut board = Board::default();
        let mut cursor = Cursor::default();
        board.take_status("dlga/r/status/p1", &status(5, &[0], 1.0));
        assert!(board.update_since(&mut cursor).is_some());
        assert!(board.update_since(&mut cursor).is_none(), "nothing changed");
        board.take_status("dlga/r/status/p1", &status(6, &[0], 2.0));
        let update = board.update_since(&mut cursor).unwrap();
        let history = &update["runs"][0]["history"];
        assert_eq!(
            (history["reset"].clone(), history["islands"][0]["g"].clone()),
            (json!(false), json!([6]))
        );
        // An older status that arrives late changes nothing.
        assert!(board
            .take_status("dlga/r/status/p1", &status(4, &[0], 0.5))
            .is_none());
        assert_eq!(full(&board)["runs"][0]["generation"], 6);
        // Generation 2 from a history reply comes before the page's last point: all again.
        let reply = HistoryReply {
            islands: vec![IslandHistory {
                island: 0,
                first_generation: 2,
                best: vec![Some(8.0)],
                mean: vec![None],
                diversity: vec![None],
            }],
            status: None,
        };
        board.take_history("dlga/r/history/p1", &serde_json::to_vec(&reply).unwrap());
        let update = board.update_since(&mut cursor).unwrap();
        let history = &update["runs"][0]["history"];
        assert_eq!(history["reset"], true);
        assert_eq!(history["islands"][0]["g"], json!([2, 5, 6]));
    }

    #[test]
    fn a_split_run_is_one_run_with_every_island() {
        let mut board = Board::default();
        board.take_status("dlga/r/status/a", &status(2, &[0, 1], 1.0));
        board.take_status("dlga/r/status/b", &status(1, &[2, 3], 1.0));
        let run = &full(&board)["runs"][0];
        assert_eq!(run["islands"].as_array().unwrap().len(), 4);
        assert_eq!(run["processes"].as_array().unwrap().len(), 2);
        assert_eq!(
            run["generation"], 1,
            "the run is where its slowest process is"
        );
        assert_eq!(run["state"], "running");
        board.coordinator("r", "b", false);
        assert_eq!(full(&board)["runs"][0]["state"], "lost");
    }

    #[test]
    fn bad_messages_are_counted_and_change_nothing_else() {
        let mut board = Board::default();
        board.take_status("dlga/r/status/p1", b"{not json");
        board.take_status("dlga/r/status/p1", br#"{"ga": {"generation": "five"}}"#);
        board.take_status("dlga/r/status/p1", &vec![b' '; MAX_STATUS_BYTES + 1]);
        board.take_status("dlga/r/status", &status(1, &[0], 1.0));
        board.take_history("dlga/r/history/p1", b"[1, 2");
        let ignored = board.ignored().clone();
        assert_eq!((ignored.malformed, ignored.oversized), (4, 1));
        assert_eq!(full(&board)["run_ids"], json!([]));
    }

    #[test]
    fn strings_are_clipped_and_runs_bounded() {
        let mut board = Board::default();
        let mut view: StatusView = serde_json::from_slice(&status(0, &[0], 1.0)).unwrap();
        view.ga.as_mut().unwrap().problem = "<b>".repeat(1000);
        board.take_status("dlga/r/status/p", &serde_json::to_vec(&view).unwrap());
        let problem = full(&board)["runs"][0]["problem"]
            .as_str()
            .unwrap()
            .to_string();
        assert_eq!(problem.chars().count(), MAX_TEXT + 1);
        for i in 0..(MAX_RUNS + 5) {
            board.take_status(&format!("dlga/r{i}/status/p"), &status(0, &[0], 1.0));
        }
        assert_eq!(board.runs.len(), MAX_RUNS);
    }
}
