//! The routed deployment secured: a `router` with TLS, client certificates (mTLS) and the ACL of
//! README's security section in its own config (`configs/zenoh-router-acl.json5`, where the ACL
//! is enforced in a routed deployment), a coordinator and an evaluator process as its clients with
//! their certificates (`configs/zenoh-router-mtls-*.json5`), an observer session with the
//! observer's certificate that reads the run and tries to inject into it, and sessions without a
//! certificate of the CA, which cannot connect at all. Test certificates come from
//! `scripts/make-test-certs.sh` (needs openssl); every port is a free loopback port.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use zenoh::Wait;

use crate::bus_cluster::{coordinator_with, evaluator_with, finish, outcome, router_with, Proc};
use crate::bus_common::{free_endpoint, within, Pki};
use crate::processes::poll_until;
use dlga::bus::status::{CounterView, StatusView};
use dlga::bus::wire::{self, spec_hash, Header, ItemKey, ResultBatch, ResultItem, SpecReply};
use dlga::bus::SessionOptions;

const T: Duration = Duration::from_secs(120);
const RUN: &str = "acl-routed";
/// Short, as in the other tests over `tls/`: zenoh-link-tls 1.10.2 reads and writes one rustls
/// connection from two tasks at once (Zenoh issue 2557), so now and then a busy TLS link fails or
/// a process using it crashes (docs/design.md, "Known limit: Zenoh's TLS link").
const GENERATIONS: u64 = 40;

/// A client session of the router at `endpoint` with the client config `config`.
async fn client(config: &Path, endpoint: &str) -> zenoh::Session {
    SessionOptions {
        listen: Vec::new(),
        connect: vec![endpoint.to_string()],
        zenoh_config: Some(config.to_path_buf()),
        multicast_scouting: Some(false),
    }
    .open()
    .await
    .unwrap_or_else(|e| panic!("{}: {e}", config.display()))
}

/// The run's spec hash, read over the bus as a dashboard does (the ACL lets observers query the
/// spec); asks again until the coordinator answers.
async fn spec_hash_of_run(session: &zenoh::Session) -> u64 {
    within("the spec to be served", T, async {
        loop {
            let replies = session
                .get(format!("dlga/{RUN}/spec"))
                .timeout(Duration::from_secs(5))
                .await
                .expect("send a spec query");
            while let Ok(reply) = replies.recv_async().await {
                let Ok(sample) = reply.result() else { continue };
                if let Ok(spec) = wire::decode::<SpecReply>(&sample.payload().to_bytes()) {
                    return spec_hash(&spec.text);
                }
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
}

/// Puts made-up fitness values for every item of every generation of the run on the results
/// key, as an evaluator `name` would, each followed by bytes that are no result batch, until
/// `stop`: whatever of it reaches the coordinator is counted (see [`forged_counted`]).
fn spawn_forger(
    session: zenoh::Session,
    name: &str,
    hash: u64,
    stop: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<()> {
    let name = name.to_string();
    tokio::spawn(async move {
        'forging: loop {
            for generation in 0..GENERATIONS {
                let batch = ResultBatch {
                    header: Header::new(RUN),
                    spec_hash: hash,
                    evaluator: name.clone(),
                    results: (0..4)
                        .flat_map(|island| {
                            (0..20).map(move |index| ResultItem {
                                key: ItemKey {
                                    island,
                                    generation,
                                    index,
                                },
                                fitness: -1e9,
                                extra: Vec::new(),
                            })
                        })
                        .collect(),
                    declined: Vec::new(),
                    mac: 0,
                };
                let payload = wire::encode(&batch).expect("encode");
                let key = format!("dlga/{RUN}/results");
                let _ = session.put(&key, payload).await;
                let _ = session.put(&key, b"not a result batch".to_vec()).await;
                if stop.load(Ordering::Relaxed) {
                    break 'forging;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
    })
}

/// The first status that the coordinator published at `generation` or later; fails at once,
/// saying so, if the evaluator process has ended.
async fn status_from(
    statuses: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    generation: u64,
    evaluator: &mut Proc,
) -> StatusView {
    within(&format!("a status of generation {generation}"), T, async {
        let mut check = tokio::time::interval(Duration::from_millis(200));
        loop {
            let sample = tokio::select! {
                sample = statuses.recv_async() => sample.expect("the status subscriber"),
                _ = check.tick() => {
                    if let Some(status) = evaluator.0.try_wait().unwrap() {
                        panic!("the evaluator process ended ({status}); a SIGSEGV is Zenoh's TLS link race (docs/design.md)");
                    }
                    continue;
                }
            };
            let status: StatusView =
                serde_json::from_slice(&sample.payload().to_bytes()).expect("a status");
            if status
                .ga
                .as_ref()
                .and_then(|ga| ga.generation)
                .is_some_and(|g| g >= generation)
            {
                return status;
            }
        }
    })
    .await
}

/// Waits for the coordinator to end with success, failing at once, saying so, if the evaluator
/// process (the only one computing) has ended first.
fn finish_beside(mut coordinator: Proc, evaluator: &mut Proc) {
    let mut status = None;
    poll_until("the coordinator to end", Duration::from_secs(300), || {
        if let Some(ended) = evaluator.0.try_wait().unwrap() {
            panic!("the evaluator process ended ({ended}) before the run; a SIGSEGV is Zenoh's TLS link race (docs/design.md)");
        }
        status = coordinator.0.try_wait().unwrap();
        status.is_some()
    });
    let status = status.expect("polled until it ended");
    assert!(status.success(), "coordinator exit status {status:?}");
}

/// The counters that the forgeries move and the honest evaluator never does: `rejected` (the
/// bytes that are no batch) and `not_leased` (open items nobody was leased; the evaluator returns
/// only items it was leased). The forged batches also count as `stale` or `not_holder`, but those
/// the evaluator can move too when Zenoh's TLS link race drops its link and it comes back with
/// items re-issued meanwhile (docs/design.md), so they are only shown.
fn forged_counted(c: &CounterView) -> u64 {
    c.rejected + c.not_leased
}

#[test]
#[ignore = "system test (processes, security handshakes): .ci/run runs it with --ignored"]
fn the_routers_acl_serves_the_run_exactly_and_keeps_observers_and_strangers_out() {
    // Off unless asked for: through a router every message crosses two TLS links, and
    // zenoh-link-tls 1.10.2 reads and writes one rustls connection from two tasks
    // (eclipse-zenoh/zenoh#2557), so a process using tls/ crashes now and then (2 runs in 14);
    // run in CI, the test would fail CI at random for a bug that is not ours.
    if std::env::var_os("DLGA_TLS_ROUTER_TEST").is_none() {
        eprintln!(
            "skipped: the router's ACL over mTLS meets Zenoh's TLS bug (eclipse-zenoh/zenoh#2557) \
             now and then; run it with DLGA_TLS_ROUTER_TEST=1"
        );
        return;
    }
    let pki = Pki::new();
    let tmp = tempfile::tempdir().unwrap();
    let local = tmp.path().join("local");
    finish(coordinator_with(
        &local,
        &["--listen", &free_endpoint()],
        "acl-local",
        2,
        GENERATIONS,
        &[],
        Stdio::inherit(),
    ));

    // README's commands: the router with mTLS and the ACL, its clients with their certificates.
    let endpoint = free_endpoint().replacen("tcp/", "tls/", 1);
    let router_config = pki.example("zenoh-router-acl.json5", "router.json5", &[]);
    let router_config = router_config.to_str().unwrap();
    let _router = router_with(
        &["--zenoh-config", router_config, "--listen", &endpoint],
        &endpoint,
    );
    let coordinator_config = pki.example(
        "zenoh-router-mtls-coordinator.json5",
        "coordinator.json5",
        &[],
    );
    let evaluator_config = pki.example("zenoh-router-mtls-evaluator.json5", "evaluator.json5", &[]);
    let as_observer = [
        ("/evaluator.key", "/observer.key"),
        ("/evaluator.pem", "/observer.pem"),
    ];
    let observer_config = pki.example(
        "zenoh-router-mtls-evaluator.json5",
        "observer.json5",
        &as_observer,
    );

    // Strangers cannot connect at all: an evaluator without a client certificate (it trusts the
    // router's CA, so only the missing certificate can fail it) and one with a certificate of
    // another CA stop at once, refused during the handshake (the TLS alert is in Zenoh's warning).
    let no_certificate = pki.write(
        "no-certificate.json5",
        &format!(
            "{{ mode: \"client\", transport: {{ link: {{ tls: {{ root_ca_certificate: \"{}\", enable_mtls: false }} }} }} }}",
            pki.certs().join("ca.pem").display()
        ),
    );
    let rogue = pki.example(
        "zenoh-router-mtls-evaluator.json5",
        "rogue.json5",
        &[
            ("/evaluator.key", "/rogue.key"),
            ("/evaluator.pem", "/rogue.pem"),
        ],
    );
    for (config, alert) in [
        (&no_certificate, "CertificateRequired"),
        (&rogue, "UnknownCA"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .arg("--zenoh-config")
            .arg(config)
            .args(["--connect", &endpoint, "--run-id", RUN])
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success()
                && stderr.contains("as a client of a router")
                && stderr.contains(alert),
            "{}: {stderr}",
            config.display()
        );
    }

    let routed = tmp.path().join("routed");
    let coordinator = coordinator_with(
        &routed,
        &[
            "--zenoh-config",
            coordinator_config.to_str().unwrap(),
            "--connect",
            &endpoint,
        ],
        RUN,
        0,
        GENERATIONS,
        &[],
        Stdio::inherit(),
    );

    let runtime = tokio::runtime::Runtime::new().unwrap();
    // The observer reads the status and the spec, and tries everything else before the
    // evaluator comes: queryables on work and spec that would answer its queries, an evaluator's
    // token, and forged results.
    let asked = Arc::new(AtomicUsize::new(0));
    let stop_observer = Arc::new(AtomicBool::new(false));
    let (observer, statuses, hash, queryables, token, forger) = runtime.block_on(async {
        let observer = client(&observer_config, &endpoint).await;
        let statuses = observer
            .declare_subscriber(format!("dlga/{RUN}/status"))
            .await
            .unwrap();
        let hash = spec_hash_of_run(&observer).await;
        let mut queryables = Vec::new();
        for kind in ["work", "spec"] {
            let asked = asked.clone();
            let queryable = observer
                .declare_queryable(format!("dlga/{RUN}/{kind}"))
                .callback(move |query| {
                    asked.fetch_add(1, Ordering::Relaxed);
                    let _ = query.reply(query.key_expr().clone(), vec![0u8; 16]).wait();
                })
                .await
                .unwrap();
            queryables.push(queryable);
        }
        let token = observer
            .liveliness()
            .declare_token(format!("dlga/{RUN}/evaluators/observer"))
            .await
            .unwrap();
        let forger = spawn_forger(observer.clone(), "observer", hash, stop_observer.clone());
        (observer, statuses, hash, queryables, token, forger)
    });
    let mut evaluator = evaluator_with(
        &endpoint,
        RUN,
        &["--zenoh-config", evaluator_config.to_str().unwrap()],
        Stdio::inherit(),
    );

    runtime.block_on(async {
        status_from(&statuses, 10, &mut evaluator).await;
        stop_observer.store(true, Ordering::Relaxed);
        forger.await.unwrap();
        // Its last forgeries were sent before this generation began; none was counted, and its
        // token does not count as an evaluator.
        let status = status_from(&statuses, 13, &mut evaluator).await;
        assert_eq!(forged_counted(&status.counters), 0, "{:?}", status.counters);
        assert_eq!(
            status.evaluators, 1,
            "only the evaluator process is counted"
        );

        // The control: the same forgeries from a session with the evaluator's certificate pass
        // the router and are counted (and refused: the result below is still exact).
        let control = client(&evaluator_config, &endpoint).await;
        let stop = Arc::new(AtomicBool::new(false));
        let forger = spawn_forger(control.clone(), "control", hash, stop.clone());
        within("the control's forgeries to be counted", T, async {
            while forged_counted(&status_from(&statuses, 0, &mut evaluator).await.counters) == 0 {}
        })
        .await;
        stop.store(true, Ordering::Relaxed);
        forger.await.unwrap();
        control.close().await.unwrap();
    });
    // Undeclared before the run ends, so that no status waits for a reader.
    drop(statuses);

    finish_beside(coordinator, &mut evaluator);
    assert_eq!(
        outcome(&routed),
        outcome(&local),
        "the routed run's result.json and history.csv are the in-process run's"
    );
    assert_eq!(
        asked.load(Ordering::Relaxed),
        0,
        "the observer's queryables on work and spec were never asked"
    );
    runtime.block_on(async {
        drop((queryables, token));
        observer.close().await.unwrap();
    });
}
