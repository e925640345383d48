"""Runs the peers of dlga's NSGA-II benchmark (pygmo's nsga2 and DEAP's NSGA-II, each on islands
shaped like dlga's) on ZDT1, ZDT2, ZDT3 and DTLZ2 and writes their fronts to
DIR/multi_peers.csv, from which `ga-quality --multi --peers DIR` computes every hypervolume with
dlga's own code against the same reference points. See docs/guide/benchmarks.md.

    python3 scripts/peers/run_multi_peers.py --out DIR [--seeds 10] [--peer pygmo] [--problem zdt1]

Each row of multi_peers.csv is one point: peer, problem, seed, the set it belongs to (`final`:
every member of the run's final populations; `archive`: the non-dominated set of every evaluation
of the run), the run's evaluations and the objectives f1, f2, f3 (f3 empty for two objectives).
"""

import argparse
import csv
import os
import sys
import time
from collections import namedtuple

import deap_nsga2
import pygmo_nsga2
from multi_functions import NAMES

Budget = namedtuple("Budget", "islands population generations interval migrants")

PEERS = {"pygmo": pygmo_nsga2.run, "deap": deap_nsga2.run}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="directory for multi_peers.csv")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--peer", action="append", choices=list(PEERS), help="default: both")
    parser.add_argument("--problem", action="append", choices=NAMES, help="default: all")
    # The budget and island model of configs/zdt1.toml.
    parser.add_argument("--islands", type=int, default=4)
    parser.add_argument("--population", type=int, default=20)
    parser.add_argument("--generations", type=int, default=250)
    parser.add_argument("--interval", type=int, default=5)
    parser.add_argument("--migrants", type=int, default=2)
    args = parser.parse_args()
    budget = Budget(
        args.islands, args.population, args.generations, args.interval, args.migrants
    )
    if budget.generations % budget.interval != 0 or budget.interval < 2:
        sys.exit("--generations must be a multiple of --interval, which must be at least 2")
    if budget.population % 4 != 0:
        sys.exit("--population must be a multiple of 4 (pygmo's nsga2 and DEAP's selTournamentDCD)")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = []
    for peer in args.peer or list(PEERS):
        for name in args.problem or NAMES:
            start = time.perf_counter()
            for seed in seeds:
                final, archive, evaluations = PEERS[peer](name, budget, seed)
                for kind, points in (("final", final), ("archive", archive)):
                    for f in points:
                        f = [repr(float(v)) for v in f] + [""] * (3 - len(f))
                        rows.append([peer, name, seed, kind, evaluations] + f)
            seconds = time.perf_counter() - start
            print(
                f"{peer:6} {name:6}: {len(seeds)} seeds, {evaluations} evaluations each, "
                f"in {seconds:.1f} s",
                flush=True,
            )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "multi_peers.csv"), "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(["peer", "problem", "seed", "set", "evaluations", "f1", "f2", "f3"])
        writer.writerows(rows)


if __name__ == "__main__":
    main()
