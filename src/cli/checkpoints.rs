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
//! Whatever way the loop ends (finished, failed, or an error returned early), the latest
//! checkpoint is on disk before [`Checkpoints`] is gone, so that a message saying "the last
//! finished generation is checkpointed" is true. A write that failed is reported at the next
//! [`Checkpoints::store`] or at [`Checkpoints::finish`], which stops the run.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use anyhow::{Context, Result};

use super::coordinator::{write_atomically, CHECKPOINT};

/// What the loop and the writer share.
#[derive(Default)]
struct Slot {
    /// The encoded checkpoint not yet taken by the writer.
    pending: Option<Vec<u8>>,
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
    path: PathBuf,
    shared: Arc<Shared>,
    writer: Option<JoinHandle<()>>,
}

impl Checkpoints {
    /// Starts the writer of `dir`'s checkpoint.
    pub fn start(dir: &Path) -> Result<Self> {
        let path = dir.join(CHECKPOINT);
        let shared = Arc::new(Shared::default());
        let writer = std::thread::Builder::new()
            .name("dlga-checkpoint".into())
            .spawn({
                let (shared, path) = (shared.clone(), path.clone());
                move || write_until_closed(&shared, &path)
            })
            .context("cannot start the checkpoint writer thread")?;
        Ok(Self {
            path,
            shared,
            writer: Some(writer),
        })
    }

    /// Encodes `checkpoint` (bincode, which keeps non-finite floats) and hands it to the writer,
    /// or says why the run could not give one or why an earlier checkpoint could not be written.
    pub fn store<C: serde::Serialize, E: std::fmt::Display>(
        &self,
        checkpoint: std::result::Result<C, E>,
    ) -> Result<()> {
        let checkpoint = checkpoint.map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        let bytes = bincode::serde::encode_to_vec(checkpoint, bincode::config::standard())
            .context("cannot encode the checkpoint")?;
        let mut slot = self.shared.lock();
        if let Some(failed) = slot.failed.take() {
            anyhow::bail!("{failed}");
        }
        slot.pending = Some(bytes);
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
                tracing::error!(path = %self.path.display(), "the checkpoint writer panicked");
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

/// The writer thread: writes each pending checkpoint until the slot is closed and empty.
fn write_until_closed(shared: &Shared, path: &Path) {
    let mut slot = shared.lock();
    loop {
        if let Some(bytes) = slot.pending.take() {
            drop(slot);
            let written = write_atomically(path, &bytes);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn read(dir: &Path) -> Vec<u64> {
        super::super::coordinator::read_checkpoint(&dir.join(CHECKPOINT)).unwrap()
    }

    #[test]
    fn the_latest_checkpoint_is_on_disk_once_finished_or_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path()).unwrap();
        for generation in 0..50u64 {
            let ok: std::result::Result<_, String> = Ok(vec![generation; 1000]);
            checkpoints.store(ok).unwrap();
        }
        checkpoints.finish().unwrap();
        assert_eq!(read(dir.path()), vec![49; 1000]);
        // Dropped without finish, as on an early return.
        {
            let checkpoints = Checkpoints::start(dir.path()).unwrap();
            let ok: std::result::Result<_, String> = Ok(vec![7u64]);
            checkpoints.store(ok).unwrap();
        }
        assert_eq!(read(dir.path()), vec![7]);
    }

    #[test]
    fn a_failed_write_stops_the_run_with_the_path_named() {
        let dir = tempfile::tempdir().unwrap();
        let gone = dir.path().join("removed");
        let checkpoints = Checkpoints::start(&gone).unwrap();
        let ok: std::result::Result<_, String> = Ok(1u64);
        checkpoints.store(ok).unwrap();
        let error = checkpoints.finish().unwrap_err().to_string();
        assert!(
            error.contains("cannot write") && error.contains("removed"),
            "{error}"
        );
    }

    #[test]
    fn a_run_that_cannot_give_a_checkpoint_says_why() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoints = Checkpoints::start(dir.path()).unwrap();
        let failed: std::result::Result<u64, String> = Err("islands mid-migration".into());
        let error = checkpoints.store(failed).unwrap_err().to_string();
        assert_eq!(error, "checkpoint: islands mid-migration");
        checkpoints.finish().unwrap();
        assert!(!dir.path().join(CHECKPOINT).exists());
    }
}
