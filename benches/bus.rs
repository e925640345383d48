//! Dispatch capacity: individuals per second through the coordinator with a trivial objective
//! and 8 evaluator sessions on loopback, for a few batch and prefetch sizes.
//!
//! `cargo bench --bench bus` (release build). Arguments: `[SESSIONS] [GENERATIONS]`.
//! Everything runs in this one process, so on a 2-core machine the coordinator and the eight
//! evaluators share two cores; a figure here is a lower bound of what one coordinator handles.

use std::sync::Arc;
use std::time::Instant;

use dlga::bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, ProblemBuilder, SessionOptions,
    ZenohEvaluator,
};
use dlga::ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga::problem::{Problem, Variable};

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
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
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

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let sessions = args.first().and_then(|a| a.parse().ok()).unwrap_or(8);
    let generations = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(10);
    println!("dispatch capacity, trivial objective, {sessions} evaluator sessions, {generations} batches each");
    println!("{:>10} {:>10} {:>14}", "batch", "prefetch", "individuals/s");
    for (batch_size, prefetch) in [
        (1_000, 16),
        (10_000, 64),
        (10_000, 256),
        (50_000, 256),
        (50_000, 1024),
    ] {
        let rate = run(sessions, batch_size, prefetch, generations).await;
        println!("{batch_size:>10} {prefetch:>10} {rate:>14.0}");
    }
}
