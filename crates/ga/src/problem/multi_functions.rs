//! The standard multi-objective test problems with known Pareto fronts: ZDT1, ZDT2 and ZDT3
//! (Zitzler, Deb and Thiele 2000; two objectives, 30 variables in [0, 1]) and DTLZ2 (Deb, Thiele,
//! Laumanns and Zitzler 2002; three objectives, 12 variables in [0, 1]), so that the
//! multi-objective engine can be measured against analytic results before it is trusted with the
//! driveline.
//!
//! Their fronts: ZDT1 `f2 = 1 - sqrt(f1)`, ZDT2 `f2 = 1 - f1^2`, ZDT3 the parts of
//! `f2 = 1 - sqrt(f1) - f1 sin(10 pi f1)` that no other part dominates (five pieces,
//! [`ZDT3_PIECES`]), each for `f1` in [0, 1] and reached with every variable but the first at 0;
//! DTLZ2 the first octant of the unit sphere, reached with every variable but the first two at 0.5.

use super::multi::{Evaluation, MultiProblem};
use super::Variable;
use std::f64::consts::{FRAC_PI_2, PI};

/// The ranges of `f1` that form ZDT3's front: each starts where the curve comes down to the end
/// value of the piece before and ends at a local minimum of the curve (bisection to f64
/// precision; the test checks both properties).
pub const ZDT3_PIECES: [(f64, f64); 5] = [
    (0.0, 0.083_001_534_926_911_65),
    (0.182_228_728_029_399_77, 0.257_762_363_387_830_2),
    (0.409_313_674_808_656_9, 0.453_882_104_088_830_23),
    (0.618_396_794_439_265_9, 0.652_511_703_804_662_6),
    (0.823_331_798_326_632_8, 0.851_832_865_436_413_8),
];

/// Which test problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MultiFunction {
    Zdt1,
    Zdt2,
    Zdt3,
    Dtlz2,
}

impl MultiFunction {
    pub const ALL: [MultiFunction; 4] = [
        MultiFunction::Zdt1,
        MultiFunction::Zdt2,
        MultiFunction::Zdt3,
        MultiFunction::Dtlz2,
    ];

    pub fn name(self) -> &'static str {
        match self {
            MultiFunction::Zdt1 => "zdt1",
            MultiFunction::Zdt2 => "zdt2",
            MultiFunction::Zdt3 => "zdt3",
            MultiFunction::Dtlz2 => "dtlz2",
        }
    }

    /// The number of variables of the standard problem.
    pub fn dimension(self) -> usize {
        match self {
            MultiFunction::Dtlz2 => 12,
            _ => 30,
        }
    }

    pub fn objectives(self) -> usize {
        match self {
            MultiFunction::Dtlz2 => 3,
            _ => 2,
        }
    }

    /// The objectives at `x` (every coordinate in [0, 1]; at least two of them).
    pub fn value(self, x: &[f64]) -> Vec<f64> {
        match self {
            MultiFunction::Dtlz2 => {
                let g: f64 = x.iter().skip(2).map(|v| (v - 0.5).powi(2)).sum();
                let (a, b) = (x[0] * FRAC_PI_2, x[1] * FRAC_PI_2);
                vec![
                    (1.0 + g) * a.cos() * b.cos(),
                    (1.0 + g) * a.cos() * b.sin(),
                    (1.0 + g) * a.sin(),
                ]
            }
            _ => {
                let f1 = x[0];
                let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() - 1).max(1) as f64;
                let r = f1 / g;
                let h = match self {
                    MultiFunction::Zdt1 => 1.0 - r.sqrt(),
                    MultiFunction::Zdt2 => 1.0 - r * r,
                    _ => 1.0 - r.sqrt() - r * (10.0 * PI * f1).sin(),
                };
                vec![f1, g * h]
            }
        }
    }

    /// The genes of a Pareto-optimal solution of the standard problem. `position` places it on
    /// the front, each coordinate in [0, 1] (clamped; a missing one reads as 0): for the ZDT
    /// problems one coordinate, from the front's start at `f1 = 0` to its end (along the pieces
    /// of ZDT3, in proportion to their lengths); for DTLZ2 the two angles, `f3 = sin(pi/2 p0)`
    /// and `f2 / f1 = tan(pi/2 p1)`.
    pub fn optimal_genes(self, position: &[f64]) -> Vec<f64> {
        let p = |k: usize| position.get(k).copied().unwrap_or(0.0).clamp(0.0, 1.0);
        match self {
            MultiFunction::Dtlz2 => {
                let mut x = vec![0.5; self.dimension()];
                x[0] = p(0);
                x[1] = p(1);
                x
            }
            _ => {
                let mut x = vec![0.0; self.dimension()];
                x[0] = match self {
                    MultiFunction::Zdt3 => zdt3_f1_at(p(0)),
                    _ => p(0),
                };
                x
            }
        }
    }

    /// How far `objectives` lie above the Pareto front: 0 on it, positive for any other
    /// objectives the problem can produce. For the ZDT problems the vertical distance from the
    /// boundary of the region the front dominates (for ZDT3, flat across the gaps between its
    /// pieces), for DTLZ2 the distance from the unit sphere.
    pub fn front_distance(self, objectives: &[f64]) -> f64 {
        match self {
            MultiFunction::Dtlz2 => objectives.iter().map(|f| f * f).sum::<f64>().sqrt() - 1.0,
            _ => {
                let (f1, f2) = (objectives[0], objectives[1]);
                let boundary = match self {
                    MultiFunction::Zdt1 => 1.0 - f1.sqrt(),
                    MultiFunction::Zdt2 => 1.0 - f1 * f1,
                    _ => {
                        // The last piece that starts at or before f1: on it the curve, after it
                        // the value at its end.
                        let &(_, end) = ZDT3_PIECES
                            .iter()
                            .rev()
                            .find(|(start, _)| *start <= f1)
                            .unwrap_or(&ZDT3_PIECES[0]);
                        zdt3_curve(f1.min(end))
                    }
                };
                f2 - boundary
            }
        }
    }

    /// The hypervolume of the whole Pareto front against the reference point (1, ..., 1): ZDT1
    /// 2/3, ZDT2 1/3, DTLZ2 1 - pi/6 (the unit cube less the octant of the ball), ZDT3 the
    /// integral of `1 - boundary(f1)` over [0, 1] in closed form (about 1.0444).
    pub fn front_hypervolume(self) -> f64 {
        match self {
            MultiFunction::Zdt1 => 2.0 / 3.0,
            MultiFunction::Zdt2 => 1.0 / 3.0,
            MultiFunction::Dtlz2 => 1.0 - PI / 6.0,
            MultiFunction::Zdt3 => {
                // An antiderivative of the curve: x - 2/3 x^1.5 - (sin(a x)/a^2 - x cos(a x)/a).
                let a = 10.0 * PI;
                let integral = |x: f64| {
                    x - 2.0 / 3.0 * x.powf(1.5) - ((a * x).sin() / (a * a) - x * (a * x).cos() / a)
                };
                let mut volume = 0.0;
                for (k, &(start, end)) in ZDT3_PIECES.iter().enumerate() {
                    volume += (end - start) - (integral(end) - integral(start));
                    let next = ZDT3_PIECES.get(k + 1).map_or(1.0, |p| p.0);
                    volume += (next - end) * (1.0 - zdt3_curve(end));
                }
                volume
            }
        }
    }
}

/// ZDT3's `f2` on the plane `g = 1`.
fn zdt3_curve(f1: f64) -> f64 {
    1.0 - f1.sqrt() - f1 * (10.0 * PI * f1).sin()
}

/// The `f1` at fraction `t` of the summed lengths of ZDT3's pieces.
fn zdt3_f1_at(t: f64) -> f64 {
    let total: f64 = ZDT3_PIECES.iter().map(|(s, e)| e - s).sum();
    let mut left = t * total;
    for &(start, end) in &ZDT3_PIECES {
        if left <= end - start {
            return start + left;
        }
        left -= end - start;
    }
    ZDT3_PIECES[ZDT3_PIECES.len() - 1].1
}

/// A test problem in its standard dimension, as a [`MultiProblem`]; variables are named `x0`,
/// `x1`, ... and all lie in [0, 1].
#[derive(Debug, Clone)]
pub struct MultiFunctionProblem {
    function: MultiFunction,
    variables: Vec<Variable>,
}

impl MultiFunctionProblem {
    pub fn new(function: MultiFunction) -> Self {
        MultiFunctionProblem {
            function,
            variables: Variable::numbered(function.dimension(), 0.0, 1.0),
        }
    }

    pub fn function(&self) -> MultiFunction {
        self.function
    }
}

impl MultiProblem for MultiFunctionProblem {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }

    fn objectives(&self) -> usize {
        self.function.objectives()
    }

    fn evaluate(&self, genes: &[f64]) -> Evaluation {
        Evaluation::unconstrained(self.function.value(genes))
    }
}
