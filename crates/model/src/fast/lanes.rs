//! Several designs of one chain stepped together, one design per lane: the GA's path when it
//! hands an evaluator a batch.
//!
//! Designs of one chain whose steps, wave delays and input torque agree compile to exact steps
//! with the same places in z and differ only in the numbers of their maps. So the vectors of L
//! designs are kept side by side (`[f64; L]` per place) and one pass of the exact step serves
//! them all: the bookkeeping of a step (places, bounds, loop control, the wave stencils) is paid
//! once, and the products run over the lanes together. Every lane's arithmetic is the one of
//! [`Stepper::exact_step`], through the same generic kernels ([`product`], [`read_arrivals`],
//! [`emit_waves`]), so a design gives the same bits in a lane as alone: the GA's results do not
//! depend on how its designs were batched.
//!
//! A lane that meets a lash event (or an input corner) takes that step in sub-steps on its own
//! [`Stepper`], as it would alone, and rejoins with the step's end. A lane that cannot go on (a
//! singular matrix, modes that do not settle, maps whose places differ from the others') leaves;
//! the caller runs that design alone.
//!
//! When every objective is the first peak of a speed, the lanes stop as soon as the stored
//! energy shows that the rest of the window cannot change any of them ([`FinalPeaks`]): the
//! paper's designs need 14 to 47 % of the window, with the whole window's bits.

use super::exponential::{MapView, Places, Sparse};
use super::network::relative_speed_of;
use super::sinks::ObjectiveSink;
use super::stepper::{stays, FrameView, LineLanes, Ring, Shafts, State, StateView, Stepper};
use crate::chain::Driveline;
use crate::objectives::{RunningLanes, Statistic, Term};

/// One map of the exact step (the states', or the algebraic speeds') for every lane: the places
/// of a step from either frame, and each entry's value in every lane.
struct LaneMap<const L: usize> {
    rows: usize,
    places: [Places; 2],
    columns: Vec<[f64; L]>,
}

impl<const L: usize> LaneMap<L> {
    /// The map with the places of `maps` (one per frame) and every lane zero.
    fn shaped_as(maps: &[Sparse; 2]) -> Self {
        LaneMap {
            rows: maps[0].rows,
            places: [maps[0].places.clone(), maps[1].places.clone()],
            columns: vec![[0.0; L]; maps[0].columns.len()],
        }
    }

    /// Puts `maps` into lane `lane`; false (and nothing changed) if their shape is not this one.
    fn set_lane(&mut self, lane: usize, maps: &[Sparse; 2]) -> bool {
        let fits = (0..2).all(|f| {
            maps[f].rows == self.rows
                && maps[f].places == self.places[f]
                && maps[f].columns == maps[0].columns
        });
        if fits {
            for (column, &value) in self.columns.iter_mut().zip(&maps[0].columns) {
                column[lane] = value;
            }
        }
        fits
    }

    /// The map of a step from frame `from`.
    fn view(&self, from: usize) -> MapView<'_, L> {
        MapView {
            rows: self.rows,
            places: &self.places[from],
            columns: &self.columns,
        }
    }
}

/// A lash in every lane: where its twist and the speeds of its ends sit in z (per frame, the
/// same in every lane), and each lane's law and current mode, so that the check of a step reads
/// nothing of the lanes' own steppers.
struct LashLanes<const L: usize> {
    twist: usize,
    at: [usize; 2],
    left: [usize; 2],
    right: [usize; 2],
    gap: [f64; L],
    stiffness: [f64; L],
    damping: [f64; L],
    left_ratio: [f64; L],
    right_ratio: [f64; L],
    /// [`super::network::Mode::flanked_number`] of the lane's current mode.
    class: [f64; L],
}

/// L designs in lockstep: each one's own [`Stepper`] (for its maps, its sub-steps and its
/// objectives) and the exact steps' vector and wave rings of all of them side by side.
struct Lanes<'d, const L: usize> {
    steppers: [Stepper<'d>; L],
    lashes: Vec<LashLanes<L>>,
    z: Vec<[f64; L]>,
    rings: Vec<Ring<L>>,
    shafts: Shafts<L>,
    step: LaneMap<L>,
    output: LaneMap<L>,
    /// Whether a lane's maps are those of its current lash modes.
    ready: [bool; L],
    alive: [bool; L],
    current: usize,
}

impl<'d, const L: usize> Lanes<'d, L> {
    /// The designs stepped together from their initial states, or None if they cannot be: their
    /// layouts, delays, input or maps' places differ, or one of them fails at once.
    fn new(mut steppers: [Stepper<'d>; L], states: &[&State]) -> Option<Self> {
        for (stepper, &state) in steppers.iter_mut().zip(states) {
            stepper.load(state);
            stepper.select_exact().ok()?;
        }
        let first = &steppers[0];
        // The chain's structure: where every twist acts, and every ring's size.
        let twist_ends = |s: &Stepper<'_>| {
            s.net
                .twists
                .iter()
                .map(|t| (t.left, t.right))
                .collect::<Vec<_>>()
        };
        let ring_sizes = |s: &Stepper<'_>| s.rings.iter().map(Ring::capacity).collect::<Vec<_>>();
        let agree = |s: &Stepper<'_>| {
            s.frame == first.frame
                && s.ports == first.ports
                && s.middles == first.middles
                && s.speed_at == first.speed_at
                && s.twist_at == first.twist_at
                && s.lashes == first.lashes
                && twist_ends(s) == twist_ends(first)
                && ring_sizes(s) == ring_sizes(first)
                && s.corners == first.corners
                && s.stencils == first.stencils
                && s.step == first.step
                && s.driveline.spec.input == first.driveline.spec.input
        };
        if !steppers.iter().all(agree) {
            return None;
        }
        let mut step = LaneMap::shaped_as(&first.program().step);
        let mut output = LaneMap::shaped_as(&first.program().output);
        for (k, s) in steppers.iter().enumerate() {
            if !step.set_lane(k, &s.program().step) || !output.set_lane(k, &s.program().output) {
                return None;
            }
        }
        let mut z = vec![[0.0; L]; first.z.len()];
        for (k, s) in steppers.iter().enumerate() {
            z.iter_mut().zip(&s.z).for_each(|(lanes, &v)| lanes[k] = v);
        }
        let rings = first.rings.iter().map(Ring::sized_as).collect();
        let laws = (0..first.net.lines.len())
            .map(|s| LineLanes {
                twice_impedance: std::array::from_fn(|k| 2.0 * steppers[k].net.lines[s].impedance),
                left_ratio: std::array::from_fn(|k| steppers[k].net.lines[s].left_ratio),
                right_ratio: std::array::from_fn(|k| steppers[k].net.lines[s].right_ratio),
            })
            .collect();
        let shafts = Shafts::new(&first.stencils, &first.ports, &first.middles, laws);
        let lashes = (first.lashes.iter())
            .map(|&t| {
                let twist = &first.net.twists[t];
                LashLanes {
                    twist: t,
                    at: [0, 1].map(|f| first.twist_at[f][t]),
                    left: [0, 1].map(|f| first.speed_at[f][twist.left]),
                    right: [0, 1].map(|f| first.speed_at[f][twist.right]),
                    gap: std::array::from_fn(|k| steppers[k].net.twists[t].gap),
                    stiffness: std::array::from_fn(|k| steppers[k].net.twists[t].stiffness),
                    damping: std::array::from_fn(|k| steppers[k].net.twists[t].damping),
                    left_ratio: std::array::from_fn(|k| steppers[k].net.twists[t].left_ratio),
                    right_ratio: std::array::from_fn(|k| steppers[k].net.twists[t].right_ratio),
                    class: std::array::from_fn(|k| steppers[k].modes[t].flanked_number()),
                }
            })
            .collect();
        let current = first.current;
        Some(Lanes {
            lashes,
            steppers,
            z,
            rings,
            shafts,
            step,
            output,
            ready: [true; L],
            alive: [true; L],
            current,
        })
    }

    /// Takes the exact step from whole step `whole` in every lane into the other frame, and
    /// says per lane whether its lashes kept their modes, as bit k for lane k (none when an
    /// input corner lies inside the step: every lane then takes it in sub-steps). Bits, not
    /// flags: the lanes' comparisons give them at once.
    #[inline(always)]
    fn exact_step(&mut self, whole: isize) -> u32 {
        if self.steppers[0].corner_inside(whole as f64).is_some() {
            return 0;
        }
        // Most steps follow an exact step in every lane: one comparison for all.
        if self.ready != [true; L] {
            let stale: [bool; L] = std::array::from_fn(|k| self.alive[k] && !self.ready[k]);
            for k in (0..L).filter(|&k| stale[k]) {
                let stepper = &mut self.steppers[k];
                self.alive[k] = stepper.select_exact().is_ok()
                    && self.step.set_lane(k, &stepper.program().step)
                    && self.output.set_lane(k, &stepper.program().output);
                self.ready[k] = true;
                for lash in &mut self.lashes {
                    lash.class[k] = stepper.modes[lash.twist].flanked_number();
                }
            }
        }
        let (from, to) = (self.current, 1 - self.current);
        let maps = [self.step.view(from), self.output.view(from)];
        self.steppers[0].advance(&mut self.z, &self.shafts, &self.rings, maps, whole, from);
        let z = &self.z;
        let mut kept = [true; L];
        for lash in &self.lashes {
            let (before, after) = (z[lash.at[from]], z[lash.at[to]]);
            let (left, right) = (z[lash.left[to]], z[lash.right[to]]);
            for (k, kept) in kept.iter_mut().enumerate() {
                let (ratios, damping) =
                    ((lash.left_ratio[k], lash.right_ratio[k]), lash.damping[k]);
                let relative = relative_speed_of(ratios, left[k], right[k]);
                let (gap, stiffness, class) = (lash.gap[k], lash.stiffness[k], lash.class[k]);
                *kept &= stays(
                    gap, stiffness, damping, class, before[k], after[k], relative,
                );
            }
        }
        (0..L).fold(0, |bits, k| bits | (u32::from(kept[k]) << k))
    }

    /// Takes the step from whole step `whole` of lane `k` in sub-steps on its own stepper, as
    /// [`super::run`] does for a design alone, and puts its end into the other frame. False if
    /// the lane cannot go on.
    fn substeps(&mut self, k: usize, whole: f64, own: &mut Own) -> bool {
        let from = self.current;
        self.lane_into_its_stepper(k);
        let stepper = &mut self.steppers[k];
        stepper.position = whole;
        if !own.state_is_current {
            stepper.store(&mut own.state);
        }
        stepper.loads(&mut own.state);
        if stepper.substeps(&mut own.state, &mut own.work).is_err() {
            return false;
        }
        stepper.load(&own.state);
        own.state_is_current = true;
        self.ready[k] = false;
        let len = stepper.frame.len();
        let (end_frame, own_frame) = ((1 - from) * len, from * len);
        let lane_end = self.z[end_frame..end_frame + len].iter_mut();
        for (lanes, &value) in lane_end.zip(&stepper.z[own_frame..]) {
            lanes[k] = value;
        }
        true
    }

    /// Copies lane `k`'s vector and wave rings into its own stepper, at the current frame.
    fn lane_into_its_stepper(&mut self, k: usize) -> &mut Stepper<'d> {
        let stepper = &mut self.steppers[k];
        for (value, lanes) in stepper.z.iter_mut().zip(&self.z) {
            *value = lanes[k];
        }
        for (ring, lanes) in stepper.rings.iter_mut().zip(&self.rings) {
            ring.copy_lane(lanes, k);
        }
        stepper.current = self.current;
        stepper
    }

    /// Whether every lane still stepped has first peaks that the rest of the window cannot
    /// change, at whole step `n` (see [`FinalPeaks`]).
    fn first_peaks_final(
        &mut self,
        n: usize,
        speeds: &[Speed<L>],
        finals: &mut FinalPeaks<L>,
    ) -> bool {
        let alive = self.alive;
        for k in (0..L).filter(|&k| alive[k]) {
            // The rule's cheap half first: a fall above the floor, in every term.
            if !speeds
                .iter()
                .all(|s| s.statistics.first_peak_is_final(k, 0.0))
            {
                return false;
            }
            let stepper = self.lane_into_its_stepper(k);
            stepper.store(&mut finals.scratch);
            let energy = stepper.stored_energy(n, &finals.scratch);
            let bounded = |(speed, reach): (&Speed<L>, &[f64; L])| {
                let bound = (ENERGY_MARGIN * energy * reach[k]).sqrt();
                speed.statistics.first_peak_is_final(k, bound)
            };
            if !speeds.iter().zip(&finals.reach).all(bounded) {
                return false;
            }
        }
        true
    }

    #[inline(always)]
    fn emit(&mut self, n: usize) {
        self.shafts.emit(&self.z, &mut self.rings, n, self.current);
    }

    /// Feeds whole step `n` to the lanes' objectives: the speeds of every lane at once when
    /// they are all the objectives need, else each lane's sink from its [`State`] after
    /// sub-steps (whose torques are the companion models') or from its lane of z.
    #[inline(always)]
    fn record(&self, n: usize, own: &mut [Own], speeds: &mut Option<Vec<Speed<L>>>) {
        let Some(speeds) = speeds else {
            for (k, own) in own.iter_mut().enumerate() {
                if self.alive[k] {
                    self.record_lane(k, n, own);
                }
            }
            return;
        };
        // After sub-steps too: a lane's speeds in z are those of its `State`, copied in.
        for speed in speeds {
            let (z, ratios) = (self.z[speed.at[self.current]], speed.ratios);
            speed
                .statistics
                .push(std::array::from_fn(|k| ratios[k] * z[k]));
        }
    }

    /// Feeds lane `k`'s whole step `n` to its sink, for objectives that need more than speeds.
    fn record_lane(&self, k: usize, n: usize, own: &mut Own) {
        let s = &self.steppers[k];
        if own.state_is_current {
            own.sink.track(n, s, &StateView(&own.state), &[]);
        } else {
            let view = FrameView {
                z: &self.z,
                lane: k,
                speed_at: &s.speed_at[self.current],
                twist_at: &s.twist_at[self.current],
                twists: &s.net.twists,
                modes: &s.modes,
            };
            own.sink.track(n, s, &view, &[]);
        }
    }
}

/// A speed of [`ObjectiveSink::speed_columns`] tracked for all lanes together: where it sits in
/// z (per frame, the same in every lane), each lane's ratio, and the statistics.
struct Speed<const L: usize> {
    /// The unknown the speed is of, and where it sits in z.
    slot: usize,
    at: [usize; 2],
    ratios: [f64; L],
    statistics: RunningLanes<L>,
}

impl<const L: usize> Speed<L> {
    /// The speeds of the lanes' sinks, when they are all that every lane's objectives need.
    fn all_of(steppers: &[Stepper<'_>], own: &[Own]) -> Option<Vec<Self>> {
        let columns = (own.iter())
            .map(|o| o.sink.speed_columns())
            .collect::<Option<Vec<_>>>()?;
        let first = &columns[0];
        let slots: Vec<usize> = first.iter().map(|c| c.0).collect();
        if columns
            .iter()
            .any(|c| c.iter().map(|c| c.0).ne(slots.iter().copied()))
        {
            return None;
        }
        let drop = steppers[0].driveline.spec.objectives.first_peak_drop;
        if (steppers.iter()).any(|s| s.driveline.spec.objectives.first_peak_drop != drop) {
            return None;
        }
        let speed = |(i, &slot): (usize, &usize)| Speed {
            slot,
            at: [0, 1].map(|f| steppers[0].speed_at[f][slot]),
            ratios: std::array::from_fn(|k| columns[k][i].1),
            statistics: RunningLanes::new(drop),
        };
        Some(slots.iter().enumerate().map(speed).collect())
    }
}

/// Whole steps between two looks at whether the lanes' first peaks are final: 4 ms of the
/// paper's window, so that a look (a copy of each lane's vector and rings and a sum over the
/// waves in transit) costs under 1 % of the steps it may save.
const FINAL_CHECK_EVERY: usize = 128;

/// Factor on the stored energy for the bound of the speeds to come. The chain's energy cannot
/// grow once the input is over, and the solver's follows it: within 1e-6 of constant without
/// damping and lash, and the lash's sub-steps and the wave interpolation only take energy out
/// (`crates/model/tests/model_sim.rs`).
const ENERGY_MARGIN: f64 = 1.01;

/// What lets the lanes stop before the window's end when every objective is the first peak of a
/// speed. Once the input torque is over the chain is passive (every damping is at least zero,
/// wheels held or free), so its stored energy E cannot grow, and a node of an inertial group
/// (inertia J, speed ratio r to the group) keeps |speed| <= |r| sqrt(2 E / J) for the rest of
/// the window. A first peak whose fall stays above the floor of [`crate::objectives`] under
/// that bound ([`RunningLanes::first_peak_is_final`]) is the value the whole window gives, to
/// the bit; when every term of every lane still stepped is, the stepping ends.
struct FinalPeaks<const L: usize> {
    /// The first whole step after the input's end.
    from: usize,
    /// Per speed and lane: 2 r^2 / J, so that the bound is sqrt(E x this).
    reach: Vec<[f64; L]>,
    scratch: Box<State>,
}

impl<const L: usize> FinalPeaks<L> {
    /// For objectives that are all first peaks of speeds of inertial groups, tracked in `speeds`.
    fn of(terms: &[Term], steppers: &[Stepper<'_>], speeds: &[Speed<L>]) -> Option<Self> {
        if terms.iter().any(|t| t.statistic != Statistic::FirstPeak) {
            return None;
        }
        let reach = (speeds.iter())
            .map(|speed| {
                let reach: [f64; L] = std::array::from_fn(|k| {
                    let inertia = (steppers[k].net.inertia.get(speed.slot).copied()).unwrap_or(0.0);
                    2.0 * speed.ratios[k] * speed.ratios[k] / inertia
                });
                reach.iter().all(|r| r.is_finite()).then_some(reach)
            })
            .collect::<Option<Vec<_>>>()?;
        Some(FinalPeaks {
            from: steppers[0].corners[3].max(0.0).ceil() as usize + 1,
            reach,
            scratch: Box::new(steppers[0].initial()),
        })
    }

    /// Whether whole step `n` is one to look at.
    #[inline(always)]
    fn due(&self, n: usize) -> bool {
        n >= self.from && n.is_multiple_of(FINAL_CHECK_EVERY)
    }
}

/// What a lane keeps of its own: its state for sub-steps and its objectives.
struct Own {
    state: Box<State>,
    work: [Box<State>; 2],
    /// Whether `state` holds the current whole step (after sub-steps), as in [`super::run`].
    state_is_current: bool,
    sink: ObjectiveSink,
}

/// The objectives `terms` of L designs of one chain stepped together over `steps` steps of
/// `step`, each lane's the same bits as [`super::evaluate_each`] gives the design alone, and
/// the steps taken (fewer than `steps` when the objectives were final before the window's end:
/// [`FinalPeaks`]); None where the designs cannot be stepped together, and a lane None where
/// that design had to leave (run it alone).
pub(super) fn evaluate<const L: usize>(
    drivelines: [&Driveline; L],
    step: f64,
    steps: usize,
    terms: &[Term],
) -> Option<([Option<Vec<f64>>; L], usize)> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, just checked.
        return unsafe { evaluate_avx2(drivelines, step, steps, terms) };
    }
    evaluate_here(drivelines, step, steps, terms)
}

/// [`evaluate`] with the lanes' products in 256-bit registers: four lanes' sums of a row in one
/// register instead of two. AVX2 without FMA, so every product and sum is the same IEEE
/// operation as in SSE2 and the bits do not depend on the instruction set.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn evaluate_avx2<const L: usize>(
    drivelines: [&Driveline; L],
    step: f64,
    steps: usize,
    terms: &[Term],
) -> Option<([Option<Vec<f64>>; L], usize)> {
    evaluate_here(drivelines, step, steps, terms)
}

#[inline(always)]
fn evaluate_here<const L: usize>(
    drivelines: [&Driveline; L],
    step: f64,
    steps: usize,
    terms: &[Term],
) -> Option<([Option<Vec<f64>>; L], usize)> {
    // Arrays, not Vecs: the loops over the lanes then have a length the compiler knows.
    let steppers = drivelines.map(|d| Stepper::new(d, step));
    let mut own: [Own; L] = std::array::from_fn(|k| {
        let s = &steppers[k];
        let state = Box::new(s.initial());
        let sink = ObjectiveSink::new(s, terms, s.driveline.spec.objectives.first_peak_drop);
        Own {
            work: [state.clone(), state.clone()],
            state,
            state_is_current: true,
            sink,
        }
    });
    if own.iter().any(|o| o.sink.needs_loads()) {
        return None;
    }
    let mut speeds = Speed::all_of(&steppers, &own);
    let mut finals = (speeds.as_deref()).and_then(|s| FinalPeaks::of(terms, &steppers, s));
    let states: Vec<&State> = own.iter().map(|o| &*o.state).collect();
    let mut lanes = Lanes::<L>::new(steppers, &states)?;
    lanes.emit(0);
    lanes.record(0, &mut own, &mut speeds);
    let mut taken = steps;
    for n in 1..=steps {
        // Signed: one instruction to a position, where an unsigned index takes several.
        let whole = (n - 1) as isize;
        let kept = lanes.exact_step(whole);
        // Most steps are exact in every lane: one comparison for all (a lane that has left may
        // send the rest by the longer way).
        if kept == (1 << L) - 1 {
            own.iter_mut().for_each(|own| own.state_is_current = false);
        } else {
            for (k, own) in own.iter_mut().enumerate() {
                if !lanes.alive[k] {
                    continue;
                }
                if (kept >> k) & 1 == 1 {
                    own.state_is_current = false;
                } else if !lanes.substeps(k, whole as f64, own) {
                    lanes.alive[k] = false;
                }
            }
        }
        lanes.current = 1 - lanes.current;
        lanes.emit(n);
        lanes.record(n, &mut own, &mut speeds);
        if let (Some(finals), Some(speeds)) = (&mut finals, &speeds) {
            // Not right after a lane's sub-steps: its stepper then holds the modes its next
            // exact step is chosen from.
            if finals.due(n)
                && lanes.ready == [true; L]
                && lanes.first_peaks_final(n, speeds, finals)
            {
                taken = n;
                break;
            }
        }
    }
    let mut own = own.into_iter();
    let values = std::array::from_fn(|k| {
        let mut own = own.next().expect("one per lane");
        if let Some(speeds) = &speeds {
            own.sink
                .set_speed_statistics(speeds.iter().map(|s| s.statistics.lane(k)));
        }
        lanes.alive[k].then(|| own.sink.finish_each(terms))
    });
    Some((values, taken))
}
