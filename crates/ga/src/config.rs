//! The `[ga]` and `[islands]` tables: encoding, operators and their rates, elitism, bounds policy,
//! failure penalty, cache, termination, and the island model (count, topology, migration). Every
//! value is range-checked here, with a message naming the table, the field, the value and what is
//! allowed; unknown fields are rejected too, since a misspelt one would silently be ignored.
//!
//! The defaults are the real-coded settings tuned on the Rastrigin-10D benchmark of the README
//! (4 islands x 20 x 100 generations): tournament of 4, three-point gene exchange (the paper's
//! crossover with more cross-sites) with Pc 0.9, polynomial mutation with eta 20 and Pm = 1/n,
//! elitism 1, reflection at the bounds. Gene exchange suits problems whose variables act fairly
//! independently; SBX and BLX-alpha are there for strongly coupled ones. With `algorithm =
//! "nsga2"` two defaults differ, measured on ZDT1-3 and DTLZ2 (4 islands x 20 x 250
//! generations): seven cross-sites instead of three and Pc 1 instead of 0.9.

use super::bounds::BoundsPolicy;
use super::crossover::{BinaryCrossover, RealCrossover};
use super::mutation::RealMutation;
use super::policies::{EmigrantPolicy, ReplacementPolicy};
use super::selection::Selection;
use super::termination::Termination;
use super::topology::TopologySpec;
use crate::problem::fields::{table, FieldError, Fields};
use crate::problem::Variable;
use serde::{Deserialize, Serialize};

/// Largest island population and island count accepted (guards against typos).
pub const MAX_POPULATION: usize = 1_000_000;
pub const MAX_ISLANDS: usize = 10_000;
/// Most individuals of a run (islands x population): each is held with its offspring and, in a
/// checkpoint, written; beyond this the members alone take gigabytes and a run would end when
/// memory runs out rather than with this message.
pub const MAX_INDIVIDUALS: usize = 10_000_000;

/// Genome representation as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EncodingConfig {
    Real,
    /// `precision`: the largest acceptable step, one value for all variables or one per variable;
    /// empty means 16 bits per variable.
    Binary {
        precision: Vec<f64>,
        gray: bool,
    },
}

/// Crossover for the configured encoding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CrossoverConfig {
    Real(RealCrossover),
    Binary(BinaryCrossover),
}

/// Mutation for the configured encoding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MutationConfig {
    Real(RealMutation),
    BitFlip,
}

/// Which GA the islands run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// One fitness: selection, crossover, mutation, elitism ([`crate::island`]).
    Generational,
    /// Several objectives: NSGA-II ([`crate::nsga2`]) on every island.
    Nsga2,
}

/// Largest archive of non-dominated designs (`[ga] archive`).
pub const MAX_ARCHIVE: usize = 100_000;

/// The `[ga]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaConfig {
    pub algorithm: Algorithm,
    /// Non-dominated designs the run keeps (NSGA-II).
    pub archive: usize,
    pub seed: u64,
    pub encoding: EncodingConfig,
    /// Members per island.
    pub population: usize,
    /// The `elitism` best members of each island survive a generation intact.
    pub elitism: usize,
    pub selection: Selection,
    /// By default three-point gene exchange for real genes (seven points with NSGA-II), uniform
    /// exchange for bits.
    pub crossover: CrossoverConfig,
    /// Probability that a pair of parents is crossed (else the children are copies); by default
    /// 0.9, and 1 with NSGA-II.
    pub crossover_rate: f64,
    pub mutation: MutationConfig,
    /// Probability per gene (real) or per bit (binary); `None`: one over the number of genes or bits.
    pub mutation_rate: Option<f64>,
    pub bounds: BoundsPolicy,
    /// The fitness given to a failed evaluation (NaN or infinite result): `inf` by default, so a
    /// failed member loses every comparison and is never chosen by roulette or SUS.
    pub failure_penalty: f64,
    /// Whether genomes already evaluated in the run are looked up instead of evaluated again.
    pub cache: bool,
    pub termination: Termination,
}

/// The `[islands]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IslandsConfig {
    pub count: usize,
    pub topology: TopologySpec,
    /// Migration after every `interval` generations.
    pub interval: u64,
    /// Emigrants per island per migration.
    pub migrants: usize,
    pub emigrants: EmigrantPolicy,
    pub replacement: ReplacementPolicy,
}

/// Default tournament size (capped at the population).
pub const DEFAULT_TOURNAMENT: usize = 4;

const REAL_CROSSOVERS: [&str; 5] = ["one_point", "multi_point", "arithmetic", "blx", "sbx"];
const BINARY_CROSSOVERS: [&str; 3] = ["one_point", "two_point", "uniform"];
const REAL_MUTATIONS: [&str; 4] = ["uniform", "gaussian", "non_uniform", "polynomial"];

impl GaConfig {
    /// Reads `[ga]`; `seed_override` (e.g. from the command line) replaces `[ga] seed`.
    pub fn from_document(
        doc: &toml::Table,
        seed_override: Option<u64>,
    ) -> Result<GaConfig, FieldError> {
        let empty = toml::Table::new();
        let mut f = Fields::new("ga", table(doc, "ga", &empty)?);
        let algorithm =
            match f.choice_or("algorithm", "generational", &["generational", "nsga2"])? {
                "nsga2" => Algorithm::Nsga2,
                _ => Algorithm::Generational,
            };
        let archive = f.usize_or("archive", 1000, 1, MAX_ARCHIVE)?;
        let seed = f.u64_or("seed", 1, 0, u64::MAX)?;
        let binary = f.choice_or("encoding", "real", &["real", "binary"])? == "binary";
        let precision = precision(&mut f)?;
        let gray = f.bool_or("gray", true)?;
        if !binary && (f.raw("precision").is_some() || f.raw("gray").is_some()) {
            let field = if f.raw("precision").is_some() {
                "precision"
            } else {
                "gray"
            };
            return Err(f.error(
                field,
                "only for encoding = \"binary\"; remove it or set the encoding",
            ));
        }
        let population = f.usize_or("population", 20, 2, MAX_POPULATION)?;
        let elitism = f
            .usize_or("elitism", 1, 0, population - 1)
            .map_err(|e| e.hint(format!("(fewer than population = {population})")))?;

        let selection = match f.choice_or(
            "selection",
            "tournament",
            &["tournament", "roulette", "sus", "ranking"],
        )? {
            "roulette" => Selection::Roulette,
            "sus" => Selection::Sus,
            "ranking" => Selection::Ranking { pressure: 0.0 },
            _ => Selection::Tournament { size: 0 },
        };
        let size = f
            .usize_or(
                "tournament_size",
                DEFAULT_TOURNAMENT.min(population),
                1,
                population,
            )
            .map_err(|e| e.hint(format!("(at most population = {population})")))?;
        let pressure = f.f64_or("ranking_pressure", 1.7, 1.0, 2.0)?;
        let selection = match selection {
            Selection::Tournament { .. } => Selection::Tournament { size },
            Selection::Ranking { .. } => Selection::Ranking { pressure },
            other => other,
        };

        // NSGA-II's own defaults (benchmarks.md, "NSGA-II against pygmo and DEAP"): its
        // environmental selection keeps the parents anyway, so an uncrossed pair only adds near
        // copies of them (Pc 1); seven cross-sites mix the genes more than three, and an odd
        // number exchanges half of them on average (an even number p only about p / (2p + 2),
        // as both ends stay with their parent), which measured better on every problem.
        let (default_points, default_rate) = match algorithm {
            Algorithm::Nsga2 => (7, 1.0),
            Algorithm::Generational => (3, 0.9),
        };
        let points = f.usize_or("crossover_points", default_points, 1, 1_000_000)?;
        let alpha = f.f64_or("blx_alpha", 0.5, 0.0, 10.0)?;
        let sbx_eta = f.f64_or("sbx_eta", 15.0, 0.0, 1000.0)?;
        let crossover = if binary {
            CrossoverConfig::Binary(
                match f
                    .choice_or("crossover", "uniform", &BINARY_CROSSOVERS)
                    .map_err(|e| e.hint("for encoding = \"binary\""))?
                {
                    "one_point" => BinaryCrossover::OnePoint,
                    "two_point" => BinaryCrossover::TwoPoint,
                    _ => BinaryCrossover::Uniform,
                },
            )
        } else {
            CrossoverConfig::Real(
                match f
                    .choice_or("crossover", "multi_point", &REAL_CROSSOVERS)
                    .map_err(|e| e.hint("for encoding = \"real\""))?
                {
                    "one_point" => RealCrossover::OnePoint,
                    "arithmetic" => RealCrossover::Arithmetic,
                    "blx" => RealCrossover::Blx { alpha },
                    "sbx" => RealCrossover::Sbx { eta: sbx_eta },
                    _ => RealCrossover::MultiPoint { points },
                },
            )
        };
        let crossover_rate = f.f64_or("crossover_rate", default_rate, 0.0, 1.0)?;

        let sigma = f.opt_f64_above("gaussian_sigma", 0.0, 10.0)?.unwrap_or(0.1);
        let b = f.opt_f64_above("non_uniform_b", 0.0, 100.0)?.unwrap_or(5.0);
        let poly_eta = f.f64_or("polynomial_eta", 20.0, 0.0, 1000.0)?;
        let mutation = if binary {
            f.choice_or("mutation", "bit_flip", &["bit_flip"])
                .map_err(|e| e.hint("for encoding = \"binary\""))?;
            MutationConfig::BitFlip
        } else {
            MutationConfig::Real(
                match f
                    .choice_or("mutation", "polynomial", &REAL_MUTATIONS)
                    .map_err(|e| e.hint("for encoding = \"real\""))?
                {
                    "uniform" => RealMutation::Uniform,
                    "gaussian" => RealMutation::Gaussian { sigma },
                    "non_uniform" => RealMutation::NonUniform { b },
                    _ => RealMutation::Polynomial { eta: poly_eta },
                },
            )
        };
        let mutation_rate = f.opt_f64("mutation_rate", 0.0, 1.0)?;
        let bounds = match f.choice_or("bounds", "reflect", &["reflect", "clamp"])? {
            "clamp" => BoundsPolicy::Clamp,
            _ => BoundsPolicy::Reflect,
        };
        let failure_penalty = match f.raw("failure_penalty") {
            None => f64::INFINITY,
            Some(v) => v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .filter(|x| !x.is_nan())
                .ok_or_else(|| {
                    f.error(
                        "failure_penalty",
                        "a number (or inf) worse than any real fitness",
                    )
                })?,
        };
        let cache = f.bool_or("cache", true)?;
        let termination = Termination::from_fields(&mut f)?;
        if algorithm == Algorithm::Nsga2 {
            for (field, set) in [
                ("target_fitness", termination.target_fitness.is_some()),
                ("stagnation", termination.stagnation.is_some()),
            ] {
                if set {
                    return Err(f.error(
                        field,
                        "not with algorithm = \"nsga2\": several objectives have no single best fitness; stop by generations, max_evaluations or time_limit",
                    ));
                }
            }
        }
        f.finish()?;
        Ok(GaConfig {
            algorithm,
            archive,
            seed: seed_override.unwrap_or(seed),
            encoding: if binary {
                EncodingConfig::Binary { precision, gray }
            } else {
                EncodingConfig::Real
            },
            population,
            elitism,
            selection,
            crossover,
            crossover_rate,
            mutation,
            mutation_rate,
            bounds,
            failure_penalty,
            cache,
            termination,
        })
    }

    /// Checks what depends on the problem: the precision list's length, and that every variable
    /// has `lower < upper` (an empty problem has nothing to optimise).
    pub fn check_variables(&self, variables: &[Variable]) -> Result<(), FieldError> {
        let bad = |field: &str, value: String, allowed: String| FieldError {
            table: "ga".into(),
            field: field.into(),
            value,
            allowed,
        };
        if variables.is_empty() {
            return Err(bad(
                "(problem)",
                "no variables".into(),
                "the problem must have at least one variable".into(),
            ));
        }
        if let Some(v) = variables
            .iter()
            .find(|v| !(v.lower.is_finite() && v.upper.is_finite() && v.lower < v.upper))
        {
            return Err(bad(
                "(problem)",
                format!("variable `{}` in [{}, {}]", v.name, v.lower, v.upper),
                "every variable needs finite bounds with lower < upper".into(),
            ));
        }
        if let EncodingConfig::Binary { precision, .. } = &self.encoding {
            if precision.len() > 1 && precision.len() != variables.len() {
                return Err(bad(
                    "precision",
                    format!("{} values", precision.len()),
                    format!(
                        "one number for all variables or one per variable ({})",
                        variables.len()
                    ),
                ));
            }
        }
        Ok(())
    }
}

fn precision(f: &mut Fields) -> Result<Vec<f64>, FieldError> {
    let allowed = "a positive number (the largest acceptable step of a variable) or an array of them, one per variable";
    let positive = |v: &toml::Value| {
        v.as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .filter(|x| x.is_finite() && *x > 0.0)
    };
    match f.raw("precision") {
        None => Ok(Vec::new()),
        Some(toml::Value::Array(items)) if !items.is_empty() => items
            .iter()
            .map(|v| positive(v).ok_or_else(|| f.error("precision", allowed)))
            .collect(),
        Some(v) => positive(v)
            .map(|x| vec![x])
            .ok_or_else(|| f.error("precision", allowed)),
    }
}

impl IslandsConfig {
    /// Reads `[islands]`; a missing table means one island (no migration). `population` is the
    /// island size from `[ga]`, which bounds the number of migrants.
    pub fn from_document(
        doc: &toml::Table,
        population: usize,
    ) -> Result<IslandsConfig, FieldError> {
        let empty = toml::Table::new();
        let mut f = Fields::new("islands", table(doc, "islands", &empty)?);
        let count = f.usize_or("count", 1, 1, MAX_ISLANDS)?;
        if count.saturating_mul(population) > MAX_INDIVIDUALS {
            return Err(f.error(
                "count",
                format!(
                    "a whole number from 1 to {} (count x [ga] population = {population} is at most {MAX_INDIVIDUALS} individuals)",
                    (MAX_INDIVIDUALS / population).max(1)
                ),
            ));
        }
        let default_topology = if count == 1 { "none" } else { "ring" };
        let kinds = [
            "ring",
            "ring_two_way",
            "fully_connected",
            "star",
            "random",
            "none",
            "adjacency",
        ];
        let kind = f.choice_or("topology", default_topology, &kinds)?;
        let degree = f.usize_or("random_degree", 1, 1, MAX_ISLANDS)?;
        if kind == "random" && degree >= count {
            return Err(f.error(
                "random_degree",
                format!("from 1 to {} (the other islands)", count.saturating_sub(1)),
            ));
        }
        let adjacency = adjacency(&mut f, count, kind == "adjacency")?;
        let topology = match kind {
            "ring" => TopologySpec::Ring,
            "ring_two_way" => TopologySpec::RingTwoWay,
            "fully_connected" => TopologySpec::FullyConnected,
            "star" => TopologySpec::Star,
            "random" => TopologySpec::Random { degree },
            "adjacency" => TopologySpec::Adjacency(adjacency),
            _ => TopologySpec::None,
        };
        let interval = f.u64_or("migration_interval", 10, 1, u64::MAX)?;
        let migrants = f
            .usize_or("migrants", 1, 0, population - 1)
            .map_err(|e| e.hint(format!("(fewer than [ga] population = {population})")))?;
        let emigrants = match f.choice_or("emigrants", "best", &["best", "random", "tournament"])? {
            "random" => EmigrantPolicy::Random,
            "tournament" => EmigrantPolicy::Tournament { size: 0 },
            _ => EmigrantPolicy::Best,
        };
        let size = f.usize_or("emigrant_tournament", 2, 1, population)?;
        let emigrants = match emigrants {
            EmigrantPolicy::Tournament { .. } => EmigrantPolicy::Tournament { size },
            other => other,
        };
        let replacement =
            match f.choice_or("replacement", "worst", &["worst", "random", "if_better"])? {
                "random" => ReplacementPolicy::Random,
                "if_better" => ReplacementPolicy::IfBetter,
                _ => ReplacementPolicy::Worst,
            };
        f.finish()?;
        Ok(IslandsConfig {
            count,
            topology,
            interval,
            migrants,
            emigrants,
            replacement,
        })
    }
}

fn adjacency(f: &mut Fields, count: usize, required: bool) -> Result<Vec<Vec<usize>>, FieldError> {
    let allowed = format!(
        "with topology = \"adjacency\": an array of {count} arrays, entry i listing the islands (0 to {}) that island i sends migrants to, e.g. [[1], [2], [0]]",
        count - 1
    );
    let raw = f.raw("adjacency");
    let Some(value) = raw else {
        return if required {
            Err(f.error("adjacency", allowed))
        } else {
            Ok(Vec::new())
        };
    };
    if !required {
        return Err(f.error("adjacency", "only with topology = \"adjacency\""));
    }
    let rows = value
        .as_array()
        .filter(|r| r.len() == count)
        .ok_or_else(|| f.error("adjacency", allowed.clone()))?;
    let mut out = Vec::with_capacity(count);
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .ok_or_else(|| f.error("adjacency", allowed.clone()))?;
        let mut dest = Vec::with_capacity(row.len());
        for d in row {
            let j = d
                .as_integer()
                .and_then(|j| usize::try_from(j).ok())
                .filter(|&j| j < count && j != i && !dest.contains(&j))
                .ok_or_else(|| {
                    f.error(
                        "adjacency",
                        format!("{allowed}; entry {i} has {d}: an island index other than {i}, each at most once"),
                    )
                })?;
            dest.push(j);
        }
        out.push(dest);
    }
    Ok(out)
}
