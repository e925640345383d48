//! The `coordinator` command: runs the GA's islands in this process and has their individuals
//! evaluated over Zenoh, by local evaluator threads and by any `evaluator` processes that join;
//! shows a progress bar per island and writes result.json, history.csv, the config and figures.
//!
//! With `--host-islands A-B` the process runs only those islands of the archipelago; other
//! coordinator processes with the same run id and config run the rest, and migrants cross between
//! them over Zenoh ([`crate::bus::migrants`]): synchronously by default, so that every island's
//! history is that of a one-process run, or with `--async-migration` without waiting.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::checkpoints::{self, Checkpoints, Extents};
use super::run_status::{RunReport, RunShape};
use crate::bus::migrants::check_peer_specs;
use crate::bus::{
    coordinator::BusStatus, wire::spec_hash, CoordinatorOptions, MigrantBus, MigrationMode,
    SessionOptions, ZenohEvaluator,
};
use crate::ga::migration::{MigrantExchange, NoExchange};
use crate::ga::{Algorithm, Archipelago, GaConfig, GenerationRecord, RunResult};
use crate::model::spectrum::converged_trace;
use crate::model::{SimOptions, Trace};
use crate::plot::{self, Figure, Panel, Series};
use crate::problem::Problem;
use crate::project::Project;

/// Runs a distributed GA optimisation: islands here, evaluations on any number of evaluators.
#[derive(Debug, Parser)]
#[command(
    name = "coordinator",
    version,
    after_help = "Example: coordinator --config configs/paper.toml --islands 4 --listen tcp/0.0.0.0:7447 --out out/\n\
                  then on other machines: evaluator --connect tcp/THIS-HOST:7447"
)]
pub struct Args {
    /// Project TOML file ([problem], [ga], [islands] and the model).
    #[arg(long, value_name = "FILE", default_value = "configs/paper.toml")]
    pub config: PathBuf,
    /// Number of islands (replaces [islands] count).
    #[arg(long, value_name = "N")]
    pub islands: Option<u64>,
    /// Random seed (replaces [ga] seed).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Generations (replaces [ga] generations).
    #[arg(long, value_name = "G")]
    pub generations: Option<u64>,
    /// Directory for result.json, history.csv, a copy of the config and the checkpoints that
    /// --resume continues from. A directory that already holds a run is refused unless
    /// --overwrite is given.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace the run that the --out directory already holds (its checkpoint, fitness cache,
    /// history and results). Without it such a directory is refused, so that a run is never
    /// lost to a command that was meant to resume it.
    #[arg(long)]
    pub overwrite: bool,
    /// No figures in the run directory (convergence.png and, for the driveline problem, the
    /// original against the optimised design, with the simulations they take): for a study that
    /// times its runs.
    #[arg(long)]
    pub no_figures: bool,
    /// Run id: evaluators serve the run whose id they are given.
    #[arg(long, value_name = "ID", default_value = "default")]
    pub run_id: String,
    /// Endpoint to listen on for evaluators (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to (a zenohd router, or evaluators that listen); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Evaluator threads in this process (default: one per core; 0: remote evaluators only).
    #[arg(long, value_name = "K", value_parser = parse_local_evaluators)]
    pub local_evaluators: Option<usize>,
    /// Zenoh JSON5 config file (TLS, user/password, router); see configs/zenoh-*.json5.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Continue the run whose --out directory this is, from its last checkpoint (the config,
    /// seed and overrides are those the run started with).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["islands", "seed", "generations", "overrides"])]
    pub resume: Option<PathBuf>,
    /// Run only these islands of the archipelago: A-B or A, within 0..N-1 (default: all). Start
    /// the other islands in other coordinator processes with the same --run-id, config and
    /// overrides; migrants cross between them over Zenoh.
    #[arg(long, value_name = "A-B")]
    pub host_islands: Option<String>,
    /// With --host-islands: take in whatever migrants have arrived instead of waiting for them.
    /// Faster when the processes run at different speeds, but the result depends on timing and
    /// is NOT reproducible.
    #[arg(long, requires = "host_islands")]
    pub async_migration: bool,
    /// With --host-islands: end this process when it has waited this many seconds for the
    /// migrants of islands hosted elsewhere (default: wait for ever, saying so every 30 s); its
    /// checkpoint stays, for --resume.
    #[arg(long, value_name = "SECONDS", requires = "host_islands", conflicts_with = "async_migration", value_parser = parse_migration_timeout)]
    pub migration_timeout: Option<f64>,
    /// Seconds an evaluator may hold work without returning any result before its work goes
    /// to others (a hung or very slow machine); keep it well above one evaluation's time.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0, value_parser = parse_lease_timeout)]
    pub lease_timeout: f64,
    /// Re-evaluate this fraction of every evaluator's results here (e.g. 0.05) and compare the
    /// bits: an evaluator whose fitness differs gets no more work, and the run is replayed
    /// without its results, so that it ends as if it had never taken part.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0, value_parser = parse_fraction)]
    pub verify: f64,
    /// Seed of the choice of the results to verify (default: a random one, so that no evaluator
    /// can tell which of its results will be checked).
    #[arg(long, value_name = "S", requires = "verify")]
    pub verify_seed: Option<u64>,
    /// Override a value: PATH=VALUE, e.g. ga.population=40 or clutch.damping=5 (repeatable).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<String>,
    /// Serve the live dashboard of the runs on this coordinator's bus on ADDR (IP:PORT, e.g.
    /// 127.0.0.1:8080), as the dashboard command does.
    #[arg(long, value_name = "ADDR")]
    pub dashboard: Option<String>,
}

fn parse_lease_timeout(text: &str) -> Result<f64, String> {
    super::evaluator::parse_seconds(text, 86_400.0)
}

fn parse_migration_timeout(text: &str) -> Result<f64, String> {
    super::evaluator::parse_seconds(text, 7.0 * 86_400.0)
}

fn parse_local_evaluators(text: &str) -> Result<usize, String> {
    super::evaluator::parse_thread_count(text, 0)
}

fn parse_fraction(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(f) if (0.0..=1.0).contains(&f) => Ok(f),
        _ => Err(format!("{text:?} is not a fraction from 0 to 1")),
    }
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

/// The islands named by `--host-islands` (`A-B` or `A`) of a run of `n` islands.
pub fn parse_host_islands(value: &str, n: usize) -> Result<Vec<u32>> {
    let last = n.saturating_sub(1);
    let bad = || {
        anyhow::anyhow!(
            "--host-islands {value:?}: expected A-B or A with 0 <= A <= B <= {last} (the run has {n} islands, 0..{last})"
        )
    };
    let (a, b) = match value.split_once('-') {
        Some((a, b)) => (a.trim(), b.trim()),
        None => (value.trim(), value.trim()),
    };
    let a: u32 = a.parse().map_err(|_| bad())?;
    let b: u32 = b.parse().map_err(|_| bad())?;
    if a > b || b as usize > last || n == 0 {
        return Err(bad());
    }
    Ok((a..=b).collect())
}

/// The run as this process will carry it out, before any session is opened.
struct Plan {
    /// Where the document came from (the config file, or the run directory's copy on resume).
    config_path: PathBuf,
    out: Option<PathBuf>,
    project: Project,
    /// The document with the overrides applied, as TOML text: what evaluators build from.
    spec: String,
    problem: Arc<dyn Problem>,
    archipelago: Archipelago,
    hosted: Vec<u32>,
    /// What of the run directory's cache and history files the resumed checkpoint holds (none
    /// for a new run).
    extents: Extents,
}

/// Runs the optimisation to the end.
pub async fn run(args: Args) -> Result<()> {
    let (config_path, out, project) = load(&args)?;
    if GaConfig::from_document(&project.doc, None).is_ok_and(|c| c.algorithm == Algorithm::Nsga2) {
        return super::pareto::run(&args, &config_path, out.as_deref(), &project).await;
    }
    let plan = plan(&args, config_path, out, project)?;
    let options = SessionOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        zenoh_config: args.zenoh_config.clone(),
        multicast_scouting: args.zenoh_config.is_none().then_some(false),
    };
    let web = super::dashboard::bind_for_coordinator(args.dashboard.as_deref(), &options).await?;
    let session = options.open().await?;
    let dashboard = super::dashboard::start_in_coordinator(web, &session, args.quiet).await?;
    let (evaluator, exchange) = start_bus(&args, &plan, &session).await?;
    let doc = &plan.project.doc;
    let generations = GaConfig::from_document(doc, args.seed)
        .map(|c| c.termination.generations)
        .unwrap_or(0);
    let objective = crate::problem::ProblemSpec::from_document(doc)
        .map(|spec| spec.objective_label())
        .unwrap_or_default();
    let progress = IslandProgress::new(&plan.hosted, generations, &objective, args.quiet);
    let shape = RunShape {
        doc,
        variables: plan.problem.variables(),
        generations,
        hosted: &plan.hosted,
        island_count: plan.archipelago.islands().len(),
        history: plan.archipelago.history(),
    };
    let report = RunReport::start(&session, &args.run_id, shape, evaluator.monitor()).await?;
    let started = Instant::now();
    let archipelago = plan.archipelago;
    let checkpoint_dir = plan.out.clone().map(|dir| (dir, plan.extents));
    let reports = report.clone();
    let (result, evaluator) = tokio::task::spawn_blocking(move || {
        run_generations(
            archipelago,
            evaluator,
            exchange,
            checkpoint_dir,
            progress,
            reports,
        )
    })
    .await
    .context("the optimisation thread panicked")??;
    let wall = started.elapsed().as_secs_f64();
    report.finished(result.stop, &evaluator).await?;
    if let Some(dashboard) = &dashboard {
        dashboard.settle(&args.run_id, DASHBOARD_SETTLE).await;
    }
    let bus = evaluator.bus_status();
    evaluator.close().await;
    let _ = session.close().await;

    println!(
        "best fitness {} (island {})",
        result.best_fitness, result.best_island
    );
    for (name, value) in result.variables.iter().zip(&result.best_genes) {
        println!("  {name} = {value}");
    }
    if let Some(dir) = &plan.out {
        write_out(
            dir,
            &plan.config_path,
            &plan.project.text,
            &plan.spec,
            &result,
            &plan.hosted,
            wall,
        )?;
        // Apart from result.json, which must not depend on how the work was spread.
        let path = dir.join("bus.json");
        std::fs::write(&path, serde_json::to_string_pretty(&bus)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        if !args.no_figures {
            write_figures(dir, doc, &result)?;
        }
    }
    Ok(())
}

/// Reads the project (on resume, the run directory's copy) and applies the command line: the
/// document, where it came from, and the run directory.
pub(super) fn load(args: &Args) -> Result<(PathBuf, Option<PathBuf>, Project)> {
    // A resumed run takes its document from the run directory, so that it continues exactly
    // what was started, whatever the config file says now.
    let (config_path, out) = match &args.resume {
        Some(dir) => (
            dir.join(RUN_SPEC),
            Some(args.out.clone().unwrap_or_else(|| dir.clone())),
        ),
        None => (args.config.clone(), args.out.clone()),
    };
    if let Some(dir) = out.as_deref() {
        if starts_afresh(args, dir) && !args.overwrite {
            refuse_a_run_directory(dir)?;
        }
    }
    let overrides = if args.resume.is_none() {
        args.overrides
            .iter()
            .map(|o| o.parse::<crate::model::Override>())
            .collect::<Result<Vec<_>, _>>()?
    } else {
        Vec::new()
    };
    let mut project = Project::load(Some(&config_path), &overrides)?;
    if args.resume.is_none() {
        let doc = &mut project.doc;
        set(doc, "islands", "count", args.islands)?;
        set(doc, "ga", "generations", args.generations)?;
        set(doc, "ga", "seed", args.seed)?;
    }
    Ok((config_path, out, project))
}

/// Whether the run writes into `dir` from its start: anything but a run resumed in its own
/// directory, which continues what is there.
fn starts_afresh(args: &Args, dir: &Path) -> bool {
    args.resume.as_deref() != Some(dir)
}

/// Makes `dir` the run directory of this run, whose document is `spec`: created if need be, the
/// result of a run it replaces removed (until this one finishes, that result must not pass for
/// its own, nor make the directory look finished), and the document written.
pub(super) fn prepare_run_directory(args: &Args, dir: &Path, spec: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    if starts_afresh(args, dir) {
        let result = dir.join(RESULT);
        match std::fs::remove_file(&result) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot remove {}", result.display()));
            }
            _ => {}
        }
    }
    write_atomically(&dir.join(RUN_SPEC), spec.as_bytes())
}

/// Refuses `dir` as the --out directory of a new run (or of a run resumed from elsewhere) if it
/// holds a run already: its checkpoint would be overwritten by the first generation, and its
/// result by the last.
fn refuse_a_run_directory(dir: &Path) -> Result<()> {
    let shown = dir.display();
    if dir.join(RESULT).exists() {
        anyhow::bail!(
            "--out {shown} already holds a finished run ({RESULT}); write this run to another \
             --out directory, or pass --overwrite to replace that one"
        );
    }
    if !dir.join(CHECKPOINT).exists() {
        return Ok(());
    }
    anyhow::bail!(
        "--out {shown} already holds a run that has not finished (its checkpoint, {CHECKPOINT}); \
         continue it with `coordinator --resume {shown}`, write this run to another --out \
         directory, or pass --overwrite to replace it"
    );
}

/// Builds the problem and the archipelago of the project `load` read (and, on resume, its
/// checkpoint), and writes the run's spec.
fn plan(args: &Args, config_path: PathBuf, out: Option<PathBuf>, project: Project) -> Result<Plan> {
    let doc = &project.doc;
    // The spec evaluators build from is the document with the overrides applied, so that its
    // hash names exactly what is optimised.
    let spec = toml::to_string(doc).context("cannot re-encode the config")?;
    let problem = project.problem().context("cannot build the problem")?;
    let mut archipelago = Archipelago::from_document(doc, problem.variables(), None)
        .context("invalid [ga] or [islands]")?;
    let (checkpoint, extents) =
        checkpoints::read_resumed::<crate::ga::Checkpoint>(args.resume.as_deref())?;
    let n = archipelago.islands().len();
    // A resumed process hosts what it hosted before unless told otherwise (and the checkpoint
    // then refuses a different set).
    let hosted = hosted_islands(args, checkpoint.as_ref().map(|c| c.hosted.as_slice()), n)?;
    archipelago
        .host_only(&hosted)
        .map_err(|e| anyhow::anyhow!("--host-islands: {e}"))?;
    if let (Some(dir), Some(checkpoint)) = (&args.resume, checkpoint) {
        archipelago = archipelago
            .resume(checkpoint)
            .map_err(|e| anyhow::anyhow!("cannot resume from {}: {e}", dir.display()))?;
    }
    if let Some(dir) = &out {
        prepare_run_directory(args, dir, &spec)?;
    }
    Ok(Plan {
        config_path,
        out,
        project,
        spec,
        problem,
        archipelago,
        hosted,
        extents,
    })
}

/// The bus side of the run: the dispatcher with its local evaluators, and for a split run the
/// migrants exchange with the other processes.
async fn start_bus(
    args: &Args,
    plan: &Plan,
    session: &zenoh::Session,
) -> Result<(ZenohEvaluator, Box<dyn MigrantExchange + Send>)> {
    let local = args
        .local_evaluators
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let variables = plan.problem.variables().len();
    let mut options = CoordinatorOptions::new(&args.run_id, &plan.spec, variables);
    options.local_evaluators = local;
    options.dispatcher.lease_timeout = std::time::Duration::from_secs_f64(args.lease_timeout);
    options.dispatcher.verify_fraction = args.verify;
    options.dispatcher.verify_seed = args.verify_seed;
    let split = plan.hosted.len() < plan.archipelago.islands().len();
    let exchange = migrant_exchange(
        args,
        session,
        &plan.spec,
        split.then_some(&plan.hosted),
        &mut options,
    )
    .await?;
    let local_problem: Arc<dyn Problem> = plan.problem.clone();
    options.local_builder = Some(Arc::new(move |_: &str| Ok(local_problem.clone())));
    let evaluator = ZenohEvaluator::start(session.clone(), options).await?;
    if local == 0 && !args.quiet {
        say_waiting(args);
    }
    Ok((evaluator, exchange))
}

/// The exchange of migrants with the other processes of a run split over processes (`hosted`:
/// this process's islands; `None` when it hosts them all, and nothing is exchanged), with the
/// dispatcher's `options` set for a split run. Shared by the single- and multi-objective loops.
pub(super) async fn migrant_exchange(
    args: &Args,
    session: &zenoh::Session,
    spec: &str,
    hosted: Option<&Vec<u32>>,
    options: &mut CoordinatorOptions,
) -> Result<Box<dyn MigrantExchange + Send>> {
    let Some(hosted) = hosted else {
        return Ok(Box::new(NoExchange));
    };
    if args.verify > 0.0 {
        // A caught evaluator's earlier results are undone by replaying the run, which every
        // process of a split run would have to do together.
        bail!("--verify cannot be combined with --host-islands");
    }
    let hash = spec_hash(spec);
    // Every process of a split run must optimise the same document: refuse to start next to one
    // that serves another spec (a later mismatch is caught on the first migrants).
    check_peer_specs(session, &args.run_id, hash).await?;
    options.hosted_islands = Some(hosted.clone());
    // Evaluators ask every coordinator of the run at once and wait for all replies; one that has
    // nothing to hand out (waiting for migrants) must not hold them up for long.
    options.dispatcher.park_timeout = std::time::Duration::from_millis(100);
    let mode = if args.async_migration {
        MigrationMode::Asynchronous
    } else {
        MigrationMode::Synchronous
    };
    let timeout = args
        .migration_timeout
        .map(std::time::Duration::from_secs_f64);
    Ok(Box::new(
        MigrantBus::start(session.clone(), &args.run_id, hash, mode)
            .await?
            .give_up_after(timeout),
    ))
}

/// The generation loop (blocking): step, checkpoint, publish the status, show progress.
fn run_generations(
    mut archipelago: Archipelago,
    mut evaluator: ZenohEvaluator,
    mut exchange: Box<dyn MigrantExchange + Send>,
    checkpoint_dir: Option<(PathBuf, Extents)>,
    progress: IslandProgress,
    report: RunReport,
) -> Result<(RunResult, ZenohEvaluator)> {
    let monitor = evaluator.monitor();
    // Where a replay starts (`--verify`): the run as it began in this process.
    let start = archipelago.clone();
    let checkpoints = checkpoint_dir
        .as_ref()
        .map(|(dir, extent)| Checkpoints::start(dir, *extent))
        .transpose()?;
    // What a failed generation leaves: the checkpoint of the one before, to continue from
    // (on disk once `checkpoints` is dropped).
    let resume_hint = checkpoint_dir.as_ref().map_or(String::new(), |(dir, _)| {
        format!(
            "; the last finished generation is checkpointed: continue with coordinator --resume {}",
            dir.display()
        )
    });
    while archipelago.stop_reason().is_none() {
        let record = archipelago
            .step_with(&mut evaluator, exchange.as_mut())
            .map_err(|e| {
                report.failed(&format!("generation failed: {e}"));
                anyhow::anyhow!("generation failed: {e}{resume_hint}")
            })?
            .clone();
        if must_replay(&mut evaluator, record.generation) {
            archipelago = start.clone();
            report.replayed_from(archipelago.generation());
            if let Some(checkpoints) = &checkpoints {
                checkpoints.store(archipelago.checkpoint_after(checkpoints.known()))?;
            }
            continue;
        }
        if let Some(checkpoints) = &checkpoints {
            checkpoints.store(archipelago.checkpoint_after(checkpoints.known()))?;
        }
        let bus = monitor.bus_status();
        report.generation(&record);
        progress.update(&record, &bus);
    }
    checkpoints.map(Checkpoints::finish).transpose()?;
    progress.finish();
    Ok((archipelago.result(), evaluator))
}

/// Whether generations already closed used fitness values of an evaluator that verification
/// has caught lying since the last call (`--verify`), saying so: the run must then be run again
/// from its start in this process. Every other value is remembered, so only the liar's are
/// computed again, and the replay ends as a run without the liar would have.
pub(super) fn must_replay(evaluator: &mut ZenohEvaluator, generation: u64) -> bool {
    let caught = evaluator.take_caught();
    if caught.used == 0 {
        return false;
    }
    let names: Vec<String> = caught
        .caught
        .iter()
        .map(|c| format!("{} on {}", c.evaluator, c.host))
        .collect();
    tracing::warn!(
        evaluators = names.join(", "),
        results = caught.used,
        generation,
        "replaying the run from its start without the results of the evaluators caught"
    );
    true
}

/// The islands this process runs, of `n`: those of `--host-islands`, else those a resumed run's
/// checkpoint ran (`checkpointed`), else all. Shared by the single- and multi-objective runs.
pub(super) fn hosted_islands(
    args: &Args,
    checkpointed: Option<&[u32]>,
    n: usize,
) -> Result<Vec<u32>> {
    Ok(match (&args.host_islands, checkpointed) {
        (Some(value), _) => parse_host_islands(value, n)?,
        (None, Some(hosted)) => hosted.to_vec(),
        (None, None) => (0..n as u32).collect(),
    })
}

/// What a coordinator without local evaluators tells its user.
pub(super) fn say_waiting(args: &Args) {
    eprintln!(
        "waiting for evaluators: evaluator --connect <{}> --run-id {}",
        args.listen
            .first()
            .map_or("this coordinator's endpoint", String::as_str),
        args.run_id
    );
}

/// How long a coordinator that serves its own dashboard waits, at the end, for its pages to be
/// sent how the run ended.
pub(super) const DASHBOARD_SETTLE: std::time::Duration = std::time::Duration::from_secs(2);

/// In a run directory: the exact document the run optimises, and its last checkpoint.
pub(super) const RUN_SPEC: &str = "run-spec.toml";
pub(super) const CHECKPOINT: &str = "checkpoint.bin";
/// A finished run's result, in its run directory.
pub(super) const RESULT: &str = "result.json";

/// Writes a file so that a reader (or a resumed run after a crash) sees the old or the new
/// contents, never a mix: write a temporary file beside it, flush it to disk, rename.
pub(super) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let tmp = path.with_extension("tmp");
    let mut file =
        std::fs::File::create(&tmp).with_context(|| format!("cannot write {}", tmp.display()))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot replace {}", path.display()))
}

/// One progress bar per island: generation and time left, the objective and its best value,
/// evaluations per second, evaluator processes and their threads.
struct IslandProgress {
    bars: Vec<ProgressBar>,
    objective: String,
}

impl IslandProgress {
    fn new(islands: &[u32], generations: u64, objective: &str, quiet: bool) -> Self {
        let multi = MultiProgress::with_draw_target(if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        });
        let style = ProgressStyle::with_template(
            "island {prefix:>3} {bar:30} gen {pos}/{len} ETA {eta:>4} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        let bars = islands
            .iter()
            .map(|i| {
                let bar = multi.add(ProgressBar::new(generations));
                bar.set_style(style.clone());
                bar.set_prefix(i.to_string());
                bar
            })
            .collect();
        IslandProgress {
            bars,
            objective: objective.to_string(),
        }
    }

    fn update(&self, record: &GenerationRecord, bus: &BusStatus) {
        for (bar, island) in self.bars.iter().zip(&record.islands) {
            bar.set_position(record.generation);
            bar.set_message(format!(
                "best {:.6e} ({})  {:.0} eval/s  {} evaluators ({} threads)",
                island.best, self.objective, bus.rate, bus.evaluators, bus.evaluator_threads
            ));
        }
    }

    fn finish(&self) {
        self.bars.iter().for_each(ProgressBar::finish);
    }
}

/// convergence.png (best per island and generation); for the driveline problem, also the
/// original against the optimised design: speeds and accelerations at the gearbox and the
/// differential and their spectra (the paper's figures 7 to 14), with before_after.json.
fn write_figures(dir: &Path, doc: &toml::Table, result: &RunResult) -> Result<()> {
    let islands = result.history.first().map_or(0, |g| g.islands.len());
    let series = (0..islands)
        .map(|i| {
            Series::new(
                format!("island {}", result.history[0].islands[i].island),
                result.history.iter().map(|g| g.generation as f64).collect(),
                result.history.iter().map(|g| g.islands[i].best).collect(),
            )
        })
        .collect();
    plot::write_png(
        &Figure {
            title: "Convergence".into(),
            panels: vec![Panel {
                title: "best fitness per island".into(),
                x_label: "generation".into(),
                y_label: "best fitness".into(),
                series,
                log_y: false,
                log_x: false,
            }],
            width: 1000,
            height_per_panel: 450,
        },
        &dir.join("convergence.png"),
    )?;
    let Some(comparison) = crate::problem::comparison::compare(doc, &result.best_genes)? else {
        return Ok(());
    };
    let (before, after) = (&comparison.original, &comparison.optimised);
    let pairs = [("original", before), ("optimised", after)];
    plot::write_png(
        &super::figures::time_history_figure(before, &pairs),
        &dir.join("before_after.png"),
    )?;
    let nodes: Vec<String> = before
        .node_names
        .iter()
        .filter(|n| n.as_str() != "wheel")
        .cloned()
        .collect();
    // The spectra need a finer step than the objectives (see `converged_trace`).
    let fmax = 1500.0;
    let settled = |design| -> Result<Trace> {
        let (trace, convergence) = converged_trace(design, &SimOptions::default(), fmax)?;
        if !convergence.converged {
            tracing::warn!(
                "spectra_before_after.png: the spectra still moved by {:.1} % at step {:.3e} s",
                100.0 * convergence.change,
                convergence.step
            );
        }
        Ok(trace)
    };
    let (before_fine, after_fine) = (
        settled(&comparison.original_design)?,
        settled(&comparison.optimised_design)?,
    );
    plot::write_png(
        &super::figures::spectrum_figure(
            &nodes,
            &[("original", &before_fine), ("optimised", &after_fine)],
            fmax,
        ),
        &dir.join("spectra_before_after.png"),
    )?;
    let path = dir.join("before_after.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&comparison.objectives)? + "\n",
    )
    .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn write_out(
    dir: &Path,
    config: &Path,
    text: &str,
    spec: &str,
    result: &RunResult,
    hosted: &[u32],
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
        "hosted_islands": hosted,
        "seed": result.seed,
        "config_hash": format!("{:016x}", spec_hash(spec)),
        "wall_time_s": wall,
    });
    let path = dir.join(RESULT);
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
