//! The `coordinator` command for a problem of several objectives (`[ga] algorithm = "nsga2"`):
//! NSGA-II islands ([`crate::ga::ParetoArchipelago`]) evaluated over the bus like every run (by
//! local evaluator threads and any `evaluator` processes that join, which compute the problem
//! flattened and send every objective and the violation), a progress bar with the front's size
//! and hypervolume, a checkpoint after every generation and exact `--resume`, and the outputs: result.json (the front, the reference point), pareto.csv
//! (genes by name and objectives of every design of the front), history.csv (per generation and
//! island: front size, hypervolume, diversity, evaluations) and pareto.png (the 2-D front, or
//! every pair of objectives, with the original design marked for the driveline).
//! `--dashboard ADDR` serves the dashboard as for one objective: the page shows the front, its
//! hypervolume per generation and the objectives instead of a best design.
//!
//! With `--verify`, a run whose closed generations used the values of an evaluator caught lying
//! is replayed from its start without them, as a single-objective run is.
//!
//! With `--host-islands` the process runs only those islands, as for one objective; its archive,
//! front and hypervolume are those of its islands, and the run needs `[problem] reference_point`
//! (each process would derive another).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::checkpoints::{self, Checkpoints, Extents};
use super::coordinator::{
    hosted_islands, migrant_exchange, must_replay, prepare_run_directory, say_waiting, Args, RESULT,
};
use super::figures::front_figure;
use super::run_status::problem_label;
use crate::bus::coordinator::MultiObjective;
use crate::bus::status::StatusTracker;
use crate::bus::wire::spec_hash;
use crate::bus::{CoordinatorOptions, SessionOptions, ZenohEvaluator};
use crate::ga::migration::MigrantExchange;
use crate::ga::pareto::Solution;
use crate::ga::{GaConfig, IslandsConfig, ParetoArchipelago, ParetoCheckpoint, ParetoResult};
use crate::plot;
use crate::problem::{self, MultiProblem, ProblemSpec};
use crate::project::Project;

/// Runs the multi-objective optimisation of `project` (read by the coordinator command from
/// `config`) to the end, writing into `out`.
pub async fn run(args: &Args, config: &Path, out: Option<&Path>, project: &Project) -> Result<()> {
    let doc = &project.doc;
    let spec = ProblemSpec::from_document(doc).context("invalid [problem]")?;
    let names = spec.objective_names().unwrap_or_default();
    let problem = problem::build_multi(doc).context("cannot build the problem")?;
    let ga = GaConfig::from_document(doc, None).context("invalid [ga]")?;
    let islands = IslandsConfig::from_document(doc, ga.population).context("invalid [islands]")?;
    let mut archipelago = ParetoArchipelago::new(
        &ga,
        &islands,
        problem.variables(),
        problem.objectives(),
        spec.reference_point().map(<[f64]>::to_vec),
    )
    .context("invalid [ga], [islands] or [problem]")?;
    let (checkpoint, extents) =
        checkpoints::read_resumed::<ParetoCheckpoint>(args.resume.as_deref())?;
    let checkpointed = checkpoint.as_ref().map(|c| c.hosted.as_slice());
    let hosted = hosted_islands(args, checkpointed, islands.count)?;
    archipelago
        .host_only(&hosted)
        .map_err(|e| anyhow::anyhow!("--host-islands: {e}"))?;
    if let (Some(dir), Some(checkpoint)) = (&args.resume, checkpoint) {
        archipelago = archipelago
            .resume(checkpoint)
            .map_err(|e| anyhow::anyhow!("cannot resume from {}: {e}", dir.display()))?;
    }
    let text = toml::to_string(doc).context("cannot re-encode the config")?;
    if let Some(dir) = out {
        prepare_run_directory(args, dir, &text)?;
    }
    let local = args
        .local_evaluators
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let session_options = SessionOptions {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        zenoh_config: args.zenoh_config.clone(),
        multicast_scouting: args.zenoh_config.is_none().then_some(false),
    };
    // As for one objective: an address in use stops the run before its session opens, and the
    // page follows the run from its first status.
    let web =
        super::dashboard::bind_for_coordinator(args.dashboard.as_deref(), &session_options).await?;
    let session = session_options.open().await?;
    let dashboard = super::dashboard::start_in_coordinator(web, &session, args.quiet).await?;
    let mut options = CoordinatorOptions::new(&args.run_id, &text, problem.variables().len());
    options.local_evaluators = local;
    options.dispatcher.lease_timeout = std::time::Duration::from_secs_f64(args.lease_timeout);
    options.dispatcher.verify_fraction = args.verify;
    options.dispatcher.verify_seed = args.verify_seed;
    let flattened = project
        .evaluated_problem()
        .context("cannot build the problem")?;
    options.local_builder = Some(std::sync::Arc::new(move |_: &str| Ok(flattened.clone())));
    let split = (hosted.len() < islands.count).then_some(&hosted);
    let exchange = migrant_exchange(args, &session, &text, split, &mut options).await?;
    let evaluator = ZenohEvaluator::start(session.clone(), options).await?;
    if local == 0 && !args.quiet {
        say_waiting(args);
    }
    let bar = progress(ga.termination.generations, &names, args.quiet);
    let started = Instant::now();
    let objectives = problem.objectives();
    let checkpoints = out.map(|dir| (dir.to_path_buf(), extents));
    // The status on the bus, as a single-objective run's: the run is listed before its first
    // generation.
    let mut tracker = StatusTracker::new(
        &problem_label(doc),
        Vec::new(),
        ga.termination.generations,
        &hosted,
        islands.count as u32,
    );
    tracker.several_objectives(&names);
    evaluator.publish_status(serde_json::to_value(tracker.status())?);
    let (archipelago, evaluator, mut tracker) = tokio::task::spawn_blocking(move || {
        generations(
            archipelago,
            evaluator,
            exchange,
            Progress {
                objectives,
                tracker: &mut tracker,
                bar: &bar,
            },
            checkpoints.as_ref(),
        )
        .map(|(a, e)| (a, e, tracker))
    })
    .await
    .context("the optimisation thread panicked")??;
    if let Some(reason) = archipelago.stop_reason() {
        tracker.finished(reason);
    }
    evaluator
        .publish_last_status(serde_json::to_value(tracker.status())?)
        .await?;
    let wall = started.elapsed().as_secs_f64();
    if let Some(dashboard) = &dashboard {
        let within = super::coordinator::DASHBOARD_SETTLE;
        dashboard.settle(&args.run_id, within).await;
    }
    let bus = evaluator.bus_status();
    evaluator.close().await;
    let _ = session.close().await;
    let result = archipelago.result();
    println!(
        "front of {} designs, hypervolume {} (reference point {:?}{})",
        result.front.len(),
        result.history.last().map_or(0.0, |g| g.hypervolume),
        result.reference_point.as_deref().unwrap_or_default(),
        if result.reference_derived {
            ", derived from generation 0"
        } else {
            ""
        }
    );
    if let Some(dir) = out {
        let original = original_design(doc, &*problem);
        write_out(dir, config, project, &text, &names, &result, wall)?;
        // Apart from result.json, which must not depend on how the work was spread.
        super::output::write_json(&dir.join("bus.json"), &bus)?;
        write_front_figure(dir, &names, &result.front, original.as_ref())?;
    }
    Ok(())
}

/// What the generation loop reports after every generation.
struct Progress<'a> {
    /// How many objectives.
    objectives: usize,
    tracker: &'a mut StatusTracker,
    bar: &'a ProgressBar,
}

/// The generation loop, on a thread of its own (the bus evaluator blocks while it waits):
/// the status and the progress bar after every generation, and a checkpoint into
/// `checkpoints`.
fn generations(
    mut archipelago: ParetoArchipelago,
    mut evaluator: ZenohEvaluator,
    mut exchange: Box<dyn MigrantExchange + Send>,
    progress: Progress<'_>,
    checkpoints: Option<&(PathBuf, Extents)>,
) -> Result<(ParetoArchipelago, ZenohEvaluator)> {
    let Progress {
        objectives,
        tracker,
        bar,
    } = progress;
    // Where a replay starts (`--verify`): the run as it began in this process.
    let start = archipelago.clone();
    let checkpoints =
        (checkpoints.map(|(dir, extent)| Checkpoints::start(dir, *extent))).transpose()?;
    while archipelago.stop_reason().is_none() {
        let mut bus = MultiObjective {
            evaluator: &mut evaluator,
            objectives,
        };
        let record = archipelago
            .step_with(&mut bus, exchange.as_mut())
            .map_err(|e| anyhow::anyhow!("generation failed: {e}"))?
            .clone();
        if must_replay(&mut evaluator, record.generation) {
            archipelago = start.clone();
            if let Some(checkpoints) = &checkpoints {
                checkpoints.store(archipelago.checkpoint_after(checkpoints.known()))?;
            }
            continue;
        }
        // The archive's designs too: the dashboard draws the front.
        tracker.pareto_generation(&record, archipelago.archive());
        evaluator.publish_status(serde_json::to_value(tracker.status())?);
        bar.set_position(record.generation + 1);
        bar.set_message(format!(
            "front {} designs, hypervolume {:.6e}",
            record.front, record.hypervolume
        ));
        if let Some(checkpoints) = &checkpoints {
            checkpoints.store(archipelago.checkpoint_after(checkpoints.known()))?;
        }
    }
    checkpoints.map(Checkpoints::finish).transpose()?;
    bar.finish();
    Ok((archipelago, evaluator))
}

fn progress(generations: u64, names: &[String], quiet: bool) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(generations),
        if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    let style =
        ProgressStyle::with_template("{prefix} {bar:30} gen {pos}/{len} ETA {eta:>4} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(format!("nsga2 ({})", names.join(", ")));
    bar
}

/// The design of the file itself (each variable at its value in the model), evaluated, for a
/// driveline problem; `None` for a test function or a value the file does not hold.
fn original_design(doc: &toml::Table, problem: &dyn MultiProblem) -> Option<Solution> {
    let genes = problem
        .variables()
        .iter()
        .map(|v| crate::model::document::get_number(doc, &v.name))
        .collect::<Option<Vec<f64>>>()?;
    let evaluation = problem.evaluate(&genes);
    (!evaluation.has_failed()).then(|| Solution {
        member: crate::ga::island::Member {
            genes,
            bits: Vec::new(),
            fitness: f64::NAN,
        },
        evaluation,
    })
}

fn write_out(
    dir: &Path,
    config: &Path,
    project: &Project,
    spec: &str,
    names: &[String],
    result: &ParetoResult,
    wall: f64,
) -> Result<()> {
    let design = |s: &Solution| {
        let genes: serde_json::Map<String, serde_json::Value> = result
            .variables
            .iter()
            .zip(&s.member.genes)
            .map(|(n, v)| (n.clone(), serde_json::json!(v)))
            .collect();
        let objectives: serde_json::Map<String, serde_json::Value> = names
            .iter()
            .zip(&s.evaluation.objectives)
            .map(|(n, v)| (n.clone(), serde_json::json!(v)))
            .collect();
        serde_json::json!({
            "genes": genes,
            "objectives": objectives,
            "violation": s.evaluation.violation,
        })
    };
    let json = serde_json::json!({
        "algorithm": "nsga2",
        "objectives": names,
        "front": result.front.iter().map(design).collect::<Vec<_>>(),
        "reference_point": result.reference_point,
        "reference_point_derived": result.reference_derived,
        "hypervolume": result.history.last().map(|g| g.hypervolume),
        "evaluations": result.evaluations,
        "cache_hits": result.cache_hits,
        "failures": result.failures,
        "generations": result.generations,
        "stop": result.stop,
        "seed": result.seed,
        "hosted_islands": result.hosted,
        "config_hash": format!("{:016x}", spec_hash(spec)),
        "wall_time_s": wall,
    });
    super::output::write_json(&dir.join(RESULT), &json)?;

    let path = dir.join("pareto.csv");
    let mut csv = csv::Writer::from_path(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let header: Vec<&str> = result
        .variables
        .iter()
        .chain(names)
        .map(String::as_str)
        .chain(["violation"])
        .collect();
    csv.write_record(&header)?;
    for s in &result.front {
        let row: Vec<String> = s
            .member
            .genes
            .iter()
            .chain(&s.evaluation.objectives)
            .chain([&s.evaluation.violation])
            .map(|v| v.to_string())
            .collect();
        csv.write_record(&row)?;
    }
    csv.flush()?;

    let path = dir.join("history.csv");
    let mut csv = csv::Writer::from_path(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    csv.write_record([
        "generation",
        "island",
        "front",
        "hypervolume",
        "diversity",
        "evaluations",
        "cache_hits",
        "failures",
        "immigrants",
        "run_front",
        "run_hypervolume",
    ])?;
    for g in &result.history {
        for i in &g.islands {
            csv.write_record([
                g.generation.to_string(),
                i.island.to_string(),
                i.front.to_string(),
                i.hypervolume.to_string(),
                i.diversity.to_string(),
                i.evaluations.to_string(),
                i.cache_hits.to_string(),
                i.failures.to_string(),
                i.immigrants.to_string(),
                g.front.to_string(),
                g.hypervolume.to_string(),
            ])?;
        }
    }
    csv.flush()?;
    let name = config
        .file_name()
        .map_or_else(|| "config.toml".into(), |n| n.to_os_string());
    std::fs::write(dir.join(name), &project.text)
        .with_context(|| format!("cannot write the config's copy into {}", dir.display()))?;
    Ok(())
}

/// pareto.png: the feasible front, objective against objective (one panel for two objectives,
/// every pair for more), the original design marked.
fn write_front_figure(
    dir: &Path,
    names: &[String],
    front: &[Solution],
    original: Option<&Solution>,
) -> Result<()> {
    let feasible: Vec<Vec<f64>> = front
        .iter()
        .filter(|s| s.evaluation.is_feasible())
        .map(|s| s.evaluation.objectives.clone())
        .collect();
    let marks: Vec<(String, Vec<f64>)> = original
        .map(|o| {
            (
                "original design".to_string(),
                o.evaluation.objectives.clone(),
            )
        })
        .into_iter()
        .collect();
    plot::write_png(
        &front_figure("Pareto front", names, &feasible, &marks),
        &dir.join("pareto.png"),
    )?;
    Ok(())
}
