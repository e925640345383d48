//! Coordinator and evaluator processes on loopback: the result of a small optimisation is the
//! same, bit for bit, in-process, with one remote evaluator and with two. (SIGKILL of an
//! evaluator mid-run is in `bus_process.rs`, where the kill can be timed against the counters.)

mod bus_common;

use std::path::Path;
use std::process::{Child, Command, Stdio};

use bus_common::free_endpoint;

/// A child process killed if the test ends early.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn evaluator(endpoint: &str, run_id: &str) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .args(["--connect", endpoint, "--run-id", run_id, "--threads", "1"])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("start the evaluator binary"),
    )
}

fn coordinator(out: &Path, endpoint: &str, run_id: &str, local: usize) -> Proc {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/rastrigin.toml");
    Proc(
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args([
                "--config",
                config,
                "--generations",
                "30",
                "--quiet",
                "--run-id",
                run_id,
            ])
            .args([
                "--listen",
                endpoint,
                "--local-evaluators",
                &local.to_string(),
            ])
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .spawn()
            .expect("start the coordinator binary"),
    )
}

/// result.json without the wall time, and history.csv.
fn outcome(dir: &Path) -> (serde_json::Value, String) {
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("wall_time_s");
    (
        json,
        std::fs::read_to_string(dir.join("history.csv")).unwrap(),
    )
}

fn finish(mut p: Proc) {
    let status = p.0.wait().unwrap();
    assert!(status.success(), "coordinator exit status {status:?}");
}

#[test]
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
