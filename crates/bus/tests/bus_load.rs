//! Load: 32 evaluator sessions (each its own Zenoh session and TCP connection on loopback, all
//! in this process) against one coordinator, with a trivial objective, for 60 s of back-to-back
//! batches (`DLGA_LOAD_SECONDS` changes the length). Every batch must come back complete and
//! equal to direct evaluation, every item with exactly one fitness, and the process's memory
//! must stay flat: resident memory at the end within a fixed margin of what it was after the
//! first third of the run (Zenoh's link buffers and our tables reach their working size in
//! the first few seconds).
//!
//! The measurement runs in a child process with one malloc arena: glibc's per-thread arenas
//! (the process has some 80 threads) otherwise grow by fragmentation for minutes, which would
//! hide a slow leak or fake one.

mod bus_common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bus_common::*;
use dlga_bus::{CoordinatorOptions, EvaluatorNode, EvaluatorOptions, ZenohEvaluator};
use dlga_ga::evaluate::BatchEvaluator;

const SESSIONS: usize = 32;
const BATCH: u32 = 2_000;
const T: Duration = Duration::from_secs(120);
/// Resident memory may grow this much over the last two thirds of the run: less than a leak of
/// five bytes per item would cost over the 1.5 million or more items of a minute, several
/// times the allocator's noise.
const RSS_MARGIN_KIB: u64 = 8 * 1024;
const CHILD: &str = "DLGA_LOAD_CHILD";

/// A field of /proc/self/status in KiB (VmRSS: now; VmHWM: the peak so far).
fn status_kib(field: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("read /proc/self/status");
    status
        .lines()
        .find_map(|l| {
            l.strip_prefix(field)?
                .trim()
                .strip_suffix("kB")?
                .trim()
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no {field} in /proc/self/status"))
}

#[test]
#[ignore = "system test (60 s load): .ci/run runs it with --ignored"]
fn thirty_two_sessions_for_a_minute_lose_nothing_and_memory_stays_flat() {
    if std::env::var_os(CHILD).is_some() {
        return tokio::runtime::Runtime::new().unwrap().block_on(load());
    }
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "thirty_two_sessions_for_a_minute_lose_nothing_and_memory_stays_flat",
            "--exact",
            "--nocapture",
        ])
        .env(CHILD, "1")
        .env("MALLOC_ARENA_MAX", "1")
        .status()
        .expect("run the load test in a child process");
    assert!(
        status.success(),
        "the load test failed in its child process"
    );
}

async fn load() {
    let seconds: u64 = std::env::var("DLGA_LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, CoordinatorOptions::new("load", SPEC, 3))
            .await
            .unwrap(),
    ));
    let monitor = ev.lock().unwrap().monitor();
    let mut nodes = Vec::new();
    for _ in 0..SESSIONS {
        let mut options = EvaluatorOptions::new("load", 1);
        // The objective costs nanoseconds: hold a few items so the round trip is hidden.
        options.prefetch_per_thread = 16;
        nodes.push(
            EvaluatorNode::start(client_session(&endpoint).await, options, builder(0))
                .await
                .unwrap(),
        );
    }
    wait_until("all 32 evaluator sessions", T, || {
        monitor.evaluators() == SESSIONS
    })
    .await;

    let run = bus_common::on_a_thread({
        let ev = ev.clone();
        move || {
            let mut ev = ev.lock().unwrap();
            let mut rss_start = 0;
            let begun = Instant::now();
            let mut generation = 0u64;
            loop {
                let requests = batch(generation, BATCH);
                let got = ev.evaluate_batch(&requests);
                assert_eq!(got, direct(&requests), "batch {generation}");
                generation += 1;
                if rss_start == 0 && begun.elapsed() >= Duration::from_secs(seconds) / 3 {
                    rss_start = status_kib("VmRSS:");
                }
                if begun.elapsed() >= Duration::from_secs(seconds) {
                    break (generation, rss_start, begun.elapsed());
                }
            }
        }
    });
    let (batches, rss_start, elapsed) =
        within("the load run", Duration::from_secs(seconds) + T, run)
            .await
            .unwrap();
    let rss_end = status_kib("VmRSS:");
    let peak = status_kib("VmHWM:");
    let counters = monitor.counters();
    let items = batches * u64::from(BATCH);
    assert_eq!(counters.submitted, items);
    assert_eq!(counters.results, items, "exactly one fitness per item");
    assert_eq!(counters.rejected, 0);
    eprintln!(
        "{SESSIONS} sessions, {:.0} s: {items} items in {batches} batches of {BATCH} ({:.0} items/s); \
         duplicates dropped {}, re-issued {}; RSS {} MiB after a third of the run, {} MiB at the end, peak {} MiB",
        elapsed.as_secs_f64(),
        items as f64 / elapsed.as_secs_f64(),
        counters.duplicates,
        counters.reissued_expired + counters.reissued_lost,
        rss_start / 1024,
        rss_end / 1024,
        peak / 1024
    );
    assert!(
        rss_end <= rss_start + RSS_MARGIN_KIB,
        "resident memory grew from {rss_start} KiB to {rss_end} KiB"
    );
    for node in nodes {
        node.stop().await;
    }
}
