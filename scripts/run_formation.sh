#!/usr/bin/env bash
# Run a scenario through the node graph, one `ros2 run` process per node:
#
#   scripts/run_formation.sh SCENARIO [--duration S] [--out BAG] [--force]
#                            [--mode lockstep|realtime] [--rate-factor F] [--timeout S]
#                            [--startup-timeout S] [--vessels V1,V2] [--remote-recorder]
#                            [--process-per node|vessel|group] [--processes P]
#                            [--recorder own|group] [--log-dir DIR]
#
# Starts vessel_sim, disturbance_injector, observer and formation_controller for every vessel
# (namespace /<vessel>), plus the recorder with --out; waits for the run to finish; stops every
# node on Ctrl-C or SIGTERM (no orphans); exits non-zero if any node failed. The scenario is
# validated before anything starts. Uses the real `ros2` where one exists. --process-per vessel
# runs a vessel's four nodes in one `vessel_nodes` process (same nodes, topics and numbers);
# --process-per group runs this host's vessels in --processes P `vessel_nodes --vessels`
# processes (default: one per CPU), contiguous blocks of the scenario's vessel order, and
# the recorder in the last, larger one (--recorder group, the default there; --recorder own: a
# process of its own, as always with node/vessel, a split run or faults.kill).
# A run split across hosts: each host starts only --vessels (comma-separated; '' for none) and
# the recorder where --out is given, --remote-recorder where it runs elsewhere; every host uses
# the same scenario, options and ROS_DOMAIN_ID, and the nodes wait for each other at start.
# --log-dir DIR: each process's output (stdout and stderr) in a file of its own there
# (DIR/vessel_1.observer.log, DIR/recorder.log, ...) instead of the console; a failed node is
# named with its file and its first error line.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

usage() { sed -n '2,24p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "run_formation: $*" >&2; exit 2; }

scenario="" out="" force=false duration="" mode=lockstep rate_factor=1.0 timeout=10
startup_timeout="" vessels="" split=false remote_recorder=false process_per=node processes=""
recorder="" log_dir=""
while (($#)); do
  case $1 in
    -h|--help) usage; exit 0 ;;
    --duration) duration=${2:?--duration needs a value}; shift 2 ;;
    --out) out=${2:?--out needs a value}; shift 2 ;;
    --force) force=true; shift ;;
    --mode) mode=${2:?--mode needs a value}; shift 2 ;;
    --rate-factor) rate_factor=${2:?--rate-factor needs a value}; shift 2 ;;
    --timeout) timeout=${2:?--timeout needs a value}; shift 2 ;;
    --startup-timeout) startup_timeout=${2:?--startup-timeout needs a value}; shift 2 ;;
    --vessels) (($# >= 2)) || die "--vessels needs a value ('' for none)"
               vessels=$2 split=true; shift 2 ;;
    --remote-recorder) remote_recorder=true split=true; shift ;;
    --process-per) process_per=${2:?--process-per needs a value}; shift 2 ;;
    --processes) processes=${2:?--processes needs a value}; shift 2 ;;
    --recorder) recorder=${2:?--recorder needs a value}; shift 2 ;;
    --log-dir) log_dir=${2:?--log-dir needs a value}; shift 2 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [[ -z $scenario ]] || die "one scenario only (got $scenario and $1)"; scenario=$1; shift ;;
  esac
done
[[ -n $scenario ]] || { usage >&2; exit 2; }
case $process_per in
  node|vessel|group) ;;
  *) die "--process-per: must be node, vessel or group (got '$process_per')" ;;
esac
if [[ -n $processes && $process_per != group ]]; then
  die "--processes: only with --process-per group"
fi
[[ -f $scenario ]] || die "$scenario: no such scenario file"
if [[ -n $out && -e $out && $force != true ]]; then
  die "$out: exists already (use --force to replace it)"
fi
if [[ $remote_recorder == true && -n $out ]]; then
  die "--remote-recorder and --out exclude each other (the recorder runs where --out is given)"
fi
if [[ $split == true && -z ${ROS_DOMAIN_ID:-} ]]; then   # else each host picks its own
  die "a split run (--vessels, --remote-recorder) needs ROS_DOMAIN_ID set, the same on every host"
fi

# shellcheck source=scripts/lib/nodes.sh
source "$ROOT/scripts/lib/nodes.sh"
NODES_PROG=run_formation
[[ -z $log_dir ]] || log_dir="$(nodes_log_dir "$log_dir")" || exit 2
user_range=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}   # before the shipped profile maps it
nodes_env "$ROOT"

work="$(mktemp -d "${TMPDIR:-/tmp}/run_formation.XXXXXX")"
params="$work/params.yaml"
plan_args=(--params-out "$params" --mode "$mode" --rate-factor "$rate_factor" --timeout "$timeout"
           --process-per "$process_per")
[[ -n $duration ]] && plan_args+=(--duration "$duration")
[[ -n $startup_timeout ]] && plan_args+=(--startup-timeout "$startup_timeout")
[[ -n $processes ]] && plan_args+=(--processes "$processes")
[[ -n $recorder ]] && plan_args+=(--recorder "$recorder")
[[ -n $out ]] && plan_args+=(--record-here)
[[ $split == true ]] && plan_args+=(--vessels "$vessels")
[[ -n $out || $remote_recorder == true ]] && plan_args+=(--recording)
if ! nodes="$(ros2 run vessel_formation run_plan "$scenario" "${plan_args[@]}")"; then
  rm -rf "$work"; exit 2
fi
# the recorder: in the group process whose line ends in --record, else a process of its own
own_recorder=false
if [[ -n $out ]] && ! grep -q -- ' --record$' <<<"${nodes:-}"; then own_recorder=true; fi
# refuse a run that would not fit in memory (measured peaks per process), before any start
mem_args=(--plan "${nodes:-}")
[[ $own_recorder == true ]] && mem_args+=(--recorder)
if ! python -m vessel_formation.capacity "${mem_args[@]}"; then
  rm -rf "$work"; exit 2
fi
if [[ -z $nodes && -z $out ]]; then
  rm -rf "$work"; die "--vessels '': nothing to start on this host (no vessel, no --out)"
fi
if [[ $split == true ]]; then   # say what this host starts and how it looks for the others
  here="${vessels:-no vessel}${out:+ + recorder}"
  disc="ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$user_range"
  disc+="${ROS_STATIC_PEERS:+ ROS_STATIC_PEERS=$ROS_STATIC_PEERS}"
  echo "run_formation: split run, this host: $here; the rest joins from other hosts ($disc)" >&2
fi

NODES_WORK="$work" NODES_LOG_DIR="$log_dir"
nodes_traps

rec_args=(-p "out:=$out")
[[ $force == true ]] && rec_args+=(-p force:=true)
if [[ $own_recorder == true ]]; then
  nodes_start recorder ros2 run vessel_formation recorder --ros-args -r __node:=recorder \
    --params-file "$params" "${rec_args[@]}"
fi
while read -r ns exe rest; do   # rest: `--vessels V1,V2 [--record] [--bundle]` (namespace /: each node
  [[ -n $ns ]] || continue      # names its own)
  if [[ $ns == / ]]; then
    read -ra exe_args <<<"$rest"
    extra=()
    [[ " $rest " == *' --record '* ]] && extra=("${rec_args[@]}")
    nodes_start "$exe ${rest#--vessels }" ros2 run vessel_formation "$exe" "${exe_args[@]}" \
      --ros-args --params-file "$params" "${extra[@]}"
  else                          # rest: `[--bundle]` (vessel_nodes)
    read -ra exe_args <<<"$rest"
    nodes_start "$ns/$exe" ros2 run vessel_formation "$exe" "${exe_args[@]}" --ros-args \
      -r "__ns:=$ns" --params-file "$params"
  fi
done <<<"$nodes"

failed=0
nodes_wait "$timeout" || failed=1
rm -rf "$work"
if ((failed != 0)); then
  if [[ $split == true ]]; then
    echo "run_formation: this host ran part of a split run ($here); if its nodes gave up" \
      "waiting for the rest of the run, start it on the other hosts with the same scenario" \
      "and options, and check that discovery reaches them ($disc;" \
      "README: \"Running across several hosts\")" >&2
  fi
  exit 1
fi
[[ -n $out ]] && echo "run_formation: recorded $out" >&2
exit 0
