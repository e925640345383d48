"""DEAP's standard GA (algorithms.eaSimple) on islands, the island model of DEAP's own example
(examples/ga/onemax_island.py) with dlga's shape: eaSimple runs `interval` generations on each
island, then tools.migRing moves the best member of each island to the next one (one way),
where it replaces the worst.

DEAP has no default operators; these are the real-coded ones of its own examples, with the rates
dlga uses: simulated binary crossover and polynomial mutation, both bounded, eta 20, Pc 0.9 per
pair, every child through mutation with probability 1/n per gene, tournament of 3, no elitism
(eaSimple replaces the whole population; the hall of fame keeps the best ever found, which is
the figure reported, as dlga reports its best so far). The random start counts as generation 0,
as in dlga, so the first eaSimple call runs interval - 1 generations."""

import random

from deap import algorithms, base, creator, tools

from functions import BOUNDS, FUNCTIONS

creator.create("FitnessMin", base.Fitness, weights=(-1.0,))
creator.create("Individual", list, fitness=creator.FitnessMin)


def toolbox_for(name, dimension):
    lower, upper = BOUNDS[name]
    function = FUNCTIONS[name]
    toolbox = base.Toolbox()
    toolbox.register("attribute", random.uniform, lower, upper)
    toolbox.register(
        "individual", tools.initRepeat, creator.Individual, toolbox.attribute, dimension
    )
    toolbox.register("population", tools.initRepeat, list, toolbox.individual)
    toolbox.register("evaluate", lambda x: (function(x),))
    toolbox.register("mate", tools.cxSimulatedBinaryBounded, eta=20.0, low=lower, up=upper)
    toolbox.register(
        "mutate",
        tools.mutPolynomialBounded,
        eta=20.0,
        low=lower,
        up=upper,
        indpb=1.0 / dimension,
    )
    toolbox.register("select", tools.selTournament, tournsize=3)
    return toolbox


def best(name, dimension, budget, seed):
    """The best fitness found by one seeded island run."""
    random.seed(seed)
    toolbox = toolbox_for(name, dimension)
    islands = [toolbox.population(n=budget.population) for _ in range(budget.islands)]
    hall = tools.HallOfFame(1)
    for island in islands:
        for member in island:
            member.fitness.values = toolbox.evaluate(member)
        hall.update(island)
    done = 1
    while done < budget.generations:
        step = min(budget.interval - done % budget.interval, budget.generations - done)
        for i, island in enumerate(islands):
            islands[i], _ = algorithms.eaSimple(
                island, toolbox, cxpb=0.9, mutpb=1.0, ngen=step, halloffame=hall, verbose=False
            )
        done += step
        if done < budget.generations:
            tools.migRing(islands, 1, tools.selBest, replacement=tools.selWorst)
    return hall[0].fitness.values[0]
