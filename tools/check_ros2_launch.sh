#!/usr/bin/env bash
# Every shipped launch file with every shipped config under the real ROS 2 `ros2 launch` (launch_ros,
# ros2cli), then Ctrl-C: every process exits 0, no traceback, no "process has died", no rosout error, and the
# trials reach steady walking (tools/check_ros2_launch.py; docs/nodes.md, "Launch files").
#
#   tools/check_ros2_launch.sh [UPSTREAM_PREFIX] [--only REGEX] [--group] [--seconds S] [--list]
#
# UPSTREAM_PREFIX: an install prefix of ros2cli + launch_ros (with setup.bash: sourced; else its bin/,
# lib/python3.X/site-packages, lib/ and ament index are put in front). Without it, the `ros2` on PATH is used
# (a lab machine: `source /opt/ros/kilted/setup.bash` and the workspace's install/setup.bash first).
# The walker packages come from .venv (walker_env.sh) unless a ROS environment naming walker_sim is sourced.
# ROS_DOMAIN_ID: 199 unless set; discovery stays on this host.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX=""
if [[ $# -gt 0 && "$1" != -* ]]; then PREFIX="$(cd "$1" && pwd)"; shift; fi

set +u
if [[ ":${AMENT_PREFIX_PATH:-}:" != *walker* && -f "${WALKER_VENV:-$ROOT/.venv}/walker_env.sh" ]]; then
  # shellcheck source=/dev/null
  . "${WALKER_VENV:-$ROOT/.venv}/walker_env.sh"
fi
if [[ -n "$PREFIX" ]]; then
  if [[ -f "$PREFIX/setup.bash" ]]; then
    # shellcheck source=/dev/null
    . "$PREFIX/setup.bash"
  else
    PY_SITE="$(python3 -c 'import sys; print("lib/python%d.%d/site-packages" % sys.version_info[:2])')"
    export PATH="$PREFIX/bin:$PATH"
    export PYTHONPATH="$PREFIX/$PY_SITE${PYTHONPATH:+:$PYTHONPATH}"
    export LD_LIBRARY_PATH="$PREFIX/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    export AMENT_PREFIX_PATH="$PREFIX${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  fi
fi
set -u
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-199}"
unset ROS_STATIC_PEERS
exec python3 "$ROOT/tools/check_ros2_launch.py" "$@"
