//! Exact steps of a block's linear dynamics between lash events: the matrix exponential of the
//! lumped system with the arriving waves and the input torque held as the quadratic through
//! their values at the step's start, middle and end.
//!
//! With the lash modes fixed, a block is linear: x' = A x + B u, with x the speeds of its
//! inertial groups and the twists of its springs and lashes, u = (1, input torque, arriving
//! waves), and the speeds of its massless and held groups an affine function C x + D u (their
//! torque balance, solved once). Over one step x(h) = Phi x(0) + G0 u(0) + Gm u(h/2) + G1 u(h)
//! with the weights computed once per lash mode from one exponential of an augmented matrix, and
//! the massless speeds at the step's end y = C x(h) + D u(h) from the same start, middle and end
//! (so that one product gives both). Unlike
//! the trapezoidal rule this does not warp the frequencies of the lumped modes; the only
//! approximations left are the wave interpolation and the quadratic hold of the inputs.

use super::network::{Mode, Network, Singular};

/// An input of a block: the constant 1 (flank offsets), the input torque, or a wave arriving
/// at a line end.
#[derive(Clone, Copy, Debug)]
pub(super) enum Input {
    One,
    Torque,
    /// Line index, and whether the wave arrives at its left end (else its right end).
    Arrival(usize, bool),
}

/// One block's layout: which unknowns are states, which are solved from a balance, which twists
/// and inputs it has.
pub(super) struct Layout {
    pub inertial: Vec<usize>,
    pub algebraic: Vec<usize>,
    pub twists: Vec<usize>,
    pub inputs: Vec<Input>,
    /// Each input's place among all blocks' inputs at one instant: 0 the constant, 1 the input
    /// torque, 2 + 2 s and 3 + 2 s the waves arriving at the right and left ends of line s.
    pub columns: Vec<usize>,
    /// Where the block's states and its algebraic speeds start among all blocks'.
    pub offset: usize,
    pub algebraic_offset: usize,
    pub frame: Frame,
}

/// The layout of the exact steps' vector z: two frames of a whole step, each
/// [states of all blocks | algebraic speeds of all blocks | inputs], then the inputs at the middle
/// of a step and a zero (the ground's speed). Each instant's inputs are laid out as
/// [`Layout::columns`] numbers them. A step reads the frame of its start and writes the other,
/// which then holds its end: the start is kept until the step is accepted, and the inputs at the
/// end of one step are those at the start of the next without a copy.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Frame {
    pub states: usize,
    pub algebraic: usize,
    /// How many of the algebraic speeds belong to blocks with states: they come first, so that
    /// the step's map computes them in the rows after the states'.
    pub stepped_algebraic: usize,
    /// Inputs at one instant.
    pub width: usize,
}

impl Frame {
    /// The length of one frame.
    pub fn len(&self) -> usize {
        self.states + self.algebraic + self.width
    }

    /// Place of state `k` in frame `f` (0 or 1).
    pub fn state(&self, f: usize, k: usize) -> usize {
        f * self.len() + k
    }

    pub fn algebraic(&self, f: usize, k: usize) -> usize {
        f * self.len() + self.states + k
    }

    /// Place of input `j` of frame `f`'s instant.
    pub fn input(&self, f: usize, j: usize) -> usize {
        f * self.len() + self.states + self.algebraic + j
    }

    /// Place of input `j` at the middle of the step.
    pub fn middle(&self, j: usize) -> usize {
        2 * self.len() + j
    }

    /// The one place of the constant 1 that every instant's maps read: outside both frames, so
    /// that a step from either frame reads it at the same place.
    pub fn one(&self) -> usize {
        self.middle(0)
    }

    /// The place that `place` of a step from frame `from` would have in a step from frame 0: the
    /// two frames swapped for a step from frame 1, the rest kept. The maps' columns are ordered
    /// by it, so that a step adds its products in the same order from either frame and gives
    /// the same bits wherever it starts (as several designs stepped together must, see
    /// [`super::lanes`]).
    pub fn canonical(&self, place: usize, from: usize) -> usize {
        let len = self.len();
        match (from, place / len) {
            (1, 0) => place + len,
            (1, 1) => place - len,
            _ => place,
        }
    }

    /// The key that orders the columns of a step's maps from frame `from`: the
    /// [`Frame::canonical`] place, but the states of the step's start after everything else,
    /// so that a row's sum adds the inputs (known before the step) first and the chain of
    /// additions from one step's states to the next is only as long as the states' columns.
    pub fn order(&self, place: usize, from: usize) -> usize {
        let canonical = self.canonical(place, from);
        if canonical < self.states {
            canonical + self.size()
        } else {
            canonical
        }
    }

    pub fn zero(&self) -> usize {
        2 * self.len() + self.width
    }

    /// The length of z.
    pub fn size(&self) -> usize {
        self.zero() + 1
    }
}

/// The step of a block in one lash mode, as maps within z (see [`Frame`]), one per frame that
/// the step starts from.
#[derive(Default)]
pub(super) struct Discrete {
    /// The block's states at the step's end from its states and inputs at the start, middle and
    /// end: x(h) = Phi x(0) + G0 u(0) + Gm u(h/2) + G1 u(h).
    pub step: [Sparse; 2],
    /// The block's algebraic speeds at the step's end, y = C x(h) + D u(h). For a block with
    /// states, from the same columns as `step` (C Phi, C G0, C Gm, C G1 + D), so that stacked
    /// under the states' rows they come from the same gather and the same product; for one
    /// without, from its inputs at the end (D u(h)).
    pub output: [Sparse; 2],
}

/// The exact step of every block in one set of lash modes, stacked: per frame a step starts
/// from, the map of the states and of the algebraic speeds of blocks with states (rows from
/// `Frame::state(to, 0)`), and the map of the other algebraic speeds.
#[derive(Default)]
pub(super) struct Program {
    pub step: [Sparse; 2],
    pub output: [Sparse; 2],
}

impl Layout {
    /// The layouts of every block of the network, their states placed one after another.
    pub fn of_network(net: &Network) -> Vec<Layout> {
        let mut layouts: Vec<Layout> = (0..net.blocks.len())
            .map(|b| Layout::of_block(net, b))
            .collect();
        let mut offset = 0;
        for layout in &mut layouts {
            layout.offset = offset;
            offset += layout.states();
        }
        // The algebraic speeds of blocks with states first: the step's map computes them with
        // the states, in rows that follow the states' (see [`Discrete::output`]).
        let (mut algebraic_offset, mut stepped_algebraic) = (0, 0);
        for stateful in [true, false] {
            for layout in layouts.iter_mut().filter(|l| (l.states() > 0) == stateful) {
                layout.algebraic_offset = algebraic_offset;
                algebraic_offset += layout.algebraic.len();
            }
            if stateful {
                stepped_algebraic = algebraic_offset;
            }
        }
        let frame = Frame {
            states: offset,
            algebraic: algebraic_offset,
            stepped_algebraic,
            width: 2 + 2 * net.lines.len(),
        };
        for layout in &mut layouts {
            layout.frame = frame;
        }
        layouts
    }

    fn of_block(net: &Network, block: usize) -> Self {
        let b = &net.blocks[block];
        let inside = |slot: usize| slot >= b.start && slot < b.start + b.len;
        let (inertial, algebraic) = (b.start..b.start + b.len).partition(|&i| net.inertia[i] > 0.0);
        let twists = (0..net.twists.len())
            .filter(|&t| inside(net.twists[t].left) || inside(net.twists[t].right))
            .collect();
        let mut inputs = vec![Input::One];
        if inside(net.input.0) {
            inputs.push(Input::Torque);
        }
        for (s, line) in net.lines.iter().enumerate() {
            if inside(line.left) {
                inputs.push(Input::Arrival(s, true));
            }
            if inside(line.right) {
                inputs.push(Input::Arrival(s, false));
            }
        }
        let columns = inputs
            .iter()
            .map(|input| match *input {
                Input::One => 0,
                Input::Torque => 1,
                Input::Arrival(s, left) => 2 + 2 * s + usize::from(left),
            })
            .collect();
        Layout {
            inertial,
            algebraic,
            twists,
            inputs,
            columns,
            offset: 0,
            algebraic_offset: 0,
            frame: Frame::default(),
        }
    }

    /// The place in z of entry `c` of the block's [states; inputs at the start; middle; end]
    /// for a step from frame `f`.
    fn step_place(&self, c: usize, f: usize) -> usize {
        let (nx, nu) = (self.states(), self.inputs.len());
        if c < nx {
            return self.frame.state(f, self.offset + c);
        }
        let (instant, j) = ((c - nx) / nu, self.columns[(c - nx) % nu]);
        // The constant is 1 at every instant: one place serves all three, so that its three
        // columns are added into one.
        if j == 0 {
            return self.frame.one();
        }
        match instant {
            0 => self.frame.input(f, j),
            1 => self.frame.middle(j),
            _ => self.frame.input(1 - f, j),
        }
    }

    /// The place in z of entry `c` of the block's [states; inputs] at the end of a step from
    /// frame `f`.
    fn output_place(&self, c: usize, f: usize) -> usize {
        let nx = self.states();
        if c < nx {
            self.frame.state(1 - f, self.offset + c)
        } else if self.columns[c - nx] == 0 {
            self.frame.one()
        } else {
            self.frame.input(1 - f, self.columns[c - nx])
        }
    }

    pub fn states(&self) -> usize {
        self.inertial.len() + self.twists.len()
    }

    /// The discrete step over `h` of the block's unknowns `start ..` in lash modes `modes`.
    pub fn discretise(
        &self,
        net: &Network,
        start: usize,
        len: usize,
        modes: &[Mode],
        h: f64,
    ) -> Result<Discrete, Singular> {
        let (nx, nu) = (self.states(), self.inputs.len());
        let ni = self.inertial.len();
        // Net torque on every unknown of the block: F = Fv v + Fx x + Fu u (twists in x).
        let mut fv = vec![0.0; len * len];
        let mut fx = vec![0.0; len * nx];
        let mut fu = vec![0.0; len * nu];
        let local = |slot: usize| (slot >= start && slot < start + len).then(|| slot - start);
        for i in 0..len {
            fv[i * len + i] -= net.damping[start + i];
        }
        for (k, &t) in self.twists.iter().enumerate() {
            let twist = &net.twists[t];
            let (stiff, damp, flank) = match modes[t] {
                Mode::Open => (0.0, 0.0, 0.0),
                Mode::Linear { drive } => (twist.stiffness, twist.damping, twist.flank(drive)),
                Mode::Capped { drive } => (2.0 * twist.stiffness, 0.0, twist.flank(drive)),
            };
            let (a, b) = (local(twist.left), local(twist.right));
            let (ra, rb) = (twist.left_ratio, twist.right_ratio);
            // T = stiff (phi - flank) + damp (ra v_a - rb v_b); -ra T on a, +rb T on b.
            for (end, sign, r) in [(a, -1.0, ra), (b, 1.0, rb)] {
                let Some(e) = end else { continue };
                fx[e * nx + ni + k] += sign * r * stiff;
                fu[e * nu] -= sign * r * stiff * flank;
                if let Some(a) = a {
                    fv[e * len + a] += sign * r * damp * ra;
                }
                if let Some(b) = b {
                    fv[e * len + b] -= sign * r * damp * rb;
                }
            }
        }
        for (j, input) in self.inputs.iter().enumerate() {
            match *input {
                Input::One => {}
                Input::Torque => {
                    let (slot, ratio) = net.input;
                    fu[(slot - start) * nu + j] += ratio;
                }
                Input::Arrival(s, left) => {
                    let line = &net.lines[s];
                    let (slot, r, sign) = if left {
                        (line.left, line.left_ratio, -1.0)
                    } else {
                        (line.right, line.right_ratio, 1.0)
                    };
                    let e = slot - start;
                    fu[e * nu + j] += sign * r;
                    fv[e * len + e] -= line.impedance * r * r;
                }
            }
        }
        // Speeds of all unknowns as v = S x + Q u: inertial ones are states, algebraic ones
        // solve F_A = 0.
        let mut s = vec![0.0; len * nx];
        let mut q = vec![0.0; len * nu];
        for (k, &i) in self.inertial.iter().enumerate() {
            s[(i - start) * nx + k] = 1.0;
        }
        let na = self.algebraic.len();
        let mut output = vec![0.0; na * (nx + nu)];
        if na > 0 {
            let rows: Vec<usize> = self.algebraic.iter().map(|&i| i - start).collect();
            let mut faa = vec![0.0; na * na];
            for (p, &r) in rows.iter().enumerate() {
                for (c, &col) in rows.iter().enumerate() {
                    faa[p * na + c] = fv[r * len + col];
                }
            }
            let inverse = super::network::invert(faa, na)?;
            // F_A as a function of [x; u] with the algebraic speeds at zero.
            let known = |row: usize, col: usize| {
                if col < ni {
                    fv[row * len + (self.inertial[col] - start)]
                } else if col < nx {
                    fx[row * nx + col]
                } else {
                    fu[row * nu + (col - nx)]
                }
            };
            for p in 0..na {
                for col in 0..nx + nu {
                    output[p * (nx + nu) + col] = -rows
                        .iter()
                        .enumerate()
                        .map(|(c, &rc)| inverse[p * na + c] * known(rc, col))
                        .sum::<f64>();
                }
            }
            for (p, &r) in rows.iter().enumerate() {
                let row = &output[p * (nx + nu)..(p + 1) * (nx + nu)];
                s[r * nx..(r + 1) * nx].copy_from_slice(&row[..nx]);
                q[r * nu..(r + 1) * nu].copy_from_slice(&row[nx..]);
            }
        }
        // x' = A x + B u.
        let mut a = vec![0.0; nx * nx];
        let mut b = vec![0.0; nx * nu];
        for (k, &i) in self.inertial.iter().enumerate() {
            let row = i - start;
            let inertia = net.inertia[i];
            for col in 0..nx {
                let mut f = fx[row * nx + col];
                for e in 0..len {
                    f += fv[row * len + e] * s[e * nx + col];
                }
                a[k * nx + col] = f / inertia;
            }
            for col in 0..nu {
                let mut f = fu[row * nu + col];
                for e in 0..len {
                    f += fv[row * len + e] * q[e * nu + col];
                }
                b[k * nu + col] = f / inertia;
            }
        }
        for (k, &t) in self.twists.iter().enumerate() {
            let twist = &net.twists[t];
            let row = ni + k;
            for (end, sign, r) in [
                (local(twist.left), 1.0, twist.left_ratio),
                (local(twist.right), -1.0, twist.right_ratio),
            ] {
                let Some(e) = end else { continue };
                for col in 0..nx {
                    a[row * nx + col] += sign * r * s[e * nx + col];
                }
                for col in 0..nu {
                    b[row * nu + col] += sign * r * q[e * nu + col];
                }
            }
        }
        // exp of [[A h, B h, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]] holds
        // Gamma_k = int_0^h e^{A (h - s)} B s^k / k! ds, scaled by h^k, in its top row.
        let m = nx + 3 * nu;
        let e = hold_exponential(&a, &b, h, nx, nu);
        // With tau = s / h: x(h) = Phi x0 + h (Gamma0' p0 + Gamma1' p1 + Gamma2' p2) where the
        // hold is u = p0 + p1 tau + p2 tau^2, and Gamma_k' = e's blocks (already carrying h).
        // Through u0, um, u1 at tau = 0, 1/2, 1: p0 = u0, p1 = -3 u0 + 4 um - u1,
        // p2 = 2 u0 - 4 um + 2 u1, and the tau^2 term's block is Gamma2' x 2.
        let mut step = vec![0.0; nx * (nx + 3 * nu)];
        let width = nx + 3 * nu;
        for r in 0..nx {
            for c in 0..nx {
                step[r * width + c] = e[r * m + c];
            }
            for c in 0..nu {
                let g0 = e[r * m + nx + c];
                let g1 = e[r * m + nx + nu + c];
                let g2 = 2.0 * e[r * m + nx + 2 * nu + c];
                step[r * width + nx + c] = g0 - 3.0 * g1 + 2.0 * g2;
                step[r * width + nx + nu + c] = 4.0 * g1 - 4.0 * g2;
                step[r * width + nx + 2 * nu + c] = -g1 + 2.0 * g2;
            }
        }
        let na = self.algebraic.len();
        let step_from = |f: usize| {
            Sparse::new(
                nx,
                width,
                |r, c| step[r * width + c],
                |c| self.step_place(c, f),
            )
        };
        // y = C x(h) + D u(h) over the step's columns (a block without states has only D).
        let mut through_step = vec![0.0; if nx > 0 { na * width } else { 0 }];
        for (p, row) in through_step.chunks_exact_mut(width.max(1)).enumerate() {
            let c_row = &output[p * (nx + nu)..][..nx + nu];
            for (col, entry) in row.iter_mut().enumerate() {
                *entry = (0..nx).map(|k| c_row[k] * step[k * width + col]).sum();
            }
            for j in 0..nu {
                row[nx + 2 * nu + j] += c_row[nx + j];
            }
        }
        let output_from = |f: usize| {
            if nx == 0 {
                Sparse::new(
                    na,
                    nu,
                    |r, c| output[r * nu + c],
                    |c| self.output_place(c, f),
                )
            } else {
                Sparse::new(
                    na,
                    width,
                    |r, c| through_step[r * width + c],
                    |c| self.step_place(c, f),
                )
            }
        };
        Ok(Discrete {
            step: [step_from(0), step_from(1)],
            output: [output_from(0), output_from(1)],
        })
    }
}

/// A linear map y = M z[places], column-major, for a product that runs down contiguous columns
/// with its sums in registers.
///
/// Every column the block's structure has is kept, zero or not: the places then depend only on
/// the chain's structure, not on the lash modes or the design's values, so that several designs
/// of one chain can share them when stepped together ([`super::lanes`]).
#[derive(Default)]
pub(super) struct Sparse {
    pub rows: usize,
    pub places: Places,
    pub columns: Vec<f64>,
}

/// The places in z that a map reads, and a bound on them found once when they are built: a
/// product that finds z at least that long reads them without a bounds check each (5 % of
/// the instructions of a step alone otherwise).
#[derive(Clone, Default, PartialEq)]
pub(super) struct Places {
    list: Vec<usize>,
    /// One more than the largest place (0 for none).
    reach: usize,
}

impl Places {
    pub fn new(list: Vec<usize>) -> Self {
        let reach = list.iter().max().map_or(0, |&p| p + 1);
        Places { list, reach }
    }
}

impl std::ops::Deref for Places {
    type Target = [usize];

    fn deref(&self) -> &[usize] {
        &self.list
    }
}

impl Sparse {
    /// The columns `c < cols` of the dense `rows` x `cols` matrix `at(r, c)`, each to multiply
    /// z[place(c)] (none if there are no rows); columns of one place are added into one.
    fn new(
        rows: usize,
        cols: usize,
        at: impl Fn(usize, usize) -> f64,
        place: impl Fn(usize) -> usize,
    ) -> Self {
        // Room for every column up front: a map is built once per lash mode, but column by
        // column the Vecs would grow several times each.
        let (mut places, mut columns) = (Vec::with_capacity(cols), Vec::with_capacity(rows * cols));
        // A map of no rows (a block of massless groups only has no states) reads nothing.
        for c in (0..cols).filter(|_| rows > 0) {
            let p = place(c);
            match places.iter().position(|&q| q == p) {
                Some(k) => {
                    let column = &mut columns[k * rows..(k + 1) * rows];
                    column
                        .iter_mut()
                        .enumerate()
                        .for_each(|(r, m)| *m += at(r, c));
                }
                None => {
                    places.push(p);
                    columns.extend((0..rows).map(|r| at(r, c)));
                }
            }
        }
        Sparse {
            rows,
            places: Places::new(places),
            columns,
        }
    }

    /// The maps `parts` stacked, each with its rows starting at the given row: one map that
    /// serves several blocks at once (their places are merged into shared columns), its columns
    /// in the order of `key(place)` (see [`Frame::canonical`]).
    pub fn stack(parts: &[(&Sparse, usize)], rows: usize, key: impl Fn(usize) -> usize) -> Sparse {
        let mut places = Vec::with_capacity(parts.iter().map(|(part, _)| part.places.len()).sum());
        places.extend(
            parts
                .iter()
                .flat_map(|(part, _)| part.places.iter().copied()),
        );
        places.sort_unstable_by_key(|&p| key(p));
        places.dedup();
        let mut columns = vec![0.0; places.len() * rows];
        for (part, first_row) in parts {
            for (column, place) in part
                .columns
                .chunks_exact(part.rows.max(1))
                .zip(part.places.iter())
            {
                let c = places
                    .iter()
                    .position(|p| p == place)
                    .expect("merged above");
                columns[c * rows + first_row..][..part.rows].copy_from_slice(column);
            }
        }
        Sparse {
            rows,
            places: Places::new(places),
            columns,
        }
    }

    /// The map as one lane of [`MapView`].
    pub fn view(&self) -> MapView<'_, 1> {
        MapView {
            rows: self.rows,
            places: &self.places,
            columns: self.columns.as_chunks::<1>().0,
        }
    }
}

/// A map of the exact step in each of L lanes, as [`product`] applies it: one design's
/// ([`Sparse::view`]) or several designs' side by side.
#[derive(Clone, Copy)]
pub(super) struct MapView<'a, const L: usize> {
    pub rows: usize,
    pub places: &'a Places,
    pub columns: &'a [[f64; L]],
}

impl<const L: usize> MapView<'_, L> {
    /// z[out ..][..rows] = M z[places] (the places read before anything is written).
    #[inline(always)]
    pub fn apply(&self, z: &mut [[f64; L]], out: usize) {
        product(self.rows, self.places, self.columns, z, out);
    }
}

/// z[out ..][..rows] = M z[places] in each of L lanes, lane l of every entry of M multiplying
/// lane l of z: the one product of the exact step, for one design (L = 1) or several stepped
/// together, so that a design gives the same bits either way.
#[inline(always)]
fn product<const L: usize>(
    rows: usize,
    places: &Places,
    columns: &[[f64; L]],
    z: &mut [[f64; L]],
    out: usize,
) {
    // A fixed row count lets the compiler keep the sums in registers; paper-like drivelines
    // compile to a handful of states.
    match rows {
        0 => {}
        1 => product_fixed::<1, L>(places, columns, z, out),
        2 => product_fixed::<2, L>(places, columns, z, out),
        3 => product_fixed::<3, L>(places, columns, z, out),
        4 => product_fixed::<4, L>(places, columns, z, out),
        5 => product_fixed::<5, L>(places, columns, z, out),
        6 => product_fixed::<6, L>(places, columns, z, out),
        7 => product_fixed::<7, L>(places, columns, z, out),
        8 => product_fixed::<8, L>(places, columns, z, out),
        9 => product_fixed::<9, L>(places, columns, z, out),
        10 => product_fixed::<10, L>(places, columns, z, out),
        11 => product_fixed::<11, L>(places, columns, z, out),
        12 => product_fixed::<12, L>(places, columns, z, out),
        rows => {
            let mut y = vec![[0.0; L]; rows];
            for (column, &p) in columns.chunks_exact(rows).zip(places.iter()) {
                let v = z[p];
                for (y, m) in y.iter_mut().zip(column) {
                    for l in 0..L {
                        y[l] += m[l] * v[l];
                    }
                }
            }
            z[out..out + rows].copy_from_slice(&y);
        }
    }
}

#[inline(always)]
fn product_fixed<const R: usize, const L: usize>(
    places: &Places,
    columns: &[[f64; L]],
    z: &mut [[f64; L]],
    out: usize,
) {
    assert!(places.reach <= z.len(), "every place in z");
    let (columns, _) = columns.as_chunks::<R>();
    // Two partial sums: each column's additions wait only on the column before the last.
    let (mut even, mut odd) = ([[0.0; L]; R], [[0.0; L]; R]);
    // SAFETY: every place is below `reach` (`Places::new`, the only way to make one), which is
    // at most z's length (asserted above).
    let at = |place: usize| unsafe { *z.get_unchecked(place) };
    // Four columns a turn where the sums leave registers for four values (half the loop's
    // bookkeeping per column; more would spill the sums), else pairs; each column is still
    // added into the sum of its parity in column order.
    if R * L <= 16 {
        let (quads, rest) = columns.as_chunks::<4>();
        let (place_quads, rest_places) = places.as_chunks::<4>();
        for (quad, places) in quads.iter().zip(place_quads) {
            let values = places.map(at);
            add_pair(
                &mut even,
                &mut odd,
                [&quad[0], &quad[1]],
                [values[0], values[1]],
            );
            add_pair(
                &mut even,
                &mut odd,
                [&quad[2], &quad[3]],
                [values[2], values[3]],
            );
        }
        if let (Some(pair), Some(places)) = (rest.first_chunk::<2>(), rest_places.first_chunk()) {
            add_pair(&mut even, &mut odd, [&pair[0], &pair[1]], places.map(at));
        }
    } else {
        let pairs = columns.as_chunks::<2>().0.iter();
        for (pair, places) in pairs.zip(places.as_chunks::<2>().0) {
            add_pair(&mut even, &mut odd, [&pair[0], &pair[1]], places.map(at));
        }
    }
    if let (Some(last), Some(&p)) = (columns.last(), places.last()) {
        if columns.len() % 2 == 1 {
            let v = z[p];
            for r in 0..R {
                for l in 0..L {
                    even[r][l] += last[r][l] * v[l];
                }
            }
        }
    }
    let y: &mut [[f64; L]; R] = (&mut z[out..out + R]).try_into().expect("R rows");
    for r in 0..R {
        for l in 0..L {
            y[r][l] = even[r][l] + odd[r][l];
        }
    }
}

/// Adds columns `pair` times the values `values` of z into the sums `even` and `odd` of
/// [`product_fixed`].
#[inline(always)]
fn add_pair<const R: usize, const L: usize>(
    even: &mut [[f64; L]; R],
    odd: &mut [[f64; L]; R],
    pair: [&[[f64; L]; R]; 2],
    values: [[f64; L]; 2],
) {
    for r in 0..R {
        for l in 0..L {
            even[r][l] += pair[0][r][l] * values[0][l];
            odd[r][l] += pair[1][r][l] * values[1][l];
        }
    }
}

/// The top `nx` rows (stride nx + 3 nu) of the exponential of
/// [[X, Y, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]] with X = A h, Y = B h: the row
/// [e^X, phi_1(X) Y, phi_2(X) Y, phi_3(X) Y], phi_p(X) = sum_k X^k / (k + p)!.
///
/// X is first balanced by a diagonal similarity of powers of two (exact in floating point): a
/// lash in contact gives entries k h / J in the hundreds beside entries of order h, while the
/// balanced matrix has a norm of order omega h. Within a norm of 1 the four series are then
/// summed from the powers of the nx x nx matrix alone; beyond it the balanced augmented matrix
/// goes through [`expm`].
fn hold_exponential(a: &[f64], b: &[f64], h: f64, nx: usize, nu: usize) -> Vec<f64> {
    let m = nx + 3 * nu;
    let mut x: Vec<f64> = a.iter().map(|v| v * h).collect();
    let scale = balance(&mut x, nx);
    // Y's rows take the balance's D^-1.
    let y: Vec<f64> = (0..nx * nu).map(|i| b[i] * h / scale[i / nu]).collect();
    let norm = (0..nx)
        .map(|r| x[r * nx..(r + 1) * nx].iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut top = vec![0.0; nx * m];
    if norm <= 1.0 {
        let phis = phi_series(&x, nx, norm);
        for r in 0..nx {
            top[r * m..r * m + nx].copy_from_slice(&phis[0][r * nx..(r + 1) * nx]);
            for (p, phi) in phis[1..].iter().enumerate() {
                for c in 0..nu {
                    top[r * m + nx + p * nu + c] =
                        (0..nx).map(|k| phi[r * nx + k] * y[k * nu + c]).sum();
                }
            }
        }
    } else {
        top.copy_from_slice(&expm(augmented(&x, &y, nx, nu), nx + 3 * nu)[..nx * m]);
    }
    // Undo the balance: e^X = D e^X~ D^-1, and the columns of Y already carry D^-1.
    for r in 0..nx {
        for c in 0..m {
            let column = if c < nx { scale[c] } else { 1.0 };
            top[r * m + c] *= scale[r] / column;
        }
    }
    top
}

/// [[X, Y, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]] for the nx x nx `x` and nx x nu
/// `y` (row-major): its exponential's top rows are those of [`hold_exponential`].
fn augmented(x: &[f64], y: &[f64], nx: usize, nu: usize) -> Vec<f64> {
    let m = nx + 3 * nu;
    let mut aug = vec![0.0; m * m];
    for r in 0..nx {
        aug[r * m..r * m + nx].copy_from_slice(&x[r * nx..(r + 1) * nx]);
        aug[r * m + nx..r * m + nx + nu].copy_from_slice(&y[r * nu..(r + 1) * nu]);
    }
    for k in 0..2 {
        for c in 0..nu {
            aug[(nx + k * nu + c) * m + nx + (k + 1) * nu + c] = 1.0;
        }
    }
    aug
}

/// Balances the n x n matrix `x` in place by a diagonal similarity D^-1 X D of powers of two
/// (Parlett and Reinsch's iteration, as LAPACK's dgebal), so that each row and column of the
/// off-diagonal part have similar norms; returns D's diagonal.
fn balance(x: &mut [f64], n: usize) -> Vec<f64> {
    let mut scale = vec![1.0; n];
    // Each sweep at least halves some imbalance; a bound keeps a pathological matrix finite.
    for _ in 0..64 {
        let mut converged = true;
        for i in 0..n {
            let column: f64 = (0..n).filter(|&j| j != i).map(|j| x[j * n + i].abs()).sum();
            let row: f64 = (0..n).filter(|&j| j != i).map(|j| x[i * n + j].abs()).sum();
            if column == 0.0 || row == 0.0 {
                continue;
            }
            // c follows column x f^2: the comparison of the scaled column (x f) and row (/ f).
            let (mut c, mut f) = (column, 1.0);
            while c < row / 2.0 {
                c *= 4.0;
                f *= 2.0;
            }
            while c >= row * 2.0 {
                c /= 4.0;
                f /= 2.0;
            }
            if (c + row) / f < 0.95 * (column + row) {
                converged = false;
                scale[i] *= f;
                for j in 0..n {
                    x[i * n + j] /= f;
                    x[j * n + i] *= f;
                }
            }
        }
        if converged {
            break;
        }
    }
    scale
}

/// phi_0 = e^X, phi_1, phi_2 and phi_3 of the n x n matrix `x` of norm `norm` <= 1, by their
/// Taylor series sum_k X^k / (k + p)! to the term where norm^k / k! falls below 2^-56 of the
/// leading term.
fn phi_series(x: &[f64], n: usize, norm: f64) -> [Vec<f64>; 4] {
    let mut phis: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; n * n]);
    let mut power = vec![0.0; n * n];
    for i in 0..n {
        power[i * n + i] = 1.0;
    }
    // 1 / j! for the terms in use.
    let mut inverse_factorial = vec![1.0];
    let (mut k, mut bound) = (0, 1.0);
    loop {
        while inverse_factorial.len() < k + 4 {
            let j = inverse_factorial.len() as f64;
            let last = inverse_factorial[inverse_factorial.len() - 1];
            inverse_factorial.push(last / j);
        }
        for (p, phi) in phis.iter_mut().enumerate() {
            let c = inverse_factorial[k + p];
            phi.iter_mut().zip(&power).for_each(|(f, v)| *f += c * v);
        }
        k += 1;
        bound *= norm / k as f64;
        if bound < f64::EPSILON / 16.0 {
            break phis;
        }
        power = multiply(&power, x, n);
    }
}

/// The product of two n x n matrices (row-major), skipping the zeros of `a` (the augmented
/// matrices are mostly zero).
fn multiply(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    // Row by row as slices: the same sums in the same order, without a bounds check per entry.
    for (out_row, a_row) in out.chunks_exact_mut(n.max(1)).zip(a.chunks_exact(n.max(1))) {
        for (&x, b_row) in a_row.iter().zip(b.chunks_exact(n.max(1))) {
            if x != 0.0 {
                for (entry, &y) in out_row.iter_mut().zip(b_row) {
                    *entry += x * y;
                }
            }
        }
    }
    out
}

/// e^M of a small dense matrix: scaling and squaring of the degree-18 Taylor polynomial,
/// evaluated in Paterson and Stockmeyer's way (powers up to M^4, then Horner's rule in M^4): 7
/// products instead of 18, and a norm of 1 before squaring (the bound of Fasi and Higham's
/// degree-18 Taylor approximation in double precision) instead of 1/4, two squarings fewer.
fn expm(mut m: Vec<f64>, n: usize) -> Vec<f64> {
    const DEGREE: usize = 18;
    let norm = (0..n)
        .map(|r| (0..n).map(|c| m[r * n + c].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let squarings = if norm > 1.0 {
        norm.log2().ceil() as i32
    } else {
        0
    };
    let scale = 0.5f64.powi(squarings);
    m.iter_mut().for_each(|x| *x *= scale);
    let mut identity = vec![0.0; n * n];
    for i in 0..n {
        identity[i * n + i] = 1.0;
    }
    let m2 = multiply(&m, &m, n);
    let m3 = multiply(&m2, &m, n);
    let m4 = multiply(&m3, &m, n);
    let powers = [&identity, &m, &m2, &m3];
    let mut factorial = 1.0;
    let coefficients: Vec<f64> = (0..=DEGREE)
        .map(|k| {
            if k > 0 {
                factorial *= k as f64;
            }
            1.0 / factorial
        })
        .collect();
    // The block of terms 4 j .. 4 j + 3 as a combination of I, M, M^2, M^3.
    let block = |j: usize| {
        let mut b = vec![0.0; n * n];
        for (i, power) in powers.iter().enumerate() {
            if let Some(&c) = coefficients.get(4 * j + i) {
                b.iter_mut()
                    .zip(power.iter())
                    .for_each(|(b, p)| *b += c * p);
            }
        }
        b
    };
    let mut result = block(DEGREE / 4);
    for j in (0..DEGREE / 4).rev() {
        result = multiply(&m4, &result, n);
        result.iter_mut().zip(block(j)).for_each(|(r, b)| *r += b);
    }
    for _ in 0..squarings {
        result = multiply(&result, &result, n);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::{augmented, expm, hold_exponential};

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance * b.abs().max(1e-300)
    }

    /// A lash in contact on the paper's gearbox: speed and twist of an undamped oscillator whose
    /// entries k h / J are in the hundreds. Its exponential and the integral of a held torque
    /// are known in closed form.
    #[test]
    fn a_stiff_oscillator_steps_as_its_closed_form() {
        let (k, inertia, h): (f64, f64, f64) = (1.0e5, 0.0135, 3.15e-5);
        let omega = (k / inertia).sqrt();
        // x = (speed, twist): speed' = -(k / J) twist + torque / J, twist' = speed.
        let a = [0.0, -k / inertia, 1.0, 0.0];
        let b = [1.0 / inertia, 0.0];
        let top = hold_exponential(&a, &b, h, 2, 1);
        let (c, s) = ((omega * h).cos(), (omega * h).sin());
        let m = 5;
        let expected_phi = [c, -k / inertia / omega * s, s / omega, c];
        for (i, &e) in expected_phi.iter().enumerate() {
            assert!(close(top[(i / 2) * m + i % 2], e, 1e-14), "Phi {i}");
        }
        // A torque held constant over the step: speed gains sin / (omega J), twist
        // (1 - cos) / (omega^2 J).
        assert!(close(top[2], s / (omega * inertia), 1e-14));
        assert!(close(
            top[m + 2],
            (1.0 - c) / (omega * omega * inertia),
            1e-12
        ));
    }

    /// A relaxation too fast for the series (a norm of 5) goes through the augmented matrix and
    /// still gives e^x and the phi functions of x in closed form.
    #[test]
    fn a_fast_relaxation_takes_the_augmented_exponential() {
        let x: f64 = -5.0;
        let top = hold_exponential(&[x / 1e-4], &[1.0 / 1e-4], 1e-4, 1, 1);
        let e = x.exp();
        let phi = [
            e,
            (e - 1.0) / x,
            (e - 1.0 - x) / (x * x),
            (e - 1.0 - x - x * x / 2.0) / (x * x * x),
        ];
        for (p, &expected) in phi.iter().enumerate() {
            assert!(
                close(top[p], expected, 1e-13),
                "phi_{p}: {} {expected}",
                top[p]
            );
        }
    }

    /// The series of the balanced block against the plain exponential of the augmented matrix,
    /// on a coupled, damped block of four states and two inputs.
    #[test]
    fn the_series_equal_the_augmented_exponential() {
        let (nx, nu, h) = (4, 2, 0.1);
        let a: Vec<f64> = (0..nx * nx)
            .map(|i| ((i * 7 + 3) % 11) as f64 / 11.0 - 0.6)
            .collect();
        let b: Vec<f64> = (0..nx * nu)
            .map(|i| ((i * 5 + 1) % 7) as f64 / 7.0)
            .collect();
        let m = nx + 3 * nu;
        let scaled = |v: &[f64]| v.iter().map(|x| x * h).collect::<Vec<_>>();
        let plain = expm(augmented(&scaled(&a), &scaled(&b), nx, nu), m);
        let top = hold_exponential(&a, &b, h, nx, nu);
        for i in 0..nx * m {
            assert!(
                (top[i] - plain[i]).abs() < 1e-15,
                "entry {i}: {} {}",
                top[i],
                plain[i]
            );
        }
    }
}
