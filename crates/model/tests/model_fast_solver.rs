//! The fast solver against the reference solver, on the paper preset and on drivelines of other
//! shapes (no shaft, two shafts in parallel, a lash between two shafts, two lashes, a held wheel
//! on a spring, a gear between shafts, a long window with many impacts): first-peak speeds within
//! 0.1 % (first peaks of speed), acceleration peaks within 1 %, the same lash impacts,
//! acceleration spectra within 1 % wherever within 40 dB of the peak (at a common step); spectra
//! at the step that `converged_trace` settles on against the reference at half of it; and what
//! the fast solver's streaming objectives and genes-into-the-model path give against the trace.

mod common;
use common::*;
use dlga_model::chain::GroupKind;
use dlga_model::spec::Solver;
use dlga_model::spectrum::{
    amplitude_spectrum, converged_trace, largest_difference, Convergence, Window,
};
use dlga_model::{fast, objectives, simulate, Driveline, SimOptions, Trace};

fn run(dl: &Driveline, solver: Solver) -> Trace {
    simulate(
        dl,
        &SimOptions {
            solver: Some(solver),
            ..SimOptions::default()
        },
    )
    .unwrap()
}

/// Output nodes with an inertia of their own (massless and held nodes have no acceleration
/// state: their sampled peaks follow the wave fronts and converge slowly in both solvers).
fn inertial_nodes(dl: &Driveline) -> Vec<String> {
    dl.output_nodes()
        .into_iter()
        .filter(|&n| dl.groups[dl.nodes[n].group].kind == GroupKind::Inertial)
        .map(|n| dl.nodes[n].name.clone())
        .collect()
}

/// Runs the fast solver at its automatic step and the reference at the largest whole fraction
/// of that step within its own automatic step, and checks the objectives of issue 11 on the
/// instants both sampled (a sharp acceleration peak read at other instants would differ by the
/// sampling alone).
fn agree(label: &str, dl: &Driveline) {
    let fast = run(dl, Solver::Fast);
    let automatic = run(dl, Solver::Reference).step;
    let every = (fast.step / automatic * (1.0 - 1e-9)).ceil() as usize;
    let reference = simulate(
        dl,
        &SimOptions {
            solver: Some(Solver::Reference),
            step: Some(fast.step / every as f64),
            ..SimOptions::default()
        },
    )
    .unwrap();
    let drop = dl.spec.objectives.first_peak_drop;
    for node in inertial_nodes(dl) {
        for (quantity, bound) in [("speed", 1e-3), ("accel", 1e-2)] {
            let pick = |t: &Trace, every: usize| -> Vec<f64> {
                let column = t.node_names.iter().position(|n| *n == node).unwrap();
                let signal = if quantity == "speed" {
                    &t.speed[column]
                } else {
                    &t.accel[column]
                };
                signal.iter().step_by(every).copied().collect()
            };
            let (x, y) = (pick(&fast, 1), pick(&reference, every));
            assert_eq!(x.len(), y.len());
            let (a, b) = if quantity == "speed" {
                (
                    objectives::first_peak(&x, drop),
                    objectives::first_peak(&y, drop),
                )
            } else {
                (objectives::peak(&x), objectives::peak(&y))
            };
            assert!(
                relative_error(a, b) < bound,
                "{label}: {node} {quantity} fast {a} (h {:.2e}), reference {b} (h {:.2e})",
                fast.step,
                reference.step
            );
        }
    }
    for (x, y) in fast.lashes.iter().zip(&reference.lashes) {
        assert_eq!(x.impacts, y.impacts, "{label}: impacts of {}", x.name);
        assert!(x.impacts > 0, "{label}: lash {} never closes", x.name);
    }
    spectra_settle(label, dl, 2000.0);
}

/// The acceleration spectra of [`converged_trace`] (the fast solver, its step halved until they
/// settle) up to `fmax` within 1 % of the reference solver's, settled by the same rule from that
/// step down, wherever those lie within 40 dB of the node's peak, compared at the same instants;
/// returns the fast solver's convergence.
/// Not at the solvers' automatic steps: those are set for the objectives, and at a common step
/// of about 10 us the reference's spectra are the further off above 1 kHz (1 to 3.6 % against
/// the fast solver's 0.04 to 1.1 % on these shapes, both against the reference at an eighth of
/// the step).
fn spectra_settle(label: &str, dl: &Driveline, fmax: f64) -> Convergence {
    let (trace, convergence) = converged_trace(dl, &SimOptions::default(), fmax).unwrap();
    assert!(convergence.converged, "{label}: {convergence:?}");
    assert!(convergence.change < 1e-2, "{label}: {convergence:?}");
    assert_eq!(trace.step, convergence.step);
    // The reference settled by the same rule from the fast solver's step down.
    let from = SimOptions {
        solver: Some(Solver::Reference),
        step: Some(trace.step),
        ..SimOptions::default()
    };
    let (reference, reference_convergence) = converged_trace(dl, &from, fmax).unwrap();
    assert!(
        reference_convergence.converged,
        "{label}: the reference {reference_convergence:?}"
    );
    let every = (trace.step / reference.step).round() as usize;
    for node in inertial_nodes(dl) {
        let column = trace.node_names.iter().position(|n| *n == node).unwrap();
        let at_trace: Vec<f64> = (reference.accel[column].iter().step_by(every))
            .copied()
            .collect();
        let converged = amplitude_spectrum(&at_trace, trace.step, Window::Hann);
        let settled = amplitude_spectrum(&trace.accel[column], trace.step, Window::Hann);
        let (difference, at) = largest_difference(&settled, &converged, fmax, 40.0);
        assert!(
            difference < 1e-2,
            "{label}: {node} acceleration spectrum {:.2} % off the reference's at {at:.0} Hz \
             (steps {:.2e} and {:.2e} s)",
            100.0 * difference,
            trace.step,
            reference.step
        );
    }
    convergence
}

fn component(name: &str, kind: &str, fields: &str) -> String {
    format!("[[component]]\nname = \"{name}\"\ntype = \"{kind}\"\n{fields}\n")
}

/// The paper's chain with the components between `after` and `before` (by name) replaced.
fn paper_replacing(from: &str, to: &str, middle: &str) -> Driveline {
    let start = PAPER.find(&format!("name = \"{from}\"")).unwrap();
    let start = PAPER[..start].rfind("[[component]]").unwrap();
    let end = PAPER.find(&format!("name = \"{to}\"")).unwrap();
    let end = PAPER[..end].rfind("[[component]]").unwrap();
    driveline(&format!("{}{middle}{}", &PAPER[..start], &PAPER[end..]))
}

#[test]
fn paper_preset() {
    let dl = paper_with(&[]);
    agree("paper", &dl);
    // The paper's objective against the reference at a quarter of its step (converged).
    let fast = run(&dl, Solver::Fast);
    let converged = simulate(
        &dl,
        &SimOptions {
            solver: Some(Solver::Reference),
            step: Some(1.25e-5 / 4.0),
            ..SimOptions::default()
        },
    )
    .unwrap();
    let key = "gearbox_out_speed_first_peak";
    let (x, y) = (
        objectives::compute(&fast, 0.5)[key],
        objectives::compute(&converged, 0.5)[key],
    );
    assert!(
        relative_error(x, y) < 1e-3,
        "{key}: fast {x}, converged {y}"
    );
}

#[test]
fn the_paper_spectra_need_a_finer_step_than_the_objectives() {
    let dl = paper_with(&[]);
    let automatic = run(&dl, Solver::Fast).step;
    let convergence = spectra_settle("paper to 1.5 kHz", &dl, 1500.0);
    assert!(
        convergence.step < automatic / 2.0,
        "the automatic step {automatic:.2e} s was already fine enough: {convergence:?}"
    );
}

#[test]
fn no_shaft() {
    let text = format!(
        "{}{}{}{}{}{}{}",
        INPUT_AT("flywheel")
            .replace("torque = 1.0", "torque = 150.0")
            .replace("1e-3", "0.04"),
        component("flywheel", "inertia", "inertia = 0.3\ndamping = 0.2"),
        component(
            "clutch",
            "spring_damper",
            "stiffness = 500.0\ndamping = 10.0"
        ),
        component(
            "gearbox",
            "gear",
            "ratio = 2.08\ninertia = 0.003\ndamping = 2.0"
        ),
        component("lash", "lash", "gap = 0.04\nstiffness = 1e5\ndamping = 1.0"),
        component("hub", "inertia", "inertia = 0.05\ndamping = 0.5")
            + &component("axle", "spring_damper", "stiffness = 5000.0\ndamping = 2.0"),
        component("ground", "ground", ""),
    );
    agree("no shaft", &driveline(&text));
}

#[test]
fn two_shafts_in_parallel() {
    agree("axle count 2", &paper_with(&["axle.count=2"]));
}

#[test]
fn lash_between_two_shafts() {
    // The lash moves from the gearbox output to between the two driveshaft pieces (where the
    // joint was), with the joint's yoke as an inertia so that the mesh may have damping.
    let middle = format!(
        "{}{}{}{}",
        steel_shaft("shaft1", 0.435, 1.531e-7),
        component("lash", "lash", "gap = 0.04\nstiffness = 1e5\ndamping = 1.0"),
        component("yoke", "inertia", "inertia = 0.002"),
        steel_shaft("shaft2", 0.958, 1.192e-6),
    );
    agree(
        "lash between shafts",
        &paper_replacing("lash", "differential", &middle),
    );
}

#[test]
fn two_lashes() {
    let middle = format!(
        "{}{}",
        component(
            "differential",
            "gear",
            "ratio = 4.11\ninertia = 0.0265\ndamping = 1.0"
        ),
        component(
            "lash2",
            "lash",
            "gap = 0.01\nstiffness = 5e4\ndamping = 2.0"
        ),
    );
    agree(
        "two lashes",
        &paper_replacing("differential", "axle", &middle),
    );
}

#[test]
fn held_wheel_on_a_spring() {
    let middle = format!(
        "{}{}",
        component(
            "differential",
            "gear",
            "ratio = 4.11\ninertia = 0.0265\ndamping = 1.0"
        ),
        component("axle", "spring_damper", "stiffness = 2e4\ndamping = 5.0"),
    );
    agree(
        "held wheel on a spring",
        &paper_replacing("differential", "wheel", &middle),
    );
}

#[test]
fn gear_between_shafts() {
    let middle = format!(
        "{}{}{}",
        steel_shaft("shaft1", 0.435, 1.531e-7),
        component("transfer", "gear", "ratio = 1.5\ndamping = 0.5"),
        steel_shaft("shaft2", 0.958, 1.192e-6),
    );
    agree(
        "gear between shafts",
        &paper_replacing("shaft1", "differential", &middle),
    );
}

#[test]
fn long_window_with_many_impacts() {
    // A short pulse and little damping: the shuffle swings the lash across its gap for two
    // seconds. (Without any damping the rattle is chaotic: its impact count changes with the
    // step in both solvers, 51, 202, 398, 413 at 25, 12.5, 6.25, 3.1 us for the reference.)
    let dl = paper_with(&[
        "simulation.duration=2.0",
        "input.duration=0.01",
        "clutch.damping=0.5",
        "lash.damping=0.2",
    ]);
    let trace = run(&dl, Solver::Fast);
    assert!(
        trace.lashes[0].impacts > 10,
        "{} impacts",
        trace.lashes[0].impacts
    );
    agree("long window", &dl);
}

#[test]
fn streaming_objectives_equal_the_trace_bit_for_bit() {
    let dl = paper_with(&[]);
    let trace = run(&dl, Solver::Fast);
    let values = objectives::compute(&trace, 0.5);
    for name in [
        "gearbox_out_speed_first_peak",
        "gearbox_out_accel_peak",
        "joint_accel_rms",
        "differential_in_accel_first_peak",
        "lash_torque_peak",
        "lash_impacts",
    ] {
        let terms = objectives::plan_for(&dl, &[(name.to_string(), 1.0)]).unwrap();
        assert_eq!(fast::evaluate(&dl, &terms).unwrap(), values[name], "{name}");
    }
    let unknown = objectives::plan_for(&dl, &[("gearbox_speed_peak".to_string(), 1.0)]);
    let message = unknown.unwrap_err();
    let expected = objectives::weighted_sum(&values, &[("gearbox_speed_peak".to_string(), 1.0)]);
    assert_eq!(Err(message), expected);
}

/// Designs stepped together (the GA's batches) give each design's bits alone, whatever the
/// batch: paper designs over the GA's bounds in four lanes, two and alone (seven designs), one
/// with another window (a group of its own), a chain with two lashes whose events come at other
/// steps in every lane, and an objective that needs the net torques (run alone).
#[test]
fn designs_stepped_together_give_each_designs_bits_alone() {
    let paper = |flywheel: f64, clutch: f64, gap: f64, extra: &[&str]| {
        let mut overrides = vec![
            format!("flywheel.inertia={flywheel}"),
            format!("clutch.stiffness={clutch}"),
            format!("lash.gap={gap}"),
        ];
        overrides.extend(extra.iter().map(|s| s.to_string()));
        let overrides: Vec<&str> = overrides.iter().map(String::as_str).collect();
        paper_with(&overrides)
    };
    let mut designs: Vec<Driveline> = (0..7)
        .map(|i| {
            let u = f64::from(i) / 6.0;
            paper(0.2 + 0.2 * u, 700.0 - 300.0 * u * u, 0.06 - 0.04 * u, &[])
        })
        .collect();
    designs.push(paper(0.3, 500.0, 0.03, &["simulation.duration=0.3"]));
    let lash2 = component(
        "lash2",
        "lash",
        "gap = 0.01\nstiffness = 5e4\ndamping = 2.0",
    );
    let differential = component("differential", "gear", "ratio = 4.11\ninertia = 0.0265");
    for gap in [0.004, 0.008, 0.012, 0.016] {
        let middle = format!(
            "{differential}{}",
            lash2.replace("0.01\n", &format!("{gap}\n"))
        );
        designs.push(paper_replacing("differential", "axle", &middle));
    }
    let names = [
        "gearbox_out_speed_first_peak",
        "lash_torque_peak",
        "lash_impacts",
        "joint_accel_rms",
    ];
    for objective in names.iter().map(|n| vec![n.to_string()]).chain([
        names.iter().map(|n| n.to_string()).collect(),
        vec!["gearbox_out_accel_peak".to_string()],
    ]) {
        let weights: Vec<(String, f64)> = objective.iter().map(|n| (n.clone(), 1.0)).collect();
        let terms = objectives::plan_for(&designs[0], &weights).unwrap();
        let together: Vec<&Driveline> = designs.iter().collect();
        let many = fast::evaluate_each_many(&together, &terms);
        for (i, (design, values)) in designs.iter().zip(many).enumerate() {
            let alone = fast::evaluate_each(design, &terms).unwrap();
            let values = values.unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&values), bits(&alone), "design {i}, {objective:?}");
        }
    }
}

/// Objectives that are all first peaks of speeds end the stepping once the rest of the window
/// cannot change them (the stored energy bounds every later speed), with the whole window's
/// bits: paper designs over the GA's bounds, the paper's objective and three first peaks at
/// once, against the objectives of the whole trace. A term that needs the whole window, or an
/// input that lasts it, keeps the whole window.
#[test]
fn final_first_peaks_end_the_stepping_with_the_whole_windows_bits() {
    let sets: [&[&str]; 2] = [
        &["gearbox_out_speed_first_peak"],
        &[
            "gearbox_out_speed_first_peak",
            "flywheel_speed_first_peak",
            "differential_in_speed_first_peak",
        ],
    ];
    for (flywheel, clutch, gap) in [
        (0.3076, 527.12, 0.04),
        (0.2, 700.0, 0.06),
        (0.4, 400.0, 0.02),
        (0.2, 400.0, 0.06),
        (0.4, 700.0, 0.02),
    ] {
        let dl = paper_with(&[
            &format!("flywheel.inertia={flywheel}"),
            &format!("clutch.stiffness={clutch}"),
            &format!("lash.gap={gap}"),
        ]);
        let whole =
            objectives::compute(&run(&dl, Solver::Fast), dl.spec.objectives.first_peak_drop);
        for names in sets {
            let weights: Vec<(String, f64)> = names.iter().map(|n| (n.to_string(), 1.0)).collect();
            let terms = objectives::plan_for(&dl, &weights).unwrap();
            let values = fast::evaluate_each(&dl, &terms).unwrap();
            for (name, value) in names.iter().zip(&values) {
                assert_eq!(
                    value.to_bits(),
                    whole[*name].to_bits(),
                    "{name} of {flywheel}, {clutch}, {gap}"
                );
            }
            let (taken, steps) = fast::steps_taken(&dl, &terms).unwrap().unwrap();
            // Measured: 14 to 47 % of the window over the GA's bounds.
            assert!(
                taken < steps / 2,
                "{taken} of {steps} steps for {names:?} of {flywheel}, {clutch}, {gap}"
            );
        }
    }
    let paper = paper_with(&[]);
    let with_a_peak = objectives::plan_for(
        &paper,
        &[
            ("gearbox_out_speed_first_peak".to_string(), 1.0),
            ("gearbox_out_speed_peak".to_string(), 1.0),
        ],
    )
    .unwrap();
    let (taken, steps) = fast::steps_taken(&paper, &with_a_peak).unwrap().unwrap();
    assert_eq!(taken, steps, "a peak over the window");
    let pushed_throughout = paper_with(&["input.duration=0.5"]);
    let first_peak = objectives::plan_for(
        &pushed_throughout,
        &[("gearbox_out_speed_first_peak".to_string(), 1.0)],
    )
    .unwrap();
    let (taken, steps) = fast::steps_taken(&pushed_throughout, &first_peak)
        .unwrap()
        .unwrap();
    assert_eq!(taken, steps, "an input over the whole window");
}
