"""
The node graph, declared once (no ROS import): each node's subscriptions, publications, waits.

:data:`NODES` holds one :class:`NodeSpec` per node, in the order ``rov-depth
sil`` starts them. What derives from it:

* the subscriber counts the nodes wait for before their first output
  (:func:`subscriber_wait`): ``rov-depth sil``'s (sil/case.py) and the launch
  file's;
* the publishers ``rov-depth sil`` waits to see (``sil.graph.PUBLISHES``);
* the node-specific parameter names a params file may set
  (``core.params_file.NODE_PARAMETERS``);
* the ``subscribes`` and ``publishes`` rows of each node's docstring table,
  which test/unit/test_graph_spec.py checks against it.

Topic names and types are those of :mod:`rov_depth_control.topics`.
"""

from __future__ import annotations

from typing import Dict, FrozenSet, Iterable, NamedTuple, Sequence, Tuple

from . import topics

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


class NodeSpec(NamedTuple):
    """One node of the graph: its endpoints, its waits, its own parameters."""

    name: str
    subscribes: Tuple[Endpoint, ...]
    publishes: Tuple[Endpoint, ...]
    waits: Dict[str, Wait]  # wait parameter -> what it counts
    # parameters besides the scenario's (core/params.py) and rclpy's use_sim_time
    parameters: FrozenSet[str]


def _always(*names: str, modes: Tuple[str, ...] = BOTH) -> Tuple[Endpoint, ...]:
    return tuple(Endpoint(t, modes) for t in names)


_PLANT_STREAMS = topics.SAMPLE_TOPICS + (topics.DISTURBANCE, topics.THRUST_APPLIED)
_REAL_TIME_LOOP = frozenset({'cpu_slice', 'wait_for_subscribers', 'subscriber_wait_timeout',
                             'loop_report'})

NODES: Dict[str, NodeSpec] = {spec.name: spec for spec in (
    NodeSpec(
        'recorder',
        subscribes=_always(*topics.RECORDED_TOPICS),  # its ``topics`` parameter
        publishes=(),
        waits={},
        parameters=frozenset({'bag_path', 'flush_interval', 'drain_period', 'latched',
                              'topics', 'queue_depth', 'if_exists', 'keep_free'})),
    NodeSpec(
        'plant',
        subscribes=(Endpoint(topics.THRUST),
                    Endpoint(topics.REFERENCE_START, (REAL_TIME,), 'hold_until_reference')),
        publishes=_always(*_PLANT_STREAMS, topics.PLANT_STATUS)
        + _always(topics.CLOCK, modes=(LOCKSTEP,)),
        waits={'wait_for_subscribers': Wait(_PLANT_STREAMS)},
        parameters=_REAL_TIME_LOOP | {'lockstep', 'thrust_timeout', 'stall_warning',
                                      'clock_period', 'timing_log', 'hold_until_reference',
                                      'executor'}),
    NodeSpec(
        'estimator',
        subscribes=_always(*topics.SAMPLE_TOPICS, *topics.REFERENCE_TOPICS)
        + (Endpoint(topics.THRUST_APPLIED, when='estimator_thrust applied'),
           Endpoint(topics.THRUST, (LOCKSTEP,), 'estimator_thrust commanded', False),
           Endpoint(topics.THRUST, (REAL_TIME,))),  # real time: each thrust is its tick
        publishes=_always(topics.DISTURBANCE_ESTIMATE),
        waits={},
        parameters=frozenset({'lockstep', 'target_limit', 'state_timeout', 'stall_warning',
                              'loop_report'})),
    NodeSpec(
        'controller',
        subscribes=_always(*topics.STATE_TOPICS)
        + (Endpoint(topics.ACCELERATION, when='law ardusub', by_default=False),)
        + _always(*topics.REFERENCE_TOPICS, topics.DISTURBANCE_ESTIMATE),
        publishes=_always(topics.THRUST, topics.CONTROLLER_STATUS),
        waits={'wait_for_subscribers': Wait((topics.THRUST,))},
        parameters=_REAL_TIME_LOOP | {'lockstep', 'state_timeout', 'estimate_timeout',
                                      'reference_timeout', 'stall_warning', 'timing_log',
                                      'executor'}),
    NodeSpec(
        'trajectory',
        subscribes=_always(topics.THRUST, modes=(LOCKSTEP,)),
        publishes=_always(*topics.REFERENCE_TOPICS, topics.REFERENCE_START),
        waits={'wait_for_subscribers': Wait(topics.REFERENCE_TOPICS, BOTH),
               'wait_for_start_subscribers': Wait((topics.REFERENCE_START,))},
        parameters=_REAL_TIME_LOOP | {'lockstep', 'stall_warning',
                                      'wait_for_start_subscribers'}),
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
    """Return node -> the parameters it declares besides the scenario's."""
    return {name: spec.parameters for name, spec in NODES.items()}
