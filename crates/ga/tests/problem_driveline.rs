//! The driveline problem: genes set model parameters by path, the fitness is the named objective
//! of the simulation, and bad paths, objectives or bounds are refused when the problem is built.

use dlga_ga::problem;
use dlga_ga::project::PAPER_PRESET;
use dlga_model::{objectives, simulate, Driveline, SimOptions};

fn paper_doc(extra: &[(&str, &str)]) -> toml::Table {
    let mut doc: toml::Table = PAPER_PRESET.parse().unwrap();
    for (path, value) in extra {
        let o: dlga_model::Override = format!("{path}={value}").parse().unwrap();
        dlga_model::document::set(&mut doc, &o.path, o.value).unwrap();
    }
    doc
}

#[test]
fn fitness_is_the_objective_of_the_simulated_design() {
    let doc = paper_doc(&[]);
    let p = problem::build(&doc).unwrap();
    let names: Vec<&str> = p.variables().iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["flywheel.inertia", "clutch.stiffness", "lash.gap"]);
    // The paper's optimum design, simulated directly with overrides, against the fitness.
    let genes = [0.4, 400.0, 0.04];
    let overrides: Vec<dlga_model::Override> = [
        "flywheel.inertia=0.4",
        "clutch.stiffness=400",
        "lash.gap=0.04",
    ]
    .iter()
    .map(|s| s.parse().unwrap())
    .collect();
    let dl = Driveline::from_toml(PAPER_PRESET, &overrides).unwrap();
    let trace = simulate(&dl, &SimOptions::default()).unwrap();
    let expected = objectives::compute(&trace, 0.5)["gearbox_out_speed_first_peak"];
    assert_eq!(p.evaluate(&genes), expected);
    // A different design gives a different fitness: the genes reach the model.
    assert_ne!(p.evaluate(&[0.3076, 527.12, 0.04]), expected);
}

#[test]
fn weighted_objectives_add_up() {
    let text = format!(
        "{}\n",
        PAPER_PRESET.replace(
            "objective = \"gearbox_out_speed_first_peak\"   # the paper's: first peak of gearbox output speed",
            "[problem.weights]\ngearbox_out_speed_first_peak = 1.0\ndifferential_in_accel_peak = 0.001"
        )
    );
    let doc: toml::Table = text.parse().unwrap();
    let p = problem::build(&doc).unwrap();
    let genes = [0.3, 500.0, 0.03];
    let o: Vec<dlga_model::Override> = [
        "flywheel.inertia=0.3",
        "clutch.stiffness=500",
        "lash.gap=0.03",
    ]
    .iter()
    .map(|s| s.parse().unwrap())
    .collect();
    let trace = simulate(
        &Driveline::from_toml(PAPER_PRESET, &o).unwrap(),
        &SimOptions::default(),
    )
    .unwrap();
    let values = objectives::compute(&trace, 0.5);
    let expected =
        values["gearbox_out_speed_first_peak"] + 0.001 * values["differential_in_accel_peak"];
    assert!((p.evaluate(&genes) - expected).abs() < 1e-12 * expected);
}

#[test]
fn a_design_the_model_rejects_is_a_failed_evaluation() {
    let p = problem::build(&paper_doc(&[])).unwrap();
    assert!(p.evaluate(&[-1.0, 400.0, 0.04]).is_nan());
}

#[test]
fn genomes_evaluated_together_equal_each_alone_and_a_rejected_one_fails_alone() {
    let p = problem::build(&paper_doc(&[])).unwrap();
    assert_eq!(p.batch_size(), dlga_model::fast::LANES);
    let genomes: Vec<[f64; 3]> = vec![
        [0.4, 400.0, 0.04],
        [0.2, 700.0, 0.06],
        [-1.0, 400.0, 0.04],
        [0.3, 550.0, 0.02],
        [0.35, 450.0, 0.05],
        [0.25, 650.0, 0.03],
    ];
    let refs: Vec<&[f64]> = genomes.iter().map(|g| g.as_slice()).collect();
    let together = p.evaluate_values_many(&refs);
    assert_eq!(together.len(), genomes.len());
    for (genes, (fitness, extra)) in genomes.iter().zip(&together) {
        let alone = p.evaluate(genes);
        assert!(extra.is_empty());
        if genes[0] < 0.0 {
            assert!(fitness.is_nan() && alone.is_nan(), "{genes:?}");
        } else {
            assert_eq!(fitness.to_bits(), alone.to_bits(), "{genes:?}");
        }
    }
}

#[test]
fn bad_paths_objectives_and_bounds_are_refused() {
    let message = |doc: toml::Table| problem::build(&doc).err().unwrap().to_string();
    let m =
        message(paper_doc(&[]).tap(|d| rename_variable(d, "clutch.stiffness", "clutch.stifness")));
    assert!(
        m.contains("'clutch.stifness' names no numeric field"),
        "{m}"
    );
    let m = message(paper_doc(&[(
        "problem.objective",
        "\"gearbox_speed_peak\"",
    )]));
    assert!(
        m.contains("unknown objective 'gearbox_speed_peak'")
            && m.contains("gearbox_out_speed_first_peak"),
        "{m}"
    );
    let mut doc = paper_doc(&[]);
    set_bound(&mut doc, 0, "lower", -0.1);
    let m = message(doc);
    assert!(
        m.contains("lower bounds") && m.contains("flywheel") && m.contains("inertia"),
        "{m}"
    );
}

trait Tap: Sized {
    fn tap(mut self, f: impl FnOnce(&mut Self)) -> Self {
        f(&mut self);
        self
    }
}
impl Tap for toml::Table {}

fn variables(doc: &mut toml::Table) -> &mut Vec<toml::Value> {
    doc.get_mut("problem")
        .unwrap()
        .as_table_mut()
        .unwrap()
        .get_mut("variable")
        .unwrap()
        .as_array_mut()
        .unwrap()
}

fn rename_variable(doc: &mut toml::Table, from: &str, to: &str) {
    for v in variables(doc) {
        let t = v.as_table_mut().unwrap();
        if t["path"].as_str() == Some(from) {
            t.insert("path".into(), toml::Value::String(to.into()));
        }
    }
}

fn set_bound(doc: &mut toml::Table, index: usize, which: &str, value: f64) {
    variables(doc)[index]
        .as_table_mut()
        .unwrap()
        .insert(which.into(), toml::Value::Float(value));
}
