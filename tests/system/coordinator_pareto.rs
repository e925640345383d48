//! The coordinator command on a problem of several objectives (`[ga] algorithm = "nsga2"`):
//! its outputs (result.json with the front, pareto.csv, history.csv, pareto.png) agree with each
//! other, a run is the same bit for bit with one or two evaluator threads and with two
//! evaluator processes over the bus, a run killed with SIGKILL resumes to the uninterrupted
//! result, an evaluator caught lying by `--verify` leaves the in-process front, and settings that
//! do not fit several objectives are refused with the field and what is allowed.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::bus_common::checkpoint_generation;

const COORDINATOR: &str = env!("CARGO_BIN_EXE_coordinator");
const ZDT1: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/zdt1.toml");

fn zdt1(out: &Path, generations: &str, threads: &str) -> Command {
    let mut c = Command::new(COORDINATOR);
    c.args([
        "--config",
        ZDT1,
        "--generations",
        generations,
        "--local-evaluators",
        threads,
        "--quiet",
        "--out",
    ])
    .arg(out)
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    c
}

fn succeed(mut c: Command) {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn result(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("wall_time_s");
    v
}

#[test]
fn the_outputs_of_a_zdt1_run_agree_and_do_not_depend_on_the_threads() {
    let root = tempfile::tempdir().unwrap();
    let (one, two) = (root.path().join("one"), root.path().join("two"));
    succeed(zdt1(&one, "30", "1"));
    succeed(zdt1(&two, "30", "2"));
    assert_eq!(result(&one), result(&two));
    for file in ["pareto.csv", "history.csv"] {
        assert_eq!(
            std::fs::read(one.join(file)).unwrap(),
            std::fs::read(two.join(file)).unwrap(),
            "{file}"
        );
    }
    let r = result(&one);
    assert_eq!(r["objectives"], serde_json::json!(["f1", "f2"]));
    assert_eq!(r["reference_point"], serde_json::json!([1.0, 1.0]));
    assert_eq!(r["reference_point_derived"], false);
    assert_eq!(r["generations"], 30);
    let front = r["front"].as_array().unwrap();
    assert!(!front.is_empty());
    // pareto.csv: the genes by name, the objectives and the violation of every design of the
    // front, in its order.
    let mut csv = csv::Reader::from_path(one.join("pareto.csv")).unwrap();
    let header: Vec<String> = csv.headers().unwrap().iter().map(str::to_string).collect();
    assert_eq!(header.len(), 30 + 2 + 1);
    assert_eq!(
        (&header[0][..], &header[30][..], &header[32][..]),
        ("x0", "f1", "violation")
    );
    let rows: Vec<csv::StringRecord> = csv.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), front.len());
    for (row, design) in rows.iter().zip(front) {
        let f1: f64 = row[30].parse().unwrap();
        assert_eq!(f1, design["objectives"]["f1"].as_f64().unwrap());
        let x0: f64 = row[0].parse().unwrap();
        assert_eq!(x0, design["genes"]["x0"].as_f64().unwrap());
        // ZDT1's f1 is its first variable.
        assert_eq!(f1, x0);
    }
    // history.csv: a row per generation and island; the run's hypervolume is result.json's.
    let mut csv = csv::Reader::from_path(one.join("history.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = csv.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 30 * 4);
    let last: f64 = rows[rows.len() - 1][10].parse().unwrap();
    assert_eq!(last, r["hypervolume"].as_f64().unwrap());
    // After 30 generations the front is still well above ZDT1's (0.150 of 2/3, measured), and
    // better than after the first.
    let first: f64 = rows[3][10].parse().unwrap();
    assert!(first < last && last < 2.0 / 3.0, "{first} {last}");
    let png = std::fs::read(one.join("pareto.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

/// Kills its child when dropped.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn two_evaluator_processes_give_the_front_of_the_local_run_bit_for_bit() {
    let root = tempfile::tempdir().unwrap();
    let (local, remote) = (root.path().join("local"), root.path().join("remote"));
    // A driveline problem: three objectives of one simulation each, over the bus.
    let paper = |out: &Path, extra: &[&str]| {
        let mut c = Command::new(COORDINATOR);
        c.args([
            "--config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-pareto.toml"),
            "--generations",
            "8",
            "--set",
            "ga.population=8",
            "--set",
            "simulation.duration=0.05",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        c
    };
    succeed(paper(&local, &["--local-evaluators", "2"]));
    let endpoint = crate::bus_common::free_endpoint();
    let coordinator = paper(
        &remote,
        &[
            "--local-evaluators",
            "0",
            "--listen",
            &endpoint,
            "--run-id",
            "pareto",
        ],
    );
    let evaluators: Vec<Killed> = (0..2)
        .map(|_| {
            Killed(
                Command::new(env!("CARGO_BIN_EXE_evaluator"))
                    .args([
                        "--connect",
                        &endpoint,
                        "--run-id",
                        "pareto",
                        "--threads",
                        "1",
                    ])
                    .env("RUST_LOG", "warn")
                    .stdout(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    succeed(coordinator);
    drop(evaluators);
    assert_eq!(result(&local), result(&remote));
    assert_eq!(
        std::fs::read(local.join("pareto.csv")).unwrap(),
        std::fs::read(remote.join("pareto.csv")).unwrap()
    );
    let bus: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(remote.join("bus.json")).unwrap()).unwrap();
    assert!(bus["counters"]["results"].as_u64().unwrap() > 0, "{bus}");
    assert!(
        bus["local"].is_null() || bus["local"]["evaluated"] == 0,
        "{bus}"
    );
}

#[test]
#[ignore = "system test (process kills): .ci/run runs it with --ignored"]
fn a_killed_multi_objective_run_resumes_to_the_uninterrupted_result() {
    let root = tempfile::tempdir().unwrap();
    let (whole, killed) = (root.path().join("whole"), root.path().join("killed"));
    succeed(zdt1(&whole, "60", "2"));
    let mut child = zdt1(&killed, "60", "2").spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let killed_at = loop {
        if let Some(g) = checkpoint_generation(&killed).filter(|&g| g >= 5) {
            child.kill().unwrap(); // SIGKILL
            break g;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        assert!(Instant::now() < deadline, "no checkpoint past generation 5");
        std::thread::sleep(Duration::from_millis(2));
    };
    assert!(!child.wait().unwrap().success());
    assert!(!killed.join("result.json").exists());
    let mut resume = Command::new(COORDINATOR);
    resume
        .args(["--resume"])
        .arg(&killed)
        .args(["--quiet", "--local-evaluators", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    succeed(resume);
    assert_eq!(
        result(&whole),
        result(&killed),
        "resumed from generation {killed_at}"
    );
    assert_eq!(
        std::fs::read(whole.join("pareto.csv")).unwrap(),
        std::fs::read(killed.join("pareto.csv")).unwrap()
    );
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn a_lying_evaluator_is_caught_and_the_multi_objective_run_ends_as_in_process() {
    use crate::bus_cluster::{evaluator_with, expect_line, lines_of, start_liar};
    let root = tempfile::tempdir().unwrap();
    let (local, verified) = (root.path().join("local"), root.path().join("verified"));
    // 4 islands x 100 x 100 generations: some 40,000 evaluations, of which the liar takes the
    // larger part, so that a 5 % sample catches it (as in the single-objective test).
    let bigger = ["--set", "ga.population=100"];
    let mut whole = zdt1(&local, "100", "2");
    whole.args(bigger);
    succeed(whole);
    let endpoint = crate::bus_common::free_endpoint();
    let mut c = zdt1(&verified, "100", "0");
    c.args(bigger).args([
        "--listen",
        &endpoint,
        "--run-id",
        "pv",
        "--verify",
        "0.05",
        "--verify-seed",
        "1",
    ]);
    let mut coordinator = Killed(c.spawn().unwrap());
    let log = lines_of(coordinator.0.stderr.take().unwrap());
    // One thread holding 8 items, against the liar's two threads of 8 each: the liar's share.
    // The liar first, past its honest items (see `start_liar`).
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let liar = start_liar(&runtime, &endpoint, "pv");
    let _honest = evaluator_with(&endpoint, "pv", &["--prefetch", "8"], Stdio::inherit());
    let liar_id = liar.id().to_string();
    expect_line(&log, &["returned a wrong fitness", &liar_id]);
    // Generations before the catch used its values: the run is replayed without them.
    expect_line(&log, &["replaying the run from its start", &liar_id]);
    crate::processes::poll_until("the coordinator to end", Duration::from_secs(300), || {
        coordinator.0.try_wait().unwrap().is_some()
    });
    assert!(coordinator.0.wait().unwrap().success());
    assert_eq!(
        result(&local),
        result(&verified),
        "the front is the in-process one"
    );
    for file in ["pareto.csv", "history.csv"] {
        assert_eq!(
            std::fs::read(local.join(file)).unwrap(),
            std::fs::read(verified.join(file)).unwrap(),
            "{file}"
        );
    }
    let bus: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(verified.join("bus.json")).unwrap()).unwrap();
    assert_eq!(bus["untrusted"][0]["evaluator"], liar_id.as_str(), "{bus}");
    assert!(bus["counters"]["verified"].as_u64().unwrap() > 0, "{bus}");
    runtime.block_on(liar.stop());
}

#[test]
fn settings_that_do_not_fit_several_objectives_are_refused_with_what_is_allowed() {
    // A split run of a derived reference point: each process would derive its own.
    let out = Command::new(COORDINATOR)
        .args([
            "--config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-pareto.toml"),
            "--host-islands",
            "0-1",
            "--local-evaluators",
            "0",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--host-islands") && err.contains("needs [problem] reference_point"),
        "{err}"
    );
    // NSGA-II on the paper's single objective.
    let out = Command::new(COORDINATOR)
        .args([
            "--config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml"),
            "--set",
            "ga.algorithm=nsga2",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("`algorithm`") && err.contains("two or more objectives"),
        "{err}"
    );
    // Several objectives with the generational GA.
    let out = Command::new(COORDINATOR)
        .args([
            "--config",
            ZDT1,
            "--set",
            "ga.algorithm=generational",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("\"nsga2\" for a problem of 2 objectives"),
        "{err}"
    );
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn the_status_on_the_bus_carries_the_front_and_its_hypervolume() {
    use dlga::bus::status::{RunState, StatusView};
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    let endpoint = crate::bus_common::free_endpoint();
    let run = "pareto-status";
    // No local evaluators: the run waits for the evaluator process, started once the
    // subscriber is known to the coordinator, so that every generation's status is seen.
    let mut coordinator = zdt1(&out, "12", "0");
    coordinator.args(["--listen", &endpoint, "--run-id", run]);
    let coordinator = coordinator.spawn().unwrap();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (session, statuses) = runtime.block_on(async {
        let session = crate::bus_common::client_session(&endpoint).await;
        let statuses = session
            .declare_subscriber(format!("dlga/{run}/status"))
            .await
            .unwrap();
        (session, statuses)
    });
    // Once the coordinator answers a query for the spec, it has the subscription too (declared
    // before the query, on the same link), and every status from then on reaches it.
    runtime.block_on(crate::bus_common::within(
        "the coordinator to answer",
        Duration::from_secs(120),
        async {
            loop {
                let replies = session
                    .get(format!("dlga/{run}/spec"))
                    .timeout(Duration::from_secs(5))
                    .await
                    .expect("send a spec query");
                if let Ok(reply) = replies.recv_async().await {
                    if reply.result().is_ok() {
                        return;
                    }
                }
            }
        },
    ));
    let evaluator = Killed(
        Command::new(env!("CARGO_BIN_EXE_evaluator"))
            .args(["--connect", &endpoint, "--run-id", run, "--threads", "1"])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let finished = runtime.block_on(crate::bus_common::within(
        "the last status",
        Duration::from_secs(120),
        async {
            let mut generations = Vec::new();
            loop {
                let sample = statuses.recv_async().await.expect("the status subscriber");
                let status: StatusView =
                    serde_json::from_slice(&sample.payload().to_bytes()).expect("a status");
                let Some(ga) = status.ga else { continue };
                if let Some(g) = ga.generation {
                    generations.push(g);
                }
                if ga.state == RunState::Finished {
                    return (ga, generations);
                }
            }
        },
    ));
    let output = coordinator.wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    drop(evaluator);
    runtime.block_on(async { session.close().await.unwrap() });
    let (ga, generations) = finished;
    let r = result(&out);
    let front = r["front"].as_array().unwrap();
    assert_eq!(ga.front, Some(front.len() as u64));
    // The front's points, every design while there are at most 200.
    let points: Vec<Vec<Option<f64>>> = front
        .iter()
        .map(|d| {
            vec![
                d["objectives"]["f1"].as_f64(),
                d["objectives"]["f2"].as_f64(),
            ]
        })
        .collect();
    if front.len() <= dlga::bus::status::MAX_FRONT_POINTS {
        assert_eq!(ga.front_points, points);
    } else {
        assert_eq!(ga.front_points.len(), dlga::bus::status::MAX_FRONT_POINTS);
        assert!(ga.front_points.iter().all(|p| points.contains(p)));
    }
    assert_eq!(ga.hypervolume, r["hypervolume"].as_f64());
    assert_eq!(ga.objectives, ["f1", "f2"]);
    assert_eq!(ga.generation, Some(11));
    assert_eq!(ga.evaluations, r["evaluations"].as_u64().unwrap());
    assert_eq!(ga.best_fitness, None);
    assert_eq!(ga.stop_reason.as_deref(), Some("generations"));
    // A status after every generation.
    for g in 0..12 {
        assert!(
            generations.contains(&g),
            "generation {g} missing: {generations:?}"
        );
    }
}
