"""
Trajectory node: the desired depth z_d = A (1 - cos(2 pi t / T)) and its derivatives.

==========  ===================================================================
subscribes  /rov/thrust in lockstep only (how far ahead it may publish)
computes    z_d, z_dot_d, z_ddot_d at t (core.trajectory.reference), the
            reference of the paper's "Numerical results" section
publishes   /rov/reference/depth, /rov/reference/velocity, /rov/reference/acceleration;
            /rov/reference/start (latched) at t = 0, stamped with it
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

Real time: published at ``control_rate``, stamped when published, t = 0 at the
first publication, which is the experiment's start (the simulated plant starts
its world on it). Lockstep: ref(t_k) at t_k = k Tc exactly, up to
``LOCKSTEP_REFERENCE_AHEAD`` ticks ahead of the newest thrust: the reference
depends on nothing but t, so running ahead keeps this node off the loop's
critical path. Both start only once every reference topic has
``wait_for_subscribers`` matched subscriptions (volatile durability: a sample
published before a subscriber matched is lost to it).
"""

from __future__ import annotations

from typing import Union

from rclpy.node import Node

from .. import graph, topics
from ..core import schedule
from ..core.schedule import LOCKSTEP_REFERENCE_AHEAD, NS
from ..core.trajectory import reference, TrajectoryParams
from ..ros.driver import Driver, Lacking, Ready
from ..ros.lifecycle import run
from ..ros.lockstep import Lockstep
from ..ros.node_parameters import NodeParameters
from ..ros.qos import STATUS_QOS
from ..ros.real_time import RealTime

SCENARIO = ('trajectory', 'trajectory_amplitude', 'trajectory_period', 'setpoint_times',
            'setpoint_depths', 'reference_bandwidth', 'control_rate', 'duration')
EXTRA = graph.NODES['trajectory'].parameters  # the node's own, with their ranges


class TrajectoryNode(Node):
    """Publishes the reference of the paper's "Numerical results" section."""

    driver: Driver  # when the tick runs (real time, lockstep); lifecycle.run spins it
    failed = False  # lifecycle.run's exit code: the node's end is never a failure

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        self.params = NodeParameters(self, SCENARIO, EXTRA, self._on_params)
        v = self.params.values
        self.traj = TrajectoryParams.from_values(v)
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        self.t0_ns = None  # real time: the stamp of t = 0 (None: not started)
        self._thrust_k = -1  # lockstep: the newest tick whose thrust is in
        if self.lockstep:
            self.driver = Lockstep(self, schedule.n_ticks(v['duration'], self.t_c),
                                   self._lockstep_ready, self._lockstep_step,
                                   v['stall_warning'], what='reference')
            self.driver.create_subscription(topics.THRUST, self._on_thrust)
        else:
            self.driver = RealTime(self, v['cpu_slice'])
            self.driver.create_timer(self.t_c, self._tick)
        self._pubs = {t: self.driver.create_publisher(t) for t in topics.REFERENCE_TOPICS}
        self._start_pub = self.driver.create_publisher(topics.REFERENCE_START, STATUS_QOS)
        if self.lockstep:  # the loop cannot run without its subscribers: no timeout
            self.driver.wait_for_subscribers(list(self._pubs.values()), v['wait_for_subscribers'])
        else:
            self.driver.wait_for_subscribers(
                [*self._pubs.values(), self._start_pub],
                [v['wait_for_subscribers']] * len(self._pubs) + [v['wait_for_start_subscribers']],
                v['subscriber_wait_timeout'])

    def _tick(self, _scheduled_ns: int) -> None:
        """Real time: the reference now, stamped now; the first one is t = 0."""
        now = self.get_clock().now().nanoseconds
        if self.t0_ns is None:
            self._start(now)
        self._publish(now, (now - self.t0_ns) / NS)

    def _start(self, t0_ns: int) -> None:
        """Publish the experiment's start, t = 0 at ``t0_ns`` (latched: late joiners get it)."""
        self.t0_ns = t0_ns
        z_d0 = reference(0.0, self.traj)[0]
        self._start_pub.publish(t0_ns, z_d0)
        self.get_logger().info(f't = 0 at stamp {topics.stamp_text(t0_ns)} s')

    def _on_thrust(self, t_ns: int, _u: float, _received_ns: int) -> None:
        k, rem = divmod(t_ns, self.t_c)
        if rem:
            self.get_logger().warning(f'lockstep: ignored thrust stamped {t_ns} ns '
                                      '(not a control tick)', throttle_duration_sec=1.0)
            return
        self._thrust_k = max(self._thrust_k, k)

    def _lockstep_ready(self, k: int) -> Union[Ready, Lacking]:
        # ref(t_0) .. ref(t_W) at start, then up to ref(t_{k'+1+W}) once the thrust of k' is in.
        ahead = k <= self._thrust_k + 1 + LOCKSTEP_REFERENCE_AHEAD
        return Ready() if ahead else Lacking((topics.THRUST,))

    def _lockstep_step(self, k: int, _inputs) -> None:
        if k == 0:
            self._start(0)
        t_k = k * self.t_c
        self._publish(t_k, t_k / NS)  # the same float t as core.simulation

    def _publish(self, stamp_ns: int, t_s: float) -> None:
        """Publish the reference at time ``t_s`` [s], stamped ``stamp_ns``."""
        for topic, value in zip(topics.REFERENCE_TOPICS, reference(t_s, self.traj)):
            self._pubs[topic].publish(stamp_ns, value)

    def _on_params(self, changed) -> None:
        self.traj = TrajectoryParams.from_values(self.params.values)


def main(args=None):
    return run(TrajectoryNode, args, 'trajectory')


if __name__ == '__main__':
    raise SystemExit(main())
