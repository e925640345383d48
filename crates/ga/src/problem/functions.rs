//! The standard test functions (sphere, Rastrigin, Ackley, Rosenbrock, Griewank, Schwefel) in any
//! dimension, with their usual bounds and known optimum, so that the GA's quality can be measured
//! against published figures before it is trusted with the driveline.

use super::{Problem, Variable};
use std::f64::consts::{E, PI};

/// Which standard function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Function {
    Sphere,
    Rastrigin,
    Ackley,
    Rosenbrock,
    Griewank,
    Schwefel,
}

impl Function {
    /// Every function, in the order used in messages.
    pub const ALL: [Function; 6] = [
        Function::Sphere,
        Function::Rastrigin,
        Function::Ackley,
        Function::Rosenbrock,
        Function::Griewank,
        Function::Schwefel,
    ];

    /// The name used in `[problem] kind = "..."`.
    pub fn name(self) -> &'static str {
        match self {
            Function::Sphere => "sphere",
            Function::Rastrigin => "rastrigin",
            Function::Ackley => "ackley",
            Function::Rosenbrock => "rosenbrock",
            Function::Griewank => "griewank",
            Function::Schwefel => "schwefel",
        }
    }

    pub fn from_name(name: &str) -> Option<Function> {
        Function::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The usual search box, the same for every coordinate (as in pagmo2 and the CEC suites).
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Function::Sphere | Function::Rastrigin => (-5.12, 5.12),
            Function::Ackley => (-32.768, 32.768),
            Function::Rosenbrock => (-5.0, 10.0),
            Function::Griewank => (-600.0, 600.0),
            Function::Schwefel => (-500.0, 500.0),
        }
    }

    /// The coordinate of the global minimum (the same in every dimension); the minimum is 0.
    pub fn optimum_coordinate(self) -> f64 {
        match self {
            Function::Rosenbrock => 1.0,
            // The classical 420.9687 is rounded; this is the stationary point to f64 precision.
            Function::Schwefel => 420.968_746_359_982,
            _ => 0.0,
        }
    }

    /// The function value at `x`.
    pub fn value(self, x: &[f64]) -> f64 {
        let n = x.len() as f64;
        match self {
            Function::Sphere => x.iter().map(|v| v * v).sum(),
            Function::Rastrigin => {
                10.0 * n
                    + x.iter()
                        .map(|v| v * v - 10.0 * (2.0 * PI * v).cos())
                        .sum::<f64>()
            }
            Function::Ackley => {
                if x.is_empty() {
                    return 0.0;
                }
                let s2 = x.iter().map(|v| v * v).sum::<f64>() / n;
                let sc = x.iter().map(|v| (2.0 * PI * v).cos()).sum::<f64>() / n;
                -20.0 * (-0.2 * s2.sqrt()).exp() - sc.exp() + 20.0 + E
            }
            Function::Rosenbrock => x
                .windows(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum(),
            Function::Griewank => {
                let s = x.iter().map(|v| v * v).sum::<f64>() / 4000.0;
                let p: f64 = x
                    .iter()
                    .enumerate()
                    .map(|(i, v)| (v / ((i + 1) as f64).sqrt()).cos())
                    .product();
                s - p + 1.0
            }
            Function::Schwefel => {
                418.982_887_272_433_8 * n - x.iter().map(|v| v * v.abs().sqrt().sin()).sum::<f64>()
            }
        }
    }
}

/// A standard function in a given dimension, as a [`Problem`]; variables are named `x0`, `x1`, ...
#[derive(Debug, Clone)]
pub struct StandardFunction {
    function: Function,
    variables: Vec<Variable>,
}

impl StandardFunction {
    pub fn new(function: Function, dimension: usize) -> Self {
        let (lower, upper) = function.bounds();
        StandardFunction {
            function,
            variables: Variable::numbered(dimension, lower, upper),
        }
    }

    pub fn function(&self) -> Function {
        self.function
    }

    /// The known global minimiser; its value is 0 (up to rounding).
    pub fn optimum(&self) -> Vec<f64> {
        vec![self.function.optimum_coordinate(); self.variables.len()]
    }
}

impl Problem for StandardFunction {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }

    fn evaluate(&self, genes: &[f64]) -> f64 {
        self.function.value(genes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimum_is_zero_and_inside_bounds() {
        for f in Function::ALL {
            for dim in [1, 2, 10] {
                let p = StandardFunction::new(f, dim);
                let x = p.optimum();
                let v = p.evaluate(&x);
                assert!(v.abs() < 1e-9, "{} {dim}D optimum value {v}", f.name());
                let (lo, hi) = f.bounds();
                assert!(x.iter().all(|c| (lo..=hi).contains(c)));
                // A point away from the optimum is worse (1-D Rosenbrock has no terms: constant).
                if f == Function::Rosenbrock && dim == 1 {
                    continue;
                }
                let y: Vec<f64> = x.iter().map(|c| c + 0.5).collect();
                assert!(p.evaluate(&y) > v, "{}", f.name());
            }
        }
    }

    #[test]
    fn known_values() {
        // Rastrigin at (1, 1): 2 * (1 - 10 cos(2 pi) + 10) = 2.
        assert!((Function::Rastrigin.value(&[1.0, 1.0]) - 2.0).abs() < 1e-12);
        // Rosenbrock at the origin: (1 - 0)^2 = 1 per pair.
        assert_eq!(Function::Rosenbrock.value(&[0.0, 0.0, 0.0]), 2.0);
        assert_eq!(Function::Sphere.value(&[3.0, 4.0]), 25.0);
    }
}
