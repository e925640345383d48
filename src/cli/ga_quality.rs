//! The `ga-quality` command: the GA quality benchmark. It runs a configuration (by default
//! `configs/rastrigin.toml`) for a range of seeds on local worker threads and prints each seed's
//! best fitness and the median; with `--suite` it runs the same configuration on every built-in
//! standard function in several dimensions and prints one table against the peers' medians
//! ([`suite`]); with `--multi` it runs NSGA-II islands (by default `configs/zdt1.toml`) on the
//! multi-objective test problems and prints the median hypervolumes against the peers' ([`multi`]).
//! `--set table.field=value` changes a setting, as in the other front ends.

mod multi;
mod suite;

use std::ops::ControlFlow;
use std::path::PathBuf;

use clap::Parser;

use crate::cli::report::median;
use crate::ga::{Archipelago, ThreadPoolEvaluator};
use crate::model::Override;
use crate::project::Project;

#[derive(Parser)]
#[command(
    name = "ga-quality",
    about = "Median best fitness of a GA configuration over several seeds",
    after_help = "Examples:\n  ga-quality configs/rastrigin.toml --seeds 10\n  \
        ga-quality --suite --peers PEERS-DIR   (PEERS-DIR from scripts/peers/run_peers.py --out)\n  \
        ga-quality --multi --peers PEERS-DIR   (PEERS-DIR from scripts/peers/run_multi_peers.py --out)"
)]
pub struct Cli {
    /// The project file with [problem], [ga] and [islands] tables (default:
    /// configs/rastrigin.toml, with --multi configs/zdt1.toml).
    pub config: Option<PathBuf>,
    /// Number of seeds.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// The first seed; the seeds are first, first + 1, ...
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Overrides, e.g. --set ga.sbx_eta=10.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<Override>,
    /// Run the configuration's [ga] and [islands] on every built-in standard function (its
    /// [problem] is replaced) and print one table of medians.
    #[arg(long, conflicts_with = "multi")]
    pub suite: bool,
    /// Run the configuration's [ga] and [islands] (NSGA-II) on the multi-objective test problems
    /// zdt1, zdt2, zdt3 and dtlz2 (its [problem] is replaced; reference point 1.1 in every
    /// objective) and print the median hypervolumes.
    #[arg(long)]
    pub multi: bool,
    /// With --suite: the functions, with --multi the problems, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    pub functions: Vec<String>,
    /// With --suite: the dimensions, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "10,30",
        requires = "suite"
    )]
    pub dimensions: Vec<usize>,
    /// With --suite: the directory holding peers.csv (written by scripts/peers/run_peers.py),
    /// whose medians are set beside ours; with --multi: the one holding multi_peers.csv (written
    /// by scripts/peers/run_multi_peers.py), whose fronts are measured as ours are.
    #[arg(long, value_name = "DIR")]
    pub peers: Option<PathBuf>,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    if cli.multi {
        return multi::run(&cli);
    }
    if cli.suite {
        return suite::run(&cli);
    }
    for (flag, given) in [
        ("--functions", !cli.functions.is_empty()),
        ("--peers", cli.peers.is_some()),
    ] {
        if given {
            anyhow::bail!("{flag} is for --suite or --multi");
        }
    }
    let project = Project::load(Some(&cli.config()), &cli.overrides)?;
    let bests = bests(&project, &cli, true)?;
    if let (Some(min), Some(max)) = (bests.first(), bests.last()) {
        println!(
            "median best over {} seeds: {:.6} (min {min:.6}, max {max:.6})",
            bests.len(),
            median(bests.iter().copied())
        );
    }
    Ok(())
}

impl Cli {
    /// The project file of a single-objective run (--suite or one configuration).
    fn config(&self) -> PathBuf {
        self.config
            .clone()
            .unwrap_or_else(|| "configs/rastrigin.toml".into())
    }
}

/// The best fitness of every seed's run of `project`, in increasing order; with `verbose` each
/// run is printed as it ends.
fn bests(project: &Project, cli: &Cli, verbose: bool) -> anyhow::Result<Vec<f64>> {
    let problem = project.problem()?;
    let mut bests = Vec::new();
    for seed in cli.first_seed..cli.first_seed + cli.seeds {
        let mut ga = Archipelago::from_document(&project.doc, problem.variables(), Some(seed))?;
        let mut pool = match cli.threads {
            Some(k) => ThreadPoolEvaluator::new(problem.clone(), k),
            None => ThreadPoolEvaluator::per_core(problem.clone()),
        };
        let result = ga.run(&mut pool, |_| ControlFlow::Continue(()))?;
        if verbose {
            println!(
                "seed {seed:3}: best {:.6}  evaluations {}  cache hits {}  generations {}",
                result.best_fitness, result.evaluations, result.cache_hits, result.generations
            );
        }
        bests.push(result.best_fitness);
    }
    bests.sort_by(f64::total_cmp);
    Ok(bests)
}

/// Who has the best median, `better` deciding (lower or higher): "dlga", a peer's title, or
/// "tie"; peers without a figure do not count, and with none at all there is no contest ("-").
fn winner(
    ours: f64,
    theirs: &[Option<f64>],
    peers: &[(&str, &str)],
    better: fn(f64, f64) -> bool,
) -> String {
    let mut best = ("dlga", ours);
    let mut tie = false;
    let mut any = false;
    for ((_, title), median) in peers.iter().zip(theirs) {
        let Some(median) = *median else { continue };
        any = true;
        if better(median, best.1) {
            best = (title, median);
            tie = false;
        } else if median == best.1 {
            tie = true;
        }
    }
    match (any, tie) {
        (false, _) => "-".into(),
        (true, true) => "tie".into(),
        (true, false) => best.0.into(),
    }
}
