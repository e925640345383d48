//! A coordinator killed with SIGKILL in the middle of a run resumes from its last checkpoint
//! (`--resume DIR`) and ends with the result of the uninterrupted run, bit for bit.

use crate::bus_common::checkpoint_generation;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const COORDINATOR: &str = env!("CARGO_BIN_EXE_coordinator");

fn args(out: &Path, run_id: &str) -> Vec<String> {
    [
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml"),
        "--islands",
        "2",
        "--generations",
        "40",
        "--set",
        "ga.population=6",
        "--set",
        "simulation.duration=0.05",
        "--quiet",
        "--local-evaluators",
        "2",
        "--run-id",
        run_id,
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

fn result_without_wall_time(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("wall_time_s");
    v
}

#[test]
#[ignore = "system test (process kills): .ci/run runs it with --ignored"]
fn killed_coordinator_resumes_to_the_uninterrupted_result() {
    let root = tempfile::tempdir().unwrap();
    let (whole, killed) = (root.path().join("whole"), root.path().join("killed"));
    let status = Command::new(COORDINATOR)
        .args(args(&whole, "resume-whole"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());

    let mut child = Command::new(COORDINATOR)
        .args(args(&killed, "resume-killed"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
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
        std::thread::sleep(Duration::from_millis(5));
    };
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "killed at generation {killed_at}, yet it exited cleanly"
    );
    assert!(
        !killed.join("result.json").exists(),
        "the killed run must not have finished"
    );

    let status = Command::new(COORDINATOR)
        .args([
            "--resume",
            &killed.display().to_string(),
            "--quiet",
            "--local-evaluators",
            "2",
            "--run-id",
            "resume-again",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(
        std::fs::read(whole.join("history.csv")).unwrap(),
        std::fs::read(killed.join("history.csv")).unwrap(),
        "history differs after a resume from generation {killed_at}"
    );
    assert_eq!(
        result_without_wall_time(&whole),
        result_without_wall_time(&killed)
    );
}

#[test]
fn resume_refuses_a_directory_without_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(COORDINATOR)
        .args(["--resume", &dir.path().display().to_string(), "--quiet"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("run-spec.toml") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

#[test]
fn a_directory_that_holds_a_run_is_refused_unless_overwrite_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let run = |extra: &[&str]| {
        Command::new(COORDINATOR)
            .args(args(&out, "refuse"))
            .args(extra)
            .output()
            .unwrap()
    };
    let files = || {
        ["checkpoint.bin", "cache.bin", "history.bin", "result.json"]
            .map(|name| std::fs::read(out.join(name)).ok())
    };
    assert!(run(&[]).status.success());
    let finished = files();
    assert!(finished.iter().all(Option::is_some));

    // The same command again: the finished run is kept, and the message says how to go on.
    let again = run(&[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success(), "{stderr}");
    assert!(
        stderr.contains("already holds a finished run") && stderr.contains("--overwrite"),
        "{stderr}"
    );
    assert!(files() == finished, "a refused run changed the directory");

    // A run that did not finish (a killed run leaves its checkpoint and no result): the
    // message points to --resume, and the checkpoint stays for it.
    std::fs::remove_file(out.join("result.json")).unwrap();
    let unfinished = files();
    let again = run(&[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success(), "{stderr}");
    assert!(
        stderr.contains("has not finished")
            && stderr.contains(&format!("coordinator --resume {}", out.display())),
        "{stderr}"
    );
    assert!(files() == unfinished, "a refused run changed the directory");

    // --overwrite replaces it with a run of its own from generation 0.
    let replaced = run(&["--overwrite", "--seed", "7"]);
    assert!(
        replaced.status.success(),
        "{}",
        String::from_utf8_lossy(&replaced.stderr)
    );
    let result = result_without_wall_time(&out);
    assert_eq!(result["generations"], 40, "{result}");
    assert_ne!(files()[0], unfinished[0], "the checkpoint was not replaced");
}
