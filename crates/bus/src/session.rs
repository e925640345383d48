//! Opening a Zenoh session from command-line endpoints and an optional Zenoh config file.
//!
//! Without a config file the session is a peer that listens only where it is told to (so an
//! evaluator opens no port of its own) and connects where it is told to. A config file (TLS,
//! user/password, a router to connect to: see `configs/zenoh-*.json5`) is read first, and the
//! command-line endpoints then replace its lists.

use std::path::PathBuf;

use super::certificate::OwnCertificate;
use super::BusError;

/// How to open a session.
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`; none given means the config file's (or no
    /// listener without a file).
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/coordinator-host:7447`.
    pub connect: Vec<String>,
    /// A Zenoh JSON5 config file.
    pub zenoh_config: Option<PathBuf>,
    /// Multicast scouting (finds peers on the LAN without endpoints; adds about 0.5 s per open).
    /// `None` keeps the config file's setting, or Zenoh's default (on) without a file.
    pub multicast_scouting: Option<bool>,
}

impl SessionOptions {
    /// A peer on loopback for tests: explicit endpoints, no multicast scouting.
    pub fn loopback(listen: Vec<String>, connect: Vec<String>) -> Self {
        Self {
            listen,
            connect,
            zenoh_config: None,
            multicast_scouting: Some(false),
        }
    }

    /// The Zenoh config these options describe.
    pub fn to_config(&self) -> Result<zenoh::Config, BusError> {
        for endpoint in &self.listen {
            check_endpoint(Side::Listen, endpoint)?;
        }
        for endpoint in &self.connect {
            check_endpoint(Side::Connect, endpoint)?;
        }
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                BusError::Config(format!(
                    "cannot read Zenoh config {}: {} (see configs/zenoh-*.json5 for examples)",
                    path.display(),
                    zenoh_text(&e)
                ))
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| {
                BusError::Config(format!(
                    "invalid value {value} for Zenoh setting {key}: {}",
                    zenoh_text(&e)
                ))
            })
        };
        if self.zenoh_config.is_none() || !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        }
        if self.zenoh_config.is_none() || !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        }
        if let Some(on) = self.multicast_scouting {
            set(&mut config, "scouting/multicast/enabled", on.to_string())?;
        }
        if self.zenoh_config.is_none() {
            // Zenoh tries a connect endpoint that is not up yet after 1, 2, then every 4 s: an
            // evaluator started before its coordinator would then wait up to 4 s for it. Every
            // 100 ms instead (a refused TCP connect is cheap); a config file sets its own.
            let retry =
                r#"{"period_init_ms": 50, "period_max_ms": 100, "period_increase_factor": 2}"#;
            set(&mut config, "connect/retry", retry.into())?;
        }
        Ok(config)
    }

    /// Opens the session; refuses a TLS certificate of its own that has expired, and says in the
    /// log when one expires later.
    pub async fn open(&self) -> Result<zenoh::Session, BusError> {
        let config = self.to_config()?;
        let certificates = OwnCertificate::of(&config)?;
        for certificate in &certificates {
            certificate.check_valid(std::time::SystemTime::now())?;
        }
        // Unset, Zenoh's default: a peer.
        let mode = (config.get_json("mode").ok())
            .map(|m| m.trim_matches('"').to_string())
            .filter(|m| m != "null")
            .unwrap_or_else(|| "peer".into());
        let session = zenoh::open(config).await.map_err(|e| {
            let e = zenoh_text(&e);
            BusError::Zenoh(if mode == "client" {
                format!(
                    "cannot open the Zenoh session as a client of a router (connect {:?}): {e}; check that a router listens there (router --listen tcp/0.0.0.0:7447 on that host) and that every process of the run uses the same mode",
                    self.connect
                )
            } else {
                format!(
                    "cannot open the Zenoh session as a {mode} (listen {:?}, connect {:?}): {e}; check that the endpoints are valid (tcp/HOST:PORT) and a listen port is free",
                    self.listen, self.connect
                )
            })
        })?;
        for certificate in certificates {
            certificate.watch();
        }
        Ok(session)
    }
}

/// The Zenoh runtimes the `coordinator` and `evaluator` commands run on unless `ZENOH_RUNTIME` says
/// otherwise: all handed over to one worker thread (`app`). By default Zenoh runs six threads in
/// five runtimes, and a message goes from one to the next (a TCP link accepted by a listener is
/// polled by the acceptor's thread, which wakes an rx thread for every message), so on cores kept
/// busy by simulations each hop is a context switch: in a distributed run of the paper's problem
/// (two evaluator processes on 2 cores) one thread took half the context switches and 30 % of
/// the coordinator's CPU out (docs/guide/benchmarks.md#distributed-efficiency).
pub const ONE_ZENOH_RUNTIME: &str =
    "(acc: (handover: app), rx: (handover: app), tx: (handover: app), net: (handover: app))";

/// Sets `ZENOH_RUNTIME` to [`ONE_ZENOH_RUNTIME`] if it is not set, and checks it if it is. Zenoh
/// reads it once, when its first runtime starts, and setting the environment is sound only while
/// no other thread runs: call it first in `main`, before the async runtime is built.
pub fn choose_zenoh_runtime() -> Result<(), BusError> {
    match std::env::var(ZENOH_RUNTIME) {
        Err(std::env::VarError::NotPresent) => {
            std::env::set_var(ZENOH_RUNTIME, ONE_ZENOH_RUNTIME);
            Ok(())
        }
        Err(std::env::VarError::NotUnicode(_)) => Err(BusError::Config(format!(
            "{ZENOH_RUNTIME} is not valid UTF-8; unset it to run Zenoh on one thread, or see docs/guide/deployment.md"
        ))),
        Ok(value) => check_zenoh_runtime(&value),
    }
}

/// Runs a command's async work to its end on Zenoh's `app` runtime, instead of a tokio runtime
/// of its own: with [`ONE_ZENOH_RUNTIME`], a message that arrives and the task that takes it in
/// are then on one thread, and a hand-off between them is a task switch instead of a wake-up of
/// another thread. In a distributed run of the paper's problem (two evaluator processes on 2
/// cores) that took about 40 % of each evaluator's context switches out
/// (docs/guide/benchmarks.md#distributed-efficiency). Its worker threads are Zenoh's
/// (`ZENOH_RUNTIME`'s `app`: one unless set), and tasks that block run on its blocking pool as on
/// any tokio runtime. Call it from `main`, after [`choose_zenoh_runtime`].
pub fn block_on_zenoh_runtime<F: std::future::Future>(work: F) -> F::Output {
    let app: &tokio::runtime::Handle = &zenoh_runtime::ZRuntime::Application;
    app.block_on(work)
}

const ZENOH_RUNTIME: &str = "ZENOH_RUNTIME";

/// What Zenoh reads from `ZENOH_RUNTIME`: a setting for each of its runtimes, each optional.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ZenohRuntimes {
    #[serde(default)]
    app: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    acc: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    tx: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    rx: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    net: Option<zenoh_runtime::RuntimeParam>,
}

/// Parses `value` as Zenoh does (RON with implicit `Some`) and checks the thread counts, which
/// tokio refuses to be 0: Zenoh would panic on either.
fn check_zenoh_runtime(value: &str) -> Result<(), BusError> {
    let wrong = |why: String| {
        BusError::Config(format!(
            "{ZENOH_RUNTIME}={value:?} is not a Zenoh runtime setting: {why}; write it as \
             '(app: (worker_threads: 2), rx: (handover: app))' with the runtimes app, acc, tx, rx \
             and net, use '()' for Zenoh's defaults, or unset it to run Zenoh on one thread \
             (docs/guide/deployment.md)"
        ))
    };
    let runtimes = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str::<ZenohRuntimes>(value)
        .map_err(|e| wrong(e.to_string()))?;
    let named = [
        ("app", runtimes.app),
        ("acc", runtimes.acc),
        ("tx", runtimes.tx),
        ("rx", runtimes.rx),
        ("net", runtimes.net),
    ];
    for (name, param) in named {
        let Some(param) = param else { continue };
        if param.worker_threads == 0 || param.max_blocking_threads == 0 {
            return Err(wrong(format!(
                "{name} has worker_threads {} and max_blocking_threads {}, and both must be at least 1",
                param.worker_threads, param.max_blocking_threads
            )));
        }
    }
    Ok(())
}

/// Which list of endpoints one is from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Listen,
    Connect,
}

/// Refuses an endpoint Zenoh would not open, naming it: `<protocol>/<address>`, and for the IP
/// protocols a port from 1 to 65535 (or 0 to listen: any free port). Zenoh itself only warns of
/// a listener's bad port and retries a connect endpoint's for ever.
fn check_endpoint(side: Side, endpoint: &str) -> Result<(), BusError> {
    let (side, least_port) = match side {
        Side::Listen => ("listen", 0),
        Side::Connect => ("connect", 1),
    };
    let bad = |why: String| {
        BusError::Config(format!(
            "--{side} {endpoint}: {why}; an endpoint is <protocol>/<host>:<port>, e.g. tcp/0.0.0.0:7447 to listen or tcp/coordinator-host:7447 to connect"
        ))
    };
    let Some((protocol, address)) = endpoint.split_once('/') else {
        return Err(bad("no protocol".into()));
    };
    // Metadata (`?...`) and link settings (`#...`) follow the address.
    let address = address.split(['?', '#']).next().unwrap_or_default();
    if !matches!(protocol, "tcp" | "udp" | "tls" | "quic" | "ws") {
        return Ok(());
    }
    let Some((host, port)) = address.rsplit_once(':') else {
        return Err(bad("no port".into()));
    };
    if host.is_empty() {
        return Err(bad("no host".into()));
    }
    match port.parse::<u32>() {
        Ok(p) if (least_port..=65535).contains(&p) => Ok(()),
        _ => Err(bad(format!(
            "the port {port} is not from {least_port} to 65535"
        ))),
    }
}

/// Zenoh's error text without the places in Zenoh's source it carries (" at .../lib.rs:62."),
/// which say nothing to a user and name the build machine's paths.
fn zenoh_text(error: &dyn std::fmt::Display) -> String {
    let mut text = error.to_string();
    let mut from = 0;
    while let Some(found) = text[from..].find(" at ") {
        let at = from + found;
        let rest = &text[at + 4..];
        // A place is one word (a path) ending in `.rs:` and a line number.
        let word = rest.find(' ').unwrap_or(rest.len());
        let place = rest[..word].find(".rs:").and_then(|rs| {
            let digits = rest[rs + 4..]
                .chars()
                .take_while(char::is_ascii_digit)
                .count();
            (digits > 0).then_some(rs + 4 + digits)
        });
        let Some(length) = place else {
            from = at + 4;
            continue;
        };
        let mut end = at + 4 + length;
        if text[end..].starts_with('.') {
            end += 1;
        }
        text.replace_range(at..end, "");
        from = at;
    }
    text
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_zenoh_would_not_open_are_refused_by_name() {
        for (side, endpoint, part) in [
            (Side::Listen, "nonsense", "no protocol"),
            (Side::Listen, "tcp/127.0.0.1", "no port"),
            (Side::Connect, "tcp/:7447", "no host"),
            (
                Side::Connect,
                "tcp/127.0.0.1:99999",
                "the port 99999 is not from 1 to 65535",
            ),
            (
                Side::Connect,
                "tcp/127.0.0.1:0",
                "the port 0 is not from 1 to 65535",
            ),
            (
                Side::Listen,
                "tcp/0.0.0.0:7x",
                "the port 7x is not from 0 to 65535",
            ),
        ] {
            let message = check_endpoint(side, endpoint).unwrap_err().to_string();
            let flag = if side == Side::Listen {
                "--listen"
            } else {
                "--connect"
            };
            for expected in [&format!("{flag} {endpoint}"), part, "tcp/0.0.0.0:7447"] {
                assert!(message.contains(expected), "{expected:?} not in {message}");
            }
        }
        for (side, endpoint) in [
            (Side::Listen, "tcp/0.0.0.0:0"),
            (Side::Listen, "tcp/[::]:7447"),
            (Side::Connect, "tls/coordinator-host:7447"),
            (Side::Connect, "tcp/10.0.0.1:7447#iface=eth0"),
            (Side::Connect, "unixsock-stream//tmp/zenoh.sock"),
        ] {
            assert!(check_endpoint(side, endpoint).is_ok(), "{endpoint}");
        }
        let options = SessionOptions::loopback(vec![], vec!["tcp/127.0.0.1:99999".into()]);
        assert!(options.to_config().is_err());
    }

    #[test]
    fn zenoh_errors_lose_the_places_in_zenohs_source() {
        let text = "invalid port value at /home/u/.cargo/registry/src/x/zenoh-link-commons-1.10.2/src/lib.rs:62.";
        assert_eq!(zenoh_text(&text), "invalid port value");
        let two = "Unsupported file type at /a/b/lib.rs:1504. (more) Timeout at /c/d.rs:7";
        assert_eq!(zenoh_text(&two), "Unsupported file type (more) Timeout");
        let plain = "look at the router";
        assert_eq!(zenoh_text(&plain), plain);
        let mixed = "no one at the door; refused at /z/src/lib.rs:9.";
        assert_eq!(zenoh_text(&mixed), "no one at the door; refused");
    }

    #[test]
    fn zenoh_runtime_settings_are_read_as_zenoh_reads_them() {
        for good in [
            ONE_ZENOH_RUNTIME,
            "()",
            "(app: (worker_threads: 4), rx: (handover: app))",
        ] {
            assert!(check_zenoh_runtime(good).is_ok(), "{good}");
        }
        for (bad, says) in [
            ("(bogus: (worker_threads: 1))", "bogus"),
            ("(rx: (handover: nowhere))", "nowhere"),
            ("(app: (worker_threads: -1))", "worker_threads"),
            ("app: 2", "ZENOH_RUNTIME"),
            ("(rx: (worker_threads: 0))", "rx has worker_threads 0"),
            ("(tx: (max_blocking_threads: 0))", "max_blocking_threads 0"),
        ] {
            let message = check_zenoh_runtime(bad).unwrap_err().to_string();
            assert!(
                message.contains(says) && message.contains("docs/guide"),
                "{message}"
            );
        }
    }
}
