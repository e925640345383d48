//! What an evaluator holds back of its results: the outcomes of one lease (one work reply) go
//! to the coordinator in one message when the last of its items is done, instead of one
//! message per batch a worker finishes. With simulations of half a millisecond, messages per
//! batch of four cost the coordinator a quarter of a core in thread hand-offs
//! (docs/guide/benchmarks.md#distributed-efficiency).
//!
//! Outcomes wait at most the hold, so that slow objectives still report (each kept result
//! extends the lease's deadline at the coordinator), and all of them go when the node asks for
//! more work (the coordinator counts items whose results it has not seen as still held, and
//! leases no more than the node declared it holds) or stops. No I/O and no clock of its own:
//! the caller says what time it is.

use std::collections::HashMap;
use std::hash::Hash;
use std::time::{Duration, Instant};

/// The outcomes of leases `K` waiting to be sent.
pub(crate) struct Holding<K, T> {
    hold: Duration,
    held: HashMap<K, Held<T>>,
    /// Items still to come of leases sent in part (held too long, or flushed).
    unreported: HashMap<K, usize>,
}

/// One lease's waiting outcomes, since when the first of them waits, and how many of its items
/// have not come yet.
struct Held<T> {
    since: Instant,
    unreported: usize,
    outcomes: Vec<T>,
}

impl<K: Copy + Eq + Hash, T> Holding<K, T> {
    /// Outcomes wait at most `hold` (zero: each goes at the next [`Holding::take_due`]).
    pub fn new(hold: Duration) -> Self {
        Holding {
            hold,
            held: HashMap::new(),
            unreported: HashMap::new(),
        }
    }

    /// Takes in an outcome of lease `lease`, which came with `items` items, at `now`.
    pub fn push(&mut self, lease: K, items: usize, outcome: T, now: Instant) {
        let unreported = &mut self.unreported;
        let waiting = self.held.entry(lease).or_insert_with(|| Held {
            since: now,
            unreported: unreported.remove(&lease).unwrap_or(items),
            outcomes: Vec::new(),
        });
        waiting.unreported = waiting.unreported.saturating_sub(1);
        waiting.outcomes.push(outcome);
    }

    /// When the longest-waiting outcome is due, if any waits.
    pub fn deadline(&self) -> Option<Instant> {
        self.held.values().map(|h| h.since + self.hold).min()
    }

    /// The outcomes to send at `now`, per lease: those of leases whose items are all done or
    /// that have waited the hold, or every one with `all` (before a work request, at the end).
    pub fn take_due(&mut self, now: Instant, all: bool) -> Vec<(K, Vec<T>)> {
        let hold = self.hold;
        let due = |h: &mut Held<T>| all || h.unreported == 0 || now.duration_since(h.since) >= hold;
        let unreported = &mut self.unreported;
        (self.held.extract_if(|_, h| due(h)))
            .map(|(lease, held)| {
                if held.unreported > 0 {
                    unreported.insert(lease, held.unreported);
                }
                (lease, held.outcomes)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOLD: Duration = Duration::from_millis(20);

    fn sorted(mut sent: Vec<(u32, Vec<u32>)>) -> Vec<(u32, Vec<u32>)> {
        sent.sort();
        sent
    }

    #[test]
    fn a_lease_goes_in_one_message_when_its_last_item_is_done() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.push(1, 3, 10, t0);
        holding.push(1, 3, 11, t0);
        holding.push(2, 2, 20, t0);
        assert!(holding.take_due(t0, false).is_empty());
        holding.push(1, 3, 12, t0);
        assert_eq!(holding.take_due(t0, false), vec![(1, vec![10, 11, 12])]);
        // The other lease waits on.
        assert_eq!(holding.deadline(), Some(t0 + HOLD));
    }

    #[test]
    fn outcomes_that_waited_the_hold_go_and_the_rest_of_their_lease_goes_when_done() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.push(7, 3, 1, t0);
        assert!(holding.take_due(t0 + HOLD / 2, false).is_empty());
        assert_eq!(holding.take_due(t0 + HOLD, false), vec![(7, vec![1])]);
        assert_eq!(holding.deadline(), None);
        // Two of the lease's three are still to come: the first of them alone does not end it.
        let t1 = t0 + 2 * HOLD;
        holding.push(7, 3, 2, t1);
        assert!(holding.take_due(t1, false).is_empty());
        holding.push(7, 3, 3, t1);
        assert_eq!(holding.take_due(t1, false), vec![(7, vec![2, 3])]);
        assert_eq!(holding.deadline(), None);
    }

    #[test]
    fn a_flush_sends_every_waiting_outcome() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.push(1, 4, 10, t0);
        holding.push(2, 4, 20, t0);
        holding.push(2, 4, 21, t0);
        assert_eq!(
            sorted(holding.take_due(t0, true)),
            vec![(1, vec![10]), (2, vec![20, 21])]
        );
        assert!(holding.take_due(t0 + 10 * HOLD, true).is_empty());
        // What is still to come of lease 2 is counted from what was sent.
        holding.push(2, 4, 22, t0);
        holding.push(2, 4, 23, t0);
        assert_eq!(holding.take_due(t0, false), vec![(2, vec![22, 23])]);
    }

    #[test]
    fn with_no_hold_every_outcome_goes_at_once() {
        let t0 = Instant::now();
        let mut holding = Holding::new(Duration::ZERO);
        holding.push(1, 8, 10, t0);
        assert_eq!(holding.take_due(t0, false), vec![(1, vec![10])]);
    }
}
