"""pygmo's nsga2 (its default operators) on islands shaped like dlga's NSGA-II islands: a one-way
ring in which every `interval` generations each island sends its `migrants` best by non-dominated
sorting and crowding (pygmo.select_best_N_mo, NSGA-II's crowded comparison) to the next island,
which takes them in as NSGA-II takes children: residents and immigrants together, the best
`population` of them by the same comparison stay (immigrants equal to a resident are skipped).

As in pygmo_peer.py, pygmo's archipelago object does not step the islands (its threads make which
migrant arrives depend on timing); the populations are evolved one after the other, every
emigrant is chosen before any island takes one in, and dlga's count is kept: the random start is
generation 0, so the first evolution is interval - 1 nsga2 generations and each later one
`interval`, population x generations evaluations per island in all.

Every evaluation is also offered to a non-dominated archive (the problem records what it
evaluates), the counterpart of dlga's run archive."""

import numpy as np
import pygmo as pg

from multi_functions import DIMENSIONS, OBJECTIVES, value
from pareto import Archive


class Problem:
    """A test problem as a pygmo user-defined problem; `seen` collects every evaluation."""

    seen = []

    def __init__(self, name):
        self.name = name

    def fitness(self, x):
        f = value(self.name, list(x))
        Problem.seen.append(f)
        return f

    def get_bounds(self):
        n = DIMENSIONS[self.name]
        return [0.0] * n, [1.0] * n

    def get_nobj(self):
        return OBJECTIVES[self.name]

    def get_name(self):
        return self.name


def migrate(populations, count):
    """One ring migration (see the module's doc)."""
    emigrants = []
    for p in populations:
        best = pg.select_best_N_mo(p.get_f(), count)
        emigrants.append([(p.get_x()[i], p.get_f()[i]) for i in best])
    for i, incoming in enumerate(emigrants):
        destination = populations[(i + 1) % len(populations)]
        xs, fs = destination.get_x(), destination.get_f()
        incoming = [(x, f) for x, f in incoming if not any(np.array_equal(x, r) for r in xs)]
        if not incoming:
            continue
        pooled = np.vstack([fs] + [f for _, f in incoming])
        kept = set(pg.select_best_N_mo(pooled, len(xs)).tolist())
        leaving = [j for j in range(len(xs)) if j not in kept]
        arriving = [k for k in range(len(incoming)) if len(xs) + k in kept]
        for j, k in zip(leaving, arriving):
            destination.set_xf(j, incoming[k][0], incoming[k][1])


def run(name, budget, seed):
    """One seeded run: (the objectives of every member of the final populations, the
    non-dominated set of every evaluation, the number of evaluations)."""
    Problem.seen = []
    problem = pg.problem(Problem(name))
    seeds = [seed * 1000 + i for i in range(budget.islands)]
    populations = [pg.population(problem, budget.population, seed=s) for s in seeds]
    first = [pg.algorithm(pg.nsga2(gen=budget.interval - 1, seed=s)) for s in seeds]
    later = [pg.algorithm(pg.nsga2(gen=budget.interval, seed=s + 500)) for s in seeds]
    steps = budget.generations // budget.interval
    for step in range(steps):
        algorithms = first if step == 0 else later
        populations = [a.evolve(p) for a, p in zip(algorithms, populations)]
        if step + 1 < steps:
            migrate(populations, budget.migrants)
    archive = Archive(OBJECTIVES[name])
    for f in Problem.seen:
        archive.offer(f)
    final = np.vstack([p.get_f() for p in populations])
    return final, archive.points, len(Problem.seen)
