//! The `driveline` command end to end: every subcommand writes its files with the documented
//! columns, `--plot` writes PNGs, and bad input exits with a message instead of a panic.

use std::process::Command;

fn driveline(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_driveline"))
        .args(args)
        .output()
        .expect("driveline runs")
}

fn header(path: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect()
}

#[test]
fn simulate_writes_trace_summary_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let run = driveline(&[
        "simulate",
        "--out",
        out,
        "--plot",
        "--set",
        "simulation.duration=0.1",
        "--set",
        "simulation.output_interval=1e-4",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let columns = header(&dir.path().join("trace.csv"));
    assert_eq!(columns[0], "time_s");
    for node in [
        "flywheel",
        "gearbox_in",
        "gearbox_out",
        "joint",
        "differential_in",
        "differential_out",
        "wheel",
    ] {
        assert!(
            columns.contains(&format!("{node}_speed"))
                && columns.contains(&format!("{node}_accel")),
            "{columns:?}"
        );
    }
    assert!(
        columns.contains(&"lash_torque".to_string())
            && columns.contains(&"clutch_torque".to_string())
    );
    let rows = std::fs::read_to_string(dir.path().join("trace.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 1 + 1001, "0.1 s at 1e-4 s per row");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert!(
        summary["objectives"]["gearbox_out_speed_first_peak"]
            .as_f64()
            .unwrap()
            > 1.0
    );
    assert!(summary["objectives"]["lash_impacts"].as_f64().unwrap() >= 1.0);
    assert!(
        std::fs::metadata(dir.path().join("trace.png"))
            .unwrap()
            .len()
            > 10_000
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("gearbox_out") && stdout.contains("impacts"),
        "{stdout}"
    );
}

#[test]
fn frf_modes_spectrum_constants_write_their_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for args in [
        vec!["frf", "--out", out, "--points", "50", "--plot"],
        vec!["modes", "--out", out, "--fmax", "1500"],
        vec![
            "spectrum",
            "--out",
            out,
            "--fmax",
            "1500",
            "--set",
            "simulation.duration=0.1",
            "--plot",
        ],
        vec!["constants", "--out", out],
    ] {
        let run = driveline(&args);
        assert!(
            run.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        // Without --step the spectra are taken at the step where they have settled.
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            args[0] != "spectrum" || stdout.contains("moved by at most"),
            "{stdout}"
        );
    }
    let frf = header(&dir.path().join("frf.csv"));
    assert_eq!(&frf[..3], ["freq_hz", "flywheel_mag", "flywheel_phase_deg"]);
    let modes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("modes.json")).unwrap())
            .unwrap();
    let f: Vec<f64> = modes["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        f.windows(2).all(|w| w[0] < w[1]) && f.iter().any(|x| (x - 230.8).abs() < 1.0),
        "{f:?}"
    );
    let spectrum = header(&dir.path().join("spectrum.csv"));
    assert_eq!(&spectrum[..2], ["freq_hz", "flywheel_accel_amp"]);
    let last_freq: f64 = std::fs::read_to_string(dir.path().join("spectrum.csv"))
        .unwrap()
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last_freq > 1490.0 && last_freq <= 1500.0, "{last_freq}");
    let constants: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("constants.json")).unwrap())
            .unwrap();
    assert!((constants[0]["impedance"].as_f64().unwrap() - 3.846).abs() < 1e-3);
    assert!(dir.path().join("frf.png").exists() && dir.path().join("spectrum.png").exists());
}

#[test]
fn bad_input_exits_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for (args, expected) in [
        (
            vec!["simulate", "--out", out, "--set", "clutch.stiffness=-3"],
            "component 'clutch', field `stiffness` = -3",
        ),
        (
            vec![
                "simulate",
                "--out",
                out,
                "--config",
                "/nonexistent/file.toml",
            ],
            "cannot read the config file",
        ),
        (vec!["modes", "--out", out, "--fmax=-5"], "--fmax -5"),
        (
            vec!["frf", "--out", out, "--fmin", "10", "--fmax", "5"],
            "need 0 <= fmin < fmax",
        ),
        (vec!["simulate", "--out", out, "--step", "1"], "`step`"),
        // A window of 1.25e15 steps: refused, not a trace of petabytes that aborts.
        (
            vec!["simulate", "--out", out, "--duration", "1e9"],
            "more than the 10000000 one simulation may take",
        ),
        (
            vec!["frf", "--out", out, "--points", "100000000"],
            "need 2 to 1000000 frequencies",
        ),
        (
            vec!["sensitivity", "--out", out, "--levels", "3"],
            "--levels 3",
        ),
    ] {
        let run = driveline(&args);
        assert!(!run.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        // Refused before any work is announced.
        assert!(
            run.stdout.is_empty(),
            "{args:?} printed {:?}",
            String::from_utf8_lossy(&run.stdout)
        );
    }
}
