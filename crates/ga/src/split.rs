//! The parts of a checkpoint that grow with the run, stored apart from the rest of it.
//!
//! A run's fitness cache (every genome evaluated) and its history (a record of every island in
//! every generation) only grow. A run directory that rewrote them whole after every generation
//! would encode and write a quadratic amount over the run, on the generation loop's thread, so
//! each checkpoint taken with [`Known`] holds only what the earlier ones did not, and the run
//! directory appends that to a file of each part's own.

/// How many cache entries and history records the checkpoints taken so far hold.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Known {
    pub cache: u64,
    pub history: u64,
}

/// A checkpoint whose cache and history can be stored apart from the rest of it.
pub trait SplitCheckpoint {
    type Entry: serde::Serialize + serde::de::DeserializeOwned;
    type Record: serde::Serialize + serde::de::DeserializeOwned;

    /// The index of the first cache entry it holds (0: the whole cache), and the entries.
    fn cache_mut(&mut self) -> (&mut u64, &mut Vec<Self::Entry>);

    /// The index of the first history record it holds (0: the whole history), and the records.
    fn history_mut(&mut self) -> (&mut u64, &mut Vec<Self::Record>);
}

/// Where a checkpoint's part starts when earlier checkpoints hold `known` of the `held` items
/// the run has now: after them, or at 0 if the run holds fewer (a replay went back to its start,
/// and what was written is not its own any more).
pub(crate) fn first_new(known: u64, held: usize) -> u64 {
    if known <= held as u64 {
        known
    } else {
        0
    }
}

/// Why a checkpoint cannot be resumed from as it is: a part of it starts after records that were
/// not read back into it (`None`: it is whole).
pub(crate) fn unread_start(cache_from: u64, history_from: u64) -> Option<String> {
    (cache_from != 0 || history_from != 0).then(|| {
        format!(
            "its cache starts at entry {cache_from} and its history at generation {history_from}: what came before was not read"
        )
    })
}
