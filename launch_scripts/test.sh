#!/usr/bin/env bash
# Run the whole test suite in the project's .venv (created or reused). Extra args go to pytest.
set -eo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh" ros,train,dev
cd "$FPC_ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# Lint gate (ruff.toml: unused imports and variables, undefined and redefined names).
ruff check --quiet . || { echo "[fpc_ros] ruff check failed" >&2; exit 1; }
set +e
# -rxX names every xfail and xpass in the summary, so an expected failure never hides in a count.
python -m pytest -q -rsxX -p no:cacheprovider "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "[fpc_ros] pytest collected no tests: treating that as a failure" >&2
  exit 1
fi
exit "$rc"
