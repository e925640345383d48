#!/usr/bin/env bash
# Starts a coordinator and N evaluator processes on this machine, connected over loopback TCP
# (peer to peer, no multicast), and waits for the coordinator; the evaluators are stopped when
# it ends (or on Ctrl-C).
#
#   scripts/local-cluster.sh [-n EVALUATORS] [-t THREADS] [-p PORT] -- COORDINATOR-ARGS...
#   scripts/local-cluster.sh -n 2 -- --config configs/paper.toml --islands 4 --out out/
#
# Binaries come from target/release (build them with `cargo build --release`), or set BIN_DIR.
set -euo pipefail

evaluators=2
threads=1
port=7447
while getopts "n:t:p:h" opt; do
  case $opt in
    n) evaluators=$OPTARG ;;
    t) threads=$OPTARG ;;
    p) port=$OPTARG ;;
    *) sed -n '2,10p' "$0"; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[[ ${1:-} == -- ]] && shift

bin_dir=${BIN_DIR:-$(dirname "$0")/../target/release}
for b in coordinator evaluator; do
  if [[ ! -x $bin_dir/$b ]]; then
    echo "error: $bin_dir/$b not found; run 'cargo build --release' or set BIN_DIR" >&2
    exit 1
  fi
done

run_id=${RUN_ID:-local-$$}
endpoint="tcp/127.0.0.1:$port"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT INT TERM

for ((i = 0; i < evaluators; i++)); do
  "$bin_dir/evaluator" --connect "$endpoint" --threads "$threads" --run-id "$run_id" &
  pids+=($!)
done
"$bin_dir/coordinator" --listen "$endpoint" --run-id "$run_id" --local-evaluators 0 "$@"
