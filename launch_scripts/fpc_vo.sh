#!/usr/bin/env bash
# Start the fpc_vo node in the project's venv with a params file and ROS arguments.
#
# Usage: launch_scripts/fpc_vo.sh [PARAMS.yaml] [ROS ARGS...]
#   PARAMS.yaml  ROS params file (default: config/fpc_vo.yaml of this checkout)
#   ROS ARGS     anything `--ros-args` takes: -r remaps, -p name:=value, -r __ns:=/robot, ...
# Examples:
#   launch_scripts/fpc_vo.sh
#   launch_scripts/fpc_vo.sh config/fpc_vo.yaml -p frontend:=classical -r stereo/left/image_raw:=/cam0/image_raw
# DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless you set it yourself;
# then Fast DDS uses config/fastdds_localhost.xml unless FASTRTPS_DEFAULT_PROFILES_FILE is set.
set -eo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  sed -n '2,11p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
  exit 0
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
ROOT="$(cd "$HERE/.." && pwd)"
# Shared-memory + loopback Fast DDS profile unless the user has one (see env.sh).
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
   && [ "${ROS_AUTOMATIC_DISCOVERY_RANGE^^}" = "LOCALHOST" ] \
   && [[ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" == rmw_fastrtps* ]]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$ROOT/config/fastdds_localhost.xml"
fi
PARAMS="$ROOT/config/fpc_vo.yaml"
if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
  PARAMS="$1"
  shift
fi
if [ ! -f "$PARAMS" ]; then
  echo "error: params file '$PARAMS' not found" >&2
  exit 2
fi
PY="$ROOT/.venv/bin/python"
# An existing venv that runs the node is used as it is; otherwise env.sh creates / installs it.
if ! { [ -x "$PY" ] && "$PY" -c "import fpc_ros.ros.node" 2>/dev/null; }; then
  source "$HERE/env.sh" ros
  PY="$FPC_VENV/bin/python"
fi
exec "$PY" -m fpc_ros.ros.node --ros-args --params-file "$PARAMS" "$@"
