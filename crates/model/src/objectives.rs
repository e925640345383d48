//! Named scalar objectives computed from a trace, so that a problem definition can pick one by
//! name or weight several:
//!
//! - `<node>_speed_first_peak`, `<node>_accel_first_peak`: the first peak of |x| (the paper's
//!   objective is `gearbox_out_speed_first_peak`). The first peak ends when |x| has fallen by the
//!   fraction `[objectives] first_peak_drop` (default 0.5) below its running maximum, so that the
//!   dip of a lash impact and the clonk ripple ride on the first shuffle swing instead of ending it;
//! - `<node>_speed_peak`, `<node>_accel_peak`: the largest |x| over the window;
//! - `<node>_speed_rms`, `<node>_accel_rms`: root mean square over the window;
//! - `<lash>_torque_peak`: the largest |torque| of each lash; `<lash>_impacts`: its gap closings.
//!
//! The same statistics are also kept a sample at a time ([`Running`]), so that a solver can
//! compute the objectives a problem asks for while stepping ([`plan`]) without recording a trace;
//! [`compute`] runs the same arithmetic over a trace, so both give bit-identical values.

use std::collections::BTreeMap;

use super::chain::{CouplingKind, Driveline};
use super::error::ModelError;
use super::simulate::Trace;

/// Objective values by name.
pub type Objectives = BTreeMap<String, f64>;

/// Below this fraction of the overall peak, a swing is numerical or physical noise before the
/// response arrives (a wave front, a rounding ripple), not the first peak.
pub const FIRST_PEAK_FLOOR: f64 = 0.1;

/// First peak of |x|: the running maximum, once it exceeds [`FIRST_PEAK_FLOOR`] of the overall
/// peak, up to the first fall of `drop` (a fraction) below it. When |x| never falls that far,
/// the largest value over the window.
pub fn first_peak(signal: &[f64], drop: f64) -> f64 {
    fed(signal, drop).first_peak()
}

pub fn peak(signal: &[f64]) -> f64 {
    fed(signal, 0.5).peak()
}

pub fn rms(signal: &[f64]) -> f64 {
    fed(signal, 0.5).rms()
}

fn fed(signal: &[f64], drop: f64) -> Running {
    let mut running = Running::new(drop);
    signal.iter().for_each(|&x| running.push(x));
    running
}

/// The statistics of a signal fed one sample at a time: a [`RunningLanes`] of one lane, so that
/// a signal alone and the lanes of designs stepped together follow one rule.
#[derive(Debug, Clone)]
pub struct Running(RunningLanes<1>);

impl Running {
    pub fn new(drop: f64) -> Self {
        Running(RunningLanes::new(drop))
    }

    #[inline]
    pub fn push(&mut self, x: f64) {
        self.0.push([x]);
    }

    pub fn peak(&self) -> f64 {
        self.0.peak[0]
    }

    pub fn first_peak(&self) -> f64 {
        let statistics = &self.0;
        if statistics.peak[0].is_nan() {
            return f64::NAN;
        }
        let floor = FIRST_PEAK_FLOOR * statistics.peak[0];
        statistics.falls[0]
            .iter()
            .copied()
            .find(|&r| r > floor)
            .unwrap_or(statistics.running[0])
    }

    pub fn rms(&self) -> f64 {
        if self.0.count == 0 {
            return 0.0;
        }
        (self.0.sum_of_squares[0] / self.0.count as f64).sqrt()
    }

    pub fn value(&self, statistic: Statistic) -> f64 {
        match statistic {
            Statistic::FirstPeak => self.first_peak(),
            Statistic::Peak => self.peak(),
            Statistic::Rms => self.rms(),
        }
    }
}

/// [`Running`] statistics of L signals fed together, one sample of each at a time: the
/// lanes of designs stepped together ([`crate::fast`]), lane l as a [`Running`] fed lane l's
/// samples alone would be; the common sample (no fall below the threshold) is taken without a
/// branch per lane.
#[derive(Debug, Clone)]
pub struct RunningLanes<const L: usize> {
    drop: f64,
    /// Largest |x| so far (NaN right after a NaN sample, as a fold with `max` gives).
    peak: [f64; L],
    /// Largest |x| so far, ignoring NaN: the running maximum of the first-peak rule.
    running: [f64; L],
    /// (1 - drop) x running, kept with the running maximum so that a sample costs a comparison
    /// or two; minus infinity once a fall below it is recorded, until the next maximum, so that
    /// one comparison also says whether the fall is a new one.
    fall_below: [f64; L],
    /// The running maximum at each first fall of `drop` below it, in time order (non-decreasing):
    /// the first peak is the first of these above the floor, which is known only at the end.
    falls: [Vec<f64>; L],
    sum_of_squares: [f64; L],
    count: usize,
}

impl<const L: usize> RunningLanes<L> {
    pub fn new(drop: f64) -> Self {
        RunningLanes {
            drop,
            peak: [0.0; L],
            running: [0.0; L],
            fall_below: [0.0; L],
            falls: std::array::from_fn(|_| Vec::new()),
            sum_of_squares: [0.0; L],
            count: 0,
        }
    }

    /// Feeds sample `x[l]` to lane l, as [`Running::push`] does.
    #[inline(always)]
    pub fn push(&mut self, x: [f64; L]) {
        // Each field computed whole from the old ones, with selects rather than branches: the
        // compiler then keeps the lanes side by side in vector registers.
        let magnitude = x.map(f64::abs);
        let (peak, running, fall_below) = (self.peak, self.running, self.fall_below);
        let higher: [bool; L] = std::array::from_fn(|l| magnitude[l] > running[l]);
        let falling: [bool; L] =
            std::array::from_fn(|l| !higher[l] & (magnitude[l] < fall_below[l]));
        self.peak = std::array::from_fn(|l| {
            // `max` of the peak and a magnitude that is not NaN.
            let larger = if peak[l] > magnitude[l] {
                peak[l]
            } else {
                magnitude[l]
            };
            if x[l].is_nan() {
                f64::NAN
            } else {
                larger
            }
        });
        self.running = std::array::from_fn(|l| if higher[l] { magnitude[l] } else { running[l] });
        // In every lane, not only where a new maximum needs it: inside the select the product
        // was taken by a branch per lane.
        let threshold = magnitude.map(|m| (1.0 - self.drop) * m);
        self.fall_below = std::array::from_fn(|l| {
            if higher[l] {
                threshold[l]
            } else {
                fall_below[l]
            }
        });
        let sums = self.sum_of_squares;
        self.sum_of_squares = std::array::from_fn(|l| sums[l] + x[l] * x[l]);
        self.count += 1;
        if falling.contains(&true) {
            for l in (0..L).filter(|&l| falling[l]) {
                self.falls[l].push(self.running[l]);
                self.fall_below[l] = f64::NEG_INFINITY;
            }
        }
    }

    /// Whether lane l's first peak is already what the whole window will give, provided |x|
    /// stays at most `bound` from now on: a fall has been recorded that stays above the floor
    /// however high the overall peak gets within the bound (the falls before it are below the
    /// floor already, and the floor only rises). The same floor product as
    /// [`Running::first_peak`]'s, so the answer holds to the bit.
    pub fn first_peak_is_final(&self, l: usize, bound: f64) -> bool {
        let peak = self.peak[l];
        // A bound that is not a number (a NaN energy) bounds nothing.
        if peak.is_nan() || bound.is_nan() {
            return false;
        }
        let floor_now = FIRST_PEAK_FLOOR * peak;
        let highest = if bound > peak { bound } else { peak };
        (self.falls[l].iter())
            .find(|&&r| r > floor_now)
            .is_some_and(|&r| r > FIRST_PEAK_FLOOR * highest)
    }

    /// Lane l's statistics.
    pub fn lane(&self, l: usize) -> Running {
        Running(RunningLanes {
            drop: self.drop,
            peak: [self.peak[l]],
            running: [self.running[l]],
            fall_below: [self.fall_below[l]],
            falls: [self.falls[l].clone()],
            sum_of_squares: [self.sum_of_squares[l]],
            count: self.count,
        })
    }
}

/// What an objective is computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Speed or acceleration of the output node in this column of the trace.
    Speed(usize),
    Accel(usize),
    /// Torque or impact count of the lash with this index in the trace's lash records.
    LashTorque(usize),
    LashImpacts(usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    FirstPeak,
    Peak,
    Rms,
}

/// One weighted objective of a problem, resolved to its signal.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub signal: Signal,
    pub statistic: Statistic,
    pub weight: f64,
}

/// Every objective's name with what it is computed from, in the order of [`compute`].
fn catalogue(node_names: &[String], lash_names: &[String]) -> Vec<(String, Signal, Statistic)> {
    let mut out = Vec::new();
    for (i, node) in node_names.iter().enumerate() {
        for (quantity, signal) in [("speed", Signal::Speed(i)), ("accel", Signal::Accel(i))] {
            for (suffix, statistic) in [
                ("first_peak", Statistic::FirstPeak),
                ("peak", Statistic::Peak),
                ("rms", Statistic::Rms),
            ] {
                out.push((format!("{node}_{quantity}_{suffix}"), signal, statistic));
            }
        }
    }
    for (l, lash) in lash_names.iter().enumerate() {
        out.push((
            format!("{lash}_torque_peak"),
            Signal::LashTorque(l),
            Statistic::Peak,
        ));
        // A count, not a statistic of samples: the statistic is not read for impacts.
        out.push((
            format!("{lash}_impacts"),
            Signal::LashImpacts(l),
            Statistic::Peak,
        ));
    }
    out
}

/// Resolves weighted objective names against a chain's output nodes and lashes (the columns of
/// its trace); an unknown name is reported as [`weighted_sum`] reports it.
pub fn plan(
    node_names: &[String],
    lash_names: &[String],
    weights: &[(String, f64)],
) -> Result<Vec<Term>, ModelError> {
    let catalogue = catalogue(node_names, lash_names);
    weights
        .iter()
        .map(|(name, weight)| {
            // The last entry of a name wins, as in the map that `compute` fills.
            match catalogue.iter().rev().find(|(n, _, _)| n == name) {
                Some(&(_, signal, statistic)) => Ok(Term {
                    signal,
                    statistic,
                    weight: *weight,
                }),
                None => {
                    let names: std::collections::BTreeSet<&String> =
                        catalogue.iter().map(|(n, _, _)| n).collect();
                    Err(ModelError::UnknownObjective {
                        name: name.clone(),
                        available: names.into_iter().cloned().collect(),
                    })
                }
            }
        })
        .collect()
}

/// [`plan`] for the trace columns of a driveline.
pub fn plan_for(driveline: &Driveline, weights: &[(String, f64)]) -> Result<Vec<Term>, ModelError> {
    let nodes: Vec<String> = driveline
        .output_nodes()
        .iter()
        .map(|&n| driveline.nodes[n].name.clone())
        .collect();
    let lashes: Vec<String> = driveline
        .couplings
        .iter()
        .filter(|c| matches!(c.kind, CouplingKind::Lash { .. }))
        .map(|c| c.name.clone())
        .collect();
    plan(&nodes, &lashes, weights)
}

/// The weighted sum of planned terms, given each term's value (in the order of [`weighted_sum`]).
pub fn sum_terms(terms: &[Term], mut value: impl FnMut(&Term) -> f64) -> f64 {
    terms
        .iter()
        .fold(0.0, |sum, term| sum + term.weight * value(term))
}

/// The weighted sum of planned terms computed from a trace (as [`compute`] would give them).
pub fn of_trace(trace: &Trace, terms: &[Term], first_peak_drop: f64) -> f64 {
    sum_terms(terms, |term| term_of_trace(trace, term, first_peak_drop))
}

/// One planned term's value (unweighted) computed from a trace.
pub fn term_of_trace(trace: &Trace, term: &Term, first_peak_drop: f64) -> f64 {
    let column = |signal: &[f64]| fed(signal, first_peak_drop).value(term.statistic);
    match term.signal {
        Signal::Speed(i) => column(&trace.speed[i]),
        Signal::Accel(i) => column(&trace.accel[i]),
        Signal::LashTorque(l) => column(&trace.torque[trace.lashes[l].torque_column]),
        Signal::LashImpacts(l) => f64::from(trace.lashes[l].impacts),
    }
}

/// Every objective of the trace by name.
pub fn compute(trace: &Trace, first_peak_drop: f64) -> Objectives {
    let mut out = Objectives::new();
    for (i, node) in trace.node_names.iter().enumerate() {
        for (quantity, signal) in [("speed", &trace.speed[i]), ("accel", &trace.accel[i])] {
            let running = fed(signal, first_peak_drop);
            out.insert(
                format!("{node}_{quantity}_first_peak"),
                running.first_peak(),
            );
            out.insert(format!("{node}_{quantity}_peak"), running.peak());
            out.insert(format!("{node}_{quantity}_rms"), running.rms());
        }
    }
    for lash in &trace.lashes {
        out.insert(
            format!("{}_torque_peak", lash.name),
            peak(&trace.torque[lash.torque_column]),
        );
        out.insert(format!("{}_impacts", lash.name), f64::from(lash.impacts));
    }
    out
}

/// A weighted sum of named objectives; an unknown name is reported with the names available.
pub fn weighted_sum(objectives: &Objectives, weights: &[(String, f64)]) -> Result<f64, ModelError> {
    weights
        .iter()
        .try_fold(0.0, |sum, (name, weight)| match objectives.get(name) {
            Some(value) => Ok(sum + weight * value),
            None => Err(ModelError::UnknownObjective {
                name: name.clone(),
                available: objectives.keys().cloned().collect(),
            }),
        })
}

#[cfg(test)]
mod tests {
    use super::{Running, RunningLanes};

    /// Four lanes of swings that rise, fall past the threshold, rise again and hold a NaN, each
    /// against a [`Running`] fed the same samples alone: every field the same, so that no lane's
    /// samples reach another's statistics.
    #[test]
    fn lanes_keep_each_signals_statistics_bit_for_bit() {
        let sample = |l: usize, n: usize| {
            let t = n as f64 * 1e-3;
            let x = (t * (3.0 + l as f64)).sin() * (1.0 + t * l as f64) - 0.3 * (t * 40.0).cos();
            if l == 2 && n == 700 {
                f64::NAN
            } else {
                x
            }
        };
        let mut lanes = RunningLanes::<4>::new(0.5);
        let mut alone: Vec<Running> = (0..4).map(|_| Running::new(0.5)).collect();
        for n in 0..5000 {
            lanes.push(std::array::from_fn(|l| sample(l, n)));
            for (l, running) in alone.iter_mut().enumerate() {
                running.push(sample(l, n));
            }
        }
        for (l, running) in alone.iter().enumerate() {
            assert!(!running.0.falls[0].is_empty(), "lane {l} never falls");
            assert_eq!(
                format!("{:?}", lanes.lane(l)),
                format!("{running:?}"),
                "lane {l}"
            );
        }
    }

    /// A first peak said to be final under a bound is what any continuation within the bound
    /// gives, and one that a continuation within the bound changes is not said to be final.
    #[test]
    fn a_first_peak_final_under_a_bound_stays_under_any_continuation_within_it() {
        // A swing to 1, a fall to 0.2 (past the drop of 0.5): the first peak so far is 1.
        let mut lanes = RunningLanes::<1>::new(0.5);
        for x in [0.0, 0.5, 1.0, 0.6, 0.2] {
            lanes.push([x]);
        }
        let continued = |tail: &[f64]| {
            let mut running = lanes.lane(0);
            tail.iter().for_each(|&x| running.push(x));
            running.first_peak()
        };
        // Final while the rest stays below 10 (the floor is a tenth of the overall peak).
        assert!(lanes.first_peak_is_final(0, 9.99));
        for high in [0.0, 3.0, 9.99] {
            assert_eq!(continued(&[high, 0.1]), 1.0, "a later swing to {high}");
        }
        // Not under a bound of 10.5: a swing to 10.5 lifts the floor past 1 and the first peak
        // becomes that swing's.
        assert!(!lanes.first_peak_is_final(0, 10.5));
        assert!(!lanes.first_peak_is_final(0, f64::NAN));
        assert_eq!(continued(&[10.5, 0.1]), 10.5);
        // Nothing is final before a fall, nor after a NaN.
        let mut rising = RunningLanes::<1>::new(0.5);
        [0.1, 0.5, 0.9].iter().for_each(|&x| rising.push([x]));
        assert!(!rising.first_peak_is_final(0, 0.0));
        lanes.push([f64::NAN]);
        assert!(!lanes.first_peak_is_final(0, 0.0));
    }
}
