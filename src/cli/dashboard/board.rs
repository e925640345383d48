//! What the dashboard knows: every run seen on the bus, merged from the statuses and histories of
//! its coordinator processes, and the JSON a page is sent, whole or as what changed since that
//! page's last update. No I/O here: the feed puts bus messages in, the web side takes JSON out.
//!
//! Everything comes from the bus and is untrusted: a message is refused (and counted) when it is
//! too large, not JSON of the expected shape, or on a key whose ids are not plain ids; strings are
//! clipped and lists capped before they are kept; at most [`MAX_RUNS`] runs and [`MAX_POINTS`]
//! points of history per run are held. The page shows every string as text.
//!
//! A run of several objectives (its status names them) has no best design: its JSON carries the
//! objectives, the front's size, hypervolume and points, and per generation the hypervolume and
//! the front's size, which the page draws instead.

use std::collections::{BTreeMap, HashMap};

use serde_json::{json, Value};

use crate::bus::history::HistoryReply;
use crate::bus::keys::{check_id, run_and_process_of};
use crate::bus::status::{
    CounterView, EvaluatorFigures, GaStatus, RunState, StatusView, MAX_FRONT_POINTS,
};

/// Runs held; beyond it the run heard from least recently is forgotten.
pub const MAX_RUNS: usize = 32;
/// Points (island x generation, and generations of a run of several objectives) of history held
/// per run; later ones are dropped and the run is marked truncated.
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
/// Most objectives kept from one status (of a run of several objectives; far more than a front
/// that can be drawn or understood has).
const MAX_OBJECTIVES: usize = 16;
const MAX_ROSTER: usize = crate::bus::roster::MAX_LISTED;

/// One island's figures at one generation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Point {
    best: Option<f64>,
    mean: Option<f64>,
    diversity: Option<f64>,
}

/// A run of several objectives at one generation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ParetoPoint {
    hypervolume: Option<f64>,
    front: Option<u64>,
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
    /// A run of several objectives: per process, generation -> its figures (counted in
    /// `points` too); the page is sent those of [`Run::front_process`].
    pareto: BTreeMap<String, BTreeMap<u64, ParetoPoint>>,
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
    runs: HashMap<String, Sent>,
}

/// What one page has been sent of one run.
#[derive(Debug, Default)]
struct Sent {
    /// The run's version and history epoch.
    version: u64,
    epoch: u64,
    /// The last generation sent per island, and of the run's figures of several objectives.
    islands: BTreeMap<u32, u64>,
    pareto: Option<u64>,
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
                if !ga.objectives.is_empty() {
                    let point = ParetoPoint {
                        hypervolume: ga.hypervolume,
                        front: ga.front,
                    };
                    run.add_pareto_point(process_id, generation, point);
                }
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
        let shown = run.front_process().map(str::to_string);
        run.processes
            .get_mut(process_id)
            .expect("inserted above")
            .status = Some(view);
        // Another process's front shown from now on: pages draw its curve from the start.
        if run.front_process() != shown.as_deref() {
            run.epoch += 1;
        }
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
            if sent.version == run.version && sent.version != 0 {
                continue;
            }
            let reset = sent.epoch != run.epoch || sent.version == 0;
            if reset {
                sent.islands.clear();
                sent.pareto = None;
            }
            sent.version = run.version;
            sent.epoch = run.epoch;
            let history = history_json(run, sent, reset);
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
        let budget = (&mut self.points, &mut self.truncated, &mut self.epoch);
        add_to_series(series, generation, point, budget);
    }

    /// As [`Run::add_point`], for a process's figures of several objectives.
    fn add_pareto_point(&mut self, process: &str, generation: u64, point: ParetoPoint) {
        let series = self.pareto.entry(process.to_string()).or_default();
        let budget = (&mut self.points, &mut self.truncated, &mut self.epoch);
        add_to_series(series, generation, point, budget);
    }

    /// The process whose front the page shows, for a run of several objectives: the first by
    /// key whose status names them (in a split run each process has the front of its own
    /// islands, and one is shown).
    fn front_process(&self) -> Option<&str> {
        self.processes
            .iter()
            .find(|(_, p)| {
                (p.status.as_ref().and_then(|s| s.ga.as_ref()))
                    .is_some_and(|g| !g.objectives.is_empty())
            })
            .map(|(name, _)| name.as_str())
    }
}

/// Adds `point` at `generation` to `series` unless it holds one there: counted in the run's
/// `points`, none kept once [`MAX_POINTS`] are (the run is then `truncated`), and a new history
/// `epoch` when it comes before the series' last (the run was replayed or resumed earlier).
fn add_to_series<P>(
    series: &mut BTreeMap<u64, P>,
    generation: u64,
    point: P,
    (points, truncated, epoch): (&mut usize, &mut bool, &mut u64),
) {
    if series.contains_key(&generation) {
        return;
    }
    if *points >= MAX_POINTS {
        *truncated = true;
        return;
    }
    if series
        .last_key_value()
        .is_some_and(|(last, _)| *last > generation)
    {
        *epoch += 1;
    }
    series.insert(generation, point);
    *points += 1;
}

/// The points of `series` after generation `after` (all of them without one).
fn since<P>(series: &BTreeMap<u64, P>, after: Option<u64>) -> Vec<(&u64, &P)> {
    match after {
        Some(last) => series.range(last + 1..).collect(),
        None => series.iter().collect(),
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
        ga.objectives.truncate(MAX_OBJECTIVES);
        for name in &mut ga.objectives {
            clip(name, MAX_TEXT);
        }
        ga.hypervolume = ga.hypervolume.filter(|h| h.is_finite());
        // Only points the page can draw: one finite value per objective named.
        let dimension = ga.objectives.len();
        ga.front_points
            .retain(|p| p.len() == dimension && p.iter().all(|x| x.is_some_and(f64::is_finite)));
        ga.front_points.truncate(MAX_FRONT_POINTS);
        ga.front_points.shrink_to_fit();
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
    let pareto =
        (run.front_process()).and_then(|name| run.processes[name].status.as_ref()?.ga.as_ref());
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
        // Empty for one objective.
        "objectives": pareto.map(|g| g.objectives.clone()).unwrap_or_default(),
        "front": pareto.and_then(|g| g.front),
        "hypervolume": pareto.and_then(|g| g.hypervolume),
        "front_points": pareto.map(|g| g.front_points.clone()).unwrap_or_default(),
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

/// The run's history for a page that has been sent `sent` (last generations), which moves on:
/// columns of generations and figures per island, and of the run's figures of several
/// objectives.
fn history_json(run: &Run, sent: &mut Sent, reset: bool) -> Value {
    let islands: Vec<Value> = run
        .history
        .iter()
        .filter_map(|(island, series)| {
            let new = since(series, sent.islands.get(island).copied());
            let (last, _) = new.last()?;
            sent.islands.insert(*island, **last);
            Some(json!({
                "island": island,
                "g": new.iter().map(|(g, _)| **g).collect::<Vec<_>>(),
                "best": new.iter().map(|(_, p)| p.best).collect::<Vec<_>>(),
                "mean": new.iter().map(|(_, p)| p.mean).collect::<Vec<_>>(),
                "diversity": new.iter().map(|(_, p)| p.diversity).collect::<Vec<_>>(),
            }))
        })
        .collect();
    let empty = BTreeMap::new();
    let series = (run.front_process()).and_then(|name| run.pareto.get(name));
    let new = since(series.unwrap_or(&empty), sent.pareto);
    if let Some((last, _)) = new.last() {
        sent.pareto = Some(**last);
    }
    let pareto = json!({
        "g": new.iter().map(|(g, _)| **g).collect::<Vec<_>>(),
        "hypervolume": new.iter().map(|(_, p)| p.hypervolume).collect::<Vec<_>>(),
        "front": new.iter().map(|(_, p)| p.front).collect::<Vec<_>>(),
    });
    json!({"reset": reset, "islands": islands, "pareto": pareto})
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

    /// Run `id` of the whole board.
    fn run_of(board: &Board, id: &str) -> Value {
        full(board)["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .cloned()
            .unwrap()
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

    /// A status of a run of the objectives `f1` and `f2` after `generation`.
    fn pareto_status(generation: u64, elapsed: f64, points: Vec<Vec<Option<f64>>>) -> StatusView {
        let ga = GaStatus {
            problem: "zdt1".into(),
            generation: Some(generation),
            generations: 10,
            objectives: vec!["f1".into(), "f2".into()],
            front: Some(3 + generation),
            hypervolume: Some(0.25 * (generation + 1) as f64),
            front_points: points,
            islands: vec![IslandStatus {
                island: 0,
                diversity: Some(0.5),
                ..IslandStatus::default()
            }],
            ..GaStatus::default()
        };
        StatusView {
            elapsed_s: elapsed,
            ga: Some(ga),
            ..StatusView::default()
        }
    }

    #[test]
    fn a_run_of_several_objectives_carries_its_front_and_hypervolume_per_generation() {
        let mut board = Board::default();
        let mut cursor = Cursor::default();
        let front = || {
            vec![
                vec![Some(0.0), Some(1.0)],
                vec![Some(0.5), Some(0.25)],
                vec![Some(1.0), Some(0.0)],
            ]
        };
        for g in 0..3 {
            let status = serde_json::to_vec(&pareto_status(g, g as f64, front())).unwrap();
            assert!(board.take_status("dlga/z/status/p", &status).is_some());
        }
        let update = board.update_since(&mut cursor).unwrap();
        let run = &update["runs"][0];
        assert_eq!(run["objectives"], json!(["f1", "f2"]));
        assert_eq!(
            (run["front"].clone(), run["hypervolume"].clone()),
            (json!(5), json!(0.75))
        );
        assert_eq!(
            run["front_points"],
            json!([[0.0, 1.0], [0.5, 0.25], [1.0, 0.0]])
        );
        assert_eq!(run["best_fitness"], Value::Null);
        let pareto = &run["history"]["pareto"];
        assert_eq!(pareto["g"], json!([0, 1, 2]));
        assert_eq!(pareto["hypervolume"], json!([0.25, 0.5, 0.75]));
        assert_eq!(pareto["front"], json!([3, 4, 5]));
        // The diversity of its islands is drawn as for one objective.
        assert_eq!(run["history"]["islands"][0]["g"], json!([0, 1, 2]));
        // Then only what is new.
        let next = serde_json::to_vec(&pareto_status(3, 3.0, front())).unwrap();
        board.take_status("dlga/z/status/p", &next);
        let update = board.update_since(&mut cursor).unwrap();
        let history = &update["runs"][0]["history"];
        assert_eq!(history["reset"], false);
        assert_eq!(history["pareto"]["g"], json!([3]));
        assert_eq!(history["pareto"]["hypervolume"], json!([1.0]));
        // A run of one objective has none of it.
        board.take_status("dlga/r/status/p", &status(1, &[0], 1.0));
        let one = run_of(&board, "r");
        assert_eq!(
            (one["objectives"].clone(), one["front"].clone()),
            (json!([]), Value::Null)
        );
        assert_eq!(one["history"]["pareto"]["g"], json!([]));
    }

    #[test]
    fn a_split_run_of_several_objectives_shows_one_process_front_and_curve() {
        // Two processes of one run, each with the front of its own islands: the page shows the
        // first's, and its hypervolume curve is the first's at every generation, whichever
        // process's status came first.
        let mut board = Board::default();
        for g in 0..3 {
            let mut second = pareto_status(g, g as f64, Vec::new());
            let ga = second.ga.as_mut().unwrap();
            ga.hypervolume = Some(100.0 + g as f64);
            ga.front = Some(99);
            let first = pareto_status(g, g as f64, Vec::new());
            let (p0, p1) = (serde_json::to_vec(&first), serde_json::to_vec(&second));
            if g == 1 {
                board.take_status("dlga/z/status/p0", &p0.unwrap());
                board.take_status("dlga/z/status/p1", &p1.unwrap());
            } else {
                board.take_status("dlga/z/status/p1", &p1.unwrap());
                board.take_status("dlga/z/status/p0", &p0.unwrap());
            }
        }
        let update = full(&board);
        let run = &update["runs"][0];
        assert_eq!(
            (run["front"].clone(), run["hypervolume"].clone()),
            (json!(5), json!(0.75))
        );
        assert_eq!(
            run["history"]["pareto"]["hypervolume"],
            json!([0.25, 0.5, 0.75])
        );
    }

    #[test]
    fn a_hostile_front_is_bounded_and_sanitised() {
        // In memory (past the size limit a message never gets here): a million points, a NaN in
        // every seventh, one of the wrong dimension, and a hypervolume that is not finite.
        let mut board = Board::default();
        let mut points: Vec<Vec<Option<f64>>> = (0..1_000_000)
            .map(|i| {
                let x = f64::from(i);
                vec![Some(if i % 7 == 0 { f64::NAN } else { x }), Some(-x)]
            })
            .collect();
        points[1] = vec![Some(1.0), Some(2.0), Some(3.0)];
        points[2][1] = None;
        let mut view = pareto_status(0, 1.0, points);
        view.ga.as_mut().unwrap().hypervolume = Some(f64::NAN);
        assert!(board.apply_status("h", "p", view));
        let run = &full(&board)["runs"][0];
        let kept = run["front_points"].as_array().unwrap();
        assert_eq!(kept.len(), MAX_FRONT_POINTS);
        assert!(kept.iter().all(|p| {
            let p = p.as_array().unwrap();
            p.len() == 2 && p.iter().all(|x| x.as_f64().is_some_and(f64::is_finite))
        }));
        assert_eq!(kept[0], json!([3.0, -3.0]), "the bad ones are dropped");
        assert_eq!(run["hypervolume"], Value::Null);
        assert_eq!(run["history"]["pareto"]["hypervolume"], json!([null]));

        // Too many objectives, with long names: capped and clipped, and points of the original
        // dimension no longer match.
        let mut view = pareto_status(0, 1.0, vec![vec![Some(1.0); 40]]);
        view.ga.as_mut().unwrap().objectives = vec!["<b>".repeat(1000); 40];
        board.apply_status("many", "p", view);
        let run = run_of(&board, "many");
        let names = run["objectives"].as_array().unwrap();
        assert_eq!(names.len(), MAX_OBJECTIVES);
        assert_eq!(names[0].as_str().unwrap().chars().count(), MAX_TEXT + 1);
        assert_eq!(run["front_points"], json!([]));

        // From the bus: a status of many points under the size limit is taken and bounded, one
        // of a million points is refused for its size.
        let many = |n: usize| {
            let view = pareto_status(0, 1.0, vec![vec![Some(1.0), Some(2.0)]; n]);
            serde_json::to_vec(&view).unwrap()
        };
        let under = many(50_000);
        assert!(under.len() < MAX_STATUS_BYTES);
        assert!(board.take_status("dlga/u/status/p", &under).is_some());
        let over = many(1_000_000);
        assert!(board.take_status("dlga/o/status/p", &over).is_none());
        assert_eq!(board.ignored().oversized, 1);
        let u = run_of(&board, "u");
        assert_eq!(
            u["front_points"].as_array().unwrap().len(),
            MAX_FRONT_POINTS
        );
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
