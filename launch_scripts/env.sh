#!/usr/bin/env bash
# Create or reuse the project's .venv and install fpc_ros into it (editable) with the given extras.
# Usage: source launch_scripts/env.sh [EXTRAS]   (default: ros; EXTRAS is a comma list of ros, train, dev)
# Re-installs only when setup.py changed since the last install with the same extras.
#
# Safe to source in an interactive shell: it changes no shell option (no set -e, no pipefail) and
# never exits the shell; a failure prints '[fpc_ros] ...' and returns 1, so a script sourcing it
# under `set -e` stops there. Sourced without an argument, bash hands it the caller's own positional
# arguments: only a list of known extras is taken as EXTRAS, anything else is reported and ignored.
_fpc_env_main() {
  FPC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
  FPC_VENV="$FPC_ROOT/.venv"
  FPC_EXTRAS=ros
  if [ -n "${1:-}" ]; then
    if [[ "$1" =~ ^(ros|train|dev)(,(ros|train|dev))*$ ]]; then
      FPC_EXTRAS="$1"
    else
      echo "[fpc_ros] env.sh: '$1' is not a list of extras (ros, train, dev, comma-separated): ignored," \
           "using '$FPC_EXTRAS' (sourced from a script, it sees that script's arguments)" >&2
    fi
  fi
  local py stamp hash
  if [ ! -x "$FPC_VENV/bin/python" ]; then
    py=python3.11; command -v "$py" >/dev/null 2>&1 || py=python3
    echo "[fpc_ros] creating $FPC_VENV with $("$py" --version)" >&2
    "$py" -m venv "$FPC_VENV" || { echo "[fpc_ros] creating $FPC_VENV failed" >&2; return 1; }
  fi
  stamp="$FPC_VENV/.fpc_installed_${FPC_EXTRAS//,/_}"
  hash="$(sha256sum "$FPC_ROOT/setup.py" | cut -d' ' -f1)"
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$hash" ]; then
    echo "[fpc_ros] installing fpc_ros[$FPC_EXTRAS] into $FPC_VENV (first run takes a few minutes)" >&2
    "$FPC_VENV/bin/python" -m pip install -q --disable-pip-version-check -e "$FPC_ROOT[$FPC_EXTRAS]" 2>&1 \
      | grep -v "is ignored: it is neither a file nor a directory" >&2 || true   # the import below is the check
    "$FPC_VENV/bin/python" -c "import fpc_ros" || { echo "[fpc_ros] install failed" >&2; return 1; }
    echo "$hash" > "$stamp"
  fi
  # tf2_msgs is not on PyPI: build it into the venv once (skipped when importable, e.g. a sourced ROS
  # install). Without it the node runs without TF, so a failure warns instead of stopping here.
  case ",$FPC_EXTRAS," in
    *,ros,*) bash "$FPC_ROOT/launch_scripts/build_tf2_msgs.sh" "$FPC_VENV" \
               || echo "[fpc_ros] warning: tf2_msgs not built: fpc_vo will publish no /tf" >&2 ;;
  esac
  case ":$PATH:" in *":$FPC_VENV/bin:"*) ;; *) export PATH="$FPC_VENV/bin:$PATH" ;; esac
  # Keep DDS traffic on this machine unless the user chose otherwise.
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
  # Fast DDS: shared memory for whole images + loopback UDP (config/fastdds_localhost.xml), only while
  # DDS stays local and no profile of the user's is set (fpc_ros/ros/transport.py has the same rule).
  if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
     && [ "${ROS_AUTOMATIC_DISCOVERY_RANGE^^}" = "LOCALHOST" ] \
     && [[ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" == rmw_fastrtps* ]]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$FPC_ROOT/config/fastdds_localhost.xml"
  fi
  return 0
}
_fpc_env_main "$@"
_fpc_env_rc=$?
unset -f _fpc_env_main
# sourced: return to the caller's shell; run as a program: exit
return "$_fpc_env_rc" 2>/dev/null || exit "$_fpc_env_rc"
