//! `driveline sensitivity`: builds the study's factors from every numeric model parameter, runs
//! it on local worker threads (the GA's evaluation path) with a progress bar, and writes the
//! ranked table (stdout, CSV, JSON) and a bar chart.

use anyhow::{bail, Result};
use indicatif::{ProgressBar, ProgressStyle};

use super::common::Common;
use crate::cli::output::{file, write_json};
use crate::ga::ThreadPoolEvaluator;
use crate::model::document::numeric_fields;
use crate::plot::bars::{write_bar_chart, BarChart};
use crate::problem::driveline::DrivelineProblem;
use crate::problem::{Objective, Variable};
use crate::sensitivity::{self, StudySettings};

/// Runs the subcommand.
pub(super) fn run(
    common: &Common,
    objective: Option<String>,
    change_percent: f64,
    range_percent: f64,
    settings: &StudySettings,
    threads: Option<usize>,
) -> Result<()> {
    if !(range_percent > 0.0 && range_percent < 100.0) {
        bail!("--range {range_percent}: must lie strictly between 0 and 100 (percent either side of nominal)");
    }
    settings.check()?;
    let project = common.project()?;
    project.driveline()?;
    let objective = match objective {
        Some(name) => name,
        None => match crate::problem::ProblemSpec::from_document(&project.doc) {
            Ok(crate::problem::ProblemSpec::Driveline(spec)) => match spec.objective {
                Objective::Single(name) => name,
                Objective::Weighted(_) => {
                    bail!("the [problem] objective is a weighted sum: name one with --objective")
                }
                Objective::Several(names) => bail!(
                    "[problem] has several objectives ({}): name one with --objective",
                    names.join(", ")
                ),
            },
            _ => "gearbox_out_speed_first_peak".to_string(),
        },
    };
    let fraction = range_percent / 100.0;
    let factors: Vec<(Variable, f64)> = numeric_fields(&project.doc)
        .into_iter()
        .filter(|(_, value)| *value != 0.0)
        .map(|(path, value)| {
            let (a, b) = (value * (1.0 - fraction), value * (1.0 + fraction));
            (
                Variable {
                    name: path,
                    lower: a.min(b),
                    upper: a.max(b),
                    integer: false,
                },
                value,
            )
        })
        .collect();
    let variables: Vec<Variable> = factors.iter().map(|(v, _)| v.clone()).collect();
    let problem = DrivelineProblem::new(
        &project.doc,
        variables,
        Objective::Single(objective.clone()),
    );
    let nominal: Vec<f64> = factors.iter().map(|(_, v)| *v).collect();
    problem
        .objective_of(&nominal)
        .map_err(|e| anyhow::anyhow!("objective '{objective}': {e}"))?;
    let problem = std::sync::Arc::new(problem);
    let mut evaluator = match threads {
        Some(k) => ThreadPoolEvaluator::new(problem, k),
        None => ThreadPoolEvaluator::per_core(problem),
    };
    let total = 1 + 2 * factors.len() + settings.trajectories * (factors.len() + 1);
    println!(
        "{} factors (every non-zero numeric parameter), {total} simulations, objective {objective}",
        factors.len()
    );
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} simulations, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let study = sensitivity::run(&factors, settings, &mut evaluator, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();

    println!(
        "nominal {objective} = {:.6}; one-at-a-time +-{change_percent} %, Morris over +-{range_percent} % ({} trajectories)",
        study.nominal_objective, settings.trajectories
    );
    println!(
        "{:>4} {:<28} {:>12} {:>12} {:>12} {:>12}",
        "rank", "parameter", "nominal", "elasticity", "morris mu*", "morris sigma"
    );
    for (rank, f) in study.factors.iter().enumerate() {
        println!(
            "{:>4} {:<28} {:>12.4e} {:>12.4} {:>12.4e} {:>12.4e}",
            rank + 1,
            f.path,
            f.nominal,
            f.elasticity,
            f.morris_mu_star,
            f.morris_sigma
        );
    }
    let csv_path = file(&common.out, "sensitivity.csv");
    let mut writer = csv::Writer::from_path(&csv_path)?;
    for f in &study.factors {
        writer.serialize(f)?;
    }
    writer.flush()?;
    write_json(&file(&common.out, "sensitivity.json"), &study)?;
    println!("wrote {} and sensitivity.json", csv_path.display());
    if common.plot {
        let png = file(&common.out, "sensitivity.png");
        write_bar_chart(
            &BarChart {
                title: format!("Sensitivity of {objective} (one at a time, +-{change_percent} %)"),
                value_label: "|elasticity| (dy/y per dx/x)".into(),
                labels: study.factors.iter().map(|f| f.path.clone()).collect(),
                values: study.factors.iter().map(|f| f.elasticity).collect(),
                width: 1000,
            },
            &png,
        )?;
        println!("wrote {}", png.display());
    }
    if study.failed > 0 {
        println!(
            "note: {} of {} simulations failed (the model rejected the design)",
            study.failed, study.evaluations
        );
    }
    Ok(())
}
