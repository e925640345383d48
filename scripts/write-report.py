#!/usr/bin/env python3
"""Writes REPORT.md from the files scripts/reproduce-paper.sh leaves in its output directory:
the table "paper against measured", the modes, the sensitivity ranking and links to the figures.
Every measured cell of the main table is a number (tests/report_quick.rs checks it)."""

import csv
import json
import os
import platform
import sys

out, quick = sys.argv[1], sys.argv[2] == "1"


def load(path):
    with open(os.path.join(out, path)) as f:
        return json.load(f)


def evaluations_to_within(run_dir, target, tolerance=1e-3):
    """Simulations made until the best of any island is within `tolerance` of `target`, and
    whether it got there (if not: all the run's simulations, a lower bound)."""
    rows = list(csv.DictReader(open(os.path.join(out, run_dir, "history.csv"))))
    by_generation = {}
    for row in rows:
        g = int(row["generation"])
        best, evals = by_generation.get(g, (float("inf"), 0))
        by_generation[g] = (min(best, float(row["best"])), evals + int(row["evaluations"]))
    total = 0
    for g in sorted(by_generation):
        best, evals = by_generation[g]
        total += evals
        if best <= target * (1 + tolerance):
            return total, True
    return total, False


def seed_runs(coding):
    """The seed study's runs of one coding: result, wall and CPU seconds (from bash's `time`)."""
    runs = []
    for name in sorted(os.listdir(os.path.join(out, "seeds")) if os.path.isdir(os.path.join(out, "seeds")) else []):
        if not name.startswith(coding + "-"):
            continue
        try:
            result = load(f"seeds/{name}/result.json")
            with open(os.path.join(out, "seeds", name, "time.txt")) as f:
                wall, user, system = (float(x) for x in f.read().split()[-3:])
        except (OSError, ValueError):
            continue  # a run still going, or cut short
        runs.append({"dir": f"seeds/{name}", "seed": result["seed"], "result": result,
                     "wall": wall, "cpu": user + system})
    return sorted(runs, key=lambda r: r["seed"])


def median(values):
    v = sorted(values)
    n = len(v)
    return float("nan") if n == 0 else (v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2]))


constants = {row["name"]: row for row in load("model/constants.json")}
modes = load("model/modes.json")["frequencies_hz"]
baseline = load("baseline/summary.json")
sensitivity = load("sensitivity/sensitivity.json")
fga, bga = load("fga/result.json"), load("bga/result.json")
fga_ba, bga_ba = load("fga/before_after.json"), load("bga/before_after.json")
seeds = {"fga": seed_runs("fga"), "bga": seed_runs("bga")}
best_known = min([fga["best_fitness"], bga["best_fitness"]]
                 + [r["result"]["best_fitness"] for runs in seeds.values() for r in runs])
for runs in seeds.values():
    for r in runs:
        r["to_within"], r["reached"] = evaluations_to_within(r["dir"], best_known)
cores = os.cpu_count() or 1
cpu = platform.processor() or platform.machine()
try:
    with open("/proc/cpuinfo") as f:
        cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
except (OSError, StopIteration):
    pass

rows = []


def row(quantity, paper, measured, unit, note):
    rows.append((quantity, paper, measured, unit, note))


for name, printed_xi, printed_rt in [("shaft1", 3.84604, 2.70e-4), ("shaft2", 48.16546, 5.95e-4), ("axle", 0.95389, 5.57e-4)]:
    c = constants[name]
    row(f"impedance xi of {name}", f"{printed_xi}", c["impedance"], "N m s/rad",
        "derived from the stated J, G, rho" + ("" if abs(c["impedance"] / printed_xi - 1) < 0.01 else
        f"; the printed value is {100 * (printed_xi / c['impedance'] - 1):+.0f} % off and fits neither its J nor its G"))
    row(f"round trip 2 l / c of {name}", f"{printed_rt:.3g}", c["round_trip_s"], "s",
        "" if abs(c["round_trip_s"] / printed_rt - 1) < 0.01 else "the printed time fits a different length or modulus")
genes = fga["best_genes"]
for name, paper, unit in [("flywheel.inertia", 0.4, "kg m^2"), ("clutch.stiffness", 400.0, "N m/rad"), ("lash.gap", 0.04, "rad")]:
    value = genes[name]
    note = ""
    if abs(value - paper) <= 1e-6 * abs(paper):
        note = "the paper's value"
    elif name == "lash.gap" and value < paper:
        note = "a smaller gap lowers the impact; the first shuffle swing hardly depends on it (sensitivity below)"
    row(f"optimum {name} (FGA)", f"{paper}", value, unit, note)
for key, label, paper in [
    ("gearbox_out_speed_first_peak", "first peak of gearbox output speed", 13.60),
    ("differential_out_speed_first_peak", "first peak of differential output speed", 13.60),
    ("gearbox_out_accel_peak", "peak acceleration of gearbox output", 16.60),
    ("differential_out_accel_peak", "peak acceleration of differential output", 19.40),
]:
    row(f"reduction of the {label}", f"{paper}", fga_ba[key]["reduction_percent"], "%",
        "lash stiffness, damping and location are assumptions here; they set the impact")
# Times from the seed study's CPU seconds: the machine may have been shared while it ran.
fga_cpu = median([r["cpu"] for r in seeds["fga"]])
bga_cpu = median([r["cpu"] for r in seeds["bga"]])
seconds_per_simulation = median([r["cpu"] / max(r["result"]["evaluations"], 1) for r in seeds["fga"]])
row("time per simulation", "> 600", seconds_per_simulation, "s",
    f"CPU seconds per simulation of a whole FGA run (GA and bus included), {cpu}")
row("GA run, float coding", f"{143.5 * 3600:.0f}", fga_cpu, "s",
    f"median CPU seconds over the seeds, one core; {fga['evaluations']} simulations for seed 1 (paper: ~800 runs, 143.5 h)")
row("GA run, binary coding", f"{247 * 3600:.0f}", bga_cpu, "s",
    f"median CPU seconds over the seeds, one core; {bga['evaluations']} simulations for seed 1 (paper: 247 h)")
n_seeds = min(len(seeds["fga"]), len(seeds["bga"]))
for coding, label, paper in [("fga", "FGA", "~800"), ("bga", "BGA", "about the same")]:
    runs = seeds[coding]
    reached = sum(r["reached"] for r in runs)
    row(f"simulations to within 0.1 % of the best, {label}, median", paper,
        median([r["to_within"] for r in runs]), "",
        f"{len(runs)} seeds, {reached} came within 0.1 %")
row("CPU time of a GA run, BGA / FGA, median", f"{247 / 143.5:.2f}", bga_cpu / fga_cpu, "",
    f"{n_seeds} seeds each; CPU seconds, which the other work on the machine does not inflate")

lines = ["# The paper's study, reproduced", ""]
if quick:
    lines += ["**Quick mode**: a tiny GA and a 0.2 s window check the pipeline; these are not the study's numbers.", ""]
lines += [f"Machine: {cpu}, {cores} cores. Configs: `configs/paper.toml` (FGA), `configs/paper-bga.toml` (BGA).", "",
          "| quantity | paper | measured | unit | note |", "|---|---|---|---|---|"]
for quantity, paper, measured, unit, note in rows:
    lines.append(f"| {quantity} | {paper} | {measured:.6g} | {unit} | {note} |")
lines += ["", f"Best fitness: FGA {fga['best_fitness']:.6g}, BGA {bga['best_fitness']:.6g} "
          f"(original design {fga_ba['gearbox_out_speed_first_peak']['original']:.6g} rad/s).", "",
          "## Natural frequencies (lash closed, shafts exact)", "",
          ", ".join(f"{f:.1f}" for f in modes) + " Hz; the paper's spectra show contributions near 230 Hz and 1000 Hz.", "",
          "## Sensitivity ranking (one at a time, +-10 %)", "", "| rank | parameter | elasticity |", "|---|---|---|"]
for i, f in enumerate(sensitivity["factors"][:12]):
    lines.append(f"| {i + 1} | {f['path']} | {f['elasticity']:.4f} |")
by_seed = {c: {r["seed"]: r for r in seeds[c]} for c in seeds}
lines += ["", "## Float against binary coding over seeds", "",
          f"Each coding run with {n_seeds} seeds ({', '.join(str(k) for k in sorted(set(by_seed['fga']) & set(by_seed['bga'])))}; "
          f"`seeds/`), one evaluator thread each. Best known fitness "
          f"{best_known:.6g}. \"To 0.1 %\": simulations made until the best individual of any island was within "
          "0.1 % of it (a run that never got there counts with all its simulations). Wall times were taken while "
          "other work shared the machine; CPU times (user + system) are the comparable figure.", "",
          "| seed | FGA to 0.1 % | FGA best | FGA simulations | FGA wall s | FGA CPU s | BGA to 0.1 % | BGA best | BGA simulations | BGA wall s | BGA CPU s |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
for seed in sorted(set(by_seed["fga"]) & set(by_seed["bga"])):
    cells = []
    for c in ("fga", "bga"):
        r = by_seed[c][seed]
        cells += [f"{r['to_within']}" + ("" if r["reached"] else " (not reached)"), f"{r['result']['best_fitness']:.6g}",
                  f"{r['result']['evaluations']}", f"{r['wall']:.0f}", f"{r['cpu']:.0f}"]
    lines.append(f"| {seed} | " + " | ".join(cells) + " |")
med = {c: (median([r["to_within"] for r in seeds[c]]), median([r["cpu"] for r in seeds[c]]),
           median([r["result"]["evaluations"] for r in seeds[c]])) for c in seeds}
if n_seeds:
    same_evals = abs(med["bga"][0] / med["fga"][0] - 1) <= 0.3
    lines += ["", f"Medians: to 0.1 %, FGA {med['fga'][0]:.0f} and BGA {med['bga'][0]:.0f} simulations; "
              f"CPU per run, FGA {med['fga'][1]:.0f} s and BGA {med['bga'][1]:.0f} s (ratio {med['bga'][1] / med['fga'][1]:.2f}); "
              f"simulations per run, FGA {med['fga'][2]:.0f} and BGA {med['bga'][2]:.0f}.", "",
              "The paper's claims: *about the same number of evaluations* "
              + ("holds" if same_evals else "does not quite hold")
              + f" here: the BGA needs {med['bga'][0] / med['fga'][0]:.2f} times the FGA's simulations to come within 0.1 %. "
              "*Binary coding takes about twice the time* "
              + ("holds" if med["bga"][1] / med["fga"][1] > 1.5 else "does not hold")
              + f": a BGA run costs {med['bga'][1] / med['fga'][1]:.2f} times the CPU of an FGA run. Its coarse grid "
              "(precision 1e-4, 0.01, 1e-5) makes it breed genomes it has already seen, which the fitness cache answers "
              f"without a simulation (it made {med['bga'][2]:.0f} simulations per run against the FGA's {med['fga'][2]:.0f}), "
              f"and decoding a chromosome costs microseconds against {1000 * seconds_per_simulation:.0f} ms per simulation. "
              "The paper's 247 h against 143.5 h more likely came from its Matlab toolbox's overhead, or from a cache it "
              "did not have, than from the coding itself."]
lines += ["", "## Figures", "",
          "- before and after, speed and acceleration at gearbox and differential: `fga/before_after.png`",
          "- their spectra to 1.5 kHz: `fga/spectra_before_after.png`",
          "- convergence: `fga/convergence.png`, `bga/convergence.png`",
          "- sensitivity: `sensitivity/sensitivity.png`; frequency response: `model/frf.png`; baseline: `baseline/trace.png`", ""]
with open(os.path.join(out, "REPORT.md"), "w") as f:
    f.write("\n".join(lines))
