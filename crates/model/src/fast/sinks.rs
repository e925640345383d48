//! What the fast solver keeps of each whole step: the whole trace (for `driveline simulate`, the
//! tests and plots), or only the running statistics of the signals a problem's objectives need
//! (for the GA: no per-step allocation, a few numbers per step).

use super::super::chain::{CouplingKind, Driveline};
use super::super::lash;
use super::super::objectives::{Running, Signal, Term};
use super::super::simulate::{fill_massless_accelerations, Trace};
use super::stepper::{State, StateView, Stepper, View};

pub(super) trait Sink {
    /// Records whole step `n`, the stepper's current one. `state` holds that step when
    /// `state_is_current` (it was taken in sub-steps, whose torques are the companion models');
    /// otherwise it is scratch space to write the step into when the sink needs a whole
    /// [`State`].
    fn record(
        &mut self,
        n: usize,
        stepper: &Stepper<'_>,
        state: &mut State,
        state_is_current: bool,
    );
}

/// An output node: its unknown, speed ratio, and its group's inertia (0: no acceleration state,
/// differentiated from the speed instead, as the reference does).
#[derive(Clone, Copy)]
struct Column {
    slot: usize,
    ratio: f64,
    inertia: f64,
}

fn columns(driveline: &Driveline, stepper_slots: &[usize], inertia: &[f64]) -> Vec<Column> {
    driveline
        .output_nodes()
        .iter()
        .map(|&n| {
            let node = &driveline.nodes[n];
            let slot = stepper_slots[node.group];
            Column {
                slot,
                ratio: node.ratio,
                inertia: inertia.get(slot).copied().unwrap_or(0.0),
            }
        })
        .collect()
}

/// Acceleration of an inertial output node at whole step `n` from the net torques `load` of
/// [`Stepper::loads`], with the input taken just after the instant (as the reference's first
/// Runge-Kutta stage).
#[inline]
fn accel(column: Column, n: usize, stepper: &Stepper<'_>, load: &[f64]) -> f64 {
    let mut torque = load[column.slot];
    let (slot, ratio) = stepper.net.input;
    if slot == column.slot {
        let t = n as f64 * stepper.step;
        torque += ratio
            * stepper
                .driveline
                .spec
                .input
                .torque_at(t + 1e-9 * stepper.step);
    }
    column.ratio * torque / column.inertia
}

/// The twist index of each lash, in the order of the trace's lash records.
fn lash_twists(driveline: &Driveline, stepper: &Stepper<'_>) -> Vec<usize> {
    driveline
        .couplings
        .iter()
        .enumerate()
        .filter(|(_, c)| matches!(c.kind, CouplingKind::Lash { .. }))
        .map(|(i, _)| stepper.net.coupling_slot[i])
        .collect()
}

/// Records every step into a [`Trace`] laid out as the reference solver's.
pub(super) struct TraceSink {
    trace: Trace,
    columns: Option<Vec<Column>>,
    lashes: Vec<usize>,
    contact: Vec<bool>,
}

impl TraceSink {
    pub fn new(driveline: &Driveline, step: f64, steps: usize, record_energy: bool) -> Self {
        let (trace, _) = Trace::empty(driveline, step, steps + 1, record_energy);
        TraceSink {
            trace,
            columns: None,
            lashes: Vec::new(),
            contact: Vec::new(),
        }
    }

    pub fn finish(mut self, driveline: &Driveline) -> Trace {
        fill_massless_accelerations(&mut self.trace, driveline, &driveline.output_nodes());
        self.trace
    }
}

impl Sink for TraceSink {
    fn record(
        &mut self,
        n: usize,
        stepper: &Stepper<'_>,
        state: &mut State,
        state_is_current: bool,
    ) {
        if !state_is_current {
            stepper.store(state);
        }
        stepper.loads(state);
        let state = &*state;
        let dl = stepper.driveline;
        let net = &stepper.net;
        let columns = self
            .columns
            .get_or_insert_with(|| columns(dl, &net.slot_of_group, &net.inertia));
        if n == 0 {
            self.lashes = lash_twists(dl, stepper);
            self.contact = self
                .lashes
                .iter()
                .map(|&t| lash::in_contact(net.twists[t].gap, state.twist[t]))
                .collect();
        }
        let trace = &mut self.trace;
        let t = n as f64 * stepper.step;
        trace.time.push(t);
        for (i, &column) in columns.iter().enumerate() {
            trace.speed[i].push(column.ratio * state.speed[column.slot]);
            trace.accel[i].push(if column.inertia > 0.0 {
                accel(column, n, stepper, &state.load)
            } else {
                f64::NAN // filled by finite differences after the run
            });
        }
        let mut torque = 0;
        for (c, coupling) in dl.couplings.iter().enumerate() {
            let slot = net.coupling_slot[c];
            if let CouplingKind::Shaft(_) = coupling.kind {
                let (into, out) = stepper.line_torques(slot, state);
                trace.torque[torque].push(into);
                trace.torque[torque + 1].push(out);
                torque += 2;
            } else {
                trace.torque[torque].push(state.torque[slot]);
                torque += 1;
            }
        }
        for (l, &twist) in self.lashes.iter().enumerate() {
            let contact = lash::in_contact(net.twists[twist].gap, state.twist[twist]);
            if contact && !self.contact[l] {
                let record = &mut trace.lashes[l];
                record.impacts += 1;
                record.first_impact.get_or_insert(t);
            }
            self.contact[l] = contact;
        }
        if let Some(energy) = trace.energy.as_mut() {
            energy.push(stepper.stored_energy(n, state));
        }
    }
}

/// The statistics one objective term needs, kept while stepping.
enum Tracker {
    Speed(Column, Running),
    /// An inertial node's acceleration from its torque balance.
    Accel(Column, Running),
    /// A massless or held node's acceleration by differences of its speed (central inside,
    /// one-sided at the ends, as the trace's): the last two speeds seen.
    Differenced {
        column: Column,
        running: Running,
        last: [f64; 2],
        seen: usize,
    },
    Torque(usize, Running),
    Impacts {
        twist: usize,
        contact: bool,
        count: u32,
    },
}

/// Keeps only what the objective terms need.
pub(super) struct ObjectiveSink {
    trackers: Vec<Tracker>,
    step: f64,
    /// Whether a term needs the net torques, which only a whole [`State`] carries.
    loads: bool,
}

impl ObjectiveSink {
    pub fn new(stepper: &Stepper<'_>, terms: &[Term], drop: f64) -> Self {
        let net = &stepper.net;
        let columns = columns(stepper.driveline, &net.slot_of_group, &net.inertia);
        let lashes = lash_twists(stepper.driveline, stepper);
        let trackers: Vec<Tracker> = terms
            .iter()
            .map(|term| match term.signal {
                Signal::Speed(i) => Tracker::Speed(columns[i], Running::new(drop)),
                Signal::Accel(i) if columns[i].inertia > 0.0 => {
                    Tracker::Accel(columns[i], Running::new(drop))
                }
                Signal::Accel(i) => Tracker::Differenced {
                    column: columns[i],
                    running: Running::new(drop),
                    last: [0.0; 2],
                    seen: 0,
                },
                Signal::LashTorque(l) => Tracker::Torque(lashes[l], Running::new(drop)),
                Signal::LashImpacts(l) => {
                    let twist = &net.twists[lashes[l]];
                    Tracker::Impacts {
                        twist: lashes[l],
                        contact: lash::in_contact(twist.gap, twist.initial),
                        count: 0,
                    }
                }
            })
            .collect();
        ObjectiveSink {
            loads: trackers.iter().any(|t| matches!(t, Tracker::Accel(..))),
            trackers,
            step: stepper.step,
        }
    }

    /// Whether a term needs the net torques of every step ([`Stepper::loads`]), which only a
    /// whole [`State`] gives.
    pub fn needs_loads(&self) -> bool {
        self.loads
    }

    /// When every term is a statistic of a speed (as the paper's objective), each term's
    /// (unknown slot, node ratio): the lanes of designs stepped together then track those
    /// speeds for all lanes at once and hand the statistics back
    /// ([`ObjectiveSink::set_speed_statistics`]).
    pub fn speed_columns(&self) -> Option<Vec<(usize, f64)>> {
        (self.trackers.iter())
            .map(|tracker| match tracker {
                Tracker::Speed(column, _) => Some((column.slot, column.ratio)),
                _ => None,
            })
            .collect()
    }

    /// Puts `statistics` (one per term, in order) into a sink of
    /// [`ObjectiveSink::speed_columns`] whose speeds were tracked elsewhere (by lanes of designs
    /// stepped together).
    pub fn set_speed_statistics(&mut self, statistics: impl IntoIterator<Item = Running>) {
        for (tracker, statistic) in self.trackers.iter_mut().zip(statistics) {
            if let Tracker::Speed(_, running) = tracker {
                *running = statistic;
            }
        }
    }

    /// Each term's value (unweighted), in the order of `terms`.
    pub fn finish_each(mut self, terms: &[Term]) -> Vec<f64> {
        let h = self.step;
        for tracker in &mut self.trackers {
            if let Tracker::Differenced {
                running,
                last,
                seen,
                ..
            } = tracker
            {
                match *seen {
                    0 => {}
                    1 => running.push(0.0),
                    _ => running.push((last[1] - last[0]) / h),
                }
            }
        }
        self.trackers
            .iter()
            .zip(terms)
            .map(|(tracker, term)| match tracker {
                Tracker::Speed(_, r)
                | Tracker::Accel(_, r)
                | Tracker::Torque(_, r)
                | Tracker::Differenced { running: r, .. } => r.value(term.statistic),
                Tracker::Impacts { count, .. } => f64::from(*count),
            })
            .collect()
    }
}

impl Sink for ObjectiveSink {
    #[inline]
    fn record(
        &mut self,
        n: usize,
        stepper: &Stepper<'_>,
        state: &mut State,
        state_is_current: bool,
    ) {
        if self.loads {
            if !state_is_current {
                stepper.store(state);
            }
            stepper.loads(state);
            self.track(n, stepper, &StateView(state), &state.load);
        } else if state_is_current {
            self.track(n, stepper, &StateView(state), &[]);
        } else {
            self.track(n, stepper, &stepper.view(), &[]);
        }
    }
}

impl ObjectiveSink {
    /// Feeds the trackers from `view`; `load` holds the net torques when a term needs them.
    #[inline(always)]
    pub fn track(&mut self, n: usize, stepper: &Stepper<'_>, view: &impl View, load: &[f64]) {
        let h = self.step;
        let net = &stepper.net;
        for tracker in &mut self.trackers {
            match tracker {
                Tracker::Speed(column, running) => {
                    running.push(column.ratio * view.speed(column.slot))
                }
                Tracker::Accel(column, running) => running.push(accel(*column, n, stepper, load)),
                Tracker::Differenced {
                    column,
                    running,
                    last,
                    seen,
                } => {
                    let speed = column.ratio * view.speed(column.slot);
                    // The value at the previous step, now that its successor is known.
                    match *seen {
                        0 => {}
                        1 => running.push((speed - last[1]) / h),
                        _ => running.push((speed - last[0]) / (2.0 * h)),
                    }
                    *last = [last[1], speed];
                    *seen += 1;
                }
                Tracker::Torque(twist, running) => running.push(view.torque(*twist)),
                Tracker::Impacts {
                    twist,
                    contact,
                    count,
                } => {
                    let now = lash::in_contact(net.twists[*twist].gap, view.twist(*twist));
                    if now && !*contact {
                        *count += 1;
                    }
                    *contact = now;
                }
            }
        }
    }
}
