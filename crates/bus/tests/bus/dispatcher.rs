//! Dispatcher rules, driven in memory with events and a fake clock (no Zenoh).

use std::collections::HashSet;
use std::time::{Duration, Instant};

use dlga_bus::dispatcher::{Answer, Dispatcher, DispatcherConfig, Value};
use dlga_bus::wire::{
    self, spec_hash, Header, ItemKey, RefusalReason, ResultBatch, ResultItem, WorkBatch,
    WorkRequest,
};
use dlga_ga::evaluate::EvalRequest;

const RUN: &str = "t";
const SPEC: &str = "[problem]\nkind = \"test\"\n";

fn config() -> DispatcherConfig {
    DispatcherConfig {
        lease_timeout: Duration::from_secs(10),
        park_timeout: Duration::from_secs(1),
        max_items_per_lease: 1000,
        max_evaluators: 64,
        probation_takeover: Duration::from_secs(1),
        verify_fraction: 0.0,
        verify_seed: Some(1),
    }
}

fn dispatcher() -> Dispatcher<u32> {
    dispatcher_with(config())
}

fn dispatcher_with(config: DispatcherConfig) -> Dispatcher<u32> {
    Dispatcher::new(RUN, spec_hash(SPEC), 2, config)
}

fn batch(n: u32) -> Vec<EvalRequest> {
    (0..n)
        .map(|i| EvalRequest {
            island: i % 2,
            generation: 3,
            index: i,
            genes: vec![f64::from(i), 1.0],
        })
        .collect()
}

fn fitness(genes: &[f64]) -> f64 {
    genes[0] * 10.0 + genes[1]
}

fn request(evaluator: &str, max_items: u32) -> Vec<u8> {
    request_of(evaluator, max_items, 1000)
}

/// A work request of an evaluator that holds at most `capacity` items.
fn request_of(evaluator: &str, max_items: u32, capacity: u32) -> Vec<u8> {
    request_in_grains(evaluator, max_items, capacity, 1)
}

/// The same, of an evaluator whose threads evaluate `grain` items together.
fn request_in_grains(evaluator: &str, max_items: u32, capacity: u32, grain: u32) -> Vec<u8> {
    request_of_node(evaluator, max_items, capacity, grain, 1)
}

/// The same, of an evaluator of `threads` threads.
fn request_of_node(
    evaluator: &str,
    max_items: u32,
    capacity: u32,
    grain: u32,
    threads: u32,
) -> Vec<u8> {
    wire::encode(&WorkRequest {
        header: Header::new(RUN),
        evaluator: evaluator.into(),
        max_items,
        threads,
        capacity,
        host: format!("host-of-{evaluator}"),
        grain,
        results: Vec::new(),
    })
    .unwrap()
}

/// A result batch of `evaluator` under `ticket`'s MAC.
fn signed(evaluator: &str, ticket: u128, results: Vec<ResultItem>) -> Vec<u8> {
    let mut batch = ResultBatch {
        header: Header::new(RUN),
        spec_hash: spec_hash(SPEC),
        evaluator: evaluator.into(),
        results,
        declined: Vec::new(),
        mac: 0,
    };
    batch.mac = batch.expected_mac(ticket);
    wire::encode(&batch).unwrap()
}

/// The true results of `work`, as its holder sends them.
fn results_of(evaluator: &str, work: &WorkBatch) -> Vec<u8> {
    signed(evaluator, work.ticket, true_results(work))
}

fn true_results(work: &WorkBatch) -> Vec<ResultItem> {
    work.items
        .iter()
        .map(|i| ResultItem {
            key: i.key,
            fitness: fitness(&i.genes),
            extra: Vec::new(),
        })
        .collect()
}

fn work_of(answer: Answer) -> WorkBatch {
    match answer {
        Answer::Work(work) => work,
        Answer::Refused(r) => panic!("refused: {}", r.text),
    }
}

fn expected(n: u32) -> Vec<f64> {
    batch(n).iter().map(|r| fitness(&r.genes)).collect()
}

/// Asks for work and returns the one reply (panics in the test if parked).
fn take(d: &mut Dispatcher<u32>, token: u32, evaluator: &str, max: u32, now: Instant) -> WorkBatch {
    let mut replies = d.on_work_request(token, &request(evaluator, max), now);
    assert_eq!(replies.len(), 1, "request was parked");
    let (t, answer) = replies.pop().unwrap();
    assert_eq!(t, token);
    work_of(answer)
}

/// The non-empty work `request` gets now (nothing if it is parked).
fn granted(d: &mut Dispatcher<u32>, token: u32, request: &[u8], now: Instant) -> Vec<WorkBatch> {
    (d.on_work_request(token, request, now).into_iter())
        .map(|(_, answer)| work_of(answer))
        .filter(|work| !work.items.is_empty())
        .collect()
}

/// How many items `works` hold in all.
fn items_in(works: &[WorkBatch]) -> usize {
    works.iter().map(|w| w.items.len()).sum()
}

#[test]
fn one_evaluator_completes_a_batch_in_order() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    assert!(d.submit(&batch(10), t0).unwrap().is_empty());
    let mut token = 0;
    while !d.is_complete() {
        token += 1;
        let work = take(&mut d, token, "a", 4, t0);
        d.on_results(&results_of("a", &work), t0);
    }
    assert_eq!(d.take_results().unwrap(), expected(10));
    assert_eq!(d.counters().results, 10);
    assert_eq!(d.counters().duplicates, 0);
}

#[test]
fn the_results_a_work_request_carries_count_as_published_ones() {
    let t0 = Instant::now();
    let carrying = |evaluator: &str, results: Vec<Vec<u8>>| {
        wire::encode(&WorkRequest {
            header: Header::new(RUN),
            evaluator: evaluator.into(),
            max_items: 8,
            threads: 1,
            capacity: 8,
            host: String::new(),
            grain: 1,
            results,
        })
        .unwrap()
    };
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    d.submit(&batch(16), t0).unwrap();
    let first = granted(&mut d, 1, &carrying("a", Vec::new()), t0);
    assert_eq!(items_in(&first), 8, "its whole capacity");
    // Holding its whole capacity, it gets more only because the results it carries are taken
    // in first: the guided share of the 8 left.
    let second = granted(
        &mut d,
        2,
        &carrying("a", vec![results_of("a", &first[0])]),
        t0,
    );
    assert_eq!(items_in(&second), 4);
    assert_eq!(d.counters().results, 8);
    // Carried results are checked as published ones: under another MAC none is kept.
    let forged = signed("a", second[0].ticket ^ 1, true_results(&second[0]));
    let third = granted(&mut d, 3, &carrying("a", vec![forged]), t0);
    assert_eq!(d.counters().results, 8);
    let mut held = [second, third].concat();
    let mut token = 4;
    while !d.is_complete() {
        let results = held.iter().map(|work| results_of("a", work)).collect();
        held = granted(&mut d, token, &carrying("a", results), t0);
        token += 1;
        assert!(token < 100, "the batch never completed");
    }
    assert_eq!(d.take_results().unwrap(), expected(16));
}

#[test]
fn the_ga_has_work_only_when_its_batch_is_done_or_a_result_waits_for_verification() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    d.submit(&batch(10), t0).unwrap();
    let mut token = 0;
    while !d.is_complete() {
        assert!(!d.has_work_for_the_ga(), "woken before its batch is done");
        token += 1;
        let work = take(&mut d, token, "a", 4, t0);
        d.on_results(&results_of("a", &work), t0);
    }
    assert!(d.has_work_for_the_ga());
    d.take_results().unwrap();
    assert!(!d.has_work_for_the_ga(), "no batch, nothing to do");

    let mut d = dispatcher_with(DispatcherConfig {
        verify_fraction: 1.0,
        ..config()
    });
    d.on_evaluator_joined("a");
    d.submit(&batch(10), t0).unwrap();
    let work = take(&mut d, 1, "a", 4, t0);
    d.on_results(&results_of("a", &work), t0);
    assert!(!d.is_complete());
    assert!(
        d.has_work_for_the_ga(),
        "results to verify wait for the GA's thread"
    );
}

#[test]
fn shares_shrink_so_every_evaluator_gets_work() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    // Four evaluators wait for work (a fifth token never asks: it shrinks nobody's share).
    for e in ["a", "b", "c", "d", "idle"] {
        d.on_evaluator_joined(e);
    }
    for (token, (e, max)) in [("a", 1000), ("b", 1000), ("c", 3), ("d", 1000)]
        .into_iter()
        .enumerate()
    {
        assert!(d
            .on_work_request(token as u32, &request(e, max), t0)
            .is_empty());
    }
    let replies = d.submit(&batch(80), t0).unwrap();
    let sizes: Vec<usize> = replies
        .into_iter()
        .map(|(_, a)| work_of(a).items.len())
        .collect();
    // 80 queued, 4 active evaluators: a share is 80 / 8 = 10 even if 1000 are asked for; then
    // ceil(70 / 8) = 9; c asks for 3; ceil(58 / 8) = 8.
    assert_eq!(sizes, vec![10, 9, 3, 8]);
}

/// The sizes of the leases two evaluators of `grain` (holding 8 items each, asking for what they
/// have room for) get while they complete a batch of 67 items, answering each lease at once.
fn lease_sizes(grain: u32) -> Vec<usize> {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    d.on_evaluator_joined("b");
    assert!(d.submit(&batch(67), t0).unwrap().is_empty());
    let mut sizes = Vec::new();
    let mut token = 0;
    while !d.is_complete() {
        for e in ["a", "b"] {
            token += 1;
            let replies = d.on_work_request(token, &request_in_grains(e, 8, 8, grain), t0);
            for (_, answer) in replies {
                let work = work_of(answer);
                if !work.items.is_empty() {
                    sizes.push(work.items.len());
                    d.on_results(&results_of(e, &work), t0);
                }
            }
        }
    }
    assert_eq!(d.take_results().unwrap(), expected(67));
    sizes
}

#[test]
fn leases_come_in_whole_grains_while_the_queue_allows() {
    // Threads that step 4 designs together get whole groups of 4: only the 3 left over of 67
    // come in a smaller lease.
    let sizes = lease_sizes(4);
    let split: usize = sizes.iter().filter(|&&n| n % 4 != 0).sum();
    assert!(split <= 3, "{sizes:?}");
    assert!(sizes.iter().all(|&n| n <= 8), "{sizes:?}");
    // Without a grain the guided shares shrink one item at a time, to leases that are not
    // whole groups.
    let ungrained = lease_sizes(1);
    let split: usize = ungrained.iter().filter(|&&n| n % 4 != 0).sum();
    assert!(split > 3, "{ungrained:?}");
}

#[test]
fn the_last_items_of_a_batch_wait_for_whoever_runs_out_first() {
    // Two one-thread evaluators stepping designs in fours, each with room for 96 items: "slow"
    // takes a lease and then asks again and again without answering (its designs take long);
    // "fast" answers every lease at once. A node cannot hand on what it has queued, so what slow
    // holds when the queue runs dry is what fast waits for at the batch's end.
    let t0 = Instant::now();
    let mut d = dispatcher();
    let ask = |d: &mut Dispatcher<u32>, token: u32, e: &str| {
        granted(d, token, &request_in_grains(e, 96, 96, 4), t0)
    };
    d.on_evaluator_joined("slow");
    d.on_evaluator_joined("fast");
    assert!(ask(&mut d, 1, "slow").is_empty() && ask(&mut d, 2, "fast").is_empty());
    // Both wait when the batch comes: slow's guided share of the queue is 160 / (2 x 2) = 40.
    let served = d.submit(&batch(160), t0).unwrap();
    let mut slow_held = Vec::new();
    for (token, answer) in served {
        let work = work_of(answer);
        if token == 1 {
            slow_held.push(work);
        } else {
            d.on_results(&results_of("fast", &work), t0);
        }
    }
    assert_eq!(d.leased_to("slow"), 40);
    let mut token = 2;
    let mut most_slow_held = 40;
    // Until fast finds nothing left to do.
    loop {
        token += 1;
        let done = ask(&mut d, token, "fast");
        if done.is_empty() {
            break;
        }
        for work in done {
            d.on_results(&results_of("fast", &work), t0);
        }
        token += 1;
        slow_held.extend(ask(&mut d, token, "slow"));
        most_slow_held = most_slow_held.max(d.leased_to("slow"));
    }
    // Slow may hold half its share of the unfinished items (a quarter of them, with two
    // evaluators) or two grains, whichever is more: it got nothing beyond its first lease, and
    // fast did the other 120. With its whole share, slow would have taken 12 more of them.
    assert_eq!(most_slow_held, 40);
    assert_eq!(d.remaining(), 40);
    for work in slow_held {
        d.on_results(&results_of("slow", &work), t0);
    }
    assert_eq!(d.take_results().unwrap(), expected(160));
}

#[test]
fn a_node_keeps_a_grain_queued_for_each_thread_at_the_end_of_a_batch() {
    // A node of two threads stepping designs in fours, beside another evaluator, at the end of a
    // batch of 32: a quarter of the unfinished items is 8, but it may hold two grains a thread,
    // so that each thread has its next grain at hand when it finishes one.
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("node");
    d.on_evaluator_joined("other");
    let node = |max: u32| request_of_node("node", max, 32, 4, 2);
    assert!(d
        .on_work_request(1, &request_in_grains("other", 96, 96, 4), t0)
        .is_empty());
    assert!(d.on_work_request(2, &node(32), t0).is_empty());
    // Both wait when the batch comes: each gets its guided share, 32 / 4 = 8 and 24 / 4 = 6
    // rounded up to whole grains.
    let served: Vec<(u32, usize)> = (d.submit(&batch(32), t0).unwrap().into_iter())
        .map(|(token, a)| (token, work_of(a).items.len()))
        .collect();
    assert_eq!(served, vec![(1, 8), (2, 8)]);
    let mut ask = |token: u32| items_in(&granted(&mut d, token, &node(32), t0));
    // Then a grain at a time, to 16; the last 8 wait for whoever runs out first.
    assert_eq!(ask(3), 4);
    assert_eq!(ask(4), 4);
    assert_eq!(ask(5), 0);
    assert_eq!(d.leased_to("node"), 16);
}

#[test]
fn an_evaluator_alone_may_hold_its_whole_share() {
    // With nobody else to run out, a node's threads share its queue: it may hold all it has room
    // for.
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("node");
    assert!(d.submit(&batch(32), t0).unwrap().is_empty());
    let mut held = 0;
    for token in 1..=4 {
        held += items_in(&granted(
            &mut d,
            token,
            &request_of_node("node", 32, 32, 4, 2),
            t0,
        ));
    }
    assert_eq!(held, 32);
    assert_eq!(d.leased_to("node"), 32);
}

#[test]
fn expired_lease_is_reissued_and_late_duplicate_dropped() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("slow");
    d.on_evaluator_joined("fast");
    d.submit(&batch(4), t0).unwrap();
    let held = take(&mut d, 1, "slow", 100, t0);
    assert_eq!(held.items.len(), 2);
    // Before the deadline nothing moves; after it the items are queued again.
    assert!(d.on_tick(t0 + Duration::from_secs(9)).is_empty());
    d.on_tick(t0 + Duration::from_secs(11));
    assert_eq!(d.counters().reissued_expired, 2);
    let t1 = t0 + Duration::from_secs(12);
    let mut token = 1;
    while !d.is_complete() {
        token += 1;
        let work = take(&mut d, token, "fast", 100, t1);
        d.on_results(&results_of("fast", &work), t1);
    }
    // The slow evaluator's answer arrives late: dropped, counted, results unchanged.
    d.on_results(&results_of("slow", &held), t1);
    assert_eq!(d.counters().duplicates, 2);
    assert_eq!(d.take_results().unwrap(), expected(4));
    // After the batch closed, its keys are stale.
    d.on_results(&results_of("slow", &held), t1);
    assert_eq!(d.counters().stale, 2);
}

#[test]
fn results_renew_the_holders_other_leases() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    d.submit(&batch(4), t0).unwrap();
    let mut work = take(&mut d, 1, "a", 2, t0);
    assert_eq!(work.items.len(), 2);
    work.items.truncate(1);
    // One result at t=8 s renews the other lease to t=18 s.
    d.on_results(&results_of("a", &work), t0 + Duration::from_secs(8));
    d.on_tick(t0 + Duration::from_secs(15));
    assert_eq!(d.counters().reissued_expired, 0);
    d.on_tick(t0 + Duration::from_secs(19));
    assert_eq!(d.counters().reissued_expired, 1);
}

#[test]
fn lost_evaluator_work_is_reissued_at_once() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    d.on_evaluator_joined("b");
    // Both wait when the batch comes: 8 items, two active evaluators, two items each.
    assert!(d.on_work_request(1, &request("a", 100), t0).is_empty());
    assert!(d.on_work_request(2, &request("b", 100), t0).is_empty());
    let mut first = d.submit(&batch(8), t0).unwrap();
    assert_eq!(first.len(), 2);
    let lost = work_of(first.remove(0).1);
    assert_eq!(lost.items.len(), 2);
    d.on_results(&results_of("b", &work_of(first.remove(0).1)), t0);
    // b asks while a still holds its items.
    let mut token = 2;
    let parked = loop {
        token += 1;
        let mut replies = d.on_work_request(token, &request("b", 100), t0);
        match replies.pop() {
            Some((_, work)) => {
                d.on_results(&results_of("b", &work_of(work)), t0);
            }
            None => break token,
        }
    };
    assert!(!d.is_complete());
    // a's token vanishes: its items go straight to b's parked request.
    let replies = d.on_evaluator_lost("a", t0);
    assert_eq!(d.counters().reissued_lost, 2);
    assert_eq!(replies.len(), 1);
    assert_eq!(replies[0].0, parked);
    let work = work_of(replies[0].1.clone());
    d.on_results(&results_of("b", &work), t0);
    while !d.is_complete() {
        token += 1;
        let work = take(&mut d, token, "b", 100, t0);
        d.on_results(&results_of("b", &work), t0);
    }
    assert_eq!(d.take_results().unwrap(), expected(8));
}

#[test]
fn parked_request_is_served_by_a_new_batch_or_answered_empty() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    assert!(d.on_work_request(1, &request("a", 5), t0).is_empty());
    let replies = d.submit(&batch(3), t0).unwrap();
    assert_eq!(replies.len(), 1);
    assert_eq!(replies[0].0, 1);
    // A request with nothing to do gets an empty reply after the park timeout.
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    assert!(d.on_work_request(7, &request("a", 5), t0).is_empty());
    assert!(d.on_tick(t0 + Duration::from_millis(500)).is_empty());
    let replies = d.on_tick(t0 + Duration::from_millis(1001));
    assert_eq!(replies.len(), 1);
    assert!(work_of(replies[0].1.clone()).items.is_empty());
    assert_eq!(d.counters().empty_replies, 1);
}

#[test]
fn bad_messages_are_refused_and_counted() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.submit(&batch(2), t0).unwrap();
    d.on_evaluator_joined("a");
    let mut good = take(&mut d, 1, "a", 100, t0);
    good.items.extend(take(&mut d, 2, "a", 100, t0).items);
    let mut rejected = 0;

    // Malformed bytes, empty bytes, oversized, wrong version, wrong run: requests and results.
    let mut wrong_version = request("a", 1);
    wrong_version[0] = 9;
    let wrong_run = wire::encode(&WorkRequest {
        header: Header::new("other"),
        evaluator: "a".into(),
        max_items: 1,
        threads: 1,
        capacity: 1,
        host: String::new(),
        grain: 1,
        results: Vec::new(),
    })
    .unwrap();
    let oversized = vec![0u8; wire::MAX_MESSAGE_BYTES + 1];
    for bad in [
        vec![],
        vec![0xff; 7],
        wrong_version.clone(),
        wrong_run,
        oversized.clone(),
    ] {
        assert!(d.on_work_request(99, &bad, t0).is_empty());
        rejected += 1;
        d.on_results(&bad, t0);
        rejected += 1;
    }
    let mut wrong_spec: ResultBatch = wire::decode(&results_of("a", &good)).unwrap();
    wrong_spec.spec_hash ^= 1;
    d.on_results(&wire::encode(&wrong_spec).unwrap(), t0);
    rejected += 1;
    let mut other_run: ResultBatch = wire::decode(&results_of("a", &good)).unwrap();
    other_run.header.run_id = "other".into();
    d.on_results(&wire::encode(&other_run).unwrap(), t0);
    rejected += 1;
    assert_eq!(d.counters().rejected, rejected);
    assert_eq!(d.remaining(), 2, "no bad message may complete an item");

    // Random bytes: never a panic, never a result.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for len in 0..2000usize {
        let bytes: Vec<u8> = (0..len % 97)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x as u8
            })
            .collect();
        d.on_results(&bytes, t0);
        let _ = d.on_work_request(100, &bytes, t0);
    }
    assert_eq!(d.remaining(), 2);

    // A result for a key not in the batch is stale, not a completion.
    let stray = ResultBatch {
        header: Header::new(RUN),
        spec_hash: spec_hash(SPEC),
        evaluator: "a".into(),
        results: vec![ResultItem {
            key: ItemKey {
                island: 77,
                generation: 0,
                index: 0,
            },
            fitness: 0.0,
            extra: Vec::new(),
        }],
        declined: Vec::new(),
        mac: 0,
    };
    d.on_results(&wire::encode(&stray).unwrap(), t0);
    assert_eq!(d.counters().stale, 1);

    // NaN fitness is a valid (failed) answer and goes to the GA.
    let mut nan: ResultBatch = wire::decode(&results_of("a", &good)).unwrap();
    nan.results[0].fitness = f64::NAN;
    nan.mac = nan.expected_mac(good.ticket);
    d.on_results(&wire::encode(&nan).unwrap(), t0);
    assert_eq!(d.counters().failed_fitness, 1);
    let out = d.take_results().unwrap();
    assert!(out[0].is_nan());
    assert_eq!(out[1], expected(2)[1]);
}

#[test]
fn wrong_dimension_genome_is_never_dispatched() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("a");
    let mut b = batch(3);
    b[1].genes.push(0.0);
    d.submit(&b, t0).unwrap();
    assert_eq!(d.counters().rejected_dimension, 1);
    let mut work = take(&mut d, 1, "a", 100, t0);
    work.items.extend(take(&mut d, 2, "a", 100, t0).items);
    assert_eq!(work.items.len(), 2);
    assert!(work.items.iter().all(|i| i.genes.len() == 2));
    d.on_results(&results_of("a", &work), t0);
    let out = d.take_results().unwrap();
    assert!(out[1].is_nan());
    assert_eq!(out[0], fitness(&b[0].genes));
}

#[test]
fn second_submit_while_open_is_refused() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.submit(&batch(1), t0).unwrap();
    assert!(d.submit(&batch(1), t0).is_err());
}

#[test]
fn results_for_islands_another_process_hosts_are_dropped_and_counted() {
    // This process hosts island 0; island 1 belongs to another coordinator of the run.
    let t0 = Instant::now();
    let mut d = dispatcher().hosting(Some(vec![0]));
    d.on_evaluator_joined("e");
    let requests: Vec<EvalRequest> = batch(4).into_iter().filter(|r| r.island == 0).collect();
    let _ = d.submit(&requests, t0).unwrap();
    let mut work = take(&mut d, 1, "e", 100, t0);
    work.items.extend(take(&mut d, 2, "e", 100, t0).items);
    assert_eq!(work.items.len(), 2);
    let result = |island: u32, index: u32| ResultItem {
        key: ItemKey {
            island,
            generation: 3,
            index,
        },
        fitness: 1.0,
        extra: Vec::new(),
    };
    let batch_of = |run: &str, hash: u64, results: Vec<ResultItem>| {
        let mut b = ResultBatch {
            header: Header::new(run),
            spec_hash: hash,
            evaluator: "e".into(),
            results,
            declined: Vec::new(),
            mac: 0,
        };
        b.mac = b.expected_mac(work.ticket);
        wire::encode(&b).unwrap()
    };
    let hash = spec_hash(SPEC);
    // A mixed batch: the hosted item counts, the two foreign ones are dropped and counted.
    d.on_results(
        &batch_of(RUN, hash, vec![result(0, 0), result(1, 1), result(1, 3)]),
        t0,
    );
    assert_eq!((d.counters().results, d.counters().foreign), (1, 2));
    // A batch of foreign items only.
    d.on_results(&batch_of(RUN, hash, vec![result(1, 5)]), t0);
    assert_eq!((d.counters().results, d.counters().foreign), (1, 3));
    // A hosted key not in the batch is still stale, not foreign.
    d.on_results(&batch_of(RUN, hash, vec![result(0, 9)]), t0);
    assert_eq!((d.counters().stale, d.counters().foreign), (1, 3));
    // Another run or spec, or garbage: refused, whatever islands it names.
    for bytes in [
        batch_of("q", hash, vec![result(1, 1)]),
        batch_of(RUN, hash + 1, vec![result(1, 1)]),
        vec![1, 2, 3],
    ] {
        d.on_results(&bytes, t0);
    }
    assert_eq!((d.counters().rejected, d.counters().foreign), (3, 3));
    d.on_results(&batch_of(RUN, hash, vec![result(0, 2)]), t0);
    assert_eq!(d.take_results(), Some(vec![1.0, 1.0]));
}

/// Completes the open batch with `evaluator`'s true results.
fn finish(d: &mut Dispatcher<u32>, evaluator: &str, now: Instant) {
    let mut token = 1000;
    while !d.is_complete() {
        token += 1;
        let work = take(d, token, evaluator, 1000, now);
        d.on_results(&results_of(evaluator, &work), now);
    }
}

#[test]
fn results_are_kept_only_from_the_holder() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("honest");
    d.on_evaluator_joined("forger");
    d.submit(&batch(8), t0).unwrap();
    let held = take(&mut d, 1, "honest", 2, t0);
    assert_eq!(held.items.len(), 2);
    let forged = |keys: &[ItemKey]| -> Vec<ResultItem> {
        keys.iter()
            .map(|&key| ResultItem {
                key,
                fitness: -1e6,
                extra: Vec::new(),
            })
            .collect()
    };
    let all: Vec<ItemKey> = batch(8).iter().map(ItemKey::of).collect();
    let held_keys: Vec<ItemKey> = held.items.iter().map(|i| i.key).collect();
    // Never leased: refused as such, whoever claims them and under whatever MAC.
    let unleased: Vec<ItemKey> = all
        .iter()
        .filter(|k| !held_keys.contains(k))
        .copied()
        .collect();
    d.on_results(&signed("not-the-holder", 0, forged(&unleased)), t0);
    d.on_results(&signed("honest", held.ticket, forged(&unleased)), t0);
    assert_eq!(d.counters().not_leased, 12);
    // Leased to honest: another evaluator, even with its own ticket, is not the holder; nor is
    // a batch under honest's id without honest's ticket.
    let forger = take(&mut d, 2, "forger", 1, t0);
    d.on_results(&signed("forger", forger.ticket, forged(&held_keys)), t0);
    d.on_results(&signed("honest", forger.ticket, forged(&held_keys)), t0);
    d.on_results(&signed("honest", 0, forged(&held_keys)), t0);
    assert_eq!(d.counters().not_holder, 6);
    assert_eq!(d.counters().results, 0);
    // Forged results renew no lease: honest's two items expire on time.
    d.on_tick(t0 + Duration::from_secs(10));
    assert_eq!(d.counters().reissued_expired, 3);
    // The expired holder may still answer (first result wins); the rest is done honestly.
    d.on_results(&results_of("honest", &held), t0 + Duration::from_secs(10));
    assert_eq!(d.counters().results, 2);
    d.on_results(&results_of("forger", &forger), t0 + Duration::from_secs(10));
    finish(&mut d, "honest", t0 + Duration::from_secs(10));
    assert_eq!(d.take_results().unwrap(), expected(8));
    assert_eq!(d.counters().duplicates, 0);
}

#[test]
fn requests_without_a_token_get_no_lease_and_leave_nothing_behind() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("honest");
    d.submit(&batch(40), t0).unwrap();
    // 10,000 made-up ids: each refused, not permanently, and nothing is kept of any.
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    for token in 0..10_000u32 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let replies = d.on_work_request(token, &request(&format!("{x:016x}-0"), 4096), t0);
        match &replies[..] {
            [(t, Answer::Refused(r))] => {
                assert_eq!(*t, token);
                assert_eq!(r.reason, RefusalReason::NoToken);
                assert!(!r.reason.is_permanent());
            }
            other => panic!("not a refusal: {other:?}"),
        }
    }
    assert_eq!(d.counters().no_token, 10_000);
    assert_eq!((d.counters().requests, d.counters().leased), (0, 0));
    assert_eq!(d.live_evaluators(), 1);
    // 500 tokens that never ask shrink nobody's share: honest alone gets half the queue.
    for i in 0..500 {
        d.on_evaluator_joined(&format!("phantom-{i}"));
    }
    assert_eq!(take(&mut d, 1, "honest", 1000, t0).items.len(), 20);
    // The table is bounded: tokens beyond it are counted and ignored.
    let mut small = dispatcher_with(DispatcherConfig {
        max_evaluators: 3,
        ..config()
    });
    for i in 0..10 {
        small.on_evaluator_joined(&format!("e{i}"));
    }
    assert_eq!(
        (small.live_evaluators(), small.counters().table_full),
        (3, 7)
    );
}

#[test]
fn ten_thousand_tokenless_ids_leave_every_table_as_it_was_and_tokens_stop_at_the_bound() {
    let t0 = Instant::now();
    let mut d = dispatcher_with(DispatcherConfig {
        max_evaluators: 4096,
        ..config()
    });
    d.on_evaluator_joined("honest");
    d.submit(&batch(40), t0).unwrap();
    // The honest evaluator holds a lease: the tables hold a batch, a queue and a holder.
    let first = take(&mut d, 1, "honest", 4, t0);
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let mut made_up = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        format!("{x:016x}-0")
    };
    let before = d.sizes();
    assert!(before.entries == 40 && before.queue > 0, "{before:?}");
    // 10,000 requests under made-up ids over 0.9 s of the fake clock (within the park timeout,
    // so that nothing of the honest evaluator's changes meanwhile), the clock ticking each 100.
    for token in 0..10_000u32 {
        let now = t0 + Duration::from_micros(90 * u64::from(token));
        let replies = d.on_work_request(100 + token, &request(&made_up(), u32::MAX), now);
        assert!(
            matches!(&replies[..], [(t, Answer::Refused(r))] if *t == 100 + token && r.reason == RefusalReason::NoToken),
            "{replies:?}"
        );
        if token.is_multiple_of(100) {
            assert!(d.on_tick(now).is_empty());
        }
    }
    assert_eq!(d.sizes(), before, "nothing of 10,000 made-up ids is kept");
    assert_eq!(d.counters().no_token, 10_000);

    // 10,000 tokens under made-up ids: the table stops at its bound, the rest are counted...
    let phantoms: Vec<String> = (0..10_000).map(|_| made_up()).collect();
    for id in &phantoms {
        d.on_evaluator_joined(id);
    }
    assert_eq!(d.sizes().evaluators, 4096);
    assert_eq!(d.counters().table_full, 10_000 - 4095);
    // ...none of them is served, as none asks, and the honest share is whole...
    let second = take(&mut d, 2, "honest", 4, t0);
    assert_eq!(second.items.len(), 4);
    // ...and when they go, every table is as it was.
    for id in &phantoms {
        assert!(d.on_evaluator_lost(id, t0).is_empty());
    }
    let after = d.sizes();
    assert_eq!(
        (
            after.evaluators,
            after.untrusted,
            after.parked,
            after.checks
        ),
        (1, 0, 0, 0),
        "{after:?}"
    );
    d.on_results(&results_of("honest", &first), t0);
    d.on_results(&results_of("honest", &second), t0);
    finish(&mut d, "honest", t0);
    assert_eq!(d.take_results().unwrap(), expected(40));
    assert_eq!(d.sizes().entries, 0);
}

#[test]
fn an_evaluator_whose_session_is_gone_is_lost_despite_a_token_under_its_id() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    // Ids begin with the session's Zenoh id; "aa" was killed, and another session still
    // declares a token under its id, so no token vanishes.
    d.on_evaluator_joined("aa-0");
    d.on_evaluator_joined("bb-3");
    d.submit(&batch(8), t0).unwrap();
    assert_eq!(take(&mut d, 1, "aa-0", 2, t0).items.len(), 2);
    assert!(d.on_work_request(2, &request("bb-3", 100), t0).len() == 1);
    let alive: HashSet<String> = ["bb".to_string()].into();
    d.on_sessions(&alive, t0);
    assert_eq!(d.counters().reissued_lost, 2);
    assert_eq!(d.evaluator_ids(), vec!["bb-3".to_string()]);
    // Its id now has no token as far as the coordinator knows: refused.
    let replies = d.on_work_request(3, &request("aa-0", 100), t0);
    assert!(
        matches!(&replies[..], [(_, Answer::Refused(r))] if r.reason == RefusalReason::NoToken)
    );
}

#[test]
fn a_hog_holds_little_stands_once_in_line_and_its_leases_go_to_others() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("hog");
    d.on_evaluator_joined("honest");
    // The honest evaluator holds at most 4 (it declared 2 threads x prefetch 2).
    assert!(d
        .on_work_request(1, &request_of("honest", 4, 4), t0)
        .is_empty());
    let first = d.submit(&batch(40), t0).unwrap();
    assert_eq!(work_of(first[0].1.clone()).items.len(), 4);
    let mut honest = work_of(first[0].1.clone());
    // It asks for all it can (capacity 2^32 - 1), hundreds of times: it gets its share of the
    // unfinished items (two active evaluators: 20, less what it holds), then nothing.
    let mut hog = 0;
    let mut replies = Vec::new();
    for token in 100..400 {
        replies.extend(d.on_work_request(token, &request_of("hog", u32::MAX, u32::MAX), t0));
    }
    for (_, answer) in replies.drain(..) {
        hog += work_of(answer).items.len();
    }
    assert!(hog <= 20, "the hog holds {hog}");
    assert_eq!(d.leased_to("hog"), hog);
    // Its requests beyond the first parked one are answered empty at once: it stands once in line.
    assert!(d.counters().empty_replies >= 290, "{:?}", d.counters());
    // The honest evaluator works on; it never holds more than it declared.
    let mut token = 1;
    let mut now = t0;
    while !d.is_complete() {
        d.on_results(&results_of("honest", &honest), now);
        token += 1;
        now += Duration::from_millis(100);
        d.on_tick(now);
        let replies = d.on_work_request(token, &request_of("honest", 4, 4), now);
        let mut got: Vec<_> = replies
            .into_iter()
            .filter(|(t, _)| *t == token)
            .map(|(_, a)| work_of(a))
            .collect();
        honest = match got.pop() {
            Some(work) => work,
            None => {
                // Parked: served by a later tick (the hog's leases, taken over).
                now += Duration::from_millis(500);
                let served = d.on_tick(now);
                match served.into_iter().find(|(t, _)| *t == token) {
                    Some((_, a)) => work_of(a),
                    None => continue,
                }
            }
        };
        assert!(honest.items.len() <= 4);
        assert!(d.leased_to("honest") <= 4);
    }
    assert!(
        now < t0 + Duration::from_secs(10),
        "waited for a lease to expire"
    );
    assert_eq!(d.counters().taken_over as usize, hog);
    assert_eq!(d.counters().reissued_expired, 0);
    assert_eq!(d.take_results().unwrap(), expected(40));
}

#[test]
fn an_expired_lease_goes_to_another_evaluator_when_one_is_waiting() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("slow");
    d.on_evaluator_joined("other");
    d.submit(&batch(2), t0).unwrap();
    // slow proves itself with one result, then sits on the other item.
    let one = take(&mut d, 1, "slow", 1, t0);
    d.on_results(&results_of("slow", &one), t0);
    assert_eq!(take(&mut d, 2, "slow", 1, t0).items.len(), 1);
    assert!(d.on_work_request(3, &request("other", 5), t0).is_empty());
    // slow asks again (parked), then its lease expires: the item goes to other.
    assert!(d.on_work_request(4, &request("slow", 5), t0).is_empty());
    let t1 = t0 + Duration::from_secs(11);
    let replies = d.on_tick(t1);
    let served: Vec<u32> = replies
        .iter()
        .filter(|(_, a)| matches!(a, Answer::Work(w) if !w.items.is_empty()))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(served, vec![3]);
}

#[test]
fn items_given_back_are_reissued_at_once_and_their_giver_gets_no_more() {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("broken");
    d.on_evaluator_joined("good");
    d.submit(&batch(6), t0).unwrap();
    let work = take(&mut d, 1, "broken", 2, t0);
    let mut back = ResultBatch {
        header: Header::new(RUN),
        spec_hash: spec_hash(SPEC),
        evaluator: "broken".into(),
        results: Vec::new(),
        declined: work.items.iter().map(|i| i.key).collect(),
        mac: 0,
    };
    // Without the holder's MAC nothing is given back.
    d.on_results(&wire::encode(&back).unwrap(), t0);
    assert_eq!((d.counters().declined, d.counters().not_holder), (0, 2));
    back.mac = back.expected_mac(work.ticket);
    d.on_results(&wire::encode(&back).unwrap(), t0);
    assert_eq!(d.counters().declined, 2);
    assert_eq!(d.leased_to("broken"), 0);
    // broken keeps asking and is parked, never leased; good does everything.
    assert!(d.on_work_request(2, &request("broken", 10), t0).is_empty());
    finish(&mut d, "good", t0);
    assert_eq!(d.take_results().unwrap(), expected(6));
    assert_eq!(d.counters().reissued_expired, 0);
}

#[test]
fn a_wrong_fitness_catches_its_evaluator_and_its_results_are_computed_again() {
    let t0 = Instant::now();
    let mut d = dispatcher_with(DispatcherConfig {
        verify_fraction: 0.5,
        ..config()
    });
    d.on_evaluator_joined("liar");
    d.on_evaluator_joined("honest");
    d.submit(&batch(40), t0).unwrap();
    // The liar answers every item it gets, all wrong by one bit.
    let mut token = 0;
    let mut lied = 0;
    while d.leased_to("liar") == 0 && lied < 20 {
        token += 1;
        let work = take(&mut d, token, "liar", 10, t0);
        let results = work
            .items
            .iter()
            .map(|i| ResultItem {
                key: i.key,
                fitness: f64::from_bits(fitness(&i.genes).to_bits() ^ 1),
                extra: Vec::new(),
            })
            .collect();
        d.on_results(&signed("liar", work.ticket, results), t0);
        lied += work.items.len();
    }
    assert!(lied > 0 && d.counters().results == lied as u64);
    // The coordinator evaluates what was sampled; the first check catches the liar.
    let (key, genes) = d.next_check().expect("a result to verify");
    d.on_checked(key, Value::single(fitness(&genes)), t0);
    assert_eq!(d.counters().verify_mismatches, 1);
    let caught = d.take_caught();
    assert_eq!(caught.len(), 1);
    assert_eq!(
        (caught[0].evaluator.as_str(), caught[0].host.as_str()),
        ("liar", "host-of-liar")
    );
    assert_eq!(d.untrusted(), caught);
    // Everything it gave is to be computed again; it is refused from now on, for good.
    assert_eq!(d.counters().results, 0);
    assert_eq!(d.remaining(), 39);
    let replies = d.on_work_request(99, &request("liar", 10), t0);
    assert!(
        matches!(&replies[..], [(_, Answer::Refused(r))] if r.reason == RefusalReason::Untrusted && r.reason.is_permanent())
    );
    let late = ResultItem {
        key: ItemKey::of(&batch(40)[0]),
        fitness: 0.0,
        extra: Vec::new(),
    };
    d.on_results(&signed("liar", 0, vec![late]), t0);
    assert_eq!(d.counters().untrusted, 2, "its request and its late result");
    // The honest evaluator does the rest; its sampled results agree and become final.
    while !d.is_complete() {
        token += 1;
        let work = d
            .on_work_request(token, &request("honest", 1000), t0)
            .pop()
            .map(|(_, answer)| work_of(answer))
            .filter(|work| !work.items.is_empty());
        match work {
            Some(work) => {
                d.on_results(&results_of("honest", &work), t0);
            }
            None => {
                let (key, genes) = d.next_check().expect("results waiting for verification");
                d.on_checked(key, Value::single(fitness(&genes)), t0);
            }
        }
    }
    assert!(d.counters().verified > 0);
    assert_eq!(d.take_results().unwrap(), expected(40));
}

/// "slow" leases 2 items of a batch of 8 and stays silent; "quick" does the queue, then takes
/// over slow's leases (on probation, held over a second) and completes the batch. Returns the
/// dispatcher, slow's work and the time then.
fn slow_start_taken_over() -> (Dispatcher<u32>, WorkBatch, Instant) {
    let t0 = Instant::now();
    let mut d = dispatcher();
    d.on_evaluator_joined("slow");
    d.on_evaluator_joined("quick");
    d.submit(&batch(8), t0).unwrap();
    let slow = take(&mut d, 1, "slow", 2, t0);
    let t1 = t0 + Duration::from_secs(2);
    let mut token = 1;
    while !d.is_complete() {
        token += 1;
        let work = take(&mut d, token, "quick", 100, t1);
        d.on_results(&results_of("quick", &work), t1);
    }
    assert_eq!(d.counters().taken_over, 2);
    (d, slow, t1)
}

#[test]
fn a_slow_start_whose_leases_were_taken_over_is_served_again_once_it_answers() {
    let (mut d, slow, t1) = slow_start_taken_over();
    // slow's late answers agree with the kept ones: not kept, but they end its probation.
    d.on_results(&results_of("slow", &slow), t1);
    assert_eq!(d.counters().duplicates, 2);
    assert_eq!(d.take_results().unwrap(), expected(8));
    d.submit(&batch(8), t1).unwrap();
    assert!(!take(&mut d, 99, "slow", 2, t1).items.is_empty());
}

#[test]
fn a_slow_start_whose_batch_closed_before_its_late_answers_is_served_again() {
    let (mut d, slow, t1) = slow_start_taken_over();
    // The batch is closed before slow's answers come: they cannot be compared any more, but
    // under its MAC they show it computes, so it is not shut out for the rest of the run.
    assert_eq!(d.take_results().unwrap(), expected(8));
    d.on_results(&results_of("slow", &slow), t1);
    assert_eq!(d.counters().stale, 2);
    d.submit(&batch(8), t1).unwrap();
    assert!(!take(&mut d, 99, "slow", 2, t1).items.is_empty());
}

/// The values of a problem of several objectives (the further objectives and the violation of a
/// result) reach the GA with the fitness, and verification compares every one of their bits.
#[test]
fn every_value_of_a_multi_objective_result_is_kept_and_verified() {
    let extra = |f: f64| vec![2.0 * f, 0.0];
    // Every result verified; `differ` of them computed by the coordinator with the violation
    // -0.0 instead of 0.0, the same number but other bits.
    let run = |differ: usize| {
        let t0 = Instant::now();
        let mut d = dispatcher_with(DispatcherConfig {
            verify_fraction: 1.0,
            ..config()
        });
        d.on_evaluator_joined("e");
        let requests = batch(4);
        d.submit(&requests, t0).unwrap();
        for token in 1.. {
            if d.counters().results == 4 {
                break;
            }
            let work = take(&mut d, token, "e", 10, t0);
            let results = work
                .items
                .iter()
                .map(|i| ResultItem {
                    key: i.key,
                    fitness: fitness(&i.genes),
                    extra: extra(fitness(&i.genes)),
                })
                .collect();
            d.on_results(&signed("e", work.ticket, results), t0);
            assert!(token < 10, "{:?}", d.counters());
        }
        for n in 0..4 {
            let Some((key, genes)) = d.next_check() else {
                break;
            };
            let f = fitness(&genes);
            let mut mine = extra(f);
            if n < differ {
                mine[1] = -0.0;
            }
            let value = Value {
                fitness: f,
                extra: mine,
            };
            d.on_checked(key, value, t0);
        }
        (d, requests)
    };
    let (mut d, requests) = run(0);
    assert_eq!(d.counters().verified, 4);
    let results = d.take_results_with_sources().expect("complete");
    for (r, v) in requests.iter().zip(&results.values) {
        let f = fitness(&r.genes);
        assert_eq!(v.fitness.to_bits(), f.to_bits());
        assert_eq!(v.extra.len(), 2);
        assert_eq!(v.extra[0].to_bits(), (2.0 * f).to_bits());
    }
    assert!(results.by.iter().all(|b| b.as_deref() == Some("e")));
    // The violation's bits alone catch the evaluator.
    let (mut d, _) = run(1);
    assert_eq!(d.counters().verify_mismatches, 1);
    assert_eq!(d.take_caught().len(), 1);
}
