//! The bus over real Zenoh sessions on loopback (peer mode, no multicast, free ports): a
//! coordinator-side `ZenohEvaluator` and evaluator nodes computing batches of a test problem.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::bus_common::*;
use dlga_bus::dispatcher::DispatcherConfig;
use dlga_bus::wire::{self, spec_hash, Header, Refusal, RefusalReason, WorkBatch, WorkRequest};
use dlga_bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, SessionOptions, ZenohEvaluator,
};
use dlga_ga::evaluate::EvalRequest;
use zenoh::query::ConsolidationMode;

const T: Duration = Duration::from_secs(60);

fn options(run: &str) -> CoordinatorOptions {
    CoordinatorOptions::new(run, SPEC, 3)
}

#[tokio::test(flavor = "multi_thread")]
async fn two_evaluators_compute_what_direct_evaluation_computes() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = ZenohEvaluator::start(coordinator.clone(), options("two"))
        .await
        .unwrap();
    let ev = Arc::new(Mutex::new(ev));
    let mut nodes = Vec::new();
    for _ in 0..2 {
        let s = client_session(&endpoint).await;
        nodes.push(
            EvaluatorNode::start(s, EvaluatorOptions::new("two", 2), builder(2000))
                .await
                .unwrap(),
        );
    }
    let m = ev.lock().unwrap().monitor();
    wait_until("both evaluators asking for work", T, || {
        m.evaluators() == 2 && m.counters().requests >= 2
    })
    .await;
    for generation in 0..3 {
        let requests = batch(generation, 300);
        let got = evaluate(ev.clone(), requests.clone()).await;
        assert_eq!(got, direct(&requests), "generation {generation}");
    }
    let counters = ev.lock().unwrap().counters();
    assert_eq!(counters.results, 900);
    assert_eq!(counters.duplicates, 0);
    for node in &nodes {
        assert!(node.stats().evaluated > 0, "every evaluator got work");
    }
    for node in nodes {
        node.stop().await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn local_evaluators_take_work_over_the_bus() {
    let endpoint = free_endpoint();
    let session = listener_session(&endpoint).await;
    let mut o = options("local");
    o.local_evaluators = 2;
    o.local_builder = Some(builder(0));
    // Any Zenoh client can follow the run: here another session on the status key.
    let watcher = client_session(&endpoint).await;
    let status = watcher
        .declare_subscriber("dlga/local/status")
        .await
        .unwrap();
    let ev = Arc::new(Mutex::new(ZenohEvaluator::start(session, o).await.unwrap()));
    let requests = batch(0, 500);
    assert_eq!(
        evaluate(ev.clone(), requests.clone()).await,
        direct(&requests)
    );
    let bus = ev.lock().unwrap().bus_status();
    assert_eq!(bus.local.map(|s| s.evaluated), Some(500));
    ev.lock()
        .unwrap()
        .publish_status(serde_json::json!({"generation": 1}));
    let json = within("a status message", T, async {
        loop {
            let sample = status.recv_async().await.unwrap();
            let v: serde_json::Value =
                serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
            if v["ga"]["generation"] == 1 {
                break v;
            }
        }
    })
    .await;
    assert_eq!(json["evaluations"], 500);
    assert_eq!(json["run_id"], "local");
}

#[tokio::test(flavor = "multi_thread")]
async fn late_evaluator_receives_work() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, options("late"))
            .await
            .unwrap(),
    ));
    let m = ev.lock().unwrap().monitor();
    let requests = batch(5, 120);
    let pending = tokio::spawn(evaluate(ev.clone(), requests.clone()));
    // The batch is open with nobody to compute it.
    wait_until("the batch to be submitted", T, || m.remaining() == 120).await;
    assert_eq!(m.evaluators(), 0);
    let node = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new("late", 2),
        builder(0),
    )
    .await
    .unwrap();
    let got = within("the late evaluator to finish the batch", T, pending)
        .await
        .unwrap();
    assert_eq!(got, direct(&requests));
    assert_eq!(node.stats().evaluated, 120);
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn results_held_for_the_nodes_last_item_all_arrive() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, options("held"))
            .await
            .unwrap(),
    ));
    let mut o = EvaluatorOptions::new("held", 2);
    o.prefetch_per_thread = 8;
    // Longer than the test: only the node's last item of the coordinator, or its next work
    // request, lets results go. Were one held for good, the batch would never complete.
    o.result_hold = Duration::from_secs(3600);
    let node = EvaluatorNode::start(client_session(&endpoint).await, o, builder(0))
        .await
        .unwrap();
    for generation in 0..3 {
        let requests = batch(generation, 120);
        let got = within("the batch", T, evaluate(ev.clone(), requests.clone())).await;
        assert_eq!(got, direct(&requests));
    }
    let stats = node.stats();
    assert_eq!(stats.evaluated, 360);
    // Results went together, not by the evaluation (one at a time for this problem), and those
    // held when the node asked for more went with its work request.
    assert!(
        stats.published + stats.carried < stats.evaluated / 2,
        "{stats:?}"
    );
    assert!(stats.carried > 0, "{stats:?}");
    node.stop().await;
}

/// The test problem, except that the genomes given wait for their gates.
struct Gated {
    inner: TestProblem,
    gates: Vec<(Vec<f64>, Arc<Gate>)>,
}

impl Gated {
    /// A builder of the problem in which each of `requests` waits for its gate.
    fn builder(gated: &[(&EvalRequest, &Arc<Gate>)]) -> dlga_bus::ProblemBuilder {
        let gates: Vec<(Vec<f64>, Arc<Gate>)> = (gated.iter())
            .map(|(request, gate)| (request.genes.clone(), Arc::clone(gate)))
            .collect();
        Arc::new(move |_: &str| {
            let problem = Gated {
                inner: TestProblem::new(0),
                gates: gates.clone(),
            };
            Ok(Arc::new(problem) as Arc<dyn dlga_ga::problem::Problem>)
        })
    }
}

/// Closed until opened; opened when dropped too, so that a failing test leaves no thread waiting.
#[derive(Default)]
struct Gate {
    open: Mutex<bool>,
    opened: std::sync::Condvar,
}

impl Gate {
    fn open(&self) {
        *self.open.lock().unwrap() = true;
        self.opened.notify_all();
    }
}

struct OpenOnDrop(Arc<Gate>);

impl Drop for OpenOnDrop {
    fn drop(&mut self) {
        self.0.open();
    }
}

impl dlga_ga::problem::Problem for Gated {
    fn variables(&self) -> &[dlga_ga::problem::Variable] {
        self.inner.variables()
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        if let Some((_, gate)) = self.gates.iter().find(|(gated, _)| gated == genes) {
            let open = gate.open.lock().unwrap();
            drop(gate.opened.wait_while(open, |open| !*open).unwrap());
        }
        self.inner.evaluate(genes)
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_result_whose_node_has_more_to_do_goes_after_the_hold() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, options("gated"))
            .await
            .unwrap(),
    ));
    let gate = Arc::new(Gate::default());
    let _opens = OpenOnDrop(gate.clone());
    let requests = batch(0, 32);
    let builder = Gated::builder(&requests[1..].iter().map(|r| (r, &gate)).collect::<Vec<_>>());
    // One thread holding 8, from a batch of 32: its first lease is all 8 (more than half its
    // target), so after the first item it still holds more than half and no work request
    // flushes that result; the rest of the lease waits at the gate, so the node is not done
    // either. Only the hold lets the first result go.
    let mut o = EvaluatorOptions::new("gated", 1);
    o.prefetch_per_thread = 8;
    o.result_hold = Duration::from_millis(50);
    let node = EvaluatorNode::start(client_session(&endpoint).await, o, builder)
        .await
        .unwrap();
    // The monitor first: the spawned batch holds `ev`'s lock until its last result, which waits
    // for the gate this test opens.
    let m = ev.lock().unwrap().monitor();
    let all = tokio::spawn(evaluate(ev.clone(), requests.clone()));
    wait_until("the first result, alone, while the rest waits", T, || {
        m.counters().results >= 1
    })
    .await;
    assert_eq!(m.counters().results, 1, "only the first item could be done");
    gate.open();
    assert_eq!(all.await.unwrap(), direct(&requests));
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn results_go_as_they_come_while_the_nodes_work_request_waits() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let mut co = options("asking");
    // The node's last request waits at the coordinator for the whole test, and no lease ends.
    co.dispatcher.park_timeout = Duration::from_secs(3600);
    co.dispatcher.lease_timeout = Duration::from_secs(3600);
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, co).await.unwrap(),
    ));
    let (middle, last) = (Arc::new(Gate::default()), Arc::new(Gate::default()));
    let _opens = (OpenOnDrop(middle.clone()), OpenOnDrop(last.clone()));
    // A batch of 8 for one thread holding 8, which asks for more with 4 left: items 4 to 6 wait
    // for one gate and item 7 for another. Once all 8 are leased and items 4 to 7 wait, the
    // node asks again, carrying the results of 0 to 3, and its request waits at the coordinator,
    // which has nothing to give. The results of 4 to 6, which come while it waits, must go then
    // (a coordinator may be keeping the request until they show room), not when the node has
    // run dry, nor after the hold, which is longer than the test.
    let requests = batch(0, 8);
    let mut gated: Vec<_> = requests[4..7].iter().map(|r| (r, &middle)).collect();
    gated.push((&requests[7], &last));
    let mut o = EvaluatorOptions::new("asking", 1);
    o.prefetch_per_thread = 8;
    o.result_hold = Duration::from_secs(3600);
    // Nor may the query's end let them go.
    o.query_timeout = Duration::from_secs(3600);
    let node = EvaluatorNode::start(client_session(&endpoint).await, o, Gated::builder(&gated))
        .await
        .unwrap();
    let m = ev.lock().unwrap().monitor();
    let all = tokio::spawn(evaluate(ev.clone(), requests.clone()));
    wait_until("all 8 leased and the first 4 results in", T, || {
        let c = m.counters();
        c.leased == 8 && c.results >= 4
    })
    .await;
    assert_eq!(m.counters().results, 4, "items 4 to 7 wait at their gates");
    middle.open();
    wait_until("the results of 4 to 6 while 7 waits", T, || {
        m.counters().results >= 7
    })
    .await;
    assert_eq!(m.counters().results, 7, "item 7 waits at its gate");
    last.open();
    assert_eq!(all.await.unwrap(), direct(&requests));
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn an_evaluator_answers_for_its_info_from_its_first_work_request() {
    // A coordinator asks an evaluator for its host once its first work request comes; a second
    // question comes half a second later, when a short run has ended. So the info queryable must
    // be there before the first request: one question, asked the moment it comes, is answered.
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let keys = dlga_bus::keys::RunKeys::new("info").unwrap();
    let work = coordinator.declare_queryable(keys.work()).await.unwrap();
    let mut o = EvaluatorOptions::new("info", 3);
    o.answer_info = true;
    let node = EvaluatorNode::start(client_session(&endpoint).await, o, builder(0))
        .await
        .unwrap();
    let query = within("the first work request", T, work.recv_async())
        .await
        .unwrap();
    let request: WorkRequest = wire::decode(&query.payload().unwrap().to_bytes()).unwrap();
    assert_eq!(request.evaluator, node.id());
    let replies = coordinator
        .get(keys.evaluator_info(&request.evaluator).unwrap())
        .timeout(Duration::from_secs(10))
        .await
        .unwrap();
    let reply = within("the info reply", T, replies.recv_async())
        .await
        .expect("the evaluator answers the first question");
    let info: serde_json::Value =
        serde_json::from_slice(&reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(info["host"], dlga_bus::roster::host_name());
    assert_eq!(info["threads"], 3);
    drop(query);
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_waiting_evaluator_asks_at_once_when_a_coordinator_arrives() {
    let endpoint = free_endpoint();
    let mut o = EvaluatorOptions::new("wake", 2);
    // A back-off far longer than the test: only the coordinator's arrival can end it.
    o.backoff = (Duration::from_secs(600), Duration::from_secs(600));
    let node = EvaluatorNode::start(listener_session(&endpoint).await, o, builder(0))
        .await
        .unwrap();
    wait_until("the evaluator to find no coordinator", T, || {
        node.stats().unanswered_queries >= 1
    })
    .await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(client_session(&endpoint).await, options("wake"))
            .await
            .unwrap(),
    ));
    let requests = batch(1, 40);
    let got = within(
        "the woken evaluator to finish the batch",
        T,
        evaluate(ev.clone(), requests.clone()),
    )
    .await;
    assert_eq!(got, direct(&requests));
    assert_eq!(node.stats().evaluated, 40);
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn evaluator_closed_mid_batch_loses_nothing() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let mut o = options("drop");
    // Leases far longer than the test: only the vanished liveliness token can re-issue the work.
    o.dispatcher = DispatcherConfig {
        lease_timeout: Duration::from_secs(600),
        ..DispatcherConfig::default()
    };
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, o).await.unwrap(),
    ));

    // A "thief" evaluator: declares its token (under an id of its session, as evaluators do),
    // takes a lease, and its session closes.
    let thief = client_session(&endpoint).await;
    let thief_id = format!("{}-0", thief.zid());
    let _token = thief
        .liveliness()
        .declare_token(format!("dlga/drop/evaluators/{thief_id}"))
        .await
        .unwrap();
    let m = ev.lock().unwrap().monitor();
    wait_until("the coordinator to see the thief", T, || {
        m.evaluators() == 1
    })
    .await;
    let requests = batch(1, 200);
    let pending = tokio::spawn(evaluate(ev.clone(), requests.clone()));
    let stolen = within("the thief to get work", T, async {
        loop {
            let payload = wire::encode(&WorkRequest {
                header: Header::new("drop"),
                evaluator: thief_id.clone(),
                max_items: 50,
                threads: 1,
                capacity: 50,
                host: "thief-host".into(),
                grain: 1,
                results: Vec::new(),
            })
            .unwrap();
            let replies = thief
                .get("dlga/drop/work")
                .payload(payload)
                .consolidation(ConsolidationMode::None)
                .await
                .unwrap();
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    let work: WorkBatch = wire::decode(&sample.payload().to_bytes()).unwrap();
                    assert_eq!(work.spec_hash, spec_hash(SPEC));
                    if !work.items.is_empty() {
                        return work.items.len();
                    }
                }
            }
        }
    })
    .await;
    assert!(stolen > 0);
    thief.close().await.unwrap();

    let node = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new("drop", 2),
        builder(0),
    )
    .await
    .unwrap();
    let got = within("the batch to complete without the thief", T, pending)
        .await
        .unwrap();
    assert_eq!(got, direct(&requests));
    let counters = ev.lock().unwrap().counters();
    assert_eq!(counters.reissued_lost, stolen as u64);
    assert_eq!(counters.reissued_expired, 0);
    node.stop().await;
}

/// xorshift bytes: deterministic garbage of every length up to `max`.
fn garbage(seed: &mut u64, max: usize) -> Vec<u8> {
    let mut next = || {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        *seed
    };
    let len = (next() as usize) % max;
    (0..len).map(|_| next() as u8).collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn garbage_on_every_key_is_counted_and_ignored() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, options("junk"))
            .await
            .unwrap(),
    ));
    // The rogue listens too, and the evaluator connects to it: in peer mode only direct
    // neighbours exchange data, so this is how its garbage replies can reach the evaluator.
    let rogue_endpoint = free_endpoint();
    let rogue = SessionOptions::loopback(vec![rogue_endpoint.clone()], vec![endpoint.clone()])
        .open()
        .await
        .unwrap();
    let evaluator_session =
        SessionOptions::loopback(vec![], vec![endpoint.clone(), rogue_endpoint])
            .open()
            .await
            .unwrap();
    let node = EvaluatorNode::start(
        evaluator_session,
        EvaluatorOptions::new("junk", 2),
        builder(500),
    )
    .await
    .unwrap();

    // The rogue: garbage results, garbage work and spec queries, garbage replies to the
    // evaluators' work and spec queries, a token under the evaluators' key.
    let _token = rogue
        .liveliness()
        .declare_token("dlga/junk/evaluators/rogue")
        .await
        .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let mut tasks = Vec::new();
    for key in ["dlga/junk/work", "dlga/junk/spec"] {
        let q = rogue.declare_queryable(key).await.unwrap();
        let stop = stop.clone();
        tasks.push(tokio::spawn(async move {
            let mut seed = 7u64;
            while !stop.load(Ordering::Relaxed) {
                if let Ok(Ok(query)) =
                    tokio::time::timeout(Duration::from_millis(50), q.recv_async()).await
                {
                    let _ = query
                        .reply(query.key_expr().clone(), garbage(&mut seed, 300))
                        .await;
                }
            }
        }));
    }
    {
        let rogue = rogue.clone();
        let stop = stop.clone();
        tasks.push(tokio::spawn(async move {
            let mut seed = 0x1234_5678_u64;
            while !stop.load(Ordering::Relaxed) {
                for key in [
                    "dlga/junk/results",
                    "dlga/junk/status",
                    "dlga/junk/work",
                    "dlga/junk/spec",
                ] {
                    let _ = rogue.put(key, garbage(&mut seed, 500)).await;
                }
                if let Ok(replies) = rogue
                    .get("dlga/junk/work")
                    .payload(garbage(&mut seed, 200))
                    .consolidation(ConsolidationMode::None)
                    .timeout(Duration::from_millis(200))
                    .await
                {
                    while replies.recv_async().await.is_ok() {}
                }
                tokio::task::yield_now().await;
            }
        }));
    }
    let m = ev.lock().unwrap().monitor();
    wait_until("garbage to reach the coordinator", T, || {
        m.counters().rejected >= 20
    })
    .await;
    for generation in 0..3 {
        let requests = batch(generation, 200);
        assert_eq!(
            evaluate(ev.clone(), requests.clone()).await,
            direct(&requests)
        );
    }
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        t.await.unwrap();
    }
    assert!(
        node.stats().rejected_replies > 0,
        "the evaluator saw and refused garbage replies"
    );
    let counters = ev.lock().unwrap().counters();
    assert!(counters.rejected >= 20);
    assert_eq!(counters.results, 600);
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn evaluator_keeps_serving_across_a_coordinator_restart() {
    let endpoint = free_endpoint();
    let first = listener_session(&endpoint).await;
    let ev = ZenohEvaluator::start(first.clone(), options("restart"))
        .await
        .unwrap();
    let ev = Arc::new(Mutex::new(ev));
    let node = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new("restart", 2),
        builder(0),
    )
    .await
    .unwrap();
    let requests = batch(0, 100);
    assert_eq!(
        evaluate(ev.clone(), requests.clone()).await,
        direct(&requests)
    );

    // The coordinator goes away (its process would exit) and a new one listens on the same port.
    let ev = Arc::into_inner(ev).unwrap().into_inner().unwrap();
    ev.close().await;
    first.close().await.unwrap();
    let second = listener_session(&endpoint).await;
    let ev = ZenohEvaluator::start(second, options("restart"))
        .await
        .unwrap();
    let ev = Arc::new(Mutex::new(ev));
    let requests = batch(1, 100);
    assert_eq!(
        evaluate(ev.clone(), requests.clone()).await,
        direct(&requests)
    );
    assert_eq!(node.stats().evaluated, 200);
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn other_protocol_version_is_refused_with_both_versions_named() {
    let endpoint = free_endpoint();
    let ev = ZenohEvaluator::start(listener_session(&endpoint).await, options("vers"))
        .await
        .unwrap();
    let newer = client_session(&endpoint).await;
    let mut request = WorkRequest {
        header: Header::new("vers"),
        evaluator: "from-the-future".into(),
        max_items: 4,
        threads: 1,
        capacity: 4,
        host: String::new(),
        grain: 1,
        results: Vec::new(),
    };
    request.header.version = wire::PROTOCOL_VERSION + 1;
    let payload = wire::encode(&request).unwrap();
    let refusal = within("the refusal", T, async {
        loop {
            let replies = ask_for_work(&newer, "dlga/vers/work", payload.clone()).await;
            // The first queries may go out before the sessions have routed to each other.
            if let Ok(reply) = replies.recv_async().await {
                let err = reply.result().expect_err("an error reply, not work");
                break err.payload().to_bytes().into_owned();
            }
        }
    })
    .await;
    // The refusal speaks the requester's version, so that an evaluator of that version reads it.
    assert_eq!(
        wire::check_version(&refusal),
        Err(wire::WireError::WrongVersion {
            found: wire::PROTOCOL_VERSION + 1
        })
    );
    let (refusal, _): (Refusal, usize) =
        bincode::serde::decode_from_slice(&refusal, bincode::config::standard()).unwrap();
    assert_eq!(
        refusal.reason,
        RefusalReason::ProtocolVersion {
            coordinator: wire::PROTOCOL_VERSION
        }
    );
    assert_eq!(refusal.header.run_id, "vers");
    let found = format!("protocol version {}", wire::PROTOCOL_VERSION + 1);
    let expected = format!("expected {}", wire::PROTOCOL_VERSION);
    assert!(
        refusal.text.contains(&found) && refusal.text.contains(&expected),
        "{}",
        refusal.text
    );
    assert!(ev.counters().rejected >= 1);
    assert_eq!(ev.counters().leased, 0);
}

/// Answers every work query on `run`'s key with what `answer` makes of the query's number.
async fn hostile_queryable(
    session: &zenoh::Session,
    run: &str,
    answer: impl Fn(u64) -> Vec<u8> + Send + 'static,
) -> tokio::task::JoinHandle<()> {
    let work = session
        .declare_queryable(format!("dlga/{run}/work"))
        .await
        .unwrap();
    tokio::spawn(async move {
        let mut n = 0;
        while let Ok(query) = work.recv_async().await {
            let _ = query.reply_err(answer(n)).await;
            n += 1;
        }
    })
}

fn patient(run: &str, threads: usize, patience: Duration) -> EvaluatorOptions {
    let mut o = EvaluatorOptions::new(run, threads);
    o.refusal_patience = patience;
    o
}

#[tokio::test(flavor = "multi_thread")]
async fn evaluator_refused_by_the_coordinator_stops_and_says_why() {
    // A coordinator of another version: it refuses every work request.
    let endpoint = free_endpoint();
    let other = listener_session(&endpoint).await;
    let refuser = hostile_queryable(&other, "refuse", |_| {
        let mut refusal = Refusal::wrong_version("refuse", wire::PROTOCOL_VERSION);
        refusal.text = "protocol version 1, expected 2: run the same dlga version on coordinator and evaluators".into();
        wire::encode(&refusal).unwrap()
    })
    .await;
    let node = EvaluatorNode::start(
        client_session(&endpoint).await,
        patient("refuse", 1, Duration::from_millis(300)),
        builder(0),
    )
    .await
    .unwrap();
    let reason = within("the evaluator to give up", T, node.fatal()).await;
    assert!(
        reason.contains("refused by the coordinator")
            && reason.contains("protocol version 1, expected 2"),
        "{reason}"
    );
    assert!(node.stats().refusals >= 1);
    node.stop().await;
    refuser.abort();
}

#[tokio::test(flavor = "multi_thread")]
async fn error_replies_and_forged_refusals_cannot_stop_an_evaluator_beside_its_coordinator() {
    let endpoint = free_endpoint();
    let ev = ZenohEvaluator::start(listener_session(&endpoint).await, options("hostile"))
        .await
        .unwrap();
    let ev = Arc::new(Mutex::new(ev));
    // Another session, which the evaluator is connected to as well (peers route only between
    // neighbours), answers every work query with a forged permanent refusal, Zenoh's own timeout
    // text, garbage or a refusal of another run, in turn.
    let rogue_endpoint = free_endpoint();
    let rogue = listener_session(&rogue_endpoint).await;
    let hostile = hostile_queryable(&rogue, "hostile", |n| match n % 4 {
        0 => wire::encode(&Refusal::wrong_version("hostile", wire::PROTOCOL_VERSION)).unwrap(),
        1 => b"Timeout".to_vec(),
        2 => vec![0xff; 7],
        _ => wire::encode(&Refusal::wrong_version("other-run", wire::PROTOCOL_VERSION)).unwrap(),
    })
    .await;
    // Patience far shorter than the run, so that a node that counted these would have left.
    let both = SessionOptions::loopback(vec![], vec![endpoint.clone(), rogue_endpoint])
        .open()
        .await
        .unwrap();
    // Two items held per thread: the node asks for work every item or two, so that the rogue
    // answers hundreds of its queries in the run.
    let mut asks_often = patient("hostile", 2, Duration::from_millis(50));
    asks_often.prefetch_per_thread = 2;
    let node = EvaluatorNode::start(both, asks_often, builder(0))
        .await
        .unwrap();
    let m = ev.lock().unwrap().monitor();
    wait_until("the evaluator to ask for work", T, || {
        m.counters().requests >= 1
    })
    .await;
    for generation in 0..3 {
        let requests = batch(generation, 300);
        let got = evaluate(ev.clone(), requests.clone()).await;
        assert_eq!(got, direct(&requests), "generation {generation}");
    }
    let stats = node.stats();
    assert!(stats.refusals >= 20, "{stats:?}");
    assert!(stats.transient_errors >= 40, "{stats:?}");
    assert_eq!(stats.evaluated, 900);
    assert_not_given_up(&node).await;
    assert_eq!(m.evaluators(), 1);
    node.stop().await;
    wait_until("its token to go", T, || m.evaluators() == 0).await;
    hostile.abort();
}

#[tokio::test(flavor = "multi_thread")]
async fn local_evaluators_that_stop_are_restarted() {
    let endpoint = free_endpoint();
    let session = listener_session(&endpoint).await;
    // The first build of the spec fails: the local node stops, and a new one takes its place.
    let builds = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let flaky: dlga_bus::ProblemBuilder = {
        let builds = builds.clone();
        let good = builder(0);
        Arc::new(move |text: &str| {
            if builds.fetch_add(1, Ordering::SeqCst) == 0 {
                Err("the first build fails".into())
            } else {
                good(text)
            }
        })
    };
    let mut o = options("restart");
    o.local_evaluators = 2;
    o.local_builder = Some(flaky);
    let ev = Arc::new(Mutex::new(ZenohEvaluator::start(session, o).await.unwrap()));
    let requests = batch(0, 200);
    assert_eq!(
        evaluate(ev.clone(), requests.clone()).await,
        direct(&requests)
    );
    assert_eq!(
        builds.load(Ordering::SeqCst),
        2,
        "built once more after the failure"
    );
    let m = ev.lock().unwrap().monitor();
    assert_eq!(m.bus_status().local.map(|l| l.evaluated), Some(200));
    // The stopped node's token went before its successor declared one.
    wait_until("one local evaluator", T, || m.evaluators() == 1).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn evaluator_whose_spec_does_not_build_gives_its_work_back_at_once_and_stays() {
    let endpoint = free_endpoint();
    let coordinator = listener_session(&endpoint).await;
    let mut o = options("nobuild");
    // Long leases: the work must come back because the node gives it back, not because a lease
    // expired.
    o.dispatcher = DispatcherConfig {
        lease_timeout: Duration::from_secs(3600),
        ..DispatcherConfig::default()
    };
    let ev = Arc::new(Mutex::new(
        ZenohEvaluator::start(coordinator, o).await.unwrap(),
    ));
    let m = ev.lock().unwrap().monitor();
    let failing: dlga_bus::ProblemBuilder =
        Arc::new(|_: &str| Err("unknown problem kind \"sphere-test\"".into()));
    let broken = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new("nobuild", 2),
        failing,
    )
    .await
    .unwrap();
    wait_until("the broken evaluator to ask for work", T, || {
        m.counters().requests >= 1
    })
    .await;
    let requests = batch(0, 100);
    let run = tokio::spawn(evaluate(ev.clone(), requests.clone()));
    wait_until("the broken evaluator to give its items back", T, || {
        m.counters().declined > 0
    })
    .await;
    let healthy = EvaluatorNode::start(
        client_session(&endpoint).await,
        EvaluatorOptions::new("nobuild", 2),
        builder(0),
    )
    .await
    .unwrap();
    assert_eq!(run.await.unwrap(), direct(&requests));
    let counters = m.counters();
    assert_eq!(counters.reissued_expired, 0);
    assert_eq!(counters.reissued_lost, 0, "{counters:?}");
    // It stays and keeps asking (parked: it gets no more of this spec), never leaving.
    let replies = broken.stats().work_replies;
    wait_until("the broken evaluator to ask again", T, || {
        broken.stats().work_replies > replies
    })
    .await;
    let stats = broken.stats();
    assert_eq!((stats.spec_unusable, stats.evaluated), (1, 0), "{stats:?}");
    assert_eq!(stats.declined_items, counters.declined);
    assert_not_given_up(&broken).await;
    assert_eq!(m.evaluators(), 2);
    broken.stop().await;
    healthy.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn evaluators_find_the_runs_of_the_coordinators_they_reach() {
    let endpoint = free_endpoint();
    let ev = ZenohEvaluator::start(listener_session(&endpoint).await, options("findme"))
        .await
        .unwrap();
    let looking = client_session(&endpoint).await;
    let runs = within("the run to be seen", T, async {
        loop {
            let runs = dlga_bus::discovery::runs_on_bus(&looking, Duration::from_secs(1))
                .await
                .unwrap();
            if !runs.is_empty() {
                break runs;
            }
        }
    })
    .await;
    assert_eq!(runs, vec!["findme".to_string()]);
    ev.close().await;
    within("the run to be gone once its coordinator closed", T, async {
        while !dlga_bus::discovery::runs_on_bus(&looking, Duration::from_secs(1))
            .await
            .unwrap()
            .is_empty()
        {}
    })
    .await;
}
