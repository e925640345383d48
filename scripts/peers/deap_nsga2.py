"""DEAP's NSGA-II as in DEAP's own example (examples/ga/nsga2.py): parents by
tools.selTournamentDCD, bounded simulated binary crossover (eta 20, Pc 0.9 per pair) and bounded
polynomial mutation (eta 20, 1/n per gene) on every child, survivors by tools.selNSGA2 from
parents and children together; on islands shaped like dlga's: a one-way ring in which every
`interval` generations each island sends its `migrants` best by selNSGA2 (the crowded comparison)
to the next island, which takes them in as it takes children, selNSGA2 over residents and
immigrants (immigrants equal to a resident are skipped). The random start counts as generation 0,
as in dlga. Every evaluation is offered to a non-dominated archive, the counterpart of dlga's run
archive."""

import random

import numpy as np
from deap import base, creator, tools

from multi_functions import DIMENSIONS, OBJECTIVES, value
from pareto import Archive

for _m in (2, 3):
    creator.create(f"FitnessMin{_m}", base.Fitness, weights=(-1.0,) * _m)
    creator.create(f"Individual{_m}", list, fitness=getattr(creator, f"FitnessMin{_m}"))


def toolbox_for(name):
    n, m = DIMENSIONS[name], OBJECTIVES[name]
    toolbox = base.Toolbox()
    toolbox.register("attribute", random.uniform, 0.0, 1.0)
    toolbox.register(
        "individual", tools.initRepeat, getattr(creator, f"Individual{m}"), toolbox.attribute, n
    )
    toolbox.register("population", tools.initRepeat, list, toolbox.individual)
    toolbox.register("mate", tools.cxSimulatedBinaryBounded, low=0.0, up=1.0, eta=20.0)
    toolbox.register(
        "mutate", tools.mutPolynomialBounded, low=0.0, up=1.0, eta=20.0, indpb=1.0 / n
    )
    return toolbox


def run(name, budget, seed):
    """One seeded run: (the objectives of every member of the final populations, the
    non-dominated set of every evaluation, the number of evaluations)."""
    random.seed(seed)
    toolbox = toolbox_for(name)
    archive = Archive(OBJECTIVES[name])
    evaluations = 0

    def evaluate(individuals):
        nonlocal evaluations
        for ind in individuals:
            if not ind.fitness.valid:
                ind.fitness.values = tuple(value(name, ind))
                archive.offer(ind.fitness.values)
                evaluations += 1

    islands = []
    for _ in range(budget.islands):
        pop = toolbox.population(n=budget.population)
        evaluate(pop)
        islands.append(tools.selNSGA2(pop, len(pop)))  # assigns the crowding distances
    for done in range(1, budget.generations):
        for i, pop in enumerate(islands):
            offspring = [toolbox.clone(ind) for ind in tools.selTournamentDCD(pop, len(pop))]
            for a, b in zip(offspring[::2], offspring[1::2]):
                if random.random() <= 0.9:
                    toolbox.mate(a, b)
                toolbox.mutate(a)
                toolbox.mutate(b)
                del a.fitness.values, b.fitness.values
            evaluate(offspring)
            islands[i] = tools.selNSGA2(pop + offspring, budget.population)
        if (done + 1) % budget.interval == 0 and done + 1 < budget.generations:
            emigrants = [
                [toolbox.clone(ind) for ind in tools.selNSGA2(pop, budget.migrants)]
                for pop in islands
            ]
            for i, incoming in enumerate(emigrants):
                to = (i + 1) % len(islands)
                residents = islands[to]
                incoming = [x for x in incoming if not any(list(x) == list(r) for r in residents)]
                if incoming:
                    islands[to] = tools.selNSGA2(residents + incoming, budget.population)
    final = np.array([ind.fitness.values for pop in islands for ind in pop])
    return final, archive.points, evaluations
