//! `ga-quality --suite`: one configuration's [ga] and [islands] on every built-in standard
//! function in several dimensions, seeds as for one configuration, and one Markdown table of
//! the medians beside those of the peers (pygmo's sga and DEAP's GA, run by
//! `scripts/peers/run_peers.py`, which writes `peers.csv`). The peers are read, not run, so that
//! nothing here needs Python.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context};

use super::{bests, Cli};
use crate::cli::report::median;
use crate::model::Override;
use crate::problem::Function;
use crate::project::Project;

/// The peers in the order of the table's columns, as `peers.csv` names them.
const PEERS: [(&str, &str); 2] = [("pygmo", "pygmo sga"), ("deap", "DEAP")];

/// One row of `peers.csv`: a peer's median best over its seeds on one function.
#[derive(Debug, serde::Deserialize)]
struct PeerRow {
    peer: String,
    function: String,
    dimension: usize,
    median: f64,
}

/// Peers' medians by (peer, function, dimension).
type PeerMedians = BTreeMap<(String, String, usize), f64>;

/// Our result on one function in one dimension.
struct Cell {
    function: Function,
    dimension: usize,
    median: f64,
    min: f64,
    max: f64,
}

pub(super) fn run(cli: &Cli) -> anyhow::Result<()> {
    let functions = functions(&cli.functions)?;
    let peers = match &cli.peers {
        Some(dir) => read_peers(&dir.join("peers.csv"))?,
        None => PeerMedians::new(),
    };
    let mut cells = Vec::new();
    for &function in &functions {
        for &dimension in &cli.dimensions {
            // The suite's problem comes last so that it wins over a --set of [problem].
            let mut overrides = cli.overrides.clone();
            overrides.push(Override {
                path: "problem.kind".into(),
                value: toml::Value::String(function.name().into()),
            });
            overrides.push(Override {
                path: "problem.dimension".into(),
                value: toml::Value::Integer(dimension.try_into()?),
            });
            let project = Project::load(Some(&cli.config()), &overrides)?;
            let bests = bests(&project, cli, false)?;
            let cell = Cell {
                function,
                dimension,
                median: median(bests.iter().copied()),
                min: bests.first().copied().unwrap_or(f64::NAN),
                max: bests.last().copied().unwrap_or(f64::NAN),
            };
            eprintln!(
                "{} {}D: median {:.4} over {} seeds",
                function.name(),
                dimension,
                cell.median,
                bests.len()
            );
            cells.push(cell);
        }
    }
    print!("{}", table(&cells, &peers, cli.seeds));
    Ok(())
}

/// The functions named on the command line, or all of them.
fn functions(names: &[String]) -> anyhow::Result<Vec<Function>> {
    if names.is_empty() {
        return Ok(Function::ALL.to_vec());
    }
    names
        .iter()
        .map(|name| {
            Function::from_name(name).with_context(|| {
                let all: Vec<&str> = Function::ALL.iter().map(|f| f.name()).collect();
                format!(
                    "--functions: unknown function `{name}`; allowed: {}",
                    all.join(", ")
                )
            })
        })
        .collect()
}

fn read_peers(path: &Path) -> anyhow::Result<PeerMedians> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_peers(file).with_context(|| format!("in {}", path.display()))
}

/// The rows of a `peers.csv`; a peer other than those of [`PEERS`] is refused.
fn parse_peers(csv: impl std::io::Read) -> anyhow::Result<PeerMedians> {
    let mut medians = PeerMedians::new();
    for row in csv::Reader::from_reader(csv).deserialize() {
        let row: PeerRow = row?;
        if !PEERS.iter().any(|(key, _)| *key == row.peer) {
            bail!("unknown peer `{}`", row.peer);
        }
        medians.insert((row.peer, row.function, row.dimension), row.median);
    }
    Ok(medians)
}

/// The Markdown table: one row per function and dimension, our median with its range, each
/// peer's median ("-" where peers.csv has none) and who has the lowest median.
fn table(cells: &[Cell], peers: &PeerMedians, seeds: u64) -> String {
    let mut out = format!("| function | dim | dlga median of {seeds} (min to max) |");
    for (_, title) in PEERS {
        out += &format!(" {title} |");
    }
    out += " lowest median |\n|---|---:|---:|";
    out += &"---:|".repeat(PEERS.len());
    out += "---|\n";
    for cell in cells {
        let theirs: Vec<Option<f64>> = PEERS
            .iter()
            .map(|(key, _)| {
                peers
                    .get(&(
                        key.to_string(),
                        cell.function.name().to_string(),
                        cell.dimension,
                    ))
                    .copied()
            })
            .collect();
        out += &format!(
            "| {} | {} | {} ({} to {}) |",
            cell.function.name(),
            cell.dimension,
            number(cell.median),
            number(cell.min),
            number(cell.max)
        );
        for median in &theirs {
            out += &format!(" {} |", median.map_or("-".to_string(), number));
        }
        out += &format!(" {} |\n", winner(cell.median, &theirs));
    }
    out
}

/// Who has the lowest median ([`super::winner`]).
fn winner(ours: f64, theirs: &[Option<f64>]) -> String {
    super::winner(ours, theirs, &PEERS, |a, b| a < b)
}

/// Four significant digits, in plain or scientific notation as the size asks.
fn number(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() < 1e-3 || x.abs() >= 1e5 {
        format!("{x:.3e}")
    } else {
        let digits = x.abs().log10().floor() as i32;
        format!("{x:.*}", (3 - digits).max(0) as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn winner_is_the_lowest_median() {
        assert_eq!(winner(1.0, &[Some(2.0), Some(3.0)]), "dlga");
        assert_eq!(winner(4.0, &[Some(2.0), Some(3.0)]), "pygmo sga");
        assert_eq!(winner(4.0, &[None, Some(3.0)]), "DEAP");
        assert_eq!(winner(2.0, &[Some(2.0), Some(3.0)]), "tie");
        assert_eq!(winner(2.0, &[None, None]), "-");
    }

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(number(0.192115), "0.1921");
        assert_eq!(number(31.297888), "31.30");
        assert_eq!(number(1317.8652), "1318");
        assert_eq!(number(0.00059), "5.900e-4");
        assert_eq!(number(0.0), "0");
    }

    #[test]
    fn peers_are_read_by_function_and_dimension() {
        let header = "peer,function,dimension,seeds,median,min,max\n";
        let medians = parse_peers(format!("{header}pygmo,ackley,10,10,2.5,1,3\n").as_bytes());
        assert_eq!(
            medians.unwrap()[&("pygmo".into(), "ackley".into(), 10)],
            2.5
        );
        let unknown = parse_peers(format!("{header}x,ackley,10,1,1,1,1\n").as_bytes());
        assert!(unknown
            .unwrap_err()
            .to_string()
            .contains("unknown peer `x`"));
    }
}
