"""The standard functions of crates/ga/src/problem/functions.rs, written identically (same
formulas, constants and bounds), so that the peers minimise exactly what dlga minimises.

Every global minimum is 0: at x_i = 0 for sphere, Rastrigin, Ackley and Griewank, at x_i = 1 for
Rosenbrock and at x_i = 420.968746359982 for Schwefel (each coordinate, any dimension).
"""

import math

SCHWEFEL_OFFSET = 418.9828872724338

BOUNDS = {
    "sphere": (-5.12, 5.12),
    "rastrigin": (-5.12, 5.12),
    "ackley": (-32.768, 32.768),
    "rosenbrock": (-5.0, 10.0),
    "griewank": (-600.0, 600.0),
    "schwefel": (-500.0, 500.0),
}

# The order of dlga's Function::ALL, used for the rows of the results file.
NAMES = list(BOUNDS)


def sphere(x):
    return sum(v * v for v in x)


def rastrigin(x):
    return 10.0 * len(x) + sum(v * v - 10.0 * math.cos(2.0 * math.pi * v) for v in x)


def ackley(x):
    n = len(x)
    s2 = sum(v * v for v in x) / n
    sc = sum(math.cos(2.0 * math.pi * v) for v in x) / n
    return -20.0 * math.exp(-0.2 * math.sqrt(s2)) - math.exp(sc) + 20.0 + math.e


def rosenbrock(x):
    return sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2 for a, b in zip(x, x[1:]))


def griewank(x):
    s = sum(v * v for v in x) / 4000.0
    p = 1.0
    for i, v in enumerate(x):
        p *= math.cos(v / math.sqrt(i + 1))
    return s - p + 1.0


def schwefel(x):
    return SCHWEFEL_OFFSET * len(x) - sum(v * math.sin(math.sqrt(abs(v))) for v in x)


FUNCTIONS = {f.__name__: f for f in (sphere, rastrigin, ackley, rosenbrock, griewank, schwefel)}
