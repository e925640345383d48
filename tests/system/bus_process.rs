//! The `evaluator` binary as separate processes against an in-process coordinator on loopback:
//! results equal direct evaluation, a SIGKILLed evaluator loses nothing, a SIGSTOPped one loses
//! its leases and its late results are dropped, Ctrl-C stops cleanly.

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::bus_common::{free_endpoint, listener_session, wait_until, within};
use crate::processes::signal;
use dlga_bus::{CoordinatorOptions, ZenohEvaluator};
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga_ga::problem::Problem;

const SPEC: &str = "[problem]\nkind = \"rastrigin\"\ndimension = 6\n";
const T: Duration = Duration::from_secs(120);

/// An evaluator process, killed if the test ends early.
struct Evaluator(Child);

impl Evaluator {
    fn spawn(endpoint: &str, run_id: &str) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .args([
                "--connect",
                endpoint,
                "--run-id",
                run_id,
                "--threads",
                "1",
                "--prefetch",
                "64",
            ])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the evaluator binary");
        Self(child)
    }
}

impl Drop for Evaluator {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn problem() -> Arc<dyn Problem> {
    dlga_ga::problem::build(&SPEC.parse().unwrap()).unwrap()
}

fn batch(generation: u64, n: u32) -> Vec<EvalRequest> {
    (0..n)
        .map(|i| {
            let t = f64::from(i) * 0.01 + generation as f64;
            EvalRequest {
                island: i % 4,
                generation,
                index: i,
                genes: (0..6).map(|k| (t * (k + 1) as f64).sin() * 5.0).collect(),
            }
        })
        .collect()
}

fn direct(requests: &[EvalRequest]) -> Vec<f64> {
    let p = problem();
    requests.iter().map(|r| p.evaluate(&r.genes)).collect()
}

async fn coordinator(endpoint: &str, run_id: &str) -> Arc<Mutex<ZenohEvaluator>> {
    coordinator_with(endpoint, CoordinatorOptions::new(run_id, SPEC, 6)).await
}

async fn coordinator_with(
    endpoint: &str,
    options: CoordinatorOptions,
) -> Arc<Mutex<ZenohEvaluator>> {
    let session = listener_session(endpoint).await;
    Arc::new(Mutex::new(
        ZenohEvaluator::start(session, options).await.unwrap(),
    ))
}

/// Four batches of 20,000 on a blocking thread, with the results direct evaluation gives.
fn spawn_run(
    ev: &Arc<Mutex<ZenohEvaluator>>,
) -> (Vec<Vec<f64>>, tokio::sync::oneshot::Receiver<Vec<Vec<f64>>>) {
    let batches: Vec<Vec<EvalRequest>> = (0..4).map(|g| batch(g, 20_000)).collect();
    let expected: Vec<Vec<f64>> = batches.iter().map(|b| direct(b)).collect();
    let ev = ev.clone();
    let run = crate::bus_common::on_a_thread(move || {
        batches
            .iter()
            .map(|b| ev.lock().unwrap().evaluate_batch(b))
            .collect::<Vec<_>>()
    });
    (expected, run)
}

/// [`spawn_run`], returning once a quarter of the work is done, so that a fault injected next
/// lands mid-run.
async fn start_run(
    ev: &Arc<Mutex<ZenohEvaluator>>,
    monitor: &dlga_bus::BusMonitor,
) -> (Vec<Vec<f64>>, tokio::sync::oneshot::Receiver<Vec<Vec<f64>>>) {
    let started = spawn_run(ev);
    wait_until("the run to be under way", T, || {
        monitor.counters().results >= 25_000
    })
    .await;
    started
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (process kills): .ci/run runs it with --ignored"]
async fn killed_evaluator_process_loses_nothing() {
    let endpoint = free_endpoint();
    let ev = coordinator(&endpoint, "proc").await;
    let monitor = ev.lock().unwrap().monitor();
    let mut victim = Evaluator::spawn(&endpoint, "proc");
    let survivor = Evaluator::spawn(&endpoint, "proc");
    wait_until("two evaluator processes", T, || monitor.evaluators() == 2).await;

    // Several large batches; the victim is killed while they run.
    let (expected, run) = start_run(&ev, &monitor).await;
    victim.0.kill().unwrap(); // SIGKILL
    victim.0.wait().unwrap();
    wait_until("the victim's token to vanish", T, || {
        monitor.evaluators() == 1
    })
    .await;
    let got = within("the run to complete without the victim", T, run)
        .await
        .unwrap();
    assert_eq!(got, expected);
    let counters = monitor.counters();
    assert_eq!(counters.results, 80_000);
    assert_eq!(
        counters.reissued_expired, 0,
        "liveliness, not lease expiry, found the loss"
    );
    eprintln!("re-issued after the kill: {}", counters.reissued_lost);
    drop(survivor);
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (process kills): .ci/run runs it with --ignored"]
async fn hung_evaluator_loses_its_leases_and_its_late_results_are_dropped() {
    let endpoint = free_endpoint();
    let mut options = CoordinatorOptions::new("hung", SPEC, 6);
    options.dispatcher.lease_timeout = Duration::from_secs(2);
    let ev = coordinator_with(&endpoint, options).await;
    let monitor = ev.lock().unwrap().monitor();
    let hung = Evaluator::spawn(&endpoint, "hung");
    wait_until("the first evaluator process", T, || {
        monitor.evaluators() == 1
    })
    .await;
    let hung_id = monitor.evaluator_ids().remove(0);
    let survivor = Evaluator::spawn(&endpoint, "hung");
    wait_until("two evaluator processes", T, || monitor.evaluators() == 2).await;

    let (expected, run) = spawn_run(&ev);
    // Stopped while it holds leases (a stop that lands while it holds none, its next request
    // not yet sent, would leave nothing to expire: it is continued and stopped again).
    loop {
        wait_until("the hung evaluator to hold leases", T, || {
            monitor.leased_to(&hung_id) > 0
        })
        .await;
        signal(&hung.0, "STOP");
        // Its token stays (the process is alive, only silent): the lease deadline finds it.
        // Stopped, it can only lose leases: results it sent before arrive, or the deadline
        // takes the rest back.
        wait_until("the hung evaluator's leases to expire", T, || {
            monitor.counters().reissued_expired > 0 || monitor.leased_to(&hung_id) == 0
        })
        .await;
        if monitor.counters().reissued_expired > 0 {
            break;
        }
        signal(&hung.0, "CONT");
    }
    // Continued at once, well within Zenoh's session lease (10 s): stopped until the run ended
    // (which took longer than that on a loaded machine, one round in 159), its session expired
    // and its late results were published into a closed session and never came.
    let before = monitor.counters();
    signal(&hung.0, "CONT");
    let got = within("the run to complete", T, run).await.unwrap();
    assert_eq!(got, expected);
    wait_until("its late results to arrive", T, || {
        let c = monitor.counters();
        c.duplicates + c.stale > before.duplicates + before.stale
    })
    .await;
    let after = monitor.counters();
    assert_eq!(after.results, 80_000, "every item has exactly one fitness");
    assert!(before.reissued_expired > 0, "{before:?}");
    eprintln!(
        "re-issued after expiry: {}, late copies dropped: {}",
        before.reissued_expired,
        after.duplicates + after.stale
    );
    drop(survivor);
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "system test (process kills): .ci/run runs it with --ignored"]
async fn evaluator_process_stops_cleanly_on_ctrl_c() {
    let endpoint = free_endpoint();
    let ev = coordinator(&endpoint, "sigint").await;
    let monitor = ev.lock().unwrap().monitor();
    let mut e = Evaluator::spawn(&endpoint, "sigint");
    wait_until("the evaluator process", T, || monitor.evaluators() == 1).await;
    let requests = batch(0, 2000);
    let got = within(
        "a batch",
        T,
        crate::bus_common::on_a_thread({
            let ev = ev.clone();
            let requests = requests.clone();
            move || ev.lock().unwrap().evaluate_batch(&requests)
        }),
    )
    .await
    .unwrap();
    assert_eq!(got, direct(&requests));
    signal(&e.0, "INT");
    let code = within("the evaluator to exit", T, async {
        loop {
            if let Some(code) = e.0.try_wait().unwrap() {
                break code;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    assert!(code.success(), "exit status {code:?}");
    wait_until("its token to vanish", T, || monitor.evaluators() == 0).await;
}

#[test]
fn evaluator_without_endpoints_says_what_to_do() {
    let out = Command::new(env!("CARGO_BIN_EXE_evaluator"))
        .output()
        .expect("run the evaluator binary");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--connect"), "{err}");
}
