"""
The node graph, declared once (no ROS import): each node's endpoints, waits, parameters.

:data:`NODES` holds one :class:`NodeSpec` per node, in the order ``rov-depth
sil`` starts them: the topics it subscribes to and publishes, in real time
and in lockstep; the waits for subscribers before its first output; its own
parameters (besides the scenario's of core/params.py) with their ranges and
defaults, which the node declares. What derives from it:

* the subscriber counts the nodes wait for before their first output
  (:func:`subscriber_wait`): ``rov-depth sil``'s (sil/case.py) and the launch
  file's;
* the publishers ``rov-depth sil`` waits to see (``sil.graph.PUBLISHES``);
* the parameters each node declares (``ros/node_parameters.NodeParameters``) and the
  names a params file may set (``core.params_file.NODE_PARAMETERS``);
* the ``subscribes`` and ``publishes`` rows of each node's docstring table,
  which test/unit/test_graph_spec.py checks against it.

Topic names and types are those of :mod:`rov_depth_control.topics`.
"""

from __future__ import annotations

from typing import Any, Dict, FrozenSet, Iterable, NamedTuple, Sequence, Tuple

from . import topics
from .param_spec import ParamSpec

REAL_TIME, LOCKSTEP = 'real time', 'lockstep'
BOTH = (REAL_TIME, LOCKSTEP)


class Endpoint(NamedTuple):
    """A node's subscription or publication of one topic."""

    topic: str
    modes: Tuple[str, ...] = BOTH  # where the node has it: real time, lockstep
    when: str = ''  # the parameter value that gives it ('' always), e.g. 'law ardusub'
    by_default: bool = True  # whether the default parameters give it


class Wait(NamedTuple):
    """A wait parameter: the node's first output waits for these publications' subscribers."""

    topics: Tuple[str, ...]
    modes: Tuple[str, ...] = (REAL_TIME,)


class Param(NamedTuple):
    """A node's own parameter: its spec (type, range, meaning) and its default."""

    spec: ParamSpec
    default: Any


def _param(name: str, type_: str, description: str, default: Any, low=None, high=None,
           low_open: bool = False) -> Param:
    return Param(ParamSpec(name, type_, description, low, high, low_open), default)


class NodeSpec(NamedTuple):
    """One node of the graph: its endpoints, its waits, its own parameters."""

    name: str
    subscribes: Tuple[Endpoint, ...]
    publishes: Tuple[Endpoint, ...]
    waits: Dict[str, Wait]  # wait parameter -> what it counts
    # Its parameters besides the scenario's (core/params.py) and rclpy's use_sim_time:
    # those ros/node_parameters.NodeParameters declares, in order, with their ranges ...
    parameters: Tuple[Param, ...]
    # ... and the strings the node declares itself (file names, the recorder's own)
    declared: FrozenSet[str] = frozenset()


def _always(*names: str, modes: Tuple[str, ...] = BOTH) -> Tuple[Endpoint, ...]:
    return tuple(Endpoint(t, modes) for t in names)


_PLANT_STREAMS = topics.SAMPLE_TOPICS + (topics.DISTURBANCE, topics.THRUST_APPLIED)

# The parameters of several nodes.
_LOCKSTEP = _param('lockstep', 'bool',
                   'lockstep mode: step on messages (deterministic, equals the in-process '
                   'simulation) instead of wall-clock timers', False)
_SUBSCRIBER_WAIT_TIMEOUT = _param(
    'subscriber_wait_timeout', 'float',
    'real-time: the longest wait_for_subscribers may hold back the first output; then '
    'start anyway, with a warning (a missing recorder must not keep a vehicle idle) [s]',
    5.0, 0.0, 3600.0, True)
_CPU_SLICE = _param(
    'cpu_slice', 'float',
    "real-time: CPU time slice the node's loop asks of Linux's fair scheduler "
    '(sched_setattr, no privilege needed; EEVDF, kernel >= 6.12, clamps it to '
    '0.1-100 ms; older kernels ignore it): a short slice lets the loop preempt a busy '
    'core sooner when its tick is due. 0: the default slice [s]', 1e-4, 0.0, 0.1)
_STALL_WARNING = _param('stall_warning', 'float',
                        'lockstep: warn when no step was possible for this long (wall) [s]',
                        2.0, 0.0, 3600.0, True)
# Declared by the nodes themselves: loops.declare_loop_report, timing.timing_log,
# real_time.declare_executor.
_LOOP_REPORT, _TIMING_LOG, _EXECUTOR = 'loop_report', 'timing_log', 'executor'

NODES: Dict[str, NodeSpec] = {spec.name: spec for spec in (
    NodeSpec(
        'recorder',
        subscribes=_always(*topics.RECORDED_TOPICS),  # its ``topics`` parameter
        publishes=(),
        waits={},
        parameters=(),
        declared=frozenset({'bag_path', 'flush_interval', 'drain_period', 'latched', 'topics',
                            'queue_depth', 'if_exists', 'keep_free'})),
    NodeSpec(
        'plant',
        subscribes=(Endpoint(topics.THRUST),
                    Endpoint(topics.REFERENCE_START, (REAL_TIME,), 'hold_until_reference')),
        publishes=_always(*_PLANT_STREAMS, topics.PLANT_STATUS)
        + _always(topics.CLOCK, modes=(LOCKSTEP,)),
        waits={'wait_for_subscribers': Wait(_PLANT_STREAMS)},
        parameters=(
            _LOCKSTEP,
            _param('thrust_timeout', 'float',
                   'real-time: zero thrust once the command in effect is older than this '
                   '(by its stamp) [s]', 0.5, 0.0, 3600.0, True),
            _STALL_WARNING, _CPU_SLICE,
            _param('wait_for_subscribers', 'int',
                   'real-time: publish the first sample only once every sample topic has '
                   'this many matched subscriptions, e.g. 1 for a recorder started first '
                   '(0: at once)', 0, 0, 1000),
            _SUBSCRIBER_WAIT_TIMEOUT,
            _param('clock_period', 'float',
                   'lockstep: publish /clock every this much simulated time, and at the last '
                   'sample (every subscriber of /clock - each node under use_sim_time - takes '
                   'each one) [s]', 0.02, 0.0, 3600.0, True),
            _param('hold_until_reference', 'bool',
                   'real-time: hold the vehicle at its initial state until '
                   "/rov/reference/start, whose stamp is the world's t = 0 (false: the world "
                   'starts with the node)', True)),
        declared=frozenset({_LOOP_REPORT, _TIMING_LOG, _EXECUTOR})),
    NodeSpec(
        'estimator',
        subscribes=_always(*topics.SAMPLE_TOPICS, *topics.REFERENCE_TOPICS)
        + (Endpoint(topics.THRUST_APPLIED, when='estimator_thrust applied'),
           Endpoint(topics.THRUST, (LOCKSTEP,), 'estimator_thrust commanded', False),
           Endpoint(topics.THRUST, (REAL_TIME,))),  # real time: each thrust is its tick
        publishes=_always(topics.DISTURBANCE_ESTIMATE),
        waits={},
        parameters=(
            _LOCKSTEP,
            _param('target_limit', 'float',
                   'sanity bound: a training target |f| = |u - m z_ddot| above this is not '
                   'learned from [N]', 1e5, 0.0, 1e12, True),
            _param('state_timeout', 'float',
                   'real-time: no estimate from a plant sample older than this at the control '
                   'tick [s]', 0.1, 0.0, 3600.0, True),
            _STALL_WARNING),
        declared=frozenset({_LOOP_REPORT})),
    NodeSpec(
        'controller',
        subscribes=_always(*topics.STATE_TOPICS)
        + (Endpoint(topics.ACCELERATION, when='law ardusub', by_default=False),)
        + _always(*topics.REFERENCE_TOPICS, topics.DISTURBANCE_ESTIMATE),
        publishes=_always(topics.THRUST, topics.CONTROLLER_STATUS),
        waits={'wait_for_subscribers': Wait((topics.THRUST,))},
        parameters=(
            _LOCKSTEP,
            _param('state_timeout', 'float',
                   'watchdog: with no finite state sample newer than this, command zero '
                   'thrust [s]', 0.1, 0.0, 3600.0, True),
            _param('estimate_timeout', 'float',
                   'a disturbance estimate older than this is not used (conventional FL, '
                   'd_hat = 0) [s]', 0.1, 0.0, 3600.0, True),
            _param('reference_timeout', 'float',
                   'with a reference older than this, hold the last desired depth [s]', 0.5,
                   0.0, 3600.0, True),
            _STALL_WARNING, _CPU_SLICE,
            _param('wait_for_subscribers', 'int',
                   'real-time: send the first command only once /rov/thrust has this many '
                   'matched subscriptions (0: at once); the plant applies zero thrust '
                   'meanwhile', 0, 0, 1000),
            _SUBSCRIBER_WAIT_TIMEOUT),
        declared=frozenset({_LOOP_REPORT, _TIMING_LOG, _EXECUTOR})),
    NodeSpec(
        'trajectory',
        subscribes=_always(topics.THRUST, modes=(LOCKSTEP,)),
        publishes=_always(*topics.REFERENCE_TOPICS, topics.REFERENCE_START),
        waits={'wait_for_subscribers': Wait(topics.REFERENCE_TOPICS, BOTH),
               'wait_for_start_subscribers': Wait((topics.REFERENCE_START,))},
        parameters=(
            _LOCKSTEP, _STALL_WARNING, _CPU_SLICE,
            _param('wait_for_subscribers', 'int',
                   'start t = 0 (lockstep: publish ref(t_0)) only once each reference topic '
                   'has this many matched subscriptions (0: start at once)', 0, 0, 1000),
            _SUBSCRIBER_WAIT_TIMEOUT,
            _param('wait_for_start_subscribers', 'int',
                   'real-time: start t = 0 only once /rov/reference/start has this many '
                   "matched subscriptions (the simulated plant's, the recorder's), so that its "
                   'latched t = 0 reaches them at once (0: do not wait)', 0, 0, 1000)),
        declared=frozenset({_LOOP_REPORT})),
)}


def _default(endpoints: Iterable[Endpoint], mode: str) -> Tuple[str, ...]:
    return tuple(dict.fromkeys(e.topic for e in endpoints if mode in e.modes and e.by_default))


def subscriptions(node: str, mode: str = REAL_TIME) -> Tuple[str, ...]:
    """Return the topics ``node`` subscribes to in ``mode`` with the default parameters."""
    return _default(NODES[node].subscribes, mode)


def publications(node: str, mode: str = REAL_TIME) -> Tuple[str, ...]:
    """Return the topics ``node`` publishes in ``mode`` with the default parameters."""
    return _default(NODES[node].publishes, mode)


def every_topic(node: str) -> Tuple[FrozenSet[str], FrozenSet[str]]:
    """Return (subscribed, published): every topic of ``node`` in any mode, with any value."""
    spec = NODES[node]
    return (frozenset(e.topic for e in spec.subscribes),
            frozenset(e.topic for e in spec.publishes))


def subscribers(topic: str, among: Iterable[str], mode: str = REAL_TIME) -> int:
    """Return how many of the nodes ``among`` subscribe to ``topic`` (default parameters)."""
    return sum(topic in subscriptions(n, mode) for n in among)


def subscriber_wait(node: str, parameter: str, among: Iterable[str],
                    also: Sequence[str] = ()) -> int:
    """
    Return the value of ``node``'s wait ``parameter`` that waits for ``among``'s subscriptions.

    A wait holds the node's first output until each publication it counts
    (:attr:`NodeSpec.waits`) has that many matched subscriptions: the least,
    over those topics, of the subscriptions of the nodes ``among`` (real time,
    default parameters), one more where an observer outside the graph
    subscribes too (``also``: its topics).

    >>> subscriber_wait('trajectory', 'wait_for_start_subscribers', NODES)
    2
    """
    among = [n for n in among if n != node]
    return min(subscribers(t, among) + (t in also)
               for t in NODES[node].waits[parameter].topics)


def node_parameters() -> Dict[str, FrozenSet[str]]:
    """Return node -> the names of the parameters it declares besides the scenario's."""
    return {name: frozenset(p.spec.name for p in spec.parameters) | spec.declared
            for name, spec in NODES.items()}
