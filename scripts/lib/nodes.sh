# shellcheck shell=bash
# Process handling shared by scripts/run_formation.sh and scripts/replay_reestimate.sh.
# Source it, call nodes_env ROOT, set NODES_PROG (message prefix) and NODES_WORK (a temp dir
# removed at the end), optionally NODES_LOG_DIR (each node's output in a file of its own
# there: nodes_log_dir checks and makes it), then: nodes_traps; nodes_start NAME COMMAND...;
# nodes_wait TIMEOUT_S.

nodes_pids=()
nodes_names=()
nodes_cmds=()       # each node's command, shell-quoted (to start it again)
nodes_restarted=()  # 1: started again already
#: a node's exit status when its start-up guard ended it (nodes/base.py EXIT_STARTUP_HUNG:
#: its DDS start-up hung before it published anything); it is started again, once, after
NODES_HUNG_EXIT=14
#: ... this long [s]: the hung participant's lease (Fast DDS: 20 s) has ended everywhere,
#: so none of its endpoints still counts as one of the new process's
NODES_RESTART_DELAY_S=${NODES_RESTART_DELAY_S:-25}
#: a node's error line (ROS log ERROR/FATAL, the nodes' own "error: ...", a traceback)
NODES_ERROR_RE='^\[(ERROR|FATAL)\]|^(error:|Traceback|Fatal Python error)'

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

nodes_log_dir() {   # nodes_log_dir DIR: DIR made if missing and writable, its absolute
  mkdir -p -- "$1" 2>/dev/null && [[ -w $1 ]] ||   # path on stdout; else exit 2 naming it
    { echo "$NODES_PROG: --log-dir: $1: cannot create or write to it" >&2; exit 2; }
  (cd "$1" && pwd -P)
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

nodes_alive() {   # the names of the nodes still running, comma-separated
  local i out=()
  for i in "${!nodes_pids[@]}"; do
    kill -0 "${nodes_pids[$i]}" 2>/dev/null && out+=("${nodes_names[$i]}")
  done
  local IFS=,
  echo "${out[*]}"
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

# the log file of node NAME under NODES_LOG_DIR: NAME without its leading / and any '--',
# every / and space a '.', every ',' a '+' (/vessel_1/observer -> vessel_1.observer.log)
nodes_log_file() {
  local name=${1#/}
  name=${name//\//.} name=${name// /.} name=${name//,/+} name=${name//--/}
  echo "$NODES_LOG_DIR/$name.log"
}

nodes_start() {   # nodes_start NAME COMMAND... : run COMMAND in the background; with
  nodes_names+=("$1")   # NODES_LOG_DIR set its stdout and stderr go to its own file there
  local name=$1; shift
  nodes_cmds+=("$(printf '%q ' "$@")")
  nodes_restarted+=(0)
  nodes_spawn "$name" 0 "$@"
  nodes_pids+=("$!")
}

nodes_spawn() {   # nodes_spawn NAME DELAY_S COMMAND...: in the background (its pid in $!,
  local name=$1 delay=$2; shift 2   # the command's own once it runs), after DELAY_S
  (
    [[ -z ${NODES_LOG_DIR:-} ]] || exec >>"$(nodes_log_file "$name")" 2>&1
    [[ $delay == 0 ]] || sleep "$delay"
    exec "$@"
  ) &
}

# Start the node whose process PID ended with NODES_HUNG_EXIT again (once), after
# NODES_RESTART_DELAY_S; its new pid in $!. Returns 1 if it was started again before.
nodes_restart() {
  local i
  for i in "${!nodes_pids[@]}"; do
    [[ ${nodes_pids[$i]} == "$1" ]] || continue
    ((nodes_restarted[i] == 0)) || return 1
    echo "$NODES_PROG: ${nodes_names[$i]}: its start-up made no progress (hung inside" \
         "DDS?) and its guard ended it (exit $NODES_HUNG_EXIT); starting it again in" \
         "${NODES_RESTART_DELAY_S} s" >&2
    nodes_restarted[i]=1
    eval "nodes_spawn \"\${nodes_names[i]}\" \"\$NODES_RESTART_DELAY_S\" ${nodes_cmds[i]}"
    nodes_pids[i]=$!
    return 0
  done
  return 1
}

# Wait for every node. When one fails, the others notice the missing input and exit by
# themselves within TIMEOUT_S (reporting what they wait for); a watchdog stops any that don't.
# Returns 0 if every node succeeded, 1 otherwise.
nodes_wait() {
  local timeout_s=$1 failed=0 watchdog="" rc pid i keep live log first
  live=("${nodes_pids[@]}")
  while ((${#live[@]} > 0)); do
    rc=0
    wait -n -p done_pid "${live[@]}" || rc=$?
    keep=()
    for pid in "${live[@]}"; do [[ $pid == "${done_pid:-}" ]] || keep+=("$pid"); done
    live=("${keep[@]}")
    # a start-up that hung is tried again, unless the run failed already
    if ((rc == NODES_HUNG_EXIT && failed == 0)) && nodes_restart "${done_pid:-}"; then
      live+=("$!")
      continue
    fi
    if ((rc != 0)); then
      for i in "${!nodes_pids[@]}"; do
        [[ ${nodes_pids[$i]} == "${done_pid:-}" ]] || continue
        if [[ -n ${NODES_LOG_DIR:-} ]]; then   # where its output is, and its first error
          log="$(nodes_log_file "${nodes_names[$i]}")"
          first="$(grep -m1 -E "$NODES_ERROR_RE" "$log" 2>/dev/null || true)"
          echo "$NODES_PROG: ${nodes_names[$i]} failed (exit $rc; output:" \
               "$log)${first:+: }$first" >&2
        else
          echo "$NODES_PROG: ${nodes_names[$i]} failed (exit $rc)" >&2
        fi
      done
      if ((failed == 0)); then
        failed=1
        trap 'echo "$NODES_PROG: nodes still running after a failure; stopping them:" \
                   "$(nodes_alive)${NODES_LOG_DIR:+ (the output of every node: $NODES_LOG_DIR)}" >&2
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
  if ((failed != 0)) && [[ -n ${NODES_LOG_DIR:-} ]]; then
    echo "$NODES_PROG: every node's output is in $NODES_LOG_DIR" >&2
  fi
  return "$failed"
}
