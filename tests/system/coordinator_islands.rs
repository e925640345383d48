//! Islands across processes: two `coordinator` processes hosting islands 0-1 and 2-3 of one run,
//! exchanging migrants over Zenoh on loopback, give every island the history and the best of the
//! one-process run (synchronous migration), with one objective and with several (NSGA-II, whose
//! two fronts together are the one-process front); `--async-migration` completes with a valid
//! result.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::bus_common::checkpoint_generation;
use crate::processes::poll_until;

const COORDINATOR: &str = env!("CARGO_BIN_EXE_coordinator");

/// Rastrigin, 4 islands on a two-way ring (so both processes need the other's emigrants),
/// random emigrants and random replacement (so migration draws from the islands' streams),
/// migration every 3 generations: 4 migrations in 14 generations.
const PROJECT: &str = r#"
[problem]
kind = "rastrigin"
dimension = 6

[ga]
seed = 11
population = 8
generations = 14

[islands]
count = 4
topology = "ring_two_way"
migration_interval = 3
migrants = 2
emigrants = "random"
replacement = "random"
"#;

const TIMEOUT: Duration = Duration::from_secs(120);

/// A coordinator process, killed when dropped unless it has ended: a test that fails while it
/// runs leaves nothing running.
struct Running(Child);

impl std::ops::Deref for Running {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Running {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn coordinator(config: &Path, out: &Path, run_id: &str, extra: &[&str]) -> Running {
    Running(
        Command::new(COORDINATOR)
            .args(["--config", &config.display().to_string()])
            .args(["--out", &out.display().to_string()])
            .args(["--run-id", run_id, "--quiet", "--local-evaluators", "1"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the coordinator"),
    )
}

/// Waits for the process to end (killed if it has not after the timeout, when the test fails) and
/// checks it succeeded.
fn finish(mut child: Running, what: &str) {
    let mut status = None;
    poll_until(&format!("{what} to finish"), TIMEOUT, || {
        status = child.try_wait().expect("wait for the coordinator");
        status.is_some()
    });
    let status = status.expect("polled until finished");
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut stderr);
    }
    assert!(status.success(), "{what} failed: {status}\n{stderr}");
    // A run that went well logs no errors, Zenoh's session teardown included.
    assert!(
        !stderr.contains(" ERROR "),
        "{what} logged errors:\n{stderr}"
    );
}

/// history.csv rows, split into fields, without the header.
fn rows(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("history.csv")).expect("history.csv");
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("a header")
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

fn result(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).expect("result.json"))
        .expect("result.json is JSON")
}

fn bests(v: &serde_json::Value) -> Vec<u64> {
    v["per_island_best"]
        .as_array()
        .expect("per_island_best")
        .iter()
        .map(|b| b.as_f64().expect("a number").to_bits())
        .collect()
}

/// Starts the two halves of run `run_id`: the first listens, the second connects to it once the
/// first is at generation 2 or later (so it joins after the first has begun, and must catch up on
/// migrants published before it subscribed).
fn two_halves(config: &Path, root: &Path, run_id: &str, extra: &[&str]) {
    let endpoint = crate::bus_common::free_endpoint();
    let (a, b) = (root.join("a"), root.join("b"));
    let mut first = vec!["--host-islands", "0-1", "--listen", &endpoint];
    first.extend_from_slice(extra);
    let mut first = coordinator(config, &a, run_id, &first);
    poll_until("the first half to reach generation 2", TIMEOUT, || {
        let exited = first.try_wait().unwrap().is_some();
        exited || checkpoint_generation(&a).is_some_and(|g| g >= 2)
    });
    let mut second = vec!["--host-islands", "2-3", "--connect", &endpoint];
    second.extend_from_slice(extra);
    let second = coordinator(config, &b, run_id, &second);
    finish(first, "the coordinator hosting islands 0-1");
    finish(second, "the coordinator hosting islands 2-3");
}

/// A run of `project` in one process (run id `NAME-whole`) and in two halves hosting islands 0-1
/// and 2-3 (`NAME-split`), 14 generations of 4 islands: history.csv's header and the whole
/// run's rows, and the three result.json.
struct Split {
    header: Vec<String>,
    whole_rows: Rows,
    whole: serde_json::Value,
    halves: [serde_json::Value; 2],
}

/// history.csv rows, split into fields.
type Rows = Vec<Vec<String>>;

/// Runs [`Split`] and checks what holds for every split run: each half's rows and
/// `hosted_islands` are its islands', and every row is the one-process row bit for bit (the CSV
/// prints floats round-trip) but for the columns `own` (and how the offspring divide into
/// evaluations and cache hits: a genome bred independently on islands of both processes is
/// evaluated by each, where one process evaluates it once).
fn whole_and_split(project: &str, name: &str, own: &[&str]) -> Split {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("project.toml");
    std::fs::write(&config, project).unwrap();
    let whole = root.path().join("whole");
    finish(
        coordinator(&config, &whole, &format!("{name}-whole"), &[]),
        "the one-process run",
    );
    two_halves(&config, root.path(), &format!("{name}-split"), &[]);
    let (header, whole_rows) = rows(&whole);
    let (_, a_rows) = rows(&root.path().join("a"));
    let (_, b_rows) = rows(&root.path().join("b"));
    assert!(a_rows.iter().all(|r| r[1] == "0" || r[1] == "1"));
    assert!(b_rows.iter().all(|r| r[1] == "2" || r[1] == "3"));
    let mut split_rows: Rows = a_rows.into_iter().chain(b_rows).collect();
    let key = |r: &Vec<String>| (r[0].parse::<u64>().unwrap(), r[1].parse::<u32>().unwrap());
    split_rows.sort_by_key(key);
    assert_eq!(whole_rows.len(), 14 * 4);
    assert_eq!(split_rows.len(), whole_rows.len());
    let column = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (evaluations, hits) = (column("evaluations"), column("cache_hits"));
    for (w, s) in whole_rows.iter().zip(&split_rows) {
        for (k, name) in header.iter().enumerate() {
            if k != evaluations && k != hits && !own.contains(&name.as_str()) {
                assert_eq!(w[k], s[k], "{name} of generation {}, island {}", w[0], w[1]);
            }
        }
        let offspring = |r: &Vec<String>| {
            r[evaluations].parse::<u64>().unwrap() + r[hits].parse::<u64>().unwrap()
        };
        assert_eq!(offspring(w), offspring(s));
    }
    let halves = [
        result(&root.path().join("a")),
        result(&root.path().join("b")),
    ];
    assert_eq!(halves[0]["hosted_islands"], serde_json::json!([0, 1]));
    assert_eq!(halves[1]["hosted_islands"], serde_json::json!([2, 3]));
    Split {
        header,
        whole_rows,
        whole: result(&whole),
        halves,
    }
}

/// Rows of `rows` whose column `name` is not "0".
fn nonzero(split: &Split, name: &str) -> usize {
    let k = split.header.iter().position(|h| h == name).unwrap();
    split.whole_rows.iter().filter(|r| r[k] != "0").count()
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn two_processes_give_the_one_process_history() {
    let split = whole_and_split(PROJECT, "islands", &[]);
    assert!(
        nonzero(&split, "immigrants") >= 8,
        "migration happened several times"
    );
    let (whole, [a, b]) = (&split.whole, &split.halves);
    let split_bests: Vec<u64> = bests(a).into_iter().chain(bests(b)).collect();
    assert_eq!(bests(whole), split_bests, "per-island bests, bit for bit");
    assert_eq!(a["config_hash"], whole["config_hash"]);
    assert_eq!(b["config_hash"], whole["config_hash"]);
    let best = |v: &serde_json::Value| v["best_fitness"].as_f64().unwrap();
    assert_eq!(best(whole).to_bits(), best(a).min(best(b)).to_bits());
}

/// ZDT1 on NSGA-II islands, on a two-way ring (both processes need the other's emigrants),
/// migration every 3 generations, against a given reference point (a split run needs one).
const PARETO_PROJECT: &str = r#"
[problem]
kind = "zdt1"
reference_point = [1.0, 1.0]

[ga]
algorithm = "nsga2"
seed = 5
population = 12
generations = 14

[islands]
count = 4
topology = "ring_two_way"
migration_interval = 3
migrants = 2
"#;

/// The objective vectors (as text) of a result.json's front that neither front dominates.
fn joint_front(fronts: &[&serde_json::Value]) -> std::collections::BTreeSet<Vec<String>> {
    let points: Vec<Vec<f64>> = fronts
        .iter()
        .flat_map(|r| r["front"].as_array().expect("a front").iter())
        .map(|d| {
            ["f1", "f2"]
                .iter()
                .map(|k| d["objectives"][k].as_f64().expect("an objective"))
                .collect()
        })
        .collect();
    let dominates = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x <= y) && a != b;
    points
        .iter()
        .filter(|p| !points.iter().any(|q| dominates(q, p)))
        .map(|p| p.iter().map(|x| x.to_string()).collect())
        .collect()
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn two_processes_of_nsga2_islands_give_the_one_process_islands_and_front() {
    // Beside evaluations and cache hits, the process's own archive (`run_*`: its islands').
    let split = whole_and_split(PARETO_PROJECT, "pareto", &["run_front", "run_hypervolume"]);
    assert!(
        nonzero(&split, "immigrants") >= 4,
        "migration happened several times"
    );
    let (whole, [a, b]) = (&split.whole, &split.halves);
    // What neither half's front dominates is the one-process front.
    assert_eq!(joint_front(&[a, b]), joint_front(&[whole]));
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn asynchronous_migration_completes_with_a_valid_result() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("project.toml");
    std::fs::write(&config, PROJECT).unwrap();
    two_halves(
        &config,
        root.path(),
        "islands-async",
        &["--async-migration"],
    );
    for (dir, hosted) in [("a", [0u32, 1]), ("b", [2, 3])] {
        let dir = root.path().join(dir);
        let r = result(&dir);
        assert_eq!(r["hosted_islands"], serde_json::json!(hosted));
        assert_eq!(r["generations"], 14);
        assert_eq!(bests(&r).len(), 2);
        assert!(r["best_fitness"].as_f64().unwrap().is_finite());
        let (_, rows) = rows(&dir);
        assert_eq!(rows.len(), 14 * 2);
        assert!(rows
            .iter()
            .all(|r| hosted.contains(&r[1].parse::<u32>().unwrap())));
    }
}

#[test]
fn bad_host_islands_are_refused_with_the_allowed_range() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("project.toml");
    std::fs::write(&config, PROJECT).unwrap();
    for bad in ["3-5", "2-1", "x", "4"] {
        let out = Command::new(COORDINATOR)
            .args(["--config", &config.display().to_string()])
            .args(["--quiet", "--local-evaluators", "0", "--host-islands", bad])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("--host-islands")
                && stderr.contains(bad)
                && stderr.contains("0..3")
                && !stderr.contains("panicked"),
            "{bad}: {stderr}"
        );
    }
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn a_half_killed_while_waiting_for_migrants_resumes_to_the_same_history() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("project.toml");
    std::fs::write(&config, PROJECT).unwrap();
    let whole = root.path().join("whole");
    finish(
        coordinator(&config, &whole, "islands-resume-whole", &[]),
        "the one-process run",
    );
    // Alone, the first half cannot get past the first migration (after generation 2): it waits
    // there for islands 2 and 3, with its checkpoint at generation 2.
    let endpoint = crate::bus_common::free_endpoint();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let run_id = "islands-resume";
    let mut first = coordinator(
        &config,
        &a,
        run_id,
        &["--host-islands", "0-1", "--listen", &endpoint],
    );
    poll_until(
        "the first half to wait at the first migration",
        TIMEOUT,
        || {
            assert!(
                first.try_wait().unwrap().is_none(),
                "it cannot finish alone"
            );
            checkpoint_generation(&a) == Some(2)
        },
    );
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    resume_beside_the_other_half(&config, [&a, &b], run_id, &endpoint, &whole);
}

/// Resumes the first half's run directory `halves[0]` (islands 0-1, listening on `endpoint`)
/// beside a new second half (islands 2-3) into `halves[1]`, and checks that together they give
/// the one-process run's bests (`whole`), the resumed one hosting what its checkpoint says.
fn resume_beside_the_other_half(
    config: &Path,
    halves: [&Path; 2],
    run_id: &str,
    endpoint: &str,
    whole: &Path,
) {
    let [a, b] = halves;
    let resumed = Running(
        Command::new(COORDINATOR)
            .args(["--resume", &a.display().to_string()])
            .args(["--run-id", run_id, "--quiet", "--local-evaluators", "1"])
            .args(["--listen", endpoint])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let second = coordinator(
        config,
        b,
        run_id,
        &["--host-islands", "2-3", "--connect", endpoint],
    );
    finish(resumed, "the resumed coordinator hosting islands 0-1");
    finish(second, "the coordinator hosting islands 2-3");
    let (a, b) = (result(a), result(b));
    assert_eq!(
        a["hosted_islands"],
        serde_json::json!([0, 1]),
        "kept from the checkpoint"
    );
    let split_bests: Vec<u64> = bests(&a).into_iter().chain(bests(&b)).collect();
    assert_eq!(bests(&result(whole)), split_bests);
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn a_half_alone_gives_up_after_its_migration_timeout_and_says_how_to_go_on() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("project.toml");
    std::fs::write(&config, PROJECT).unwrap();
    let whole = root.path().join("whole");
    finish(
        coordinator(&config, &whole, "islands-timeout-whole", &[]),
        "the one-process run",
    );
    // Alone, the first half waits at the first migration (after generation 2) for islands 2
    // and 3, and gives up after 1 s.
    let endpoint = crate::bus_common::free_endpoint();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let run_id = "islands-timeout";
    let mut first = coordinator(
        &config,
        &a,
        run_id,
        &[
            "--host-islands",
            "0-1",
            "--listen",
            &endpoint,
            "--migration-timeout",
            "1",
        ],
    );
    let mut status = None;
    poll_until("the first half to give up", TIMEOUT, || {
        status = first.try_wait().unwrap();
        status.is_some()
    });
    assert!(!status.unwrap().success());
    let mut stderr = String::new();
    use std::io::Read;
    first
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    for expected in [
        "waited 1 s (--migration-timeout)",
        "islands 2, 3 of generation 2",
        &format!("coordinator --resume {}", a.display()),
    ] {
        assert!(stderr.contains(expected), "{expected:?} not in:\n{stderr}");
    }
    assert_eq!(checkpoint_generation(&a), Some(2));
    // What it says to do gives the one-process history.
    resume_beside_the_other_half(&config, [&a, &b], run_id, &endpoint, &whole);
}
