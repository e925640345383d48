//! The time loop of the fast solver. A step is taken exactly for each block in its current lash
//! modes ([`super::exponential`]); when a lash leaves those modes during the step (a flank
//! reached or left, the damping cap or the no-pull clamp engaged), the step is taken again as
//! [`SUBSTEPS`] trapezoidal sub-steps, in which the lash modes are re-solved until they agree with
//! the lash law and a contact change is located and stepped to (regula falsi on the twist), so
//! that the kink of the lash law falls on a step boundary as in the reference solver.
//!
//! The waves arriving at both ends of every shaft are read from its ring buffer of outgoing waves
//! one delay back (6-point Lagrange, as the reference); the outgoing waves are written at whole
//! steps.

use super::super::chain::Driveline;
use super::super::lash;
use super::super::simulate::lagrange6;
use super::exponential::{Discrete, Frame, Layout, MapView, Program, Sparse};
use super::network::{mode_class, Mode, Network, Singular, Twist};

/// Trapezoidal sub-steps that replace a step in which a lash changes mode.
pub(super) const SUBSTEPS: usize = 8;

/// Re-solves of one step for its lash modes before the modes must agree with the lash law.
const MODE_ITERATIONS: usize = 8;
/// Partial steps tried to place a lash contact instant on a step boundary.
const EVENT_ITERATIONS: usize = 3;
/// Lash events handled within one step before the rest of it is taken whole.
const EVENTS_PER_STEP: usize = 8;
/// A lash whose mode keeps flipping at a kink of its law is accepted when the torques of the two
/// modes differ by less than this fraction of k (gap + |twist|): the law is continuous there.
const KINK_TOLERANCE: f64 = 1e-9;

/// Why the fast solver gave up on a design (the caller then runs the reference solver).
#[derive(Debug)]
pub(super) enum Fault {
    /// A block's nodal matrix is singular.
    Singular,
    /// The lash modes did not settle within a step.
    Modes,
}

impl From<Singular> for Fault {
    fn from(_: Singular) -> Self {
        Fault::Singular
    }
}

/// Samples of the two waves leaving a shaft's ends (left, right), at whole steps, in each of L
/// lanes (one design each), kept for one delay and a stencil. The two are read with the same
/// stencil, so they are stored side by side and read together.
///
/// The buffer is private and keeps the length its constructors give it, 2 (mask + 1) samples
/// with mask + 1 at least 8: the reads and writes of a step index it without a bounds check
/// each (6 % of a step's instructions otherwise).
pub(super) struct Ring<const L: usize> {
    /// Each sample written twice (at i and i + capacity) so that a stencil reads a plain slice.
    buffer: Vec<[[f64; L]; 2]>,
    mask: usize,
}

impl<const L: usize> Ring<L> {
    fn new(samples: usize) -> Self {
        let capacity = samples.max(8).next_power_of_two();
        Ring {
            buffer: vec![[[0.0; L]; 2]; 2 * capacity],
            mask: capacity - 1,
        }
    }

    /// An empty ring of the size of `other` (of another lane count).
    pub fn sized_as<const M: usize>(other: &Ring<M>) -> Self {
        Ring {
            buffer: vec![[[0.0; L]; 2]; other.buffer.len()],
            mask: other.mask,
        }
    }

    /// The samples it can hold.
    pub fn capacity(&self) -> usize {
        self.mask + 1
    }

    #[inline]
    fn push(&mut self, index: usize, value: [[f64; L]; 2]) {
        let i = index & self.mask;
        // SAFETY: i <= mask, so i and i + mask + 1 lie below the buffer's 2 (mask + 1).
        unsafe {
            *self.buffer.get_unchecked_mut(i) = value;
            *self.buffer.get_unchecked_mut(i + self.mask + 1) = value;
        }
    }

    /// Weighted sums of samples `n + stencil.first ..` six on; samples before t = 0 are zero
    /// (the ring starts zeroed and is not overwritten there before the stencil has left them).
    #[inline(always)]
    fn read(&self, n: isize, stencil: &Stencil<L>) -> [[f64; L]; 2] {
        let (i, weights) = (((n + stencil.first) as usize) & self.mask, &stencil.weights);
        // SAFETY: i <= mask and mask >= 7, so i + 6 lies below the buffer's 2 (mask + 1).
        let h: &[[[f64; L]; 2]; 6] = unsafe { self.buffer.get_unchecked(i..i + 6) }
            .try_into()
            .expect("a slice of six is six");
        // Both waves (and every lane) in one pass: the products and sums work on whole rows.
        let mut out = [[0.0; L]; 2];
        for w in 0..2 {
            for l in 0..L {
                let term = |k: usize| h[k][w][l] * weights[k][l];
                out[w][l] = ((term(0) + term(1)) + (term(2) + term(3))) + (term(4) + term(5));
            }
        }
        out
    }

    #[inline]
    fn sample(&self, index: usize) -> [[f64; L]; 2] {
        self.buffer[index & self.mask]
    }
}

impl Ring<1> {
    /// Makes this ring lane `lane` of `lanes`, a ring of the same size.
    pub fn copy_lane<const L: usize>(&mut self, lanes: &Ring<L>, lane: usize) {
        for (sample, both) in self.buffer.iter_mut().zip(&lanes.buffer) {
            *sample = [[both[0][lane]], [both[1][lane]]];
        }
    }
}

/// A 6-point read of a ring: the first sample's offset, and each weight repeated over the
/// lanes, so that a lanes' product loads it whole instead of repeating it into a register first.
#[derive(Clone, Copy)]
pub(super) struct Stencil<const L: usize> {
    first: isize,
    weights: [[f64; L]; 6],
}

impl<const L: usize> Stencil<L> {
    pub fn new(first: isize, weights: [f64; 6]) -> Self {
        Stencil {
            first,
            weights: weights.map(|w| [w; L]),
        }
    }
}

/// What writing a shaft's outgoing waves needs of it, in each of L lanes.
#[derive(Clone, Copy)]
pub(super) struct LineLanes<const L: usize> {
    /// 2 x the impedance, the product the waves' rule starts with, found once.
    pub twice_impedance: [f64; L],
    pub left_ratio: [f64; L],
    pub right_ratio: [f64; L],
}

/// One shaft as a step reads and writes it: its two reads, its places in z per frame, and its
/// law.
struct Shaft<const L: usize> {
    whole_read: Stencil<L>,
    half_read: Stencil<L>,
    ports: [Port; 2],
    middle: usize,
    law: LineLanes<L>,
}

/// Every shaft of a chain as the step's kernels use them, in each of L lanes, and a bound on
/// their places in z found once when built: a kernel that finds z at least that long reads
/// and writes them without a bounds check each.
pub(super) struct Shafts<const L: usize> {
    shafts: Vec<Shaft<L>>,
    /// One more than the largest place of any shaft.
    reach: usize,
}

impl<const L: usize> Shafts<L> {
    /// The shafts of [`Stepper::stencils`], [`Stepper::ports`] and [`Stepper::middles`], with
    /// the laws `laws`.
    pub fn new(
        stencils: &[[(isize, [f64; 6]); 2]],
        ports: &[Vec<Port>; 2],
        middles: &[usize],
        laws: Vec<LineLanes<L>>,
    ) -> Self {
        let shafts: Vec<Shaft<L>> = (laws.into_iter().enumerate())
            .map(|(s, law)| {
                let [whole, half] = stencils[s];
                Shaft {
                    whole_read: Stencil::new(whole.0, whole.1),
                    half_read: Stencil::new(half.0, half.1),
                    ports: [ports[0][s], ports[1][s]],
                    middle: middles[s],
                    law,
                }
            })
            .collect();
        // The pairs of waves take two places each.
        let reach = (shafts.iter())
            .flat_map(|shaft| {
                let [a, b] = (shaft.ports).map(|p| {
                    (p.speed_left + 1)
                        .max(p.speed_right + 1)
                        .max(p.arriving + 2)
                });
                [a, b, shaft.middle + 2]
            })
            .max()
            .unwrap_or(0);
        Shafts { shafts, reach }
    }

    /// Writes the waves leaving every shaft end at whole step `n` from frame `frame` of z: the
    /// wave arriving at an end reflected, plus twice the impedance times the end's speed.
    #[inline(always)]
    pub fn emit(&self, z: &[[f64; L]], rings: &mut [Ring<L>], n: usize, frame: usize) {
        // Once here rather than per shaft in the loop.
        assert!(
            self.reach <= z.len() && frame < 2,
            "every place in z, one of two frames"
        );
        for (shaft, ring) in self.shafts.iter().zip(rings) {
            let (port, line) = (&shaft.ports[frame], &shaft.law);
            // SAFETY: every place of a port, and the one after its `arriving`, is below
            // `reach` (`Shafts::new`, the only way to make one), which is at most z's length
            // (asserted above).
            let [at_right, at_left, left, right] = unsafe {
                [
                    port.arriving,
                    port.arriving + 1,
                    port.speed_left,
                    port.speed_right,
                ]
                .map(|place| *z.get_unchecked(place))
            };
            let mut leaving = [[0.0; L]; 2];
            for l in 0..L {
                let w_left = line.left_ratio[l] * left[l];
                let w_right = line.right_ratio[l] * right[l];
                leaving[0][l] = at_left[l] + line.twice_impedance[l] * w_left;
                leaving[1][l] = at_right[l] - line.twice_impedance[l] * w_right;
            }
            ring.push(n, leaving);
        }
    }

    /// Reads into z the waves arriving at every shaft end at the end (frame `to`) and the
    /// middle of the step from whole step `n`.
    #[inline(always)]
    fn read_arrivals(&self, z: &mut [[f64; L]], rings: &[Ring<L>], n: isize, to: usize) {
        // Once here rather than per shaft in the loop.
        assert!(
            self.reach <= z.len() && to < 2,
            "every place in z, one of two frames"
        );
        for (shaft, ring) in self.shafts.iter().zip(rings) {
            let arriving = ring.read(n + 1, &shaft.whole_read);
            let half = ring.read(n, &shaft.half_read);
            let (end, middle) = (shaft.ports[to].arriving, shaft.middle);
            // SAFETY: `end` and `middle`, and the places after them, are below `reach`
            // (`Shafts::new`), which is at most z's length (asserted above).
            unsafe {
                z.get_unchecked_mut(end..end + 2).copy_from_slice(&arriving);
                z.get_unchecked_mut(middle..middle + 2)
                    .copy_from_slice(&half);
            }
        }
    }
}

/// Whether lash `twist` stays in `mode` over a step that takes its twist from `before` to `after`
/// with relative speed `relative` at the end: on the same side of the gap, in the same mode.
#[inline]
pub(super) fn lash_kept(twist: &Twist, mode: Mode, before: f64, after: f64, relative: f64) -> bool {
    let (gap, stiffness, damping) = (twist.gap, twist.stiffness, twist.damping);
    stays(
        gap,
        stiffness,
        damping,
        mode.flanked_number(),
        before,
        after,
        relative,
    )
}

/// [`lash_kept`] of a lash with `gap`, `stiffness` and `damping` in the mode of flanked class
/// `class`, without branches: for every lane of designs stepped together at once.
#[inline(always)]
pub(super) fn stays(
    gap: f64,
    stiffness: f64,
    damping: f64,
    class: f64,
    before: f64,
    after: f64,
    relative: f64,
) -> bool {
    let half = 0.5 * gap;
    let side = |phi: f64| f64::from(u8::from(phi > half)) - f64::from(u8::from(phi < -half));
    (side(before) == side(after)) & (mode_class(gap, stiffness, damping, after, relative) == class)
}

/// Where a step from one frame writes in z: the input torque at its start, middle and end, the
/// first of the states at its end (and the algebraic speeds under them), and the first of the
/// other algebraic speeds. Found once per frame rather than from the layout every step.
struct StepPlaces {
    torque: [usize; 3],
    states: usize,
    algebraic: usize,
}

impl StepPlaces {
    fn of(frame: Frame, from: usize) -> Self {
        let to = 1 - from;
        StepPlaces {
            torque: [frame.input(from, 1), frame.middle(1), frame.input(to, 1)],
            states: frame.state(to, 0),
            algebraic: frame.algebraic(to, frame.stepped_algebraic),
        }
    }
}

/// Where a shaft's values sit in z in one frame: the pair of waves arriving at its (right, left)
/// ends, and the speeds of the nodes at its ends.
#[derive(Clone, Copy, PartialEq)]
pub(super) struct Port {
    pub arriving: usize,
    pub speed_left: usize,
    pub speed_right: usize,
}

/// Everything that changes over time, at one instant.
#[derive(Clone)]
pub(super) struct State {
    /// Fractional step index.
    pub position: f64,
    /// Group speeds per unknown, then the ground's zero.
    pub speed: Vec<f64>,
    pub twist: Vec<f64>,
    /// Relative speed (left minus right node speed) and torque per twist.
    pub relative: Vec<f64>,
    pub torque: Vec<f64>,
    pub mode: Vec<Mode>,
    /// Net torque from couplings and damping (not the input) per unknown, then a spare slot.
    pub load: Vec<f64>,
    /// Waves arriving per line: (at its right end, at its left end).
    pub arriving: Vec<(f64, f64)>,
}

/// What a sink reads of a whole step: from the exact steps' vector ([`Stepper::view`]) or from a
/// [`State`] ([`StateView`]), which give the same values.
pub(super) trait View {
    /// Speed of unknown `slot` (the ground's slot: zero).
    fn speed(&self, slot: usize) -> f64;
    fn twist(&self, t: usize) -> f64;
    /// Torque of twist `t` in its current mode.
    fn torque(&self, t: usize) -> f64;
}

/// A [`State`] as a [`View`].
pub(super) struct StateView<'a>(pub &'a State);

impl View for StateView<'_> {
    fn speed(&self, slot: usize) -> f64 {
        self.0.speed[slot]
    }
    fn twist(&self, t: usize) -> f64 {
        self.0.twist[t]
    }
    fn torque(&self, t: usize) -> f64 {
        self.0.torque[t]
    }
}

/// The whole step held in lane `lane` of the exact steps' vector, as a [`View`].
pub(super) struct FrameView<'a, const L: usize> {
    pub z: &'a [[f64; L]],
    pub lane: usize,
    pub speed_at: &'a [usize],
    pub twist_at: &'a [usize],
    pub twists: &'a [Twist],
    pub modes: &'a [Mode],
}

impl<const L: usize> FrameView<'_, L> {
    fn relative(&self, t: usize) -> f64 {
        relative_speed(&self.twists[t], |slot| self.speed(slot))
    }
}

/// The relative speed of a twist's ends (left minus right, through their ratios).
#[inline]
pub(super) fn relative_speed(twist: &Twist, speed: impl Fn(usize) -> f64) -> f64 {
    twist.relative(speed(twist.left), speed(twist.right))
}

impl<const L: usize> View for FrameView<'_, L> {
    #[inline]
    fn speed(&self, slot: usize) -> f64 {
        self.z[self.speed_at[slot]][self.lane]
    }
    #[inline]
    fn twist(&self, t: usize) -> f64 {
        self.z[self.twist_at[t]][self.lane]
    }
    #[inline]
    fn torque(&self, t: usize) -> f64 {
        self.twists[t].torque(self.modes[t], self.twist(t), self.relative(t))
    }
}

/// The compiled network with its wave histories and work space.
///
/// Between lash events the solver runs on the exact steps' vector z alone (see [`Frame`]): a
/// whole step lives there (its frame, its position and lash modes), and a [`State`] is written
/// from it only for what needs one (a step in sub-steps, the whole trace).
pub(super) struct Stepper<'d> {
    pub driveline: &'d Driveline,
    /// The network, its trapezoidal matrices for sub-steps of `step / SUBSTEPS`.
    pub net: Network,
    pub step: f64,
    /// Outgoing waves per line: (leaving the left end, leaving the right end).
    pub rings: Vec<Ring<1>>,
    shafts: Shafts<1>,
    /// Stencils of the reads one delay before a whole step and before the middle of a step:
    /// first sample offset and weights.
    pub stencils: Vec<[(isize, [f64; 6]); 2]>,
    /// Per frame, every line's places in z; and the place of its pair of waves arriving at the
    /// middle of a step.
    pub ports: [Vec<Port>; 2],
    pub middles: Vec<usize>,
    layouts: Vec<Layout>,
    /// Exact steps per block, by lash-mode key.
    exact: Vec<Vec<(usize, Discrete)>>,
    /// Whether `program` is the exact step in `modes` (not so before the first exact step and
    /// after a step in sub-steps, which may change the modes).
    program_ready: bool,
    /// The exact steps of all blocks stacked into the maps of z per frame, for every set of lash
    /// modes met (a design goes back and forth between a few), and the one in use.
    programs: Vec<(Vec<Mode>, Program)>,
    program: usize,
    rhs: Vec<f64>,
    /// The exact steps' vector, its layout, and the frame that holds the current whole step.
    pub z: Vec<f64>,
    pub frame: Frame,
    step_places: [StepPlaces; 2],
    pub current: usize,
    /// The current whole step's position (in steps) and lash modes.
    pub position: f64,
    pub modes: Vec<Mode>,
    /// Per frame: the place in z of every unknown's speed (the ground's: the zero) and of every
    /// twist.
    pub speed_at: [Vec<usize>; 2],
    pub twist_at: [Vec<usize>; 2],
    /// (state index, unknown) of every inertial speed, (algebraic index, unknown) of every
    /// algebraic speed, and (state index, twist) of every twist.
    speed_states: Vec<(usize, usize)>,
    algebraic: Vec<(usize, usize)>,
    twist_states: Vec<(usize, usize)>,
    /// The twists with a gap (whose mode may change).
    pub lashes: Vec<usize>,
    /// The corners of the input torque's trapezoid, in steps.
    pub corners: [f64; 4],
}

impl<'d> Stepper<'d> {
    pub fn new(driveline: &'d Driveline, step: f64) -> Self {
        let net = Network::compile(driveline, step);
        let rings = net
            .lines
            .iter()
            .map(|line| Ring::new(line.delay_steps.ceil() as usize + 8))
            .collect();
        let stencil = |offset: f64, delay: f64| {
            let back = offset - delay;
            let k = back.floor();
            (k as isize - 2, lagrange6(back - k))
        };
        let stencils: Vec<_> = net
            .lines
            .iter()
            .map(|line| {
                [
                    stencil(0.0, line.delay_steps),
                    stencil(0.5, line.delay_steps),
                ]
            })
            .collect();
        let layouts = Layout::of_network(&net);
        let frame = layouts.first().map(|l| l.frame).unwrap_or(Frame {
            width: 2 + 2 * net.lines.len(),
            ..Frame::default()
        });
        let mut z = vec![0.0; frame.size()];
        z[frame.one()] = 1.0;
        let mut places = (Vec::new(), Vec::new(), Vec::new());
        for layout in &layouts {
            let ni = layout.inertial.len();
            for (k, &i) in layout.inertial.iter().enumerate() {
                places.0.push((layout.offset + k, i));
            }
            for (k, &i) in layout.algebraic.iter().enumerate() {
                places.1.push((layout.algebraic_offset + k, i));
            }
            for (k, &t) in layout.twists.iter().enumerate() {
                places.2.push((layout.offset + ni + k, t));
            }
        }
        let speed_at = [0, 1].map(|f| {
            let mut at = vec![frame.zero(); net.unknowns + 1];
            for &(k, i) in &places.0 {
                at[i] = frame.state(f, k);
            }
            for &(k, i) in &places.1 {
                at[i] = frame.algebraic(f, k);
            }
            at
        });
        let twist_at = [0, 1].map(|f| {
            let mut at = vec![0; net.twists.len()];
            for &(k, t) in &places.2 {
                at[t] = frame.state(f, k);
            }
            at
        });
        let ports: [Vec<_>; 2] = [0, 1].map(|f| {
            (net.lines.iter().enumerate())
                .map(|(s, line)| Port {
                    arriving: frame.input(f, 2 + 2 * s),
                    speed_left: speed_at[f][line.left],
                    speed_right: speed_at[f][line.right],
                })
                .collect()
        });
        let middles: Vec<_> = (0..net.lines.len())
            .map(|s| frame.middle(2 + 2 * s))
            .collect();
        let laws = (net.lines.iter())
            .map(|line| LineLanes {
                twice_impedance: [2.0 * line.impedance],
                left_ratio: [line.left_ratio],
                right_ratio: [line.right_ratio],
            })
            .collect();
        Stepper {
            driveline,
            shafts: Shafts::new(&stencils, &ports, &middles, laws),
            ports,
            middles,
            rhs: vec![0.0; net.unknowns + 1],
            exact: layouts.iter().map(|_| Vec::new()).collect(),
            program_ready: false,
            programs: Vec::new(),
            program: 0,
            z,
            step_places: [0, 1].map(|from| StepPlaces::of(frame, from)),
            frame,
            current: 0,
            position: 0.0,
            modes: net.twists.iter().map(|_| Mode::Open).collect(),
            speed_at,
            twist_at,
            speed_states: places.0,
            algebraic: places.1,
            twist_states: places.2,
            lashes: (0..net.twists.len())
                .filter(|&t| net.twists[t].gap > 0.0)
                .collect(),
            corners: {
                let i = &driveline.spec.input;
                [
                    i.start,
                    i.start + i.rise_time,
                    i.start + i.duration,
                    i.end_time(),
                ]
                .map(|t| t / step)
            },
            layouts,
            net,
            step,
            rings,
            stencils,
        }
    }

    /// The state at t = 0: at rest, lashes where `start` puts them.
    pub fn initial(&self) -> State {
        let net = &self.net;
        let twist: Vec<f64> = net.twists.iter().map(|t| t.initial).collect();
        State {
            position: 0.0,
            speed: vec![0.0; net.unknowns + 1],
            mode: net
                .twists
                .iter()
                .zip(&twist)
                .map(|(t, &phi)| t.mode_at(phi, 0.0))
                .collect(),
            relative: vec![0.0; twist.len()],
            torque: vec![0.0; twist.len()],
            twist,
            load: vec![0.0; net.unknowns + 1],
            arriving: vec![(0.0, 0.0); net.lines.len()],
        }
    }

    /// The current whole step as a [`View`].
    pub fn view(&self) -> FrameView<'_, 1> {
        FrameView {
            z: self.z.as_chunks::<1>().0,
            lane: 0,
            speed_at: &self.speed_at[self.current],
            twist_at: &self.twist_at[self.current],
            twists: &self.net.twists,
            modes: &self.modes,
        }
    }

    /// Makes `state` the current whole step (at the start, and after a step in sub-steps).
    pub fn load(&mut self, state: &State) {
        let (f, frame) = (self.current, self.frame);
        for &(k, i) in &self.speed_states {
            self.z[frame.state(f, k)] = state.speed[i];
        }
        for &(k, i) in &self.algebraic {
            self.z[frame.algebraic(f, k)] = state.speed[i];
        }
        for &(k, t) in &self.twist_states {
            self.z[frame.state(f, k)] = state.twist[t];
        }
        for (s, &(at_right, at_left)) in state.arriving.iter().enumerate() {
            self.z[frame.input(f, 2 + 2 * s)] = at_right;
            self.z[frame.input(f, 3 + 2 * s)] = at_left;
        }
        self.position = state.position;
        self.modes.copy_from_slice(&state.mode);
        self.program_ready = false;
    }

    /// Writes the current whole step into `state` (its net torques `load` left stale: see
    /// [`Stepper::loads`]).
    pub fn store(&self, state: &mut State) {
        let view = self.view();
        for (slot, speed) in state.speed.iter_mut().enumerate() {
            *speed = view.speed(slot);
        }
        for t in 0..self.net.twists.len() {
            state.twist[t] = view.twist(t);
            state.relative[t] = view.relative(t);
            state.torque[t] = view.torque(t);
        }
        let f = self.current;
        for (s, arriving) in state.arriving.iter_mut().enumerate() {
            *arriving = (
                self.z[self.frame.input(f, 2 + 2 * s)],
                self.z[self.frame.input(f, 3 + 2 * s)],
            );
        }
        state.position = self.position;
        state.mode.copy_from_slice(&self.modes);
    }

    /// Writes the waves leaving every shaft end at whole step `n` (the current one).
    pub fn emit(&mut self, n: usize) {
        let z = self.z.as_chunks::<1>().0;
        self.shafts.emit(z, &mut self.rings, n, self.current);
    }

    /// Advances the current whole step by one exact step and returns true, unless a corner of
    /// the input torque lies inside the step or a lash leaves its mode during it: then returns
    /// false with the current step untouched, to be taken in sub-steps ([`Stepper::substeps`]).
    #[inline(always)]
    pub fn exact_step(&mut self) -> Result<bool, Fault> {
        let whole = self.position;
        // The quadratic hold cannot follow a corner of the input torque.
        if self.corner_inside(whole).is_some() {
            return Ok(false);
        }
        if !self.program_ready {
            self.select_exact()?;
        }
        let (from, to) = (self.current, 1 - self.current);
        // z is taken out for the step, which reads the rest of the stepper.
        let mut z = std::mem::take(&mut self.z);
        let lanes = z.as_chunks_mut::<1>().0;
        let program = self.program();
        let maps = [&program.step[from], &program.output[from]].map(Sparse::view);
        self.advance(lanes, &self.shafts, &self.rings, maps, whole as isize, from);
        let kept = self.lashes.iter().all(|&t| {
            let relative = relative_speed(&self.net.twists[t], |slot| z[self.speed_at[to][slot]]);
            let (before, after) = (z[self.twist_at[from][t]], z[self.twist_at[to][t]]);
            lash_kept(&self.net.twists[t], self.modes[t], before, after, relative)
        });
        self.z = z;
        if kept {
            self.current = to;
            self.position = whole + 1.0;
        }
        Ok(kept)
    }

    /// The arithmetic of the exact step from whole step `whole` in each of L lanes (designs of
    /// this stepper's structure, see [`super::lanes`]), from frame `from` of `z` into the other:
    /// the input torque (the same in every lane) and the waves arriving from `rings` (of
    /// `shafts`) written in, then the maps of the states and of the algebraic speeds applied.
    /// `whole` is an index, as the waves' samples are counted: its conversion to the input's
    /// position is one instruction, one from a position to it several.
    #[inline(always)]
    pub fn advance<const L: usize>(
        &self,
        z: &mut [[f64; L]],
        shafts: &Shafts<L>,
        rings: &[Ring<L>],
        [step, output]: [MapView<'_, L>; 2],
        whole: isize,
        from: usize,
    ) {
        let to = 1 - from;
        let torques = self.input_torques(whole as f64);
        let places = &self.step_places[from];
        for (place, torque) in places.torque.into_iter().zip(torques) {
            z[place] = [torque; L];
        }
        shafts.read_arrivals(z, rings, whole, to);
        // The states, and the algebraic speeds of blocks with states, which follow them.
        step.apply(z, places.states);
        output.apply(z, places.algebraic);
    }

    /// The input torque at the start, middle and end of the step from whole step `whole`,
    /// sampled just inside the step at both ends (as in the reference), so that a pulse edge on
    /// a step boundary is integrated exactly.
    #[inline(always)]
    fn input_torques(&self, whole: f64) -> [f64; 3] {
        let (h, input) = (self.step, &self.driveline.spec.input);
        // Most steps lie clear of the pulse or on its flat top, where the samples are 0 or the
        // torque itself, as `torque_at` gives them (the margin keeps rounding out of it).
        let margin = 1e-6;
        let [start, top, fall, end] = self.corners;
        if whole + 1.0 < start - margin || whole > end + margin {
            return [0.0; 3];
        }
        if whole > top + margin && whole + 1.0 < fall - margin {
            return [input.torque; 3];
        }
        let (t0, inside) = (whole * h, 1e-9 * h);
        [
            input.torque_at(t0 + inside),
            input.torque_at(t0 + 0.5 * h),
            input.torque_at(t0 + h - inside),
        ]
    }

    /// A corner of the input torque inside the step from whole step `whole`.
    pub fn corner_inside(&self, whole: f64) -> Option<f64> {
        // Most steps lie wholly after the input's end or before its start (the corners ascend).
        if self.corners[3] <= whole + 1e-9 || self.corners[0] >= whole + 1.0 - 1e-9 {
            return None;
        }
        self.corners
            .iter()
            .copied()
            .find(|&p| p > whole + 1e-9 && p < whole + 1.0 - 1e-9)
    }

    /// Picks every block's exact step for the lash modes `modes`, computing those not met yet,
    /// and stacks them.
    pub fn select_exact(&mut self) -> Result<(), Fault> {
        if let Some(known) = self.programs.iter().position(|(m, _)| *m == self.modes) {
            self.program = known;
            self.program_ready = true;
            return Ok(());
        }
        let mut current = Vec::with_capacity(self.layouts.len());
        for (b, layout) in self.layouts.iter().enumerate() {
            let key = self.net.exact_key(b, &self.modes);
            let known = self.exact[b].iter().position(|(k, _)| *k == key);
            current.push(match known {
                Some(i) => i,
                None => {
                    let block = &self.net.blocks[b];
                    let discrete = layout.discretise(
                        &self.net,
                        block.start,
                        block.len,
                        &self.modes,
                        self.step,
                    )?;
                    self.exact[b].push((key, discrete));
                    self.exact[b].len() - 1
                }
            });
        }
        let frame = self.frame;
        let blocks: Vec<(&Layout, &Discrete)> = (self.layouts.iter().zip(&self.exact))
            .zip(&current)
            .map(|((layout, exact), &index)| (layout, &exact[index].1))
            .collect();
        // The states, and under them the algebraic speeds of blocks with states.
        let step = [0, 1].map(|f| {
            let mut parts = Vec::with_capacity(2 * blocks.len());
            for &(layout, discrete) in &blocks {
                parts.push((&discrete.step[f], layout.offset));
                if layout.states() > 0 {
                    let row = frame.states + layout.algebraic_offset;
                    parts.push((&discrete.output[f], row));
                }
            }
            let rows = frame.states + frame.stepped_algebraic;
            Sparse::stack(&parts, rows, |p| frame.order(p, f))
        });
        // The algebraic speeds of blocks without states, from their inputs at the step's end.
        let output = [0, 1].map(|f| {
            let parts: Vec<_> = (blocks.iter())
                .filter(|(layout, _)| layout.states() == 0)
                .map(|&(layout, discrete)| {
                    let row = layout.algebraic_offset - frame.stepped_algebraic;
                    (&discrete.output[f], row)
                })
                .collect();
            let rows = frame.algebraic - frame.stepped_algebraic;
            Sparse::stack(&parts, rows, |p| frame.order(p, f))
        });
        self.programs
            .push((self.modes.clone(), Program { step, output }));
        self.program = self.programs.len() - 1;
        self.program_ready = true;
        Ok(())
    }

    /// The exact step in the current lash modes, once [`Stepper::select_exact`] has picked it.
    pub fn program(&self) -> &Program {
        &self.programs[self.program].1
    }

    /// Advances `state` (the current whole step, with its net torques) by one step in
    /// trapezoidal sub-steps, one ending on a corner of the input torque inside the step.
    /// The states are boxed so that accepting a trial is a swap of two pointers.
    pub fn substeps(
        &mut self,
        state: &mut Box<State>,
        work: &mut [Box<State>; 2],
    ) -> Result<(), Fault> {
        let [a, b] = work;
        let whole = state.position;
        let corner = self.corner_inside(whole);
        for j in 1..=SUBSTEPS {
            let end = whole + j as f64 / SUBSTEPS as f64;
            if let Some(p) = corner.filter(|&p| p > state.position && p < end) {
                self.substep(state, p, false, [a, b])?;
            }
            let cached = (end - state.position) * SUBSTEPS as f64 > 1.0 - 1e-9;
            self.substep(state, end, cached, [a, b])?;
        }
        Ok(())
    }

    /// Advances `state` to fractional step index `end` by one trapezoidal sub-step (`whole`: a
    /// full sub-step, with the pre-inverted matrices), stepping to every lash contact change.
    fn substep(
        &mut self,
        state: &mut Box<State>,
        end: f64,
        whole: bool,
        work: [&mut Box<State>; 2],
    ) -> Result<(), Fault> {
        let [trial, middle] = work;
        for event in 0..=EVENTS_PER_STEP {
            self.solve(state, trial, end, whole && event == 0)?;
            let crossing = (event < EVENTS_PER_STEP)
                .then(|| self.first_contact_change(state, trial))
                .flatten();
            let Some((mut fraction, t, flank)) = crossing else {
                std::mem::swap(state, trial);
                return Ok(());
            };
            // Regula falsi on the twist at the end of a partial step.
            let span = end - state.position;
            let (mut lo, mut g_lo) = (0.0, state.twist[t] - flank);
            let (mut hi, mut g_hi) = (1.0, trial.twist[t] - flank);
            for attempt in 0..=EVENT_ITERATIONS {
                self.solve(state, middle, state.position + fraction * span, false)?;
                let g = middle.twist[t] - flank;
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
            std::mem::swap(state, middle);
        }
        unreachable!("the last event pass accepts its trial")
    }

    /// The earliest fraction of the step from `a` to `b` at which a lash twist crosses a flank
    /// (linear in the twist), with the twist and the flank.
    fn first_contact_change(&self, a: &State, b: &State) -> Option<(f64, usize, f64)> {
        let mut earliest: Option<(f64, usize, f64)> = None;
        for (t, twist) in self.net.twists.iter().enumerate() {
            if twist.gap == 0.0 {
                continue;
            }
            let Some((fraction, flank)) =
                crate::lash::flank_crossing(twist.gap, a.twist[t], b.twist[t])
            else {
                continue;
            };
            if earliest.is_none_or(|(e, _, _)| fraction < e) {
                earliest = Some((fraction, t, flank));
            }
        }
        earliest
    }

    /// One trapezoidal step from `from` to fractional step index `end`, into `to`. `cached`: a
    /// whole sub-step (uses the pre-inverted matrices).
    fn solve(&mut self, from: &State, to: &mut State, end: f64, cached: bool) -> Result<(), Fault> {
        let dt = if cached {
            self.step / SUBSTEPS as f64
        } else {
            (end - from.position) * self.step
        };
        let driveline = self.driveline;
        let input = &driveline.spec.input;
        let t0 = from.position * self.step;
        let inside = 1e-9 * dt;
        // The input is sampled just inside the step at both ends (as in the reference), so that
        // a pulse edge on a step boundary is integrated exactly.
        let (u0, u1) = (
            input.torque_at(t0 + inside),
            input.torque_at(end * self.step - inside),
        );
        for (s, line) in self.net.lines.iter().enumerate() {
            let back = end - line.delay_steps;
            let k = back.floor();
            let stencil = Stencil::new(k as isize - 2, lagrange6(back - k));
            let [[at_right], [at_left]] = self.rings[s].read(0, &stencil);
            to.arriving[s] = (at_right, at_left);
        }
        to.position = end;
        to.mode.copy_from_slice(&from.mode);
        let n = self.net.unknowns;
        for iteration in 0.. {
            let net = &self.net;
            let rhs = &mut self.rhs;
            for (i, rhs) in rhs.iter_mut().enumerate().take(n) {
                // Inertias carry their trapezoidal history; massless and held groups balance
                // their torques at the step's end.
                *rhs = if net.inertia[i] > 0.0 {
                    2.0 * net.inertia[i] / dt * from.speed[i] + from.load[i]
                } else {
                    0.0
                };
            }
            rhs[n] = 0.0;
            let (slot, ratio) = net.input;
            rhs[slot] += ratio * if net.inertia[slot] > 0.0 { u0 + u1 } else { u1 };
            for (t, twist) in net.twists.iter().enumerate() {
                let (history, _) = twist.companion(to.mode[t], dt, from.twist[t], from.relative[t]);
                rhs[twist.left] -= twist.left_ratio * history;
                rhs[twist.right] += twist.right_ratio * history;
            }
            for (line, &(at_right, at_left)) in net.lines.iter().zip(&to.arriving) {
                rhs[line.left] -= line.left_ratio * at_left;
                rhs[line.right] += line.right_ratio * at_right;
            }
            for b in 0..self.net.blocks.len() {
                let (start, len) = (self.net.blocks[b].start, self.net.blocks[b].len);
                let rhs = &mut self.rhs[start..start + len];
                if cached {
                    let inverse = self.net.inverse(b, dt, &to.mode)?;
                    for i in 0..len {
                        let row = &inverse[i * len..(i + 1) * len];
                        to.speed[start + i] = row.iter().zip(rhs.iter()).map(|(m, r)| m * r).sum();
                    }
                } else {
                    self.net.solve(b, dt, &to.mode, rhs)?;
                    to.speed[start..start + len].copy_from_slice(rhs);
                }
            }
            let net = &self.net;
            to.speed[n] = 0.0;
            let mut settled = true;
            for (t, twist) in net.twists.iter().enumerate() {
                let rel = twist.left_ratio * to.speed[twist.left]
                    - twist.right_ratio * to.speed[twist.right];
                let phi = from.twist[t] + 0.5 * dt * (from.relative[t] + rel);
                let (history, conductance) =
                    twist.companion(to.mode[t], dt, from.twist[t], from.relative[t]);
                to.relative[t] = rel;
                to.twist[t] = phi;
                to.torque[t] = history + conductance * rel;
                if twist.gap > 0.0 {
                    let law = twist.mode_at(phi, rel);
                    if law != to.mode[t] {
                        let exact =
                            lash::torque(twist.gap, twist.stiffness, twist.damping, phi, rel);
                        let tolerance = KINK_TOLERANCE * twist.stiffness * (twist.gap + phi.abs());
                        if iteration < MODE_ITERATIONS / 2
                            || (to.torque[t] - exact).abs() > tolerance
                        {
                            settled = false;
                            to.mode[t] = law;
                        }
                    }
                }
            }
            if settled {
                break;
            }
            if iteration == MODE_ITERATIONS {
                return Err(Fault::Modes);
            }
        }
        self.loads(to);
        Ok(())
    }

    /// The net torque of couplings and damping on every unknown (the input left out), which the
    /// exact steps do not need: for the trapezoidal sub-steps and the accelerations written out.
    pub fn loads(&self, to: &mut State) {
        let net = &self.net;
        for i in 0..=net.unknowns {
            to.load[i] = -net.damping.get(i).copied().unwrap_or(0.0) * to.speed[i];
        }
        for (t, twist) in net.twists.iter().enumerate() {
            to.load[twist.left] -= twist.left_ratio * to.torque[t];
            to.load[twist.right] += twist.right_ratio * to.torque[t];
        }
        for (line, &(at_right, at_left)) in net.lines.iter().zip(&to.arriving) {
            let w_left = line.left_ratio * to.speed[line.left];
            let w_right = line.right_ratio * to.speed[line.right];
            to.load[line.left] -= line.left_ratio * (at_left + line.impedance * w_left);
            to.load[line.right] += line.right_ratio * (at_right - line.impedance * w_right);
        }
    }

    /// Torques at the (left, right) end of line `s` in the sign convention of the trace: into
    /// the shaft at its left end, out of it at its right end.
    pub fn line_torques(&self, s: usize, at: &State) -> (f64, f64) {
        let line = &self.net.lines[s];
        let (at_right, at_left) = at.arriving[s];
        let w_left = line.left_ratio * at.speed[line.left];
        let w_right = line.right_ratio * at.speed[line.right];
        (
            at_left + line.impedance * w_left,
            at_right - line.impedance * w_right,
        )
    }

    /// Kinetic energy of the inertial groups, elastic energy of springs and lashes, and the energy
    /// of the waves in transit (as the reference solver counts them), at whole step `n`.
    pub fn stored_energy(&self, n: usize, at: &State) -> f64 {
        let net = &self.net;
        let mut energy = 0.0;
        for i in 0..net.unknowns {
            energy += 0.5 * net.inertia[i] * at.speed[i] * at.speed[i];
        }
        for (t, twist) in net.twists.iter().enumerate() {
            energy += if twist.gap > 0.0 {
                lash::energy(twist.gap, twist.stiffness, at.twist[t])
            } else {
                0.5 * twist.stiffness * at.twist[t] * at.twist[t]
            };
        }
        for (s, line) in net.lines.iter().enumerate() {
            let ring = &self.rings[s];
            let flux = |a: f64, b: f64| (a * a + b * b) / (4.0 * line.impedance);
            let at_sample = |i: usize| {
                let [[left], [right]] = ring.sample(i);
                flux(left, right)
            };
            let start = n as f64 - line.delay_steps;
            let first_whole = start.ceil().max(0.0) as usize;
            let mut sum = 0.0;
            if start > 0.0 {
                let (a, b) = at.arriving[s];
                sum += 0.5 * (flux(a, b) + at_sample(first_whole)) * (first_whole as f64 - start);
            }
            for i in first_whole..n {
                sum += 0.5 * (at_sample(i) + at_sample(i + 1));
            }
            energy += sum * self.step;
        }
        energy
    }
}
