"""
Controller node: the feedback-linearization law of Eq. 4 (or a baseline law) on topics.

==========  ===================================================================
subscribes  /rov/depth, /rov/velocity (the state), /rov/reference/depth, velocity,
            acceleration (the reference), /rov/disturbance_estimate (d_hat)
computes    u = m (z_ddot_d - 2 lam e_dot - lam^2 e) + d_hat (core.law; the
            ``law`` parameter picks a baseline instead: pid, sliding_mode), in
            the mode core.modes.decide gives for the inputs at hand
publishes   /rov/thrust stamped with the tick; /rov/controller/status
            (latched, on change)
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

The modes (core/modes.py): ``safe: ...`` (no usable state or no reference:
zero thrust, until fresh inputs return; then control resumes by itself),
``hold: reference stale`` (the last desired depth, zero desired velocity and
acceleration), ``fallback: ...`` (no usable d_hat: conventional FL), ``ok``.
Non-finite state samples are never used. When a tick happens and on which
inputs is :mod:`.controller_stepping`'s (real time with the timeouts below;
lockstep waits for the schedule's inputs instead).
"""

from __future__ import annotations

from functools import partial
import math
import time

from rclpy.node import Node
from std_msgs.msg import String

from .controller_stepping import Lockstep, RealTime
from .lifecycle import run
from .messages import CONTROLLER_STATUS, encode, msg_type
from .params import (CPU_SLICE, LOCKSTEP, node_param, NodeParameters, STALL_WARNING,
                     SUBSCRIBER_WAIT_TIMEOUT)
from .qos import STATUS_QOS
from .records import StampedRecords
from .timing import timing_log as declare_timing_log
from .. import timing_log, topics
from ..core import law, modes, schedule
from ..core.schedule import NS

LAW_PARAMS = ('law', 'mass', 'drag_coefficient', 'lambda', 'thrust_limit',
              'pid_velocity_bandwidth', 'smc_gain', 'smc_boundary')
SCENARIO = LAW_PARAMS + ('control_rate', 'plant_rate', 'duration')
READ_ONLY = ('control_rate', 'plant_rate', 'duration', 'lockstep', 'stall_warning',
             'wait_for_subscribers', 'subscriber_wait_timeout', 'cpu_slice')
STATE_TIMEOUT = node_param(
    'state_timeout', 'float',
    'watchdog: with no finite state sample newer than this, command zero thrust [s]',
    0.0, 3600.0, True)
ESTIMATE_TIMEOUT = node_param(
    'estimate_timeout', 'float',
    'a disturbance estimate older than this is not used (conventional FL, d_hat = 0) [s]',
    0.0, 3600.0, True)
REFERENCE_TIMEOUT = node_param(
    'reference_timeout', 'float',
    'with a reference older than this, hold the last desired depth [s]', 0.0, 3600.0, True)
WAIT_FOR_SUBSCRIBERS = node_param(
    'wait_for_subscribers', 'int',
    'real-time: send the first command only once /rov/thrust has this many matched '
    'subscriptions (0: at once); the plant applies zero thrust meanwhile', 0, 1000)
EXTRA = [(LOCKSTEP, False), (STATE_TIMEOUT, 0.1), (ESTIMATE_TIMEOUT, 0.1),
         (REFERENCE_TIMEOUT, 0.5), (STALL_WARNING, 2.0), (CPU_SLICE, 1e-4),
         (WAIT_FOR_SUBSCRIBERS, 0), (SUBSCRIBER_WAIT_TIMEOUT, 5.0)]
STATE_TOPICS = (topics.DEPTH, topics.VELOCITY)
REF_TOPICS = (topics.REF_DEPTH, topics.REF_VELOCITY, topics.REF_ACCELERATION)

OK = modes.OK


class ControllerNode(Node):
    """Eq. 4 at ``control_rate`` with a state watchdog and the conventional-FL fallback."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.params = NodeParameters(self, SCENARIO, EXTRA, READ_ONLY, self._on_params)
        v = self.params.values
        self.law = law.make_law(v)
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        self.timing = declare_timing_log(self)  # rov-depth bench only; None: off
        self.used = (-1, -1)  # stamps of the state and the d_hat the tick used (-1: none)

        self.states = StampedRecords(('z', 'z_dot'), topics=STATE_TOPICS)
        self.refs = StampedRecords(('z', 'z_dot', 'z_ddot'), topics=REF_TOPICS)
        self.estimates = StampedRecords(('d_hat',), topics=(topics.DISTURBANCE_ESTIMATE,))
        self.nonfinite_states = 0
        self.status = None
        self._reminded_ns = 0
        self.ticks = 0

        stepping = Lockstep if self.lockstep else RealTime
        self.thrust_publisher = self.create_publisher(
            msg_type(topics.THRUST), topics.THRUST, stepping.PUBLISH_QOS)
        self._status_pub = self.create_publisher(String, CONTROLLER_STATUS, STATUS_QOS)
        inputs = [(topic, partial(self._on_input, records, field))
                  for records in (self.states, self.refs, self.estimates)
                  for field, topic in records.topics.items()]
        self.stepping = stepping(self, inputs)
        self.loop = self.stepping.loop

    def _on_input(self, records, field, t_ns, value, received_ns: int = 0) -> None:
        if self.timing is not None and records is self.states:
            self.timing.write(timing_log.STATE_IN, t_ns, received_ns or time.time_ns(),
                              0 if field == 'z' else 1)
        if records is self.states and not math.isfinite(value):
            self.nonfinite_states += 1
            self.get_logger().warning(
                f'non-finite {field} sample ignored ({self.nonfinite_states} since start)',
                throttle_duration_sec=1.0)
        records.put(t_ns, field, value)  # non-finite records are skipped when read

    def tick(self, t_ns: int, state, mode: modes.Mode) -> None:
        """Publish u of tick ``t_ns`` in ``mode`` with state (z, z_dot) (None: safe output)."""
        u, status = modes.thrust(mode, state, self.law)
        if self.timing is not None:
            # Before the publish: a SIGINT between the two then leaves a logged tick
            # unsent, never a received thrust that the log lacks.
            self.timing.write(timing_log.TICK, t_ns, *self.used)
        self.thrust_publisher.publish(encode(topics.THRUST, t_ns, u))
        self.ticks += 1
        if status == self.status and status.startswith('safe'):
            self._remind(status)
        self._set_status(status)

    @property
    def k(self) -> int:
        """Lockstep: the next tick."""
        return self.stepping.k

    def _remind(self, status: str) -> None:
        """Warn once a second while the safe output lasts (the first warning came on entry)."""
        now = self.get_clock().now().nanoseconds
        if now - self._reminded_ns >= NS:
            self._reminded_ns = now
            self.get_logger().warning(f'still {status}: commanding zero thrust')

    def _set_status(self, status: str) -> None:
        if status == self.status:
            return
        old, self.status = self.status, status
        self._reminded_ns = self.get_clock().now().nanoseconds
        self._status_pub.publish(String(data=status))
        log = self.get_logger()
        if status == OK:
            if old is not None:
                log.info(f'resolved ({old}): ok')
        else:
            log.warning(f'{status}' + (' (zero thrust)' if status.startswith('safe') else ''))

    def _on_params(self, changed) -> None:
        if any(name in LAW_PARAMS for name in changed):
            self.law = law.make_law(self.params.values)  # a new law starts afresh
            self.get_logger().info(f'law {self.law.name}: restarted (parameters changed)')

    def destroy_node(self):
        if self.timing is not None:
            self.timing.close()
        super().destroy_node()


def main(args=None):
    return run(ControllerNode, args, 'controller')


if __name__ == '__main__':
    raise SystemExit(main())
