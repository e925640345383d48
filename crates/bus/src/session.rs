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

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}
