# shellcheck shell=bash
# Use this checkout in the current bash shell:   source scripts/env.sh   (from any directory)
# Sources ROS 2 Jazzy from apt if present, activates .venv and the colcon install/, and puts the
# minimal `ros2` fallback (scripts/fallback) on PATH when no real `ros2` exists.
# Run scripts/setup.sh first. Leaves the caller's shell options (set -e/-u) as they were.

if [[ ${BASH_SOURCE[0]} == "$0" ]]; then
  echo "env.sh must be sourced, not run: source ${BASH_SOURCE[0]}" >&2
  exit 1
fi

_vf_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
if [[ ! -x $_vf_root/.venv/bin/python || ! -f $_vf_root/install/setup.bash ]]; then
  echo "env.sh: $_vf_root is not set up yet; run: bash $_vf_root/scripts/setup.sh" >&2
  unset _vf_root
  return 1
fi

# The ROS and colcon setup files read unset variables and run commands that may fail:
# source them with nounset and errexit off, then restore exactly what the caller had.
_vf_flags=$-
set +eu
if [[ -f /opt/ros/jazzy/setup.bash ]]; then
  # shellcheck disable=SC1091
  source /opt/ros/jazzy/setup.bash
fi
# shellcheck disable=SC1091
source "$_vf_root/.venv/bin/activate"
# With ROS from pip wheels the venv is the underlay (like /opt/ros/jazzy): index its packages.
if [[ -d $VIRTUAL_ENV/share/ament_index && :$AMENT_PREFIX_PATH: != *:$VIRTUAL_ENV:* ]]; then
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
fi
# shellcheck disable=SC1091
source "$_vf_root/install/setup.bash"
case $_vf_flags in *e*) set -e ;; esac
case $_vf_flags in *u*) set -u ;; esac

if ! command -v ros2 >/dev/null 2>&1; then   # checked before the fallback is added
  export PATH="$_vf_root/scripts/fallback:$PATH"
fi

# Keep DDS discovery on this machine unless the user chose otherwise (multi-host runs).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# LOCALHOST past 32 processes: the shipped Fast DDS profile (config/fastdds_localhost.xml, run
# as SYSTEM_DEFAULT; see vessel_formation/dds_profile.py), unless you named a profile yourself
# (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE). The run scripts and every
# node re-check this at start, so widening discovery later (SUBNET, ROS_STATIC_PEERS) works.
if _vf_dds="$(python -m vessel_formation.dds_profile)"; then
  eval "$_vf_dds"
fi
unset _vf_dds
# Interactive default only: scripts/test.sh, .ci/run and the tests pick domain ids of their own.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-77}"
export VESSEL_FORMATION_ROOT="$_vf_root"
unset _vf_root _vf_flags
