#!/usr/bin/env bash
# Run a scenario through the node graph, one `ros2 run` process per node:
#
#   scripts/run_formation.sh SCENARIO [--duration S] [--out BAG] [--force]
#                            [--mode lockstep|realtime] [--rate-factor F] [--timeout S]
#
# Starts vessel_sim, disturbance_injector, observer and formation_controller for every vessel
# (namespace /<vessel>), plus the recorder with --out; waits for the run to finish; stops every
# node on Ctrl-C or SIGTERM (no orphans); exits non-zero if any node failed. The scenario is
# validated before anything starts. Uses the real `ros2` where one exists.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

usage() { sed -n '2,10p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "run_formation: $*" >&2; exit 2; }

scenario="" out="" force=false duration="" mode=lockstep rate_factor=1.0 timeout=10
while (($#)); do
  case $1 in
    -h|--help) usage; exit 0 ;;
    --duration) duration=${2:?--duration needs a value}; shift 2 ;;
    --out) out=${2:?--out needs a value}; shift 2 ;;
    --force) force=true; shift ;;
    --mode) mode=${2:?--mode needs a value}; shift 2 ;;
    --rate-factor) rate_factor=${2:?--rate-factor needs a value}; shift 2 ;;
    --timeout) timeout=${2:?--timeout needs a value}; shift 2 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [[ -z $scenario ]] || die "one scenario only (got $scenario and $1)"; scenario=$1; shift ;;
  esac
done
[[ -n $scenario ]] || { usage >&2; exit 2; }
[[ -f $scenario ]] || die "$scenario: no such scenario file"
if [[ -n $out && -e $out && $force != true ]]; then
  die "$out: exists already (use --force to replace it)"
fi

# shellcheck source=scripts/lib/nodes.sh
source "$ROOT/scripts/lib/nodes.sh"
nodes_env "$ROOT"

work="$(mktemp -d "${TMPDIR:-/tmp}/run_formation.XXXXXX")"
params="$work/params.yaml"
plan_args=(--params-out "$params" --mode "$mode" --rate-factor "$rate_factor" --timeout "$timeout")
[[ -n $duration ]] && plan_args+=(--duration "$duration")
[[ -n $out ]] && plan_args+=(--recording)
if ! nodes="$(ros2 run vessel_formation run_plan "$scenario" "${plan_args[@]}")"; then
  rm -rf "$work"; exit 2
fi

NODES_PROG=run_formation NODES_WORK="$work"
nodes_traps

if [[ -n $out ]]; then
  rec_args=(-p "out:=$out")
  [[ $force == true ]] && rec_args+=(-p force:=true)
  nodes_start recorder ros2 run vessel_formation recorder --ros-args -r __node:=recorder \
    --params-file "$params" "${rec_args[@]}"
fi
while read -r ns exe; do
  nodes_start "$ns/$exe" ros2 run vessel_formation "$exe" --ros-args -r "__ns:=$ns" --params-file "$params"
done <<<"$nodes"

failed=0
nodes_wait "$timeout" || failed=1
rm -rf "$work"
if ((failed != 0)); then exit 1; fi
[[ -n $out ]] && echo "run_formation: recorded $out" >&2
exit 0
