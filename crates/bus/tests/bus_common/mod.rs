//! Helpers shared by the Zenoh bus tests: a small test problem, loopback sessions on free ports,
//! waiting on a condition with a timeout (never a bare sleep), and test certificates with the
//! example configs pointed at them.

#![allow(dead_code)] // each test binary uses its own subset of these helpers

use std::future::Future;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dlga_bus::{EvaluatorNode, ProblemBuilder, SessionOptions, ZenohEvaluator};
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga_ga::problem::{Problem, Variable};

pub const SPEC: &str = "# test problem\n[problem]\nkind = \"sphere-test\"\ndimension = 3\n";

/// A shifted sphere with a little busy work, so that items take measurable time.
pub struct TestProblem {
    variables: Vec<Variable>,
    spin: u32,
}

impl TestProblem {
    pub fn new(spin: u32) -> Self {
        let variables = (0..3)
            .map(|i| Variable {
                name: format!("x{i}"),
                lower: -5.0,
                upper: 5.0,
                integer: false,
            })
            .collect();
        Self { variables, spin }
    }
}

impl Problem for TestProblem {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        let mut acc = 0.0f64;
        for k in 0..self.spin {
            acc = (acc + f64::from(k)).sqrt();
        }
        let f: f64 = genes.iter().map(|g| (g - 0.3).powi(2)).sum();
        // acc is always finite; it only keeps the loop from being optimised away.
        f + acc * 0.0
    }
}

/// The builder evaluators use: it accepts only the test spec.
pub fn builder(spin: u32) -> ProblemBuilder {
    Arc::new(move |text: &str| {
        if text.contains("sphere-test") {
            Ok(Arc::new(TestProblem::new(spin)) as Arc<dyn Problem>)
        } else {
            Err("not the test spec".into())
        }
    })
}

/// A batch of `n` genomes for `generation`, deterministic.
pub fn batch(generation: u64, n: u32) -> Vec<EvalRequest> {
    (0..n)
        .map(|i| {
            let t = f64::from(i) + generation as f64 * 0.37;
            EvalRequest {
                island: i % 4,
                generation,
                index: i,
                genes: vec![t.sin() * 4.0, (t * 0.7).cos() * 3.0, t % 5.0 - 2.5],
            }
        })
        .collect()
}

pub fn direct(requests: &[EvalRequest]) -> Vec<f64> {
    let p = TestProblem::new(0);
    requests.iter().map(|r| p.evaluate(&r.genes)).collect()
}

/// A TCP endpoint on 127.0.0.1 with a port that was free a moment ago.
pub fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind a free port");
    let port = listener.local_addr().expect("local address").port();
    format!("tcp/127.0.0.1:{port}")
}

pub async fn listener_session(endpoint: &str) -> zenoh::Session {
    SessionOptions::loopback(vec![endpoint.to_string()], vec![])
        .open()
        .await
        .expect("open the listening session")
}

pub async fn client_session(endpoint: &str) -> zenoh::Session {
    SessionOptions::loopback(vec![], vec![endpoint.to_string()])
        .open()
        .await
        .expect("open a connecting session")
}

/// Polls `cond` until it holds, failing the test after `timeout`.
pub async fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Runs a future with a deadline, failing the test with `what` if it passes.
pub async fn within<T>(what: &str, timeout: Duration, f: impl Future<Output = T>) -> T {
    tokio::time::timeout(timeout, f)
        .await
        .unwrap_or_else(|_| panic!("timed out after {timeout:?}: {what}"))
}

/// Queries the work key `key` with `payload` (as an evaluator does: every queryable, no
/// consolidation, 5 s at most) and returns the replies.
pub async fn ask_for_work(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
) -> zenoh::handlers::FifoChannelHandler<zenoh::query::Reply> {
    session
        .get(key)
        .payload(payload)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(5))
        .await
        .expect("send a work query")
}

/// Fails the test if `node` has given up (its fatal reason is already there).
pub async fn assert_not_given_up(node: &EvaluatorNode) {
    if let Ok(reason) = tokio::time::timeout(Duration::ZERO, node.fatal()).await {
        panic!("the evaluator gave up: {reason}");
    }
}

/// Evaluates on a blocking thread (evaluate_batch blocks until every result is in), failing the
/// test if the batch takes longer than two minutes.
pub async fn evaluate(ev: Arc<Mutex<ZenohEvaluator>>, requests: Vec<EvalRequest>) -> Vec<f64> {
    within(
        "the batch to complete",
        Duration::from_secs(120),
        on_a_thread(move || ev.lock().unwrap().evaluate_batch(&requests)),
    )
    .await
    .expect("evaluate_batch panicked")
}

/// Runs `f` on a thread of its own and returns its result when it ends (an error if it
/// panicked). Not tokio's blocking pool: a test runtime waits for its blocking tasks when it is
/// dropped, so a test whose blocking call never returns would hang after its deadline instead of
/// failing with the deadline's message (seen when a soak's test binary met evaluator binaries of
/// another protocol version).
pub fn on_a_thread<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> tokio::sync::oneshot::Receiver<T> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx
}

/// The generation of the last checkpoint a coordinator wrote into `dir`, if any yet (of a run of
/// one objective or of several). The file holds the extents of the cache and history files it
/// counts on (two numbers each), then the checkpoint.
pub fn checkpoint_generation(dir: &std::path::Path) -> Option<u64> {
    let bytes = std::fs::read(dir.join("checkpoint.bin")).ok()?;
    let config = bincode::config::standard();
    type Extent = ((u64, u64), (u64, u64));
    match bincode::serde::decode_from_slice::<(Extent, dlga_ga::Checkpoint), _>(&bytes, config) {
        Ok(((_, checkpoint), _)) => Some(checkpoint.generation),
        Err(_) => bincode::serde::decode_from_slice::<(Extent, dlga_ga::ParetoCheckpoint), _>(
            &bytes, config,
        )
        .ok()
        .map(|((_, checkpoint), _)| checkpoint.generation),
    }
}

/// The repository's root: the crate that includes these helpers is either at the root or in
/// `crates/`.
fn repository() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .find(|dir| dir.join("scripts/make-test-certs.sh").is_file())
        .expect("the repository's scripts/ above the crate")
}

/// Test certificates and configs in a temporary directory, removed when the test ends.
pub struct Pki {
    dir: tempfile::TempDir,
}

impl Pki {
    pub fn new() -> Self {
        Self::with(&[])
    }

    /// The PKI with further options of the script (e.g. `--expiring 10`).
    pub fn with(options: &[&str]) -> Self {
        let dir = tempfile::tempdir().expect("create a temporary directory");
        let script = repository().join("scripts/make-test-certs.sh");
        let out = Command::new("bash")
            .arg(&script)
            .arg(dir.path().join("certs"))
            .args(options)
            .output()
            .unwrap_or_else(|e| panic!("cannot run bash {}: {e}", script.display()));
        assert!(
            out.status.success(),
            "{} failed; it needs openssl (apt-get install openssl):\n{}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        Self { dir }
    }

    pub fn certs(&self) -> PathBuf {
        self.dir.path().join("certs")
    }

    /// An example config of `configs/`, its relative `certs/...` paths pointed at this PKI, with
    /// `edits` (from, to) applied, saved as `save_as`: the file a user would write, so that the
    /// examples themselves are what is tested.
    pub fn example(&self, name: &str, save_as: &str, edits: &[(&str, &str)]) -> PathBuf {
        let source = repository().join("configs").join(name);
        let mut text = std::fs::read_to_string(&source)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", source.display()));
        let certs = format!("\"{}/", self.certs().display());
        text = text.replace("\"certs/", &certs);
        for (from, to) in edits {
            assert!(text.contains(from), "{name} has no {from:?} to replace");
            text = text.replace(from, to);
        }
        self.write(save_as, &text)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.dir.path().join(name);
        std::fs::write(&path, text).expect("write a config");
        path
    }
}
