#!/usr/bin/env bash
# The README's picture of the dashboard: the paper's optimisation (coordinator --islands 4) with
# --dashboard on a free loopback port, and a headless Chromium screenshot of the page once the run
# is at generation GENERATION (default 40), while it still runs.
#
# Usage: scripts/dashboard-screenshot.sh [OUT.png] [GENERATION]
# The page shows this machine's host name; README's picture was taken as root under
# `unshare --uts bash -c 'hostname workstation && scripts/dashboard-screenshot.sh'`.
# Binaries come from BIN_DIR (default target/release, built if missing); needs Chromium and curl.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/img/dashboard.png}
generation=${2:-40}
bin=${BIN_DIR:-target/release}
[[ -x $bin/coordinator ]] || cargo build --release --bin coordinator
browser=$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)
if [[ -z $browser ]]; then
  echo "error: no Chromium found; install it (apt-get install chromium)" >&2
  exit 1
fi
work=$(mktemp -d)
# Port 0: the system picks a free one, which the coordinator prints.
"$bin/coordinator" --islands 4 --dashboard 127.0.0.1:0 --out "$work/out" 2>"$work/log" &
pid=$!
trap 'kill $pid 2>/dev/null || true; rm -rf "$work"' EXIT
url=
at=0
# Poll for the address, then until the run is far enough (at most 60 s).
for _ in $(seq 600); do
  [[ -n $url ]] || url=$(grep -o 'http://127.0.0.1:[0-9]*/' "$work/log" | head -1 || true)
  if [[ -n $url ]]; then
    # The run's own `generation` comes first in its JSON (keys are sorted).
    at=$(curl -fs "${url}api/state" | grep -o '"generation":[0-9]*' | head -1 | cut -d: -f2 || true)
    (( ${at:-0} >= generation )) && break
  fi
  sleep 0.1
done
if (( ${at:-0} < generation )); then
  echo "error: the run did not reach generation $generation; its log:" >&2
  cat "$work/log" >&2
  exit 1
fi
mkdir -p "$(dirname "$out")"
# --timeout: the page draws from the state it loads with, then fetches the time history.
"$browser" --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1400,1270 \
  --timeout=3000 --user-data-dir="$work/profile" --screenshot="$out" "$url" 2>/dev/null
wait $pid
echo "wrote $out"
