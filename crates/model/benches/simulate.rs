//! One paper-preset simulation over the 0.5 s window at the automatic step with the reference
//! solver and with the fast one side by side (issue 11: the fast one in at most 0.5 ms on one
//! core), the fast one computing only the paper's objective while stepping (the GA's path, which
//! ends when the first peak is final) and the same over the whole window, plus the frequency
//! response and natural frequencies of the same chain.

use criterion::{criterion_group, criterion_main, Criterion};
use dlga_model::spec::Solver;
use dlga_model::{fast, frf, modes, objectives, simulate, Driveline, SimOptions};

/// The paper's project file, whose chain is the paper preset.
const PAPER: &str = include_str!("../../../configs/paper.toml");

fn paper() -> Driveline {
    Driveline::from_toml(PAPER, &[]).expect("paper preset is valid")
}

fn bench(c: &mut Criterion) {
    let driveline = paper();
    for (name, solver) in [("reference", Solver::Reference), ("fast", Solver::Fast)] {
        let options = SimOptions {
            solver: Some(solver),
            ..SimOptions::default()
        };
        c.bench_function(
            &format!("simulate paper 0.5 s (auto step), {name} solver"),
            |b| b.iter(|| simulate(&driveline, &options).unwrap()),
        );
    }
    let weights = [("gearbox_out_speed_first_peak".to_string(), 1.0)];
    let terms = objectives::plan_for(&driveline, &weights).expect("the paper's objective exists");
    c.bench_function(
        "objective of paper 0.5 s, fast solver while stepping",
        |b| b.iter(|| fast::evaluate(&driveline, &terms).unwrap()),
    );
    // The same stepping over the whole window: a peak over the window beside the first peak
    // keeps the stepping from ending when the first peak is final (one speed tracked the same).
    let whole_window = [
        ("gearbox_out_speed_first_peak".to_string(), 1.0),
        ("gearbox_out_speed_peak".to_string(), 0.0),
    ];
    let whole_window = objectives::plan_for(&driveline, &whole_window).expect("both exist");
    c.bench_function(
        "objective of paper 0.5 s, fast solver while stepping, whole window",
        |b| b.iter(|| fast::evaluate(&driveline, &whole_window).unwrap()),
    );
    // The GA's batches: four designs over the paper problem's bounds, one by one and stepped
    // together (criterion's throughput line gives simulations per second).
    let designs: Vec<Driveline> = (0..4)
        .map(|i| {
            let u = f64::from(i) / 3.0;
            let genes = [
                format!("flywheel.inertia={}", 0.2 + 0.2 * u),
                format!("clutch.stiffness={}", 700.0 - 300.0 * u),
                format!("lash.gap={}", 0.06 - 0.04 * u),
            ];
            let overrides: Vec<_> = genes.iter().map(|g| g.parse().unwrap()).collect();
            Driveline::from_toml(PAPER, &overrides).expect("a design within the bounds")
        })
        .collect();
    let designs: Vec<&Driveline> = designs.iter().collect();
    let mut group = c.benchmark_group("objective of 4 paper designs");
    group.throughput(criterion::Throughput::Elements(designs.len() as u64));
    group.bench_function("one by one", |b| {
        b.iter(|| {
            (designs.iter())
                .map(|d| fast::evaluate_each(d, &terms).unwrap())
                .collect::<Vec<_>>()
        })
    });
    group.bench_function("stepped together", |b| {
        b.iter(|| fast::evaluate_each_many(&designs, &terms))
    });
    group.finish();
    let freqs: Vec<f64> = (1..=2000).map(f64::from).collect();
    c.bench_function("frf paper 2000 frequencies", |b| {
        b.iter(|| frf::frequency_response(&driveline, &freqs).unwrap())
    });
    c.bench_function("modes paper below 2 kHz", |b| {
        b.iter(|| modes::natural_frequencies(&driveline, 2000.0).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
