//! Bad project files given to the coordinator are refused by the one project loader, with the
//! file, the key and what is allowed named, before any session is opened.

use std::process::Command;

#[test]
fn misspelt_table_is_refused_by_the_coordinator() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("typo.toml");
    std::fs::write(
        &config,
        "[problem]\nkind = \"sphere\"\ndimension = 2\n\n[gaa]\npopulation = 10\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["--config", &config.display().to_string(), "--quiet"])
        .args(["--out", &dir.path().join("out").display().to_string()])
        .output()
        .expect("run the coordinator");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for part in ["typo.toml", "unknown top-level key `gaa`", "ga, islands"] {
        assert!(err.contains(part), "{part:?} not in: {err}");
    }
}

/// A thread count far beyond any machine's cores is refused by name before any thread starts
/// (100,000 threads ended the process when their stacks ran out of memory), by the coordinator
/// and by the evaluator, and an evaluator without threads is refused too.
#[test]
fn thread_counts_beyond_the_bound_are_refused_before_any_thread_starts() {
    let runs = [
        (
            env!("CARGO_BIN_EXE_coordinator"),
            "--local-evaluators",
            "100000",
            "from 0 to 1024",
        ),
        (
            env!("CARGO_BIN_EXE_evaluator"),
            "--threads",
            "100000",
            "from 1 to 1024",
        ),
        (
            env!("CARGO_BIN_EXE_evaluator"),
            "--threads",
            "0",
            "from 1 to 1024",
        ),
    ];
    for (binary, flag, value, allowed) in runs {
        let out = Command::new(binary)
            .args([flag, value, "--connect", "tcp/127.0.0.1:9"])
            .output()
            .expect("run the binary");
        assert!(!out.status.success(), "{flag} {value} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        for part in [flag, value, allowed, "cores"] {
            assert!(err.contains(part), "{part:?} not in: {err}");
        }
    }
}
