//! Configuration: the example files build, defaults are as documented, and every bad value is
//! rejected with a message naming table, field, value and what is allowed.

use dlga_ga::config::{CrossoverConfig, EncodingConfig, MutationConfig};
use dlga_ga::crossover::RealCrossover;
use dlga_ga::mutation::RealMutation;
use dlga_ga::problem::{self, Variable};
use dlga_ga::selection::Selection;
use dlga_ga::{Archipelago, GaConfig, IslandsConfig};

fn doc(text: &str) -> toml::Table {
    text.parse().expect("test TOML")
}

fn vars(n: usize) -> Vec<Variable> {
    (0..n)
        .map(|i| Variable {
            name: format!("x{i}"),
            lower: 0.0,
            upper: 1.0,
            integer: false,
        })
        .collect()
}

#[test]
fn example_configs_build() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/rastrigin.toml"
    ))
    .unwrap();
    let d = doc(&text);
    let p = problem::build(&d).unwrap();
    assert_eq!(p.variables().len(), 10);
    let ga = Archipelago::from_document(&d, p.variables(), None).unwrap();
    assert_eq!(ga.islands().len(), 4);
    assert_eq!(ga.topology().destinations(3), &[0]);

    let paper = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/paper.toml"
    ))
    .unwrap();
    let d = doc(&paper);
    let spec = problem::ProblemSpec::from_document(&d).unwrap();
    let problem::ProblemSpec::Driveline(spec) = spec else {
        panic!("the paper optimises the driveline")
    };
    let names: Vec<_> = spec.variables.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["flywheel.inertia", "clutch.stiffness", "lash.gap"]);
    for (v, (original, optimum)) in
        spec.variables
            .iter()
            .zip([(0.3076, 0.4), (527.12, 400.0), (0.04, 0.04)])
    {
        assert!(
            (v.lower..=v.upper).contains(&original) && (v.lower..=v.upper).contains(&optimum),
            "{}",
            v.name
        );
    }
    let ga = GaConfig::from_document(&d, None).unwrap();
    let islands = IslandsConfig::from_document(&d, ga.population).unwrap();
    assert_eq!(
        (
            ga.encoding.clone(),
            ga.population * islands.count,
            ga.termination.generations
        ),
        (EncodingConfig::Real, 80, 100)
    );
    Archipelago::new(&ga, &islands, &spec.variables).unwrap();
}

#[test]
fn defaults_are_the_tuned_real_coded_settings() {
    let ga = GaConfig::from_document(&doc(""), None).unwrap();
    assert_eq!(ga.encoding, EncodingConfig::Real);
    assert_eq!(
        (
            ga.population,
            ga.elitism,
            ga.termination.generations,
            ga.seed
        ),
        (20, 1, 100, 1)
    );
    assert_eq!(ga.selection, Selection::Tournament { size: 4 });
    assert_eq!(
        ga.crossover,
        CrossoverConfig::Real(RealCrossover::MultiPoint { points: 3 })
    );
    assert_eq!(
        ga.mutation,
        MutationConfig::Real(RealMutation::Polynomial { eta: 20.0 })
    );
    assert_eq!(
        (ga.crossover_rate, ga.mutation_rate, ga.failure_penalty),
        (0.9, None, f64::INFINITY)
    );
    let multi = GaConfig::from_document(&doc("[ga]\nalgorithm = \"nsga2\""), None).unwrap();
    assert_eq!(
        (multi.crossover, multi.crossover_rate),
        (
            CrossoverConfig::Real(RealCrossover::MultiPoint { points: 7 }),
            1.0
        ),
        "NSGA-II's own defaults"
    );
    let pinned = "[ga]\nalgorithm = \"nsga2\"\ncrossover_points = 3\ncrossover_rate = 0.9";
    let pinned = GaConfig::from_document(&doc(pinned), None).unwrap();
    assert_eq!(
        (pinned.crossover, pinned.crossover_rate),
        (ga.crossover, ga.crossover_rate),
        "and set values override them"
    );
    let small = GaConfig::from_document(&doc("[ga]\npopulation = 3"), None).unwrap();
    assert_eq!(
        small.selection,
        Selection::Tournament { size: 3 },
        "the default tournament fits the population"
    );
    assert_eq!(
        GaConfig::from_document(&doc("[ga]\nseed = 5"), Some(9))
            .unwrap()
            .seed,
        9
    );
    let islands = IslandsConfig::from_document(&doc(""), 20).unwrap();
    assert_eq!(
        (islands.count, islands.interval, islands.migrants),
        (1, 10, 1)
    );
}

/// Each case: the TOML, the table and field the message must name.
#[test]
fn every_bad_value_is_rejected_with_a_clear_message() {
    let cases: &[(&str, &str, &str)] = &[
        ("[ga]\nencoding = \"float\"", "ga", "encoding"),
        ("[ga]\npopulation = 1", "ga", "population"),
        ("[ga]\npopulation = 2.5", "ga", "population"),
        ("[ga]\npopulation = -4", "ga", "population"),
        ("[ga]\npopulation = 10\nelitism = 10", "ga", "elitism"),
        ("[ga]\ngenerations = 0", "ga", "generations"),
        ("[ga]\nseed = -1", "ga", "seed"),
        ("[ga]\nselection = \"best\"", "ga", "selection"),
        (
            "[ga]\npopulation = 10\ntournament_size = 11",
            "ga",
            "tournament_size",
        ),
        ("[ga]\ntournament_size = 0", "ga", "tournament_size"),
        ("[ga]\nranking_pressure = 2.5", "ga", "ranking_pressure"),
        ("[ga]\ncrossover = \"two_point\"", "ga", "crossover"),
        (
            "[ga]\nencoding = \"binary\"\ncrossover = \"sbx\"",
            "ga",
            "crossover",
        ),
        ("[ga]\ncrossover_rate = 1.5", "ga", "crossover_rate"),
        ("[ga]\ncrossover_rate = \"high\"", "ga", "crossover_rate"),
        ("[ga]\ncrossover_points = 0", "ga", "crossover_points"),
        ("[ga]\nblx_alpha = -0.1", "ga", "blx_alpha"),
        ("[ga]\nsbx_eta = -1", "ga", "sbx_eta"),
        ("[ga]\nmutation = \"bit_flip\"", "ga", "mutation"),
        (
            "[ga]\nencoding = \"binary\"\nmutation = \"gaussian\"",
            "ga",
            "mutation",
        ),
        ("[ga]\nmutation_rate = -0.01", "ga", "mutation_rate"),
        ("[ga]\ngaussian_sigma = 0", "ga", "gaussian_sigma"),
        ("[ga]\nnon_uniform_b = 0", "ga", "non_uniform_b"),
        ("[ga]\npolynomial_eta = 5000", "ga", "polynomial_eta"),
        ("[ga]\nbounds = \"wrap\"", "ga", "bounds"),
        ("[ga]\nfailure_penalty = nan", "ga", "failure_penalty"),
        ("[ga]\ncache = 1", "ga", "cache"),
        ("[ga]\nmax_evaluations = 0", "ga", "max_evaluations"),
        ("[ga]\ntarget_fitness = \"zero\"", "ga", "target_fitness"),
        ("[ga]\nstagnation = 0", "ga", "stagnation"),
        ("[ga]\ntime_limit = 0", "ga", "time_limit"),
        ("[ga]\nprecision = 0.01", "ga", "precision"),
        (
            "[ga]\nencoding = \"binary\"\nprecision = 0",
            "ga",
            "precision",
        ),
        (
            "[ga]\nencoding = \"binary\"\nprecision = [0.1, -1]",
            "ga",
            "precision",
        ),
        ("[ga]\ngray = false", "ga", "gray"),
        ("[ga]\nmutaton_rate = 0.1", "ga", "mutaton_rate"),
        ("ga = 3", "ga", "(the table itself)"),
        ("[islands]\ncount = 0", "islands", "count"),
        (
            "[islands]\ncount = 4\ntopology = \"torus\"",
            "islands",
            "topology",
        ),
        (
            "[islands]\ncount = 3\ntopology = \"random\"\nrandom_degree = 3",
            "islands",
            "random_degree",
        ),
        (
            "[islands]\ncount = 3\ntopology = \"adjacency\"",
            "islands",
            "adjacency",
        ),
        (
            "[islands]\ncount = 3\ntopology = \"adjacency\"\nadjacency = [[1], [2]]",
            "islands",
            "adjacency",
        ),
        (
            "[islands]\ncount = 3\ntopology = \"adjacency\"\nadjacency = [[1], [2], [3]]",
            "islands",
            "adjacency",
        ),
        (
            "[islands]\ncount = 3\ntopology = \"adjacency\"\nadjacency = [[0], [2], [0]]",
            "islands",
            "adjacency",
        ),
        (
            "[islands]\ncount = 3\nadjacency = [[1], [2], [0]]",
            "islands",
            "adjacency",
        ),
        (
            "[islands]\nmigration_interval = 0",
            "islands",
            "migration_interval",
        ),
        ("[islands]\nmigrants = 20", "islands", "migrants"),
        ("[islands]\nemigrants = \"worst\"", "islands", "emigrants"),
        (
            "[islands]\nemigrant_tournament = 0",
            "islands",
            "emigrant_tournament",
        ),
        (
            "[islands]\nreplacement = \"best\"",
            "islands",
            "replacement",
        ),
        ("[islands]\nislands = 4", "islands", "islands"),
        // 10,000 islands of a million: each bound alone, but 1e10 individuals together.
        (
            "[ga]\npopulation = 1000000\n[islands]\ncount = 10000",
            "islands",
            "count",
        ),
    ];
    for (text, table, field) in cases {
        let d = doc(text);
        let err = GaConfig::from_document(&d, None)
            .and_then(|ga| IslandsConfig::from_document(&d, ga.population).map(|_| ()))
            .expect_err(text);
        assert_eq!(
            (err.table.as_str(), err.field.as_str()),
            (*table, *field),
            "{text}: {err}"
        );
        let message = err.to_string();
        assert!(
            message.starts_with(&format!("[{table}] field `{field}` = ")),
            "{message}"
        );
        assert!(
            message.len() > 30,
            "the message says what is allowed: {message}"
        );
    }
}

#[test]
fn problem_dependent_checks() {
    let d = doc("[ga]\nencoding = \"binary\"\nprecision = [0.1, 0.1]");
    let err = Archipelago::from_document(&d, &vars(3), None).unwrap_err();
    assert_eq!(err.field, "precision", "{err}");
    let err = Archipelago::from_document(
        &doc("[ga]\nencoding = \"binary\"\nprecision = 1e-300"),
        &vars(1),
        None,
    )
    .unwrap_err();
    assert!(err.to_string().contains("coarser precision"), "{err}");
    let err = Archipelago::from_document(&doc(""), &[], None).unwrap_err();
    assert!(err.to_string().contains("at least one variable"), "{err}");
    let mut bad = vars(1);
    bad[0].upper = f64::NAN;
    assert!(Archipelago::from_document(&doc(""), &bad, None).is_err());
}

#[test]
fn problem_table_builds_standard_functions_and_checks_the_driveline_model() {
    let p = problem::build(&doc("[problem]\nkind = \"ackley\"\ndimension = 3")).unwrap();
    assert_eq!(p.variables().len(), 3);
    assert_eq!(p.variables()[0].upper, 32.768);
    let err = problem::build(&doc(
        "[problem]\nkind = \"driveline\"\nobjective = \"o\"\n[[problem.variable]]\npath = \"a.b\"\nlower = 0\nupper = 1",
    ))
    .err()
    .unwrap();
    assert!(err.to_string().contains("the model is not valid"), "{err}");
}

#[test]
fn paper_bga_config_is_the_paper_with_a_binary_coding() {
    let read = |name: &str| -> toml::Table {
        std::fs::read_to_string(format!(
            "{}/../../configs/{name}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
        .parse()
        .unwrap()
    };
    let (float, binary) = (read("paper.toml"), read("paper-bga.toml"));
    for table in ["component", "input", "simulation", "problem", "islands"] {
        assert_eq!(float[table], binary[table], "[{table}] differs");
    }
    assert_eq!(binary["ga"]["encoding"].as_str(), Some("binary"));
    let problem = problem::build(&binary).unwrap();
    assert!(Archipelago::from_document(&binary, problem.variables(), None).is_ok());
}

#[test]
fn the_run_holds_at_most_ten_million_individuals() {
    let islands = |count: usize, population: usize| {
        let d = doc(&format!(
            "[ga]\npopulation = {population}\n[islands]\ncount = {count}"
        ));
        let ga = GaConfig::from_document(&d, None).expect("a valid [ga]");
        IslandsConfig::from_document(&d, ga.population)
    };
    assert!(islands(10, 1_000_000).is_ok());
    assert!(islands(10_000, 1_000).is_ok());
    let message = islands(11, 1_000_000)
        .expect_err("1.1e7 individuals")
        .to_string();
    for part in [
        "`count` = 11",
        "from 1 to 10 ",
        "population = 1000000",
        "10000000 individuals",
    ] {
        assert!(message.contains(part), "{part:?} not in {message}");
    }
}
