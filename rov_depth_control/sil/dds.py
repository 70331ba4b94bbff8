"""
DDS set-up of the run's processes.

The Fast DDS profile, the discovery range and the environment of a case's children.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Mapping, Optional

from .processes import RUN_MARKER_ENV

# The Fast DDS profile of the run's processes (loopback UDP, no shared memory, a
# 20 ms heartbeat); the file says why. One copy is written into the run's logs.
PROFILE_PATH = Path(__file__).parent.parent / 'data' / 'fastdds_loopback_udp.xml'
FASTDDS_PROFILE = PROFILE_PATH.read_text()
OWN_PROFILE_NAME = 'rov_depth_control_fastdds.xml'
PROFILE_ENV = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
DISCOVERY_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
# The file names our profile has: the run's copy, and the package's file (which the
# launch file and share/rov_depth_control/environment/loopback_udp.sh name).
OUR_PROFILE_NAMES = (OWN_PROFILE_NAME, PROFILE_PATH.name)


def loopback_environment() -> Dict[str, str]:
    """
    Return the variables that put a process on :data:`PROFILE_PATH`, one machine.

    What the launch file gives its nodes: the profile, and SUBNET as
    :func:`discovery_range` says under it.
    """
    return {PROFILE_ENV[0]: str(PROFILE_PATH), DISCOVERY_ENV: 'SUBNET'}


def use_fastdds_profile(log_dir: Path) -> str:
    """
    Make :data:`FASTDDS_PROFILE` the Fast DDS profile of this process and its children.

    Unless the user's environment names a profiles file already (then that one
    is used, unchanged). Returns the path in effect. Must run before this
    process creates its first DDS participant (Fast DDS reads the file once).
    """
    for name in PROFILE_ENV:
        if os.environ.get(name):
            return os.environ[name]
    path = Path(log_dir) / OWN_PROFILE_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists():
        path.write_text(FASTDDS_PROFILE)
    os.environ[PROFILE_ENV[0]] = str(path.absolute())
    return os.environ[PROFILE_ENV[0]]


def discovery_range(environ: Optional[Mapping[str, str]] = None) -> str:
    """
    ROS_AUTOMATIC_DISCOVERY_RANGE for the run's processes.

    Under our own profile SUBNET: the profile's locators already keep discovery
    and data on 127.0.0.1, and LOCALHOST would make rmw_fastrtps add the shared
    memory transport the profile leaves out. Under a user's profile, LOCALHOST.
    """
    environ = os.environ if environ is None else environ
    ours = [Path(environ.get(name, '')).name in OUR_PROFILE_NAMES for name in PROFILE_ENV]
    return 'SUBNET' if any(ours) else 'LOCALHOST'


def child_env(domain_id: int, marker: str, base: Optional[Mapping[str, str]] = None
              ) -> Dict[str, str]:
    """Environment of a case's children: private domain, loopback discovery, plain logs."""
    env = dict(os.environ if base is None else base)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        DISCOVERY_ENV: discovery_range(env),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_COLORIZED_OUTPUT': '0',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
        RUN_MARKER_ENV: marker,
    })
    env.pop('ROS_STATIC_PEERS', None)
    return env
