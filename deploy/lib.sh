# Shell helpers shared by deploy/rlhps and deploy/supervisor.sh (sourced, not run).

# alive PID: the process exists and is not a zombie (a zombie still answers kill -0).
alive() {
  local p="$1" state
  [ -n "$p" ] && [ -r "/proc/$p/stat" ] || return 1
  state=$(sed 's/^.*) //' "/proc/$p/stat" 2>/dev/null | cut -d' ' -f1)
  [ -n "$state" ] && [ "$state" != Z ] && [ "$state" != X ]
}
