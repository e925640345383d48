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
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                BusError::Config(format!(
                    "cannot read Zenoh config {}: {e} (see configs/zenoh-*.json5 for examples)",
                    path.display()
                ))
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| {
                BusError::Config(format!(
                    "invalid value {value} for Zenoh setting {key}: {e}"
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
        let mode = config
            .get_json("mode")
            .map(|m| m.trim_matches('"').to_string())
            .unwrap_or_else(|_| "peer".into());
        let session = zenoh::open(config).await.map_err(|e| {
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

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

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
