#!/usr/bin/env bash
# Distributed efficiency on the paper problem: evaluations per second of a coordinator with two
# evaluator processes (one thread each, over loopback TCP) against the same run evaluated by two
# in-process threads. Same config and seed, so both runs evaluate the same individuals.
#
#   scripts/bench-distributed.sh [GENERATIONS]     (default 5; 2 islands x 20 members)
#
# Binaries come from target/release (cargo build --release), or set BIN_DIR.
set -euo pipefail
generations=${1:-5}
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
common=(--config "$config" --islands 2 --generations "$generations" --seed 1 --quiet)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

"$bin_dir/coordinator" "${common[@]}" --local-evaluators 2 --run-id inproc --out "$work/inproc" > /dev/null

for _ in 1 2; do
  "$bin_dir/evaluator" --connect "tcp/127.0.0.1:$port" --threads 1 --run-id dist > /dev/null 2>&1 &
  pids+=($!)
done
"$bin_dir/coordinator" "${common[@]}" --local-evaluators 0 --listen "tcp/127.0.0.1:$port" \
  --run-id dist --out "$work/dist" > /dev/null 2> "$work/dist.log"

python3 - "$work" <<'PY'
import json, sys
work = sys.argv[1]
a = json.load(open(f"{work}/inproc/result.json"))
b = json.load(open(f"{work}/dist/result.json"))
ra, rb = a["evaluations"] / a["wall_time_s"], b["evaluations"] / b["wall_time_s"]
same = a["best_genes"] == b["best_genes"] and a["best_fitness"] == b["best_fitness"]
print(f"in-process, 2 threads:        {a['evaluations']} evaluations in {a['wall_time_s']:.2f} s = {ra:.1f}/s")
print(f"2 evaluator processes:        {b['evaluations']} evaluations in {b['wall_time_s']:.2f} s = {rb:.1f}/s")
print(f"distributed efficiency:       {100 * rb / ra:.1f} %   (same best genome: {same})")
PY
