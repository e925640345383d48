//! The `evaluator` command: its arguments, the problem builder over the one project loader, and
//! its run loop (`bin/evaluator.rs` only sets up logging).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;

use crate::bus::discovery::runs_on_bus;
use crate::bus::evaluator::{
    EvaluatorNode, EvaluatorOptions, ProblemBuilder, StatsHandle, DEFAULT_PREFETCH_PER_THREAD,
};
use crate::bus::session::SessionOptions;
use crate::bus::BusError;
use crate::project::Project;

/// Evaluates individuals for a dlga coordinator over Zenoh. Needs no project file: the model and
/// problem come from the coordinator, checked against the hash every work item carries.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "evaluator",
    version,
    after_help = "Example: evaluator --connect tcp/coordinator-host:7447 --run-id paper-1\n\
                  Stop it with Ctrl-C: running evaluations finish, queued ones go back to the coordinator."
)]
pub struct EvaluatorArgs {
    /// Endpoint to connect to: the coordinator's --listen endpoint or a zenohd router
    /// (e.g. tcp/192.168.1.10:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on (only needed if the coordinator connects to evaluators).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "K", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Items held per thread, running or queued (24 batches of the driveline's four lanes, so
    /// that a lease is worth its messages: 16 and 32 cost the paper's distributed run more
    /// coordinator CPU and 6 to 10 points of efficiency); raise it for objectives much faster
    /// than the driveline's.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_PREFETCH_PER_THREAD)]
    pub prefetch: usize,
    /// Run id of the coordinator to serve (its --run-id); without it, the only run on the bus.
    #[arg(long, value_name = "ID")]
    pub run_id: Option<String>,
    /// Zenoh JSON5 config file (TLS, user/password, router); see configs/zenoh-*.json5.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Seconds one work query may wait for the coordinator; a query that times out is retried.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0, value_parser = parse_query_timeout)]
    pub query_timeout: f64,
}

fn parse_query_timeout(text: &str) -> Result<f64, String> {
    parse_seconds(text, 3600.0)
}

/// Most evaluation threads one process starts: each has its own stack and queue, and a count
/// far beyond the machine's cores is a slip (a thread per design of a whole generation, a
/// core count of a cluster) that would otherwise end the process when memory runs out.
pub const MAX_THREADS: usize = 1024;

fn parse_threads(text: &str) -> Result<usize, String> {
    parse_thread_count(text, 1)
}

/// A thread count from `least` to [`MAX_THREADS`].
pub fn parse_thread_count(text: &str, least: usize) -> Result<usize, String> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match text.parse::<usize>() {
        Ok(k) if (least..=MAX_THREADS).contains(&k) => Ok(k),
        _ => Err(format!(
            "{text:?} is not a thread count from {least} to {MAX_THREADS} (this machine has {cores} cores; one thread per core is the default)"
        )),
    }
}

/// A command-line duration in seconds, from 0.1 to `max`.
pub fn parse_seconds(text: &str, max: f64) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && (0.1..=max).contains(&s) => Ok(s),
        _ => Err(format!(
            "{text:?} is not a number of seconds from 0.1 to {max}"
        )),
    }
}

impl EvaluatorArgs {
    fn session_options(&self) -> SessionOptions {
        SessionOptions {
            listen: self.listen.iter().cloned().collect(),
            connect: self.connect.clone(),
            zenoh_config: self.zenoh_config.clone(),
            // Without a config file, peers find each other only through the endpoints given:
            // multicast scouting would let unrelated runs on the LAN see each other.
            multicast_scouting: self.zenoh_config.is_none().then_some(false),
        }
    }
}

/// Builds the coordinator's spec with the one project loader, as the coordinator built it.
pub fn project_builder() -> ProblemBuilder {
    Arc::new(|text: &str| {
        Ok(Project::from_text("the coordinator's spec", text, &[])?.evaluated_problem()?)
    })
}

/// Runs an evaluator until Ctrl-C (or SIGTERM), or until the coordinator refuses it for good
/// (another protocol version, or caught returning a wrong fitness), which is an error. A spec
/// that does not build here is not: its items are given back and the evaluator goes on.
pub async fn run_evaluator(args: EvaluatorArgs, builder: ProblemBuilder) -> Result<(), BusError> {
    if args.connect.is_empty() && args.listen.is_none() && args.zenoh_config.is_none() {
        return Err(BusError::Config(
            "nothing to connect to: give --connect ENDPOINT (the coordinator's --listen endpoint, e.g. tcp/HOST:7447), --listen ENDPOINT, or --zenoh-config FILE".into(),
        ));
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let session = args.session_options().open().await?;
    let run_id = match &args.run_id {
        Some(id) => id.clone(),
        None => tokio::select! {
            _ = shutdown_signal() => {
                let _ = session.close().await;
                return Ok(());
            }
            run = the_only_run(&session) => run?,
        },
    };
    let mut options = EvaluatorOptions::new(&run_id, threads);
    options.prefetch_per_thread = args.prefetch.max(1);
    options.query_timeout = Duration::from_secs_f64(args.query_timeout);
    options.answer_info = true;
    let node = EvaluatorNode::start(session.clone(), options, builder).await?;
    tracing::info!(
        evaluator = node.id(),
        run = %run_id,
        threads,
        connect = ?args.connect,
        "evaluator ready; waiting for work"
    );
    let watch = tokio::spawn(say_why_no_work(
        session.clone(),
        run_id,
        node.stats_handle(),
    ));
    let fatal = tokio::select! {
        _ = shutdown_signal() => None,
        reason = node.fatal() => Some(reason),
    };
    watch.abort();
    tracing::info!("stopping: finishing running evaluations");
    let stats = node.stats();
    node.stop().await;
    if let Err(e) = session.close().await {
        tracing::debug!(error = %e, "session close");
    }
    tracing::info!(
        evaluated = stats.evaluated,
        work_replies = stats.work_replies,
        result_messages = stats.published,
        results_with_requests = stats.carried,
        "evaluator stopped"
    );
    match fatal {
        Some(reason) => Err(BusError::Config(reason)),
        None => Ok(()),
    }
}

/// How long to ask for the coordinators on the bus before taking the answer as complete.
const DISCOVERY_TIMEOUT: Duration = Duration::from_secs(2);

/// The run id of the only run on the bus, waiting for one to appear; several are an error.
async fn the_only_run(session: &zenoh::Session) -> Result<String, BusError> {
    let mut said = false;
    loop {
        let runs = runs_on_bus(session, DISCOVERY_TIMEOUT).await?;
        match runs.as_slice() {
            [run] => {
                tracing::info!(run = %run, "serving the only run on the bus");
                return Ok(run.clone());
            }
            [] => {
                if !said {
                    tracing::info!(
                        "no coordinator on the bus yet; waiting for one (or give --run-id)"
                    );
                    said = true;
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
            several => {
                return Err(BusError::Config(format!(
                    "several runs on the bus ({}): choose one with --run-id",
                    several.join(", ")
                )))
            }
        }
    }
}

/// While no work reply has come, says after a few seconds (and then every 30 s) which runs
/// the evaluator does see, so that a mistyped --run-id does not wait in silence.
async fn say_why_no_work(session: zenoh::Session, run_id: String, stats: StatsHandle) {
    let mut wait = Duration::from_secs(3);
    loop {
        tokio::time::sleep(wait).await;
        wait = Duration::from_secs(30);
        if stats.get().work_replies > 0 {
            return;
        }
        let runs = runs_on_bus(&session, DISCOVERY_TIMEOUT)
            .await
            .unwrap_or_default();
        if runs.is_empty() {
            tracing::warn!(run = %run_id, "no coordinator of any run is in reach yet; check --connect (the coordinator's --listen endpoint)");
        } else if !runs.contains(&run_id) {
            tracing::warn!(
                "no coordinator of run {run_id:?} is in reach; runs on the bus: {}; start the evaluator with --run-id set to one of them",
                runs.join(", ")
            );
        }
    }
}

/// Resolves on Ctrl-C or SIGTERM.
pub(crate) async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
