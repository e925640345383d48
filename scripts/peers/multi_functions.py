"""The multi-objective test problems of crates/ga/src/problem/multi_functions.rs, written
identically (same formulas and dimensions, every variable in [0, 1]), so that the peers minimise
exactly what dlga minimises: ZDT1, ZDT2 and ZDT3 (two objectives, 30 variables) and DTLZ2 (three
objectives, 12 variables)."""

import math

DIMENSIONS = {"zdt1": 30, "zdt2": 30, "zdt3": 30, "dtlz2": 12}
OBJECTIVES = {"zdt1": 2, "zdt2": 2, "zdt3": 2, "dtlz2": 3}

# The order of dlga's MultiFunction::ALL.
NAMES = list(DIMENSIONS)


def zdt(name, x):
    f1 = x[0]
    g = 1.0 + 9.0 * sum(x[1:]) / max(len(x) - 1, 1)
    r = f1 / g
    if name == "zdt1":
        h = 1.0 - math.sqrt(r)
    elif name == "zdt2":
        h = 1.0 - r * r
    else:
        h = 1.0 - math.sqrt(r) - r * math.sin(10.0 * math.pi * f1)
    return [f1, g * h]


def dtlz2(x):
    g = sum((v - 0.5) ** 2 for v in x[2:])
    a, b = x[0] * math.pi / 2.0, x[1] * math.pi / 2.0
    return [
        (1.0 + g) * math.cos(a) * math.cos(b),
        (1.0 + g) * math.cos(a) * math.sin(b),
        (1.0 + g) * math.sin(a),
    ]


def value(name, x):
    """The objectives of problem `name` at `x`."""
    return dtlz2(x) if name == "dtlz2" else zdt(name, x)
