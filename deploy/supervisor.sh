#!/usr/bin/env bash
# The supervisor of one run: starts rlhps-predictor, rlhps-labeler and rlhps-agent for the run
# folder, logs each to logs/<name>.log, restarts a crashed one with exponential backoff (1 s to
# 30 s, reset after a minute of good running), restarts the labeler at once with the kind in
# labeler.kind when swap-labeler asks, and on SIGTERM/SIGINT stops all three with SIGTERM and
# reaps them (SIGKILL after 30 s). It exits when the agent finishes its budget (the agent wrote
# agent-done.json and exited 0): status 0; stopped before that (a signal to it or to the agent, which
# then exits 75): status 75, the run resumable. A process that
# exits with status 78 (EX_CONFIG: misconfigured, e.g. an unknown labeler kind, a port in use, a
# renderer that cannot start) is never restarted: it wrote its reason to RUN_DIR/fatal, the whole run
# stops, and the supervisor exits with 78.
#
#   deploy/supervisor.sh RUN_DIR BIN_DIR        (started by `deploy/rlhps run`)
set -u
run="$1"
bin="$2"
# shellcheck source=deploy/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
mkdir -p "$run/logs" "$run/pids"
# Tests only: a slow start, so that a caller reading the pid file too early shows (seconds).
case "${RLHPS_TEST_SUPERVISOR_DELAY:-}" in '') ;; *[!0-9.]*) ;; *) sleep "$RLHPS_TEST_SUPERVISOR_DELAY" ;; esac
echo $$ > "$run/pids/supervisor.pid"
rm -f "$run/fatal"
fatal=0

log() { printf '%s supervisor: %s\n' "$(date -u +%FT%TZ)" "$*" >> "$run/logs/supervisor.log"; }

declare -A pid backoff since
stopping=0
trap 'stopping=1' TERM INT


start() {
  local name="$1" cmd
  case "$name" in
    predictor) cmd=("$bin/rlhps-predictor" run --run "$run") ;;
    labeler)
      cmd=("$bin/rlhps-labeler" --run "$run" --kind "$(cat "$run/labeler.kind")")
      # Options of the kind given to swap-labeler (one argument a line).
      if [ -f "$run/labeler.args" ]; then mapfile -t extra < "$run/labeler.args"; cmd+=("${extra[@]}"); fi ;;
    agent)
      if [ -f "$run/checkpoint.safetensors" ]; then
        cmd=("$bin/rlhps-agent" train --run "$run" --resume --quiet)
      else
        cmd=("$bin/rlhps-agent" train --run "$run" --quiet)
      fi ;;
  esac
  # RLHPS_HELPER_NICE=N (1-19) runs the predictor and the labeler at that niceness, so that on a
  # machine with fewer cores than threads the agent's steps come first (bench pipeline, 2 cores:
  # ratio 0.79 -> 0.87 at N = 10; off by default: the reward model's rounds may come later).
  local nice_n=0
  if [ "$name" != agent ]; then nice_n="${RLHPS_HELPER_NICE:-0}"; fi
  case "$nice_n" in ''|*[!0-9]*) nice_n=0 ;; esac
  RAYON_NUM_THREADS=1 nice -n "$nice_n" "${cmd[@]}" >> "$run/logs/$name.log" 2>&1 &
  pid[$name]=$!
  since[$name]=$SECONDS
  echo "${pid[$name]}" > "$run/pids/$name.pid"
  log "started $name (pid ${pid[$name]}): ${cmd[*]}"
}

for name in predictor labeler agent; do start "$name"; done

while [ "$stopping" = 0 ]; do
  sleep 0.2
  for name in predictor labeler agent; do
    [ "$stopping" = 0 ] || break
    p="${pid[$name]}"
    alive "$p" && continue
    wait "$p" 2>/dev/null; rc=$?
    if [ "$rc" = 78 ]; then
      # The process wrote its reason into $run/fatal (rlhps_run::dir::write_fatal).
      [ -s "$run/fatal" ] || printf '%s: misconfigured (see %s)\n' "$name" "$run/logs/$name.log" > "$run/fatal"
      reason="$(cat "$run/fatal")"
      rm -f "$run/swap-requested"
      log "$name is misconfigured (exit 78), not restarting it; stopping the run: $reason"
      fatal=1
      stopping=1
      break
    fi
    if [ "$name" = agent ] && [ ! -f "$run/agent-restart-requested" ]; then
      # Finished is what the agent states (agent-done.json after its last update), with exit 0.
      if [ "$rc" = 0 ] && [ -f "$run/agent-done.json" ]; then
        log "agent finished its budget"
        stopping=1
        break
      fi
      if [ "$rc" = 75 ]; then
        log "agent was stopped by a signal before its budget (exit 75); stopping the run (it resumes from its checkpoint)"
        stopping=1
        break
      fi
    fi
    if [ "$name" = labeler ] && [ -f "$run/swap-requested" ]; then
      rm -f "$run/swap-requested"
      log "swapping the labeler to $(cat "$run/labeler.kind")"
      start labeler
      continue
    fi
    rm -f "$run/agent-restart-requested"
    b="${backoff[$name]:-1}"
    if [ $((SECONDS - since[$name])) -ge 60 ]; then b=1; fi
    log "$name (pid $p) exited with status $rc; restarting in ${b}s"
    for _ in $(seq $((b * 5))); do [ "$stopping" = 0 ] && sleep 0.2; done
    [ "$stopping" = 0 ] || break
    backoff[$name]=$((b * 2 > 30 ? 30 : b * 2))
    start "$name"
  done
done

log "stopping"
for name in agent labeler predictor; do
  alive "${pid[$name]}" && kill -TERM "${pid[$name]}" 2>/dev/null
done
for _ in $(seq 150); do
  any=0
  for name in agent labeler predictor; do alive "${pid[$name]}" && any=1; done
  [ "$any" = 0 ] && break
  sleep 0.2
done
for name in agent labeler predictor; do
  if alive "${pid[$name]}"; then log "$name did not stop in 30 s: SIGKILL"; kill -KILL "${pid[$name]}" 2>/dev/null; fi
  wait "${pid[$name]}" 2>/dev/null
  rm -f "$run/pids/$name.pid"
done
rm -f "$run/pids/supervisor.pid"
[ "$fatal" = 0 ] || { log "stopped (misconfigured)"; exit 78; }
if [ -f "$run/agent-done.json" ]; then log "stopped (run complete)"; exit 0; fi
log "stopped before the agent's budget (exit 75: resumable)"
exit 75
