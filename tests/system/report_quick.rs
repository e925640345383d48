//! The paper-reproduction pipeline in quick mode: scripts/reproduce-paper.sh runs every step
//! (constants, FRF, modes, baseline, sensitivity, FGA and BGA over the bus, before/after), the
//! `report` binary writes REPORT.md, and the report's main table has a number in every measured
//! cell; the seed study's runs make no figures. A quick run refuses to write into report/.

use std::path::Path;
use std::process::Command;

#[test]
#[ignore = "system test (the report pipeline): .ci/run runs it with --ignored"]
fn quick_report_fills_every_row_of_the_table_with_a_number() {
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_driveline")).parent().unwrap();
    for binary in ["coordinator", "report"] {
        assert!(
            bin_dir.join(binary).exists(),
            "the {binary} binary is built beside driveline"
        );
    }
    let out = tempfile::tempdir().unwrap();
    let run = Command::new("bash")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/reproduce-paper.sh"
        ))
        .args(["--quick", "--out"])
        .arg(out.path())
        .env("BIN_DIR", bin_dir)
        .output()
        .expect("bash runs the script");
    assert!(
        run.status.success(),
        "script failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report = std::fs::read_to_string(out.path().join("REPORT.md")).unwrap();
    let rows: Vec<Vec<&str>> = report
        .lines()
        .skip_while(|l| !l.starts_with("| quantity |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect();
    assert!(rows.len() >= 18, "only {} rows:\n{report}", rows.len());
    for row in &rows {
        let measured: f64 = row[2]
            .parse()
            .unwrap_or_else(|_| panic!("row {row:?} has no number"));
        assert!(measured.is_finite(), "row {row:?}");
        assert!(!row[1].is_empty(), "row {row:?} has no paper value");
    }
    for figure in [
        "fga/before_after.png",
        "fga/spectra_before_after.png",
        "fga/convergence.png",
        "bga/convergence.png",
        "sensitivity/sensitivity.png",
        "model/frf.png",
    ] {
        assert!(out.path().join(figure).exists(), "{figure} missing");
    }
    // The seed study times its runs, so they make no figures (`--no-figures`).
    let seed_run = out.path().join("seeds/fga-1");
    assert!(seed_run.join("result.json").exists());
    for figure in [
        "convergence.png",
        "spectra_before_after.png",
        "before_after.json",
    ] {
        assert!(!seed_run.join(figure).exists(), "seeds/fga-1/{figure}");
    }
}

/// On a copy of the script in a project of its own, so that the real report/ is never at stake.
#[test]
fn a_quick_run_refuses_to_write_into_report() {
    let project = tempfile::tempdir().unwrap();
    let scripts = project.path().join("scripts");
    std::fs::create_dir_all(&scripts).unwrap();
    std::fs::create_dir_all(project.path().join("report")).unwrap();
    let script = scripts.join("reproduce-paper.sh");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/reproduce-paper.sh"),
        &script,
    )
    .unwrap();
    for out in ["report", "report/", "scripts/../report/fga"] {
        let run = Command::new("bash")
            .arg(&script)
            .args(["--quick", "--out", out])
            .current_dir(project.path())
            // No binaries and nothing to build them from: a run the check let through stops.
            .env("BIN_DIR", project.path().join("no-binaries"))
            .output()
            .expect("bash runs the script");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "--out {out}: {stderr}");
        assert!(
            stderr.contains("--quick would write its throw-away numbers into report/"),
            "--out {out}: {stderr}"
        );
        assert_eq!(
            std::fs::read_dir(project.path().join("report"))
                .unwrap()
                .count(),
            0,
            "--out {out} wrote into report/"
        );
    }
}
