#!/usr/bin/env bash
# Create (or reuse) .venv in the checkout with the pinned dependencies and this
# package installed editable. Safe to run again: it only works when the
# requirements changed. Where a ROS 2 Jazzy installation is sourced
# (ROS_DISTRO=jazzy), the venv sees its rclpy and no ROS wheels are installed.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
py=${PYTHON:-python3}
ros_mode=wheels
[ "${ROS_DISTRO:-}" = jazzy ] && ros_mode=system
want=$(cd "$root" && cat scripts/bootstrap.sh requirements.txt requirements-ros.txt setup.py setup.cfg package.xml | sha256sum | cut -c1-16)-$ros_mode
stamp="$venv/.bootstrap-stamp"
if [ -x "$venv/bin/python" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
  exit 0
fi
echo "bootstrap: setting up $venv ($ros_mode ROS 2)" >&2
if [ "$ros_mode" = system ]; then
  "$py" -m venv --system-site-packages "$venv"
  reqs=(-r "$root/requirements.txt")
else
  "$py" -m venv "$venv"
  reqs=(-r "$root/requirements.txt" -r "$root/requirements-ros.txt")
fi
# A pip recent enough for PEP 660 editable installs: older ones fall back to
# `setup.py develop`, which puts the console scripts where setup.cfg tells colcon.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "pip==26.3"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${reqs[@]}"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
  --no-build-isolation -e "$root"
echo "$want" > "$stamp"
