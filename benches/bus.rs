//! Dispatch capacity: individuals per second through the coordinator with a trivial objective
//! and 8 evaluator sessions on loopback, for a few batch and prefetch sizes; and beside each,
//! Zenoh alone carrying the same messages in the same pattern (a queryable answering every work
//! query with a batch of `prefetch` encoded items, each evaluator session asking, then putting
//! that many encoded results), without the coordinator's dispatch, the GA's batches, the
//! decoding or the MACs: the ceiling the bus sets under our protocol.
//!
//! `cargo bench --bench bus` (release build). Arguments: `[SESSIONS] [GENERATIONS]`.
//! Everything runs in this one process, so on a 2-core machine the coordinator and the eight
//! evaluators share two cores; a figure here is a lower bound of what one coordinator handles.

use std::sync::Arc;
use std::time::Instant;

use dlga::bus::wire::{self, Header, ItemKey, ResultBatch, ResultItem, WorkBatch, WorkItem};
use dlga::bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, ProblemBuilder, SessionOptions,
    ZenohEvaluator,
};
use dlga::ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga::problem::{Problem, Variable};
use zenoh::Wait;

const SPEC: &str = "[problem]\nkind = \"trivial\"\n";
const DIMENSION: usize = 8;

struct Trivial(Vec<Variable>);

impl Problem for Trivial {
    fn variables(&self) -> &[Variable] {
        &self.0
    }
    fn evaluate(&self, genes: &[f64]) -> f64 {
        genes.iter().sum()
    }
}

fn builder() -> ProblemBuilder {
    let variables: Vec<Variable> = (0..DIMENSION)
        .map(|i| Variable {
            name: format!("x{i}"),
            lower: 0.0,
            upper: 1.0,
            integer: false,
        })
        .collect();
    let problem: Arc<dyn Problem> = Arc::new(Trivial(variables));
    Arc::new(move |_: &str| Ok(problem.clone()))
}

fn batch(generation: u64, n: u32) -> Vec<EvalRequest> {
    (0..n)
        .map(|i| EvalRequest {
            island: i % 4,
            generation,
            index: i,
            genes: vec![f64::from(i) * 1e-3; DIMENSION],
        })
        .collect()
}

async fn run(sessions: usize, batch_size: u32, prefetch: usize, generations: u64) -> f64 {
    let endpoint = free_endpoint();
    let run_id = format!("bench-{batch_size}-{prefetch}");
    let coordinator = SessionOptions::loopback(vec![endpoint.clone()], vec![])
        .open()
        .await
        .unwrap();
    let ev = ZenohEvaluator::start(
        coordinator,
        CoordinatorOptions::new(&run_id, SPEC, DIMENSION),
    )
    .await
    .unwrap();
    let mut nodes = Vec::new();
    for _ in 0..sessions {
        let s = SessionOptions::loopback(vec![], vec![endpoint.clone()])
            .open()
            .await
            .unwrap();
        let mut o = EvaluatorOptions::new(&run_id, 1);
        o.prefetch_per_thread = prefetch;
        nodes.push(EvaluatorNode::start(s, o, builder()).await.unwrap());
    }
    let (ev, rate) = tokio::task::spawn_blocking(move || {
        let mut ev = ev;
        // One warm-up batch: spec fetch, connections, allocations.
        ev.evaluate_batch(&batch(0, batch_size));
        let start = Instant::now();
        for g in 1..=generations {
            let out = ev.evaluate_batch(&batch(g, batch_size));
            assert_eq!(out.len(), batch_size as usize);
        }
        let rate = (generations * u64::from(batch_size)) as f64 / start.elapsed().as_secs_f64();
        (ev, rate)
    })
    .await
    .unwrap();
    for n in nodes {
        n.stop().await;
    }
    ev.close().await;
    rate
}

/// Items per second that Zenoh alone carries as work replies of `prefetch` items and result
/// messages of as many, `total` items over `sessions` evaluator sessions asking in turn.
async fn zenoh_alone(sessions: usize, total: u64, prefetch: usize) -> f64 {
    let endpoint = free_endpoint();
    let run_id = format!("zenoh-{prefetch}");
    let items = (0..prefetch as u32).map(|index| {
        let key = ItemKey {
            island: index % 4,
            generation: 1,
            index,
        };
        (key, vec![f64::from(index) * 1e-3; DIMENSION])
    });
    let (work, results): (Vec<_>, Vec<_>) = items
        .map(|(key, genes)| {
            let result = ResultItem {
                key,
                fitness: genes.iter().sum(),
                extra: Vec::new(),
            };
            (WorkItem { key, genes }, result)
        })
        .unzip();
    let reply = wire::encode(&WorkBatch {
        header: Header::new(&run_id),
        spec_hash: 1,
        ticket: 7,
        items: work,
    })
    .unwrap();
    let answer = wire::encode(&ResultBatch {
        header: Header::new(&run_id),
        spec_hash: 1,
        evaluator: "e".into(),
        results,
        declined: Vec::new(),
        mac: 0,
    })
    .unwrap();
    let coordinator = SessionOptions::loopback(vec![endpoint.clone()], vec![])
        .open()
        .await
        .unwrap();
    let (work_key, results_key) = (
        format!("bench/{run_id}/work"),
        format!("bench/{run_id}/results"),
    );
    let queryable = coordinator
        .declare_queryable(&work_key)
        .callback(move |query| {
            let _ = query.reply(query.key_expr().clone(), reply.clone()).wait();
        })
        .await
        .unwrap();
    let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel();
    let received = std::sync::atomic::AtomicU64::new(0);
    let messages = total.div_ceil(prefetch as u64);
    let subscriber = coordinator
        .declare_subscriber(&results_key)
        .callback(move |_| {
            let n = received.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n == messages {
                let _ = done_tx.send(());
            }
        })
        .await
        .unwrap();
    let mut clients = Vec::new();
    for _ in 0..sessions {
        clients.push(
            SessionOptions::loopback(vec![], vec![endpoint.clone()])
                .open()
                .await
                .unwrap(),
        );
    }
    let start = Instant::now();
    let mut tasks = Vec::new();
    for (i, session) in clients.iter().enumerate() {
        let (session, work_key) = (session.clone(), work_key.clone());
        let publisher = session
            .declare_publisher(results_key.clone())
            .await
            .unwrap();
        let (answer, share) = (
            answer.clone(),
            messages / sessions as u64 + u64::from((i as u64) < messages % sessions as u64),
        );
        tasks.push(tokio::spawn(async move {
            for _ in 0..share {
                let replies = session.get(&work_key).payload(vec![0u8; 64]).await.unwrap();
                while let Ok(reply) = replies.recv_async().await {
                    let _ = reply.result().map(|s| s.payload().to_bytes().len());
                }
                publisher.put(answer.clone()).await.unwrap();
            }
        }));
    }
    for task in tasks {
        task.await.unwrap();
    }
    done_rx.recv().await;
    let rate = (messages * prefetch as u64) as f64 / start.elapsed().as_secs_f64();
    drop((queryable, subscriber));
    for session in clients {
        session.close().await.unwrap();
    }
    coordinator.close().await.unwrap();
    rate
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let sessions = args.first().and_then(|a| a.parse().ok()).unwrap_or(8);
    let generations = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(10);
    println!("dispatch capacity, trivial objective, {sessions} evaluator sessions, {generations} batches each");
    println!(
        "{:>10} {:>10} {:>14} {:>14}",
        "batch", "prefetch", "individuals/s", "zenoh alone/s"
    );
    for (batch_size, prefetch) in [
        (1_000, 16),
        (10_000, 64),
        (10_000, 256),
        (50_000, 256),
        (50_000, 1024),
    ] {
        let rate = run(sessions, batch_size, prefetch, generations).await;
        let total = generations * u64::from(batch_size);
        let alone = zenoh_alone(sessions, total, prefetch).await;
        println!("{batch_size:>10} {prefetch:>10} {rate:>14.0} {alone:>14.0}");
    }
}
