#!/usr/bin/env bash
# What PPO alone loses to a neighbour on the other core (issue 18): `rlhps-bench ppo` on Hopper
# pinned to CPU 0, with CPU 1 (a) idle, (b) spinning (a shell loop: no memory traffic), (c) running
# the predictor's training rounds back to back (`rlhps-bench pipeline --round-only` in a loop: the
# three-process run's heaviest neighbour, without any IPC). The conditions alternate for ROUNDS
# rounds; it prints each measurement and the median ratio to idle. If (b) and (c) cost the agent as
# much as the pipeline does, the pipeline's loss is the machine (cores sharing a physical core or
# its caches), not the pipeline.
#
#   deploy/rlhps bench neighbours [ROUNDS] [ITERATIONS]   (defaults 3 and 10; needs 2 CPUs, idle)
set -euo pipefail
BIN="${RLHPS_BIN_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/target/release}"
ROUNDS="${1:-3}"
ITER="${2:-10}"
command -v taskset >/dev/null || { echo "neighbours: taskset (util-linux) is needed" >&2; exit 2; }
[ "$(nproc)" -ge 2 ] || { echo "neighbours: needs 2 CPUs, this machine has $(nproc)" >&2; exit 2; }
export RAYON_NUM_THREADS=1

sps() { # PPO steps/s on Hopper, pinned to CPU 0
  taskset -c 0 "$BIN/rlhps-bench" ppo --robots hopper --iterations "$ITER" --json |
    python3 -c 'import json,sys; r=[x for x in json.load(sys.stdin)["rows"] if x["engine"]=="plain"][0]; print(round(r["ppo_steps_per_sec"]))'
}

NEIGHBOUR=""
start() {
  case "$1" in
    idle) NEIGHBOUR="" ;;
    spin) taskset -c 1 bash -c 'while :; do :; done' & NEIGHBOUR=$! ;;
    rounds) taskset -c 1 bash -c "while :; do '$BIN/rlhps-bench' pipeline --round-only --iterations 50 >/dev/null 2>&1; done" & NEIGHBOUR=$! ;;
  esac
  sleep 1
}
stop() {
  if [ -n "$NEIGHBOUR" ]; then
    pkill -P "$NEIGHBOUR" 2>/dev/null || true
    kill "$NEIGHBOUR" 2>/dev/null || true
    wait "$NEIGHBOUR" 2>/dev/null || true
  fi
  NEIGHBOUR=""
}
trap stop EXIT

declare -A ALL
for r in $(seq "$ROUNDS"); do
  for c in idle spin rounds; do
    start "$c"
    v=$(sps)
    stop
    echo "round $r  $c  $v steps/s"
    ALL[$c]="${ALL[$c]:-} $v"
  done
done
python3 - "${ALL[idle]}" "${ALL[spin]}" "${ALL[rounds]}" <<'EOF'
import statistics, sys
idle, spin, rounds = ([float(x) for x in a.split()] for a in sys.argv[1:])
base = statistics.median(idle)
print(f"median steps/s: idle {base:.0f}, spin {statistics.median(spin):.0f}, rounds {statistics.median(rounds):.0f}")
for name, v in (("spin", spin), ("rounds", rounds)):
    ratios = [x / i for x, i in zip(v, idle)]
    print(f"{name}/idle per round: {' '.join(f'{x:.3f}' for x in ratios)}; median {statistics.median(ratios):.3f}")
EOF
