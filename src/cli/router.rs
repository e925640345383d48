//! The `router` command: a Zenoh router built from the project's own zenoh crate (what zenohd
//! runs, without its plugins), for routed deployments where the coordinator and every evaluator
//! are clients of a router (`bin/router.rs` only sets up logging).

use std::path::PathBuf;

use clap::Parser;

use super::evaluator::shutdown_signal;
use crate::bus::session::SessionOptions;
use crate::bus::BusError;

/// Routes the bus between Zenoh clients (coordinators, evaluators, observers) and other routers.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "router",
    version,
    after_help = "Example: router --listen tcp/0.0.0.0:7447\n\
                  then: coordinator --zenoh-config configs/zenoh-router-client.json5 --connect tcp/ROUTER-HOST:7447\n\
                  and:  evaluator --zenoh-config configs/zenoh-router-client.json5 --connect tcp/ROUTER-HOST:7447"
)]
pub struct RouterArgs {
    /// Endpoint where clients and other routers connect (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Another router to link to (e.g. tcp/other-router:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh JSON5 config file (TLS, user/password, ACL); its mode is set to router.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// Runs the router until Ctrl-C (or SIGTERM).
pub async fn run_router(args: RouterArgs) -> Result<(), BusError> {
    if args.listen.is_empty() && args.zenoh_config.is_none() {
        return Err(BusError::Config(
            "give the endpoint where clients connect, e.g. --listen tcp/0.0.0.0:7447 (or a --zenoh-config with listen endpoints)".into(),
        ));
    }
    let options = SessionOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        zenoh_config: args.zenoh_config.clone(),
        // Routers, like our peers, find each other only through the endpoints given.
        multicast_scouting: args.zenoh_config.is_none().then_some(false),
    };
    let mut config = options.to_config()?;
    config
        .insert_json5("mode", "\"router\"")
        .map_err(|e| BusError::Config(format!("cannot set the Zenoh mode to router: {e}")))?;
    let session = zenoh::open(config).await.map_err(|e| {
        BusError::Zenoh(format!(
            "cannot start the router (listen {:?}, connect {:?}): {e}; check that the listen port is free and the endpoints are valid (tcp/HOST:PORT)",
            args.listen, args.connect
        ))
    })?;
    tracing::info!(listen = ?args.listen, connect = ?args.connect, zid = %session.zid(), "router ready");
    shutdown_signal().await;
    tracing::info!("router stopping");
    if let Err(e) = session.close().await {
        tracing::debug!(error = %e, "session close");
    }
    Ok(())
}
