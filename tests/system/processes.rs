//! Helpers for the tests that drive processes: sending a signal, polling a condition from a
//! plain thread with a deadline (never a bare sleep standing in for synchronisation), and a
//! child killed when the test ends.

use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Sends signal `name` (`STOP`, `CONT`, `INT`...) to `child`.
pub fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill -{name}");
}

/// Calls `cond` every 10 ms until it holds, failing the test after `timeout`.
pub fn poll_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A child process that is killed, if still running, when the test ends; its stderr goes to a
/// file, shown when the test fails.
pub struct Running {
    pub child: Child,
    name: String,
    log: std::path::PathBuf,
}

impl Running {
    /// Starts `command` as `name`, its stderr into `dir/<name>.log`.
    pub fn start(name: &str, command: &mut Command, dir: &std::path::Path) -> Self {
        let log = dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("create a log file");
        let child = command
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start the {name}: {e}"));
        Self {
            child,
            name: name.to_string(),
            log,
        }
    }

    /// What it has logged so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits for it to exit, failing the test after `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let mut status = None;
        let child = &mut self.child;
        poll_until(&format!("the {} to exit", self.name), timeout, || {
            status = child.try_wait().expect("wait for a child");
            status.is_some()
        });
        status.expect("polled until it exited")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let ended = self.child.try_wait().ok().flatten();
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let state = ended.map_or("was still running".into(), |s| format!("had exited: {s}"));
            eprintln!("--- the {} {state}; its log ---\n{}", self.name, self.log());
        }
    }
}
