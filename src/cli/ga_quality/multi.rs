//! `ga-quality --multi`: NSGA-II islands ([`ParetoArchipelago`]) of one configuration (by default
//! `configs/zdt1.toml`: 4 islands x 20, 250 generations, a one-way ring sending 2 members every
//! 5 generations) on ZDT1, ZDT2, ZDT3 and DTLZ2 for a range of seeds, and Markdown tables of the
//! median hypervolumes beside those of the peers (pygmo's nsga2 and DEAP's NSGA-II, run by
//! `scripts/peers/run_multi_peers.py`, which writes their fronts to `multi_peers.csv`). Every
//! hypervolume, ours and the peers', is computed here with the crate's code
//! ([`clipped_hypervolume`]) against the same reference point, 1.1 in every objective, so that
//! only the fronts differ.
//!
//! Two sets are measured per run: the non-dominated set of every evaluation (ours: the run's
//! archive, at most `[ga] archive` designs; the peers': every evaluation they made), and the
//! final populations of all islands (what pygmo's and DEAP's NSGA-II return).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};

use super::Cli;
use crate::cli::report::median;
use crate::ga::pareto::clipped_hypervolume;
use crate::ga::{Algorithm, GaConfig, IslandsConfig, ParetoArchipelago, ThreadPoolEvaluator};
use crate::model::Override;
use crate::problem::{self, MultiFunction};
use crate::project::Project;

/// Every coordinate of the reference point.
pub const REFERENCE: f64 = 1.1;

/// The peers in the order of the table's columns, as `multi_peers.csv` names them.
const PEERS: [(&str, &str); 2] = [("pygmo", "pygmo nsga2"), ("deap", "DEAP NSGA-II")];

/// The sets of points measured per run, as `multi_peers.csv` names them, with their titles.
const SETS: [(&str, &str); 2] = [
    (
        "archive",
        "the non-dominated set of every evaluation (dlga: the run's archive)",
    ),
    ("final", "the final populations of all islands"),
];

/// One row of `multi_peers.csv`: one point of one set of one run.
#[derive(Debug, serde::Deserialize)]
struct PeerRow {
    peer: String,
    problem: String,
    seed: u64,
    set: String,
    evaluations: u64,
    f1: f64,
    f2: f64,
    f3: Option<f64>,
}

/// Hypervolumes of the peers' runs and their evaluations, by (peer, problem, set).
#[derive(Debug, Default)]
struct PeerFigures {
    hypervolumes: BTreeMap<(String, String, String), Vec<f64>>,
    evaluations: BTreeMap<(String, String), Vec<u64>>,
}

/// Our runs on one problem.
struct Cell {
    function: MultiFunction,
    /// Per set of [`SETS`], one hypervolume per seed.
    hypervolumes: [Vec<f64>; 2],
    evaluations: Vec<u64>,
    seconds: f64,
}

pub(super) fn run(cli: &Cli) -> anyhow::Result<()> {
    let functions = functions(&cli.functions)?;
    let config = cli
        .config
        .clone()
        .unwrap_or_else(|| "configs/zdt1.toml".into());
    let peers = match &cli.peers {
        Some(dir) => read_peers(&dir.join("multi_peers.csv"))?,
        None => PeerFigures::default(),
    };
    let mut cells = Vec::new();
    for &function in &functions {
        let reference = vec![REFERENCE; function.objectives()];
        // The benchmark's problem and reference point come last so that they win over a --set
        // of [problem].
        let mut overrides = cli.overrides.clone();
        overrides.push(Override {
            path: "problem.kind".into(),
            value: toml::Value::String(function.name().into()),
        });
        overrides.push(Override {
            path: "problem.reference_point".into(),
            value: toml::Value::Array(reference.iter().map(|&r| r.into()).collect()),
        });
        let project = Project::load(Some(&config), &overrides)?;
        let doc = &project.doc;
        let problem = problem::build_multi(doc).context("cannot build the problem")?;
        let started = Instant::now();
        let mut cell = Cell {
            function,
            hypervolumes: [Vec::new(), Vec::new()],
            evaluations: Vec::new(),
            seconds: 0.0,
        };
        for seed in cli.first_seed..cli.first_seed + cli.seeds {
            let ga = GaConfig::from_document(doc, Some(seed)).context("invalid [ga]")?;
            if ga.algorithm != Algorithm::Nsga2 {
                bail!(
                    "--multi runs NSGA-II: {} must set [ga] algorithm = \"nsga2\" (or add --set ga.algorithm=nsga2)",
                    config.display()
                );
            }
            let islands =
                IslandsConfig::from_document(doc, ga.population).context("invalid [islands]")?;
            let mut archipelago = ParetoArchipelago::new(
                &ga,
                &islands,
                problem.variables(),
                problem.objectives(),
                Some(reference.clone()),
            )
            .context("invalid [ga], [islands] or [problem]")?;
            let threads = cli
                .threads
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let mut pool = ThreadPoolEvaluator::multi(problem.clone(), threads);
            let result = archipelago
                .run(&mut pool)
                .map_err(|e| anyhow::anyhow!("{} seed {seed}: {e}", function.name()))?;
            let archive: Vec<&[f64]> = result
                .front
                .iter()
                .filter(|s| s.evaluation.is_feasible())
                .map(|s| s.evaluation.objectives.as_slice())
                .collect();
            let last: Vec<&[f64]> = archipelago
                .islands()
                .iter()
                .flat_map(|island| island.population())
                .filter(|s| s.evaluation.is_feasible())
                .map(|s| s.evaluation.objectives.as_slice())
                .collect();
            cell.hypervolumes[0].push(clipped_hypervolume(&archive, &reference)?);
            cell.hypervolumes[1].push(clipped_hypervolume(&last, &reference)?);
            cell.evaluations.push(result.evaluations);
        }
        cell.seconds = started.elapsed().as_secs_f64();
        eprintln!(
            "{}: archive median {:.6}, final populations median {:.6} over {} seeds in {:.1} s",
            function.name(),
            median(cell.hypervolumes[0].iter().copied()),
            median(cell.hypervolumes[1].iter().copied()),
            cli.seeds,
            cell.seconds
        );
        cells.push(cell);
    }
    print!("{}", tables(&cells, &peers, cli.seeds));
    Ok(())
}

/// The problems named on the command line, or all of them.
fn functions(names: &[String]) -> anyhow::Result<Vec<MultiFunction>> {
    if names.is_empty() {
        return Ok(MultiFunction::ALL.to_vec());
    }
    names
        .iter()
        .map(|name| {
            MultiFunction::ALL
                .into_iter()
                .find(|f| f.name() == name)
                .with_context(|| {
                    let all: Vec<&str> = MultiFunction::ALL.iter().map(|f| f.name()).collect();
                    format!(
                        "--functions: with --multi, unknown problem `{name}`; allowed: {}",
                        all.join(", ")
                    )
                })
        })
        .collect()
}

/// The hypervolume of `function`'s whole Pareto front against the reference point
/// ([`REFERENCE`], ..., [`REFERENCE`]), from [`MultiFunction::front_hypervolume`] (against
/// (1, ..., 1)) and the front's extent. With d = REFERENCE - 1: for the ZDT problems, whose front
/// runs from (0, 1) to (f1_end, f2_end) with f1_end <= 1, the strip of height d above f2 = 1 over
/// [0, 1] and the strip of width d beyond f1 = 1 down to f2_end: hv1 + d + d (1 + d - f2_end)
/// (ZDT1 and ZDT2 end at (1, 0), ZDT3 at about (0.852, -0.773)); for DTLZ2 the cube of side
/// 1 + d less the octant of the unit ball: (1 + d)^3 - pi/6.
pub fn optimum(function: MultiFunction) -> f64 {
    let d = REFERENCE - 1.0;
    match function {
        MultiFunction::Dtlz2 => REFERENCE.powi(3) - std::f64::consts::PI / 6.0,
        _ => {
            let end = function.value(&function.optimal_genes(&[1.0]))[1];
            function.front_hypervolume() + d + d * (REFERENCE - end)
        }
    }
}

fn read_peers(path: &Path) -> anyhow::Result<PeerFigures> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_peers(file).with_context(|| format!("in {}", path.display()))
}

/// The hypervolume of every peer run's sets (against [`REFERENCE`]) and its evaluations; a peer
/// other than those of [`PEERS`], a problem, set or number of objectives we do not know is
/// refused.
fn parse_peers(csv: impl std::io::Read) -> anyhow::Result<PeerFigures> {
    type Key = (String, String, u64, String);
    let mut points: BTreeMap<Key, Vec<Vec<f64>>> = BTreeMap::new();
    let mut evaluations: BTreeMap<(String, String, u64), u64> = BTreeMap::new();
    for row in csv::Reader::from_reader(csv).deserialize() {
        let row: PeerRow = row?;
        if !PEERS.iter().any(|(key, _)| *key == row.peer) {
            bail!("unknown peer `{}`", row.peer);
        }
        if !SETS.iter().any(|(key, _)| *key == row.set) {
            bail!("unknown set `{}`", row.set);
        }
        let Some(function) = MultiFunction::ALL
            .into_iter()
            .find(|f| f.name() == row.problem)
        else {
            bail!("unknown problem `{}`", row.problem);
        };
        let point: Vec<f64> = [Some(row.f1), Some(row.f2), row.f3]
            .into_iter()
            .flatten()
            .collect();
        if point.len() != function.objectives() {
            bail!(
                "{} has {} objectives, a row of {} seed {} has {}",
                row.problem,
                function.objectives(),
                row.peer,
                row.seed,
                point.len()
            );
        }
        evaluations.insert(
            (row.peer.clone(), row.problem.clone(), row.seed),
            row.evaluations,
        );
        points
            .entry((row.peer, row.problem, row.seed, row.set))
            .or_default()
            .push(point);
    }
    let mut figures = PeerFigures::default();
    for ((peer, problem, _, set), points) in points {
        let reference = vec![REFERENCE; points[0].len()];
        figures
            .hypervolumes
            .entry((peer, problem, set))
            .or_default()
            .push(clipped_hypervolume(&points, &reference)?);
    }
    for ((peer, problem, _), n) in evaluations {
        figures
            .evaluations
            .entry((peer, problem))
            .or_default()
            .push(n);
    }
    Ok(figures)
}

/// One Markdown table per set of [`SETS`]: one row per problem, the analytic optimum, our median
/// hypervolume with its range, each peer's median ("-" where multi_peers.csv has none) and who
/// has the highest; then the evaluations and our wall time.
fn tables(cells: &[Cell], peers: &PeerFigures, seeds: u64) -> String {
    let r = REFERENCE;
    let mut out = String::new();
    for (s, (set, title)) in SETS.iter().enumerate() {
        out += &format!(
            "Hypervolume of {title}, reference point ({r}, {r}) for ZDT and ({r}, {r}, {r}) for DTLZ2:\n\n"
        );
        out += &format!("| problem | optimum | dlga median of {seeds} (min to max) |");
        for (_, title) in PEERS {
            out += &format!(" {title} |");
        }
        out += " highest median |\n|---|---:|---:|";
        out += &"---:|".repeat(PEERS.len());
        out += "---|\n";
        for cell in cells {
            let ours = &cell.hypervolumes[s];
            let theirs: Vec<Option<f64>> = PEERS
                .iter()
                .map(|(peer, _)| {
                    peers
                        .hypervolumes
                        .get(&(
                            peer.to_string(),
                            cell.function.name().to_string(),
                            set.to_string(),
                        ))
                        .map(|v| median(v.iter().copied()))
                })
                .collect();
            let mine = median(ours.iter().copied());
            let (min, max) = ours
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &h| {
                    (lo.min(h), hi.max(h))
                });
            out += &format!(
                "| {} | {:.4} | {:.4} ({:.4} to {:.4}) |",
                cell.function.name(),
                optimum(cell.function),
                mine,
                min,
                max
            );
            for median in &theirs {
                out += &format!(
                    " {} |",
                    median.map_or("-".to_string(), |m| format!("{m:.4}"))
                );
            }
            out += &format!(" {} |\n", winner(mine, &theirs));
        }
        out += "\n";
    }
    out += "Evaluations per run (median) and dlga's wall time for all seeds:\n\n";
    out += "| problem | dlga | pygmo nsga2 | DEAP NSGA-II | dlga wall time |\n";
    out += "|---|---:|---:|---:|---:|\n";
    for cell in cells {
        let count = |v: &[u64]| format!("{:.0}", median(v.iter().map(|&n| n as f64)));
        out += &format!(
            "| {} | {} |",
            cell.function.name(),
            count(&cell.evaluations)
        );
        for (peer, _) in PEERS {
            let n = peers
                .evaluations
                .get(&(peer.to_string(), cell.function.name().to_string()));
            out += &format!(" {} |", n.map_or("-".to_string(), |v| count(v)));
        }
        out += &format!(" {:.1} s |\n", cell.seconds);
    }
    out
}

/// Who has the highest median ([`super::winner`]).
fn winner(ours: f64, theirs: &[Option<f64>]) -> String {
    super::winner(ours, theirs, &PEERS, |a, b| a > b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic optimum against the hypervolume of a dense sample of each true front.
    #[test]
    fn the_optimum_is_the_hypervolume_of_the_whole_front() {
        for function in MultiFunction::ALL {
            let points: Vec<Vec<f64>> = match function {
                MultiFunction::Dtlz2 => (0..=150)
                    .flat_map(|i| (0..=150).map(move |j| [i as f64 / 150.0, j as f64 / 150.0]))
                    .map(|p| function.value(&function.optimal_genes(&p)))
                    .collect(),
                _ => (0..=20_000)
                    .map(|i| function.value(&function.optimal_genes(&[i as f64 / 20_000.0])))
                    .collect(),
            };
            let reference = vec![REFERENCE; function.objectives()];
            let sampled = clipped_hypervolume(&points, &reference).unwrap();
            let exact = optimum(function);
            // A sample of the front dominates a little less than the whole front.
            let tolerance = if function == MultiFunction::Dtlz2 {
                0.02
            } else {
                1e-3
            };
            assert!(
                sampled <= exact + 1e-9 && exact - sampled < tolerance,
                "{}: sampled {sampled}, analytic {exact}",
                function.name()
            );
        }
    }

    #[test]
    fn peers_fronts_are_measured_against_the_same_reference_point() {
        let header = "peer,problem,seed,set,evaluations,f1,f2,f3\n";
        let rows = "pygmo,zdt1,1,final,20000,0,1,\npygmo,zdt1,1,final,20000,1,0,\n\
                    deap,dtlz2,1,archive,19990,0,0,1\n";
        let figures = parse_peers(format!("{header}{rows}").as_bytes()).unwrap();
        let key = |p: &str, f: &str, s: &str| (p.to_string(), f.to_string(), s.to_string());
        // (0, 1) and (1, 0) against (1.1, 1.1): 2 x 1.1 x 0.1 - 0.1 x 0.1.
        let zdt1 = figures.hypervolumes[&key("pygmo", "zdt1", "final")][0];
        assert!((zdt1 - 0.21).abs() < 1e-12);
        let dtlz2 = figures.hypervolumes[&key("deap", "dtlz2", "archive")][0];
        assert!((dtlz2 - 1.1 * 1.1 * 0.1).abs() < 1e-12);
        assert_eq!(
            figures.evaluations[&("deap".to_string(), "dtlz2".to_string())],
            [19990]
        );
        let unknown = parse_peers(format!("{header}x,zdt1,1,final,1,0,0,\n").as_bytes());
        assert!(unknown
            .unwrap_err()
            .to_string()
            .contains("unknown peer `x`"));
        let short = parse_peers(format!("{header}deap,dtlz2,1,final,1,0,0,\n").as_bytes());
        assert!(short.unwrap_err().to_string().contains("3 objectives"));
    }

    #[test]
    fn winner_is_the_highest_median() {
        assert_eq!(winner(3.0, &[Some(2.0), Some(1.0)]), "dlga");
        assert_eq!(winner(1.0, &[Some(2.0), Some(3.0)]), "DEAP NSGA-II");
        assert_eq!(winner(2.0, &[Some(2.0), None]), "tie");
        assert_eq!(winner(2.0, &[None, None]), "-");
    }
}
