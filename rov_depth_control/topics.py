"""
Topic names, message types and frames of the node graph, defined once (no ROS import).

Depth z is positive down (NED). Every message's ``header.stamp`` is the time
of the sample (the plant's or the control tick's), not of publication.
"""

from __future__ import annotations

import importlib
import re
from typing import Dict, Optional, Tuple

# frame_id of positions and the reference: a world frame, z down.
WORLD_FRAME = 'world_ned'
# frame_id of velocities, accelerations and forces: the vehicle, forward-right-down.
BODY_FRAME = 'base_link_frd'

# topic -> (ROS type name, field holding the value). The field path is what the
# analysis reads, so a real vehicle's driver only has to fill these.
TOPICS = {
    '/rov/depth': ('geometry_msgs/msg/PointStamped', 'point.z'),
    '/rov/velocity': ('geometry_msgs/msg/TwistStamped', 'twist.linear.z'),
    '/rov/acceleration': ('geometry_msgs/msg/AccelStamped', 'accel.linear.z'),
    '/rov/disturbance': ('geometry_msgs/msg/WrenchStamped', 'wrench.force.z'),
    '/rov/reference/depth': ('geometry_msgs/msg/PointStamped', 'point.z'),
    '/rov/reference/velocity': ('geometry_msgs/msg/TwistStamped', 'twist.linear.z'),
    '/rov/reference/acceleration': ('geometry_msgs/msg/AccelStamped', 'accel.linear.z'),
    '/rov/thrust': ('geometry_msgs/msg/WrenchStamped', 'wrench.force.z'),
    '/rov/disturbance_estimate': ('geometry_msgs/msg/WrenchStamped', 'wrench.force.z'),
}

DEPTH = '/rov/depth'
VELOCITY = '/rov/velocity'
ACCELERATION = '/rov/acceleration'
DISTURBANCE = '/rov/disturbance'
REF_DEPTH = '/rov/reference/depth'
REF_VELOCITY = '/rov/reference/velocity'
REF_ACCELERATION = '/rov/reference/acceleration'
THRUST = '/rov/thrust'
DISTURBANCE_ESTIMATE = '/rov/disturbance_estimate'

# The state the controller uses, the plant's whole sample, the reference.
STATE_TOPICS = (DEPTH, VELOCITY)
SAMPLE_TOPICS = (DEPTH, VELOCITY, ACCELERATION)
REFERENCE_TOPICS = (REF_DEPTH, REF_VELOCITY, REF_ACCELERATION)

# Not analysed, but part of the graph's interface:
# the thrust the plant applied over the step starting at the stamp (after saturation)
THRUST_APPLIED = '/rov/thrust_applied'
THRUST_APPLIED_TYPE = ('geometry_msgs/msg/WrenchStamped', 'wrench.force.z')
# the experiment's start, latched: stamped with the reference's t = 0 (point.z = z_d(0));
# the simulated plant starts its world there (a node that joins late still learns it)
REFERENCE_START = '/rov/reference/start'
REFERENCE_START_TYPE = ('geometry_msgs/msg/PointStamped', 'point.z')
# the controller's mode, std_msgs/String, latched, published on change
CONTROLLER_STATUS = '/rov/controller/status'
CONTROLLER_STATUS_TYPE = 'std_msgs/msg/String'
# The mode of a controller with nothing to report (any other text is an episode worth naming).
STATUS_OK = 'ok'
# the simulated plant's world, std_msgs/String, latched: 'holding' (the vehicle held at
# its initial state, the world's clock not started) until /rov/reference/start, then
# 'running: ...' naming the start instant and how long the world was held
PLANT_STATUS = '/rov/plant/status'
PLANT_STATUS_TYPE = 'std_msgs/msg/String'
PLANT_STATUS_HOLDING = 'holding'
PLANT_STATUS_RUNNING = 'running'


def stamp_text(t_ns: int) -> str:
    """Return a stamp [ns] as exact seconds, 'S.NNNNNNNNN' (a float has no ns at this size)."""
    return f'{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000:09d}'


def plant_running_status(t0_ns: int, why: str, held_s: float) -> str:
    """Return the plant's status once its world runs: the exact stamp of t = 0, the hold."""
    return (f'{PLANT_STATUS_RUNNING}: t = 0 at stamp {stamp_text(t0_ns)} s ({why}), '
            f'held {held_s:.3f} s')


_RUNNING = re.compile(PLANT_STATUS_RUNNING
                      + r': t = 0 at stamp (\d+)\.(\d{9}) s \(.*\), held ([0-9.]+) s$')


def parse_plant_running_status(text: str) -> Optional[Tuple[int, float]]:
    """(t0 [ns], held [s]) of a :func:`plant_running_status` text; None for another text."""
    m = _RUNNING.match(text)
    return None if m is None else (int(m.group(1)) * 1_000_000_000 + int(m.group(2)),
                                   float(m.group(3)))


# What the analysis needs to compute Table 1 and Figure 3 from a bag.
REQUIRED_FOR_TABLE1 = (DEPTH, REF_DEPTH, THRUST)

# Every stamped topic of the graph: the analysed ones and /rov/thrust_applied.
GRAPH_TOPICS = dict(TOPICS, **{THRUST_APPLIED: THRUST_APPLIED_TYPE})
# Every topic whose message is a stamped float: the graph's, and the experiment's start.
STAMPED_TOPICS = dict(GRAPH_TOPICS, **{REFERENCE_START: REFERENCE_START_TYPE})

# Every topic of the graph -> ROS type: what the recorder records by default, as
# `ros2 bag record --all` of the running graph would.
RECORDED_TOPICS = dict({t: typ for t, (typ, _) in STAMPED_TOPICS.items()},
                       **{CONTROLLER_STATUS: CONTROLLER_STATUS_TYPE,
                          PLANT_STATUS: PLANT_STATUS_TYPE})
# Published transient local: a subscription must be too, to get the state already latched.
LATCHED_TOPICS = (CONTROLLER_STATUS, PLANT_STATUS, REFERENCE_START)

# Positions and the whole reference are in the world frame; velocities,
# accelerations and forces of the vehicle in its body frame.
_WORLD_TOPICS = (DEPTH, REFERENCE_START) + REFERENCE_TOPICS


def frame_id(topic: str) -> str:
    """Return the ``header.frame_id`` of a topic of the graph."""
    return WORLD_FRAME if topic in _WORLD_TOPICS else BODY_FRAME


_MESSAGE_CLASSES: Dict[str, type] = {}


def message_class(type_name: str) -> type:
    """
    Return the Python class of a ROS message type, e.g. ``'std_msgs/msg/String'``.

    Imported on first use (this module imports nothing of ROS itself); raises
    ImportError or AttributeError if the type is not installed.
    """
    cls = _MESSAGE_CLASSES.get(type_name)
    if cls is None:
        pkg, kind, name = type_name.split('/')
        cls = _MESSAGE_CLASSES[type_name] = getattr(importlib.import_module(f'{pkg}.{kind}'),
                                                    name)
    return cls
