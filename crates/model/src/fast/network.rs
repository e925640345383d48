//! The driveline compiled for the fast solver into flat arrays: one unknown speed per moving
//! group, the springs and lashes as trapezoidal companion conductances, the shafts as Bergeron
//! lines (an impedance and a delayed wave source at each end), and the small nodal matrices of
//! each block pre-inverted for every lash state met.
//!
//! A shaft's ends do not interact within a step (its delay spans several steps), so the nodal
//! system falls apart into *blocks*: groups joined by springs and lashes. The paper's chain has a
//! 3 x 3 block (flywheel, gearbox, lash junction) and three 1 x 1 blocks.

use super::super::chain::{CouplingKind, Driveline, GroupKind};
use super::super::spec::LashStart;

/// What a lash does over a step: transmits nothing (gap, or clamped so as not to pull), is a
/// spring-damper on a flank, or has its damping capped by the spring part (torque 2 k x).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Mode {
    Open,
    Linear { drive: bool },
    Capped { drive: bool },
}

impl Mode {
    /// The conductance class that sets the trapezoidal nodal matrix (open, linear, capped).
    fn class(self) -> usize {
        match self {
            Mode::Open => 0,
            Mode::Linear { .. } => 1,
            Mode::Capped { .. } => 2,
        }
    }

    /// The mode with its flank, which also sets the exact step's constant input: 0 open, 1
    /// and 2 linear and capped on the drive flank, 3 and 4 on the coast flank.
    pub fn flanked_class(self) -> usize {
        match self {
            Mode::Linear { drive: false } => 3,
            Mode::Capped { drive: false } => 4,
            other => other.class(),
        }
    }

    /// [`Mode::flanked_class`] as the number [`mode_class`] gives, for comparing with it.
    pub fn flanked_number(self) -> f64 {
        self.flanked_class() as f64
    }
}

/// A spring-damper or a lash: the twist state between two unknowns.
#[derive(Clone)]
pub(super) struct Twist {
    /// Unknown slots of the left and right nodes' groups (the zero slot for a ground) and the
    /// node speed ratios.
    pub left: usize,
    pub left_ratio: f64,
    pub right: usize,
    pub right_ratio: f64,
    pub stiffness: f64,
    pub damping: f64,
    /// Free play, rad; 0 for springs and for lashes without gap (always linear, may pull).
    pub gap: f64,
    pub initial: f64,
}

impl Twist {
    /// The relative speed (left minus right, through the ratios) of end speeds `left`, `right`.
    #[inline]
    pub fn relative(&self, left: f64, right: f64) -> f64 {
        relative_speed_of((self.left_ratio, self.right_ratio), left, right)
    }

    /// The twist of the flank a lash bears on: the drive flank or the coast flank.
    #[inline]
    pub fn flank(&self, drive: bool) -> f64 {
        if drive {
            0.5 * self.gap
        } else {
            -0.5 * self.gap
        }
    }

    /// Torque at the end of a step of length `dt` that starts at twist `phi` and relative speed
    /// `rel`, as (history, conductance): T' = history + conductance x rel'.
    #[inline]
    pub fn companion(&self, mode: Mode, dt: f64, phi: f64, rel: f64) -> (f64, f64) {
        let (k, c) = (self.stiffness, self.damping);
        let predicted = phi + 0.5 * dt * rel;
        match mode {
            Mode::Open => (0.0, 0.0),
            Mode::Linear { drive } => (k * (predicted - self.flank(drive)), c + 0.5 * k * dt),
            Mode::Capped { drive } => (2.0 * k * (predicted - self.flank(drive)), k * dt),
        }
    }

    /// Torque in `mode` at twist `phi` and relative speed `rel` (equal to the lash law's when
    /// the mode is the one the law gives there).
    #[inline]
    pub fn torque(&self, mode: Mode, phi: f64, rel: f64) -> f64 {
        match mode {
            Mode::Open => 0.0,
            Mode::Linear { drive } => {
                self.stiffness * (phi - self.flank(drive)) + self.damping * rel
            }
            Mode::Capped { drive } => 2.0 * self.stiffness * (phi - self.flank(drive)),
        }
    }

    /// The mode that the lash law gives at twist `phi` and relative speed `rel` (the same cases
    /// as [`super::super::lash::torque`]).
    #[inline]
    pub fn mode_at(&self, phi: f64, rel: f64) -> Mode {
        let class = mode_class(self.gap, self.stiffness, self.damping, phi, rel);
        match class as usize {
            0 => Mode::Open,
            1 => Mode::Linear { drive: true },
            2 => Mode::Capped { drive: true },
            3 => Mode::Linear { drive: false },
            _ => Mode::Capped { drive: false },
        }
    }
}

/// The relative speed of end speeds `left` and `right` through the (left, right) `ratios`.
#[inline(always)]
pub(super) fn relative_speed_of(ratios: (f64, f64), left: f64, right: f64) -> f64 {
    ratios.0 * left - ratios.1 * right
}

/// The [`Mode::flanked_class`] (as a number) that the lash law of a twist with `gap`,
/// `stiffness` and `damping` gives at twist `phi` and relative speed `rel`: the one place the
/// law's cases are decided, for a design alone ([`Twist::mode_at`]) and for the lanes of
/// designs stepped together, where it is computed for every lane at once without branches.
#[inline(always)]
pub(super) fn mode_class(gap: f64, stiffness: f64, damping: f64, phi: f64, rel: f64) -> f64 {
    let half = 0.5 * gap;
    let damper = damping * rel;
    // Bearing on the drive flank: open when the torque would pull, capped when the damper
    // would more than double the spring's push.
    let spring = stiffness * (phi - half);
    let drive = if spring + damper <= 0.0 {
        0.0
    } else if damper > spring {
        2.0
    } else {
        1.0
    };
    let spring = stiffness * (phi + half);
    let coast = if spring + damper >= 0.0 {
        0.0
    } else if damper < spring {
        4.0
    } else {
        3.0
    };
    let class = if phi > half {
        drive
    } else if phi < -half {
        coast
    } else {
        0.0
    };
    // A lash without gap is always linear and may pull.
    if gap == 0.0 {
        1.0
    } else {
        class
    }
}

/// A shaft as a Bergeron line between two unknowns.
pub(super) struct Line {
    pub left: usize,
    pub left_ratio: f64,
    pub right: usize,
    pub right_ratio: f64,
    /// Impedance of the parallel set, N m s/rad.
    pub impedance: f64,
    /// One-way delay in steps.
    pub delay_steps: f64,
}

/// Groups joined by springs and lashes: unknowns `start .. start + len`.
pub(super) struct Block {
    pub start: usize,
    pub len: usize,
    /// Twists with a gap whose mode changes this block's matrix.
    pub lashes: Vec<usize>,
    /// Pre-inverted matrices at the full step, by lash-mode key.
    inverses: Vec<(usize, Vec<f64>)>,
}

/// The compiled chain.
pub(super) struct Network {
    /// Unknowns (moving groups), block by block; slot `unknowns` is the ground's zero speed.
    pub unknowns: usize,
    /// Per unknown: inertia (0 for massless and held groups), damping to ground.
    pub inertia: Vec<f64>,
    pub damping: Vec<f64>,
    /// Slot of each group (the zero slot for grounds).
    pub slot_of_group: Vec<usize>,
    pub twists: Vec<Twist>,
    /// Twist index of each coupling that is a spring or lash, line index of each shaft.
    pub coupling_slot: Vec<usize>,
    pub lines: Vec<Line>,
    pub blocks: Vec<Block>,
    /// Slot and ratio of the input node.
    pub input: (usize, f64),
    /// The matrix of a partial step's block, kept between them: a partial step would otherwise
    /// allocate one (there are hundreds in a window with lash events).
    matrix: Vec<f64>,
}

/// The nodal matrix of a block cannot be inverted (a node whose speed nothing sets).
#[derive(Debug)]
pub(super) struct Singular;

impl Network {
    /// Compiles the chain; `step` is the full step, in which the shaft delays are counted.
    pub fn compile(driveline: &Driveline, step: f64) -> Self {
        let groups = &driveline.groups;
        // Union the moving groups joined by springs and lashes into blocks.
        let mut parent: Vec<usize> = (0..groups.len()).collect();
        fn root(parent: &mut [usize], mut g: usize) -> usize {
            while parent[g] != g {
                parent[g] = parent[parent[g]];
                g = parent[g];
            }
            g
        }
        let moving = |g: usize| groups[g].kind != GroupKind::Ground;
        for coupling in &driveline.couplings {
            if matches!(coupling.kind, CouplingKind::Shaft(_)) {
                continue;
            }
            let (a, b) = (
                driveline.nodes[coupling.left].group,
                driveline.nodes[coupling.right].group,
            );
            if moving(a) && moving(b) {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
        let mut slot_of_group = vec![usize::MAX; groups.len()];
        let mut blocks: Vec<Block> = Vec::new();
        let mut unknowns = 0;
        for g in 0..groups.len() {
            if !moving(g) || root(&mut parent, g) != g {
                continue;
            }
            let start = unknowns;
            for (member, slot) in slot_of_group.iter_mut().enumerate().skip(g) {
                if moving(member) && root(&mut parent, member) == g {
                    *slot = unknowns;
                    unknowns += 1;
                }
            }
            blocks.push(Block {
                start,
                len: unknowns - start,
                lashes: Vec::new(),
                inverses: Vec::new(),
            });
        }
        for slot in slot_of_group.iter_mut() {
            if *slot == usize::MAX {
                *slot = unknowns;
            }
        }
        let mut block_of = vec![0; unknowns];
        for (b, block) in blocks.iter().enumerate() {
            block_of[block.start..block.start + block.len].fill(b);
        }
        let mut inertia = vec![0.0; unknowns];
        let mut damping = vec![0.0; unknowns];
        for (g, group) in groups.iter().enumerate() {
            let slot = slot_of_group[g];
            if slot < unknowns {
                damping[slot] = group.damping;
                if group.kind == GroupKind::Inertial {
                    inertia[slot] = group.inertia;
                }
            }
        }
        let end = |node: usize| {
            let n = &driveline.nodes[node];
            (slot_of_group[n.group], n.ratio)
        };
        let mut twists = Vec::new();
        let mut lines = Vec::new();
        let mut coupling_slot = Vec::new();
        for coupling in &driveline.couplings {
            let ((left, left_ratio), (right, right_ratio)) =
                (end(coupling.left), end(coupling.right));
            match &coupling.kind {
                CouplingKind::Shaft(s) => {
                    coupling_slot.push(lines.len());
                    lines.push(Line {
                        left,
                        left_ratio,
                        right,
                        right_ratio,
                        impedance: s.total_impedance(),
                        delay_steps: s.delay / step,
                    });
                }
                CouplingKind::Spring { stiffness, damping } => {
                    coupling_slot.push(twists.len());
                    twists.push(Twist {
                        left,
                        left_ratio,
                        right,
                        right_ratio,
                        stiffness: *stiffness,
                        damping: *damping,
                        gap: 0.0,
                        initial: 0.0,
                    });
                }
                CouplingKind::Lash {
                    gap,
                    stiffness,
                    damping,
                    start,
                } => {
                    coupling_slot.push(twists.len());
                    if *gap > 0.0 && left.min(right) < unknowns {
                        let block = block_of[left.min(right)];
                        blocks[block].lashes.push(twists.len());
                    }
                    twists.push(Twist {
                        left,
                        left_ratio,
                        right,
                        right_ratio,
                        stiffness: *stiffness,
                        damping: *damping,
                        gap: *gap,
                        initial: match start {
                            LashStart::Coast => -0.5 * gap,
                            LashStart::Centre => 0.0,
                            LashStart::Drive => 0.5 * gap,
                        },
                    });
                }
            }
        }
        Network {
            unknowns,
            inertia,
            damping,
            input: end(driveline.input_node),
            slot_of_group,
            twists,
            coupling_slot,
            lines,
            blocks,
            matrix: Vec::new(),
        }
    }

    /// The key of a block's trapezoidal matrix for the lash modes `modes`.
    fn key(&self, block: usize, modes: &[Mode]) -> usize {
        self.blocks[block]
            .lashes
            .iter()
            .fold(0, |key, &t| 3 * key + modes[t].class())
    }

    /// The key of a block's exact step for the lash modes `modes`.
    pub fn exact_key(&self, block: usize, modes: &[Mode]) -> usize {
        self.blocks[block]
            .lashes
            .iter()
            .fold(0, |key, &t| 5 * key + modes[t].flanked_class())
    }

    /// The nodal matrix of `block` (row-major) for a step `dt` with the lash modes `modes`: the
    /// inertias as 2 J / dt, dampings, companion conductances and line impedances.
    fn assemble(&self, block: usize, dt: f64, modes: &[Mode]) -> Vec<f64> {
        let mut m = Vec::new();
        self.assemble_into(block, dt, modes, &mut m);
        m
    }

    /// [`Network::assemble`] into `m`.
    fn assemble_into(&self, block: usize, dt: f64, modes: &[Mode], m: &mut Vec<f64>) {
        let Block { start, len, .. } = self.blocks[block];
        m.clear();
        m.resize(len * len, 0.0);
        let local = |slot: usize| (slot >= start && slot < start + len).then(|| slot - start);
        for i in 0..len {
            m[i * len + i] = 2.0 * self.inertia[start + i] / dt + self.damping[start + i];
        }
        for (t, twist) in self.twists.iter().enumerate() {
            let (a, b) = (local(twist.left), local(twist.right));
            if a.is_none() && b.is_none() {
                continue;
            }
            let (_, g) = twist.companion(modes[t], dt, 0.0, 0.0);
            let (ra, rb) = (twist.left_ratio, twist.right_ratio);
            if let Some(a) = a {
                m[a * len + a] += g * ra * ra;
                if let Some(b) = b {
                    m[a * len + b] -= g * ra * rb;
                }
            }
            if let Some(b) = b {
                m[b * len + b] += g * rb * rb;
                if let Some(a) = a {
                    m[b * len + a] -= g * ra * rb;
                }
            }
        }
        for line in &self.lines {
            if let Some(a) = local(line.left) {
                m[a * len + a] += line.impedance * line.left_ratio * line.left_ratio;
            }
            if let Some(b) = local(line.right) {
                m[b * len + b] += line.impedance * line.right_ratio * line.right_ratio;
            }
        }
    }

    /// The inverse of `block`'s matrix at the full step `dt` for `modes`, computed once per
    /// combination of lash modes met.
    pub fn inverse(&mut self, block: usize, dt: f64, modes: &[Mode]) -> Result<&[f64], Singular> {
        let key = self.key(block, modes);
        let found = self.blocks[block]
            .inverses
            .iter()
            .position(|(k, _)| *k == key);
        let index = match found {
            Some(i) => i,
            None => {
                let inverse = invert(self.assemble(block, dt, modes), self.blocks[block].len)?;
                self.blocks[block].inverses.push((key, inverse));
                self.blocks[block].inverses.len() - 1
            }
        };
        Ok(&self.blocks[block].inverses[index].1)
    }

    /// Solves `block`'s system for a step of any length (a partial step to a lash event):
    /// `rhs` of the block in, speeds out.
    pub fn solve(
        &mut self,
        block: usize,
        dt: f64,
        modes: &[Mode],
        rhs: &mut [f64],
    ) -> Result<(), Singular> {
        let len = self.blocks[block].len;
        let mut m = std::mem::take(&mut self.matrix);
        self.assemble_into(block, dt, modes, &mut m);
        let solved = eliminate(&mut m, len, rhs);
        self.matrix = m;
        solved
    }
}

/// The row at or below `col` with the largest entry in column `col` of the n x n matrix `m`,
/// and that entry; singular if it vanishes against the matrix's largest entry `scale`.
fn pivot(m: &[f64], n: usize, col: usize, scale: f64) -> Result<(usize, f64), Singular> {
    let row = (col..n)
        .max_by(|&a, &b| m[a * n + col].abs().total_cmp(&m[b * n + col].abs()))
        .unwrap_or(col);
    let p = m[row * n + col];
    if p.abs() <= 1e-300 * scale || !p.is_finite() {
        return Err(Singular);
    }
    Ok((row, p))
}

/// Solves the small dense system m x = rhs in place (Gaussian elimination with partial
/// pivoting; singular as [`invert`] finds it): a partial step's matrix is used once, so it is
/// not worth inverting.
fn eliminate(m: &mut [f64], n: usize, rhs: &mut [f64]) -> Result<(), Singular> {
    let scale = m.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    for col in 0..n {
        let (pivot, p) = pivot(m, n, col, scale)?;
        if pivot != col {
            for j in col..n {
                m.swap(pivot * n + j, col * n + j);
            }
            rhs.swap(pivot, col);
        }
        for row in col + 1..n {
            let f = m[row * n + col] / p;
            if f != 0.0 {
                for j in col + 1..n {
                    m[row * n + j] -= f * m[col * n + j];
                }
                rhs[row] -= f * rhs[col];
            }
        }
    }
    for row in (0..n).rev() {
        let known: f64 = (row + 1..n).map(|j| m[row * n + j] * rhs[j]).sum();
        rhs[row] = (rhs[row] - known) / m[row * n + row];
    }
    Ok(())
}

/// Gauss-Jordan inverse with partial pivoting of a small dense matrix.
pub(super) fn invert(mut m: Vec<f64>, n: usize) -> Result<Vec<f64>, Singular> {
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        inv[i * n + i] = 1.0;
    }
    let scale = m.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    for col in 0..n {
        let (pivot, p) = pivot(&m, n, col, scale)?;
        if pivot != col {
            for j in 0..n {
                m.swap(pivot * n + j, col * n + j);
                inv.swap(pivot * n + j, col * n + j);
            }
        }
        for j in 0..n {
            m[col * n + j] /= p;
            inv[col * n + j] /= p;
        }
        for row in 0..n {
            if row == col {
                continue;
            }
            let f = m[row * n + col];
            if f != 0.0 {
                for j in 0..n {
                    m[row * n + j] -= f * m[col * n + j];
                    inv[row * n + j] -= f * inv[col * n + j];
                }
            }
        }
    }
    Ok(inv)
}
