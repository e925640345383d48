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
    """Simulations made until the best of any island is within `tolerance` of `target`."""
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
            return total
    return total


constants = {row["name"]: row for row in load("model/constants.json")}
modes = load("model/modes.json")["frequencies_hz"]
baseline = load("baseline/summary.json")
sensitivity = load("sensitivity/sensitivity.json")
fga, bga = load("fga/result.json"), load("bga/result.json")
fga_ba, bga_ba = load("fga/before_after.json"), load("bga/before_after.json")
best_known = min(fga["best_fitness"], bga["best_fitness"])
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
seconds_per_simulation = fga["wall_time_s"] * cores / max(fga["evaluations"], 1)
row("time per simulation", "> 600", seconds_per_simulation, "s", f"core-seconds, {cpu}")
row("GA run, float coding", f"{143.5 * 3600:.0f}", fga["wall_time_s"], "s", f"{fga['evaluations']} simulations on {cores} cores (paper: ~800 runs, 143.5 h)")
row("GA run, binary coding", f"{247 * 3600:.0f}", bga["wall_time_s"], "s", f"{bga['evaluations']} simulations (paper: 247 h)")
fe, be = evaluations_to_within("fga", best_known), evaluations_to_within("bga", best_known)
row("simulations to within 0.1 % of the best, FGA", "~800", fe, "", "one seed")
row("simulations to within 0.1 % of the best, BGA", "about the same", be, "", "one seed")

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
lines += ["", "## Figures", "",
          "- before and after, speed and acceleration at gearbox and differential: `fga/before_after.png`",
          "- their spectra to 1.5 kHz: `fga/spectra_before_after.png`",
          "- convergence: `fga/convergence.png`, `bga/convergence.png`",
          "- sensitivity: `sensitivity/sensitivity.png`; frequency response: `model/frf.png`; baseline: `baseline/trace.png`", ""]
with open(os.path.join(out, "REPORT.md"), "w") as f:
    f.write("\n".join(lines))
