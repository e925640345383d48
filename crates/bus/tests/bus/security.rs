//! Security of the bus with the example configs of `configs/` over real Zenoh sessions on
//! loopback (peer mode, no multicast, free ports): test certificates from
//! `scripts/make-test-certs.sh` (needs openssl), a coordinator listening with mutual TLS or
//! user/password, and evaluators with and without valid credentials.
//!
//! A session without valid credentials must neither join (the coordinator never counts its
//! liveliness token) nor inject fitness (its forged results never reach the dispatcher). Where
//! possible that is shown without waiting for something not to happen: a session told to give up
//! when its connection fails (`connect/exit_on_failure`) must fail to open at all. Then the same
//! credentials in a session that keeps retrying forge results and a token while a legitimate
//! evaluator computes a batch, which must come out exact with nothing counted from the forger; a
//! forger with valid credentials (the control) shows that such forgeries would be counted.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::bus_common::{batch, builder, direct, free_endpoint, wait_until, within, Pki, SPEC};
use dlga_bus::wire::{self, spec_hash, Header, ItemKey, ResultBatch, ResultItem};
use dlga_bus::{
    BusMonitor, CoordinatorOptions, EvaluatorNode, EvaluatorOptions, SessionOptions, ZenohEvaluator,
};
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};

const T: Duration = Duration::from_secs(60);

/// Opens a session from a config file (or none) with explicit endpoints and no multicast.
/// `fail_fast`: one attempt per connect endpoint and an error if none connects, instead of
/// Zenoh's default for peers (return at once and keep retrying in the background).
async fn open(
    config: Option<&Path>,
    listen: Option<&str>,
    connect: Option<&str>,
    fail_fast: bool,
) -> Result<zenoh::Session, String> {
    let options = SessionOptions {
        listen: listen.into_iter().map(String::from).collect(),
        connect: connect.into_iter().map(String::from).collect(),
        zenoh_config: config.map(Path::to_path_buf),
        multicast_scouting: Some(false),
    };
    let mut config = options.to_config().map_err(|e| e.to_string())?;
    if fail_fast {
        for (key, value) in [
            ("connect/timeout_ms", "0"),
            ("connect/exit_on_failure", "true"),
        ] {
            config
                .insert_json5(key, value)
                .expect("a valid Zenoh setting");
        }
    }
    zenoh::open(config).await.map_err(|e| e.to_string())
}

struct Coordinator {
    ev: Arc<Mutex<ZenohEvaluator>>,
    monitor: BusMonitor,
    /// The coordinator's endpoint, `tls/127.0.0.1:PORT` or `tcp/...`.
    endpoint: String,
    run: String,
}

impl Coordinator {
    async fn start(config: &Path, scheme: &str, run: &str) -> Self {
        let endpoint = free_endpoint().replacen("tcp/", scheme, 1);
        let session = open(Some(config), Some(&endpoint), None, false)
            .await
            .unwrap_or_else(|e| panic!("the coordinator cannot listen on {endpoint}: {e}"));
        let ev = ZenohEvaluator::start(session, CoordinatorOptions::new(run, SPEC, 3))
            .await
            .expect("start the coordinator");
        let monitor = ev.monitor();
        Self {
            ev: Arc::new(Mutex::new(ev)),
            monitor,
            endpoint,
            run: run.to_string(),
        }
    }

    /// The same endpoint over another link protocol (same port).
    fn endpoint_as(&self, scheme: &str) -> String {
        let (_, address) = self.endpoint.split_once('/').expect("proto/address");
        format!("{scheme}{address}")
    }

    async fn evaluate(&self, requests: Vec<EvalRequest>) -> Vec<f64> {
        let ev = self.ev.clone();
        within(
            "the batch to complete",
            T,
            crate::bus_common::on_a_thread(move || ev.lock().unwrap().evaluate_batch(&requests)),
        )
        .await
        .expect("evaluate_batch panicked")
    }

    /// An evaluator node on `session`; returns once the coordinator counts it.
    async fn join(&self, session: zenoh::Session) -> EvaluatorNode {
        let before = self.monitor.evaluators();
        let node = EvaluatorNode::start(session, EvaluatorOptions::new(&self.run, 1), builder(0))
            .await
            .expect("start an evaluator node");
        wait_until("the coordinator to count the evaluator", T, || {
            self.monitor.evaluators() == before + 1
        })
        .await;
        node
    }
}

/// A forged result batch: an absurd fitness for the first `n` items of generation `generation`.
fn forged(run: &str, generation: u64, n: u32) -> Vec<u8> {
    wire::encode(&ResultBatch {
        header: Header::new(run),
        spec_hash: spec_hash(SPEC),
        evaluator: "forger".into(),
        results: (0..n)
            .map(|index| ResultItem {
                key: ItemKey {
                    island: index % 4,
                    generation,
                    index,
                },
                fitness: -1e9,
                extra: Vec::new(),
            })
            .collect(),
        declined: Vec::new(),
        mac: 0,
    })
    .expect("encode")
}

/// Forges results for `generation` and an evaluator token from `session` until stopped.
fn spawn_forger(
    session: zenoh::Session,
    run: &str,
    generation: u64,
    stop: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<()> {
    let run = run.to_string();
    tokio::spawn(async move {
        let _token = session
            .liveliness()
            .declare_token(format!("dlga/{run}/evaluators/forger"))
            .await
            .expect("declare a token (locally: the session exists)");
        let payload = forged(&run, generation, 40);
        while !stop.load(Ordering::Relaxed) {
            let _ = session
                .put(format!("dlga/{run}/results"), payload.clone())
                .await;
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let _ = session.close().await;
    })
}

/// Asserts that a session that gives up on failure cannot open with `rogue`, and that the
/// error says `reason`: refused by the other side, not failed for a typo in the test's config.
async fn assert_refused(rogue: Option<&Path>, endpoint: &str, reason: &str) {
    match open(rogue, None, Some(endpoint), true).await {
        Ok(_) => panic!("{rogue:?}: a session with these credentials connected to {endpoint}"),
        Err(e) => assert!(
            e.contains(reason),
            "{rogue:?}: refused, but not with {reason:?}: {e}"
        ),
    }
}

/// The common negative case: `rogue` (a config file or none, and the endpoint it uses) can
/// neither open a session that gives up on failure (refused with `reason`), nor, retrying in
/// the background, join or inject fitness while a legitimate evaluator (`good`) computes.
async fn rogue_can_neither_join_nor_inject(
    coordinator: &Coordinator,
    rogue: Option<&Path>,
    rogue_endpoint: &str,
    reason: &str,
    good: &Path,
) {
    assert_refused(rogue, rogue_endpoint, reason).await;

    let retrying = open(rogue, None, Some(rogue_endpoint), false)
        .await
        .expect("a peer that retries in the background opens without a connection");
    let stop = Arc::new(AtomicBool::new(false));
    let forger = spawn_forger(retrying, &coordinator.run, 0, stop.clone());

    let session = open(Some(good), None, Some(&coordinator.endpoint), true)
        .await
        .expect("the legitimate evaluator connects");
    let node = coordinator.join(session).await;
    let requests = batch(0, 60);
    let got = coordinator.evaluate(requests.clone()).await;
    stop.store(true, Ordering::Relaxed);
    forger.await.unwrap();

    assert_eq!(got, direct(&requests), "every fitness is the true one");
    let counters = coordinator.monitor.counters();
    assert_eq!(counters.results, 60);
    assert_eq!(counters.duplicates, 0, "no forged copy of a batch item");
    assert_eq!(
        counters.stale, 0,
        "no forged result arrived before the batch"
    );
    assert_eq!(counters.rejected, 0);
    assert_eq!(
        coordinator.monitor.evaluators(),
        1,
        "only the legitimate evaluator is counted"
    );
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn mtls_evaluator_with_a_ca_signed_certificate_joins_and_computes() {
    let pki = Pki::new();
    let c = Coordinator::start(
        &pki.example("zenoh-mtls-coordinator.json5", "coordinator.json5", &[]),
        "tls/",
        "mtls",
    )
    .await;
    let good = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    let session = open(Some(&good), None, Some(&c.endpoint), true)
        .await
        .expect("an evaluator with a CA-signed certificate connects");
    let node = c.join(session).await;
    let requests = batch(0, 60);
    assert_eq!(c.evaluate(requests.clone()).await, direct(&requests));
    assert_eq!(c.monitor.counters().results, 60);

    // The control for the negative tests: results forged by a session with valid credentials
    // do reach the dispatcher (here as stale: generation 9 is not open).
    let forger = open(Some(&good), None, Some(&c.endpoint), true)
        .await
        .expect("a second session with the valid certificate connects");
    let stop = Arc::new(AtomicBool::new(false));
    let task = spawn_forger(forger, &c.run, 9, stop.clone());
    wait_until("forged results from a connected session", T, || {
        c.monitor.counters().stale > 0
    })
    .await;
    stop.store(true, Ordering::Relaxed);
    task.await.unwrap();
    node.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn mtls_refuses_a_session_without_a_client_certificate() {
    let pki = Pki::new();
    let c = Coordinator::start(
        &pki.example("zenoh-mtls-coordinator.json5", "coordinator.json5", &[]),
        "tls/",
        "nocert",
    )
    .await;
    // It trusts the coordinator's CA, so only the missing client certificate can fail it.
    let rogue = pki.write(
        "no-client-cert.json5",
        &format!(
            "{{ listen: {{ endpoints: [] }}, transport: {{ link: {{ tls: {{ root_ca_certificate: \"{}\", enable_mtls: false }} }} }} }}",
            pki.certs().join("ca.pem").display()
        ),
    );
    let good = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    rogue_can_neither_join_nor_inject(&c, Some(&rogue), &c.endpoint, "CertificateRequired", &good)
        .await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn mtls_refuses_a_certificate_of_another_ca() {
    let pki = Pki::new();
    let c = Coordinator::start(
        &pki.example("zenoh-mtls-coordinator.json5", "coordinator.json5", &[]),
        "tls/",
        "rogueca",
    )
    .await;
    // The evaluator's config with the rogue CA's client certificate: it still trusts the
    // coordinator, so only the coordinator's check of the client can fail it.
    let rogue = pki.example(
        "zenoh-mtls-evaluator.json5",
        "rogue.json5",
        &[
            ("/evaluator.key", "/rogue.key"),
            ("/evaluator.pem", "/rogue.pem"),
        ],
    );
    let good = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    rogue_can_neither_join_nor_inject(&c, Some(&rogue), &c.endpoint, "UnknownCA", &good).await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn plain_tcp_to_the_tls_port_is_refused() {
    let pki = Pki::new();
    let c = Coordinator::start(
        &pki.example("zenoh-mtls-coordinator.json5", "coordinator.json5", &[]),
        "tls/",
        "plain",
    )
    .await;
    let good = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    let tcp = c.endpoint_as("tcp/");
    // The TLS side reads Zenoh's first message as a broken handshake and hangs up.
    rogue_can_neither_join_nor_inject(&c, None, &tcp, "early eof", &good).await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn user_password_admits_the_right_password_only() {
    let pki = Pki::new();
    std::fs::write(
        pki.certs().join("credentials.txt"),
        "evaluator:right-password\n",
    )
    .unwrap();
    let c = Coordinator::start(
        &pki.example("zenoh-usrpwd-coordinator.json5", "coordinator.json5", &[]),
        "tcp/",
        "usrpwd",
    )
    .await;
    let good = pki.example(
        "zenoh-usrpwd-evaluator.json5",
        "evaluator.json5",
        &[("\"change-me\"", "\"right-password\"")],
    );
    let wrong = pki.write(
        "wrong-password.json5",
        "{ listen: { endpoints: [] }, transport: { auth: { usrpwd: { user: \"evaluator\", password: \"wrong-password\" } } } }",
    );
    let unknown = pki.write(
        "unknown-user.json5",
        "{ listen: { endpoints: [] }, transport: { auth: { usrpwd: { user: \"mallory\", password: \"right-password\" } } } }",
    );
    // The coordinator closes the handshake when the password's HMAC or the user is wrong, and at
    // once when a session offers no user/password at all.
    for rogue in [Some(unknown.as_path()), None] {
        assert_refused(rogue, &c.endpoint, "Received a close message").await;
    }
    // The full check (no join, no injection) for the wrong password; the right one joins.
    rogue_can_neither_join_nor_inject(
        &c,
        Some(&wrong),
        &c.endpoint,
        "Received a close message",
        &good,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
async fn acl_example_admits_evaluators_and_keeps_observers_from_injecting() {
    let pki = Pki::new();
    let c = Coordinator::start(
        &pki.example("zenoh-acl-coordinator.json5", "coordinator.json5", &[]),
        "tls/",
        "acl",
    )
    .await;
    // An observer holds a valid certificate, so it connects; the ACL lets it read the status
    // and drops anything else it sends (its forged results and its evaluator token).
    let observer = pki.example(
        "zenoh-mtls-evaluator.json5",
        "observer.json5",
        &[
            ("/evaluator.key", "/observer.key"),
            ("/evaluator.pem", "/observer.pem"),
        ],
    );
    let watcher = open(Some(&observer), None, Some(&c.endpoint), true)
        .await
        .expect("an observer with a valid certificate connects");
    let status = watcher
        .declare_subscriber(format!("dlga/{}/status", c.run))
        .await
        .unwrap();
    let good = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    let forger = open(Some(&observer), None, Some(&c.endpoint), true)
        .await
        .expect("a second observer session connects");
    let stop = Arc::new(AtomicBool::new(false));
    let task = spawn_forger(forger, &c.run, 0, stop.clone());

    let session = open(Some(&good), None, Some(&c.endpoint), true)
        .await
        .expect("the evaluator connects");
    let node = c.join(session.clone()).await;
    let requests = batch(0, 60);
    assert_eq!(c.evaluate(requests.clone()).await, direct(&requests));
    // An evaluator may ask which runs there are (an evaluator without --run-id does).
    let runs = dlga_bus::discovery::runs_on_bus(&session, Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(runs, vec![c.run.clone()]);
    c.ev.lock()
        .unwrap()
        .publish_status(serde_json::json!({"generation": 1}));
    within("the observer to read a status", T, async {
        loop {
            let sample = status.recv_async().await.unwrap();
            let v: serde_json::Value =
                serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
            if v["ga"]["generation"] == 1 {
                break;
            }
        }
    })
    .await;
    stop.store(true, Ordering::Relaxed);
    task.await.unwrap();
    let counters = c.monitor.counters();
    assert_eq!(counters.results, 60);
    assert_eq!(
        (counters.duplicates, counters.stale, counters.rejected),
        (0, 0, 0)
    );
    assert_eq!(c.monitor.evaluators(), 1, "the observer's token is dropped");
    node.stop().await;
}
