#!/usr/bin/env bash
# Distributed efficiency on the paper problem: evaluations per second of a coordinator with two
# evaluator processes (one thread each, over loopback TCP) against the same run evaluated by two
# in-process threads. Same config and seed, so both runs evaluate the same individuals.
#
#   scripts/bench-distributed.sh [GENERATIONS [ISLANDS [ROUNDS]]]   (default 5 generations of 2
#                                                                  islands x 20 members, 1 round)
#
# The machine's speed wanders between two runs by more than the effect measured, so with ROUNDS
# the two runs alternate that many times (the in-process run first in odd rounds, second in
# even ones) and the median of the rounds' ratios is printed too.
# Each run's CPU (user + system, every process) is printed beside its rate: the simulations cost
# the same in both, so what the distributed run takes more is the bus's, whatever the drift.
#
# PROCESSES=1 runs one evaluator process of two threads instead of two of one (one machine's
# node instead of two machines'): beside the default it shows what splitting every generation
# between two nodes' queues costs, with the second process's own threads. Binaries come from
# target/release (cargo build --release), or set BIN_DIR. EVALUATOR_ARGS adds flags to every
# evaluator (e.g. EVALUATOR_ARGS="--prefetch 16").
set -euo pipefail
generations=${1:-5}
islands=${2:-2}
rounds=${3:-1}
processes=${PROCESSES:-2}
case $processes in
  1 | 2) ;;
  *) echo "error: PROCESSES is $processes; it must be 1 or 2 (the two threads of the in-process run)" >&2; exit 1 ;;
esac
threads=$((2 / processes))
bin_dir=${BIN_DIR:-$(dirname "$0")/../target/release}
config=$(dirname "$0")/../configs/paper.toml
work=$(mktemp -d)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
# No figures: the rate is the GA's (result.json's wall time ends before them), and so is the CPU.
common=(--config "$config" --islands "$islands" --generations "$generations" --seed 1 --quiet --no-figures)
# A free port on loopback: one that no one answers on (bash's /dev/tcp connects), below Linux's
# range of ephemeral ports (32768 and up), so that no outgoing connection takes it meanwhile.
free_port() {
  local port
  for _ in $(seq 1 100); do
    port=$((20000 + RANDOM % 12000))
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
      echo "$port"
      return
    fi
  done
  echo "error: found no free TCP port on 127.0.0.1 between 20000 and 32000" >&2
  return 1
}
port=$(free_port)

# The in-process run of round $1.
in_process() {
  local r=$1
  { time "$bin_dir/coordinator" "${common[@]}" --local-evaluators 2 --run-id "inproc$r" \
    --out "$work/inproc$r" > /dev/null 2> "$work/inproc$r.log"; } 2> "$work/inproc$r.cpu" ||
    { cat "$work/inproc$r.log" >&2; exit 1; }
}

# The distributed run of round $1; sets `ticks` to its evaluators' CPU in clock ticks.
distributed() {
  local r=$1
  local evaluators=()
  for _ in $(seq 1 "$processes"); do
    # shellcheck disable=SC2086 # EVALUATOR_ARGS is a list of flags.
    "$bin_dir/evaluator" --connect "tcp/127.0.0.1:$port" --threads "$threads" --run-id "dist$r" \
      ${EVALUATOR_ARGS:-} > /dev/null 2>&1 &
    evaluators+=($!)
    pids+=($!)
  done
  { time "$bin_dir/coordinator" "${common[@]}" --local-evaluators 0 --listen "tcp/127.0.0.1:$port" \
    --run-id "dist$r" --out "$work/dist$r" > /dev/null 2> "$work/dist$r.log"; } 2> "$work/dist$r.cpu" ||
    { cat "$work/dist$r.log" >&2; exit 1; }
  # The evaluators' CPU so far, read before they are stopped (fields 14 and 15 of their stat:
  # user and system clock ticks).
  ticks=0
  local stat
  for pid in "${evaluators[@]}"; do
    read -r -a stat < "/proc/$pid/stat" || continue
    ticks=$((ticks + stat[13] + stat[14]))
  done
  kill "${evaluators[@]}" 2>/dev/null || true
  wait "${evaluators[@]}" 2>/dev/null || true
}

# One round: the in-process run and the distributed one, in-process first in odd rounds and
# second in even ones, so that a drift of the machine's speed within a round (or a cost of
# coming second) does not always fall on the same run; prints both and the ratio (percent) on
# the last line.
round() {
  local r=$1
  # The CPU of every process too (user + system seconds): the machine's speed drifts between
  # the two runs, but what the bus costs shows in the CPU beside the simulations' own.
  local TIMEFORMAT='%U %S'
  if (( r % 2 == 1 )); then
    in_process "$r"
    distributed "$r"
  else
    distributed "$r"
    in_process "$r"
  fi

  local a=$work/inproc$r/result.json
  local b=$work/dist$r/result.json
  for f in "$a" "$b"; do
    for key in evaluations wall_time_s best_fitness; do
      if [[ -z $(field "$f" "$key") ]]; then
        echo "error: $f has no $key" >&2
        exit 1
      fi
    done
  done
  local same=False
  if [[ $(field "$a" best_fitness) == "$(field "$b" best_fitness)" && $(genes "$a") == "$(genes "$b")" ]]; then
    same=True
  fi
  awk -v ea="$(field "$a" evaluations)" -v ta="$(field "$a" wall_time_s)" \
    -v eb="$(field "$b" evaluations)" -v tb="$(field "$b" wall_time_s)" -v same="$same" \
    -v ca="$(cat "$work/inproc$r.cpu")" -v cb="$(cat "$work/dist$r.cpu")" \
    -v ce="$ticks" -v hz="$(getconf CLK_TCK)" -v np="$processes" -v nt="$threads" 'BEGIN {
    ra = ea / ta; rb = eb / tb
    split(ca, u); split(cb, v); ci = u[1] + u[2]; cc = v[1] + v[2]; cv = ce / hz
    printf "in-process, 2 threads:        %d evaluations in %.2f s = %.1f/s, %.2f CPU-s\n", ea, ta, ra, ci
    printf "%d evaluator process(es) x %d: %d evaluations in %.2f s = %.1f/s, %.2f CPU-s (coordinator %.2f, evaluators %.2f)\n", np, nt, eb, tb, rb, cc + cv, cc, cv
    printf "distributed efficiency:       %.1f %%   (same best genome: %s)\n", 100 * rb / ra, same
  }'
}

# result.json is pretty-printed: a top-level field a line, indented by two spaces.
field() { sed -n "s/^  \"$2\": \([^,]*\),\{0,1\}\$/\1/p" "$1"; }
genes() { sed -n '/^  "best_genes": {/,/^  }/p' "$1"; }

ratios=()
for r in $(seq 1 "$rounds"); do
  [[ $rounds -gt 1 ]] && echo "round $r of $rounds"
  # Not in a subshell, so that the clean-up on exit knows this round's evaluators.
  round "$r" > "$work/round$r.txt"
  cat "$work/round$r.txt"
  ratios+=("$(sed -n 's/^distributed efficiency: *\([0-9.]*\) %.*/\1/p' "$work/round$r.txt")")
done
if [[ $rounds -gt 1 ]]; then
  printf '%s\n' "${ratios[@]}" | sort -n | awk '{ v[NR] = $1 } END {
    m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
    printf "median distributed efficiency over %d rounds: %.1f %%   (lowest %.1f, highest %.1f)\n", NR, m, v[1], v[NR]
  }'
fi
