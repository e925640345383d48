//! A coordinator process's history on the bus: a queryable on `dlga/<run>/history/<process>`
//! that answers with every generation of its islands so far (best, mean, diversity) and its last
//! status, so that a dashboard started in the middle of a run, or restarted, still shows the run
//! from generation 0, even while the run stands still (waiting for evaluators). The status
//! carries only the last generation, and is published only when something happens.
//!
//! The answer is JSON ([`HistoryReply`]), one column per figure and island, which keeps a long
//! run's history a few bytes per number.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use zenoh::Session;

use super::keys::RunKeys;
use super::status::{finite, StatusView};
use super::BusError;
use dlga_ga::GenerationRecord;

/// One island's figures from generation `first_generation` on, one entry per generation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IslandHistory {
    pub island: u32,
    pub first_generation: u64,
    pub best: Vec<Option<f64>>,
    pub mean: Vec<Option<f64>>,
    pub diversity: Vec<Option<f64>>,
}

impl IslandHistory {
    /// Generations held.
    pub fn len(&self) -> usize {
        self.best.len()
    }

    pub fn is_empty(&self) -> bool {
        self.best.is_empty()
    }
}

/// The answer of a history queryable: the islands of one process, and its last status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HistoryReply {
    pub islands: Vec<IslandHistory>,
    pub status: Option<StatusView>,
}

/// The history of the islands of this process, as records come in, and its last status.
#[derive(Debug, Default)]
struct Store {
    islands: BTreeMap<u32, IslandHistory>,
    status: Option<StatusView>,
}

impl Store {
    fn record(&mut self, record: &GenerationRecord) {
        for i in &record.islands {
            let h = self
                .islands
                .entry(i.island)
                .or_insert_with(|| IslandHistory {
                    island: i.island,
                    first_generation: record.generation,
                    ..IslandHistory::default()
                });
            let next = h.first_generation + h.len() as u64;
            // A generation evaluated again (after a resume) is already there; generations are
            // otherwise recorded in order, so nothing is ever missing in between.
            if record.generation != next {
                continue;
            }
            h.best.push(finite(i.best));
            h.mean.push(finite(i.mean));
            h.diversity.push(finite(i.diversity));
        }
    }

    /// Forgets generation `generation` and every later one (the run is replayed from there).
    fn rewind(&mut self, generation: u64) {
        self.islands.retain(|_, h| {
            let kept = generation.saturating_sub(h.first_generation) as usize;
            h.best.truncate(kept);
            h.mean.truncate(kept);
            h.diversity.truncate(kept);
            !h.is_empty()
        });
    }

    fn reply(&self) -> HistoryReply {
        HistoryReply {
            islands: self.islands.values().cloned().collect(),
            status: self.status.clone(),
        }
    }
}

/// Serves the history of this process's islands until dropped.
pub struct HistoryServer {
    store: Arc<Mutex<Store>>,
    task: tokio::task::JoinHandle<()>,
}

impl HistoryServer {
    /// Declares the queryable of this process (its session id) for run `run_id`, holding
    /// `records` already (a resumed run's history).
    pub async fn start(
        session: &Session,
        run_id: &str,
        records: &[GenerationRecord],
    ) -> Result<Self, BusError> {
        let keys = RunKeys::new(run_id)?;
        let key = keys.history(&session.zid().to_string())?;
        let mut store = Store::default();
        records.iter().for_each(|r| store.record(r));
        let store = Arc::new(Mutex::new(store));
        let queryable = session
            .declare_queryable(key.as_str())
            .await
            .map_err(|e| BusError::Zenoh(format!("cannot declare the history queryable: {e}")))?;
        let task = tokio::spawn({
            let store = store.clone();
            async move {
                while let Ok(query) = queryable.recv_async().await {
                    let json = serde_json::to_string(&lock(&store).reply()).unwrap_or_default();
                    if let Err(e) = query.reply(key.as_str(), json).await {
                        tracing::debug!(error = %e, "history reply not delivered");
                    }
                }
            }
        });
        Ok(Self { store, task })
    }

    /// Adds a generation.
    pub fn record(&self, record: &GenerationRecord) {
        lock(&self.store).record(record);
    }

    /// The run goes back to generation `generation` (a `--verify` replay): what was recorded
    /// from there on used a liar's values, and is recorded again as the replay gets there.
    pub fn rewind(&self, generation: u64) {
        lock(&self.store).rewind(generation);
    }

    /// The status JSON this process last published (as [`super::BusMonitor::status_json`]
    /// writes it).
    pub fn set_status(&self, json: &str) {
        lock(&self.store).status = serde_json::from_str(json).ok();
    }
}

impl Drop for HistoryServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn lock(store: &Mutex<Store>) -> std::sync::MutexGuard<'_, Store> {
    store.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlga_ga::IslandRecord;

    fn record(generation: u64) -> GenerationRecord {
        GenerationRecord {
            generation,
            islands: (2..4)
                .map(|island| IslandRecord {
                    generation,
                    island,
                    best: 10.0 - generation as f64,
                    mean: f64::NAN,
                    std: 0.0,
                    diversity: 0.2,
                    evaluations: 0,
                    cache_hits: 0,
                    failures: 0,
                    immigrants: 0,
                })
                .collect(),
            best_fitness: 0.0,
            best_genes: vec![],
            best_island: 2,
            evaluations: 0,
            cache_hits: 0,
            failures: 0,
            migrants: 0,
        }
    }

    #[test]
    fn every_generation_once_in_order() {
        let mut store = Store::default();
        for g in [0, 1, 2, 2, 3] {
            store.record(&record(g));
        }
        let reply = store.reply();
        assert_eq!(reply.islands.len(), 2);
        let h = &reply.islands[1];
        assert_eq!((h.island, h.first_generation, h.len()), (3, 0, 4));
        assert_eq!(h.best[3], Some(7.0));
        assert_eq!(h.mean[0], None);
        let json = serde_json::to_string(&reply).unwrap();
        assert_eq!(serde_json::from_str::<HistoryReply>(&json).unwrap(), reply);
    }

    #[test]
    fn a_replay_forgets_its_generations_and_records_them_again() {
        let mut store = Store::default();
        for g in 0..4 {
            store.record(&record(g));
        }
        store.rewind(2);
        assert!(store.reply().islands.iter().all(|h| h.len() == 2));
        let mut replayed = record(2);
        replayed.islands[0].best = -1.0;
        store.record(&replayed);
        store.record(&record(3));
        let reply = store.reply();
        assert_eq!(reply.islands[0].best[2..], [Some(-1.0), Some(7.0)]);
        store.rewind(0);
        assert!(store.reply().islands.is_empty());
    }
}
