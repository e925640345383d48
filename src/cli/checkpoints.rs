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
//! The fitness cache, which holds every genome evaluated and grows with the run, is not in the
//! checkpoint file: each checkpoint's new entries are appended to `cache.bin` (flushed before
//! the checkpoint that counts them replaces the last), and the checkpoint says how much of that
//! file is its own ([`CacheExtent`]). Encoding the whole cache every generation had cost a 16 x 20
//! paper run a fifth of its coordinator's CPU, and doubled a 256-island run's time a generation.
//! New entries of a checkpoint that is dropped unwritten go out with the next one.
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
use crate::ga::SplitCache;

/// The run directory's file of cache entries, one bincode record each, in evaluation order.
pub(super) const CACHE: &str = "cache.bin";

/// How much of [`CACHE`] a checkpoint covers: its first `entries` records, `bytes` long.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct CacheExtent {
    pub entries: u64,
    pub bytes: u64,
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// What the loop and the writer share.
#[derive(Default)]
struct Slot {
    /// The encoded checkpoint not yet taken by the writer.
    pending: Option<Vec<u8>>,
    /// Cache records to append before it, and the length to cut the file to first (a replay
    /// went back to the run's start and the cache is written again).
    records: Vec<u8>,
    cut_to: Option<u64>,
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
    /// The cache entries handed to the writer so far.
    extent: Cell<CacheExtent>,
}

impl Checkpoints {
    /// Starts the writer of `dir`'s checkpoints; `resumed`: what of the cache file the run
    /// resumed from holds (nothing for a new run), which the file is cut to.
    pub fn start(dir: &Path, resumed: CacheExtent) -> Result<Self> {
        let cache = dir.join(CACHE);
        std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .open(&cache)
            .and_then(|file| file.set_len(resumed.bytes))
            .with_context(|| format!("cannot write {}", cache.display()))?;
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
            extent: Cell::new(resumed),
        })
    }

    /// The cache entries that earlier checkpoints hold, which the next need not.
    pub fn known(&self) -> u64 {
        self.extent.get().entries
    }

    /// Encodes `checkpoint` (bincode, which keeps non-finite floats; taken after [`known`](Self::known)
    /// entries of the cache) and hands it to the writer, or says why the run could not give one
    /// or why an earlier checkpoint could not be written.
    pub fn store<C: Serialize + SplitCache, E: std::fmt::Display>(
        &self,
        checkpoint: std::result::Result<C, E>,
    ) -> Result<()> {
        let mut checkpoint = checkpoint.map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        let (from, entries) = checkpoint.cache_mut();
        let mut extent = self.extent.get();
        // A checkpoint whose cache does not start where the file ends holds it all.
        let restart = *from != extent.entries;
        if restart && *from != 0 {
            anyhow::bail!(
                "checkpoint: its cache starts at entry {from}, and {} are written",
                extent.entries
            );
        }
        if restart {
            extent = CacheExtent::default();
        }
        let mut records = Vec::new();
        for entry in entries.drain(..) {
            bincode::serde::encode_into_std_write(&entry, &mut records, config())
                .context("cannot encode the checkpoint's cache")?;
            extent.entries += 1;
        }
        extent.bytes += records.len() as u64;
        *from = 0;
        let bytes = bincode::serde::encode_to_vec((extent, &checkpoint), config())
            .context("cannot encode the checkpoint")?;
        let mut slot = self.shared.lock();
        if let Some(failed) = slot.failed.take() {
            anyhow::bail!("{failed}");
        }
        if restart {
            slot.records.clear();
            slot.cut_to = Some(0);
        }
        slot.records.extend_from_slice(&records);
        slot.pending = Some(bytes);
        self.extent.set(extent);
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

/// The writer thread: writes each pending checkpoint, after its cache records, until the slot is
/// closed and empty.
fn write_until_closed(shared: &Shared, dir: &Path) {
    let mut slot = shared.lock();
    loop {
        if let Some(bytes) = slot.pending.take() {
            let (records, cut_to) = (std::mem::take(&mut slot.records), slot.cut_to.take());
            drop(slot);
            let written = append_records(&dir.join(CACHE), cut_to, &records)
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

/// Appends `records` to the cache file (cut to `cut_to` first, if given) and flushes it.
fn append_records(path: &Path, cut_to: Option<u64>, records: &[u8]) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if let Some(length) = cut_to {
        file.set_len(length)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if records.is_empty() && cut_to.is_none() {
        return Ok(());
    }
    file.write_all(records)
        .and_then(|()| file.sync_data())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// With `--resume DIR`, [`read`] of DIR; else no checkpoint, and nothing of a cache file.
pub(super) fn read_resumed<T: DeserializeOwned + SplitCache>(
    resume: Option<&Path>,
) -> Result<(Option<T>, CacheExtent)> {
    match resume {
        Some(dir) => read(dir).map(|(checkpoint, extent)| (Some(checkpoint), extent)),
        None => Ok((None, CacheExtent::default())),
    }
}

/// The checkpoint of run directory `dir` (of one objective, or of several), its cache read back
/// from [`CACHE`], and how much of that file it covers.
pub(super) fn read<T: DeserializeOwned + SplitCache>(dir: &Path) -> Result<(T, CacheExtent)> {
    let path = dir.join(CHECKPOINT);
    let bytes = std::fs::read(&path)
        .with_context(|| format!("cannot read the checkpoint {}", path.display()))?;
    let damaged = |what: &Path| {
        format!(
            "{} is damaged, is a run of another kind (one objective or several) or was written by another dlga version; the run cannot continue from it (start it again without --resume)",
            what.display()
        )
    };
    let ((extent, mut checkpoint), _): ((CacheExtent, T), _) =
        bincode::serde::decode_from_slice(&bytes, config()).with_context(|| damaged(&path))?;
    let cache = dir.join(CACHE);
    let records = match std::fs::read(&cache) {
        Ok(records) => records,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && extent.bytes == 0 => Vec::new(),
        Err(e) => {
            return Err(e).with_context(|| format!("cannot read the cache {}", cache.display()))
        }
    };
    let Some(records) = records.get(..extent.bytes as usize) else {
        anyhow::bail!(
            "{} holds {} bytes, and the checkpoint counts on {}: it was cut or replaced, so the run cannot continue from it (start it again without --resume)",
            cache.display(),
            records.len(),
            extent.bytes
        );
    };
    let (_, entries) = checkpoint.cache_mut();
    let mut at = 0;
    while at < records.len() {
        let (entry, used) = bincode::serde::decode_from_slice(&records[at..], config())
            .with_context(|| damaged(&cache))?;
        entries.push(entry);
        at += used;
    }
    if entries.len() as u64 != extent.entries {
        anyhow::bail!("{}", damaged(&cache));
    }
    Ok((checkpoint, extent))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint of a generation number and a cache of numbers.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Numbers {
        generation: u64,
        cache_from: u64,
        cache: Vec<u64>,
    }

    impl SplitCache for Numbers {
        type Entry = u64;

        fn cache_mut(&mut self) -> (&mut u64, &mut Vec<u64>) {
            (&mut self.cache_from, &mut self.cache)
        }
    }

    /// The checkpoint of generation `generation` of a run whose cache holds 0..`held`, after
    /// `known` entries.
    fn numbers(generation: u64, held: u64, known: u64) -> std::result::Result<Numbers, String> {
        let from = if known <= held { known } else { 0 };
        Ok(Numbers {
            generation,
            cache_from: from,
            cache: (from..held).collect(),
        })
    }

    fn whole(generation: u64, held: u64) -> Numbers {
        Numbers {
            generation,
            cache_from: 0,
            cache: (0..held).collect(),
        }
    }

    #[test]
    fn the_latest_checkpoint_is_on_disk_once_finished_or_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), CacheExtent::default()).unwrap();
        // Checkpoints may be dropped unwritten here; their cache entries never are.
        for generation in 0..50u64 {
            checkpoints
                .store(numbers(generation, 30 * generation, checkpoints.known()))
                .unwrap();
        }
        checkpoints.finish().unwrap();
        let (back, extent) = read::<Numbers>(dir.path()).unwrap();
        assert_eq!(back, whole(49, 1470));
        assert_eq!(extent.entries, 1470);
        // Dropped without finish, as on an early return, after a resume that goes on from it.
        {
            let checkpoints = Checkpoints::start(dir.path(), extent).unwrap();
            checkpoints
                .store(numbers(50, 1500, checkpoints.known()))
                .unwrap();
        }
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(50, 1500));
    }

    #[test]
    fn a_run_that_goes_back_writes_its_cache_again_and_a_resume_cuts_what_it_did_not_count() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), CacheExtent::default()).unwrap();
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
        let (back, extent) = read::<Numbers>(dir.path()).unwrap();
        assert_eq!(back, whole(1, 25));
        // Entries appended after the last checkpoint (a kill between the two writes) are cut
        // by the resumed run, whose own entries follow the checkpoint's.
        std::fs::OpenOptions::new()
            .append(true)
            .open(dir.path().join(CACHE))
            .unwrap()
            .write_all(&[1, 2, 3])
            .unwrap();
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(1, 25));
        let checkpoints = Checkpoints::start(dir.path(), extent).unwrap();
        checkpoints
            .store(numbers(2, 40, checkpoints.known()))
            .unwrap();
        checkpoints.finish().unwrap();
        assert_eq!(read::<Numbers>(dir.path()).unwrap().0, whole(2, 40));
    }

    #[test]
    fn a_cache_file_shorter_than_its_checkpoint_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), CacheExtent::default()).unwrap();
        checkpoints.store(numbers(3, 300, 0)).unwrap();
        checkpoints.finish().unwrap();
        let cache = dir.path().join(CACHE);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(&cache)
            .unwrap();
        file.set_len(100).unwrap();
        let error = format!("{:#}", read::<Numbers>(dir.path()).unwrap_err());
        assert!(
            error.contains("cache.bin holds 100 bytes") && error.contains("without --resume"),
            "{error}"
        );
    }

    #[test]
    fn a_failed_write_stops_the_run_with_the_path_named() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), CacheExtent::default()).unwrap();
        std::fs::remove_dir_all(dir.path()).unwrap();
        checkpoints.store(numbers(1, 5, 0)).unwrap();
        let error = checkpoints.finish().unwrap_err().to_string();
        assert!(
            error.contains("cannot write") && error.contains(CACHE),
            "{error}"
        );
    }

    #[test]
    fn a_run_that_cannot_give_a_checkpoint_says_why() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path(), CacheExtent::default()).unwrap();
        let failed: std::result::Result<Numbers, String> = Err("islands mid-migration".into());
        let error = checkpoints.store(failed).unwrap_err().to_string();
        assert_eq!(error, "checkpoint: islands mid-migration");
        checkpoints.finish().unwrap();
        assert!(!dir.path().join(CHECKPOINT).exists());
    }
}
