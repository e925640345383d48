#!/usr/bin/env bash
# Starts evaluators over ssh on the machines of a hosts file, pointed at a coordinator.
#
#   scripts/launch-evaluators.sh HOSTS-FILE ENDPOINT [RUN-ID] [-- EVALUATOR-ARGS...]
#   scripts/launch-evaluators.sh hosts.txt tcp/coordinator.lan:7447 paper-1
#
# HOSTS-FILE: one "host [threads]" per line ('#' starts a comment); threads defaults to the
# host's core count. The evaluator binary must be on each host's PATH (or set EVALUATOR to its
# path there). Each evaluator runs under nohup and logs to ~/dlga-evaluator-RUN-ID.log there;
# stop them with: ssh HOST pkill -INT -f "evaluator.*--run-id RUN-ID" (Ctrl-C stops cleanly).
set -euo pipefail

if [[ $# -lt 2 ]]; then sed -n '2,11p' "$0"; exit 2; fi
hosts=$1 endpoint=$2 run_id=${3:-default}
shift $(( $# >= 3 ? 3 : 2 ))
[[ ${1:-} == -- ]] && shift
evaluator=${EVALUATOR:-evaluator}

if [[ ! -r $hosts ]]; then echo "error: cannot read hosts file $hosts" >&2; exit 1; fi

while read -r host threads _; do
  [[ -z $host || $host == \#* ]] && continue
  thread_arg=()
  [[ -n ${threads:-} ]] && thread_arg=(--threads "$threads")
  echo "starting evaluator on $host -> $endpoint (run $run_id)"
  # shellcheck disable=SC2029 # the command is meant to expand here
  ssh -n -o BatchMode=yes "$host" \
    "nohup $evaluator --connect '$endpoint' --run-id '$run_id' ${thread_arg[*]} $* > ~/dlga-evaluator-$run_id.log 2>&1 &" \
    || echo "warning: could not start an evaluator on $host" >&2
done < "$hosts"
