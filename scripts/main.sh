#!/usr/bin/env bash
# The main job: reproduce Table 1 and Figure 3 into results/ (sets up .venv first if needed).
# Extra args go to `rov-depth`'s verb, e.g. `bash scripts/main.sh --estimators none,perceptron`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec "$root/.venv/bin/rov-depth" simulate --out "$root/results/simulate" "$@"
