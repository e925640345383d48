//! The `report` command: reads the files `scripts/reproduce-paper.sh` leaves in its output
//! directory and writes REPORT.md there: the table "paper against measured", the natural
//! frequencies, the sensitivity ranking, float against binary coding over seeds, and the figures.
//!
//! Reading ([`Inputs::read`], the only part that touches files) is kept apart from the text
//! ([`main_table`], [`render`]), which are pure functions of what was read. Numbers are printed as
//! Python's `format` prints them (`.6g`, `.0f`, ...), as the report was first written by a Python
//! script: the same directory gives the same REPORT.md byte for byte.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::Value;

#[derive(Parser, Debug)]
#[command(
    name = "report",
    version,
    about = "Write REPORT.md from the output directory of scripts/reproduce-paper.sh",
    long_about = "Write REPORT.md from the output directory of scripts/reproduce-paper.sh: the \
        table \"paper against measured\", the modes, the sensitivity ranking, float against binary \
        coding over seeds, and links to the figures.\n\n\
        Example: report report/"
)]
pub struct Cli {
    /// The directory scripts/reproduce-paper.sh wrote (model/, baseline/, sensitivity/, fga/,
    /// bga/, seeds/); REPORT.md is written into it.
    pub dir: PathBuf,
    /// The directory holds a quick run (reproduce-paper.sh --quick): the report says that its
    /// numbers are not the study's.
    #[arg(long)]
    pub quick: bool,
}

/// Reads the directory and writes `DIR/REPORT.md`, naming this machine in it.
pub fn run(cli: Cli) -> Result<()> {
    let inputs = Inputs::read(&cli.dir)?;
    write_marked_fronts(&cli.dir, &inputs.pareto)?;
    let text = render(&inputs, &Machine::this_one(), cli.quick);
    let path = cli.dir.join("REPORT.md");
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The shafts whose constants the paper prints: name, impedance xi (N m s/rad) and round trip
/// 2 l / c (s) as printed.
pub const PAPER_SHAFTS: [(&str, f64, f64); 3] = [
    ("shaft1", 3.84604, 2.70e-4),
    ("shaft2", 48.16546, 5.95e-4),
    ("axle", 0.95389, 5.57e-4),
];

/// The paper's optimum: gene, value, unit.
pub const PAPER_OPTIMUM: [(&str, f64, &str); 3] = [
    ("flywheel.inertia", 0.4, "kg m^2"),
    ("clutch.stiffness", 400.0, "N m/rad"),
    ("lash.gap", 0.04, "rad"),
];

/// The reductions the paper prints (%): key in before_after.json, what it is.
pub const PAPER_REDUCTIONS: [(&str, &str, f64); 4] = [
    (
        "gearbox_out_speed_first_peak",
        "first peak of gearbox output speed",
        13.60,
    ),
    (
        "differential_out_speed_first_peak",
        "first peak of differential output speed",
        13.60,
    ),
    (
        "gearbox_out_accel_peak",
        "peak acceleration of gearbox output",
        16.60,
    ),
    (
        "differential_out_accel_peak",
        "peak acceleration of differential output",
        19.40,
    ),
];

/// Factors shown in the sensitivity ranking.
pub const RANKED: usize = 12;

/// "Within 0.1 %" of the best known fitness.
const TOLERANCE: f64 = 1e-3;

/// What the report needs from the output directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// Derived constants of the shafts in [`PAPER_SHAFTS`], in its order (model/constants.json).
    pub shafts: Vec<Shaft>,
    /// Natural frequencies, Hz (model/modes.json).
    pub modes_hz: Vec<f64>,
    /// The first [`RANKED`] factors of the ranking (sensitivity/sensitivity.json).
    pub ranking: Vec<Factor>,
    /// The FGA run (fga/result.json).
    pub fga: RunResult,
    /// The FGA's genes of [`PAPER_OPTIMUM`], in its order.
    pub fga_optimum: Vec<f64>,
    /// The FGA's reductions (%) of [`PAPER_REDUCTIONS`], in its order (fga/before_after.json).
    pub fga_reductions: Vec<f64>,
    /// The original design's first peak of gearbox output speed, rad/s.
    pub original_speed_first_peak: f64,
    /// The BGA run (bga/result.json).
    pub bga: RunResult,
    /// The seed study's finished FGA runs (seeds/fga-*), by seed.
    pub fga_seeds: Vec<SeedRun>,
    /// The seed study's finished BGA runs (seeds/bga-*), by seed.
    pub bga_seeds: Vec<SeedRun>,
    /// The NSGA-II runs of [`STUDIES`] that the study has (DIR/result.json), in that order.
    pub pareto: Vec<Front>,
}

/// The trade-off studies: output directory, project file, heading of the section.
pub const STUDIES: [(&str, &str, &str); 2] = [
    (
        "pareto",
        "configs/paper-pareto.toml",
        "## Shuffle against clonk: the Pareto front (NSGA-II)",
    ),
    (
        "pareto-wide",
        "configs/paper-pareto-wide.toml",
        "## A wider design space: the paper's genes and the next design parameters of the sensitivity ranking",
    ),
];

/// Where the study writes the objectives of the paper's optimum design (a `driveline simulate`
/// of it), which the trade-off sections mark.
pub const PAPER_OPTIMUM_SUMMARY: &str = "pareto/paper-optimum/summary.json";

/// The Pareto front of the trade-off study, with the designs it is compared with.
#[derive(Debug, Clone, PartialEq)]
pub struct Front {
    /// Which of [`STUDIES`] it is.
    pub study: usize,
    pub objectives: Vec<String>,
    /// Objective values of every design of the front.
    pub designs: Vec<Vec<f64>>,
    /// The genes' names, and the genes of every design of the front in that order.
    pub gene_names: Vec<String>,
    pub genes: Vec<Vec<f64>>,
    /// Each gene's (lower, upper) bound (DIR/run-spec.toml), `None` where the spec is missing.
    pub bounds: Vec<Option<(f64, f64)>>,
    pub hypervolume: f64,
    pub reference_point: Vec<f64>,
    pub evaluations: u64,
    /// Each objective of the original design and of the FGA's optimum (fga/before_after.json).
    pub original: Vec<f64>,
    pub single: Vec<f64>,
    /// Each objective of the paper's optimum design ([`PAPER_OPTIMUM_SUMMARY`]), if simulated.
    pub paper: Option<Vec<f64>>,
}

/// Derived constants of one shaft.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaft {
    /// Impedance xi, N m s/rad.
    pub impedance: f64,
    /// Round trip 2 l / c, s.
    pub round_trip_s: f64,
}

/// One factor of the sensitivity ranking.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    pub path: String,
    pub elasticity: f64,
}

/// A GA run's result.json, what the report uses of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunResult {
    pub best_fitness: f64,
    /// Simulations made.
    pub evaluations: u64,
}

/// One run of the seed study.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedRun {
    pub seed: u64,
    pub result: RunResult,
    /// Wall seconds (bash's `time`).
    pub wall_s: f64,
    /// CPU seconds, user + system.
    pub cpu_s: f64,
    /// The run's history, one entry per generation in order.
    pub history: Vec<Generation>,
}

/// One generation of a run over all its islands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Generation {
    /// The best fitness of any island.
    pub best: f64,
    /// Simulations made in it.
    pub evaluations: u64,
}

/// The machine the report names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
}

impl Machine {
    /// This machine: the CPU's model name and the cores online.
    pub fn this_one() -> Machine {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|text| {
                text.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, name)| name.trim().to_string())
            })
            .unwrap_or_else(|| std::env::consts::ARCH.to_string());
        let cores = std::fs::read_to_string("/sys/devices/system/cpu/online")
            .ok()
            .and_then(|list| cores_in_list(&list))
            .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
            .unwrap_or(1);
        Machine { cpu, cores }
    }
}

/// The number of CPUs in a kernel CPU list such as `0-3,6`; `None` if it is not one.
fn cores_in_list(list: &str) -> Option<usize> {
    let mut count = 0;
    for part in list.trim().split(',') {
        let (first, last) = part.split_once('-').unwrap_or((part, part));
        let (first, last): (usize, usize) = (first.parse().ok()?, last.parse().ok()?);
        count += last.checked_sub(first)? + 1;
    }
    (count > 0).then_some(count)
}

/// What a user can do about a file the report cannot use.
const HINT: &str =
    "The report is written from the output directory of scripts/reproduce-paper.sh: \
    give that directory, or run the script again to make it.";

/// An error about the output directory, with [`HINT`].
fn unusable(problem: String) -> anyhow::Error {
    anyhow::anyhow!("{problem}. {HINT}")
}

/// A JSON file of the output directory, read whole.
struct Document {
    path: PathBuf,
    value: Value,
}

impl Document {
    fn read(dir: &Path, name: &str) -> Result<Document> {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| unusable(format!("cannot read {}: {e}", path.display())))?;
        let value = serde_json::from_str(&text)
            .map_err(|e| unusable(format!("{} is not valid JSON: {e}", path.display())))?;
        Ok(Document { path, value })
    }

    /// The value at `keys` (object members from the top).
    fn at(&self, keys: &[&str]) -> Option<&Value> {
        keys.iter().try_fold(&self.value, |v, k| v.get(k))
    }

    fn number(&self, keys: &[&str]) -> Result<f64> {
        self.at(keys)
            .and_then(Value::as_f64)
            .ok_or_else(|| self.missing(keys, "a number"))
    }

    fn count(&self, keys: &[&str]) -> Result<u64> {
        self.at(keys)
            .and_then(Value::as_u64)
            .ok_or_else(|| self.missing(keys, "a whole number"))
    }

    fn list(&self, keys: &[&str]) -> Result<&Vec<Value>> {
        self.at(keys)
            .and_then(Value::as_array)
            .ok_or_else(|| self.missing(keys, "a list"))
    }

    fn missing(&self, keys: &[&str], what: &str) -> anyhow::Error {
        let place = if keys.is_empty() {
            "the top level".to_string()
        } else {
            format!("/{}", keys.join("/"))
        };
        unusable(format!(
            "{}: {place} is missing or not {what}",
            self.path.display()
        ))
    }

    fn run_result(&self) -> Result<RunResult> {
        Ok(RunResult {
            best_fitness: self.number(&["best_fitness"])?,
            evaluations: self.count(&["evaluations"])?,
        })
    }
}

impl Inputs {
    /// Reads the output directory of scripts/reproduce-paper.sh. A seed run without a readable
    /// result.json and time.txt (still going, or cut short) is left out; every other missing or
    /// malformed file is an error that names it.
    pub fn read(dir: &Path) -> Result<Inputs> {
        if !dir.is_dir() {
            return Err(unusable(format!("{} is not a directory", dir.display())));
        }
        let constants = Document::read(dir, "model/constants.json")?;
        let shafts = PAPER_SHAFTS
            .iter()
            .map(|&(name, _, _)| read_shaft(&constants, name))
            .collect::<Result<_>>()?;
        let modes = Document::read(dir, "model/modes.json")?;
        let modes_hz = modes
            .list(&["frequencies_hz"])?
            .iter()
            .map(|f| {
                f.as_f64()
                    .ok_or_else(|| modes.missing(&["frequencies_hz"], "a list of numbers"))
            })
            .collect::<Result<_>>()?;
        let sensitivity = Document::read(dir, "sensitivity/sensitivity.json")?;
        let ranking = sensitivity
            .list(&["factors"])?
            .iter()
            .take(RANKED)
            .map(|f| read_factor(&sensitivity, f))
            .collect::<Result<_>>()?;
        let fga = Document::read(dir, "fga/result.json")?;
        let fga_optimum = PAPER_OPTIMUM
            .iter()
            .map(|&(gene, _, _)| fga.number(&["best_genes", gene]))
            .collect::<Result<_>>()?;
        let before_after = Document::read(dir, "fga/before_after.json")?;
        let fga_reductions = PAPER_REDUCTIONS
            .iter()
            .map(|&(key, _, _)| before_after.number(&[key, "reduction_percent"]))
            .collect::<Result<_>>()?;
        let original_speed_first_peak =
            before_after.number(&["gearbox_out_speed_first_peak", "original"])?;
        let bga = Document::read(dir, "bga/result.json")?;
        let paper = if dir.join(PAPER_OPTIMUM_SUMMARY).is_file() {
            Some(Document::read(dir, PAPER_OPTIMUM_SUMMARY)?)
        } else {
            None
        };
        let pareto = (0..STUDIES.len())
            .filter(|&k| dir.join(STUDIES[k].0).join("result.json").is_file())
            .map(|k| read_front(dir, k, &before_after, paper.as_ref()))
            .collect::<Result<_>>()?;
        Ok(Inputs {
            shafts,
            modes_hz,
            ranking,
            fga: fga.run_result()?,
            fga_optimum,
            fga_reductions,
            original_speed_first_peak,
            bga: bga.run_result()?,
            fga_seeds: read_seed_runs(dir, "fga")?,
            bga_seeds: read_seed_runs(dir, "bga")?,
            pareto,
        })
    }
}

/// DIR/result.json of study `study`, with every objective of the original design and of the
/// FGA's optimum from `before_after`, and of the paper's optimum from `paper` (a summary.json).
fn read_front(
    dir: &Path,
    study: usize,
    before_after: &Document,
    paper: Option<&Document>,
) -> Result<Front> {
    let r = Document::read(dir, &format!("{}/result.json", STUDIES[study].0))?;
    let objectives: Vec<String> = r
        .list(&["objectives"])?
        .iter()
        .map(|o| o.as_str().map(str::to_string))
        .collect::<Option<_>>()
        .ok_or_else(|| r.missing(&["objectives"], "a list of names"))?;
    let mut designs = Vec::new();
    let mut genes = Vec::new();
    // The genes' names as the first design gives them (every design has the same).
    let gene_names: Vec<String> = r
        .list(&["front"])?
        .first()
        .and_then(|d| d.get("genes"))
        .and_then(Value::as_object)
        .map(|g| g.keys().cloned().collect())
        .unwrap_or_default();
    for (i, d) in r.list(&["front"])?.iter().enumerate() {
        let number = |v: Option<&Value>, what: &str| {
            v.and_then(Value::as_f64)
                .ok_or_else(|| r.missing(&["front", &i.to_string(), what], "a number"))
        };
        designs.push(
            objectives
                .iter()
                .map(|o| number(d.get("objectives").and_then(|x| x.get(o)), o))
                .collect::<Result<Vec<f64>>>()?,
        );
        genes.push(
            gene_names
                .iter()
                .map(|g| number(d.get("genes").and_then(|x| x.get(g)), g))
                .collect::<Result<Vec<f64>>>()?,
        );
    }
    let spec_path = dir.join(STUDIES[study].0).join("run-spec.toml");
    let spec: toml::Table = std::fs::read_to_string(&spec_path)
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or_default();
    let variables = spec
        .get("problem")
        .and_then(|p| p.get("variable"))
        .and_then(toml::Value::as_array)
        .cloned()
        .unwrap_or_default();
    let bounds = gene_names
        .iter()
        .map(|g| {
            let v = variables
                .iter()
                .find(|v| v.get("path").and_then(toml::Value::as_str) == Some(g))?;
            let number = |k: &str| v.get(k).and_then(toml::Value::as_float);
            Some((number("lower")?, number("upper")?))
        })
        .collect();
    let of = |which: &str| {
        objectives
            .iter()
            .map(|o| before_after.number(&[o, which]))
            .collect::<Result<Vec<f64>>>()
    };
    Ok(Front {
        hypervolume: r.number(&["hypervolume"])?,
        reference_point: r
            .list(&["reference_point"])?
            .iter()
            .map(Value::as_f64)
            .collect::<Option<_>>()
            .ok_or_else(|| r.missing(&["reference_point"], "a list of numbers"))?,
        evaluations: r.count(&["evaluations"])?,
        original: of("original")?,
        single: of("optimised")?,
        paper: paper
            .map(|p| {
                objectives
                    .iter()
                    .map(|o| p.number(&["objectives", o]))
                    .collect::<Result<Vec<f64>>>()
            })
            .transpose()?,
        study,
        objectives,
        designs,
        gene_names,
        genes,
        bounds,
    })
}

fn read_shaft(constants: &Document, name: &str) -> Result<Shaft> {
    // The last entry of that name, if the list holds it twice.
    let entry = constants
        .list(&[])?
        .iter()
        .rev()
        .find(|c| c.get("name").and_then(Value::as_str) == Some(name))
        .ok_or_else(|| {
            unusable(format!(
                "{}: no shaft named {name}",
                constants.path.display()
            ))
        })?;
    let number = |key: &str| {
        entry.get(key).and_then(Value::as_f64).ok_or_else(|| {
            unusable(format!(
                "{}: {key} of {name} is missing or not a number",
                constants.path.display()
            ))
        })
    };
    Ok(Shaft {
        impedance: number("impedance")?,
        round_trip_s: number("round_trip_s")?,
    })
}

fn read_factor(sensitivity: &Document, factor: &Value) -> Result<Factor> {
    let path = factor.get("path").and_then(Value::as_str);
    let elasticity = factor.get("elasticity").and_then(Value::as_f64);
    match (path, elasticity) {
        (Some(path), Some(elasticity)) => Ok(Factor {
            path: path.to_string(),
            elasticity,
        }),
        _ => Err(unusable(format!(
            "{}: a factor among the first {RANKED} has no path or no elasticity (null: it could \
             not be computed)",
            sensitivity.path.display()
        ))),
    }
}

/// The seed study's runs of one coding (`seeds/CODING-*`), by seed; runs without a readable
/// result.json and time.txt are left out.
fn read_seed_runs(dir: &Path, coding: &str) -> Result<Vec<SeedRun>> {
    let seeds = dir.join("seeds");
    if !seeds.is_dir() {
        return Ok(Vec::new());
    }
    let mut names = std::fs::read_dir(&seeds)
        .and_then(|entries| {
            entries
                .map(|e| e.map(|e| e.file_name()))
                .collect::<std::io::Result<Vec<_>>>()
        })
        .with_context(|| format!("cannot list {}", seeds.display()))?;
    names.sort();
    let prefix = format!("{coding}-");
    let mut runs = Vec::new();
    for name in names {
        if name.to_string_lossy().starts_with(&prefix) {
            if let Some(run) = read_seed_run(&seeds.join(name))? {
                runs.push(run);
            }
        }
    }
    runs.sort_by_key(|r| r.seed);
    Ok(runs)
}

fn read_seed_run(run: &Path) -> Result<Option<SeedRun>> {
    let Some(value) = std::fs::read_to_string(run.join("result.json"))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
    else {
        return Ok(None); // a run still going, or cut short
    };
    let Some((wall_s, user, system)) = std::fs::read_to_string(run.join("time.txt"))
        .ok()
        .and_then(|text| last_three_numbers(&text))
    else {
        return Ok(None);
    };
    let result = Document {
        path: run.join("result.json"),
        value,
    };
    Ok(Some(SeedRun {
        seed: result.count(&["seed"])?,
        result: result.run_result()?,
        wall_s,
        cpu_s: user + system,
        history: read_history(&run.join("history.csv"))?,
    }))
}

/// The last three words of bash's `time` output (`%R %U %S`) as numbers.
fn last_three_numbers(text: &str) -> Option<(f64, f64, f64)> {
    let words: Vec<&str> = text.split_whitespace().collect();
    match words[words.len().saturating_sub(3)..] {
        [a, b, c] => Some((a.parse().ok()?, b.parse().ok()?, c.parse().ok()?)),
        _ => None,
    }
}

/// One row of history.csv, the columns the report uses.
#[derive(serde::Deserialize)]
struct HistoryRow {
    generation: i64,
    best: f64,
    evaluations: u64,
}

fn read_history(path: &Path) -> Result<Vec<Generation>> {
    let unreadable = |e: csv::Error| unusable(format!("cannot read {}: {e}", path.display()));
    let rows = csv::Reader::from_path(path)
        .map_err(unreadable)?
        .deserialize()
        .collect::<Result<Vec<HistoryRow>, _>>()
        .map_err(unreadable)?;
    Ok(per_generation(&rows))
}

/// The rows of a history (one per island and generation) summed up per generation, in order.
fn per_generation(rows: &[HistoryRow]) -> Vec<Generation> {
    let mut by_generation: BTreeMap<i64, Generation> = BTreeMap::new();
    for row in rows {
        let g = by_generation.entry(row.generation).or_insert(Generation {
            best: f64::INFINITY,
            evaluations: 0,
        });
        if row.best < g.best {
            g.best = row.best;
        }
        g.evaluations += row.evaluations;
    }
    by_generation.into_values().collect()
}

/// How long a run took to come within [`TOLERANCE`] of a target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Simulations made until the best of any island was within the tolerance of the target;
    /// all the run's simulations (a lower bound) if it never got there.
    pub simulations: u64,
    pub reached: bool,
}

/// Simulations made until the best of any island is within [`TOLERANCE`] of `target`.
pub fn progress(history: &[Generation], target: f64) -> Progress {
    let mut simulations = 0;
    for g in history {
        simulations += g.evaluations;
        if g.best <= target * (1.0 + TOLERANCE) {
            return Progress {
                simulations,
                reached: true,
            };
        }
    }
    Progress {
        simulations,
        reached: false,
    }
}

/// The median (mean of the middle two for an even count); NaN for none.
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// The best fitness of the FGA, the BGA and every seed run.
pub fn best_known(inputs: &Inputs) -> f64 {
    let seeds = inputs.fga_seeds.iter().chain(&inputs.bga_seeds);
    let mut best = inputs.fga.best_fitness;
    for fitness in
        std::iter::once(inputs.bga.best_fitness).chain(seeds.map(|r| r.result.best_fitness))
    {
        if fitness < best {
            best = fitness;
        }
    }
    best
}

/// One row of the table "paper against measured".
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub quantity: String,
    /// As the paper prints it.
    pub paper: String,
    pub measured: f64,
    pub unit: String,
    pub note: String,
}

fn row(quantity: String, paper: String, measured: f64, unit: &str, note: String) -> Row {
    Row {
        quantity,
        paper,
        measured,
        unit: unit.to_string(),
        note,
    }
}

/// The median CPU seconds per simulation of the seed study's FGA runs.
fn seconds_per_simulation(inputs: &Inputs) -> f64 {
    median(
        inputs
            .fga_seeds
            .iter()
            .map(|r| r.cpu_s / r.result.evaluations.max(1) as f64),
    )
}

/// The table "paper against measured"; `cpu` names the machine in a note.
pub fn main_table(inputs: &Inputs, cpu: &str) -> Vec<Row> {
    let mut rows = Vec::new();
    for (&(name, printed_xi, printed_rt), c) in PAPER_SHAFTS.iter().zip(&inputs.shafts) {
        let mut note = "derived from the stated J, G, rho".to_string();
        // Within 1 % (a NaN is not).
        let agrees = (c.impedance / printed_xi - 1.0).abs() < 0.01;
        if !agrees {
            note += &format!(
                "; the printed value is {} % off and fits neither its J nor its G",
                fixed_signed(100.0 * (printed_xi / c.impedance - 1.0), 0)
            );
        }
        // `{:?}` prints the paper's numbers as written (shortest form, 48.16546).
        rows.push(row(
            format!("impedance xi of {name}"),
            format!("{printed_xi:?}"),
            c.impedance,
            "N m s/rad",
            note,
        ));
        let note = if (c.round_trip_s / printed_rt - 1.0).abs() < 0.01 {
            ""
        } else {
            "the printed time fits a different length or modulus"
        };
        rows.push(row(
            format!("round trip 2 l / c of {name}"),
            general(printed_rt, 3),
            c.round_trip_s,
            "s",
            note.to_string(),
        ));
    }
    for (&(name, paper, unit), &value) in PAPER_OPTIMUM.iter().zip(&inputs.fga_optimum) {
        let note = if (value - paper).abs() <= 1e-6 * paper.abs() {
            "the paper's value"
        } else if name == "lash.gap" && value < paper {
            "a smaller gap lowers the impact; the first shuffle swing hardly depends on it (sensitivity below)"
        } else {
            ""
        };
        rows.push(row(
            format!("optimum {name} (FGA)"),
            format!("{paper:?}"),
            value,
            unit,
            note.to_string(),
        ));
    }
    for (&(_, label, paper), &reduction) in PAPER_REDUCTIONS.iter().zip(&inputs.fga_reductions) {
        rows.push(row(
            format!("reduction of the {label}"),
            format!("{paper:?}"),
            reduction,
            "%",
            "lash stiffness, damping and location are assumptions here; they set the impact"
                .to_string(),
        ));
    }
    // Times from the seed study's CPU seconds: the machine may have been shared while it ran.
    let fga_cpu = median(inputs.fga_seeds.iter().map(|r| r.cpu_s));
    let bga_cpu = median(inputs.bga_seeds.iter().map(|r| r.cpu_s));
    rows.push(row(
        "time per simulation".to_string(),
        "> 600".to_string(),
        seconds_per_simulation(inputs),
        "s",
        format!(
            "CPU seconds per simulation of a whole FGA run (GA and bus included; each simulation \
             stops once its first peak is final), {cpu}"
        ),
    ));
    rows.push(row(
        "GA run, float coding".to_string(),
        fixed(143.5 * 3600.0, 0),
        fga_cpu,
        "s",
        format!(
            "median CPU seconds over the seeds, one core; {} simulations for seed 1 (paper: ~800 runs, 143.5 h)",
            inputs.fga.evaluations
        ),
    ));
    rows.push(row(
        "GA run, binary coding".to_string(),
        fixed(247.0 * 3600.0, 0),
        bga_cpu,
        "s",
        format!(
            "median CPU seconds over the seeds, one core; {} simulations for seed 1 (paper: 247 h)",
            inputs.bga.evaluations
        ),
    ));
    let target = best_known(inputs);
    for (runs, label, paper) in [
        (&inputs.fga_seeds, "FGA", "~800"),
        (&inputs.bga_seeds, "BGA", "about the same"),
    ] {
        let progress: Vec<Progress> = runs.iter().map(|r| progress(&r.history, target)).collect();
        rows.push(row(
            format!("simulations to within 0.1 % of the best, {label}, median"),
            paper.to_string(),
            median(progress.iter().map(|p| p.simulations as f64)),
            "",
            format!(
                "{} seeds, {} came within 0.1 %",
                runs.len(),
                progress.iter().filter(|p| p.reached).count()
            ),
        ));
    }
    rows.push(row(
        "CPU time of a GA run, BGA / FGA, median".to_string(),
        fixed(247.0 / 143.5, 2),
        bga_cpu / fga_cpu,
        "",
        format!(
            "{} seeds each; CPU seconds, which the other work on the machine does not inflate",
            inputs.fga_seeds.len().min(inputs.bga_seeds.len())
        ),
    ));
    rows
}

/// Medians over one coding's seed runs.
struct Medians {
    to_within: f64,
    cpu_s: f64,
    simulations: f64,
}

fn medians(runs: &[SeedRun], target: f64) -> Medians {
    Medians {
        to_within: median(
            runs.iter()
                .map(|r| progress(&r.history, target).simulations as f64),
        ),
        cpu_s: median(runs.iter().map(|r| r.cpu_s)),
        simulations: median(runs.iter().map(|r| r.result.evaluations as f64)),
    }
}

/// REPORT.md.
pub fn render(inputs: &Inputs, machine: &Machine, quick: bool) -> String {
    let mut lines: Vec<String> = vec!["# The paper's study, reproduced".into(), String::new()];
    if quick {
        lines.push(
            "**Quick mode**: a tiny GA and a 0.2 s window check the pipeline; these are not the \
             study's numbers."
                .into(),
        );
        lines.push(String::new());
    }
    lines.push(format!(
        "Machine: {}, {} cores. Configs: `configs/paper.toml` (FGA), `configs/paper-bga.toml` (BGA).",
        machine.cpu, machine.cores
    ));
    lines.push(String::new());
    lines.push("| quantity | paper | measured | unit | note |".into());
    lines.push("|---|---|---|---|---|".into());
    for r in main_table(inputs, &machine.cpu) {
        lines.push(format!(
            "| {} | {} | {} | {} | {} |",
            r.quantity,
            r.paper,
            general(r.measured, 6),
            r.unit,
            r.note
        ));
    }
    let modes: Vec<String> = inputs.modes_hz.iter().map(|&f| fixed(f, 1)).collect();
    lines.extend([
        String::new(),
        format!(
            "Best fitness: FGA {}, BGA {} (original design {} rad/s).",
            general(inputs.fga.best_fitness, 6),
            general(inputs.bga.best_fitness, 6),
            general(inputs.original_speed_first_peak, 6)
        ),
        String::new(),
        "## Natural frequencies (lash closed, shafts exact)".into(),
        String::new(),
        format!(
            "{} Hz; the paper's spectra show contributions near 230 Hz and 1000 Hz.",
            modes.join(", ")
        ),
        String::new(),
        "## Sensitivity ranking (one at a time, +-10 %)".into(),
        String::new(),
        "| rank | parameter | elasticity |".into(),
        "|---|---|---|".into(),
    ]);
    for (i, f) in inputs.ranking.iter().enumerate() {
        lines.push(format!(
            "| {} | {} | {} |",
            i + 1,
            f.path,
            fixed(f.elasticity, 4)
        ));
    }
    lines.extend(codings(inputs));
    for front in &inputs.pareto {
        lines.extend(trade_off(front, &inputs.pareto));
    }
    lines.extend(
        [
            "",
            "## Figures",
            "",
            "- before and after, speed and acceleration at gearbox and differential: `fga/before_after.png`",
            "- their spectra to 1.5 kHz: `fga/spectra_before_after.png`",
            "- convergence: `fga/convergence.png`, `bga/convergence.png`",
            "- the Pareto front of shuffle against clonk, every pair of objectives, the original design marked: `pareto/pareto.png`; with the FGA's and the paper's optima marked too: `pareto/pareto_marked.png`; the wider design space's: `pareto-wide/pareto_marked.png` (when the study has them)",
            "- sensitivity: `sensitivity/sensitivity.png`; frequency response: `model/frf.png`; baseline: `baseline/trace.png`",
            "",
        ]
        .map(String::from),
    );
    lines.join("\n")
}

/// The section on one trade-off study: the front's range of each objective against the original
/// design, the single-objective optimum and the paper's optimum, the designs at the ends of the
/// front, and (for a later study) its hypervolume against the first study's reference point.
fn trade_off(front: &Front, all: &[Front]) -> Vec<String> {
    let (_, config, heading) = STUDIES[front.study];
    let mut lines: Vec<String> = vec![
        String::new(),
        heading.into(),
        String::new(),
        format!(
            "`{config}`: genes {}; {} evaluations, minimising {} together. The front holds {} \
             designs; its hypervolume is {} against the reference point ({}) derived from \
             generation 0.",
            front.gene_names.join(", "),
            front.evaluations,
            front.objectives.join(", "),
            front.designs.len(),
            general(front.hypervolume, 6),
            front
                .reference_point
                .iter()
                .map(|x| general(*x, 6))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    ];
    if let Some(first) = all.first().filter(|f| f.study < front.study) {
        let against = |f: &Front| {
            crate::ga::pareto::hypervolume::clipped_hypervolume(&f.designs, &first.reference_point)
                .unwrap_or(f64::NAN)
        };
        lines.extend([
            String::new(),
            format!(
                "Against the first study's reference point, this front's hypervolume is {} and the \
                 first study's {} ({}%).",
                general(against(front), 6),
                general(against(first), 6),
                fixed_signed(100.0 * (against(front) - against(first)) / against(first), 1)
            ),
        ]);
    }
    let paper_column = front.paper.is_some();
    lines.extend([
        String::new(),
        format!(
            "| objective | original | single-objective optimum (FGA) |{} front: lowest | front: highest |",
            if paper_column { " the paper's optimum |" } else { "" }
        ),
        format!("|---|---|---|{}---|---|", if paper_column { "---|" } else { "" }),
    ]);
    let column = |k: usize| front.designs.iter().map(move |d| d[k]);
    for (k, name) in front.objectives.iter().enumerate() {
        let lo = column(k).fold(f64::INFINITY, f64::min);
        let hi = column(k).fold(f64::NEG_INFINITY, f64::max);
        let paper = front
            .paper
            .as_ref()
            .map_or(String::new(), |p| format!(" {} |", general(p[k], 6)));
        lines.push(format!(
            "| {name} | {} | {} |{paper} {} | {} |",
            general(front.original[k], 6),
            general(front.single[k], 6),
            general(lo, 6),
            general(hi, 6)
        ));
    }
    lines.extend([
        String::new(),
        "The designs at the ends of the front (the lowest value of each objective):".into(),
        String::new(),
        format!(
            "| lowest | {} | {} |",
            front.gene_names.join(" | "),
            front.objectives.join(" | ")
        ),
        format!(
            "|---|{}",
            "---|".repeat(front.gene_names.len() + front.objectives.len())
        ),
    ]);
    for (k, name) in front.objectives.iter().enumerate() {
        let Some(i) = (0..front.designs.len())
            .min_by(|&a, &b| front.designs[a][k].total_cmp(&front.designs[b][k]))
        else {
            continue;
        };
        let cells: Vec<String> = front.genes[i]
            .iter()
            .chain(&front.designs[i])
            .map(|x| general(*x, 6))
            .collect();
        lines.push(format!("| {name} | {} |", cells.join(" | ")));
    }
    lines.extend(at_bounds(front));
    // Whether a design is on the front: no design of the front beats it on every objective.
    let dominated = |design: &[f64]| {
        front
            .designs
            .iter()
            .any(|d| d.iter().zip(design).all(|(a, b)| a <= b) && d.as_slice() != design)
    };
    let verdict = |design: &[f64]| {
        if dominated(design) {
            "dominated"
        } else {
            "not dominated"
        }
    };
    let all_better = front
        .designs
        .iter()
        .all(|d| d.iter().zip(&front.original).all(|(a, b)| a < b));
    lines.extend([
        String::new(),
        format!(
            "The single-objective optimum is {} by a design of the front{}; {} design of the \
             front beats the original on every objective.",
            verdict(&front.single),
            front.paper.as_ref().map_or(String::new(), |p| format!(
                ", the paper's optimum is {}",
                verdict(p)
            )),
            if all_better { "every" } else { "not every" }
        ),
    ]);
    // What moving along the front from the lowest first objective (the paper's) to the lowest
    // of each other one gains and costs, in per cent of the first end's values.
    let end = |k: usize| {
        (0..front.designs.len())
            .min_by(|&a, &b| front.designs[a][k].total_cmp(&front.designs[b][k]))
    };
    if let Some(first) = end(0) {
        for k in 1..front.objectives.len() {
            let Some(other) = end(k) else { continue };
            let change: Vec<String> = front
                .objectives
                .iter()
                .enumerate()
                .map(|(j, name)| {
                    let (from, to) = (front.designs[first][j], front.designs[other][j]);
                    format!("{name} {}%", fixed_signed(100.0 * (to - from) / from, 1))
                })
                .collect();
            lines.push(String::new());
            lines.push(format!(
                "From the design with the lowest {} to the one with the lowest {}: {}.",
                front.objectives[0],
                front.objectives[k],
                change.join(", ")
            ));
        }
    }
    lines
}

/// Which genes of each end of the front sit at a bound (within 0.5 % of their range): there the
/// design space, not the physics, stops the trade-off.
fn at_bounds(front: &Front) -> Vec<String> {
    let mut lines = Vec::new();
    for (k, name) in front.objectives.iter().enumerate() {
        let Some(i) = (0..front.designs.len())
            .min_by(|&a, &b| front.designs[a][k].total_cmp(&front.designs[b][k]))
        else {
            continue;
        };
        let at: Vec<String> = (front.gene_names.iter().zip(&front.genes[i]))
            .zip(&front.bounds)
            .filter_map(|((gene, &x), bounds)| {
                let (lo, hi) = (*bounds)?;
                let near = 0.005 * (hi - lo);
                if x - lo <= near {
                    Some(format!("{gene} at its lower bound"))
                } else if hi - x <= near {
                    Some(format!("{gene} at its upper bound"))
                } else {
                    None
                }
            })
            .collect();
        if front.bounds.iter().any(Option::is_some) {
            lines.push(String::new());
            lines.push(format!(
                "At the lowest {name}: {}.",
                if at.is_empty() {
                    "no gene at a bound".to_string()
                } else {
                    at.join(", ")
                }
            ));
        }
    }
    lines
}

/// Each study's front with the original design, the FGA's optimum and (when simulated) the
/// paper's optimum marked: DIR/pareto_marked.png.
fn write_marked_fronts(dir: &Path, fronts: &[Front]) -> Result<()> {
    for front in fronts {
        let mut marks = vec![
            ("original design".to_string(), front.original.clone()),
            (
                "single-objective optimum (FGA)".to_string(),
                front.single.clone(),
            ),
        ];
        if let Some(paper) = &front.paper {
            marks.push(("the paper's optimum".to_string(), paper.clone()));
        }
        let (study, config, _) = STUDIES[front.study];
        let figure = super::figures::front_figure(
            &format!("Pareto front of {config}"),
            &front.objectives,
            &front.designs,
            &marks,
        );
        crate::plot::write_png(&figure, &dir.join(study).join("pareto_marked.png"))?;
    }
    Ok(())
}

/// The section "Float against binary coding over seeds".
fn codings(inputs: &Inputs) -> Vec<String> {
    let target = best_known(inputs);
    // By seed; of two runs with one seed, the later one.
    let by_seed = |runs: &[SeedRun]| -> BTreeMap<u64, SeedRun> {
        runs.iter().map(|r| (r.seed, r.clone())).collect()
    };
    let (fga, bga) = (by_seed(&inputs.fga_seeds), by_seed(&inputs.bga_seeds));
    let both: Vec<u64> = fga
        .keys()
        .filter(|s| bga.contains_key(s))
        .copied()
        .collect();
    let n_seeds = inputs.fga_seeds.len().min(inputs.bga_seeds.len());
    let seed_list: Vec<String> = both.iter().map(u64::to_string).collect();
    let mut lines = vec![
        String::new(),
        "## Float against binary coding over seeds".into(),
        String::new(),
        format!(
            "Each coding run with {n_seeds} seeds ({}; `seeds/`), one evaluator thread each. Best \
             known fitness {}. \"To 0.1 %\": simulations made until the best individual of any \
             island was within 0.1 % of it (a run that never got there counts with all its \
             simulations). Wall times were taken while other work shared the machine; CPU times \
             (user + system) are the comparable figure.",
            seed_list.join(", "),
            general(target, 6)
        ),
        String::new(),
        "| seed | FGA to 0.1 % | FGA best | FGA simulations | FGA wall s | FGA CPU s | BGA to 0.1 % | BGA best | BGA simulations | BGA wall s | BGA CPU s |".into(),
        "|---|---|---|---|---|---|---|---|---|---|---|".into(),
    ];
    for seed in &both {
        let mut cells = Vec::new();
        for r in [&fga[seed], &bga[seed]] {
            let p = progress(&r.history, target);
            cells.extend([
                format!(
                    "{}{}",
                    p.simulations,
                    if p.reached { "" } else { " (not reached)" }
                ),
                general(r.result.best_fitness, 6),
                r.result.evaluations.to_string(),
                fixed(r.wall_s, 1),
                fixed(r.cpu_s, 1),
            ]);
        }
        lines.push(format!("| {seed} | {} |", cells.join(" | ")));
    }
    if n_seeds > 0 {
        let f = medians(&inputs.fga_seeds, target);
        let b = medians(&inputs.bga_seeds, target);
        let evaluations_ratio = b.to_within / f.to_within;
        let cpu_ratio = b.cpu_s / f.cpu_s;
        let holds = |yes: bool, no: &'static str| if yes { "holds" } else { no };
        lines.push(String::new());
        lines.push(format!(
            "Medians: to 0.1 %, FGA {} and BGA {} simulations; CPU per run, FGA {} s and BGA {} s \
             (ratio {}); simulations per run, FGA {} and BGA {}.",
            fixed(f.to_within, 0),
            fixed(b.to_within, 0),
            fixed(f.cpu_s, 1),
            fixed(b.cpu_s, 1),
            fixed(cpu_ratio, 2),
            fixed(f.simulations, 0),
            fixed(b.simulations, 0)
        ));
        lines.push(String::new());
        lines.push(format!(
            "The paper's claims: *about the same number of evaluations* {} here: the BGA needs {} \
             times the FGA's simulations to come within 0.1 %. *Binary coding takes about twice \
             the time* {}: a BGA run costs {} times the CPU of an FGA run. Its coarse grid \
             (precision 1e-4, 0.01, 1e-5) makes it breed genomes it has already seen, which the \
             fitness cache answers without a simulation (it made {} simulations per run against \
             the FGA's {}), and decoding a chromosome costs microseconds against {} ms per \
             simulation. The paper's 247 h against 143.5 h more likely came from its Matlab \
             toolbox's overhead, or from a cache it did not have, than from the coding itself.",
            holds(
                (evaluations_ratio - 1.0).abs() <= 0.3,
                "does not quite hold"
            ),
            fixed(evaluations_ratio, 2),
            holds(cpu_ratio > 1.5, "does not hold"),
            fixed(cpu_ratio, 2),
            fixed(b.simulations, 0),
            fixed(f.simulations, 0),
            fixed(1000.0 * seconds_per_simulation(inputs), 2)
        ));
    }
    lines
}

/// `x` as Python's `format(x, ".Nf")` prints it (`nan`, `inf` for the others).
pub fn fixed(x: f64, decimals: usize) -> String {
    non_finite(x, false).unwrap_or_else(|| format!("{x:.decimals$}"))
}

/// `x` as Python's `format(x, "+.Nf")` prints it.
pub fn fixed_signed(x: f64, decimals: usize) -> String {
    non_finite(x, true).unwrap_or_else(|| format!("{x:+.decimals$}"))
}

/// `x` as Python's `format(x, ".Ng")` prints it: `precision` significant digits, fixed notation
/// for exponents from -4 to below `precision` and scientific (`1.5e-05`) otherwise, trailing
/// zeros dropped.
pub fn general(x: f64, precision: usize) -> String {
    if let Some(text) = non_finite(x, false) {
        return text;
    }
    let precision = precision.max(1);
    let scientific = format!("{x:.*e}", precision - 1);
    let (mantissa, exponent) = scientific
        .split_once('e')
        .expect("`{:e}` writes an exponent");
    let exponent: i32 = exponent.parse().expect("`{:e}` writes a whole exponent");
    if exponent < -4 || exponent >= precision as i32 {
        let sign = if exponent < 0 { '-' } else { '+' };
        format!(
            "{}e{sign}{:02}",
            without_trailing_zeros(mantissa),
            exponent.abs()
        )
    } else {
        let decimals = (precision as i32 - 1 - exponent) as usize;
        without_trailing_zeros(&format!("{x:.decimals$}")).to_string()
    }
}

fn without_trailing_zeros(number: &str) -> &str {
    if number.contains('.') {
        number.trim_end_matches('0').trim_end_matches('.')
    } else {
        number
    }
}

/// Python's spelling of NaN and the infinities, `None` for a finite number.
fn non_finite(x: f64, signed: bool) -> Option<String> {
    let sign = if x.is_sign_negative() {
        "-"
    } else if signed {
        "+"
    } else {
        ""
    };
    if x.is_nan() {
        Some(format!("{}nan", if signed { "+" } else { "" }))
    } else if x.is_infinite() {
        Some(format!("{sign}inf"))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_printed_as_python_prints_them() {
        assert_eq!(general(0.00027, 3), "0.00027");
        assert_eq!(general(3.8460349312917024, 6), "3.84603");
        assert_eq!(general(400.00000000000006, 6), "400");
        assert_eq!(general(889200.0, 6), "889200");
        assert_eq!(general(1234567.0, 6), "1.23457e+06");
        assert_eq!(general(0.000012345, 6), "1.2345e-05");
        assert_eq!(general(0.0, 6), "0");
        assert_eq!(general(f64::NAN, 6), "nan");
        assert_eq!(general(f64::NEG_INFINITY, 6), "-inf");
        assert_eq!(fixed(0.125, 2), "0.12");
        assert_eq!(fixed(f64::INFINITY, 0), "inf");
        assert_eq!(fixed_signed(-22.2, 0), "-22");
        assert_eq!(fixed_signed(61.0, 0), "+61");
    }

    #[test]
    fn a_cpu_list_counts_its_ranges() {
        assert_eq!(cores_in_list("0-1\n"), Some(2));
        assert_eq!(cores_in_list("0-3,6,8-9"), Some(7));
        assert_eq!(cores_in_list("what"), None);
    }

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median([3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median([4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median([]).is_nan());
    }

    #[test]
    fn progress_counts_simulations_until_within_a_tenth_of_a_percent() {
        let rows = [
            HistoryRow {
                generation: 1,
                best: 5.2,
                evaluations: 10,
            },
            HistoryRow {
                generation: 0,
                best: 6.0,
                evaluations: 20,
            },
            HistoryRow {
                generation: 0,
                best: 5.5,
                evaluations: 20,
            },
            HistoryRow {
                generation: 1,
                best: 5.004,
                evaluations: 10,
            },
            HistoryRow {
                generation: 2,
                best: 5.0,
                evaluations: 5,
            },
        ];
        let history = per_generation(&rows);
        assert_eq!(
            history,
            [
                Generation {
                    best: 5.5,
                    evaluations: 40
                },
                Generation {
                    best: 5.004,
                    evaluations: 20
                },
                Generation {
                    best: 5.0,
                    evaluations: 5
                },
            ]
        );
        assert_eq!(
            progress(&history, 5.0),
            Progress {
                simulations: 60,
                reached: true
            }
        );
        assert_eq!(
            progress(&history, 4.0),
            Progress {
                simulations: 65,
                reached: false
            }
        );
    }

    fn seed_run(seed: u64, best_fitness: f64, cpu_s: f64) -> SeedRun {
        SeedRun {
            seed,
            result: RunResult {
                best_fitness,
                evaluations: 100,
            },
            wall_s: 2.0 * cpu_s,
            cpu_s,
            history: vec![
                Generation {
                    best: 6.0,
                    evaluations: 60,
                },
                Generation {
                    best: best_fitness,
                    evaluations: 40,
                },
            ],
        }
    }

    fn inputs() -> Inputs {
        Inputs {
            shafts: vec![
                Shaft {
                    impedance: 3.846,
                    round_trip_s: 2.705e-4,
                },
                Shaft {
                    impedance: 29.94,
                    round_trip_s: 5.957e-4,
                },
                Shaft {
                    impedance: 0.9539,
                    round_trip_s: 4.0e-4,
                },
            ],
            modes_hz: vec![2.575, 37.107],
            ranking: vec![Factor {
                path: "input.torque".into(),
                elasticity: 0.95461,
            }],
            fga: RunResult {
                best_fitness: 5.1,
                evaluations: 500,
            },
            fga_optimum: vec![0.4, 400.00000000000006, 0.02],
            fga_reductions: vec![23.5, 23.5, 37.0, 36.0],
            original_speed_first_peak: 6.7025,
            bga: RunResult {
                best_fitness: 5.2,
                evaluations: 300,
            },
            fga_seeds: vec![seed_run(1, 5.1, 10.0), seed_run(2, 5.1, 12.0)],
            bga_seeds: vec![seed_run(1, 5.1, 6.0), seed_run(2, 6.0, 8.0)],
            pareto: Vec::new(),
        }
    }

    #[test]
    fn the_trade_off_section_shows_the_ends_of_the_front_and_the_single_optimum() {
        let mut i = inputs();
        let machine = Machine {
            cpu: "a CPU".into(),
            cores: 2,
        };
        assert!(!render(&i, &machine, false).contains("Pareto front (NSGA-II)"));
        i.pareto = vec![Front {
            study: 0,
            objectives: vec!["speed".into(), "torque".into()],
            designs: vec![vec![5.1, 131.0], vec![5.5, 128.0]],
            gene_names: PAPER_OPTIMUM.map(|(g, _, _)| g.to_string()).to_vec(),
            genes: vec![vec![0.4, 400.0, 0.02], vec![0.3, 450.0, 0.03]],
            bounds: vec![Some((0.2, 0.4)), Some((400.0, 700.0)), None],
            hypervolume: 2.5,
            reference_point: vec![9.0, 170.0],
            evaluations: 8000,
            original: vec![6.5, 145.0],
            single: vec![5.1, 131.0],
            paper: None,
        }];
        let text = render(&i, &machine, false);
        assert!(text.contains("| speed | 6.5 | 5.1 | 5.1 | 5.5 |"), "{text}");
        assert!(
            text.contains("| torque | 0.3 | 450 | 0.03 | 5.5 | 128 |"),
            "{text}"
        );
        assert!(text.contains("is not dominated"), "{text}");
        assert!(
            text.contains("every design of the front beats the original"),
            "{text}"
        );
        assert!(
            text.contains("to the one with the lowest torque: speed +7.8%, torque -2.3%."),
            "{text}"
        );
        assert!(
            text.contains(
                "At the lowest speed: flywheel.inertia at its upper bound, clutch.stiffness at its lower bound."
            ),
            "{text}"
        );
        assert!(!text.contains("the paper's optimum |"), "{text}");
        // A second study over more genes, with the paper's optimum simulated: its column, its
        // verdict, and the hypervolume against the first study's reference point.
        let mut wide = i.pareto[0].clone();
        wide.study = 1;
        wide.designs = vec![vec![4.0, 120.0], vec![5.0, 80.0]];
        wide.paper = Some(vec![5.3, 130.0]);
        i.pareto.push(wide);
        let text = render(&i, &machine, false);
        assert!(
            text.contains("| speed | 6.5 | 5.1 | 5.3 | 4 | 5 |"),
            "{text}"
        );
        assert!(
            text.contains("The single-objective optimum is dominated by a design of the front, the paper's optimum is dominated;"),
            "{text}"
        );
        // (9 - 4) (170 - 120) + (9 - 5) (120 - 80) = 410 against (9 - 5.1) (170 - 131) +
        // (9 - 5.5) (131 - 128) = 162.6.
        assert!(
            text.contains("this front's hypervolume is 410 and the first study's 162.6 (+152.2%)"),
            "{text}"
        );
    }

    #[test]
    fn the_main_table_compares_the_paper_with_what_was_measured() {
        let rows = main_table(&inputs(), "a CPU");
        assert_eq!(rows.len(), 19);
        assert_eq!(rows[0].quantity, "impedance xi of shaft1");
        assert_eq!(rows[0].paper, "3.84604");
        assert_eq!(rows[0].note, "derived from the stated J, G, rho");
        assert_eq!(rows[1].paper, "0.00027");
        assert_eq!(
            rows[2].note,
            "derived from the stated J, G, rho; the printed value is +61 % off and fits neither \
             its J nor its G"
        );
        assert_eq!(
            rows[5].note,
            "the printed time fits a different length or modulus"
        );
        assert_eq!(rows[7].paper, "400.0");
        assert_eq!(rows[7].note, "the paper's value");
        assert!(rows[8].note.starts_with("a smaller gap"));
        assert!((rows[13].measured - 0.11).abs() < 1e-12); // CPU s per simulation, median
        assert_eq!(rows[14].paper, "516600");
        assert_eq!(rows[14].measured, 11.0);
        assert_eq!(rows[15].paper, "889200");
        assert_eq!(rows[16].measured, 100.0); // both FGA runs reach 5.1 after 100
        assert_eq!(rows[17].note, "2 seeds, 1 came within 0.1 %");
        assert_eq!(rows[18].paper, "1.72");
        assert_eq!(rows[18].measured, 7.0 / 11.0);
        assert!(rows.iter().all(|r| r.measured.is_finite()));
    }

    #[test]
    fn the_report_marks_a_quick_run_and_lists_the_seeds_of_both_codings() {
        let machine = Machine {
            cpu: "a CPU".into(),
            cores: 2,
        };
        let text = render(&inputs(), &machine, true);
        assert!(text.contains("**Quick mode**"));
        assert!(text.contains("Machine: a CPU, 2 cores."));
        assert!(text.contains("2.6, 37.1 Hz;"));
        assert!(text.contains("| 1 | input.torque | 0.9546 |"));
        assert!(text.contains(
            "| 2 | 100 | 5.1 | 100 | 24.0 | 12.0 | 100 (not reached) | 6 | 100 | 16.0 | 8.0 |"
        ));
        assert!(text.contains("*about the same number of evaluations* holds"));
        assert!(text.ends_with("`baseline/trace.png`\n"));
        assert!(!render(&inputs(), &machine, false).contains("Quick mode"));
    }
}
