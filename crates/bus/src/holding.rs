//! What an evaluator holds back of its results: those for one coordinator (a destination: spec
//! and ticket) go in one message when the node has none of that coordinator's items left to
//! evaluate, or with the node's next work request, which carries them, instead of one message
//! per lease or per batch a worker finishes (while a work request is open, the send task sends
//! each outcome as it comes: `all` in [`Holding::take_due`]). With simulations of half a
//! millisecond, messages cost the coordinator and the shared cores more than anything else the
//! bus does (docs/guide/benchmarks.md#distributed-efficiency).
//!
//! Why waiting for the last item costs the GA nothing: while the node still has items of a
//! coordinator's batch, that batch cannot be complete without them either, and the node asks
//! for more work (carrying what it holds) before its items run out. Outcomes still wait at most
//! the hold, so that slow objectives report (each kept result extends the lease's deadline at
//! the coordinator) and a coordinator with several batches open is not kept waiting long.
//! No I/O and no clock of its own: the caller says what time it is.

use std::collections::HashMap;
use std::hash::Hash;
use std::time::{Duration, Instant};

/// The outcomes `T` waiting to be sent to destinations `K`, and the items each destination
/// still has at the node.
pub(crate) struct Holding<K, T> {
    hold: Duration,
    held: HashMap<K, Held<T>>,
    /// Items leased by each destination whose outcomes have not come yet.
    unfinished: HashMap<K, usize>,
}

/// One destination's waiting outcomes, and since when the first of them waits.
struct Held<T> {
    since: Instant,
    outcomes: Vec<T>,
}

impl<K: Copy + Eq + Hash, T> Holding<K, T> {
    /// Outcomes wait at most `hold` (zero: each goes at the next [`Holding::take_due`]).
    pub fn new(hold: Duration) -> Self {
        Holding {
            hold,
            held: HashMap::new(),
            unfinished: HashMap::new(),
        }
    }

    /// `items` more items of `destination` are queued at the node (told before any of their
    /// outcomes comes).
    pub fn leased(&mut self, destination: K, items: usize) {
        *self.unfinished.entry(destination).or_default() += items;
    }

    /// Takes in an outcome for `destination` at `now`.
    pub fn push(&mut self, destination: K, outcome: T, now: Instant) {
        if let Some(left) = self.unfinished.get_mut(&destination) {
            *left = left.saturating_sub(1);
            if *left == 0 {
                self.unfinished.remove(&destination);
            }
        }
        (self.held.entry(destination))
            .or_insert_with(|| Held {
                since: now,
                outcomes: Vec::new(),
            })
            .outcomes
            .push(outcome);
    }

    /// When the longest-waiting outcome is due, if any waits.
    pub fn deadline(&self) -> Option<Instant> {
        self.held.values().map(|h| h.since + self.hold).min()
    }

    /// The outcomes to send at `now`, per destination: those of destinations with no item left
    /// at the node or whose first outcome has waited the hold, or every one with `all` (before
    /// a work request, while one is open, at the end).
    pub fn take_due(&mut self, now: Instant, all: bool) -> Vec<(K, Vec<T>)> {
        let hold = self.hold;
        let unfinished = &self.unfinished;
        let due = |k: &K, h: &mut Held<T>| {
            all || !unfinished.contains_key(k) || now.duration_since(h.since) >= hold
        };
        (self.held.extract_if(due))
            .map(|(destination, held)| (destination, held.outcomes))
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
    fn a_destination_goes_in_one_message_when_its_last_item_is_done() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.leased(1, 2);
        holding.leased(2, 2);
        holding.push(1, 10, t0);
        holding.push(2, 20, t0);
        assert!(holding.take_due(t0, false).is_empty());
        // A second lease of destination 1 before its first is done: both go together.
        holding.leased(1, 1);
        holding.push(1, 11, t0);
        assert!(holding.take_due(t0, false).is_empty());
        holding.push(1, 12, t0);
        assert_eq!(holding.take_due(t0, false), vec![(1, vec![10, 11, 12])]);
        // The other destination waits on.
        assert_eq!(holding.deadline(), Some(t0 + HOLD));
    }

    #[test]
    fn outcomes_that_waited_the_hold_go_and_the_rest_go_when_the_items_are_done() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.leased(7, 3);
        holding.push(7, 1, t0);
        assert!(holding.take_due(t0 + HOLD / 2, false).is_empty());
        assert_eq!(holding.take_due(t0 + HOLD, false), vec![(7, vec![1])]);
        assert_eq!(holding.deadline(), None);
        // Two of the three are still to come: the first of them alone does not go.
        let t1 = t0 + 2 * HOLD;
        holding.push(7, 2, t1);
        assert!(holding.take_due(t1, false).is_empty());
        holding.push(7, 3, t1);
        assert_eq!(holding.take_due(t1, false), vec![(7, vec![2, 3])]);
        assert_eq!(holding.deadline(), None);
    }

    #[test]
    fn a_flush_sends_every_waiting_outcome() {
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.leased(1, 4);
        holding.leased(2, 4);
        holding.push(1, 10, t0);
        holding.push(2, 20, t0);
        holding.push(2, 21, t0);
        assert_eq!(
            sorted(holding.take_due(t0, true)),
            vec![(1, vec![10]), (2, vec![20, 21])]
        );
        assert!(holding.take_due(t0 + 10 * HOLD, true).is_empty());
        // What is still to come of destination 2 is counted on from what came.
        holding.push(2, 22, t0);
        assert!(holding.take_due(t0, false).is_empty());
        holding.push(2, 23, t0);
        assert_eq!(holding.take_due(t0, false), vec![(2, vec![22, 23])]);
    }

    #[test]
    fn outcomes_of_items_never_counted_go_at_once() {
        // Items given back before they were queued (a spec unusable here) are no one's wait.
        let t0 = Instant::now();
        let mut holding = Holding::new(HOLD);
        holding.push(3, 30, t0);
        assert_eq!(holding.take_due(t0, false), vec![(3, vec![30])]);
    }

    #[test]
    fn with_no_hold_every_outcome_goes_at_once() {
        let t0 = Instant::now();
        let mut holding = Holding::new(Duration::ZERO);
        holding.leased(1, 8);
        holding.push(1, 10, t0);
        assert_eq!(holding.take_due(t0, false), vec![(1, vec![10])]);
    }
}
