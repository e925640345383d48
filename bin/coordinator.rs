//! `coordinator`: runs the GA's islands and has their individuals evaluated over Zenoh, by
//! local evaluator threads and by any `evaluator` processes that connect (see `--help`).
//! The bus is `dlga::bus`; the GA is `dlga::ga`; this file wires them and writes the results.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dlga::bus::{wire::spec_hash, CoordinatorOptions, SessionOptions, ZenohEvaluator};
use dlga::ga::{Archipelago, RunResult};
use dlga::problem::Problem;

/// Runs a distributed GA optimisation: islands here, evaluations on any number of evaluators.
#[derive(Debug, Parser)]
#[command(
    name = "coordinator",
    version,
    after_help = "Example: coordinator --config configs/paper.toml --islands 4 --listen tcp/0.0.0.0:7447 --out out/\n\
                  then on other machines: evaluator --connect tcp/THIS-HOST:7447"
)]
struct Args {
    /// Project TOML file ([problem], [ga], [islands] and the model).
    #[arg(long, value_name = "FILE", default_value = "configs/paper.toml")]
    config: PathBuf,
    /// Number of islands (replaces [islands] count).
    #[arg(long, value_name = "N")]
    islands: Option<u64>,
    /// Random seed (replaces [ga] seed).
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Generations (replaces [ga] generations).
    #[arg(long, value_name = "G")]
    generations: Option<u64>,
    /// Directory for result.json, history.csv and a copy of the config.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run id: evaluators serve the run whose id they are given.
    #[arg(long, value_name = "ID", default_value = "default")]
    run_id: String,
    /// Endpoint to listen on for evaluators (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Endpoint to connect to (a zenohd router, or evaluators that listen); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Evaluator threads in this process (default: one per core; 0: remote evaluators only).
    #[arg(long, value_name = "K")]
    local_evaluators: Option<usize>,
    /// Zenoh JSON5 config file (TLS, user/password, router); see configs/zenoh-*.json5.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

fn set(doc: &mut toml::Table, table: &str, key: &str, value: Option<u64>) -> Result<()> {
    let Some(value) = value else { return Ok(()) };
    let value = i64::try_from(value).with_context(|| format!("--{key} {value} is too large"))?;
    let entry = doc
        .entry(table)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(t) = entry.as_table_mut() else {
        bail!("[{table}] in the config is not a table");
    };
    t.insert(key.into(), toml::Value::Integer(value));
    Ok(())
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Args::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn run(args: Args) -> Result<()> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("cannot read the config {}", args.config.display()))?;
    let mut doc: toml::Table = text
        .parse()
        .with_context(|| format!("{} is not valid TOML", args.config.display()))?;
    set(&mut doc, "islands", "count", args.islands)?;
    set(&mut doc, "ga", "generations", args.generations)?;
    // The spec evaluators build from is the document with the overrides applied, so that its
    // hash names exactly what is optimised.
    let spec = toml::to_string(&doc).context("cannot re-encode the config")?;
    let problem = dlga::problem::build(&doc).context("cannot build the problem")?;
    let mut archipelago = Archipelago::from_document(&doc, problem.variables(), args.seed)
        .context("invalid [ga] or [islands]")?;

    let local = args
        .local_evaluators
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let session = SessionOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        zenoh_config: args.zenoh_config.clone(),
        multicast_scouting: args.zenoh_config.is_none().then_some(false),
    }
    .open()
    .await?;
    let mut options = CoordinatorOptions::new(&args.run_id, &spec, problem.variables().len());
    options.local_evaluators = local;
    let local_problem: Arc<dyn Problem> = problem.clone();
    options.local_builder = Some(Arc::new(move |_: &str| Ok(local_problem.clone())));
    let mut evaluator = ZenohEvaluator::start(session.clone(), options).await?;
    let monitor = evaluator.monitor();
    if local == 0 && !args.quiet {
        eprintln!(
            "waiting for evaluators: evaluator --connect <{}> --run-id {}",
            args.listen
                .first()
                .map_or("this coordinator's endpoint", String::as_str),
            args.run_id
        );
    }

    let started = Instant::now();
    let quiet = args.quiet;
    let (result, evaluator) =
        tokio::task::spawn_blocking(move || -> Result<(RunResult, ZenohEvaluator)> {
            while archipelago.stop_reason().is_none() {
                let record = archipelago
                    .step(&mut evaluator)
                    .map_err(|e| anyhow::anyhow!("generation failed: {e}"))?;
                let islands: Vec<_> = record
                    .islands
                    .iter()
                    .map(
                        |i| serde_json::json!({"island": i.island, "best": i.best, "mean": i.mean}),
                    )
                    .collect();
                monitor.publish_status(serde_json::json!({
                    "generation": record.generation,
                    "best_fitness": record.best_fitness,
                    "best_island": record.best_island,
                    "islands": islands,
                }));
                if !quiet {
                    let bus = monitor.bus_status();
                    eprintln!(
                        "generation {:>4}  best {:<14.6e} {} evaluators  {:.0} eval/s",
                        record.generation, record.best_fitness, bus.evaluators, bus.rate
                    );
                }
            }
            Ok((archipelago.result(), evaluator))
        })
        .await
        .context("the optimisation thread panicked")??;
    let wall = started.elapsed().as_secs_f64();
    evaluator.close().await;
    let _ = session.close().await;

    println!(
        "best fitness {} (island {})",
        result.best_fitness, result.best_island
    );
    for (name, value) in result.variables.iter().zip(&result.best_genes) {
        println!("  {name} = {value}");
    }
    if let Some(dir) = &args.out {
        write_out(dir, &args.config, &text, &spec, &result, wall)?;
    }
    Ok(())
}

fn write_out(
    dir: &Path,
    config: &Path,
    text: &str,
    spec: &str,
    result: &RunResult,
    wall: f64,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let best: serde_json::Map<String, serde_json::Value> = result
        .variables
        .iter()
        .zip(&result.best_genes)
        .map(|(n, v)| (n.clone(), serde_json::json!(v)))
        .collect();
    let per_island: Vec<f64> = result
        .history
        .last()
        .map(|g| g.islands.iter().map(|i| i.best).collect())
        .unwrap_or_default();
    let json = serde_json::json!({
        "best_genes": best,
        "best_fitness": result.best_fitness,
        "best_island": result.best_island,
        "evaluations": result.evaluations,
        "cache_hits": result.cache_hits,
        "failures": result.failures,
        "generations": result.generations,
        "per_island_best": per_island,
        "seed": result.seed,
        "config_hash": format!("{:016x}", spec_hash(spec)),
        "wall_time_s": wall,
    });
    let path = dir.join("result.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    let path = dir.join("history.csv");
    let mut csv = csv::Writer::from_path(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    for row in result.island_rows() {
        csv.serialize(row)?;
    }
    csv.flush()?;
    let name = config
        .file_name()
        .map_or_else(|| "config.toml".into(), |n| n.to_os_string());
    std::fs::write(dir.join(name), text)?;
    Ok(())
}
