#!/usr/bin/env bash
# Run the whole test suite (sets up .venv first if needed). Extra args go to pytest.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
# Every test uses its own ROS_DOMAIN_ID as well; this keeps discovery on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec "$root/.venv/bin/python" -m pytest -q -p no:cacheprovider test "$@"
