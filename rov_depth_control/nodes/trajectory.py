"""Trajectory node: the desired depth z_d = A (1 - cos(2 pi t / T)) and its derivatives.

Real-time: published at ``control_rate`` with t = 0 at the first publication,
which waits until every reference publisher has ``wait_for_subscribers``
matched subscriptions (volatile durability: a sample published before a
subscriber matched is lost to it).
Lockstep: ref(t_0) .. ref(t_W) at start (once the same subscriber count is
reached: the loop cannot start without it, so a volatile subscriber such as
the recorder misses no step), then up to ref(t_{k+W}) once the thrust of tick
k is in, with t_k = k Tc exactly (core/schedule.py). The reference depends on
nothing but t, so running W = ``LOCKSTEP_AHEAD`` ticks ahead keeps this node
off the loop's critical path (W is far inside the subscribers' history,
qos.LOCKSTEP_LATCHED_QOS).
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from .. import topics
from ..core import schedule
from ..core.schedule import NS
from ..core.trajectory import TrajectoryParams, reference
from . import common
from .qos import LOCKSTEP_LATCHED_QOS, PUBLISH_QOS

SCENARIO = ('trajectory_amplitude', 'trajectory_period', 'control_rate', 'duration')
READ_ONLY = ('control_rate', 'duration', 'lockstep', 'stall_warning', 'wait_for_subscribers',
             'cpu_slice')
WAIT_FOR_SUBSCRIBERS = common.node_param(
    'wait_for_subscribers', 'int',
    'start t = 0 (lockstep: publish ref(t_0)) only once each reference topic has this '
    'many matched subscriptions (0: start at once)', 0, 1000)
REF_TOPICS = (topics.REF_DEPTH, topics.REF_VELOCITY, topics.REF_ACCELERATION)
LOCKSTEP_AHEAD = schedule.LOCKSTEP_REFERENCE_AHEAD


class TrajectoryNode(Node):
    """Publishes the reference of the paper's "Numerical results" section."""

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        self.params = common.NodeParameters(
            self, SCENARIO, [(common.LOCKSTEP, False), (common.STALL_WARNING, 2.0),
                             (common.CPU_SLICE, 1e-4),
                             (WAIT_FOR_SUBSCRIBERS, 0)],
            READ_ONLY, self._on_params)
        v = self.params.values
        self.traj = TrajectoryParams.from_values(v)
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        qos = LOCKSTEP_LATCHED_QOS if self.lockstep else PUBLISH_QOS
        self._pubs = {t: self.create_publisher(common.msg_type(t), t, qos) for t in REF_TOPICS}
        self._t0_ns = None
        self._waiting_logged = False
        if self.lockstep:
            self.n_ticks = int(round(v['duration'] * NS)) // self.t_c
            self.next_k = 0
            self._thrust_k = -1  # the newest tick whose thrust is in
            self.loop = common.InputLoop(self, LOCKSTEP_LATCHED_QOS,
                                                         self._publish_ahead)
            self.loop.add(topics.THRUST, self._on_thrust)
            self._start_timer = None
            if self._subscribers_missing():  # poll the matching (steady: no /clock yet)
                self._start_timer = self.create_timer(
                    0.01, self._on_start_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
            else:
                self._publish_ahead()
            common.StallMonitor(self, v['stall_warning'], self._waiting_for)
        else:
            self.loop = common.PeriodicLoop(self, self.t_c, self._on_timer,
                                            v['cpu_slice'])

    def _publish(self, stamp_ns: int, t_s: float) -> None:
        for topic, value in zip(REF_TOPICS, reference(t_s, self.traj)):
            self._pubs[topic].publish(common.encode(topic, stamp_ns, value))

    def _subscribers_missing(self) -> bool:
        wanted = self.params['wait_for_subscribers']
        missing = [t for t, pub in self._pubs.items() if pub.get_subscription_count() < wanted]
        if missing and not self._waiting_logged:
            self._waiting_logged = True
            self.get_logger().info(f'waiting for {wanted} subscriber(s) on '
                                   f'{", ".join(missing)} before t = 0')
        return bool(missing)

    def _on_start_timer(self) -> None:
        """Lockstep: ref(t_0) once every reference topic has its subscribers."""
        if self._subscribers_missing():
            return
        self.destroy_timer(self._start_timer)
        self._start_timer = None
        self.get_logger().info('subscribers matched: publishing ref(t_0)')
        self._publish_ahead()

    def _on_timer(self, _scheduled_ns: int = 0) -> None:
        now = self.get_clock().now().nanoseconds  # the sample's stamp: when it ran
        if self._t0_ns is None:
            if self._subscribers_missing():
                return
            self._t0_ns = now
            if self._waiting_logged:
                self.get_logger().info('subscribers matched: t = 0')
        self._publish(now, (now - self._t0_ns) / NS)

    def _publish_ahead(self) -> None:
        if self._start_timer is not None:
            return  # not started: the subscribers are not all there yet
        last = min(self._thrust_k + 1 + LOCKSTEP_AHEAD, self.n_ticks - 1)
        while self.next_k <= last:
            t_k = self.next_k * self.t_c
            self._publish(t_k, t_k / NS)  # the same float t as core.simulation
            self.next_k += 1

    def _on_thrust(self, t_ns: int, _u: float) -> None:
        k, rem = divmod(t_ns, self.t_c)
        if rem:
            self.get_logger().warning(f'lockstep: ignored thrust stamped {t_ns} ns '
                                      '(not a control tick)', throttle_duration_sec=1.0)
            return
        self._thrust_k = max(self._thrust_k, k)

    def _waiting_for(self):
        if self.next_k >= self.n_ticks:
            return None
        if self._start_timer is not None:
            return 'the subscribers of the reference topics (wait_for_subscribers)'
        return f'the thrust of tick {self.next_k - 1 - LOCKSTEP_AHEAD}'

    def _on_params(self, changed) -> None:
        self.traj = TrajectoryParams.from_values(self.params.values)


def main(args=None):
    return common.run(TrajectoryNode, args, 'trajectory')


if __name__ == '__main__':
    raise SystemExit(main())
