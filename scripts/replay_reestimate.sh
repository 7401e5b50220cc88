#!/usr/bin/env bash
# Re-estimate a recorded run through live nodes, one `ros2 run` process each:
#
#   scripts/replay_reestimate.sh BAG OBSERVER --out BAG2 [--param NAME=VALUE ...] [--force]
#                                [--model VESSEL=PRESET|FILE ...] [--topic VESSEL:ROLE=TOPIC ...]
#                                [--standalone] [--no-lag-compensation]
#                                [--mode lockstep|realtime] [--rate-factor F] [--timeout S]
#                                [--log-dir DIR]
#
# A bag that records its scenario with every topic on the scenario's sample grid (bags of
# `simulate` or `run_formation.sh --out`) replays through the project's node graph: bag_player
# publishes /<v>/odom, /<v>/control_wrench, /<v>/disturbance_true, one `observer` per vessel
# (method OBSERVER, gains as `reestimate` picks them, --param overrides) and the recorder
# writes BAG2. Any other bag rosbags reads (MCAP or sqlite3; irregular stamps, held commands,
# foreign topic names mapped with --topic as in `reestimate`, models with --model), or any bag
# with --standalone, replays through standalone observers: `bag_player --play` publishes the
# recorded messages unchanged on /<v>/<role> at their log times (scaled by --rate-factor,
# default 1) with /clock, one standalone `observer` per vessel (use_sim_time) estimates, and
# the recorder writes the played topics and /<v>/disturbance_estimate into BAG2, which
# `report` reads. Stops every node on Ctrl-C/SIGTERM; exits non-zero if any node failed
# (2: bad input, nothing started). --log-dir DIR: each process's output (stdout and stderr)
# in a file of its own there.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

usage() { sed -n '2,22p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "replay_reestimate: $*" >&2; exit 2; }

bag="" observer="" out="" force=false mode=lockstep rate_factor=1.0 timeout=10 lag=""
params=() mapping=() standalone="" log_dir=""
while (($#)); do
  case $1 in
    -h|--help) usage; exit 0 ;;
    --out) out=${2:?--out needs a value}; shift 2 ;;
    --param) params+=("${2:?--param needs NAME=VALUE}"); shift 2 ;;
    --model) mapping+=(--model "${2:?--model needs VESSEL=PRESET|FILE}"); shift 2 ;;
    --topic) mapping+=(--topic "${2:?--topic needs VESSEL:ROLE=TOPIC}"); shift 2 ;;
    --standalone) standalone=--standalone; shift ;;
    --force) force=true; shift ;;
    --no-lag-compensation) lag=--no-lag-compensation; shift ;;
    --mode) mode=${2:?--mode needs a value}; shift 2 ;;
    --rate-factor) rate_factor=${2:?--rate-factor needs a value}; shift 2 ;;
    --timeout) timeout=${2:?--timeout needs a value}; shift 2 ;;
    --log-dir) log_dir=${2:?--log-dir needs a value}; shift 2 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) if [[ -z $bag ]]; then bag=$1; elif [[ -z $observer ]]; then observer=$1
       else die "unexpected argument $1 (see --help)"; fi; shift ;;
  esac
done
[[ -n $bag && -n $observer && -n $out ]] || { usage >&2; exit 2; }
as_float() {   # ROS parameters are typed: `-p x:=10` is an integer, the nodes declare doubles
  [[ $1 =~ ^[0-9]+([.][0-9]*)?([eE][-+]?[0-9]+)?$ ]] || die "$2: not a number (got $1)"
  if [[ $1 == *[.eE]* ]]; then echo "$1"; else echo "$1.0"; fi
}
timeout=$(as_float "$timeout" --timeout)
rate_factor=$(as_float "$rate_factor" --rate-factor)
[[ -d $bag ]] || die "$bag: no such bag directory"
[[ $mode == lockstep || $mode == realtime ]] || die "--mode: lockstep or realtime (got $mode)"
if [[ -e $out && $force != true ]]; then
  die "$out: exists already (use --force to replace it)"
fi
bag_abs="$(cd "$bag" && pwd -P)"
out_dir="$(cd "$(dirname "$out")" 2>/dev/null && pwd -P)" || die "$out: parent directory missing"
out_abs="$out_dir/$(basename "$out")"
case $out_abs/ in "$bag_abs"/*) die "$out: is or lies inside the input bag $bag" ;; esac
case $bag_abs/ in "$out_abs"/*) die "$out: contains the input bag $bag" ;; esac

# shellcheck source=scripts/lib/nodes.sh
source "$ROOT/scripts/lib/nodes.sh"
NODES_PROG=replay_reestimate
[[ -z $log_dir ]] || log_dir="$(nodes_log_dir "$log_dir")" || exit 2
nodes_env "$ROOT"

work="$(mktemp -d "${TMPDIR:-/tmp}/replay_reestimate.XXXXXX")"
scenario="$work/scenario.yaml"
plan_args=("$bag" --scenario-out "$scenario" --observer "$observer")
for p in "${params[@]}"; do plan_args+=(--param "$p"); done
[[ -n $lag ]] && plan_args+=("$lag")
[[ -n $standalone ]] && plan_args+=("$standalone")
plan_args+=("${mapping[@]}")
if ! planned="$(ros2 run vessel_formation replay_plan "${plan_args[@]}")"; then
  rm -rf "$work"; exit 2
fi
mapfile -t plan_lines <<<"$planned"
kind=${plan_lines[0]}
vessel_list=("${plan_lines[@]:1}")
ready=$(( ${#vessel_list[@]} + 2 ))           # the observers, the player and the recorder

NODES_WORK="$work" NODES_LOG_DIR="$log_dir"
nodes_traps

if [[ $kind == graph ]]; then
  rec_args=(-p "scenario_file:=$scenario" -p "out:=$out" -p "input_timeout_s:=$timeout")
else
  rec_args=(-p "plan_file:=$work/record.yaml" -p "out:=$out" -p "input_timeout_s:=$timeout")
fi
[[ $force == true ]] && rec_args+=(-p force:=true)
nodes_start recorder ros2 run vessel_formation recorder --ros-args -r __node:=recorder "${rec_args[@]}"
if [[ $kind == graph ]]; then
  for v in "${vessel_list[@]}"; do
    # feedforward:=false: no controller runs in a replay (the recorded commands already hold it)
    nodes_start "/$v/observer" ros2 run vessel_formation observer --ros-args -r "__ns:=/$v" \
      -p "scenario_file:=$scenario" -p "method:=$observer" -p recording:=true \
      -p feedforward:=false -p "ready_nodes:=$ready" -p "input_timeout_s:=$timeout" \
      -p extra_subscribers:=1   # the player below paces on the estimates: wait for both readers
  done
  nodes_start bag_player ros2 run vessel_formation bag_player --ros-args -r __node:=bag_player \
    -p "bag:=$bag_abs" -p wait_for_subscribers:=1 -p recording:=true -p "ready_nodes:=$ready" \
    -p pace_on_estimates:=true -p "mode:=$mode" -p "rate_factor:=$rate_factor"
else
  for v in "${vessel_list[@]}"; do
    # the player's /clock drives the node clock. Latency does not matter in a replay: a
    # reorder window of 5 s of bag time and no flush before the end leave room for any
    # delivery delay between the topics on a loaded machine (the bag's stamps are in order)
    nodes_start "/$v/observer" ros2 run vessel_formation observer --ros-args -r "__ns:=/$v" \
      --params-file "$work/observer_$v.yaml" -p use_sim_time:=true -p announce_ready:=true \
      -p exit_when_unpublished:=true -p "idle_exit_s:=$timeout" -p reorder_window_s:=5.0 \
      -p "flush_after_s:=$timeout"
  done
  play_args=(--play "$bag_abs" --rate-factor "$rate_factor" --recording --ready-nodes "$ready")
  for ((i = 0; i < ${#mapping[@]}; i += 2)); do
    [[ ${mapping[$i]} == --topic ]] && play_args+=(--topic "${mapping[$((i + 1))]}")
  done
  nodes_start bag_player ros2 run vessel_formation bag_player "${play_args[@]}" \
    --ros-args -r __node:=bag_player
fi

failed=0
nodes_wait "$timeout" || failed=1
rm -rf "$work"
if ((failed != 0)); then exit 1; fi
echo "replay_reestimate: recorded $out" >&2
exit 0
