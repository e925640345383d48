//! A run directory's checkpoint, written beside the generation loop instead of in it.
//!
//! Each checkpoint is flushed to disk before it replaces the last one (see
//! [`write_atomically`]), and that flush took 3 to 4 ms a generation on this project's machines:
//! 0.38 s of a 2 to 3 s paper run with `--out`, during which every evaluator waited at the
//! generation's barrier. So the loop only encodes the checkpoint and hands it to a writer
//! thread, and goes on. Only the latest one matters: one that is still waiting when a newer one
//! comes is dropped, so a slow disk costs checkpoints, not generations. A run killed meanwhile
//! resumes from the checkpoint before, which gives the same result (runs are deterministic).
//!
//! The two parts of a checkpoint that grow with the run are not in the checkpoint file: the
//! fitness cache (every genome evaluated) and the history (a record of every island in every
//! generation). Each checkpoint's new cache entries are appended to `cache.bin` and its new
//! history records to `history.bin` (both flushed before the checkpoint that counts them
//! replaces the last), and the checkpoint says how much of each file is its own ([`Extents`]).
//! Encoding the whole cache every generation had cost a 16 x 20 paper run a fifth of its
//! coordinator's CPU, and doubled a 256-island run's time a generation; the whole history, a
//! quarter of the coordinator's CPU in a 16 x 20 x 300 run, growing with the square of the
//! generations. New entries and records of a checkpoint that is dropped unwritten go out with the
//! next one.
//!
//! Whatever way the loop ends (finished, failed, or an error returned early), the latest
//! checkpoint is on disk before [`Checkpoints`] is gone, so that a message saying "the last
//! finished generation is checkpointed" is true. A write that failed is reported at the next
//! [`Checkpoints::store`] or at [`Checkpoints::finish`], which stops the run.

use std::cell::Cell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use anyhow::{Context, Result};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use super::coordinator::{write_atomically, CHECKPOINT};
use crate::ga::{Known, SplitCheckpoint};

/// The run directory's file of cache entries, one bincode record each, in evaluation order.
pub(super) const CACHE: &str = "cache.bin";
/// The run directory's file of history records, one bincode record a generation, in order.
pub(super) const HISTORY: &str = "history.bin";

/// How much of one of those files a checkpoint covers: its first `entries` records, `bytes` long.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct Extent {
    pub entries: u64,
    pub bytes: u64,
}

/// How much of [`CACHE`] and of [`HISTORY`] a checkpoint covers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct Extents {
    pub cache: Extent,
    pub history: Extent,
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// What goes to the end of one of the files before the pending checkpoint.
#[derive(Default)]
struct Appends {
    records: Vec<u8>,
    /// The length to cut the file to first (a replay went back to the run's start and the part
    /// is written again).
    cut_to: Option<u64>,
}

/// What the loop and the writer share.
#[derive(Default)]
struct Slot {
    /// The encoded checkpoint not yet taken by the writer.
    pending: Option<Vec<u8>>,
    /// Records to append before it: the cache's, the history's.
    cache: Appends,
    history: Appends,
    /// Why the last write failed, until the loop is told.
    failed: Option<String>,
    /// No more checkpoints: the writer ends once nothing is pending.
    closed: bool,
}

#[derive(Default)]
struct Shared {
    slot: Mutex<Slot>,
    /// Signalled when a checkpoint is pending and when the slot is closed.
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // The writer holds the lock only to take or put a value, never while it writes.
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The checkpoints of one run directory and the thread that writes them.
pub(super) struct Checkpoints {
    dir: PathBuf,
    shared: Arc<Shared>,
    writer: Option<JoinHandle<()>>,
    /// The cache entries and history records handed to the writer so far.
    extents: Cell<Extents>,
}

impl Checkpoints {
    /// Starts the writer of `dir`'s checkpoints; `resumed`: what of the cache and history files
    /// the run resumed from holds (nothing for a new run), which the files are cut to.
    pub fn start(dir: &Path, resumed: Extents) -> Result<Self> {
        for (name, extent) in [(CACHE, resumed.cache), (HISTORY, resumed.history)] {
            let path = dir.join(name);
            std::fs::OpenOptions::new()
                .create(true)
                .write(true)
                .truncate(false)
                .open(&path)
                .and_then(|file| file.set_len(extent.bytes))
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        let shared = Arc::new(Shared::default());
        let writer = std::thread::Builder::new()
            .name("dlga-checkpoint".into())
            .spawn({
                let (shared, dir) = (shared.clone(), dir.to_path_buf());
                move || write_until_closed(&shared, &dir)
            })
            .context("cannot start the checkpoint writer thread")?;
        Ok(Self {
            dir: dir.to_path_buf(),
            shared,
            writer: Some(writer),
            extents: Cell::new(resumed),
        })
    }

    /// The cache entries and history records that earlier checkpoints hold, which the next
    /// need not.
    pub fn known(&self) -> Known {
        let extents = self.extents.get();
        Known {
            cache: extents.cache.entries,
            history: extents.history.entries,
        }
    }

    /// Encodes `checkpoint` (bincode, which keeps non-finite floats; taken after
    /// [`known`](Self::known)) and hands it to the writer, or says why the run could not give
    /// one or why an earlier checkpoint could not be written.
    pub fn store<C: Serialize + SplitCheckpoint, E: std::fmt::Display>(
        &self,
        checkpoint: std::result::Result<C, E>,
    ) -> Result<()> {
        let mut checkpoint = checkpoint.map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        let mut extents = self.extents.get();
        let (from, entries) = checkpoint.cache_mut();
        let cache = split_off("cache", from, entries, &mut extents.cache)?;
        let (from, records) = checkpoint.history_mut();
        let history = split_off("history", from, records, &mut extents.history)?;
        let bytes = bincode::serde::encode_to_vec((extents, &checkpoint), config())
            .context("cannot encode the checkpoint")?;
        let mut slot = self.shared.lock();
        if let Some(failed) = slot.failed.take() {
            anyhow::bail!("{failed}");
        }
        slot.cache.take_in(cache);
        slot.history.take_in(history);
        slot.pending = Some(bytes);
        self.extents.set(extents);
        self.shared.changed.notify_all();
        Ok(())
    }

    /// Waits until the latest checkpoint is on disk and stops the writer; an error if a write
    /// failed since the last [`store`](Self::store).
    pub fn finish(mut self) -> Result<()> {
        self.close();
        match self.shared.lock().failed.take() {
            Some(failed) => Err(anyhow::anyhow!("{failed}")),
            None => Ok(()),
        }
    }

    fn close(&mut self) {
        self.shared.lock().closed = true;
        self.shared.changed.notify_all();
        if let Some(writer) = self.writer.take() {
            if writer.join().is_err() {
                tracing::error!(dir = %self.dir.display(), "the checkpoint writer panicked");
            }
        }
    }
}

impl Drop for Checkpoints {
    /// An early return still leaves the latest checkpoint on disk; a failed write is logged, as
    /// the error being returned is the one the user needs first.
    fn drop(&mut self) {
        self.close();
        if let Some(failed) = self.shared.lock().failed.take() {
            tracing::error!("{failed}");
        }
    }
}

/// Encodes a growing part's items (those from index `from` on) for its file, whose `extent` so
/// far they follow, and empties them out of the checkpoint: what to append, and `cut_to` 0 if
/// the part starts again from its beginning (a replay went back to the run's start).
fn split_off<T: Serialize>(
    what: &str,
    from: &mut u64,
    items: &mut Vec<T>,
    extent: &mut Extent,
) -> Result<Appends> {
    // A part that does not start where its file ends holds it all.
    let restart = *from != extent.entries;
    if restart && *from != 0 {
        anyhow::bail!(
            "checkpoint: its {what} starts at record {from}, and {} are written",
            extent.entries
        );
    }
    if restart {
        *extent = Extent::default();
    }
    let mut records = Vec::new();
    for item in items.drain(..) {
        bincode::serde::encode_into_std_write(&item, &mut records, config())
            .with_context(|| format!("cannot encode the checkpoint's {what}"))?;
        extent.entries += 1;
    }
    extent.bytes += records.len() as u64;
    *from = 0;
    Ok(Appends {
        records,
        cut_to: restart.then_some(0),
    })
}

impl Appends {
    /// Adds `newer` after what is still waiting here (all of it instead, if it starts again).
    fn take_in(&mut self, newer: Appends) {
        if newer.cut_to.is_some() {
            *self = newer;
        } else {
            self.records.extend_from_slice(&newer.records);
        }
    }
}

/// The writer thread: writes each pending checkpoint, after its cache and history records, until
/// the slot is closed and empty.
fn write_until_closed(shared: &Shared, dir: &Path) {
    let mut slot = shared.lock();
    loop {
        if let Some(bytes) = slot.pending.take() {
            let (cache, history) = (
                std::mem::take(&mut slot.cache),
                std::mem::take(&mut slot.history),
            );
            drop(slot);
            let written = append_records(&dir.join(CACHE), &cache)
                .and_then(|()| append_records(&dir.join(HISTORY), &history))
                .and_then(|()| write_atomically(&dir.join(CHECKPOINT), &bytes));
            slot = shared.lock();
            if let Err(e) = written {
                slot.failed = Some(format!("{e:#}"));
            }
        } else if slot.closed {
            return;
        } else {
            slot = shared.changed.wait(slot).unwrap_or_else(|p| p.into_inner());
        }
    }
}

/// Appends `appends` to the file at `path` (cut first, if it says so) and flushes it.
fn append_records(path: &Path, appends: &Appends) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if let Some(length) = appends.cut_to {
        file.set_len(length)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if appends.records.is_empty() && appends.cut_to.is_none() {
        return Ok(());
    }
    file.write_all(&appends.records)
        .and_then(|()| file.sync_data())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// With `--resume DIR`, [`read`] of DIR; else no checkpoint, and nothing of the files.
pub(super) fn read_resumed<T: DeserializeOwned + SplitCheckpoint>(
    resume: Option<&Path>,
) -> Result<(Option<T>, Extents)> {
    match resume {
        Some(dir) => read(dir).map(|(checkpoint, extents)| (Some(checkpoint), extents)),
        None => Ok((None, Extents::default())),
    }
}

/// The checkpoint of run directory `dir` (of one objective, or of several), its cache and history
/// read back from [`CACHE`] and [`HISTORY`], and how much of those files it covers.
pub(super) fn read<T: DeserializeOwned + SplitCheckpoint>(dir: &Path) -> Result<(T, Extents)> {
    let path = dir.join(CHECKPOINT);
    let bytes = std::fs::read(&path)
        .with_context(|| format!("cannot read the checkpoint {}", path.display()))?;
    let ((extents, mut checkpoint), _): ((Extents, T), _) =
        bincode::serde::decode_from_slice(&bytes, config()).with_context(|| damaged(&path))?;
    read_records(&dir.join(CACHE), extents.cache, checkpoint.cache_mut().1)?;
    read_records(
        &dir.join(HISTORY),
        extents.history,
        checkpoint.history_mut().1,
    )?;
    Ok((checkpoint, extents))
}

/// Why a file of the run directory cannot be resumed from.
fn damaged(what: &Path) -> String {
    format!(
        "{} is damaged, is a run of another kind (one objective or several) or was written by another dlga version; the run cannot continue from it (start it again without --resume, with --overwrite or another --out directory)",
        what.display()
    )
}

/// The first `extent` of the records in the file at `path`, pushed onto `into`.
fn read_records<T: DeserializeOwned>(path: &Path, extent: Extent, into: &mut Vec<T>) -> Result<()> {
    let records = match std::fs::read(path) {
        Ok(records) => records,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && extent.bytes == 0 => Vec::new(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let Some(records) = records.get(..extent.bytes as usize) else {
        anyhow::bail!(
            "{} holds {} bytes, and the checkpoint counts on {}: it was cut or replaced, so the run cannot continue from it (start it again without --resume, with --overwrite or another --out directory)",
            path.display(),
            records.len(),
            extent.bytes
        );
    };
    let first = into.len();
    let mut at = 0;
    while at < records.len() {
        let (record, used) = bincode::serde::decode_from_slice(&records[at..], config())
            .with_context(|| damaged(path))?;
        into.push(record);
        at += used;
    }
    if (into.len() - first) as u64 != extent.entries {
        anyhow::bail!("{}", damaged(path));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint of a generation number, a cache of numbers and a history of one number a
    /// generation.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Numbers {
        generation: u64,
        cache_from: u64,
        cache: Vec<u64>,
        history_from: u64,
        history: Vec<u64>,
    }

    impl SplitCheckpoint for Numbers {
        type Entry = u64;
        type Record = u64;

        fn cache_mut(&mut self) -> (&mut u64, &mut Vec<u64>) {
            (&mut self.cache_from, &mut self.cache)
        }

        fn history_mut(&mut self) -> (&mut u64, &mut Vec<u64>) {
            (&mut self.history_from, &mut self.history)
        }
    }

    /// The checkpoint of generation `generation` of a run whose cache holds 0..`held`, after
    /// `known`, as the archipelagos take it: each part whole if the run holds less than is known.
    fn numbers(generation: u64, held: u64, known: Known) -> std::result::Result<Numbers, String> {
        let cache_from = if known.cache <= held { known.cache } else { 0 };
        let history_from = if known.history <= generation {
            known.history
        } else {
            0
        };
        Ok(Numbers {
            generation,
            cache_from,
            cache: (cache_from..held).collect(),
            history_from,
            history: (history_from..generation).map(|g| 1000 + g).collect(),
        })
    }

    fn whole(generation: u64, held: u64) -> Numbers {
        numbers(generation, held, Known::default()).unwrap()
    }

    #[test]
    fn the_latest_checkpoint_is_on_disk_once_finished_or_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), Extents::default()).unwrap();
        // Checkpoints may be dropped unwritten here; their cache entries never are.
        for generation in 0..50u64 {
            checkpoints
                .store(numbers(generation, 30 * generation, checkpoints.known()))
                .unwrap();
        }
        checkpoints.finish().unwrap();
        let (back, extents) = read::<Numbers>(dir.path()).unwrap();
        assert_eq!(back, whole(49, 1470));
        assert_eq!((extents.cache.entries, extents.history.entries), (1470, 49));
        // Dropped without finish, as on an early return, after a resume that goes on from it.
        {
            let checkpoints = Checkpoints::start(dir.path(), extents).unwrap();
            checkpoints
                .store(numbers(50, 1500, checkpoints.known()))
                .unwrap();
        }
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(50, 1500));
    }

    #[test]
    fn a_run_that_goes_back_writes_its_cache_again_and_a_resume_cuts_what_it_did_not_count() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), Extents::default()).unwrap();
        checkpoints
            .store(numbers(7, 700, checkpoints.known()))
            .unwrap();
        // A replay back to the start, whose cache is smaller than the one written.
        checkpoints
            .store(numbers(0, 10, checkpoints.known()))
            .unwrap();
        checkpoints
            .store(numbers(1, 25, checkpoints.known()))
            .unwrap();
        checkpoints.finish().unwrap();
        let (back, extents) = read::<Numbers>(dir.path()).unwrap();
        assert_eq!(back, whole(1, 25));
        // Entries and records appended after the last checkpoint (a kill between the writes)
        // are cut by the resumed run, whose own follow the checkpoint's.
        for name in [CACHE, HISTORY] {
            std::fs::OpenOptions::new()
                .append(true)
                .open(dir.path().join(name))
                .unwrap()
                .write_all(&[1, 2, 3])
                .unwrap();
        }
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(1, 25));
        let checkpoints = Checkpoints::start(dir.path(), extents).unwrap();
        checkpoints
            .store(numbers(2, 40, checkpoints.known()))
            .unwrap();
        checkpoints.finish().unwrap();
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(2, 40));
    }

    #[test]
    fn a_cache_or_history_file_shorter_than_its_checkpoint_says_so() {
        for name in [CACHE, HISTORY] {
            let dir = tempfile::tempdir().unwrap();
            let checkpoints = Checkpoints::start(dir.path(), Extents::default()).unwrap();
            checkpoints
                .store(numbers(300, 300, Known::default()))
                .unwrap();
            checkpoints.finish().unwrap();
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(dir.path().join(name))
                .unwrap();
            file.set_len(100).unwrap();
            let error = format!("{:#}", read::<Numbers>(dir.path()).unwrap_err());
            assert!(
                error.contains(&format!("{name} holds 100 bytes"))
                    && error.contains("without --resume, with --overwrite"),
                "{error}"
            );
        }
    }

    #[test]
    fn a_failed_write_stops_the_run_with_the_path_named() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), Extents::default()).unwrap();
        std::fs::remove_dir_all(dir.path()).unwrap();
        checkpoints.store(numbers(1, 5, Known::default())).unwrap();
        let error = checkpoints.finish().unwrap_err().to_string();
        assert!(
            error.contains("cannot write") && error.contains(CACHE),
            "{error}"
        );
    }

    #[test]
    fn a_run_that_cannot_give_a_checkpoint_says_why() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), Extents::default()).unwrap();
        let failed: std::result::Result<Numbers, String> = Err("islands mid-migration".into());
        let error = checkpoints.store(failed).unwrap_err().to_string();
        assert_eq!(error, "checkpoint: islands mid-migration");
        checkpoints.finish().unwrap();
        assert!(!dir.path().join(CHECKPOINT).exists());
    }
}
