"""pygmo's sga (its default operators) on islands shaped like dlga's island model: a one-way ring
in which every `interval` generations the best member of each island replaces the worst of the
next island if it is better (what pygmo's select_best and fair_replace policies do at rate 1,
written out here; fair_replace is the closest pygmo policy to dlga's "worst").

pygmo's archipelago is not used to run this: it evolves its islands in threads and an island
pulls whatever its source has last pushed, so which migrant arrives can depend on thread timing
(in a trial, its migration log showed an island taking a migrant during the very first step).
Here the islands are pygmo populations evolved one after the other by pygmo's sga, and the
emigrants are all chosen before any island takes them in, as in dlga: a seeded run is
reproducible.

dlga counts the random start as generation 0 and migrates when 10, 20, ... generations are done;
so the first evolution here is the random population plus interval - 1 sga generations and each
later one interval generations: the same evaluations (population x generations per island) and
the same migration points."""

import pygmo as pg

from functions import BOUNDS, FUNCTIONS


class Function:
    """A standard function as a pygmo user-defined problem."""

    def __init__(self, name, dimension):
        self.name = name
        self.dimension = dimension

    def fitness(self, x):
        return [FUNCTIONS[self.name](x)]

    def get_bounds(self):
        lower, upper = BOUNDS[self.name]
        return [lower] * self.dimension, [upper] * self.dimension

    def get_name(self):
        return self.name


def migrate(populations):
    """One ring migration: island i's best replaces island i + 1's worst if it is better."""
    emigrants = [(p.get_x()[p.best_idx()], p.get_f()[p.best_idx()]) for p in populations]
    for i, (x, f) in enumerate(emigrants):
        destination = populations[(i + 1) % len(populations)]
        worst = destination.worst_idx()
        if f[0] < destination.get_f()[worst][0]:
            destination.set_xf(worst, x, f)


def best(name, dimension, budget, seed):
    """The best fitness found by one seeded run."""
    problem = pg.problem(Function(name, dimension))
    seeds = [seed * 1000 + i for i in range(budget.islands)]
    populations = [pg.population(problem, budget.population, seed=s) for s in seeds]
    first = [pg.algorithm(pg.sga(gen=budget.interval - 1, seed=s)) for s in seeds]
    later = [pg.algorithm(pg.sga(gen=budget.interval, seed=s + 500)) for s in seeds]
    steps = budget.generations // budget.interval
    for step in range(steps):
        algorithms = first if step == 0 else later
        populations = [a.evolve(p) for a, p in zip(algorithms, populations)]
        if step + 1 < steps:
            migrate(populations)
    return min(p.champion_f[0] for p in populations)
