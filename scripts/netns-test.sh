#!/usr/bin/env bash
# Several hosts for real: a coordinator and two evaluators in three network namespaces joined by
# veth pairs (own subnets, own addresses). Mid-run one evaluator is SIGKILLed and the other's link
# is cut (`ip link set ... down`) for longer than Zenoh's transport lease, then restored. The run
# must finish within a bound with result.json (but for the wall time) and history.csv identical
# to a reference run of the same config on one local evaluator: no individual lost or doubled.
# Then the routed case: router A beside the coordinator (its client), router B in another
# namespace linked to A, and one evaluator as B's client in a third namespace whose only link is
# to B's, so that all work crosses both routers; the same identical result is required.
#
#   sudo scripts/netns-test.sh            # as root; run by .ci/run after cargo test
#   BIN_DIR=target/release scripts/netns-test.sh
#   KEEP_LOGS=1 scripts/netns-test.sh     # keep the temporary directory of logs and outputs
#
# Prints "SKIP: ..." and exits 0 where network namespaces cannot be made (not root, a container
# without CAP_SYS_ADMIN). Binaries come from target/debug (cargo test or cargo build --bins builds
# them) or BIN_DIR. Needs iproute2 (ip, ss) and coreutils timeout. Takes about a minute and a half
# on 2 cores.
set -euo pipefail

cd "$(dirname "$0")/.."
bin_dir=${BIN_DIR:-target/debug}
config=configs/paper.toml
# Long enough to kill and cut mid-run (about 10 s of simulations on one core with the fast solver
# in the debug build), short enough for CI.
problem=(--config "$config" --set ga.population=16 --islands 2 --generations 90)
port=7447
router_port=7448 # the routed case's routers (both), so that nothing meets the peer case's port
# Zenoh's default transport lease is 10 s: a shorter cut would only delay packets (TCP
# retransmits them) and the session would never drop.
outage_min_s=13
bound_s=90 # any single wait; the whole run must also end within this after the link is back
reference_bound_s=600 # the reference run alone, generous for a machine loaded by other jobs

skip() {
  echo "SKIP: netns-test: $*"
  exit 0
}
[[ $(id -u) == 0 ]] || skip "needs root to create network namespaces (run it with sudo)"
command -v ip >/dev/null || skip "the ip command (iproute2) is not installed"
for b in coordinator evaluator router; do
  if [[ ! -x $bin_dir/$b ]]; then
    echo "error: $bin_dir/$b not found; run 'cargo build --bins' or set BIN_DIR" >&2
    exit 1
  fi
done
bin_dir=$(cd "$bin_dir" && pwd)

# Unique names, so that parallel runs on one machine do not clash (veth names: 15 chars at most).
tag=$$
ns_c=dlga-$tag-coord
ns_a=dlga-$tag-eva
ns_b=dlga-$tag-evb
veth_ca=dl${tag}ca veth_ac=dl${tag}ac
veth_cb=dl${tag}cb veth_bc=dl${tag}bc
veth_ab=dl${tag}ab veth_ba=dl${tag}ba

if ! ip netns add "$ns_c" 2>/dev/null; then
  skip "'ip netns add' is not allowed here (no CAP_SYS_ADMIN, or a container without netns)"
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/dlga-netns.XXXXXX")
pids=()
ok=0
cleanup() {
  local pid
  for pid in "${pids[@]}"; do kill -9 "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
  # Deleting a namespace destroys the veth ends in it, and with them their peers.
  for ns in "$ns_c" "$ns_a" "$ns_b"; do ip netns del "$ns" 2>/dev/null || true; done
  if [[ $ok == 1 && -z ${KEEP_LOGS:-} ]]; then
    rm -rf "$work"
  else
    echo "netns-test: logs and outputs in $work" >&2
  fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

fail() {
  echo "FAIL: netns-test: $*" >&2
  local f
  shopt -s nullglob
  for f in "$work"/*.log; do
    echo "--- $f (last 30 lines)" >&2
    tail -n 30 "$f" >&2 || true
  done
  exit 1
}

# Identical result.json (but for the wall time) and history.csv: $1 is the run's --out.
same_as_reference() {
  grep -v '"wall_time_s"' "$1/result.json" >"$1/result.json.cmp"
  cmp -s "$work/reference/result.json.cmp" "$1/result.json.cmp" ||
    fail "$1/result.json differs from the reference: $(diff "$work/reference/result.json.cmp" "$1/result.json.cmp" | head -20)"
  cmp -s "$work/reference/history.csv" "$1/history.csv" ||
    fail "$1/history.csv differs from the reference: $(diff "$work/reference/history.csv" "$1/history.csv" | head -20)"
}

now() { date +%s.%N; }
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# Waits until the command succeeds, polling every 50 ms; fails the test after $1 seconds.
wait_for() {
  local timeout=$1 what=$2
  shift 2
  local deadline
  deadline=$(awk -v t="$(now)" -v d="$timeout" 'BEGIN { printf "%.3f", t + d }')
  until "$@"; do
    if awk -v t="$(now)" -v d="$deadline" 'BEGIN { exit !(t > d) }'; then
      fail "timed out after ${timeout} s waiting for $what"
    fi
    sleep 0.05
  done
}

# Network: the coordinator's namespace has one veth pair to each evaluator's namespace.
ip netns add "$ns_a"
ip netns add "$ns_b"
ip link add "$veth_ca" netns "$ns_c" type veth peer name "$veth_ac" netns "$ns_a"
ip link add "$veth_cb" netns "$ns_c" type veth peer name "$veth_bc" netns "$ns_b"
ip -n "$ns_c" addr add 10.231.1.1/24 dev "$veth_ca"
ip -n "$ns_a" addr add 10.231.1.2/24 dev "$veth_ac"
ip -n "$ns_c" addr add 10.231.2.1/24 dev "$veth_cb"
ip -n "$ns_b" addr add 10.231.2.2/24 dev "$veth_bc"
for ns in "$ns_c" "$ns_a" "$ns_b"; do ip -n "$ns" link set lo up; done
ip -n "$ns_c" link set "$veth_ca" up
ip -n "$ns_c" link set "$veth_cb" up
ip -n "$ns_a" link set "$veth_ac" up
ip -n "$ns_b" link set "$veth_bc" up
# (No ping: it is often missing; the evaluators joining below proves the links carry traffic.)
ip -n "$ns_a" route get 10.231.1.1 >/dev/null || fail "no route from $ns_a to the coordinator"
ip -n "$ns_b" route get 10.231.2.1 >/dev/null || fail "no route from $ns_b to the coordinator"

export NO_COLOR=1 RUST_LOG=${RUST_LOG:-info,zenoh=warn}
# The evaluators also log Zenoh's connector, which shows who re-established the cut session.
evaluator_log=${EVALUATOR_LOG:-info,zenoh=warn,zenoh::net::runtime::orchestrator=debug}

echo "netns-test: reference run (one local evaluator, no network)"
t0=$(now)
timeout "$reference_bound_s" "$bin_dir/coordinator" "${problem[@]}" --local-evaluators 1 --quiet \
  --out "$work/reference" >"$work/reference.log" 2>&1 || fail "the reference run failed"
reference_s=$(secs "$t0" "$(now)")

run_id=netns-$tag
out=$work/distributed
echo "netns-test: distributed run (coordinator in $ns_c, evaluators in $ns_a and $ns_b)"
t_start=$(now)
ip netns exec "$ns_c" "$bin_dir/coordinator" "${problem[@]}" --local-evaluators 0 --quiet \
  --listen "tcp/0.0.0.0:$port" --run-id "$run_id" --out "$out" >"$work/coordinator.log" 2>&1 &
coordinator=$!
pids+=("$coordinator")
RUST_LOG=$evaluator_log ip netns exec "$ns_a" "$bin_dir/evaluator" --connect "tcp/10.231.1.1:$port" --run-id "$run_id" \
  --threads 1 >"$work/evaluator-a.log" 2>&1 &
evaluator_a=$!
pids+=("$evaluator_a")
RUST_LOG=$evaluator_log ip netns exec "$ns_b" "$bin_dir/evaluator" --connect "tcp/10.231.2.1:$port" --run-id "$run_id" \
  --threads 1 >"$work/evaluator-b.log" 2>&1 &
evaluator_b=$!
pids+=("$evaluator_b")

count() { grep -c "$1" "$work/coordinator.log" || true; }
joined_at_least() { (($(count 'evaluator joined') >= $1)); }
left_at_least() { (($(count 'evaluator left') >= $1)); }
running() { kill -0 "$1" 2>/dev/null; }

# The coordinator replaces checkpoint.bin by rename after every generation, so a new inode is
# a generation done (polling may miss some: this counts at least, never more).
last_inode=
generations_seen=0
poll_generations() {
  local inode
  inode=$(stat -c %i "$out/checkpoint.bin" 2>/dev/null) || return 0
  if [[ $inode != "$last_inode" ]]; then
    last_inode=$inode
    generations_seen=$((generations_seen + 1))
  fi
}
generations_at_least() {
  running "$coordinator" || fail "the coordinator ended early"
  poll_generations
  ((generations_seen >= $1))
}

wait_for "$bound_s" "both evaluators to join" joined_at_least 2
wait_for "$bound_s" "3 generations" generations_at_least 3
kill -9 "$evaluator_a"
t_kill=$(now)
wait "$evaluator_a" 2>/dev/null || true # reaped here, so that bash's "Killed" note stays quiet
wait_for "$bound_s" "the coordinator to see the killed evaluator go" left_at_least 1
wait_for "$bound_s" "3 more generations on the remaining evaluator" generations_at_least 6
generation_at_cut=$generations_seen
ip -n "$ns_c" link set "$veth_cb" down
t_down=$(now)
# The session must really drop: the coordinator sees the evaluator's liveliness token go when
# its lease expires, and the evaluator's side expires the same lease.
wait_for "$bound_s" "the coordinator to drop the cut evaluator (lease expiry)" left_at_least 2
t_dropped=$(now)
outage_reached() { awk -v a="$t_down" -v b="$(now)" -v m="$outage_min_s" 'BEGIN { exit !(b - a >= m) }'; }
wait_for "$bound_s" "the outage to last ${outage_min_s} s" outage_reached
# Without evaluators only the generation in flight at the cut can end (if its last results were
# already on the way), or one whose offspring are all cached: the run must still be going, or
# the restore below would test nothing.
poll_generations
generations_in_outage=$((generations_seen - generation_at_cut))
running "$coordinator" || fail "the run ended during the outage; give it more generations"
ip -n "$ns_c" link set "$veth_cb" up
t_up=$(now)
running "$evaluator_b" || fail "the cut evaluator exited instead of reconnecting"
wait_for "$bound_s" "the cut evaluator to reconnect by itself" joined_at_least 3
t_rejoined=$(now)
coordinator_done() { ! running "$coordinator"; }
wait_for "$bound_s" "the run to complete after the link came back" coordinator_done
t_end=$(now)
status=0
wait "$coordinator" || status=$?
((status == 0)) || fail "the coordinator exited with status $status"

# Identical result: everything in result.json but the wall time, and the whole history.
grep -v '"wall_time_s"' "$work/reference/result.json" >"$work/reference/result.json.cmp"
same_as_reference "$out"
running "$evaluator_b" || fail "the reconnected evaluator exited"
# Zenoh itself re-opened the session: a peer retries its configured connect endpoints when a
# session to one of them closes (lease expiry included), so no dlga code is involved.
connects=$(grep -c 'Successfully connected to configured peer' "$work/evaluator-b.log" || true)
((connects >= 2)) || fail "evaluator B's log shows $connects connections to the coordinator, expected the first and a reconnection"

# What the bus saw; every individual has exactly one result. bus.json is pretty-printed: one
# field a line, the counters in an object of their own.
counters=$(awk '
  /"counters": \{/ { inside = 1; next }
  inside && /\}/ { inside = 0 }
  inside { key = $1; gsub(/[":]/, "", key); value = $2; sub(/,$/, "", value); c[key] = value }
  END {
    n = split("submitted results reissued_lost reissued_expired duplicates stale", need, " ")
    for (i = 1; i <= n; i++) if (!(need[i] in c)) { print "no counter " need[i] > "/dev/stderr"; exit 1 }
    printf "%d submitted, %d results, re-issued %d (evaluator gone) + %d (lease expired), %d late copies dropped\n",
      c["submitted"], c["results"], c["reissued_lost"], c["reissued_expired"], c["duplicates"] + c["stale"]
  }' "$out/bus.json") || fail "cannot read the counters in $out/bus.json"

# The routed case: coordinator (client) -> router A, both in $ns_c; router B in $ns_a, linked to
# A over the veth pair of $ns_a; one evaluator in $ns_b as B's client. $ns_b's link to $ns_c goes
# and a link to $ns_a comes instead, so the evaluator cannot reach A: every item crosses both
# routers. Evaluator B of the peer case stops first (SIGINT, a clean stop).
echo "netns-test: routed run (coordinator and router A in $ns_c, router B in $ns_a, evaluator in $ns_b)"
kill -INT "$evaluator_b"
evaluator_b_done() { ! running "$evaluator_b"; }
wait_for "$bound_s" "evaluator B of the peer case to stop" evaluator_b_done
wait "$evaluator_b" 2>/dev/null || true
ip -n "$ns_c" link del "$veth_cb" # and with it its peer in $ns_b
ip link add "$veth_ab" netns "$ns_a" type veth peer name "$veth_ba" netns "$ns_b"
ip -n "$ns_a" addr add 10.231.3.1/24 dev "$veth_ab"
ip -n "$ns_b" addr add 10.231.3.2/24 dev "$veth_ba"
ip -n "$ns_a" link set "$veth_ab" up
ip -n "$ns_b" link set "$veth_ba" up
ip -n "$ns_b" route get 10.231.3.1 >/dev/null || fail "no route from $ns_b to router B"
for address in 10.231.1.1 10.231.2.1; do
  if ip -n "$ns_b" route get "$address" >/dev/null 2>&1; then
    fail "$ns_b still has a route to router A's namespace ($address)"
  fi
done

listening() { ip netns exec "$1" ss -ltn | grep -q ":$router_port "; }
routed_id=netns-routed-$tag
routed_out=$work/routed
t_routed=$(now)
ip netns exec "$ns_c" "$bin_dir/router" --listen "tcp/0.0.0.0:$router_port" >"$work/router-a.log" 2>&1 &
router_a=$!
pids+=("$router_a")
wait_for "$bound_s" "router A to listen" listening "$ns_c"
ip netns exec "$ns_c" "$bin_dir/coordinator" "${problem[@]}" --local-evaluators 0 --quiet \
  --zenoh-config configs/zenoh-router-client.json5 --connect "tcp/127.0.0.1:$router_port" \
  --run-id "$routed_id" --out "$routed_out" >"$work/routed-coordinator.log" 2>&1 &
routed_coordinator=$!
pids+=("$routed_coordinator")
RUST_LOG=$evaluator_log ip netns exec "$ns_a" "$bin_dir/router" --listen "tcp/0.0.0.0:$router_port" \
  --connect "tcp/10.231.1.1:$router_port" >"$work/router-b.log" 2>&1 &
router_b=$!
pids+=("$router_b")
wait_for "$bound_s" "router B to listen" listening "$ns_a"
ip netns exec "$ns_b" "$bin_dir/evaluator" --zenoh-config configs/zenoh-router-client.json5 \
  --connect "tcp/10.231.3.1:$router_port" --run-id "$routed_id" --threads 1 \
  >"$work/routed-evaluator.log" 2>&1 &
routed_evaluator=$!
pids+=("$routed_evaluator")
routed_joined() {
  running "$routed_coordinator" || fail "the routed coordinator ended early"
  grep -q 'evaluator joined' "$work/routed-coordinator.log"
}
wait_for "$bound_s" "the evaluator behind router B to join" routed_joined
t_routed_joined=$(now)
routed_done() { ! running "$routed_coordinator"; }
wait_for "$reference_bound_s" "the routed run to complete" routed_done
t_routed_end=$(now)
status=0
wait "$routed_coordinator" || status=$?
((status == 0)) || fail "the routed coordinator exited with status $status"
same_as_reference "$routed_out"
for p in "$router_a" "$router_b" "$routed_evaluator"; do
  running "$p" || fail "a router or the routed evaluator exited during the run"
done
grep -q "Successfully connected to configured peer tcp/10.231.1.1:$router_port" "$work/router-b.log" ||
  fail "router B's log does not show its link to router A"

ok=1
cat <<EOF
PASS: netns-test: identical result.json (but for the wall time) and history.csv, peer to peer and routed
  reference run (1 local evaluator):           ${reference_s} s
  distributed run, start to end:               $(secs "$t_start" "$t_end") s
  evaluator A killed at:                       $(secs "$t_start" "$t_kill") s
  link of evaluator B down at:                 $(secs "$t_start" "$t_down") s (generation >= $generation_at_cut)
  coordinator dropped B after:                 $(secs "$t_down" "$t_dropped") s (lease expiry)
  outage (link down to up):                    $(secs "$t_down" "$t_up") s ($generations_in_outage generations ended in it)
  B rejoined after the link came back:         $(secs "$t_up" "$t_rejoined") s
  run completed after the link came back:      $(secs "$t_up" "$t_end") s
  bus counters (bus.json):                     ${counters}
  routed run (2 routers), start to end:        $(secs "$t_routed" "$t_routed_end") s
  evaluator behind router B joined after:      $(secs "$t_routed" "$t_routed_joined") s
EOF
