"""Runs the peers of dlga's single-objective robustness benchmark (pygmo's sga archipelago and
DEAP's island GA) over the standard functions and writes their medians to DIR/peers.csv, which
`ga-quality --suite --peers DIR` reads into its table. See docs/guide/benchmarks.md.

    python3 scripts/peers/run_peers.py --out DIR [--seeds 10] [--peer pygmo] [--function ackley]
"""

import argparse
import csv
import os
import statistics
import sys
import time
from collections import namedtuple

import deap_peer
import pygmo_peer
from functions import NAMES

Budget = namedtuple("Budget", "islands population generations interval")

PEERS = {"pygmo": pygmo_peer.best, "deap": deap_peer.best}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="directory for peers.csv")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--peer", action="append", choices=list(PEERS), help="default: both")
    parser.add_argument("--function", action="append", choices=NAMES, help="default: all")
    parser.add_argument("--dimension", action="append", type=int, help="default: 10 and 30")
    # The budget and island model of configs/rastrigin.toml.
    parser.add_argument("--islands", type=int, default=4)
    parser.add_argument("--population", type=int, default=20)
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--interval", type=int, default=10)
    args = parser.parse_args()
    budget = Budget(args.islands, args.population, args.generations, args.interval)
    if budget.generations % budget.interval != 0 or budget.interval < 2:
        sys.exit("--generations must be a multiple of --interval, which must be at least 2")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = []
    for peer in args.peer or list(PEERS):
        for name in args.function or NAMES:
            for dimension in args.dimension or [10, 30]:
                start = time.perf_counter()
                bests = [PEERS[peer](name, dimension, budget, seed) for seed in seeds]
                seconds = time.perf_counter() - start
                median = statistics.median(bests)
                print(
                    f"{peer:6} {name:10} {dimension:3}D: median {median:.6g} "
                    f"(min {min(bests):.6g}, max {max(bests):.6g}) in {seconds:.1f} s",
                    flush=True,
                )
                rows.append([peer, name, dimension, len(bests), median, min(bests), max(bests)])
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "peers.csv"), "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(["peer", "function", "dimension", "seeds", "median", "min", "max"])
        writer.writerows(rows)


if __name__ == "__main__":
    main()
