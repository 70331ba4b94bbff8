"""
When a node's tick runs: real time on the wall clock, or lockstep on its inputs.

A node owns its tick (take the inputs, call the core, publish); a driver only
calls it, and knows nothing of what the tick computes:

* :class:`RealTime`: ``on_tick(scheduled_ns)`` every period on the wall clock
  (:class:`.loops.PeriodicLoop`), the subscriptions' queues taken just before
  (:class:`.loops.DrainedInputs`: nothing is dispatched between ticks);
* :class:`Triggered`: ``on_trigger(t_ns, value)`` for each message of one
  topic (:class:`.loops.InputLoop`), the other inputs taken just before;
* :class:`StandardRealTime`: ``on_tick(scheduled_ns)`` from an rclpy timer, every
  input a typed subscription callback, spun by an rclpy executor
  (:class:`.loops.TimerLoop`; the node's ``executor`` parameter picks it);
* :class:`Lockstep`: step k of n as soon as ``ready(k)`` finds its inputs
  (:class:`.loops.InputLoop`, no timeouts), with a stall warning. Every node
  hands it the same two hooks, ``_lockstep_ready(k)`` (:class:`Ready` with the
  step's inputs, or :class:`Lacking` with the topics still missing) and
  ``_lockstep_step(k, inputs)``.

Each may hold the node's first output back until its publishers have their
subscribers (:meth:`Driver.wait_for_subscribers`, a :class:`StartGate`). Every
driver owns its loop: the node talks to the driver only (``stream_qos`` for
its streams' publishers, ``message``, and ``align``, ``skip`` or ``tick`` where
its driver has them), :func:`.lifecycle.run` spins the driver
(:meth:`Driver.spin`) instead of the executor and finishes it
(:meth:`Driver.finish`).
"""

from __future__ import annotations

from functools import partial
import time
from typing import Any, Callable, Iterable, List, NamedTuple, Optional, Sequence, Tuple, Union

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import rclpy
from rclpy.clock import Clock, ClockType

from .loops import DrainedInputs, EXECUTORS, InputLoop, PeriodicLoop, TimerLoop
from .messages import make_msg, msg_type, read_msg
from .qos import CONTROL_QOS, LOCKSTEP_LATCHED_QOS, STREAM_QOS
from ..cdr import encode
from ..core.params import ParameterError
from ..core.schedule import NS

# (topic, handler(t_ns, value, received_ns)[, qos]): real time takes a QoS per input;
# every driver calls every handler so (received_ns: the arrival, loops.received_ns)
Inputs = Iterable[Tuple]


class StartGate:
    """
    Holds a node's first output until each of ``publishers`` has ``wanted`` subscriptions.

    ``wanted`` is one count for every publisher, or a sequence of one count per
    publisher. A volatile subscriber (the recorder) misses what was published
    before it matched, and a latched message reaches a subscriber only once
    matched. With ``timeout_s`` (real time), the gate opens anyway after that
    long, with a warning: a missing recorder must not keep a vehicle idle;
    without (lockstep), it waits: the loop cannot run without its subscribers.
    """

    def __init__(self, node, publishers: Sequence[Any], wanted,
                 timeout_s: Optional[float] = None):
        self._node = node
        publishers = list(publishers)
        counts = [wanted] * len(publishers) if isinstance(wanted, int) else list(wanted)
        self._wanted = [(p, n) for p, n in zip(publishers, counts) if n > 0]
        self._timeout_s = timeout_s
        self._created_ns = _steady_ns()
        self._logged = False
        self.is_open = not self._wanted

    def closed(self) -> bool:
        """Whether to hold the output still; logs the wait once, and its end."""
        if self.is_open:
            return False
        log = self._node.get_logger()
        missing = [f'{p.topic_name} ({n})' for p, n in self._wanted
                   if p.get_subscription_count() < n]
        if not missing:
            self.is_open = True
            if self._logged:
                log.info('subscribers matched: starting')
            return False
        if self._timeout_s is not None and \
                (_steady_ns() - self._created_ns) / NS > self._timeout_s:
            log.warning(f'starting without the subscribers of {", ".join(missing)} after '
                        f'{self._timeout_s:g} s')
            self.is_open = True
            return False
        if not self._logged:
            self._logged = True
            log.info(f'waiting for the subscribers of {", ".join(missing)}')
        return True


def declare_executor(node) -> str:
    """Declare the node's ``executor`` parameter (real time): its value, one of EXECUTORS."""
    value = node.declare_parameter('executor', EXECUTORS[0], ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        additional_constraints='one of ' + ', '.join(EXECUTORS),
        description="real-time: own_loop (the node's own loop, drained inputs, CDR bytes), "
                    "events (rclpy's EventsExecutor, a timer, typed callbacks and messages) "
                    'or single (the same on a SingleThreadedExecutor)')).value
    if value not in EXECUTORS:
        raise ParameterError(f"parameter 'executor' = {value!r} is not one of "
                             f"{', '.join(EXECUTORS)}")
    return value


def real_time(node, period_ns: int, inputs: Inputs, on_tick: Callable[[int], None],
              cpu_slice_s: float = 0.0):
    """Return the real-time driver the node's ``executor`` parameter names."""
    kind = declare_executor(node)
    if kind == 'own_loop':
        return RealTime(node, period_ns, inputs, on_tick, cpu_slice_s)
    return StandardRealTime(node, period_ns, inputs, on_tick, cpu_slice_s, kind)


class Driver:
    """
    What every driver gives its node and :func:`.lifecycle.run`: it owns the node's loop.

    ``stream_qos`` is the QoS of the node's stream publishers (the driver's
    mode: real time or lockstep), ``message(topic, t_ns, value)`` what the
    node publishes (CDR bytes on the own loops); :meth:`spin` runs the node
    until its context shuts down, :meth:`finish` reports the loop's deadline
    record, if it keeps one.
    """

    message = staticmethod(encode)  # what the node publishes: CDR bytes
    stream_qos = STREAM_QOS         # real time: reliable, volatile

    def __init__(self, node, loop):
        self._node = node
        self._loop = loop  # InputLoop, PeriodicLoop or TimerLoop
        self._gate: Optional[StartGate] = None

    def wait_for_subscribers(self, publishers: Sequence[Any], wanted,
                             timeout_s: Optional[float] = None) -> None:
        """Hold the node's first output until ``publishers`` are matched (:class:`StartGate`)."""
        self._gate = StartGate(self._node, publishers, wanted, timeout_s)

    def _held(self) -> bool:
        """Whether the output is held still (the gate closed)."""
        return self._gate is not None and self._gate.closed()

    def make_executor(self):
        """Return the executor that serves the rest of the node: rclpy's global one."""
        return rclpy.get_global_executor()

    def spin(self) -> None:
        """Run the node on its loop, the executor serving the rest of it, until shutdown."""
        executor = self.make_executor()
        executor.add_node(self._node)
        self._loop.spin(executor)

    def finish(self) -> None:
        """Report the loop's deadline record, if it keeps one (at the node's end)."""
        self._loop.finish()


class _Periodic(Driver):
    """A driver on a fixed-rate loop: its grid may move, and time lost be skipped."""

    def align(self, t_ns: int) -> None:
        """From the next tick on, tick on the grid ``t_ns + n period``."""
        self._loop.align(t_ns)

    def skip(self, t_ns: int, lost_ns: int) -> None:
        """Record ``lost_ns`` of the node's time skipped at ``t_ns`` (the deadline record)."""
        self._loop.record.skip(t_ns, lost_ns)


class RealTime(_Periodic):
    """``on_tick(scheduled_ns)`` every ``period_ns`` of wall time, the inputs taken first."""

    def __init__(self, node, period_ns: int, inputs: Inputs,
                 on_tick: Callable[[int], None], cpu_slice_s: float = 0.0):
        super().__init__(node, PeriodicLoop(node, period_ns, self._tick, cpu_slice_s))
        self.inputs = DrainedInputs(node, CONTROL_QOS, inputs)
        self._on_tick = on_tick

    def _tick(self, scheduled_ns: int) -> None:
        self.inputs.drain()
        if self._held():
            return
        self._on_tick(scheduled_ns)


class StandardRealTime(_Periodic):
    """
    ``on_tick(scheduled_ns)`` from an rclpy timer; each input a typed subscription callback.

    The standard path of :class:`RealTime`: ``handler(t_ns, value, received_ns)``
    is called as each message is dispatched (``received_ns``: the callback's
    time), the node publishes message objects (:attr:`message`), and
    :meth:`spin` spins the node with the executor named ``executor_kind``.
    """

    message = staticmethod(make_msg)  # what the node publishes: message objects

    def __init__(self, node, period_ns: int, inputs: Inputs,
                 on_tick: Callable[[int], None], cpu_slice_s: float = 0.0,
                 executor_kind: str = 'events'):
        super().__init__(node, TimerLoop(node, period_ns, self._tick, cpu_slice_s,
                                         executor_kind))
        self._on_tick = on_tick
        for topic, handler, *qos in inputs:
            node.create_subscription(msg_type(topic), topic, partial(_typed, topic, handler),
                                     qos[0] if qos else CONTROL_QOS)

    def make_executor(self):
        """Return the executor the node's ``executor`` parameter names: it runs the timer."""
        return self._loop.make_executor()

    def _tick(self, scheduled_ns: int) -> None:
        if self._held():
            return
        self._on_tick(scheduled_ns)


def _typed(topic: str, handler, msg) -> None:
    handler(*read_msg(topic, msg), time.time_ns())


class Triggered(Driver):
    """
    ``on_trigger(t_ns, value)`` for each message on ``trigger``, the other inputs taken first.

    A tick serving stamp t is due one ``deadline_period_ns`` after it: the
    node reports it done with :meth:`tick` (the deadline record).
    """

    def __init__(self, node, trigger: str, inputs: Inputs,
                 on_trigger: Callable[[int, float], None], deadline_period_ns: int):
        super().__init__(node, InputLoop(node, CONTROL_QOS, lambda: None,
                                         deadline_period_ns=deadline_period_ns))
        self.inputs = DrainedInputs(node, CONTROL_QOS, inputs)
        self._on_trigger = on_trigger
        self._received_ns = 0  # the arrival of the trigger being handled
        self._loop.add(trigger, self._triggered)

    def tick(self, t_ns: int) -> None:
        """Record the tick serving stamp ``t_ns`` as done now (called from ``on_trigger``)."""
        self._loop.tick(t_ns, self._received_ns)

    def _triggered(self, t_ns: int, value: float, received_ns: int) -> None:
        self._received_ns = received_ns
        self.inputs.drain()
        if self._held():
            return
        self._on_trigger(t_ns, value)


class Ready(NamedTuple):
    """A lockstep step's inputs, all in: what the node's ``_lockstep_step`` gets."""

    inputs: Any = None


class Lacking(NamedTuple):
    """A lockstep step not ready: the topics it still lacks, the one expected last at the end."""

    topics: Tuple[str, ...]


class Lockstep(Driver):
    """
    Step k = 0 .. n-1 in order, each as soon as its inputs are in; then done.

    ``ready(k)`` returns :class:`Ready` with the step's inputs, or
    :class:`Lacking` with the topics it still lacks (the one expected last at
    the end: the loop wakes for that one); ``on_step(k, inputs)`` does the
    step. No timeouts: a step waits for exactly what core/schedule.py says it
    uses, so the graph gives core.simulation's numbers bit for bit. A warning
    every ``stall_warning`` of wall time without a step names what step k
    lacks.

    The first steps run once the node is spun (a step needs no message to come
    first: the trajectory's first references need none) and its subscribers
    are matched (:meth:`~Driver.wait_for_subscribers`, no timeout: the loop
    cannot run without them). Its streams are latched
    (``LOCKSTEP_LATCHED_QOS``): a node that joins late still gets every step.
    """

    stream_qos = LOCKSTEP_LATCHED_QOS

    def __init__(self, node, inputs: Inputs, n_steps: int,
                 ready: Callable[[int], Union[Ready, Lacking]],
                 on_step: Callable[[int, Any], None],
                 stall_warning_s: float, what: str = 'step'):
        super().__init__(node, InputLoop(node, LOCKSTEP_LATCHED_QOS, self._advance))
        self._ready = ready
        self._on_step = on_step
        self._what = what
        self.n_steps = int(n_steps)
        self.k = 0  # the next step
        self.done = False
        self._lacking: List[str] = []
        for topic, handler in inputs:
            self._loop.add(topic, handler)
        # Polls the gate until it opens (steady: no /clock yet), then starts the steps;
        # without a gate it starts them at its first call, once the node is spun.
        self._start_timer = node.create_timer(
            0.01, self._start, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._stalled_at: Optional[Tuple[int, Tuple[str, ...]]] = None
        node.create_timer(stall_warning_s, self._check_stall,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _advance(self) -> Optional[Tuple[str, ...]]:
        """Every step whose inputs are in; returns the topics the next one lacks."""
        if self._start_timer is not None:
            return None  # not started: not spun yet, or the subscribers not all there
        while self.k < self.n_steps:
            got = self._ready(self.k)
            if isinstance(got, Lacking):
                self._lacking = list(got.topics)
                return got.topics
            if not isinstance(got, Ready):
                raise TypeError(f'lockstep: ready({self.k}) returned {got!r}, '
                                'neither Ready nor Lacking')
            self._on_step(self.k, got.inputs)
            self.k += 1
        if not self.done:
            self.done = True
            self._node.get_logger().info(f'lockstep: done after {self.n_steps} {self._what}s')
        return None

    def _start(self) -> None:
        if self._held():
            return
        self._node.destroy_timer(self._start_timer)
        self._start_timer = None
        self._advance()

    def _check_stall(self) -> None:
        # The same step lacking the same inputs at two checks in a row: no progress.
        if self.done:
            return
        now = (self.k, tuple(self._lacking))
        if now == self._stalled_at:
            what = ('the subscribers of its outputs' if self._start_timer is not None
                    else ', '.join(self._lacking) or 'its inputs')
            self._node.get_logger().warning(
                f'lockstep: no {self._what} for the last check period, waiting for '
                f'{what} ({self._what} {self.k})')
        self._stalled_at = now


def _steady_ns() -> int:
    return Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds
