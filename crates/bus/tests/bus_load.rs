//! Load: 32 evaluator sessions (each its own Zenoh session and TCP connection on loopback, all
//! in this process) against one coordinator, with a trivial objective, for 60 s of back-to-back
//! batches (`DLGA_LOAD_SECONDS` changes the length); and 256 evaluator sessions, every session
//! (the coordinator's too) a client of one Zenoh router (a router-mode session of the same zenoh
//! crate, as the `router` command runs), for 150 s: 256 sessions share the items, so their link
//! buffers take longer to reach their working size (at 60 s the process still grew 10 MiB in
//! its last two thirds, to the same size a 150 s run ends at). Every batch must come back complete and
//! equal to direct evaluation, every item with exactly one fitness, and the process's memory
//! must stay flat: resident memory at the end within a fixed margin of what it was after the
//! first third of the measured run, which follows [`WARM_UP`] of the same load. (Zenoh's link
//! buffers and our tables reach their working size in the first seconds, most of the time: in
//! one CI run the 32 sessions' process was at 89 MiB after the first third of a minute with no
//! warm-up and at 99 MiB at its end, peaking at 100, where the run before was at 101 and 101.)
//!
//! The measurement runs in a child process with one malloc arena: glibc's per-thread arenas
//! (the process has some 80 threads) otherwise grow by fragmentation for minutes, which would
//! hide a slow leak or fake one.

mod bus_common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bus_common::*;
use dlga_bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, SessionOptions, ZenohEvaluator,
};
use dlga_ga::evaluate::BatchEvaluator;

const BATCH: u32 = 2_000;
const T: Duration = Duration::from_secs(120);
/// Resident memory may grow this much over the last two thirds of the run: less than a leak of
/// five bytes per item would cost over the 1.5 million or more items of a minute, several
/// times the allocator's noise.
const RSS_MARGIN_KIB: u64 = 8 * 1024;
const CHILD: &str = "DLGA_LOAD_CHILD";
/// The load before the measured run, not measured: the working size is reached by then.
const WARM_UP: Duration = Duration::from_secs(30);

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

/// Runs `test` (this binary's test of that name) in a child process with one malloc arena. The
/// child is told to run ignored tests too: the load tests are ignored, and a child without
/// `--include-ignored` would skip its test and pass without having run it.
fn in_a_child(test: &str) {
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--nocapture", "--include-ignored"])
        .env(CHILD, "1")
        .env("MALLOC_ARENA_MAX", "1")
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
            Bus::Peers => client_session(&endpoint).await,
        }
    };
    let coordinator = match bus {
        Bus::Routed => evaluator_session().await,
        Bus::Peers => listener_session(&endpoint).await,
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
            let mut rss_start = 0;
            let begun = Instant::now();
            let measured = Duration::from_secs(seconds);
            let mut generation = 0u64;
            loop {
                let requests = batch(generation, BATCH);
                let got = ev.evaluate_batch(&requests);
                assert_eq!(got, direct(&requests), "batch {generation}");
                generation += 1;
                if rss_start == 0 && begun.elapsed() >= WARM_UP + measured / 3 {
                    rss_start = status_kib("VmRSS:");
                }
                if begun.elapsed() >= WARM_UP + measured {
                    break (generation, rss_start, begun.elapsed());
                }
            }
        }
    });
    let (batches, rss_start, elapsed) = within(
        "the load run",
        WARM_UP + Duration::from_secs(seconds) + T,
        run,
    )
    .await
    .unwrap();
    let rss_end = status_kib("VmRSS:");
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
         duplicates dropped {}, re-issued {}; RSS {} MiB after a third of the measured run, {} MiB at the end, peak {} MiB",
        elapsed.as_secs_f64(),
        WARM_UP.as_secs(),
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
    drop(router);
}
