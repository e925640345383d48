//! The fast time-domain solver, the default: trapezoidal companion models of the lumped parts
//! and Bergeron travelling-wave lines for the shafts, as electromagnetic transient programs do.
//!
//! Every shaft end acts on its node as its impedance plus the wave that left the other end one
//! delay earlier (read from history with the reference's 6-point interpolation), so within a
//! step the chain falls apart into blocks joined by springs and lashes. Between lash events a
//! block is linear and is stepped exactly (matrix exponential, computed once per lash mode, with
//! the arriving waves held quadratically over the step): no frequency warping and no amplitude
//! error of the lumped part. A step in which a lash changes mode is taken again as trapezoidal
//! sub-steps (companion models, nodal matrices inverted once per lash mode) that locate the
//! contact instant. A design on which the solver cannot proceed (a singular nodal matrix, lash
//! modes that do not settle) is run by the reference solver instead.
//!
//! - [`network`]: the chain compiled into flat arrays, and the trapezoidal block matrices.
//! - [`exponential`]: the exact step of a block in one lash mode.
//! - [`stepper`]: the time loop.
//! - [`lanes`]: several designs of one chain stepped together (the GA's batches).
//! - [`sinks`]: what is kept of each step: the whole trace, or only the objectives asked for.

mod exponential;
mod lanes;
mod network;
mod sinks;
mod stepper;

use super::chain::{Driveline, GroupKind, MIN_STEPS_PER_DELAY};
use super::error::ModelError;
use super::objectives::{self, Term};
use super::simulate::{
    round_down_r10, simulate_reference, window_and_step, SimOptions, Trace, ACCURATE_FREQUENCY_HZ,
    INTERPOLATION_LOSS_BUDGET,
};
use sinks::{ObjectiveSink, Sink, TraceSink};
use stepper::{Fault, Stepper};

/// Largest omega h at [`ACCURATE_FREQUENCY_HZ`] and at the fastest lumped oscillation: the
/// quadratic hold of the arriving waves and the sampling of the trace (a peak read between two
/// samples of a 1 kHz swing is low by at most (omega h)^2 / 8 = 0.5 %) stay small.
pub const MAX_OMEGA_H: f64 = 0.2;

/// Largest relaxation rate x step. The exact steps would allow any, but a small inertia on a
/// shaft answers a wave front over one relaxation time, and its sampled acceleration peak is only
/// as good as the steps in that time (a 0.002 kg m^2 yoke on the paper's rear shaft, rate
/// 1.5e4 1/s: peak 2 % low at 25 us in both solvers, within 0.1 % at 12.5 us).
pub const MAX_RATE_H: f64 = 0.25;

/// The step the fast solver asks for: the largest value of the R10 series that keeps every delay
/// at least [`MIN_STEPS_PER_DELAY`] steps long, the wave-interpolation loss at 1 kHz within
/// [`INTERPOLATION_LOSS_BUDGET`] over the window, omega h within [`MAX_OMEGA_H`] at 1 kHz and at
/// the fastest lumped oscillation, and the fastest relaxation within [`MAX_RATE_H`]; with an
/// `output_interval`, of the R10 values down to a third of that the largest that puts the rows
/// of the written trace on whole steps. (The corners of the input torque need no such care: a
/// step holding one is taken in sub-steps that end on it.)
pub fn auto_step(driveline: &Driveline, window: f64) -> f64 {
    let limit = step_limit(driveline, window);
    let Some(interval) = driveline.spec.simulation.output_interval else {
        return round_down_r10(limit);
    };
    let whole = |x: f64| (x - x.round()).abs() < 1e-6 * x.abs().max(1.0);
    let mut candidate = round_down_r10(limit);
    while candidate > limit / 3.0 {
        if whole(interval / candidate) {
            return candidate;
        }
        candidate = round_down_r10(candidate * (1.0 - 1e-3));
    }
    round_down_r10(limit)
}

/// The largest step the accuracy rules of [`auto_step`] allow.
fn step_limit(driveline: &Driveline, window: f64) -> f64 {
    let omega = 2.0 * std::f64::consts::PI * ACCURATE_FREQUENCY_HZ;
    let mut limit = (window / 100.0).min(MAX_OMEGA_H / omega);
    if let Some(delay) = driveline.shortest_delay() {
        limit = limit.min(delay / MIN_STEPS_PER_DELAY);
        let passes = (window / delay).max(1.0);
        let theta = (INTERPOLATION_LOSS_BUDGET / (4.9e-3 * passes)).powf(1.0 / 6.0);
        limit = limit.min(theta / omega);
    }
    for (g, group) in driveline.groups.iter().enumerate() {
        let (stiffness, damping) = driveline.group_stiffness_and_damping(g);
        if group.kind == GroupKind::Inertial {
            limit = limit.min(MAX_OMEGA_H / (stiffness / group.inertia).sqrt().max(1e-300));
            limit = limit.min(MAX_RATE_H / (damping / group.inertia).max(1e-300));
        }
    }
    limit
}

/// Simulates with the fast solver, recording the whole trace.
pub fn simulate(driveline: &Driveline, options: &SimOptions) -> Result<Trace, ModelError> {
    let (window, step) = window_and_step(driveline, options, auto_step)?;
    let steps = (window / step).round() as usize;
    let mut sink = TraceSink::new(driveline, step, steps, options.record_energy);
    match run(&mut Stepper::new(driveline, step), steps, &mut sink) {
        Ok(()) => Ok(sink.finish(driveline)),
        Err(_) => simulate_reference(driveline, options),
    }
}

/// The weighted sum of the objectives `terms` (resolved with [`objectives::plan`]) of the
/// simulated driveline at its own settings, computed while stepping: bit-identical to the same
/// objectives computed from the trace of [`simulate`].
pub fn evaluate(driveline: &Driveline, terms: &[Term]) -> Result<f64, ModelError> {
    let values = evaluate_each(driveline, terms)?;
    let mut values = values.into_iter();
    Ok(objectives::sum_terms(terms, |_| {
        values.next().unwrap_or(f64::NAN)
    }))
}

/// Each of the objectives `terms` (unweighted, in their order) of the simulated driveline from
/// one simulation, as [`evaluate`] computes their sum: for a problem of several objectives.
pub fn evaluate_each(driveline: &Driveline, terms: &[Term]) -> Result<Vec<f64>, ModelError> {
    let options = SimOptions::default();
    let (step, steps) = step_and_steps(driveline, &options)?;
    // A lane of one: the lanes' loop reads only z and the lane's own copies of its laws (the
    // loop below serves the objectives that need whole states, and designs that leave a lane).
    if let Some(([Some(values)], _)) = lanes::evaluate::<1>([driveline], step, steps, terms) {
        return Ok(values);
    }
    let drop = driveline.spec.objectives.first_peak_drop;
    let mut stepper = Stepper::new(driveline, step);
    let mut sink = ObjectiveSink::new(&stepper, terms, drop);
    match run(&mut stepper, steps, &mut sink) {
        Ok(()) => Ok(sink.finish_each(terms)),
        Err(_) => {
            let trace = simulate_reference(driveline, &options)?;
            Ok(terms
                .iter()
                .map(|t| objectives::term_of_trace(&trace, t, drop))
                .collect())
        }
    }
}

/// The fast solver's step for `driveline` under `options`, and the whole steps of its window.
fn step_and_steps(driveline: &Driveline, options: &SimOptions) -> Result<(f64, usize), ModelError> {
    let (window, step) = window_and_step(driveline, options, auto_step)?;
    Ok((step, (window / step).round() as usize))
}

/// How many whole steps [`evaluate_each`] takes for `driveline`'s objectives `terms`, and how
/// many the window has: fewer when every objective is a first peak of a speed that the rest of
/// the window cannot change (see [`lanes`]). None when the design is not stepped in a lane (its
/// objectives need whole states, or it had to leave): it then takes the whole window.
pub fn steps_taken(
    driveline: &Driveline,
    terms: &[Term],
) -> Result<Option<(usize, usize)>, ModelError> {
    let (step, steps) = step_and_steps(driveline, &SimOptions::default())?;
    Ok(
        match lanes::evaluate::<1>([driveline], step, steps, terms) {
            Some(([Some(_)], taken)) => Some((taken, steps)),
            _ => None,
        },
    )
}

/// Designs stepped together by [`evaluate_each_many`].
pub const LANES: usize = 4;

/// Each design's objectives `terms`, bit for bit as [`evaluate_each`] gives them one by one,
/// designs of one chain with the same step stepped together [`LANES`] at a time (see
/// [`lanes`]): for the GA, which evaluates many designs of one chain.
pub fn evaluate_each_many(
    drivelines: &[&Driveline],
    terms: &[Term],
) -> Vec<Result<Vec<f64>, ModelError>> {
    let options = SimOptions::default();
    let mut results: Vec<Option<Result<Vec<f64>, ModelError>>> =
        drivelines.iter().map(|_| None).collect();
    // Designs that can be stepped together have one step and one structure: (the step, the
    // steps, the chain's size, the design) of every design with a valid window, those of one
    // key together.
    let mut runnable = Vec::new();
    for (i, driveline) in drivelines.iter().enumerate() {
        match step_and_steps(driveline, &options) {
            Ok((step, steps)) => {
                let size = [driveline.groups.len(), driveline.couplings.len()];
                runnable.push((step, steps, size, i));
            }
            Err(e) => results[i] = Some(Err(e)),
        }
    }
    let key = |r: &(f64, usize, [usize; 2], usize)| (r.0, r.1, r.2);
    runnable.sort_by(|a, b| key(a).partial_cmp(&key(b)).expect("steps are finite"));
    for group in runnable.chunk_by(|a, b| key(a) == key(b)) {
        let (step, steps) = (group[0].0, group[0].1);
        let designs: Vec<usize> = group.iter().map(|r| r.3).collect();
        for chunk in designs.chunks(LANES) {
            let lanes = match chunk.len() {
                4 => in_lanes::<4>(chunk, drivelines, step, steps, terms),
                2 | 3 => in_lanes::<2>(chunk, drivelines, step, steps, terms),
                _ => Vec::new(),
            };
            for (&i, values) in chunk.iter().zip(lanes) {
                results[i] = values.map(Ok);
            }
        }
    }
    results
        .into_iter()
        .zip(drivelines)
        .map(|(result, driveline)| result.unwrap_or_else(|| evaluate_each(driveline, terms)))
        .collect()
}

/// The objectives of the first L designs `chunk` of `drivelines` stepped together, None for
/// those that must run alone.
fn in_lanes<const L: usize>(
    chunk: &[usize],
    drivelines: &[&Driveline],
    step: f64,
    steps: usize,
    terms: &[Term],
) -> Vec<Option<Vec<f64>>> {
    let designs = std::array::from_fn(|k| drivelines[chunk[k]]);
    lanes::evaluate::<L>(designs, step, steps, terms)
        .map_or_else(|| vec![None; L], |(values, _)| Vec::from(values))
}

/// Runs the window, handing every whole step to `sink`.
fn run(stepper: &mut Stepper<'_>, steps: usize, sink: &mut impl Sink) -> Result<(), Fault> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, just checked.
        return unsafe { run_avx2(stepper, steps, sink) };
    }
    run_here(stepper, steps, sink)
}

/// [`run`] in 256-bit registers where the compiler finds them: a row's sums of the exact step's
/// product side by side. AVX2 without FMA, as [`lanes`], so the bits are those of SSE2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2(stepper: &mut Stepper<'_>, steps: usize, sink: &mut impl Sink) -> Result<(), Fault> {
    run_here(stepper, steps, sink)
}

#[inline(always)]
fn run_here(stepper: &mut Stepper<'_>, steps: usize, sink: &mut impl Sink) -> Result<(), Fault> {
    let mut state = Box::new(stepper.initial());
    let mut work = [state.clone(), state.clone()];
    stepper.load(&state);
    stepper.emit(0);
    sink.record(0, stepper, &mut state, true);
    // Whether `state` holds the current whole step (else only the stepper does).
    let mut state_is_current = true;
    for n in 1..=steps {
        if stepper.exact_step()? {
            state_is_current = false;
        } else {
            if !state_is_current {
                stepper.store(&mut state);
            }
            stepper.loads(&mut state);
            stepper.substeps(&mut state, &mut work)?;
            stepper.load(&state);
            state_is_current = true;
        }
        stepper.emit(n);
        sink.record(n, stepper, &mut state, state_is_current);
    }
    Ok(())
}
