//! Coordinator and evaluator processes on loopback: the result of a small optimisation is the
//! same, bit for bit, in-process, with one remote evaluator and with two, when the coordinator is
//! frozen (SIGSTOP) for longer than the evaluator's query timeout, and when every process is a
//! client of a router that is killed and started again mid-run. (SIGKILL of an
//! evaluator mid-run is in `bus_process.rs`, where the kill can be timed against the counters.)

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::bus_common::{checkpoint_generation, client_session, free_endpoint};
use crate::processes::{poll_until, signal};

/// A child process killed if the test ends early.
pub(crate) struct Proc(pub(crate) Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn evaluator(endpoint: &str, run_id: &str) -> Proc {
    evaluator_with(endpoint, run_id, &[], Stdio::inherit())
}

pub(crate) fn evaluator_with(endpoint: &str, run_id: &str, extra: &[&str], stderr: Stdio) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .args(["--connect", endpoint, "--run-id", run_id, "--threads", "1"])
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("start the evaluator binary"),
    )
}

fn coordinator(out: &Path, endpoint: &str, run_id: &str, local: usize) -> Proc {
    coordinator_for(out, &["--listen", endpoint], run_id, local, 30)
}

/// A coordinator of `generations` of the Rastrigin project, on the bus that `bus` (command-line
/// arguments) gives it.
fn coordinator_for(out: &Path, bus: &[&str], run_id: &str, local: usize, generations: u64) -> Proc {
    coordinator_with(out, bus, run_id, local, generations, &[], Stdio::inherit())
}

/// The same with `extra` arguments and the coordinator's stderr going to `stderr`.
pub(crate) fn coordinator_with(
    out: &Path,
    bus: &[&str],
    run_id: &str,
    local: usize,
    generations: u64,
    extra: &[&str],
    stderr: Stdio,
) -> Proc {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/rastrigin.toml");
    Proc(
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["--config", config, "--quiet", "--run-id", run_id])
            .args(["--generations", &generations.to_string()])
            .args(bus)
            .args(["--local-evaluators", &local.to_string()])
            .args(extra)
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("start the coordinator binary"),
    )
}

/// result.json without the wall time, and history.csv.
pub(crate) fn outcome(dir: &Path) -> (serde_json::Value, String) {
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("wall_time_s");
    (
        json,
        std::fs::read_to_string(dir.join("history.csv")).unwrap(),
    )
}

/// Waits for a coordinator to end (a hung run fails the test instead of hanging it).
pub(crate) fn finish(mut p: Proc) {
    let mut status = None;
    poll_until("the coordinator to end", Duration::from_secs(300), || {
        status = p.0.try_wait().unwrap();
        status.is_some()
    });
    let status = status.expect("polled until it ended");
    assert!(status.success(), "coordinator exit status {status:?}");
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn result_is_the_same_in_process_and_with_one_or_two_evaluators() {
    let tmp = tempfile::tempdir().unwrap();

    let local = tmp.path().join("local");
    finish(coordinator(&local, &free_endpoint(), "c0", 2));

    let one = tmp.path().join("one");
    let endpoint = free_endpoint();
    let c = coordinator(&one, &endpoint, "c1", 0);
    let _e = evaluator(&endpoint, "c1");
    finish(c);

    let two = tmp.path().join("two");
    let endpoint = free_endpoint();
    let c = coordinator(&two, &endpoint, "c2", 0);
    let _a = evaluator(&endpoint, "c2");
    let _b = evaluator(&endpoint, "c2");
    finish(c);

    let reference = outcome(&local);
    assert_eq!(outcome(&one), reference, "one remote evaluator");
    assert_eq!(outcome(&two), reference, "two remote evaluators");
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn frozen_coordinator_is_waited_for_and_finishes_with_the_in_process_result() {
    let tmp = tempfile::tempdir().unwrap();
    let local = tmp.path().join("local");
    finish(coordinator_for(
        &local,
        &["--listen", &free_endpoint()],
        "f0",
        2,
        200,
    ));

    // Only the evaluator process computes, and its work queries time out after 1 s.
    let frozen = tmp.path().join("frozen");
    let endpoint = free_endpoint();
    let c = coordinator_for(&frozen, &["--listen", &endpoint], "f1", 0, 200);
    let mut e = evaluator_with(&endpoint, "f1", &["--query-timeout", "1"], Stdio::piped());
    poll_until("the run to be under way", Duration::from_secs(120), || {
        checkpoint_generation(&frozen).is_some_and(|g| g >= 3)
    });
    signal(&c.0, "STOP");
    // Frozen until the evaluator has seen a query time out (which used to make it leave).
    let stderr = e.0.stderr.take().expect("piped stderr");
    let (seen_tx, seen_rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut log = Vec::new();
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains("work query timed out; retrying") {
                let _ = seen_tx.send(());
            }
            log.push(line);
        }
        log
    });
    seen_rx
        .recv_timeout(Duration::from_secs(120))
        .expect("the evaluator to log a timed-out work query");
    assert!(
        e.0.try_wait().unwrap().is_none(),
        "the evaluator left while the coordinator was frozen"
    );
    signal(&c.0, "CONT");
    finish(c);
    assert!(
        e.0.try_wait().unwrap().is_none(),
        "the same evaluator served the run to its end"
    );
    assert_eq!(outcome(&frozen), outcome(&local));
    drop(e);
    let log = reader.join().unwrap();
    assert!(
        !log.iter().any(|l| l.contains("ERROR")),
        "{}",
        log.join("\n")
    );
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn evaluator_without_a_run_id_serves_the_only_run() {
    let tmp = tempfile::tempdir().unwrap();
    let local = tmp.path().join("local");
    finish(coordinator(&local, &free_endpoint(), "alone0", 2));
    let only = tmp.path().join("only");
    let endpoint = free_endpoint();
    let c = coordinator(&only, &endpoint, "alone1", 0);
    let _e = Proc(
        Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .args(["--connect", &endpoint, "--threads", "1"])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("start the evaluator binary"),
    );
    finish(c);
    assert_eq!(outcome(&only), outcome(&local));
}

/// Reads `child`'s stderr on a thread; returns a receiver of its lines.
pub(crate) fn lines_of(stderr: std::process::ChildStderr) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits (two minutes at most) for a line containing every one of `parts`; if none comes, the
/// panic shows the last lines that did.
pub(crate) fn expect_line(lines: &std::sync::mpsc::Receiver<String>, parts: &[&str]) -> String {
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut seen = std::collections::VecDeque::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(line) if parts.iter().all(|p| line.contains(p)) => return line,
            Ok(line) => {
                if seen.len() == 20 {
                    seen.pop_front();
                }
                seen.push_back(line);
            }
            Err(e) => panic!(
                "no line with {parts:?}: {e}; the last lines before:\n{}",
                Vec::from(seen).join("\n")
            ),
        }
    }
}

#[test]
fn a_mistyped_run_id_is_told_which_runs_there_are_and_the_coordinator_says_so_too() {
    let tmp = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let mut c = Proc(
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args([
                "--config",
                concat!(env!("CARGO_MANIFEST_DIR"), "/configs/rastrigin.toml"),
            ])
            .args(["--quiet", "--run-id", "right", "--local-evaluators", "0"])
            .args(["--listen", &endpoint])
            .arg("--out")
            .arg(tmp.path().join("out"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the coordinator binary"),
    );
    let coordinator_log = lines_of(c.0.stderr.take().unwrap());
    let mut e = evaluator_with(&endpoint, "wrong", &[], Stdio::piped());
    let evaluator_log = lines_of(e.0.stderr.take().unwrap());
    expect_line(
        &evaluator_log,
        &["no coordinator of run \"wrong\"", "runs on the bus: right"],
    );
    expect_line(
        &coordinator_log,
        &["evaluators of run \"wrong\"", "--run-id right"],
    );
}

/// The client config of README's routed deployment.
const ROUTER_CLIENT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/configs/zenoh-router-client.json5"
);

/// A `router` process listening on `endpoint`, once it accepts connections.
fn router(endpoint: &str) -> Proc {
    router_with(&["--listen", endpoint], endpoint)
}

/// A `router` process with `args`, once its TCP port of `endpoint` (`tcp/` or `tls/`) accepts
/// connections.
pub(crate) fn router_with(args: &[&str], endpoint: &str) -> Proc {
    let router = Proc(
        Command::new(env!("CARGO_BIN_EXE_router"))
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("start the router binary"),
    );
    let (_, address) = endpoint.split_once('/').expect("proto/address");
    poll_until("the router to listen", Duration::from_secs(60), || {
        std::net::TcpStream::connect(address).is_ok()
    });
    router
}

/// A problem that is wrong for 1 % of genomes (chosen by their bits), as a buggy evaluator is,
/// once it has computed [`HONEST_FIRST`] of them: so that the generations before it is caught
/// used its values and the run must be replayed without them (caught in generation 0, before
/// any of its values were used, it would need no replay, and the test would not see one).
struct OnePercentWrong(
    std::sync::Arc<dyn dlga::problem::Problem>,
    std::sync::atomic::AtomicU64,
);

/// More than one generation of the test's problem (400 members).
const HONEST_FIRST: u64 = 500;

impl dlga::problem::Problem for OnePercentWrong {
    fn variables(&self) -> &[dlga::problem::Variable] {
        self.0.variables()
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        self.evaluate_values(genes).0
    }

    /// The first value wrong: the fitness, or a multi-objective problem's first objective.
    fn evaluate_values(&self, genes: &[f64]) -> (f64, Vec<f64>) {
        let (fitness, further) = self.0.evaluate_values(genes);
        let done = self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let hash = genes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, g| {
            (h ^ g.to_bits()).wrapping_mul(0x0000_0100_0000_01b3)
        });
        if done >= HONEST_FIRST && hash % 100 == 0 {
            (fitness + 1.0, further)
        } else {
            (fitness, further)
        }
    }
}

/// An evaluator node of run `run_id` (2 threads) in this process, connected to `endpoint`, that
/// computes the run's problem as an `evaluator` does but is [`OnePercentWrong`]; returns once it
/// has evaluated its honest first items, so that an honest evaluator started after it cannot
/// take the whole of a run of trivial evaluations before the liar's wrong ones begin (a run of
/// 40,000 in about a second did, 1 time in 15).
pub(crate) fn start_liar(
    runtime: &tokio::runtime::Runtime,
    endpoint: &str,
    run_id: &str,
) -> dlga::bus::EvaluatorNode {
    let liar = runtime.block_on(async {
        let honest = dlga::cli::evaluator::project_builder();
        let lying: dlga::bus::ProblemBuilder = std::sync::Arc::new(move |text: &str| {
            Ok(std::sync::Arc::new(OnePercentWrong(honest(text)?, Default::default())) as _)
        });
        let mut options = dlga::bus::EvaluatorOptions::new(run_id, 2);
        options.prefetch_per_thread = 8;
        dlga::bus::EvaluatorNode::start(client_session(endpoint).await, options, lying)
            .await
            .unwrap()
    });
    let stats = liar.stats_handle();
    crate::processes::poll_until(
        "the liar to be past its honest first items",
        Duration::from_secs(60),
        || stats.get().evaluated > HONEST_FIRST,
    );
    liar
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn routed_run_survives_a_router_restart_with_the_in_process_result() {
    let tmp = tempfile::tempdir().unwrap();
    let local = tmp.path().join("local");
    finish(coordinator_for(
        &local,
        &["--listen", &free_endpoint()],
        "r0",
        2,
        200,
    ));

    // The coordinator and two evaluators are clients of one router (README's routed deployment).
    let endpoint = free_endpoint();
    let first = router(&endpoint);
    let routed = tmp.path().join("routed");
    let client = ["--zenoh-config", ROUTER_CLIENT, "--connect", &endpoint];
    let mut c = coordinator_for(&routed, &client, "r1", 0, 200);
    let _a = evaluator_with(&endpoint, "r1", &client[..2], Stdio::inherit());
    let _b = evaluator_with(&endpoint, "r1", &client[..2], Stdio::inherit());
    poll_until("the run to be under way", Duration::from_secs(120), || {
        checkpoint_generation(&routed).is_some_and(|g| g >= 20)
    });
    // Killed without a goodbye, then started again on the same port: every client reconnects.
    drop(first);
    assert!(
        c.0.try_wait().unwrap().is_none(),
        "the run ended before the router was killed"
    );
    let _second = router(&endpoint);
    finish(c);
    assert_eq!(outcome(&routed), outcome(&local));
}

#[test]
fn a_router_without_an_endpoint_says_what_to_give() {
    let out = Command::new(env!("CARGO_BIN_EXE_router")).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--listen tcp/0.0.0.0:7447"), "{stderr}");
}

#[test]
fn a_client_of_an_unreachable_router_is_told_the_endpoint_and_the_mode() {
    let endpoint = free_endpoint();
    let out = Command::new(env!("CARGO_BIN_EXE_evaluator"))
        .args(["--zenoh-config", ROUTER_CLIENT, "--connect", &endpoint])
        .args(["--run-id", "nobody"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("as a client of a router") && stderr.contains(&endpoint),
        "{stderr}"
    );
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn an_evaluator_wrong_for_one_percent_of_its_items_is_caught_and_the_history_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    // 4 islands x 100 members x 100 generations: some 40,000 evaluations, of which the liar
    // takes the larger part, so that a 5 % sample catches it (it escapes with odds of about 1e-5).
    let bigger = ["--set", "ga.population=100"];
    let local = tmp.path().join("local");
    finish(coordinator_with(
        &local,
        &["--listen", &free_endpoint()],
        "v0",
        2,
        100,
        &bigger,
        Stdio::inherit(),
    ));

    let verified = tmp.path().join("verified");
    let endpoint = free_endpoint();
    let mut c = coordinator_with(
        &verified,
        &["--listen", &endpoint],
        "v1",
        0,
        100,
        &[
            bigger[0],
            bigger[1],
            "--verify",
            "0.05",
            "--verify-seed",
            "1",
        ],
        Stdio::piped(),
    );
    let log = lines_of(c.0.stderr.take().unwrap());
    // One thread holding 8 items, against the liar's two threads of 8 each: the liar's share.
    // The liar first, past its honest items (see `start_liar`).
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let liar = start_liar(&runtime, &endpoint, "v1");
    let _honest = evaluator_with(&endpoint, "v1", &["--prefetch", "8"], Stdio::inherit());
    let liar_id = liar.id().to_string();
    let line = expect_line(&log, &["returned a wrong fitness", &liar_id]);
    // Generations before the catch used its values: the run is replayed without them.
    expect_line(&log, &["replaying the run from its start", &liar_id]);
    finish(c);
    assert_eq!(
        outcome(&verified),
        outcome(&local),
        "the history is the in-process one bit for bit"
    );
    let bus: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(verified.join("bus.json")).unwrap()).unwrap();
    assert_eq!(bus["untrusted"][0]["evaluator"], liar_id.as_str(), "{bus}");
    assert!(!bus["untrusted"][0]["host"].as_str().unwrap().is_empty());
    assert!(bus["counters"]["verified"].as_u64().unwrap() > 0, "{bus}");
    assert!(line.contains("host="), "{line}");
    runtime.block_on(liar.stop());
}

#[test]
#[ignore = "system test (processes, TLS): .ci/run runs it with --ignored"]
fn an_evaluator_certificate_that_expires_during_a_run_closes_its_link_and_it_says_so() {
    // An evaluator's certificate of the test CA valid for 15 s from now, the examples' mTLS
    // configs (which close a link when the other end's certificate expires).
    let pki = crate::bus_common::Pki::with(&["--expiring", "15"]);
    let coordinator_config = pki.example("zenoh-mtls-coordinator.json5", "coordinator.json5", &[]);
    let evaluator_config = pki.example(
        "zenoh-mtls-evaluator.json5",
        "evaluator.json5",
        &[
            ("certs/evaluator.pem", "certs/expiring.pem"),
            ("certs/evaluator.key", "certs/expiring.key"),
        ],
    );
    let tmp = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint().replace("tcp/", "tls/");
    // The paper's problem, so that the link carries little traffic (one simulation an item) and
    // the run outlasts the certificate.
    let mut coordinator = Proc(
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args([
                "--config",
                concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml"),
                "--quiet",
                "--run-id",
                "expiry",
                "--generations",
                "100000",
                "--local-evaluators",
                "0",
                "--zenoh-config",
            ])
            .arg(&coordinator_config)
            .args(["--listen", &endpoint, "--out"])
            .arg(tmp.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the coordinator binary"),
    );
    let coordinator_log = lines_of(coordinator.0.stderr.take().unwrap());
    let mut evaluator = evaluator_with(
        &endpoint,
        "expiry",
        &["--zenoh-config", &evaluator_config.display().to_string()],
        Stdio::piped(),
    );
    let evaluator_log = lines_of(evaluator.0.stderr.take().unwrap());
    // It joins and computes: generations close, with no evaluator of the coordinator's own.
    poll_until(
        "a generation computed by the evaluator",
        Duration::from_secs(60),
        || checkpoint_generation(tmp.path()).is_some(),
    );
    // When its certificate expires, the coordinator closes the link and the evaluator says why.
    expect_line(&coordinator_log, &["remote certificate chain expired"]);
    let line = expect_line(&evaluator_log, &["TLS certificate has expired"]);
    assert!(
        line.contains("expiring.pem") && line.contains("renew"),
        "{line}"
    );
    // Started again with it, it is refused at once, with the same reason.
    let out = Command::new(env!("CARGO_BIN_EXE_evaluator"))
        .args([
            "--connect",
            &endpoint,
            "--run-id",
            "expiry",
            "--zenoh-config",
        ])
        .arg(&evaluator_config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("expiring.pem") && err.contains("expired at"),
        "{err}"
    );
    drop(coordinator);
}
