//! Headless Chromium for the dashboard tests, driven over its DevTools pipe
//! (`--remote-debugging-pipe`: JSON messages ended by a NUL byte, read by Chromium on file
//! descriptor 3 and written on 4), so that a test can keep a page open and read its live DOM as
//! a run advances, without a WebSocket client or a fixed port.
//!
//! [`Browser::launch`] returns `None`, after saying why, only where no Chromium is installed
//! (`.ci/run` installs Debian's `chromium` when it runs as root).

use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

/// How long one DevTools command may take.
const REPLY_TIMEOUT: Duration = Duration::from_secs(60);

/// The names the distributions give the browser.
const NAMES: [&str; 4] = [
    "chromium",
    "chromium-browser",
    "google-chrome",
    "google-chrome-stable",
];

/// A headless Chromium, closed when dropped.
pub struct Browser {
    child: Child,
    to_browser: std::io::PipeWriter,
    from_browser: mpsc::Receiver<Value>,
    next_id: u64,
    _profile: tempfile::TempDir,
}

/// An open tab: the DevTools session attached to it.
pub struct Page(String);

/// The first of [`NAMES`] on `PATH`, or `$CHROMIUM`.
fn find() -> Option<std::path::PathBuf> {
    if let Some(path) = std::env::var_os("CHROMIUM") {
        return Some(path.into());
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|dir| NAMES.iter().map(move |name| dir.join(name)))
        .find(|candidate| candidate.is_file())
}

impl Browser {
    /// Starts headless Chromium, or says why not and returns `None` if none is installed.
    pub fn launch(test: &str) -> Option<Browser> {
        let Some(binary) = find() else {
            eprintln!(
                "SKIP {test}: no Chromium found (tried $CHROMIUM and {} on PATH); install it (apt-get install chromium; .ci/run does as root)",
                NAMES.join(", ")
            );
            return None;
        };
        let profile = tempfile::tempdir().expect("a profile directory");
        let (browser_reads, to_browser) = std::io::pipe().expect("a pipe");
        let (from_browser, browser_writes) = std::io::pipe().expect("a pipe");
        let (read_fd, write_fd) = (browser_reads.as_raw_fd(), browser_writes.as_raw_fd());
        let mut command = Command::new(&binary);
        command
            .args([
                "--headless",
                // Containers and root: Chromium's sandbox needs namespaces they do not give.
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--disable-background-networking",
                "--remote-debugging-pipe",
                "--window-size=1400,1800",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        // SAFETY: between fork and exec only async-signal-safe calls (fcntl, dup2) on
        // descriptors this process owns. Copies are made above 10 first, so that moving them to 3
        // and 4 cannot overwrite one with the other; dup2 leaves the copies on 3 and 4 without
        // close-on-exec, so they, and only they, reach Chromium.
        unsafe {
            command.pre_exec(move || {
                let read = libc::fcntl(read_fd, libc::F_DUPFD_CLOEXEC, 10);
                let write = libc::fcntl(write_fd, libc::F_DUPFD_CLOEXEC, 10);
                if read < 0 || write < 0 || libc::dup2(read, 3) < 0 || libc::dup2(write, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", binary.display()));
        // Chromium's ends: closed here, so that its exit ends the reader below.
        drop((browser_reads, browser_writes));
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(from_browser);
            let mut message = Vec::new();
            while reader.read_until(0, &mut message).is_ok_and(|n| n > 0) {
                message.pop();
                if let Ok(value) = serde_json::from_slice::<Value>(&message) {
                    if tx.send(value).is_err() {
                        return;
                    }
                }
                message.clear();
            }
        });
        Some(Browser {
            child,
            to_browser,
            from_browser: rx,
            next_id: 0,
            _profile: profile,
        })
    }

    /// Sends a DevTools command (to a page's session, or to the browser) and returns its result.
    fn call(&mut self, page: Option<&Page>, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut message = json!({"id": id, "method": method, "params": params});
        if let Some(page) = page {
            message["sessionId"] = json!(page.0);
        }
        let mut bytes = message.to_string().into_bytes();
        bytes.push(0);
        self.to_browser
            .write_all(&bytes)
            .expect("write to Chromium's DevTools pipe");
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let reply = self
                .from_browser
                .recv_timeout(left)
                .unwrap_or_else(|e| panic!("no reply from Chromium to {method}: {e}"));
            // Events (no id) and replies to nothing asked are not ours.
            if reply["id"] == id {
                assert!(
                    reply.get("error").is_none(),
                    "Chromium refused {method}: {reply}"
                );
                return reply["result"].clone();
            }
        }
    }

    /// Opens `url` in a new tab.
    pub fn open(&mut self, url: &str) -> Page {
        let target = self.call(None, "Target.createTarget", json!({ "url": url }));
        let attached = self.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target["targetId"], "flatten": true}),
        );
        Page(
            attached["sessionId"]
                .as_str()
                .expect("a session id")
                .to_string(),
        )
    }

    /// The value of the JavaScript expression `expression` in `page` (JSON-like values only).
    pub fn eval(&mut self, page: &Page, expression: &str) -> Value {
        let result = self.call(
            Some(page),
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        );
        assert!(
            result.get("exceptionDetails").is_none(),
            "{expression} threw: {}",
            result["exceptionDetails"]
        );
        result["result"]["value"].clone()
    }

    /// Evaluates `expression` every 50 ms until it is `true`, failing the test after `timeout`
    /// with `what` and the page's text. An expression that throws (the page is still loading)
    /// is not true yet.
    pub fn wait_for(&mut self, page: &Page, what: &str, timeout: Duration, expression: &str) {
        let start = Instant::now();
        let guarded = format!(
            "(() => {{ try {{ return ({expression}); }} catch (e) {{ return false; }} }})()"
        );
        while self.eval(page, &guarded) != json!(true) {
            if start.elapsed() > timeout {
                let text = self.eval(page, "document.body ? document.body.innerText : ''");
                panic!("timed out after {timeout:?} waiting for {what} ({expression}); the page says:\n{text}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // Chromium closes when its DevTools pipe does; killed if it does not within 10 s.
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut bytes = json!({"id": 0, "method": "Browser.close"})
            .to_string()
            .into_bytes();
        bytes.push(0);
        let _ = self.to_browser.write_all(&bytes);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
