#!/usr/bin/env bash
# Runs the whole test suite against the colcon-installed package (set up by scripts/setup.sh if needed).
# Usage: bash scripts/test.sh [pytest args...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}"
# every C loop built beside its source (the tests import the source tree)
built=1
for c in dynarray_ros/*/*.c; do compgen -G "${c%.c}*.so" >/dev/null || built=0; done
if [[ ! -x .venv/bin/python || ! -x install/dynarray_ros/lib/dynarray_ros/demo || $built -eq 0 ]]; then
  bash scripts/setup.sh --no-demo
fi
# shellcheck disable=SC1091
source .venv/bin/activate
set +u; source install/setup.bash; set -u
exec python -m pytest -q -rs -p no:cacheprovider test "$@"
