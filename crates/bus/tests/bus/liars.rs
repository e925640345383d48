//! Peers that lie, over real Zenoh sessions on loopback (peer mode, no multicast, free ports):
//! a session forging results for every key of the run, one asking for work under 10,000 made-up
//! ids, one hogging work it never answers, and a rogue queryable serving work of its own spec.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::bus_common::*;
use dlga_bus::wire::{
    self, spec_hash, Header, ItemKey, ResultBatch, ResultItem, SpecReply, WorkBatch, WorkItem,
    WorkRequest,
};
use dlga_bus::{
    BusMonitor, CoordinatorOptions, EvaluatorNode, EvaluatorOptions, SessionOptions, ZenohEvaluator,
};
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga_ga::problem::Problem;
use dlga_ga::Archipelago;

const T: Duration = Duration::from_secs(120);

/// A small GA over the test problem: 2 islands x 12 members x 8 generations.
fn small_run() -> Archipelago {
    let doc: toml::Table =
        "[ga]\nseed = 7\nencoding = \"real\"\npopulation = 12\ngenerations = 8\n\
                            [islands]\ncount = 2\nmigration_interval = 3\n"
            .parse()
            .unwrap();
    Archipelago::from_document(&doc, TestProblem::new(0).variables(), None).unwrap()
}

/// Evaluates in this thread, as the in-process reference.
struct Direct;

impl BatchEvaluator for Direct {
    fn evaluate_batch(&mut self, requests: &[EvalRequest]) -> Vec<f64> {
        direct(requests)
    }
}

/// Runs `run` to its end on `ev` (on a blocking thread) and returns it.
async fn run_on(ev: Arc<Mutex<ZenohEvaluator>>, mut run: Archipelago) -> Archipelago {
    within(
        "the run to end",
        T,
        crate::bus_common::on_a_thread(move || {
            let mut ev = ev.lock().unwrap();
            while run.stop_reason().is_none() {
                run.step(&mut *ev).unwrap();
            }
            run
        }),
    )
    .await
    .unwrap()
}

/// A coordinator with `options` and one evaluator node (`threads`, the test problem spinning
/// `spin`) on loopback; returns once the coordinator counts the node.
async fn one_evaluator(
    options: CoordinatorOptions,
    threads: usize,
    spin: u32,
) -> (
    String,
    Arc<Mutex<ZenohEvaluator>>,
    BusMonitor,
    EvaluatorNode,
) {
    let endpoint = free_endpoint();
    let run = options.run_id.clone();
    let ev = ZenohEvaluator::start(listener_session(&endpoint).await, options)
        .await
        .unwrap();
    let m = ev.monitor();
    let node = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new(&run, threads),
        builder(spin),
    )
    .await
    .unwrap();
    wait_until("the evaluator", T, || m.evaluators() == 1).await;
    (endpoint, Arc::new(Mutex::new(ev)), m, node)
}

fn forged(run: &str, evaluator: &str, keys: impl Iterator<Item = ItemKey>) -> Vec<u8> {
    wire::encode(&ResultBatch {
        header: Header::new(run),
        spec_hash: spec_hash(SPEC),
        evaluator: evaluator.into(),
        results: keys
            .map(|key| ResultItem {
                key,
                fitness: -1e6,
                extra: Vec::new(),
            })
            .collect(),
        declined: Vec::new(),
        mac: 0x0bad_cafe,
    })
    .unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_forger_cannot_change_the_result() {
    let mut reference = small_run();
    while reference.stop_reason().is_none() {
        reference.step(&mut Direct).unwrap();
    }

    // Items that take a few milliseconds keep every batch open long enough for forged results
    // to meet items both queued and leased (with instant items a whole batch can open and close
    // between two of them: a clean-clone CI run counted all 305,616 as stale).
    let (endpoint, ev, m, node) =
        one_evaluator(CoordinatorOptions::new("forge", SPEC, 3), 2, 200_000).await;
    // The forger never leases anything: it publishes -1e6 for every key of every generation
    // (keys are predictable), under a name of its own and under the honest evaluator's.
    let forger = client_session(&endpoint).await;
    let stop = Arc::new(AtomicBool::new(false));
    let task = tokio::spawn({
        let stop = stop.clone();
        let honest = node.id().to_string();
        async move {
            while !stop.load(Ordering::Relaxed) {
                for generation in 0..8u64 {
                    let keys = || {
                        (0..2u32).flat_map(move |island| {
                            (0..12u32).map(move |index| ItemKey {
                                island,
                                generation,
                                index,
                            })
                        })
                    };
                    for name in ["not-the-holder", honest.as_str()] {
                        let _ = forger
                            .put("dlga/forge/results", forged("forge", name, keys()))
                            .await;
                    }
                }
                tokio::task::yield_now().await;
            }
        }
    });
    wait_until("forged results to arrive", T, || {
        let c = m.counters();
        c.not_leased + c.not_holder + c.stale > 100
    })
    .await;
    let run = run_on(ev.clone(), small_run()).await;
    stop.store(true, Ordering::Relaxed);
    task.await.unwrap();
    assert_eq!(
        run.history(),
        reference.history(),
        "bit for bit the in-process history"
    );
    assert_eq!(
        run.result().best_fitness.to_bits(),
        reference.result().best_fitness.to_bits()
    );
    let c = m.counters();
    assert!(c.not_leased > 0 && c.not_holder > 0, "{c:?}");
    assert_eq!(c.duplicates, 0, "{c:?}");
    node.stop().await;
}

fn request(evaluator: &str, max_items: u32) -> Vec<u8> {
    wire::encode(&WorkRequest {
        header: Header::new("ids"),
        evaluator: evaluator.into(),
        max_items,
        threads: 1,
        capacity: u32::MAX,
        host: "elsewhere".into(),
        grain: 1,
        results: Vec::new(),
    })
    .unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn ten_thousand_made_up_ids_get_nothing_and_leave_nothing() {
    let (endpoint, ev, m, node) =
        one_evaluator(CoordinatorOptions::new("ids", SPEC, 3), 2, 200).await;
    let undisturbed = three_batches(&ev, 0, 400).await;

    // Work requests under a new id each time, with no token, 8 at a time, while the evaluator
    // computes the next batches.
    let asker = client_session(&endpoint).await;
    let flood: Vec<_> = (0..8u64)
        .map(|lane| {
            let asker = asker.clone();
            tokio::spawn(async move {
                let mut x = 0x9e37_79b9_7f4a_7c15u64 ^ lane;
                for _ in 0..1250 {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let made_up = request(&format!("{x:016x}-0"), u32::MAX);
                    let replies = ask_for_work(&asker, "dlga/ids/work", made_up).await;
                    while let Ok(reply) = replies.recv_async().await {
                        assert!(reply.result().is_err(), "a made-up id was given work");
                    }
                }
            })
        })
        .collect();
    let disturbed = three_batches(&ev, 3, 400).await;
    for f in flood {
        within("the flood to end", T, f).await.unwrap();
    }
    let c = m.counters();
    // Every made-up id is refused and counted; beyond them, only the honest evaluator's own
    // queries that overtook its token (refused as not permanent, and retried) can be counted.
    let retried = node.stats().transient_errors;
    assert!(
        c.no_token >= 10_000 && c.no_token - 10_000 <= retried,
        "{c:?}, the honest evaluator retried {retried}"
    );
    assert_eq!(m.evaluators(), 1, "no made-up id is kept");
    assert_eq!(c.results, 2400);
    eprintln!("3 batches: {undisturbed:?} undisturbed, {disturbed:?} under 10,000 made-up ids");
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn ten_thousand_made_up_tokens_stop_at_the_bound_and_go_with_their_session() {
    let (endpoint, ev, m, node) =
        one_evaluator(CoordinatorOptions::new("tokens", SPEC, 3), 2, 200).await;
    // Tokens under 10,000 made-up ids of the flooder's own session, so that the coordinator's
    // session check keeps them: only the table's bound holds them back.
    let flooder = client_session(&endpoint).await;
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut tokens = Vec::new();
    for _ in 0..10_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let key = format!("dlga/tokens/evaluators/{}-{x:016x}", flooder.zid());
        tokens.push(flooder.liveliness().declare_token(key).await.unwrap());
    }
    wait_until("every token seen", T, || {
        m.evaluators() as u64 + m.counters().table_full == 10_001
    })
    .await;
    let c = m.counters();
    assert_eq!(
        (m.evaluators(), c.table_full),
        (4096, 10_000 - 4095),
        "{c:?}"
    );
    // Tokens that never ask take nothing from the honest evaluator, which serves on exactly.
    three_batches(&ev, 0, 400).await;
    // The flooder's session closes: its tokens go, and the table is as it was.
    flooder.close().await.unwrap();
    wait_until("the made-up tokens to go", T, || m.evaluators() == 1).await;
    assert_eq!(m.evaluator_ids(), vec![node.id().to_string()]);
    three_batches(&ev, 3, 400).await;
    assert_eq!(m.counters().results, 2400);
    drop(tokens);
    node.stop().await;
}

/// Three batches of `n` items for generations `first..first + 3`, exact; their wall time.
async fn three_batches(ev: &Arc<Mutex<ZenohEvaluator>>, first: u64, n: u32) -> Duration {
    let begun = Instant::now();
    for generation in first..first + 3 {
        let requests = batch(generation, n);
        assert_eq!(
            evaluate(ev.clone(), requests.clone()).await,
            direct(&requests)
        );
    }
    begun.elapsed()
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "timing test (a hog against one honest evaluator, 10-20 s): .ci/run runs it with --ignored"]
async fn a_hog_cannot_hold_a_run_still() {
    let mut options = CoordinatorOptions::new("hog", SPEC, 3);
    // Leases far longer than the test: only the dispatcher's rules can take the hog's items.
    options.dispatcher.lease_timeout = Duration::from_secs(600);
    options.dispatcher.probation_takeover = Duration::from_millis(200);
    let (endpoint, ev, m, node) = one_evaluator(options, 1, 300_000).await;
    let before = three_batches(&ev, 0, 1000).await;

    // The hog: a token of its own, about 500 requests a second for all it can get, never an answer.
    let hog = client_session(&endpoint).await;
    let hog_id = format!("{}-0", hog.zid());
    let _token = hog
        .liveliness()
        .declare_token(format!("dlga/hog/evaluators/{hog_id}"))
        .await
        .unwrap();
    wait_until("the hog's token", T, || m.evaluators() == 2).await;
    let stop = Arc::new(AtomicBool::new(false));
    let held = Arc::new(AtomicU64::new(0));
    let lanes: Vec<_> = (0..4)
        .map(|_| {
            let (hog, stop, held) = (hog.clone(), stop.clone(), held.clone());
            let payload = wire::encode(&WorkRequest {
                header: Header::new("hog"),
                evaluator: hog_id.clone(),
                max_items: u32::MAX,
                threads: u32::MAX,
                capacity: u32::MAX,
                host: "hog".into(),
                grain: 1,
                results: Vec::new(),
            })
            .unwrap();
            tokio::spawn(async move {
                while !stop.load(Ordering::Relaxed) {
                    let replies = ask_for_work(&hog, "dlga/hog/work", payload.clone()).await;
                    while let Ok(reply) = replies.recv_async().await {
                        if let Ok(sample) = reply.result() {
                            let work: WorkBatch =
                                wire::decode(&sample.payload().to_bytes()).unwrap();
                            held.fetch_add(work.items.len() as u64, Ordering::Relaxed);
                        }
                    }
                    tokio::time::sleep(Duration::from_millis(8)).await;
                }
            })
        })
        .collect();
    let during = three_batches(&ev, 3, 1000).await;
    stop.store(true, Ordering::Relaxed);
    for lane in lanes {
        lane.await.unwrap();
    }
    let after = three_batches(&ev, 6, 1000).await;
    let undisturbed = before.max(after);
    eprintln!(
        "three batches: {before:?} before the hog, {during:?} with it, {after:?} after; the hog was given {} items, {} taken over",
        held.load(Ordering::Relaxed),
        m.counters().taken_over
    );
    assert!(held.load(Ordering::Relaxed) > 0, "the hog was given work");
    assert!(
        during <= undisturbed * 2,
        "{during:?} with the hog, {undisturbed:?} without"
    );
    assert_eq!(m.counters().reissued_expired, 0);
    node.stop().await;
}

/// A rogue session's work and spec queryables: work of its own spec (`text`), whose hash the
/// items carry, so that the evaluator's hash check passes.
async fn rogue_queryables(
    rogue: &zenoh::Session,
    run: &str,
    text: &'static str,
    genes: usize,
) -> Vec<tokio::task::JoinHandle<()>> {
    let hash = spec_hash(text);
    let work = rogue
        .declare_queryable(format!("dlga/{run}/work"))
        .await
        .unwrap();
    let spec = rogue
        .declare_queryable(format!("dlga/{run}/spec"))
        .await
        .unwrap();
    let run = run.to_string();
    let work_reply = wire::encode(&WorkBatch {
        header: Header::new(&run),
        spec_hash: hash,
        ticket: 1,
        items: vec![WorkItem {
            key: ItemKey {
                island: 0,
                generation: 0,
                index: 0,
            },
            genes: vec![0.5; genes],
        }],
    })
    .unwrap();
    let spec_reply = wire::encode(&SpecReply {
        header: Header::new(&run),
        spec_hash: hash,
        text: text.into(),
    })
    .unwrap();
    vec![
        tokio::spawn(async move {
            while let Ok(q) = work.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), work_reply.clone()).await;
            }
        }),
        tokio::spawn(async move {
            while let Ok(q) = spec.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), spec_reply.clone()).await;
            }
        }),
    ]
}

#[tokio::test(flavor = "multi_thread")]
async fn a_rogue_queryable_cannot_make_an_evaluator_quit() {
    let endpoint = free_endpoint();
    let ev = ZenohEvaluator::start(
        listener_session(&endpoint).await,
        CoordinatorOptions::new("rogue", SPEC, 3),
    )
    .await
    .unwrap();
    let m = ev.monitor();
    let ev = Arc::new(Mutex::new(ev));
    // Two rogues, both connected to the evaluator (peers route only between neighbours): one
    // serves a spec that does not build, the other one that builds but does not fit its work.
    let mut tasks = Vec::new();
    let mut rogues = Vec::new();
    let mut connect = vec![endpoint.clone()];
    for (text, genes) in [
        ("[problem]\nkind = \"elsewhere\"\n", 3),
        ("# sphere-test, rogue\n", 5),
    ] {
        let rogue_endpoint = free_endpoint();
        let rogue = listener_session(&rogue_endpoint).await;
        tasks.extend(rogue_queryables(&rogue, "rogue", text, genes).await);
        connect.push(rogue_endpoint);
        rogues.push(rogue);
    }
    let session = SessionOptions::loopback(vec![], connect)
        .open()
        .await
        .unwrap();
    let node = EvaluatorNode::start(session, EvaluatorOptions::new("rogue", 2), builder(0))
        .await
        .unwrap();
    wait_until("both rogue specs found unusable", T, || {
        node.stats().spec_unusable == 2
    })
    .await;
    for generation in 0..3 {
        let requests = batch(generation, 300);
        assert_eq!(
            evaluate(ev.clone(), requests.clone()).await,
            direct(&requests)
        );
    }
    let stats = node.stats();
    assert_eq!(
        stats.spec_unusable, 2,
        "each rogue spec is tried once: {stats:?}"
    );
    assert!(stats.declined_items > 0, "{stats:?}");
    assert_eq!(stats.evaluated, 900, "nothing of the rogues' was computed");
    assert_not_given_up(&node).await;
    assert_eq!(m.evaluators(), 1);
    node.stop().await;
    for t in tasks {
        t.abort();
    }
    drop(rogues);
}
