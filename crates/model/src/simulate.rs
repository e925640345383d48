//! Time-domain simulation of a driveline: exact travelling-wave shafts coupled to the lumped parts.
//!
//! Each shaft end acts on its node as a damper of its characteristic impedance xi plus a torque
//! source carried by the wave that left the other end one delay earlier (docs/model.md section 3). Since
//! every delay spans at least [`MIN_STEPS_PER_DELAY`] steps, the arriving waves of a step are known
//! from history: they are read with 6-point (quintic) Lagrange interpolation, whose amplitude
//! error per pass is about 4.9e-3 (omega h)^6 at worst. The lumped parts then form an ordinary differential
//! equation in the speeds of the inertial groups and the twists of the springs and lashes, which
//! classical fourth-order Runge-Kutta integrates; massless and held groups (joints, the junction
//! between a lash and a shaft, the paper's wheels with damping 1e15) have no state: their speed is
//! the root of their torque balance, a monotone piecewise-linear function, found exactly.

use super::chain::{CouplingKind, Driveline, GroupKind, MIN_STEPS_PER_DELAY};
use super::error::ModelError;
use super::lash;
use super::spec::Solver;

/// The band whose numerical damping the automatic step keeps small (docs/model.md section 4: 1 kHz content).
pub const ACCURATE_FREQUENCY_HZ: f64 = 1000.0;
/// Budget of wave-interpolation amplitude loss at [`ACCURATE_FREQUENCY_HZ`] over the window.
pub const INTERPOLATION_LOSS_BUDGET: f64 = 0.002;

/// What to simulate beyond the model's own `[simulation]` table.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// Overrides the step (s).
    pub step: Option<f64>,
    /// Overrides the window (s).
    pub duration: Option<f64>,
    /// Records the total stored energy at every step (for checks of the solver).
    pub record_energy: bool,
    /// Overrides the model's `[simulation] solver`.
    pub solver: Option<Solver>,
}

/// Time histories of a simulation, every step.
#[derive(Debug, Clone)]
pub struct Trace {
    pub step: f64,
    pub time: Vec<f64>,
    /// Output node names (chain order), with their speed (rad/s) and acceleration (rad/s^2).
    pub node_names: Vec<String>,
    pub speed: Vec<Vec<f64>>,
    pub accel: Vec<Vec<f64>>,
    /// Transmitted torques (N m): `<spring or lash>_torque`, `<shaft>_torque_in` (at its left
    /// end, into the shaft) and `<shaft>_torque_out` (at its right end, out of the shaft).
    pub torque_names: Vec<String>,
    pub torque: Vec<Vec<f64>>,
    /// Per lash: its name, its torque column, and the number of impacts (gap closings).
    pub lashes: Vec<LashRecord>,
    /// Stored energy (kinetic + elastic + waves in the shafts), J, when asked for.
    pub energy: Option<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LashRecord {
    pub name: String,
    pub torque_column: usize,
    pub impacts: u32,
    /// Time of the first impact, s.
    pub first_impact: Option<f64>,
}

impl Trace {
    /// An empty trace of the driveline's output nodes, torques and lashes, with room for `rows`
    /// steps, and the output nodes in column order.
    pub(crate) fn empty(
        dl: &Driveline,
        h: f64,
        rows: usize,
        record_energy: bool,
    ) -> (Trace, Vec<usize>) {
        let n_out = dl.output_nodes();
        let node_names: Vec<String> = n_out.iter().map(|&n| dl.nodes[n].name.clone()).collect();
        let mut torque_names = Vec::new();
        let mut lashes = Vec::new();
        for coupling in &dl.couplings {
            match coupling.kind {
                CouplingKind::Shaft(_) => {
                    torque_names.push(format!("{}_torque_in", coupling.name));
                    torque_names.push(format!("{}_torque_out", coupling.name));
                }
                CouplingKind::Lash { .. } => {
                    lashes.push(LashRecord {
                        name: coupling.name.clone(),
                        torque_column: torque_names.len(),
                        impacts: 0,
                        first_impact: None,
                    });
                    torque_names.push(format!("{}_torque", coupling.name));
                }
                CouplingKind::Spring { .. } => {
                    torque_names.push(format!("{}_torque", coupling.name))
                }
            }
        }
        let columns = |n: usize| {
            (0..n)
                .map(|_| Vec::with_capacity(rows))
                .collect::<Vec<Vec<f64>>>()
        };
        let trace = Trace {
            step: h,
            time: Vec::with_capacity(rows),
            // vec![v; n] would clone `v` without its capacity: build each column instead.
            speed: columns(n_out.len()),
            accel: columns(n_out.len()),
            node_names,
            torque: columns(torque_names.len()),
            torque_names,
            lashes,
            energy: record_energy.then(|| Vec::with_capacity(rows)),
        };
        (trace, n_out)
    }

    pub fn speed_of(&self, node: &str) -> Option<&[f64]> {
        let i = self.node_names.iter().position(|n| n == node)?;
        Some(&self.speed[i])
    }

    pub fn accel_of(&self, node: &str) -> Option<&[f64]> {
        let i = self.node_names.iter().position(|n| n == node)?;
        Some(&self.accel[i])
    }

    pub fn torque_of(&self, name: &str) -> Option<&[f64]> {
        let i = self.torque_names.iter().position(|n| n == name)?;
        Some(&self.torque[i])
    }
}

/// The step the model asks for: the largest value of the R10 series (1, 1.25, 1.6, 2, 2.5, 3.15,
/// 4, 5, 6.3, 8 x 10^k) that keeps every delay at least [`MIN_STEPS_PER_DELAY`] steps long, keeps
/// the wave-interpolation loss at 1 kHz within [`INTERPOLATION_LOSS_BUDGET`] over the window,
/// keeps omega h <= 0.1 at 1 kHz and at the fastest lumped oscillation, and resolves the fastest
/// relaxation (rate h <= 0.5).
pub fn auto_step(driveline: &Driveline, window: f64) -> f64 {
    let mut limit = window / 100.0;
    if let Some(delay) = driveline.shortest_delay() {
        limit = limit.min(delay / MIN_STEPS_PER_DELAY);
        let passes = (window / delay).max(1.0);
        let omega = 2.0 * std::f64::consts::PI * ACCURATE_FREQUENCY_HZ;
        let theta = (INTERPOLATION_LOSS_BUDGET / (4.9e-3 * passes)).powf(1.0 / 6.0);
        limit = limit.min(theta / omega);
    }
    // Runge-Kutta's own amplitude error at the accurate band: omega h <= 0.1 keeps the loss of a
    // 1 kHz swing over 0.5 s near 0.2 % (measured: 0.44 % at omega h = 0.126, 0.04 % at 0.063).
    limit = limit.min(0.1 / (2.0 * std::f64::consts::PI * ACCURATE_FREQUENCY_HZ));
    for (g, group) in driveline.groups.iter().enumerate() {
        let (stiffness, damping) = driveline.group_stiffness_and_damping(g);
        match group.kind {
            GroupKind::Inertial => {
                limit = limit.min(0.1 / (stiffness / group.inertia).sqrt().max(1e-300));
                limit = limit.min(0.5 / (damping / group.inertia).max(1e-300));
            }
            GroupKind::Massless | GroupKind::Held if stiffness > 0.0 => {
                limit = limit.min(0.5 * damping / stiffness);
            }
            _ => {}
        }
    }
    round_down_r10(limit)
}

/// The window and the step of a simulation: the options', else the model's, else the solver's
/// automatic step; rejected with the model's messages when out of range.
pub(crate) fn window_and_step(
    driveline: &Driveline,
    options: &SimOptions,
    auto: fn(&Driveline, f64) -> f64,
) -> Result<(f64, f64), ModelError> {
    let window = options
        .duration
        .unwrap_or(driveline.spec.simulation.duration);
    if !(window.is_finite() && window > 0.0) {
        return Err(ModelError::field(
            "[simulation]",
            "duration",
            window,
            "must be positive and finite (s)",
        ));
    }
    let given = options.step.or(driveline.spec.simulation.step);
    let step = given.unwrap_or_else(|| auto(driveline, window));
    if given.is_none() && !(step.is_finite() && step > 0.0) {
        return Err(ModelError::Chain(format!(
            "{AUTOMATIC_STEP} is {step:e} s, which cannot be stepped: {OFF_SCALE}"
        )));
    }
    if !(step.is_finite() && step > 0.0 && step < window) {
        return Err(ModelError::field(
            "[simulation]",
            "step",
            step,
            format!("must be positive and shorter than the window ({window} s)"),
        ));
    }
    driveline.check_step(step)?;
    let steps = window / step;
    if steps > MAX_STEPS as f64 {
        let (chosen, longest) = match given {
            Some(_) => ("the step given", MAX_STEPS as f64 * step),
            None => {
                // The automatic step shrinks as the window grows (more passes of the waves to
                // interpolate), so the longest window that fits is found by bisection.
                let (mut lo, mut hi) = (0.0, window);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if mid / auto(driveline, mid) <= MAX_STEPS as f64 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                (AUTOMATIC_STEP, lo)
            }
        };
        // A window under a millisecond shows nothing of a driveline's response: the chain is
        // what is wrong, not the window.
        let advice = if longest >= 1e-3 {
            format!("shorten the window to at most {longest:.3e} s, or {OFF_SCALE}")
        } else {
            OFF_SCALE.to_string()
        };
        return Err(ModelError::field(
            "[simulation]",
            "duration",
            window,
            format!(
                "needs {steps:.3e} steps of {step:.3e} s ({chosen}), more than the {MAX_STEPS} one simulation may take; {advice}"
            ),
        ));
    }
    Ok((window, step))
}

/// What sets the step when `[simulation] step` is not given, for messages.
const AUTOMATIC_STEP: &str = "the automatic step, which the chain's shortest shaft delay and fastest mode set (docs/model.md section 4)";

/// What to do when the step a chain needs is absurd.
const OFF_SCALE: &str = "check the chain for a value off by orders of magnitude (inertias, ratios, stiffness and damping, the shafts' lengths, moduli and densities)";

/// Most steps one simulation takes: a window that needs more is refused, rather than a trace of
/// every step (about 200 bytes a step for the paper's chain: 2 GB at the bound) that cannot be
/// allocated, or an evaluation that does not end. For the paper's chain that is a window of
/// 125 s with either solver (whose automatic steps shrink as the window grows: 12.5 us there).
pub const MAX_STEPS: usize = 10_000_000;

pub(crate) fn round_down_r10(value: f64) -> f64 {
    const SERIES: [f64; 10] = [1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0];
    let decade = 10f64.powf(value.log10().floor());
    let mantissa = value / decade;
    let pick = SERIES
        .iter()
        .rev()
        .find(|&&s| s <= mantissa * (1.0 + 1e-12))
        .copied()
        .unwrap_or(1.0);
    pick * decade
}

/// Which end of a coupling a group's node sits on.
#[derive(Clone, Copy)]
enum Side {
    Left,
    Right,
}

#[derive(Clone, Copy)]
struct Attachment {
    side: Side,
    ratio: f64,
    /// The group and speed ratio of the node at the coupling's other end.
    other_group: usize,
    other_ratio: f64,
    kind: AttachmentKind,
}

/// A coupling as seen from one of its ends, with what its torque needs.
#[derive(Clone, Copy)]
enum AttachmentKind {
    Spring {
        stiffness: f64,
        damping: f64,
        twist: usize,
    },
    Lash {
        gap: f64,
        stiffness: f64,
        damping: f64,
        twist: usize,
    },
    Shaft {
        impedance: f64,
        shaft: usize,
    },
}

struct ShaftRun {
    impedance: f64,
    delay_steps: f64,
    /// Wave leaving the left end into the shaft, T_a + xi w_a, at every step so far.
    out_left: Vec<f64>,
    /// Wave leaving the right end into the shaft, T_b - xi w_b, at every step so far.
    out_right: Vec<f64>,
    /// Interpolation stencils for the two stage offsets of a whole step (0 and 1/2): the first
    /// sample's index relative to the stage's whole step, and the six weights.
    stencils: [(isize, [f64; 6]); 2],
}

impl ShaftRun {
    fn new(impedance: f64, delay_steps: f64, capacity: usize) -> Self {
        let stencil = |offset: f64| {
            let back = offset - delay_steps;
            let k = back.floor();
            (k as isize - 2, lagrange6(back - k))
        };
        ShaftRun {
            impedance,
            delay_steps,
            out_left: Vec::with_capacity(capacity),
            out_right: Vec::with_capacity(capacity),
            stencils: [stencil(0.0), stencil(0.5)],
        }
    }

    /// Waves arriving at (the right end, the left end) at fractional step index `position`.
    #[inline]
    fn arriving(&self, position: f64) -> (f64, f64) {
        let whole = position.floor();
        let offset = position - whole;
        let (first, weights) = if offset == 0.0 {
            let (d, w) = self.stencils[0];
            (whole as isize + d, w)
        } else if offset == 0.5 {
            let (d, w) = self.stencils[1];
            (whole as isize + d, w)
        } else {
            let back = position - self.delay_steps;
            let k = back.floor();
            (k as isize - 2, lagrange6(back - k))
        };
        (
            apply_stencil(&self.out_left, first, &weights),
            apply_stencil(&self.out_right, first, &weights),
        )
    }
}

/// Weights of 6-point Lagrange interpolation on the nodes -2 ..= 3 at x in [0, 1).
#[inline]
pub(crate) fn lagrange6(x: f64) -> [f64; 6] {
    let (a, b, c, d, e, f) = (x + 2.0, x + 1.0, x, x - 1.0, x - 2.0, x - 3.0);
    let (ab, de, ef) = (a * b, d * e, e * f);
    [
        -b * c * d * ef / 120.0,
        a * c * d * ef / 24.0,
        -ab * de * f / 12.0,
        ab * c * ef / 12.0,
        -ab * c * d * f / 24.0,
        ab * c * de / 120.0,
    ]
}

/// Weighted sum of history[first ..first + 6], samples before the start counting as zero (the
/// driveline is at rest until t = 0).
#[inline]
fn apply_stencil(history: &[f64], first: isize, weights: &[f64; 6]) -> f64 {
    if first >= 0 {
        let window = &history[first as usize..first as usize + 6];
        window.iter().zip(weights).map(|(h, w)| h * w).sum()
    } else {
        (0..6)
            .filter_map(|j| {
                let i = first + j as isize;
                (i >= 0).then(|| history[i as usize] * weights[j])
            })
            .sum()
    }
}

/// Per-coupling runtime data: which state holds its twist or which shaft run it is.
#[derive(Clone, Copy)]
enum CouplingRun {
    Twist(usize),
    Shaft(usize),
}

/// What the rate of a twist state is made of: the speeds of its coupling's two end nodes, each
/// its group's speed times the node's gear ratio.
#[derive(Clone, Copy)]
struct TwistRate {
    /// Index of the twist in the state vector.
    state: usize,
    left_group: usize,
    left_ratio: f64,
    right_group: usize,
    right_ratio: f64,
}

/// Lashes attached to one group (a node has at most one coupling on each side).
const MAX_LASHES_PER_GROUP: usize = 2;

/// One lash's term in a group's torque balance.
#[derive(Clone, Copy, Default)]
struct LashTerm {
    gap: f64,
    stiffness: f64,
    damping: f64,
    twist: f64,
    ratio: f64,
    /// -1 when the group is on the lash's left side, +1 on its right.
    sign: f64,
    /// Speed of the node at the lash's other end.
    other: f64,
}

/// A group's net torque as a function of its speed w: constant + slope w + the lash terms.
struct Balance {
    constant: f64,
    slope: f64,
    lashes: [LashTerm; MAX_LASHES_PER_GROUP],
    lash_count: usize,
}

impl Balance {
    #[inline]
    fn at(&self, w: f64) -> f64 {
        let mut total = self.constant + self.slope * w;
        for term in &self.lashes[..self.lash_count] {
            let own = term.ratio * w;
            let w_rel = if term.sign < 0.0 {
                own - term.other
            } else {
                term.other - own
            };
            total += term.sign
                * term.ratio
                * lash::torque(term.gap, term.stiffness, term.damping, term.twist, w_rel);
        }
        total
    }
}

/// Partial steps tried to place a lash contact instant on a sub-step boundary.
const EVENT_ITERATIONS: usize = 4;

/// Work vectors of a Runge-Kutta step.
struct Stages<'s> {
    k2: &'s mut Vec<f64>,
    k3: &'s mut Vec<f64>,
    k4: &'s mut Vec<f64>,
    tmp: &'s mut Vec<f64>,
}

/// Values of one derivative evaluation that outputs need.
struct Scratch {
    group_speed: Vec<f64>,
    /// Arriving waves per shaft: (at the right end from the left, at the left end from the right).
    arriving: Vec<(f64, f64)>,
}

/// A driveline prepared for time stepping with a fixed step.
pub struct Simulator<'a> {
    driveline: &'a Driveline,
    step: f64,
    steps: usize,
    attachments: Vec<Vec<Attachment>>,
    group_state: Vec<Option<usize>>,
    /// (group, state index) of the inertial groups; the massless and held groups; and what the
    /// rate of each twist state is made of.
    inertial: Vec<(usize, usize)>,
    solved: Vec<usize>,
    twists: Vec<TwistRate>,
    runs: Vec<CouplingRun>,
    shafts: Vec<ShaftRun>,
    state_len: usize,
    initial: Vec<f64>,
}

impl<'a> Simulator<'a> {
    pub fn new(driveline: &'a Driveline, options: &SimOptions) -> Result<Self, ModelError> {
        let (window, step) = window_and_step(driveline, options, auto_step)?;
        let steps = (window / step).round() as usize;

        let mut state_len = 0;
        let group_state: Vec<Option<usize>> = driveline
            .groups
            .iter()
            .map(|g| {
                (g.kind == GroupKind::Inertial).then(|| {
                    state_len += 1;
                    state_len - 1
                })
            })
            .collect();
        let mut shafts = Vec::new();
        let mut initial = vec![0.0; state_len];
        let runs: Vec<CouplingRun> = driveline
            .couplings
            .iter()
            .map(|coupling| match &coupling.kind {
                CouplingKind::Shaft(s) => {
                    shafts.push(ShaftRun::new(
                        s.total_impedance(),
                        s.delay / step,
                        steps + 1,
                    ));
                    CouplingRun::Shaft(shafts.len() - 1)
                }
                other => {
                    let twist = match other {
                        CouplingKind::Lash { gap, start, .. } => match start {
                            super::spec::LashStart::Coast => -0.5 * gap,
                            super::spec::LashStart::Centre => 0.0,
                            super::spec::LashStart::Drive => 0.5 * gap,
                        },
                        _ => 0.0,
                    };
                    initial.push(twist);
                    state_len += 1;
                    CouplingRun::Twist(state_len - 1)
                }
            })
            .collect();
        let mut attachments = vec![Vec::new(); driveline.groups.len()];
        for (c, coupling) in driveline.couplings.iter().enumerate() {
            let kind = match (&coupling.kind, runs[c]) {
                (CouplingKind::Spring { stiffness, damping }, CouplingRun::Twist(twist)) => {
                    AttachmentKind::Spring {
                        stiffness: *stiffness,
                        damping: *damping,
                        twist,
                    }
                }
                (
                    CouplingKind::Lash {
                        gap,
                        stiffness,
                        damping,
                        ..
                    },
                    CouplingRun::Twist(twist),
                ) => AttachmentKind::Lash {
                    gap: *gap,
                    stiffness: *stiffness,
                    damping: *damping,
                    twist,
                },
                (_, CouplingRun::Shaft(shaft)) => AttachmentKind::Shaft {
                    impedance: shafts[shaft].impedance,
                    shaft,
                },
                _ => unreachable!("runs are built from the couplings"),
            };
            for (node, side, other) in [
                (coupling.left, Side::Left, coupling.right),
                (coupling.right, Side::Right, coupling.left),
            ] {
                let n = &driveline.nodes[node];
                let o = &driveline.nodes[other];
                attachments[n.group].push(Attachment {
                    side,
                    ratio: n.ratio,
                    other_group: o.group,
                    other_ratio: o.ratio,
                    kind,
                });
            }
        }
        let inertial = (0..driveline.groups.len())
            .filter_map(|g| group_state[g].map(|i| (g, i)))
            .collect();
        let solved = (0..driveline.groups.len())
            .filter(|&g| {
                matches!(
                    driveline.groups[g].kind,
                    GroupKind::Massless | GroupKind::Held
                )
            })
            .collect();
        let twists = driveline
            .couplings
            .iter()
            .zip(&runs)
            .filter_map(|(c, run)| match run {
                CouplingRun::Twist(i) => {
                    let (l, r) = (&driveline.nodes[c.left], &driveline.nodes[c.right]);
                    Some(TwistRate {
                        state: *i,
                        left_group: l.group,
                        left_ratio: l.ratio,
                        right_group: r.group,
                        right_ratio: r.ratio,
                    })
                }
                CouplingRun::Shaft(_) => None,
            })
            .collect();
        Ok(Simulator {
            inertial,
            solved,
            twists,
            driveline,
            step,
            steps,
            attachments,
            group_state,
            runs,
            shafts,
            state_len,
            initial,
        })
    }

    pub fn step(&self) -> f64 {
        self.step
    }

    /// Torques on the (left, right) nodes of coupling `c`, given both end speeds.
    #[inline]
    fn coupling_torques(
        &self,
        c: usize,
        y: &[f64],
        scratch: &Scratch,
        w_left: f64,
        w_right: f64,
    ) -> (f64, f64) {
        match (&self.driveline.couplings[c].kind, self.runs[c]) {
            (CouplingKind::Spring { stiffness, damping }, CouplingRun::Twist(i)) => {
                let t = stiffness * y[i] + damping * (w_left - w_right);
                (-t, t)
            }
            (
                CouplingKind::Lash {
                    gap,
                    stiffness,
                    damping,
                    ..
                },
                CouplingRun::Twist(i),
            ) => {
                let t = lash::torque(*gap, *stiffness, *damping, y[i], w_left - w_right);
                (-t, t)
            }
            (_, CouplingRun::Shaft(s)) => {
                let xi = self.shafts[s].impedance;
                let (at_right, at_left) = scratch.arriving[s];
                (-(at_left + xi * w_left), at_right - xi * w_right)
            }
            _ => unreachable!("runs are built from the couplings"),
        }
    }

    fn node_speed(&self, node: usize, scratch: &Scratch) -> f64 {
        let n = &self.driveline.nodes[node];
        n.ratio * scratch.group_speed[n.group]
    }

    /// The torque balance of group `g` as a function of its speed: an affine part gathered in
    /// one pass, plus the lashes, whose torque is piecewise linear in the speed.
    #[inline]
    fn balance(&self, g: usize, t: f64, y: &[f64], scratch: &Scratch) -> Balance {
        let dl = self.driveline;
        let mut balance = Balance {
            constant: 0.0,
            slope: -dl.groups[g].damping,
            lashes: [LashTerm::default(); MAX_LASHES_PER_GROUP],
            lash_count: 0,
        };
        for a in &self.attachments[g] {
            let r = a.ratio;
            let other = a.other_ratio * scratch.group_speed[a.other_group];
            // Torque on this node: Left gets -T, Right gets +T of the coupling's T.
            let sign = match a.side {
                Side::Left => -1.0,
                Side::Right => 1.0,
            };
            match a.kind {
                AttachmentKind::Spring {
                    stiffness,
                    damping,
                    twist,
                } => {
                    // T = k phi + c (w_left - w_right), with this node's speed r w on its side.
                    balance.constant += r * (sign * stiffness * y[twist] + damping * other);
                    balance.slope -= damping * r * r;
                }
                AttachmentKind::Shaft { impedance, shaft } => {
                    let (at_right, at_left) = scratch.arriving[shaft];
                    balance.constant += r * match a.side {
                        Side::Left => -at_left,
                        Side::Right => at_right,
                    };
                    balance.slope -= impedance * r * r;
                }
                AttachmentKind::Lash {
                    gap,
                    stiffness,
                    damping,
                    twist,
                } => {
                    if balance.lash_count < MAX_LASHES_PER_GROUP {
                        balance.lashes[balance.lash_count] = LashTerm {
                            gap,
                            stiffness,
                            damping,
                            twist: y[twist],
                            ratio: r,
                            sign,
                            other,
                        };
                        balance.lash_count += 1;
                    }
                }
            }
        }
        let input = &dl.nodes[dl.input_node];
        if input.group == g {
            balance.constant += input.ratio * dl.spec.input.torque_at(t);
        }
        balance
    }

    /// Net torque on group `g` referred to its speed, were its speed `w`.
    fn net_torque(&self, g: usize, w: f64, t: f64, y: &[f64], scratch: &Scratch) -> f64 {
        self.balance(g, t, y, scratch).at(w)
    }

    /// Speed of a massless or held group: the root of its strictly decreasing, piecewise-linear
    /// torque balance, found exactly from its values at the lash kinks.
    fn solve_group_speed(&self, g: usize, t: f64, y: &[f64], scratch: &Scratch) -> f64 {
        let balance = self.balance(g, t, y, scratch);
        let mut kinks = [0.0f64; 2 * MAX_LASHES_PER_GROUP];
        let mut count = 0;
        for term in &balance.lashes[..balance.lash_count] {
            if let Some(rel) = lash::kinks(term.gap, term.stiffness, term.damping, term.twist) {
                for w_rel in rel {
                    // w_rel = w_left - w_right with this node's speed r w on its own side.
                    kinks[count] = match term.sign < 0.0 {
                        true => (w_rel + term.other) / term.ratio,
                        false => (term.other - w_rel) / term.ratio,
                    };
                    count += 1;
                }
            }
        }
        let f = |w: f64| balance.at(w);
        let kinks = &mut kinks[..count];
        kinks.sort_by(f64::total_cmp);
        let line_root = |w0: f64, f0: f64, w1: f64, f1: f64| w0 - f0 * (w1 - w0) / (f1 - f0);
        let Some((&lowest, &highest)) = kinks.first().zip(kinks.last()) else {
            let f0 = f(0.0);
            return line_root(0.0, f0, 1.0, f(1.0));
        };
        let f_low = f(lowest);
        if f_low <= 0.0 {
            return line_root(lowest, f_low, lowest - 1.0, f(lowest - 1.0));
        }
        let f_high = f(highest);
        if f_high >= 0.0 {
            return line_root(highest, f_high, highest + 1.0, f(highest + 1.0));
        }
        let (mut w0, mut f0) = (lowest, f_low);
        for &w1 in &kinks[1..] {
            let f1 = f(w1);
            if f1 <= 0.0 {
                return line_root(w0, f0, w1, f1);
            }
            (w0, f0) = (w1, f1);
        }
        w0
    }

    /// Evaluates the state derivative at fractional step index `position`, with the input torque
    /// taken at time `t`, leaving the group speeds and arriving waves in `scratch`.
    fn derivative(&self, t: f64, position: f64, y: &[f64], dy: &mut [f64], scratch: &mut Scratch) {
        for (s, shaft) in self.shafts.iter().enumerate() {
            scratch.arriving[s] = shaft.arriving(position);
        }
        // Ground groups keep speed 0; inertial ones take theirs from the state; the massless
        // and held ones are solved from those (their neighbours' speeds enter only through
        // couplings whose torque does not depend on a massless neighbour's speed).
        for &(g, i) in &self.inertial {
            scratch.group_speed[g] = y[i];
        }
        for &g in &self.solved {
            scratch.group_speed[g] = self.solve_group_speed(g, t, y, scratch);
        }
        for &(g, i) in &self.inertial {
            dy[i] = self.net_torque(g, scratch.group_speed[g], t, y, scratch)
                / self.driveline.groups[g].inertia;
        }
        for twist in &self.twists {
            dy[twist.state] = twist.left_ratio * scratch.group_speed[twist.left_group]
                - twist.right_ratio * scratch.group_speed[twist.right_group];
        }
    }

    /// Runs the whole window.
    pub fn run(mut self, options: &SimOptions) -> Trace {
        let dl = self.driveline;
        let h = self.step;
        let (mut trace, n_out) = Trace::empty(dl, h, self.steps + 1, options.record_energy);
        let len = self.state_len;
        let mut y = self.initial.clone();
        let zeros = || vec![0.0; len];
        let (mut k1, mut k2, mut k3, mut k4, mut tmp) =
            (zeros(), zeros(), zeros(), zeros(), zeros());
        let (mut next, mut middle, mut k_mid) = (zeros(), zeros(), zeros());
        let mut scratch = Scratch {
            group_speed: vec![0.0; dl.groups.len()],
            arriving: vec![(0.0, 0.0); self.shafts.len()],
        };
        let mut lash_contact: Vec<bool> = dl
            .couplings
            .iter()
            .zip(&self.runs)
            .filter_map(|(c, run)| match (&c.kind, run) {
                (CouplingKind::Lash { gap, .. }, CouplingRun::Twist(i)) => {
                    Some(lash::in_contact(*gap, y[*i]))
                }
                _ => None,
            })
            .collect();

        for n in 0..=self.steps {
            let t = n as f64 * h;
            let position = n as f64;
            // The input is sampled just inside the step at both ends, so that a pulse edge on a
            // step boundary (the paper's pulse starts at 0 and lasts a whole number of steps) is
            // integrated exactly instead of shifting the pulse by h/6.
            let inside = 1e-9 * h;
            self.derivative(t + inside, position, &y, &mut k1, &mut scratch);
            self.record(&mut trace, t, &y, &k1, &scratch, &n_out, &mut lash_contact);
            // Waves leaving each shaft end at this instant.
            for (c, coupling) in dl.couplings.iter().enumerate() {
                if let CouplingRun::Shaft(s) = self.runs[c] {
                    let xi = self.shafts[s].impedance;
                    let (at_right, at_left) = scratch.arriving[s];
                    let w_left = self.node_speed(coupling.left, &scratch);
                    let w_right = self.node_speed(coupling.right, &scratch);
                    self.shafts[s].out_left.push(at_left + 2.0 * xi * w_left);
                    self.shafts[s].out_right.push(at_right - 2.0 * xi * w_right);
                }
            }
            if let Some(energy) = trace.energy.as_mut() {
                energy.push(self.stored_energy(&y, &scratch));
            }
            if n == self.steps {
                break;
            }
            let mut stages = Stages {
                k2: &mut k2,
                k3: &mut k3,
                k4: &mut k4,
                tmp: &mut tmp,
            };
            self.rk4(
                t,
                position,
                1.0,
                &y,
                &k1,
                &mut next,
                &mut stages,
                &mut scratch,
            );
            // A lash flank reached inside the step: integrate up to the contact instant and on
            // from there, so that the kink of the lash law falls on a sub-step boundary.
            if let Some((mut fraction, twist, flank)) = self.first_contact_change(&y, &next) {
                // Regula falsi on the twist at the end of a partial step: the contact instant
                // to well within rounding of the flank after a few tries.
                let (mut lo, mut g_lo) = (0.0, y[twist] - flank);
                let (mut hi, mut g_hi) = (1.0, next[twist] - flank);
                for attempt in 0..=EVENT_ITERATIONS {
                    self.rk4(
                        t,
                        position,
                        fraction,
                        &y,
                        &k1,
                        &mut middle,
                        &mut stages,
                        &mut scratch,
                    );
                    let g = middle[twist] - flank;
                    if g == 0.0 || attempt == EVENT_ITERATIONS {
                        break;
                    }
                    if g.signum() == g_lo.signum() {
                        (lo, g_lo) = (fraction, g);
                    } else {
                        (hi, g_hi) = (fraction, g);
                    }
                    fraction = lo - g_lo * (hi - lo) / (g_hi - g_lo);
                }
                let (t_mid, p_mid) = (t + fraction * h, position + fraction);
                self.derivative(t_mid + inside, p_mid, &middle, &mut k_mid, &mut scratch);
                self.rk4(
                    t_mid,
                    p_mid,
                    1.0 - fraction,
                    &middle,
                    &k_mid,
                    &mut next,
                    &mut stages,
                    &mut scratch,
                );
            }
            std::mem::swap(&mut y, &mut next);
        }
        fill_massless_accelerations(&mut trace, dl, &n_out);
        trace
    }

    /// One classical Runge-Kutta step of `fraction` x h from (t, position), given the
    /// derivative `k1` at its start.
    #[allow(clippy::too_many_arguments)]
    fn rk4(
        &self,
        t: f64,
        position: f64,
        fraction: f64,
        y: &[f64],
        k1: &[f64],
        out: &mut [f64],
        stages: &mut Stages<'_>,
        scratch: &mut Scratch,
    ) {
        let dt = fraction * self.step;
        let inside = 1e-9 * dt;
        let Stages { k2, k3, k4, tmp } = stages;
        for i in 0..y.len() {
            tmp[i] = y[i] + 0.5 * dt * k1[i];
        }
        self.derivative(t + 0.5 * dt, position + 0.5 * fraction, tmp, k2, scratch);
        for i in 0..y.len() {
            tmp[i] = y[i] + 0.5 * dt * k2[i];
        }
        self.derivative(t + 0.5 * dt, position + 0.5 * fraction, tmp, k3, scratch);
        for i in 0..y.len() {
            tmp[i] = y[i] + dt * k3[i];
        }
        self.derivative(t + dt - inside, position + fraction, tmp, k4, scratch);
        for i in 0..y.len() {
            out[i] = y[i] + dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }

    /// The earliest fraction of the step at which a lash twist crosses a flank (by linear
    /// interpolation of the twist), with the twist's state index and the flank, if any lash
    /// changes between gap and contact in the step.
    fn first_contact_change(&self, before: &[f64], after: &[f64]) -> Option<(f64, usize, f64)> {
        let mut earliest: Option<(f64, usize, f64)> = None;
        for (coupling, run) in self.driveline.couplings.iter().zip(&self.runs) {
            let (CouplingKind::Lash { gap, .. }, CouplingRun::Twist(i)) = (&coupling.kind, run)
            else {
                continue;
            };
            if *gap == 0.0 {
                continue;
            }
            let Some((fraction, flank)) = lash::flank_crossing(*gap, before[*i], after[*i]) else {
                continue;
            };
            if earliest.is_none_or(|(e, _, _)| fraction < e) {
                earliest = Some((fraction, *i, flank));
            }
        }
        earliest
    }

    #[allow(clippy::too_many_arguments)]
    fn record(
        &self,
        trace: &mut Trace,
        t: f64,
        y: &[f64],
        dy: &[f64],
        scratch: &Scratch,
        n_out: &[usize],
        lash_contact: &mut [bool],
    ) {
        let dl = self.driveline;
        trace.time.push(t);
        for (column, &node) in n_out.iter().enumerate() {
            let n = &dl.nodes[node];
            trace.speed[column].push(n.ratio * scratch.group_speed[n.group]);
            let accel = match self.group_state[n.group] {
                Some(i) => n.ratio * dy[i],
                None => f64::NAN, // filled by finite differences after the run
            };
            trace.accel[column].push(accel);
        }
        let mut column = 0;
        let mut lash_index = 0;
        for (c, coupling) in dl.couplings.iter().enumerate() {
            let w_left = self.node_speed(coupling.left, scratch);
            let w_right = self.node_speed(coupling.right, scratch);
            let (on_left, on_right) = self.coupling_torques(c, y, scratch, w_left, w_right);
            match (&coupling.kind, self.runs[c]) {
                (CouplingKind::Shaft(_), _) => {
                    trace.torque[column].push(-on_left);
                    trace.torque[column + 1].push(on_right);
                    column += 2;
                }
                (CouplingKind::Lash { gap, .. }, CouplingRun::Twist(i)) => {
                    trace.torque[column].push(on_right);
                    column += 1;
                    let contact = lash::in_contact(*gap, y[i]);
                    if contact && !lash_contact[lash_index] {
                        let record = &mut trace.lashes[lash_index];
                        record.impacts += 1;
                        record.first_impact.get_or_insert(t);
                    }
                    lash_contact[lash_index] = contact;
                    lash_index += 1;
                }
                _ => {
                    trace.torque[column].push(on_right);
                    column += 1;
                }
            }
        }
    }

    /// Kinetic energy of the inertial groups, elastic energy of springs and lashes, and the energy
    /// of the waves in transit in the shafts (power flux f^2 / (4 xi) integrated over one delay).
    fn stored_energy(&self, y: &[f64], scratch: &Scratch) -> f64 {
        let dl = self.driveline;
        let mut energy = 0.0;
        for (g, group) in dl.groups.iter().enumerate() {
            if group.kind == GroupKind::Inertial {
                energy += 0.5 * group.inertia * scratch.group_speed[g].powi(2);
            }
        }
        for (c, coupling) in dl.couplings.iter().enumerate() {
            match (&coupling.kind, self.runs[c]) {
                (CouplingKind::Spring { stiffness, .. }, CouplingRun::Twist(i)) => {
                    energy += 0.5 * stiffness * y[i] * y[i];
                }
                (CouplingKind::Lash { gap, stiffness, .. }, CouplingRun::Twist(i)) => {
                    energy += lash::energy(*gap, *stiffness, y[i]);
                }
                (_, CouplingRun::Shaft(s)) => {
                    let shaft = &self.shafts[s];
                    let now = shaft.out_left.len() - 1;
                    let flux = |a: f64, b: f64| (a * a + b * b) / (4.0 * shaft.impedance);
                    let at = |i: usize| flux(shaft.out_left[i], shaft.out_right[i]);
                    // Trapezoid over the last delay of both histories: whole samples, plus the
                    // piece back to the (interpolated) instant one delay ago.
                    let start = now as f64 - shaft.delay_steps;
                    let first_whole = start.ceil().max(0.0) as usize;
                    let mut sum = 0.0;
                    if start > 0.0 {
                        let (a, b) = shaft.arriving(now as f64);
                        let at_start = flux(a, b);
                        sum += 0.5 * (at_start + at(first_whole)) * (first_whole as f64 - start);
                    }
                    for i in first_whole..now {
                        sum += 0.5 * (at(i) + at(i + 1));
                    }
                    energy += sum * self.step;
                }
                _ => {}
            }
        }
        energy
    }
}

/// Massless and held nodes have no acceleration state: differentiate their speed (central
/// differences inside, one-sided at the ends).
pub(crate) fn fill_massless_accelerations(trace: &mut Trace, dl: &Driveline, n_out: &[usize]) {
    let h = trace.step;
    for (column, &node) in n_out.iter().enumerate() {
        if dl.groups[dl.nodes[node].group].kind == GroupKind::Inertial {
            continue;
        }
        let speed = &trace.speed[column];
        let len = speed.len();
        let accel = &mut trace.accel[column];
        for i in 0..len {
            accel[i] = if len < 2 {
                0.0
            } else if i == 0 {
                (speed[1] - speed[0]) / h
            } else if i == len - 1 {
                (speed[i] - speed[i - 1]) / h
            } else {
                (speed[i + 1] - speed[i - 1]) / (2.0 * h)
            };
        }
    }
}

/// Simulates the driveline with its own settings overridden by `options`, with the solver the
/// options or else the model's `[simulation] solver` name (the fast one by default).
pub fn simulate(driveline: &Driveline, options: &SimOptions) -> Result<Trace, ModelError> {
    match options.solver.unwrap_or(driveline.spec.simulation.solver) {
        Solver::Fast => super::fast::simulate(driveline, options),
        Solver::Reference => simulate_reference(driveline, options),
    }
}

/// Simulates with the reference solver (Runge-Kutta 4), whatever the model names.
pub fn simulate_reference(
    driveline: &Driveline,
    options: &SimOptions,
) -> Result<Trace, ModelError> {
    Ok(Simulator::new(driveline, options)?.run(options))
}
