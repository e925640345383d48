#!/usr/bin/env bash
# Reproduces the paper's study from a fresh clone and writes report/ (or the --out directory):
# derived shaft constants against the printed ones, frequency response and modes, the baseline
# simulation, the sensitivity ranking, the GA with float and binary coding, the optimised design
# against the original, the Pareto front of shuffle against clonk (NSGA-II), and REPORT.md with
# the table "paper against measured" (written by the `report` binary, src/cli/report.rs).
#
#   scripts/reproduce-paper.sh [--quick] [--out DIR] [--seeds N] [--seed-threads K]
#
# --quick: a small GA (2 islands x 6, 3 generations), a 0.2 s window, no Morris screening and two
# seeds, so that CI can run the whole pipeline in seconds; its numbers are not the study's, so it
# writes to target/report-quick/ unless --out says where, and refuses to write into report/.
# --seeds N: FGA and BGA are each run with seeds 1..N (default 10) for the comparison of codings;
# --seed-threads K: evaluator threads for those runs (default: one per core). With K=1 and another
# job on the machine, the wall times stay comparable; the script also records CPU times.
# Binaries (driveline, coordinator, report) come from BIN_DIR (default target/release; built here
# if missing).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
quick=0
out=
seeds=10
seed_threads=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --quick) quick=1 ;;
    --out) out=$2; shift ;;
    --seeds) seeds=$2; shift ;;
    --seed-threads) seed_threads=(--local-evaluators "$2"); shift ;;
    *) sed -n '2,17p' "$0"; exit 2 ;;
  esac
  shift
done
# The directory a path names, symbolic links resolved, whether it exists yet or not.
resolve() {
  if [[ -d $1 ]]; then
    (cd "$1" && pwd -P)
  else
    printf '%s/%s\n' "$(resolve "$(dirname "$1")")" "$(basename "$1")"
  fi
}
if [[ -z $out ]]; then
  [[ $quick == 1 ]] && out="$here/target/report-quick" || out="$here/report"
fi
if [[ $quick == 1 ]]; then
  committed=$(resolve "$here/report")
  case $(resolve "$out") in
    "$committed" | "$committed"/*)
      echo "error: --quick would write its throw-away numbers into report/, which holds the study's; give another --out, or leave --out away (target/report-quick/)" >&2
      exit 2 ;;
  esac
fi
bin_dir=${BIN_DIR:-$here/target/release}
if [[ ! -x $bin_dir/driveline || ! -x $bin_dir/coordinator || ! -x $bin_dir/report ]]; then
  (cd "$here" && cargo build --release --bin driveline --bin coordinator --bin report)
fi
bin_dir=$(cd "$bin_dir" && pwd)
mkdir -p "$out"
out=$(cd "$out" && pwd)
# Run inside the output directory with relative paths, so the logs kept in it name no machine paths.
cd "$out"
cfg="$here/configs/paper.toml"
bga="$here/configs/paper-bga.toml"
model_sets=()
ga_sets=()
sens_args=(--trajectories 10)
if [[ $quick == 1 ]]; then
  model_sets=(--set simulation.duration=0.2)
  ga_sets=(--islands 2 --generations 3 --set ga.population=6 --set simulation.duration=0.2)
  sens_args=(--trajectories 0)
  seeds=2
fi
step() { printf '== %s\n' "$*" >&2; }

step "constants, frequency response, modes"
mkdir -p "model" "baseline"
"$bin_dir/driveline" constants --config "$cfg" --out "model" > "model/constants.txt"
"$bin_dir/driveline" frf --config "$cfg" --out "model" --fmax 1500 --points 1500 --plot > "model/frf.txt"
"$bin_dir/driveline" modes --config "$cfg" --out "model" --fmax 3000 > "model/modes.txt"
step "baseline simulation"
"$bin_dir/driveline" simulate --config "$cfg" ${model_sets[@]+"${model_sets[@]}"} --out "baseline" --plot > "baseline/simulate.txt"
step "sensitivity"
"$bin_dir/driveline" sensitivity --config "$cfg" ${model_sets[@]+"${model_sets[@]}"} "${sens_args[@]}" --out "sensitivity" --plot > "sensitivity.txt"
# Each GA run replaces the one the last reproduction left in its directory (the coordinator
# refuses a directory that holds a run without --overwrite).
step "GA, float coding"
"$bin_dir/coordinator" --config "$cfg" ${ga_sets[@]+"${ga_sets[@]}"} --quiet --overwrite --run-id "fga-$$" --out "fga" > "fga.txt"
step "GA, binary coding"
"$bin_dir/coordinator" --config "$bga" ${ga_sets[@]+"${ga_sets[@]}"} --quiet --overwrite --run-id "bga-$$" --out "bga" > "bga.txt"
step "GA, several objectives (NSGA-II)"
"$bin_dir/coordinator" --config "$here/configs/paper-pareto.toml" ${ga_sets[@]+"${ga_sets[@]}"} --quiet --overwrite --run-id "pareto-$$" --out "pareto" > "pareto.txt"
step "the paper's optimum on the trade-off's model"
"$bin_dir/driveline" simulate --config "$here/configs/paper-pareto.toml" ${model_sets[@]+"${model_sets[@]}"} \
    --set flywheel.inertia=0.4 --set clutch.stiffness=400 --set lash.gap=0.04 --out "pareto/paper-optimum" > "pareto/paper-optimum.txt"
step "GA, several objectives over a wider design space (NSGA-II)"
"$bin_dir/coordinator" --config "$here/configs/paper-pareto-wide.toml" ${ga_sets[@]+"${ga_sets[@]}"} --quiet --overwrite --run-id "pareto-wide-$$" --out "pareto-wide" > "pareto-wide.txt"
# Each run's wall and CPU seconds go to time.txt beside its result: bash's `time` reports both.
# No figures: the times are the GA's (the figures of fga/ and bga/ show the same runs of seed 1).
TIMEFORMAT='%R %U %S'
for seed in $(seq 1 "$seeds"); do
  for coding in fga bga; do
    step "seed study: $coding, seed $seed of $seeds"
    [[ $coding == fga ]] && c=$cfg || c=$bga
    dir="seeds/$coding-$seed"
    mkdir -p "$dir"
    { time "$bin_dir/coordinator" --config "$c" ${ga_sets[@]+"${ga_sets[@]}"} ${seed_threads[@]+"${seed_threads[@]}"} \
        --seed "$seed" --quiet --overwrite --no-figures --run-id "$coding-$seed-$$" --out "$dir" > "$dir/run.txt" ; } 2> "$dir/time.txt"
  done
done
step "report"
quick_flag=()
[[ $quick == 1 ]] && quick_flag=(--quick)
"$bin_dir/report" . ${quick_flag[@]+"${quick_flag[@]}"}
echo "wrote REPORT.md in the output directory" >&2
