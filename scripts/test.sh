#!/usr/bin/env bash
# The project's test command: bash scripts/test.sh [pytest arguments, e.g. test/test_x.py -k y]
# Sets the checkout up on first use (scripts/setup.sh; later runs only rebuild the package),
# then runs pytest from the repository root inside the project environment.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "$ROOT/scripts/setup.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-78}"   # before env.sh, whose default is for shells
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # tests never talk to other machines

cd "$ROOT"
# Default to the whole test/ directory unless a path or node id (relative to the root) was given.
targets=(test)
for arg in "$@"; do
  if [[ $arg != -* && -e ${arg%%::*} ]]; then targets=(); break; fi
done

status=0
python -m pytest "${targets[@]}" -q -ra -p no:cacheprovider "$@" || status=$?
if (( status == 5 )); then
  echo "[test] FAILED: pytest collected no tests (exit 5); that is an error here" >&2
fi
exit "$status"
