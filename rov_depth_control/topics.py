"""
Topic names, message types and frames of the node graph: one table (no ROS import).

Depth z is positive down (NED). Every message's ``header.stamp`` is the time
of the sample (the plant's or the control tick's), not of publication.
"""

from __future__ import annotations

import importlib
import re
from typing import Dict, NamedTuple, Optional, Tuple

# frame_id of positions and the reference: a world frame, z down.
WORLD_FRAME = 'world_ned'
# frame_id of velocities, accelerations and forces: the vehicle, forward-right-down.
BODY_FRAME = 'base_link_frd'

# The topics' names, each written here once; what each is follows in TABLE.
DEPTH = '/rov/depth'
VELOCITY = '/rov/velocity'
ACCELERATION = '/rov/acceleration'
DISTURBANCE = '/rov/disturbance'
REF_DEPTH = '/rov/reference/depth'
REF_VELOCITY = '/rov/reference/velocity'
REF_ACCELERATION = '/rov/reference/acceleration'
THRUST = '/rov/thrust'
DISTURBANCE_ESTIMATE = '/rov/disturbance_estimate'
THRUST_APPLIED = '/rov/thrust_applied'
REFERENCE_START = '/rov/reference/start'
CONTROLLER_STATUS = '/rov/controller/status'
PLANT_STATUS = '/rov/plant/status'
# The simulated time of the lockstep graph (rosgraph_msgs/Clock, the ROS convention's name).
CLOCK = '/clock'

_POINT = 'geometry_msgs/msg/PointStamped'
_TWIST = 'geometry_msgs/msg/TwistStamped'
_ACCEL = 'geometry_msgs/msg/AccelStamped'
_WRENCH = 'geometry_msgs/msg/WrenchStamped'
_STRING = 'std_msgs/msg/String'


class Topic(NamedTuple):
    """A topic of the graph: one row of :data:`TABLE`."""

    name: str
    type_name: str  # ROS type name, e.g. 'geometry_msgs/msg/PointStamped'
    field: Optional[str]  # a stamped float's value (what a vehicle's driver fills); None: not one
    frame: Optional[str]  # header.frame_id; None: no header
    latched: bool = False  # published transient local: a late subscriber gets the last one
    analysed: bool = False  # read by the analysis (Table 1, Figure 3, the checks)


TABLE: Tuple[Topic, ...] = (
    Topic(DEPTH, _POINT, 'point.z', WORLD_FRAME, analysed=True),
    Topic(VELOCITY, _TWIST, 'twist.linear.z', BODY_FRAME, analysed=True),
    Topic(ACCELERATION, _ACCEL, 'accel.linear.z', BODY_FRAME, analysed=True),
    Topic(DISTURBANCE, _WRENCH, 'wrench.force.z', BODY_FRAME, analysed=True),
    Topic(REF_DEPTH, _POINT, 'point.z', WORLD_FRAME, analysed=True),
    Topic(REF_VELOCITY, _TWIST, 'twist.linear.z', WORLD_FRAME, analysed=True),
    Topic(REF_ACCELERATION, _ACCEL, 'accel.linear.z', WORLD_FRAME, analysed=True),
    Topic(THRUST, _WRENCH, 'wrench.force.z', BODY_FRAME, analysed=True),
    Topic(DISTURBANCE_ESTIMATE, _WRENCH, 'wrench.force.z', BODY_FRAME, analysed=True),
    # the thrust the plant applied over the step starting at the stamp (after saturation)
    Topic(THRUST_APPLIED, _WRENCH, 'wrench.force.z', BODY_FRAME),
    # the experiment's start: stamped with the reference's t = 0 (point.z = z_d(0)); the
    # simulated plant starts its world there (a node that joins late still learns it)
    Topic(REFERENCE_START, _POINT, 'point.z', WORLD_FRAME, latched=True),
    # the controller's mode, published on change
    Topic(CONTROLLER_STATUS, _STRING, None, None, latched=True),
    # the simulated plant's world: 'holding' (the vehicle held at its initial state, the
    # world's clock not started) until /rov/reference/start, then 'running: ...' naming
    # the start instant and how long the world was held
    Topic(PLANT_STATUS, _STRING, None, None, latched=True),
    Topic(CLOCK, 'rosgraph_msgs/msg/Clock', None, None),
)
BY_NAME: Dict[str, Topic] = {t.name: t for t in TABLE}

# The state the controller uses, the plant's whole sample, the reference.
STATE_TOPICS = (DEPTH, VELOCITY)
SAMPLE_TOPICS = (DEPTH, VELOCITY, ACCELERATION)
REFERENCE_TOPICS = (REF_DEPTH, REF_VELOCITY, REF_ACCELERATION)

# The mode of a controller with nothing to report (any other text is an episode worth naming).
STATUS_OK = 'ok'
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

# Views of TABLE. topic -> (ROS type, value field): the analysed topics; every stamped
# float of the loop (those and /rov/thrust_applied); every stamped float (and the start).
TOPICS = {t.name: (t.type_name, t.field) for t in TABLE if t.analysed}
GRAPH_TOPICS = {t.name: (t.type_name, t.field) for t in TABLE if t.field and not t.latched}
STAMPED_TOPICS = {t.name: (t.type_name, t.field) for t in TABLE if t.field}
REFERENCE_START_TYPE = STAMPED_TOPICS[REFERENCE_START]
CONTROLLER_STATUS_TYPE = BY_NAME[CONTROLLER_STATUS].type_name
PLANT_STATUS_TYPE = BY_NAME[PLANT_STATUS].type_name
# Every topic of the graph but /clock -> ROS type: what the recorder records by
# default, as `ros2 bag record --all` of the running graph would.
RECORDED_TOPICS = {t.name: t.type_name for t in TABLE if t.name != CLOCK}
# Published transient local: a subscription must be too, to get the state already latched.
LATCHED_TOPICS = tuple(t.name for t in TABLE if t.latched)


def frame_id(topic: str) -> str:
    """Return the ``header.frame_id`` of a stamped topic of the graph."""
    return BY_NAME[topic].frame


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
