//! Every validation error names the place, the field, the value and what is allowed; bad input
//! never panics.

mod common;
use common::PAPER;
use dlga_model::simulate::MAX_STEPS;
use dlga_model::spec::Solver;
use dlga_model::{fast, objectives, simulate, Driveline, ModelError, Override, SimOptions};

fn error_of(text: &str, overrides: &[&str]) -> String {
    let overrides: Vec<Override> = match overrides
        .iter()
        .map(|s| s.parse())
        .collect::<Result<Vec<_>, ModelError>>()
    {
        Ok(o) => o,
        Err(e) => return e.to_string(),
    };
    match Driveline::from_toml(text, &overrides) {
        Ok(_) => panic!("accepted: {overrides:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "message {message:?} does not mention {part:?}"
        );
    }
}

#[test]
fn non_positive_inertia_is_rejected_with_component_field_value() {
    for value in ["0", "-0.3"] {
        let m = error_of(PAPER, &[&format!("flywheel.inertia={value}")]);
        assert_mentions(
            &m,
            &[
                "component 'flywheel'",
                "`inertia`",
                value.trim_start_matches('+'),
                "positive",
            ],
        );
    }
}

#[test]
fn non_positive_length_is_rejected() {
    let m = error_of(PAPER, &["shaft1.length=0"]);
    assert_mentions(&m, &["component 'shaft1'", "`length`", "= 0", "positive"]);
    let m = error_of(PAPER, &["axle.length=-1"]);
    assert_mentions(&m, &["component 'axle'", "`length`", "-1"]);
}

#[test]
fn nan_and_infinite_values_are_rejected() {
    let m = error_of(PAPER, &["clutch.stiffness=nan"]);
    assert_mentions(&m, &["component 'clutch'", "`stiffness`", "NaN", "finite"]);
    let m = error_of(PAPER, &["gearbox.ratio=inf"]);
    assert_mentions(&m, &["component 'gearbox'", "`ratio`", "inf", "finite"]);
    let m = error_of(PAPER, &["input.torque=-inf"]);
    assert_mentions(&m, &["[input]", "`torque`", "finite"]);
}

#[test]
fn negative_gap_is_rejected() {
    let m = error_of(PAPER, &["lash.gap=-0.01"]);
    assert_mentions(
        &m,
        &["component 'lash'", "`gap`", "-0.01", "zero or positive"],
    );
}

#[test]
fn chain_without_ground_is_rejected() {
    let text = PAPER.replace("type = \"ground\"", "type = \"joint\"");
    let m = error_of(&text, &[]);
    assert_mentions(&m, &["no ground", "type = \"ground\""]);
}

#[test]
fn chain_without_input_is_rejected() {
    let start = PAPER.find("[input]").unwrap();
    let end = PAPER.find("[simulation]").unwrap();
    let text = format!("{}{}", &PAPER[..start], &PAPER[end..]);
    let m = error_of(&text, &[]);
    assert_mentions(&m, &["no [input] table", "node"]);
    let m = error_of(PAPER, &["input.node=\"gearbox\""]);
    assert_mentions(
        &m,
        &["[input]", "`node`", "gearbox", "gearbox_in", "gearbox_out"],
    );
}

#[test]
fn unknown_keys_are_rejected() {
    let text = PAPER.replace("stiffness = 527.12", "stifness = 527.12");
    let m = error_of(&text, &[]);
    assert_mentions(&m, &["component 'clutch'", "stifness"]);
    let m = error_of(PAPER, &["wheel.radius=0.3"]);
    assert_mentions(&m, &["component 'wheel'", "radius"]);
    let m = error_of(
        &PAPER.replace("type = \"spring_damper\"", "type = \"spring\""),
        &[],
    );
    assert_mentions(&m, &["component 'clutch'", "`type`", "spring_damper"]);
}

#[test]
fn step_longer_than_the_shortest_delay_is_rejected() {
    // Shaft 1's delay is 1.352e-4 s; the step must leave at least 4 steps in it.
    let m = error_of(PAPER, &["simulation.step=2e-4"]);
    assert_mentions(
        &m,
        &[
            "[simulation]",
            "`step`",
            "0.0002",
            "shortest shaft delay",
            "1.3524e-4",
        ],
    );
    let m = error_of(PAPER, &["simulation.step=4e-5"]);
    assert_mentions(&m, &["`step`", "at most"]);
    assert!(Driveline::from_toml(PAPER, &["simulation.step=3e-5".parse().unwrap()]).is_ok());
}

#[test]
fn bad_overrides_are_rejected() {
    let m = error_of(PAPER, &["clutch.stiffness"]);
    assert_mentions(&m, &["--set clutch.stiffness", "PATH=VALUE"]);
    let m = error_of(PAPER, &["clutchstiffness=3"]);
    assert_mentions(&m, &["<component or table>.<field>"]);
    let m = error_of(PAPER, &["cluch.stiffness=400"]);
    assert_mentions(&m, &["no component or table named 'cluch'", "clutch"]);
    let m = error_of(PAPER, &["clutch.stiffness=soft"]);
    assert_mentions(&m, &["component 'clutch'", "stiffness"]);
    let m = error_of(PAPER, &["clutch.type=inertia"]);
    assert_mentions(&m, &["cannot be overridden"]);
}

#[test]
fn overrides_are_applied() {
    let dl = Driveline::from_toml(
        PAPER,
        &[
            "clutch.stiffness=400".parse().unwrap(),
            "lash.gap=0".parse().unwrap(),
        ],
    )
    .unwrap();
    let kinds: Vec<String> = dl
        .couplings
        .iter()
        .map(|c| format!("{:?}", c.kind))
        .collect();
    assert!(kinds[0].contains("stiffness: 400.0"), "{kinds:?}");
    assert!(kinds[1].contains("gap: 0.0"), "{kinds:?}");
}

#[test]
fn shaft_sections_must_be_complete_and_consistent() {
    let m = error_of(PAPER, &["shaft1.wall=0.03"]);
    assert_mentions(&m, &["component 'shaft1'", "`wall`", "leaves no tube"]);
    let m = error_of(PAPER, &["shaft2.outer_diameter=0.09"]);
    assert_mentions(
        &m,
        &["component 'shaft2'", "either `polar_moment` or diameters"],
    );
    let m = error_of(PAPER, &["axle.impedance=2.0"]);
    assert_mentions(&m, &["component 'axle'", "`impedance` and `delay`"]);
    let m = error_of(PAPER, &["axle.count=0"]);
    assert_mentions(&m, &["component 'axle'", "`count`", "at least 1"]);
}

#[test]
fn structural_errors_are_explained() {
    let m = error_of(
        &PAPER.replace("name = \"clutch\"", "name = \"flywheel\""),
        &[],
    );
    assert_mentions(&m, &["'flywheel'", "unique"]);
    let m = error_of("[input]\nnode = \"a\"\ntorque = 1.0\nduration = 1.0\n[[component]]\nname = \"s\"\ntype = \"spring_damper\"\nstiffness = 1.0\n[[component]]\nname = \"g\"\ntype = \"ground\"\n", &[]);
    assert_mentions(&m, &["starts with spring_damper 's'"]);
    let m = error_of("[input]\nnode = \"a\"\ntorque = 1.0\nduration = 1.0\n[[component]]\nname = \"a\"\ntype = \"inertia\"\ninertia = 1.0\n[[component]]\nname = \"g\"\ntype = \"ground\"\n[[component]]\nname = \"b\"\ntype = \"inertia\"\ninertia = 1.0\n", &[]);
    assert_mentions(&m, &["ground 'g' is in the middle"]);
    let m = error_of("[input]\nnode = \"a\"\ntorque = 1.0\nduration = 1.0\n[[component]]\nname = \"a\"\ntype = \"joint\"\n[[component]]\nname = \"k\"\ntype = \"spring_damper\"\nstiffness = 10.0\n[[component]]\nname = \"g\"\ntype = \"ground\"\n", &[]);
    assert_mentions(
        &m,
        &["node 'a' has no inertia and nothing that sets its speed"],
    );
    let m = error_of("not toml = = 3", &[]);
    assert_mentions(&m, &["not valid TOML"]);
    let m = error_of(PAPER, &["simulation.duration=0"]);
    assert_mentions(&m, &["[simulation]", "`duration`"]);
    let m = error_of(PAPER, &["input.rise_time=1.0"]);
    assert_mentions(&m, &["[input]", "`rise_time`", "must not exceed duration"]);
}

/// The paper preset with `overrides`, valid as a chain.
fn paper_with(overrides: &[&str]) -> Driveline {
    let overrides: Vec<Override> = overrides.iter().map(|s| s.parse().unwrap()).collect();
    Driveline::from_toml(PAPER, &overrides).expect("a valid chain")
}

/// The longest window a [`simulate::MAX_STEPS`] refusal suggests ("at most X s").
fn suggested_window(message: &str) -> f64 {
    let after = message.split("at most ").nth(1).expect("a longest window");
    after.split(" s").next().unwrap().parse().expect("a number")
}

#[test]
fn a_window_of_more_steps_than_one_simulation_may_take_is_refused_not_allocated() {
    // 200 s at a given 10 us: 2e7 steps, twice the bound, with either solver and on the GA's path.
    let d = paper_with(&["simulation.step=1e-5", "simulation.duration=200"]);
    for solver in [Solver::Reference, Solver::Fast] {
        let options = SimOptions {
            solver: Some(solver),
            ..SimOptions::default()
        };
        let m = simulate(&d, &options).unwrap_err().to_string();
        assert_mentions(
            &m,
            &[
                "[simulation]",
                "`duration` = 200",
                "2.000e7 steps",
                "the step given",
            ],
        );
        // Printed to four digits.
        let longest = 1e-5 * MAX_STEPS as f64;
        assert!((suggested_window(&m) / longest - 1.0).abs() < 1e-3, "{m}");
    }
    let terms = objectives::plan_for(&d, &[("gearbox_out_speed_first_peak".into(), 1.0)]).unwrap();
    let m = fast::evaluate(&d, &terms).unwrap_err().to_string();
    assert_mentions(&m, &["`duration` = 200", "more than the 10000000"]);

    // The automatic step shrinks as the window grows: the window suggested is the longest whose
    // own step fits the bound.
    let d = paper_with(&["simulation.duration=1e9"]);
    let m = simulate(&d, &SimOptions::default())
        .unwrap_err()
        .to_string();
    assert_mentions(&m, &["the automatic step", "shortest shaft delay"]);
    let longest = suggested_window(&m);
    let steps = |w: f64| w / fast::auto_step(&d, w);
    // Printed to four digits, rounded either way.
    assert!(
        steps(0.999 * longest) <= MAX_STEPS as f64,
        "{longest} s does not fit"
    );
    assert!(
        steps(1.01 * longest) > MAX_STEPS as f64,
        "{longest} s is not the longest"
    );

    // A shaft a million times too short: a step of 6e-14 s, refused at once, and no window of a
    // nanosecond suggested: the chain is what is wrong.
    let d = paper_with(&["shaft1.length=1e-9"]);
    let m = simulate(&d, &SimOptions::default())
        .unwrap_err()
        .to_string();
    assert_mentions(
        &m,
        &[
            "`duration` = 0.5",
            "off by orders of magnitude",
            "the shafts' lengths",
        ],
    );
    assert!(!m.contains("at most"), "{m}");

    // A ratio of 1e-300: an automatic step that underflows to zero is the chain's fault, not a
    // `step` the user gave.
    let d = paper_with(&["gearbox.ratio=1e-300"]);
    let m = simulate(&d, &SimOptions::default())
        .unwrap_err()
        .to_string();
    assert_mentions(&m, &["the automatic step", "cannot be stepped", "ratios"]);
    assert!(!m.contains("`step`"), "{m}");
}
