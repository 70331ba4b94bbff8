#!/usr/bin/env bash
# The main job, into results/: Table 1 and Figure 3 in-process (seconds), the
# comparison of every scenario x controller over 1000 seeds (about 2 minutes),
# and Table 1 and Figure 3 on the ROS 2 node graph in real time (about 4
# minutes). Extra arguments go to simulate and sil. Sets up .venv first if needed.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
rov_depth="$root/.venv/bin/rov-depth"
if [ -e "$root/results/sil" ]; then  # the recorder refuses to overwrite a bag
  mv "$root/results/sil" "$root/results/sil.previous-$(date +%Y%m%d-%H%M%S)"
fi
echo "== rov-depth simulate (in-process core) -> results/simulate" >&2
"$rov_depth" simulate --out "$root/results/simulate" "$@"
echo "== rov-depth compare (every scenario x controller, 1000 seeds) -> results/compare" >&2
"$rov_depth" compare --out "$root/results/compare"
echo "== rov-depth sil (node graph, separate processes, real time) -> results/sil" >&2
"$rov_depth" sil --out "$root/results/sil" "$@"
