//! Load: 32 evaluator sessions (each its own Zenoh session and TCP connection on loopback, all
//! in this process) against one coordinator, with a trivial objective, for 60 s of back-to-back
//! batches (`DLGA_LOAD_SECONDS` changes the length); and 256 evaluator sessions, every session
//! (the coordinator's too) a client of one Zenoh router (a router-mode session of the same zenoh
//! crate, as the `router` command runs), for 150 s. Every batch must come back complete and
//! equal to direct evaluation, every item with exactly one fitness, and the work must leave no
//! memory behind. The measured run (which follows [`WARM_UP`] of the same load) is cut in
//! fifths; the heap blocks allocated in each of the second, third and fourth fifths are counted
//! at the end, and the median of the three must hold at most [`LEFT_BEHIND_MARGIN`] bytes; the
//! process may have no more threads and open descriptors at the end than after the first fifth.
//!
//! Why so. A leak leaves blocks behind in every stretch of the work. A queue or pool that
//! reaches a new high once in a burst leaves one stretch's blocks (a 256-session run left 2 MiB
//! of its middle third, the next run 12 KiB), and so does the median not see it. Resident memory
//! is reported, not asserted: it rises whenever a pool, a queue or a page of Zenoh's
//! transmission batches is used for the first time, which on a busy machine happens late in the
//! run too (a clean-clone CI run went from 96 MiB after the first third to 105 at the end, peak
//! 105, where the same test on an idle machine went from 108 to 107), and the heap's total
//! swings by tens of MiB with the messages in flight at the moment it is read. The sessions
//! allocate their transmission batches when they open (`init`) rather than when a burst first
//! needs them (Zenoh's default, `lazy`, keeps them once allocated), so that those bounded
//! allocations fall before the counted stretches.
//!
//! The measurement runs in a child process, so that the two tests of this binary do not count
//! each other's blocks.

mod bus_common;
mod heap_by_age;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bus_common::*;
use dlga_bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, SessionOptions, ZenohEvaluator,
};
use dlga_ga::evaluate::BatchEvaluator;
use heap_by_age::{begin_age, live_bytes, HeapByAge};

#[global_allocator]
static HEAP: HeapByAge = HeapByAge;

const BATCH: u32 = 2_000;
const T: Duration = Duration::from_secs(120);
/// Heap that the blocks of one fifth of the measured run may still hold at its end (the median
/// of three fifths): less than a leak of two bytes per item would leave over the 600,000 or
/// more items of a fifth (a 60 s run of the 32 sessions evaluates about 670,000 in a fifth, a
/// 150 s run of the 256 about 600,000), and some hundred times what runs on an idle machine
/// leave of their middle third (under 13 KiB, in some 35 blocks of under 1 KiB).
const LEFT_BEHIND_MARGIN: i64 = 1 << 20;
const CHILD: &str = "DLGA_LOAD_CHILD";
/// The load before the measured run, not measured: the working size is reached by then.
const WARM_UP: Duration = Duration::from_secs(30);

/// How many entries /proc/self/`dir` has (`task`: threads; `fd`: open descriptors).
fn proc_entries(dir: &str) -> usize {
    std::fs::read_dir(format!("/proc/self/{dir}"))
        .unwrap_or_else(|e| panic!("read /proc/self/{dir}: {e}"))
        .count()
}

/// What the process holds at one moment of the run.
struct Census {
    rss_kib: u64,
    threads: usize,
    descriptors: usize,
}

impl Census {
    fn now() -> Self {
        Self {
            rss_kib: status_kib("VmRSS:"),
            threads: proc_entries("task"),
            descriptors: proc_entries("fd"),
        }
    }
}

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

/// Runs `test` (this binary's test of that name) in a child process. The
/// child is told to run ignored tests too: the load tests are ignored, and a child without
/// `--include-ignored` would skip its test and pass without having run it.
fn in_a_child(test: &str) {
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--nocapture", "--include-ignored"])
        .env(CHILD, "1")
        .status()
        .expect("run the load test in a child process");
    assert!(
        status.success(),
        "the load test failed in its child process"
    );
}

#[test]
#[ignore = "system test (60 s load): .ci/run runs it with --ignored"]
fn thirty_two_sessions_for_a_minute_lose_nothing_and_memory_stays_flat() {
    if std::env::var_os(CHILD).is_some() {
        return tokio::runtime::Runtime::new()
            .unwrap()
            .block_on(load(32, Bus::Peers, 60));
    }
    in_a_child("thirty_two_sessions_for_a_minute_lose_nothing_and_memory_stays_flat");
}

#[test]
#[ignore = "system test (150 s load): .ci/run runs it with --ignored"]
fn two_hundred_fifty_six_sessions_through_a_router_lose_nothing_and_memory_stays_flat() {
    if std::env::var_os(CHILD).is_some() {
        return tokio::runtime::Runtime::new()
            .unwrap()
            .block_on(load(256, Bus::Routed, 150));
    }
    in_a_child(
        "two_hundred_fifty_six_sessions_through_a_router_lose_nothing_and_memory_stays_flat",
    );
}

/// How the sessions meet: the evaluators connect to the coordinator (peers), or everyone is a
/// client of a router.
#[derive(Clone, Copy, PartialEq)]
enum Bus {
    Peers,
    Routed,
}

/// A session of `mode` ("router" or "client") on loopback.
async fn session_in_mode(mode: &str, listen: Vec<String>, connect: Vec<String>) -> zenoh::Session {
    let mut config = SessionOptions::loopback(listen, connect)
        .to_config()
        .expect("a loopback config");
    config
        .insert_json5("mode", &format!("\"{mode}\""))
        .expect("set the mode");
    config
        .insert_json5("transport/link/tx/queue/allocation/mode", "\"init\"")
        .expect("set the allocation of the transmission batches");
    zenoh::open(config).await.expect("open the session")
}

async fn load(sessions: usize, bus: Bus, default_seconds: u64) {
    let seconds: u64 = std::env::var("DLGA_LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default_seconds);
    let endpoint = free_endpoint();
    let router = match bus {
        Bus::Routed => Some(session_in_mode("router", vec![endpoint.clone()], vec![]).await),
        Bus::Peers => None,
    };
    let evaluator_session = || async {
        match bus {
            Bus::Routed => session_in_mode("client", vec![], vec![endpoint.clone()]).await,
            Bus::Peers => session_in_mode("peer", vec![], vec![endpoint.clone()]).await,
        }
    };
    let coordinator = match bus {
        Bus::Routed => evaluator_session().await,
        Bus::Peers => session_in_mode("peer", vec![endpoint.clone()], vec![]).await,
    };
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, CoordinatorOptions::new("load", SPEC, 3))
            .await
            .unwrap(),
    ));
    let monitor = ev.lock().unwrap().monitor();
    let mut nodes = Vec::new();
    for _ in 0..sessions {
        let mut options = EvaluatorOptions::new("load", 1);
        // The objective costs nanoseconds: hold a few items so the round trip is hidden.
        options.prefetch_per_thread = 16;
        nodes.push(
            EvaluatorNode::start(evaluator_session().await, options, builder(0))
                .await
                .unwrap(),
        );
    }
    wait_until(&format!("all {sessions} evaluator sessions"), T, || {
        monitor.evaluators() == sessions
    })
    .await;

    let run = bus_common::on_a_thread({
        let ev = ev.clone();
        move || {
            let mut ev = ev.lock().unwrap();
            let mut after_a_fifth = None;
            let mut age = 0;
            let begun = Instant::now();
            let measured = Duration::from_secs(seconds);
            let mut generation = 0u64;
            loop {
                let requests = batch(generation, BATCH);
                let got = ev.evaluate_batch(&requests);
                assert_eq!(got, direct(&requests), "batch {generation}");
                generation += 1;
                let into_measured = begun.elapsed().saturating_sub(WARM_UP);
                let fifth = (5 * into_measured.as_nanos() / measured.as_nanos()).min(4) as usize;
                if fifth > age {
                    if age == 0 {
                        after_a_fifth = Some(Census::now());
                    }
                    age = fifth;
                    begin_age(age);
                }
                if begun.elapsed() >= WARM_UP + measured {
                    break (generation, after_a_fifth, begun.elapsed());
                }
            }
        }
    });
    let (batches, after_a_fifth, elapsed) = within(
        "the load run",
        WARM_UP + Duration::from_secs(seconds) + T,
        run,
    )
    .await
    .unwrap();
    let at_the_end = Census::now();
    let mut left_behind: Vec<i64> = (1..=3).map(live_bytes).collect();
    let shown = format!("{left_behind:?}");
    left_behind.sort_unstable();
    let median_left_behind = left_behind[1];
    let after_a_fifth = after_a_fifth.expect("the run passed its first fifth");
    let peak = status_kib("VmHWM:");
    let counters = monitor.counters();
    let items = batches * u64::from(BATCH);
    assert_eq!(counters.submitted, items);
    assert_eq!(counters.results, items, "exactly one fitness per item");
    assert_eq!(counters.rejected, 0);
    let how = if bus == Bus::Routed {
        " through a router"
    } else {
        ""
    };
    eprintln!(
        "{sessions} sessions{how}, {:.0} s ({} s of warm-up): {items} items in {batches} batches of {BATCH} ({:.0} items/s); \
         duplicates dropped {}, re-issued {}; left behind by the second, third and fourth fifths {shown} bytes; \
         after a fifth of the measured run / at the end: RSS {} / {} MiB (peak {} MiB), threads {} / {}, descriptors {} / {}",
        elapsed.as_secs_f64(),
        WARM_UP.as_secs(),
        items as f64 / elapsed.as_secs_f64(),
        counters.duplicates,
        counters.reissued_expired + counters.reissued_lost,
        after_a_fifth.rss_kib / 1024,
        at_the_end.rss_kib / 1024,
        peak / 1024,
        after_a_fifth.threads,
        at_the_end.threads,
        after_a_fifth.descriptors,
        at_the_end.descriptors,
    );
    assert!(
        median_left_behind <= LEFT_BEHIND_MARGIN,
        "the heap blocks allocated in the second, third and fourth fifths of the run still hold {shown} bytes at its end"
    );
    assert!(
        at_the_end.threads <= after_a_fifth.threads,
        "threads went from {} after a fifth of the run to {} at its end",
        after_a_fifth.threads,
        at_the_end.threads
    );
    assert!(
        at_the_end.descriptors <= after_a_fifth.descriptors,
        "open descriptors went from {} after a fifth of the run to {} at its end",
        after_a_fifth.descriptors,
        at_the_end.descriptors
    );
    for node in nodes {
        node.stop().await;
    }
    // Closed, not dropped: a queryable dropped by an aborted task after its session's face is
    // gone made Zenoh panic in the runtime's teardown ("Undefined face context").
    let Ok(ev) = Arc::try_unwrap(ev) else {
        panic!("the load run still holds the coordinator");
    };
    ev.into_inner().unwrap().close().await;
    drop(router);
}
