# Source in bash or zsh before `ros2 run rov_depth_control ...` to give the nodes
# what `ros2 launch rov_depth_control depth_control.launch.py` and `rov-depth sil`
# give them: the loopback-UDP Fast DDS profile next to this file (no shared
# memory; docs/design.md, "Middleware") and the discovery range it needs:
#
#   source "$(ros2 pkg prefix --share rov_depth_control)/environment/loopback_udp.sh"
#
# One machine only. For a graph across machines, do not source it (or open a
# new shell): your own profile then applies.

if [ -n "${BASH_VERSION:-}" ]; then
  _rov_depth_here=${BASH_SOURCE[0]}
elif [ -n "${ZSH_VERSION:-}" ]; then
  # zsh syntax, hidden from bash's parser.
  eval '_rov_depth_here=${(%):-%x}'
else
  _rov_depth_here=
fi
_rov_depth_profile=$(cd "$(dirname "${_rov_depth_here:-.}")" && pwd)/fastdds_loopback_udp.xml
if [ -n "$_rov_depth_here" ] && [ -f "$_rov_depth_profile" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_rov_depth_profile"
  # SUBNET, not LOCALHOST: under LOCALHOST rmw_fastrtps adds shared memory back;
  # the profile's locators keep discovery and data on 127.0.0.1.
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
elif [ -z "$_rov_depth_here" ]; then
  echo "loopback_udp.sh: source it from bash or zsh (this shell cannot tell where the file is)" >&2
else
  echo "loopback_udp.sh: no Fast DDS profile at $_rov_depth_profile; nothing set" >&2
fi
unset _rov_depth_here _rov_depth_profile
