# shellcheck shell=bash
# Process handling shared by scripts/run_formation.sh and scripts/replay_reestimate.sh.
# Source it, call nodes_env ROOT, set NODES_PROG (message prefix) and NODES_WORK (a temp dir
# removed at the end), then: nodes_traps; nodes_start NAME COMMAND...; nodes_wait TIMEOUT_S.

nodes_pids=()
nodes_names=()

nodes_env() {   # nodes_env ROOT: the project environment, discovery on this machine
  if [[ -z ${VESSEL_FORMATION_ROOT:-} && -f $1/scripts/setup.sh ]]; then   # a checkout
    [[ -f $1/install/setup.bash ]] || bash "$1/scripts/setup.sh"
    # shellcheck source=scripts/env.sh
    source "$1/scripts/env.sh"
  elif [[ -z ${VESSEL_FORMATION_ROOT:-} ]]; then
    # installed (ROOT = <prefix>/share/vessel_formation): the caller sourced the install's
    # setup.bash; only the `ros2 run` fallback may be missing
    command -v ros2 >/dev/null 2>&1 || export PATH="$1/scripts/fallback:$PATH"
  fi
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
  local dds   # the shipped loopback profile (past 32 processes), or the user's, checked
  dds="$(python -m vessel_formation.dds_profile)" || exit 2
  eval "$dds"
  export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"   # a run of its own by default
  export PYTHONUNBUFFERED=1
}

nodes_stop_all() {   # TERM every node (and the node under each `ros2 run`), wait; KILL leftovers
  local pid alive
  for pid in "${nodes_pids[@]}"; do
    pkill -TERM -P "$pid" 2>/dev/null || true
    kill -TERM "$pid" 2>/dev/null || true
  done
  for _ in $(seq 50); do
    alive=0
    for pid in "${nodes_pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
    ((alive)) || break
    sleep 0.1
  done
  for pid in "${nodes_pids[@]}"; do
    pkill -KILL -P "$pid" 2>/dev/null || true
    kill -KILL "$pid" 2>/dev/null || true
  done
  wait 2>/dev/null || true
}

nodes_on_signal() {   # nodes_on_signal NAME STATUS
  echo "$NODES_PROG: stopping every node ($1)" >&2
  nodes_stop_all
  rm -rf "$NODES_WORK"
  exit "$2"
}

nodes_traps() {
  trap 'nodes_on_signal SIGINT 130' INT
  trap 'nodes_on_signal SIGTERM 143' TERM
}

nodes_start() {   # nodes_start NAME COMMAND... : run COMMAND in the background
  nodes_names+=("$1"); shift
  "$@" &
  nodes_pids+=("$!")
}

# Wait for every node. When one fails, the others notice the missing input and exit by
# themselves within TIMEOUT_S (reporting what they wait for); a watchdog stops any that don't.
# Returns 0 if every node succeeded, 1 otherwise.
nodes_wait() {
  local timeout_s=$1 failed=0 watchdog="" rc pid i keep live
  live=("${nodes_pids[@]}")
  while ((${#live[@]} > 0)); do
    rc=0
    wait -n -p done_pid "${live[@]}" || rc=$?
    keep=()
    for pid in "${live[@]}"; do [[ $pid == "${done_pid:-}" ]] || keep+=("$pid"); done
    live=("${keep[@]}")
    if ((rc != 0)); then
      for i in "${!nodes_pids[@]}"; do
        [[ ${nodes_pids[$i]} == "${done_pid:-}" ]] &&
          echo "$NODES_PROG: ${nodes_names[$i]} failed (exit $rc)" >&2
      done
      if ((failed == 0)); then
        failed=1
        trap 'echo "$NODES_PROG: nodes still running after a failure; stopping them" >&2;
              nodes_stop_all; rm -rf "$NODES_WORK"; exit 1' USR1
        # the subshell takes its sleep with it when stopped (no orphaned sleep left behind)
        ( trap 'kill "$sp" 2>/dev/null; exit 0' TERM
          sleep "$(( ${timeout_s%.*} + 15 ))" & sp=$!
          wait "$sp" && kill -USR1 $$ ) 2>/dev/null &
        watchdog=$!
      fi
    fi
  done
  [[ -n $watchdog ]] && kill "$watchdog" 2>/dev/null
  return "$failed"
}
