#!/usr/bin/env bash
# The project's main job: bash scripts/reproduce_paper.sh [--full] [--jobs N] [--quiet]
#
# Every run goes through the node graph (scripts/run_formation.sh: every node its own
# `ros2 run` process, lock-step, recorded to an MCAP bag); every table is read back from the
# bags of this run. By default (a few minutes):
# 1. the paper's three-vessel scenario (TSMO (31), 100 Hz, 60 s), recorded to
#    results/paper/graph_tsmo;
# 2. that bag's report (estimation and formation metrics), figures and report.md in
#    results/paper/figures/graph_tsmo/;
# 3. Table I (the four estimators, four 60 s runs) beside the paper's values:
#    results/paper/paper_table.md and .json.
# --full (about 20 minutes more) adds to step 3 the Section IV-B ke2 study (10 random ke2, each
#    with (31) and (19): 20 runs of 15 s), and
# 4. the "beyond the paper" studies (feed-forward, sample rate, velocity noise, Theorem 2's
#    bound): bags, result.json, figures and report.md in results/studies/.
# --jobs N runs N node graphs at once (default 1: on 2 cores, 2 at once were no faster).
# --quiet drops the progress bars (they are drawn only on a terminal anyway).
# Sets the checkout up on first use. Prints progress and the wall time of each step.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

jobs=()
full=false
quiet=()
while (($#)); do
  case $1 in
    --jobs) jobs=(--jobs "${2:?--jobs needs a value}"); shift 2 ;;
    --full) full=true; shift ;;
    --quiet) quiet=(--quiet); shift ;;
    -h|--help) sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "reproduce_paper: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

bash "$ROOT/scripts/setup.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-80}"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# the graph runs of steps 3-4 use ROS domains base .. base + jobs - 1 (default 60)
domain_base="${VESSEL_FORMATION_DOMAIN_BASE:-60}"

cd "$ROOT"
out="$ROOT/results/paper"
studies="$ROOT/results/studies"
mkdir -p "$out"
scenario="$ROOT/config/paper_formation.yaml"
t_start=$SECONDS
step_done() { echo "== $1 done after $((SECONDS - t_start)) s" >&2; }

echo "== 1. the paper scenario through the node graph (one process per node, recorded)" >&2
bash "$ROOT/scripts/run_formation.sh" "$scenario" --out "$out/graph_tsmo" --force
step_done 1

echo "== 2. report of $out/graph_tsmo (figures in $out/figures/graph_tsmo)" >&2
ros2 run vessel_formation report "$out/graph_tsmo" --out "$out/figures"
# the same report as JSON, for the manual's tables (docs_tables --update-from results)
ros2 run vessel_formation report "$out/graph_tsmo" --json > "$out/graph_tsmo.report.json"
step_done 2

if [[ $full == true ]]; then
  echo "== 3. Table I and Section IV-B, every run through the node graph" >&2
  ivb=(--ke2-duration 15)
else
  echo "== 3. Table I (four runs), every run through the node graph (--full adds IV-B)" >&2
  ivb=(--ke2-runs 0)
fi
ros2 run vessel_formation paper_table --scenario "$scenario" --out "$out" --runner graph \
  "${ivb[@]}" --domain-base "$domain_base" --force "${jobs[@]}" "${quiet[@]}"
step_done 3
reports="$out/figures/graph_tsmo/ (figures and report.md), $out/paper_table.md"

if [[ $full == true ]]; then
  echo "== 4. beyond the paper: feed-forward, sample rate, noise, Theorem 2 bound" >&2
  ros2 run vessel_formation study all --scenario "$scenario" --out "$studies" --runner graph \
    --domain-base "$domain_base" --force "${jobs[@]}" "${quiet[@]}"
  step_done 4
  reports="$reports, $studies/report.md"
fi
echo "reproduce_paper: total wall time $((SECONDS - t_start)) s; results: $reports" >&2
