#!/usr/bin/env bash
# The project's main job: bash scripts/reproduce_paper.sh [paper_table options, e.g. --jobs 1]
# Sets the checkout up on first use, then runs the paper's three-vessel scenario once per
# estimator (Table I) and once per random ke2 (Section IV-B), records every run to a rosbag2
# MCAP bag under results/paper/, and prints Table I beside the paper's values.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "$ROOT/scripts/setup.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-80}"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

cd "$ROOT"
exec ros2 run vessel_formation paper_table \
  --scenario "$ROOT/config/paper_formation.yaml" --out "$ROOT/results/paper" --force "$@"
