#!/usr/bin/env bash
# Create or reuse the project's .venv and install fpc_ros into it (editable) with the given extras.
# Usage: source launch_scripts/env.sh [EXTRAS]   (default: ros)
# Re-installs only when setup.py changed since the last install with the same extras.
set -eo pipefail
FPC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
FPC_VENV="$FPC_ROOT/.venv"
FPC_EXTRAS="${1:-ros}"
if [ ! -x "$FPC_VENV/bin/python" ]; then
  PY=python3.11; command -v "$PY" >/dev/null 2>&1 || PY=python3
  echo "[fpc_ros] creating $FPC_VENV with $($PY --version)" >&2
  "$PY" -m venv "$FPC_VENV"
fi
_stamp="$FPC_VENV/.fpc_installed_${FPC_EXTRAS//,/_}"
_hash="$(sha256sum "$FPC_ROOT/setup.py" | cut -d' ' -f1)"
if [ ! -f "$_stamp" ] || [ "$(cat "$_stamp")" != "$_hash" ]; then
  echo "[fpc_ros] installing fpc_ros[$FPC_EXTRAS] into $FPC_VENV (first run takes a few minutes)" >&2
  "$FPC_VENV/bin/python" -m pip install -q --disable-pip-version-check -e "$FPC_ROOT[$FPC_EXTRAS]" 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" >&2 || true
  "$FPC_VENV/bin/python" -c "import fpc_ros" || { echo "[fpc_ros] install failed" >&2; exit 1; }
  echo "$_hash" > "$_stamp"
fi
# tf2_msgs is not on PyPI: build it into the venv once (skipped when importable, e.g. a sourced ROS
# install). Without it the node runs without TF, so a failure warns instead of stopping here.
case ",$FPC_EXTRAS," in
  *,ros,*) bash "$FPC_ROOT/launch_scripts/build_tf2_msgs.sh" "$FPC_VENV" \
             || echo "[fpc_ros] warning: tf2_msgs not built: fpc_vo will publish no /tf" >&2 ;;
esac
export PATH="$FPC_VENV/bin:$PATH"
# Keep DDS traffic on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Fast DDS: shared memory for whole images + loopback UDP (config/fastdds_localhost.xml), only while
# DDS stays local and no profile of the user's is set (fpc_ros/ros/transport.py has the same rule).
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
   && [ "${ROS_AUTOMATIC_DISCOVERY_RANGE^^}" = "LOCALHOST" ] \
   && [[ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" == rmw_fastrtps* ]]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$FPC_ROOT/config/fastdds_localhost.xml"
fi
