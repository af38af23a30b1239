#!/usr/bin/env bash
# The agent's speed over whole runs (issue 18): a Hopper PPO run alone (true reward) against
# three-process runs of the main job (deploy/configs/default.toml: binary answers, 1,400 labels)
# with its predictor (candle, rounds back to back, `keep_freed_memory`) and with the plain engine
# training a round per 25 new labels (`round_every_labels = 25`).
# `bench pipeline` times the first few updates of a run, where one predictor round more or less
# decides the figure; this times every update of STEPS steps. Conditions alternate for ROUNDS
# rounds; each line is the agent's steps / s over its run (steps over the span of its
# metrics.csv) and, for the pipelines, the CPU seconds the predictor used (its /proc stat, sampled
# every second until it exits); the summary the median ratio of each pipeline to PPO alone of the
# same round.
#
#   deploy/rlhps bench whole-run [ROUNDS] [STEPS]   (defaults 3 and 1000000; the machine idle)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${RLHPS_BIN_DIR:-$ROOT/target/release}"
ROUNDS="${1:-3}"
STEPS="${2:-1000000}"
export RAYON_NUM_THREADS=1
WORK="$(mktemp -d /tmp/rlhps-whole-run.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT

sps() { # steps / s of the agent over its run folder's metrics
  python3 - "$1/metrics.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
t = [float(r["wall_time"]) for r in rows]
s = max(int(r["global_step"]) for r in rows)
print(round(s / (max(t) - min(t))))
PY
}

run_one() { # condition round -> steps/s
  local c="$1" dir="$WORK/$1-$2"
  case "$c" in
    ppo) "$BIN/rlhps-agent" train --run "$dir" --env hopper --seed 1 --total-timesteps "$STEPS" \
           >"$WORK/$c-$2.log" 2>&1 ;;
    candle|cadence)
      # The main job's config, with the cadence lever's two lines added to its [predictor].
      if [ "$c" = candle ]; then
        cp "$ROOT/deploy/configs/default.toml" "$WORK/$c.toml"
      else
        awk '{ print } /^\[predictor\]/ { print "engine = \"plain\"\nround_every_labels = 25" }' \
          "$ROOT/deploy/configs/default.toml" >"$WORK/$c.toml"
      fi
      RLHPS_BIN_DIR="$BIN" "$ROOT/deploy/rlhps" run --run "$dir" --env hopper --seed 1 \
        --steps "$STEPS" --config "$WORK/$c.toml" >"$WORK/$c-$2.log" 2>&1 &
      local run_pid=$! cpu=0 pid t
      while kill -0 "$run_pid" 2>/dev/null; do
        pid="$(cat "$dir/pids/predictor.pid" 2>/dev/null || true)"
        if [ -n "$pid" ] && t="$(awk '{print $14 + $15}' "/proc/$pid/stat" 2>/dev/null)"; then
          cpu="$t"
        fi
        sleep 1
      done
      wait "$run_pid" ;;
  esac || { echo "whole-run: $c failed, log:" >&2; tail -20 "$WORK/$c-$2.log" >&2; exit 1; }
  if [ "$c" = ppo ]; then sps "$dir"; else echo "$(sps "$dir") $((cpu / $(getconf CLK_TCK)))"; fi
}

declare -A ALL
for r in $(seq "$ROUNDS"); do
  for c in ppo candle cadence; do
    read -r v cpu <<<"$(run_one "$c" "$r")"
    [ -n "$v" ] || exit 1
    echo "round $r  $c  $v steps/s${cpu:+  predictor CPU $cpu s}"
    ALL[$c]="${ALL[$c]:-} $v"
  done
done
python3 - "${ALL[ppo]}" "${ALL[candle]}" "${ALL[cadence]}" <<'PY'
import statistics, sys
ppo, candle, cadence = ([float(x) for x in a.split()] for a in sys.argv[1:])
print(f"median steps/s: PPO alone {statistics.median(ppo):.0f}, pipeline (main job) {statistics.median(candle):.0f}, pipeline plain a round per 25 labels {statistics.median(cadence):.0f}")
for name, v in (("candle", candle), ("cadence", cadence)):
    ratios = [x / p for x, p in zip(v, ppo)]
    print(f"{name}/PPO alone per round: {' '.join(f'{x:.3f}' for x in ratios)}; median {statistics.median(ratios):.3f}")
PY
