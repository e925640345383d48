//! When an evaluator asks for more work: once what it still holds would last its threads a few
//! round trips, not as soon as half its slots are free.
//!
//! Every lease costs both ends their messages' wake-ups (a request, a reply, a result batch), on
//! the same cores as the simulations where the evaluators share a machine. A node that asks when
//! half its slots are free holds many items when it asks, so the dispatcher's share rules (which
//! count what it holds) give it small leases: about 11 items a lease over the paper problem's
//! generations of 160 items a node (docs/guide/benchmarks.md#distributed-efficiency). Asked
//! later, the same shares give larger leases and fewer of them. "Later" is measured, not fixed:
//! the items held must cover [`ROUND_TRIPS`] round trips of a work query at the pace the node's
//! threads evaluate them, and at least two batches a thread (one running, one queued), so that
//! no thread waits for a reply; for objectives so cheap that a round trip takes more than half
//! the slots' worth of evaluations, the node asks when half its slots are free, as before.
//!
//! No I/O and no clock of its own: the caller measures and says how long things took.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Round trips of a work query that the items held when the node asks must cover: the reply can
/// be late when the coordinator is busy (a generation's start, another node's results).
pub(crate) const ROUND_TRIPS: u32 = 4;

/// Round trips remembered; their median is the node's estimate, so that a request parked at the
/// coordinator until work came (which takes as long as a generation's end) does not count.
const REMEMBERED: usize = 9;

/// The last [`REMEMBERED`] durations of a work query answered with work, from the decision to
/// ask to the items queued.
#[derive(Debug, Default)]
pub(crate) struct RoundTrips {
    recent: Vec<Duration>,
    next: usize,
}

impl RoundTrips {
    pub fn record(&mut self, took: Duration) {
        if self.recent.len() < REMEMBERED {
            self.recent.push(took);
        } else {
            self.recent[self.next] = took;
        }
        self.next = (self.next + 1) % REMEMBERED;
    }

    /// The median of the remembered round trips (the upper one of an even count), if any.
    pub fn typical(&self) -> Option<Duration> {
        let mut sorted = self.recent.clone();
        sorted.sort_unstable();
        sorted.get(sorted.len() / 2).copied()
    }
}

/// How long a thread takes per item: a running average over the batches the node's threads
/// finish, shared by them (a race between two threads' updates loses one sample of an estimate).
#[derive(Debug, Default)]
pub(crate) struct ItemTime {
    /// Nanoseconds; 0 before the first batch.
    nanos: AtomicU64,
}

impl ItemTime {
    /// A thread took `took` for a batch of `items`.
    pub fn record(&self, took: Duration, items: usize) {
        if items == 0 {
            return;
        }
        let sample = u64::try_from(took.as_nanos() / items as u128)
            .unwrap_or(u64::MAX)
            .max(1);
        let old = self.nanos.load(Ordering::Relaxed);
        // A weight of 1/8 for the newest: a few batches to follow a change of pace, while one
        // design that ends early or late moves it little.
        let new = if old == 0 {
            sample
        } else {
            old - old / 8 + sample / 8
        };
        self.nanos.store(new, Ordering::Relaxed);
    }

    pub fn get(&self) -> Option<Duration> {
        match self.nanos.load(Ordering::Relaxed) {
            0 => None,
            nanos => Some(Duration::from_nanos(nanos)),
        }
    }
}

/// Items a node holds (queued or running) at most when it asks for more: enough for `threads`
/// threads evaluating one item in `item_time` each over [`ROUND_TRIPS`] times `round_trip`, and
/// two batches of `grain` a thread, but never more than half its `target` (the rule before
/// anything is measured, and for objectives cheaper than a round trip).
pub(crate) fn low_water(
    target: usize,
    threads: usize,
    grain: usize,
    round_trip: Option<Duration>,
    item_time: Option<Duration>,
) -> usize {
    let half = target - target.div_ceil(2);
    let (Some(round_trip), Some(item_time)) = (round_trip, item_time) else {
        return half;
    };
    let per_thread = (round_trip * ROUND_TRIPS)
        .as_nanos()
        .div_ceil(item_time.as_nanos().max(1));
    let covering = usize::try_from(per_thread)
        .unwrap_or(usize::MAX)
        .saturating_mul(threads);
    let floor = 2 * grain.max(1) * threads;
    covering.max(floor).min(half)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);
    const US: Duration = Duration::from_micros(1);

    #[test]
    fn before_anything_is_measured_a_node_asks_when_half_its_slots_are_free() {
        assert_eq!(low_water(96, 1, 4, None, None), 48);
        assert_eq!(low_water(96, 1, 4, Some(MS), None), 48);
        assert_eq!(low_water(96, 1, 4, None, Some(MS)), 48);
        assert_eq!(low_water(7, 1, 1, None, None), 3);
    }

    #[test]
    fn slow_items_are_asked_for_when_two_batches_a_thread_are_left() {
        // 0.3 ms round trips, 0.25 ms an item: four round trips are five items a thread, less
        // than two batches of four.
        assert_eq!(low_water(96, 1, 4, Some(300 * US), Some(250 * US)), 8);
        assert_eq!(low_water(192, 2, 4, Some(300 * US), Some(250 * US)), 16);
    }

    #[test]
    fn the_items_held_cover_four_round_trips_at_the_threads_pace() {
        // 1 ms round trips, 0.1 ms an item: 40 items a thread.
        assert_eq!(low_water(96, 1, 4, Some(MS), Some(100 * US)), 40);
        // Two threads eat twice as fast.
        assert_eq!(low_water(192, 2, 4, Some(MS), Some(100 * US)), 80);
    }

    #[test]
    fn items_cheaper_than_a_round_trip_keep_half_the_slots() {
        assert_eq!(low_water(96, 1, 1, Some(MS), Some(US)), 48);
        // Two batches a thread above half the target: half the target still bounds it.
        assert_eq!(low_water(4, 1, 4, Some(MS), Some(MS)), 2);
    }

    #[test]
    fn a_parked_query_does_not_move_the_round_trip() {
        let mut trips = RoundTrips::default();
        assert_eq!(trips.typical(), None);
        for _ in 0..6 {
            trips.record(300 * US);
        }
        // Parked until a generation's work came.
        trips.record(40 * MS);
        trips.record(40 * MS);
        assert_eq!(trips.typical(), Some(300 * US));
        // Only the last nine count: a slower link shows within a few queries.
        for _ in 0..5 {
            trips.record(2 * MS);
        }
        assert_eq!(trips.typical(), Some(2 * MS));
    }

    #[test]
    fn the_item_time_follows_the_threads_batches() {
        let time = ItemTime::default();
        assert_eq!(time.get(), None);
        time.record(MS, 4);
        assert_eq!(time.get(), Some(250 * US));
        // One batch four times as slow moves it by an eighth of the difference.
        time.record(4 * MS, 4);
        assert_eq!(time.get(), Some(250 * US + 750 * US / 8));
        time.record(MS, 0);
        assert_eq!(time.get(), Some(250 * US + 750 * US / 8));
    }
}
