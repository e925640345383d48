//! The `dashboard` command, and the same dashboard inside `coordinator --dashboard ADDR`: a web
//! page of every run on the bus, live.
//!
//! - [`board`]: what is known of every run, bounded and sanitised, and the JSON pages are sent.
//! - [`feed`]: the bus side: statuses, coordinators' tokens, histories, the connection.
//! - [`web`]: the HTTP side (axum): the embedded page, the board as JSON and as server-sent
//!   events, the time history.
//! - [`trace`]: a driveline run's best design simulated against the original, on demand.
//!
//! The page is plain HTML, CSS and JavaScript embedded in the binary (`assets/`), with its
//! curves drawn as SVG by hand: no front-end build, nothing fetched from elsewhere.

pub mod board;
pub mod feed;
pub mod trace;
pub mod web;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Result};
use clap::Parser;
use tokio::task::JoinHandle;
use zenoh::Session;

use self::board::SharedBoard;
pub use self::feed::Source;
use crate::bus::session::SessionOptions;
use crate::bus::BusError;

/// Serves a live web page of every run on the Zenoh bus: a client of the bus like an evaluator,
/// that only listens (it publishes nothing).
#[derive(Debug, Clone, Parser)]
#[command(
    name = "dashboard",
    version,
    after_help = "Example: dashboard --connect tcp/coordinator-host:7447\n\
                  then open http://127.0.0.1:8080/ in a browser. Ctrl-C stops it."
)]
pub struct DashboardArgs {
    /// Endpoint to connect to: a coordinator's --listen endpoint or a zenohd router
    /// (e.g. tcp/192.168.1.10:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Address the web page is served on (IP:PORT). Anyone who can reach it can watch the runs.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Zenoh JSON5 config file (TLS with the observer certificate, a router); see
    /// configs/zenoh-*.json5.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl DashboardArgs {
    fn session_options(&self) -> SessionOptions {
        SessionOptions {
            listen: Vec::new(),
            connect: self.connect.clone(),
            zenoh_config: self.zenoh_config.clone(),
            // As for evaluators: without a config file, only the endpoints given.
            multicast_scouting: self.zenoh_config.is_none().then_some(false),
        }
    }
}

/// Runs the dashboard until Ctrl-C (or SIGTERM).
pub async fn run_dashboard(args: DashboardArgs) -> Result<()> {
    if args.connect.is_empty() && args.zenoh_config.is_none() {
        bail!("nothing to connect to: give --connect ENDPOINT (a coordinator's --listen endpoint, e.g. tcp/HOST:7447, or a router's) or --zenoh-config FILE");
    }
    let options = args.session_options();
    let endpoints = connect_endpoints(&options)?;
    // The web address first: a port in use is reported before anything else is started.
    let listener = bind("--listen", &args.listen, uses_tls(&options)?).await?;
    let session = options.open().await?;
    let dashboard = Dashboard::start(listener, &session, Source::Remote { endpoints }).await?;
    eprintln!(
        "dashboard: open http://{}/ (Ctrl-C stops it)",
        dashboard.addr()
    );
    super::evaluator::shutdown_signal().await;
    drop(dashboard);
    if let Err(e) = session.close().await {
        tracing::debug!(error = %e, "session close");
    }
    Ok(())
}

/// `coordinator --dashboard ADDR`: binds the address before the coordinator's session opens, so
/// that an address in use stops the coordinator before any work starts.
pub async fn bind_for_coordinator(
    addr: Option<&str>,
    options: &SessionOptions,
) -> Result<Option<Listener>> {
    match addr {
        Some(addr) => Ok(Some(bind("--dashboard", addr, uses_tls(options)?).await?)),
        None => Ok(None),
    }
}

/// Serves the dashboard bound by [`bind_for_coordinator`] from the coordinator's own session.
pub async fn start_in_coordinator(
    listener: Option<Listener>,
    session: &Session,
    quiet: bool,
) -> Result<Option<Dashboard>> {
    let Some(listener) = listener else {
        return Ok(None);
    };
    let dashboard = Dashboard::start(listener, session, Source::Embedded).await?;
    if !quiet {
        eprintln!("dashboard: open http://{}/", dashboard.addr());
    }
    Ok(Some(dashboard))
}

/// The connect endpoints the session will use: the command line's, else its config file's.
fn connect_endpoints(options: &SessionOptions) -> Result<Vec<String>> {
    let config = options.to_config()?;
    let text = config.get_json("connect/endpoints").unwrap_or_default();
    Ok(serde_json::from_str(&text).unwrap_or_else(|_| vec![text]))
}

/// True when every endpoint of the session, connect and listen, is TLS.
fn uses_tls(options: &SessionOptions) -> Result<bool> {
    let config = options.to_config()?;
    let mut endpoints = Vec::new();
    for key in ["connect/endpoints", "listen/endpoints"] {
        let text = config.get_json(key).unwrap_or_default();
        endpoints.extend(serde_json::from_str::<Vec<String>>(&text).unwrap_or_default());
    }
    Ok(!endpoints.is_empty() && endpoints.iter().all(|e| e.starts_with("tls/")))
}

/// A bound web address, not yet served.
pub struct Listener {
    listener: tokio::net::TcpListener,
    addr: SocketAddr,
}

/// Binds the dashboard's web address `addr` (given as `flag`); warns when it is reachable from
/// other machines and the bus is not TLS.
pub async fn bind(flag: &str, addr: &str, bus_tls: bool) -> Result<Listener> {
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| {
        if e.kind() == std::io::ErrorKind::AddrInUse {
            anyhow::anyhow!("{flag} {addr}: the address is already in use (another dashboard, or another program, listens there); give another, e.g. {flag} 127.0.0.1:8081")
        } else {
            anyhow::anyhow!("{flag} {addr}: cannot listen there: {e} (give IP:PORT, e.g. {flag} 127.0.0.1:8080)")
        }
    })?;
    let addr = listener.local_addr()?;
    if !addr.ip().is_loopback() && !bus_tls {
        tracing::warn!(
            "the dashboard listens on {addr}, reachable from other machines: anyone who can reach it can watch the runs (plain HTTP, no login), and the bus has no TLS either; listen on 127.0.0.1 unless that is what you want (docs/guide/commands.md#dashboard)"
        );
    }
    Ok(Listener { listener, addr })
}

/// A running dashboard; dropping it stops it.
pub struct Dashboard {
    addr: SocketAddr,
    app: web::App,
    tasks: Vec<JoinHandle<()>>,
}

impl Dashboard {
    /// Feeds a board from `session` and serves it on `listener`.
    pub async fn start(
        listener: Listener,
        session: &Session,
        source: Source,
    ) -> Result<Self, BusError> {
        let board = Arc::new(SharedBoard::default());
        let mut tasks = feed::start(session, &board, &source).await?;
        let app = web::App::new(board, session.clone(), listener.addr.ip().is_loopback());
        let server = axum::serve(listener.listener, web::router(app.clone()));
        tasks.push(tokio::spawn(async move {
            if let Err(e) = server.await {
                tracing::error!(error = %e, "the dashboard's web server stopped");
            }
        }));
        Ok(Self {
            addr: listener.addr,
            app,
            tasks,
        })
    }

    /// Where the page is served.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Waits, at most `within`, until run `run_id` has ended on the board and every open page
    /// has been sent that: a coordinator that serves its own dashboard calls this before it
    /// exits, so that the pages show how the run ended.
    pub async fn settle(&self, run_id: &str, within: Duration) {
        let deadline = tokio::time::Instant::now() + within;
        let mut ticker = tokio::time::interval(Duration::from_millis(20));
        while tokio::time::Instant::now() < deadline {
            ticker.tick().await;
            let ended = self.app.board.read(|b| b.has_ended(run_id));
            if ended && self.app.pages_are_current() {
                return;
            }
        }
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}
