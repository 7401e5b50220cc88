#!/usr/bin/env bash
# The project's main job: bash scripts/reproduce_paper.sh [paper_table options, e.g. --jobs 1]
#
# 1. runs the paper's three-vessel scenario (TSMO (31), 100 Hz, 60 s) through the node graph:
#    every node its own `ros2 run` process, lock-step, recorded to results/paper/graph_tsmo;
# 2. prints that bag's report (estimation and formation metrics) and writes its figures and
#    report.md to results/paper/figures/graph_tsmo/;
# 3. reproduces Table I (the four estimators) and the Section IV-B ke2 study from recorded
#    bags (results/paper/table1_*, ivb_*), printed beside the paper's values and written to
#    results/paper/paper_table.md and .json.
# Sets the checkout up on first use.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "$ROOT/scripts/setup.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-80}"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

cd "$ROOT"
out="$ROOT/results/paper"
mkdir -p "$out"
scenario="$ROOT/config/paper_formation.yaml"

echo "== 1. the paper scenario through the node graph (one process per node, recorded)" >&2
bash "$ROOT/scripts/run_formation.sh" "$scenario" --out "$out/graph_tsmo" --force

echo "== 2. report of $out/graph_tsmo (figures in $out/figures/graph_tsmo)" >&2
ros2 run vessel_formation report "$out/graph_tsmo" --out "$out/figures"

echo "== 3. Table I and Section IV-B from recorded runs" >&2
ros2 run vessel_formation paper_table --scenario "$scenario" --out "$out" --force "$@"
