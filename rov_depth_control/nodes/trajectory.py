"""
Trajectory node: the desired depth z_d = A (1 - cos(2 pi t / T)) and its derivatives.

==========  ===================================================================
subscribes  /rov/thrust in lockstep only (how far ahead it may publish)
computes    z_d, z_dot_d, z_ddot_d at t (core.trajectory.reference), the
            reference of the paper's "Numerical results" section
publishes   /rov/reference/depth, /rov/reference/velocity, /rov/reference/acceleration
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

Real time: published at ``control_rate`` with t = 0 at the first publication;
lockstep: ref(t_k) at t_k = k Tc, ahead of the loop (:mod:`.trajectory_stepping`).
"""

from __future__ import annotations

from rclpy.node import Node

from .lifecycle import run
from .messages import encode, msg_type
from .params import CPU_SLICE, LOCKSTEP, node_param, NodeParameters, STALL_WARNING
from .trajectory_stepping import Lockstep, RealTime
from .. import topics
from ..core import schedule
from ..core.trajectory import reference, TrajectoryParams

SCENARIO = ('trajectory', 'trajectory_amplitude', 'trajectory_period', 'setpoint_times',
            'setpoint_depths', 'reference_bandwidth', 'control_rate', 'duration')
READ_ONLY = ('control_rate', 'duration', 'lockstep', 'stall_warning', 'wait_for_subscribers',
             'cpu_slice')
WAIT_FOR_SUBSCRIBERS = node_param(
    'wait_for_subscribers', 'int',
    'start t = 0 (lockstep: publish ref(t_0)) only once each reference topic has this '
    'many matched subscriptions (0: start at once)', 0, 1000)
EXTRA = [(LOCKSTEP, False), (STALL_WARNING, 2.0), (CPU_SLICE, 1e-4), (WAIT_FOR_SUBSCRIBERS, 0)]
REF_TOPICS = (topics.REF_DEPTH, topics.REF_VELOCITY, topics.REF_ACCELERATION)
LOCKSTEP_AHEAD = Lockstep.AHEAD


class TrajectoryNode(Node):
    """Publishes the reference of the paper's "Numerical results" section."""

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        self.params = NodeParameters(self, SCENARIO, EXTRA, READ_ONLY, self._on_params)
        v = self.params.values
        self.traj = TrajectoryParams.from_values(v)
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        self.waiting_logged = False  # 'waiting for subscribers' was logged
        stepping = Lockstep if self.lockstep else RealTime
        self._pubs = {t: self.create_publisher(msg_type(t), t, stepping.PUBLISH_QOS)
                      for t in REF_TOPICS}
        self.stepping = stepping(self)
        self.loop = self.stepping.loop

    def publish(self, stamp_ns: int, t_s: float) -> None:
        """Publish the reference at time ``t_s`` [s], stamped ``stamp_ns``."""
        for topic, value in zip(REF_TOPICS, reference(t_s, self.traj)):
            self._pubs[topic].publish(encode(topic, stamp_ns, value))

    def subscribers_missing(self) -> bool:
        """Whether a reference topic has fewer than ``wait_for_subscribers`` (logged once)."""
        wanted = self.params['wait_for_subscribers']
        missing = [t for t, pub in self._pubs.items() if pub.get_subscription_count() < wanted]
        if missing and not self.waiting_logged:
            self.waiting_logged = True
            self.get_logger().info(f'waiting for {wanted} subscriber(s) on '
                                   f'{", ".join(missing)} before t = 0')
        return bool(missing)

    @property
    def next_k(self) -> int:
        """Lockstep: the next tick to publish the reference of."""
        return self.stepping.next_k

    @property
    def _t0_ns(self):
        # The stamp of t = 0 (None: not started), as the tests read it.
        return self.stepping.t0_ns

    def _on_params(self, changed) -> None:
        self.traj = TrajectoryParams.from_values(self.params.values)


def main(args=None):
    return run(TrajectoryNode, args, 'trajectory')


if __name__ == '__main__':
    raise SystemExit(main())
