#!/usr/bin/env bash
# Runs test binaries over and over, to find what fails one run in many (timing, ports, races).
# Not part of CI: a soak takes as long as N runs.
#
#   scripts/soak.sh N TEST-SPEC...
#
# Each TEST-SPEC is `PACKAGE:TEST-TARGET[:FILTER]` (e.g. dlga-bus:bus:zenoh or
# dlga:system:coordinator_islands); ignored tests are included. Stops at the first failure and
# keeps its log; prints the number of rounds and the time they took.
set -euo pipefail
cd "$(dirname "$0")/.."
# A target directory of its own: the system tests start the evaluator and coordinator binaries of
# the target directory they were built in, so a build in target/ while the soak runs would have
# them meet binaries of another version (a soak once hung so, on protocol 4 meeting protocol 3).
export CARGO_TARGET_DIR=${SOAK_TARGET_DIR:-target/soak}
rounds=${1:?usage: scripts/soak.sh N PACKAGE:TARGET[:FILTER]...}
shift
[[ $# -gt 0 ]] || { sed -n '2,10p' "$0"; exit 2; }
work=$(mktemp -d -t soak.XXXXXX)
trap 'rm -rf "$work"' EXIT
bins=()
filters=()
for spec in "$@"; do
  IFS=: read -r package target filter <<< "$spec"
  bin=$(cargo test -p "$package" --test "$target" --no-run --message-format=json 2>/dev/null |
    grep -F '"kind":["test"]' | grep -F "\"name\":\"$target\"" |
    sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n 1)
  [[ -n $bin ]] || { echo "soak: no test binary for $spec" >&2; exit 2; }
  # A copy, so that another soak's build does not swap the binary under it.
  copy="$work/$(basename "$bin")"
  cp "$bin" "$copy"
  bins+=("$copy")
  filters+=("${filter:-}")
done
log=$(mktemp -t soak-log.XXXXXX)
start=$(date +%s)
for round in $(seq 1 "$rounds"); do
  for i in "${!bins[@]}"; do
    if ! "${bins[$i]}" --include-ignored ${filters[$i]:+"${filters[$i]}"} > "$log" 2>&1; then
      echo "soak: round $round failed: ${bins[$i]} ${filters[$i]:-}; log in $log" >&2
      grep -E "panicked|FAILED|failures:" "$log" >&2 || true
      exit 1
    fi
  done
done
rm -f "$log"
echo "soak: $rounds rounds of $* passed in $(( $(date +%s) - start )) s"
