"""
Controller node: the feedback-linearization law of Eq. 4 (or a baseline law) on topics.

==========  ===================================================================
subscribes  /rov/depth, /rov/velocity (the state; and /rov/acceleration for a law
            that closes a loop on it: ardusub),
            /rov/reference/{depth,velocity,acceleration} (the reference),
            /rov/disturbance_estimate (d_hat)
computes    u = m (z_ddot_d - 2 lam e_dot - lam^2 e) + d_hat (core.law; the
            ``law`` parameter, read at start, picks a baseline instead: pid,
            sliding_mode, ardusub), in the mode core.modes.decide gives for
            the inputs at hand
publishes   /rov/thrust stamped with the tick; /rov/controller/status
            (latched, on change)
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

The modes (core/modes.py): ``safe: ...`` (no usable state or no reference:
zero thrust, until fresh inputs return; then control resumes by itself),
``hold: reference stale`` (the last desired depth, zero desired velocity and
acceleration), ``fallback: ...`` (no usable d_hat: conventional FL), ``ok``.
Non-finite state samples are never used. Real time: a tick every control
period on the wall clock with the newest inputs, their ages judged by the
timeouts below; lockstep: tick k once the inputs core/schedule.py prescribes
are in (the latest plant sample at or before t_k, ref(t_k), d_hat of tick k-1).
The node wires its subscriptions, timer and publisher through its driver
(``__init__``); the driver's file holds the rest of the tick: the loop, the
messages taken and decoded into ``_on_input``, the call of ``_tick``, the
bytes sent (ros/real_time.py; ros/lockstep.py in lockstep).
"""

from __future__ import annotations

from functools import partial
import math
from typing import Union

from rclpy.node import Node
from std_msgs.msg import String

from .input_buffers import StampedRecords
from .. import graph, timing_log, topics
from ..core import law, modes, plugins, schedule
from ..core.schedule import NS
from ..ros.driver import Driver, Lacking, Ready
from ..ros.lifecycle import run
from ..ros.lockstep import Lockstep
from ..ros.node_parameters import NodeParameters
from ..ros.qos import STATUS_QOS
from ..ros.real_time import real_time
from ..ros.timing_log_param import timing_log as declare_timing_log

# The status of a tick whose law raised: zero thrust, as for a non-finite command.
SAFE_LAW_FAILED = 'safe: law failed'


def scenario_parameters():
    """
    Return (the names whose change restarts the law, every scenario name declared).

    Every law's, the installed plugins' included (core/plugins.py); ``law``
    itself is read-only.
    """
    restart = ('law',) + law.all_parameters()
    return restart, tuple(dict.fromkeys(restart + ('control_rate', 'plant_rate', 'duration')))


EXTRA = graph.NODES['controller'].parameters  # the node's own, with their ranges
OK = modes.OK


class ControllerNode(Node):
    """Eq. 4 at ``control_rate`` with a state watchdog and the conventional-FL fallback."""

    driver: Driver  # when the tick runs (real time, lockstep); lifecycle.run spins it
    failed = False  # lifecycle.run's exit code: the node's end is never a failure

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.restart_params, scenario = scenario_parameters()
        self.params = NodeParameters(self, scenario, EXTRA, self._on_params)
        v = self.params.values
        self.law = law.make_law(v)  # PluginError: exit 2
        self.law_failures = 0
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        self.timing = declare_timing_log(self)  # rov-depth bench only; None: off
        self.used = (-1, -1)  # stamps of the state and the d_hat the tick used (-1: none)

        # The state a tick uses: (z, z_dot), and z_ddot for a law that closes a loop on it.
        fields = ('z', 'z_dot', 'z_ddot') if self.law.needs_acceleration else ('z', 'z_dot')
        self.states = StampedRecords(fields, topics=topics.SAMPLE_TOPICS[:len(fields)])
        self.refs = StampedRecords(('z', 'z_dot', 'z_ddot'), topics=topics.REFERENCE_TOPICS)
        self.estimates = StampedRecords(('d_hat',), topics=(topics.DISTURBANCE_ESTIMATE,))
        self.nonfinite_states = 0
        self.status = None
        self._reminded_ns = 0

        # The tick: real time, _tick every control period on the wall clock (ros/real_time.py);
        # lockstep, _lockstep_step(k) once _lockstep_ready(k) has its inputs (ros/lockstep.py).
        if self.lockstep:
            self.driver = Lockstep(self, schedule.n_ticks(v['duration'], self.t_c),
                                   self._lockstep_ready, self._lockstep_step,
                                   v['stall_warning'], what='control tick')
        else:
            self.driver = real_time(self, v['cpu_slice'])
            self.driver.create_timer(self.t_c, self._tick)
        for records in (self.states, self.refs, self.estimates):
            for field, topic in records.topics.items():
                self.driver.create_subscription(topic, partial(self._on_input, records, field))
        self.thrust_pub = self.driver.create_publisher(topics.THRUST)
        self._status_pub = self.create_publisher(String, topics.CONTROLLER_STATUS, STATUS_QOS)
        if not self.lockstep:
            # The first command waits for its subscribers (a command sent before the
            # recorder matched would be missing from its bag); the plant applies zero meanwhile.
            self.driver.wait_for_subscribers([self.thrust_pub], v['wait_for_subscribers'],
                                             v['subscriber_wait_timeout'])

    def _on_input(self, records, field, t_ns: int, value: float, received_ns: int) -> None:
        if self.timing is not None and records is self.states:
            self.timing.write(timing_log.STATE_IN, t_ns, received_ns,
                              0 if field == 'z' else 1)
        if records is self.states and not math.isfinite(value):
            self.nonfinite_states += 1
            self.get_logger().warning(
                f'non-finite {field} sample ignored ({self.nonfinite_states} since start)',
                throttle_duration_sec=1.0)
        records.put(t_ns, field, value)  # non-finite records are skipped when read

    def _tick(self, _scheduled_ns: int) -> None:
        """Real time: u from the newest inputs, stamped when the tick runs; ages judged."""
        now = self.get_clock().now().nanoseconds
        p = self.params
        state = self.states.latest()  # finite samples only
        estimate = self.estimates.latest(finite_only=False)  # a non-finite one: fallback
        mode = modes.decide(now, state, self.refs.latest(), estimate, modes.Timeouts(
            p['state_timeout'], p['reference_timeout'], p['estimate_timeout']))
        if mode.reference is None:
            self.used = (-1, -1)
        else:
            self.used = (state[0], estimate[0] if mode.estimate_used else -1)
        self._command(now, state and state[1], mode)

    def _lockstep_ready(self, k: int) -> Union[Ready, Lacking]:
        """Tick k's inputs (the schedule's), or the topics still lacking."""
        t_k = k * self.t_c
        t_j = schedule.sample_for_tick(k, self.t_p, self.t_c) * self.t_p
        ref, state = self.refs.get(t_k), self.states.get(t_j)
        est = (0.0,) if k == 0 else self.estimates.get(t_k - self.t_c)  # initial weights: 0
        if ref is None or state is None or est is None:
            # In the order they usually come: refs (ahead), d_hat, then the sample.
            return Lacking(tuple(
                self.refs.lacking(t_k) + (self.estimates.lacking(t_k - self.t_c) if k else [])
                + self.states.lacking(t_j)))
        return Ready((t_k, (t_j, state), (t_k, ref), (t_k - self.t_c, est)))

    def _lockstep_step(self, _k: int, inputs) -> None:
        t_k, state, ref, est = inputs
        self._command(t_k, state[1], modes.decide(t_k, state, ref, est))
        self.states.prune(state[0])
        self.refs.prune(t_k)
        self.estimates.prune(est[0])

    def _command(self, t_ns: int, state, mode: modes.Mode) -> None:
        """Publish u of tick ``t_ns`` in ``mode`` with state (z, z_dot) (None: safe output)."""
        try:
            u, status = modes.thrust(mode, state, self.law)
        except Exception as exc:  # a plugin's (or a bug's): zero thrust, the law restarted
            u, status = 0.0, SAFE_LAW_FAILED
            self.law_failures += 1
            self.get_logger().error(f'law {self.params["law"]} raised {plugins.one_line(exc)} '
                                    f'({self.law_failures} so far)', throttle_duration_sec=1.0)
            self._restart_law()
        if self.timing is not None:
            # Before the publish: a SIGINT between the two then leaves a logged tick
            # unsent, never a received thrust that the log lacks.
            self.timing.write(timing_log.TICK, t_ns, *self.used)
        self.thrust_pub.publish(t_ns, u)
        if status == self.status and status.startswith('safe'):
            self._remind(status)
        self._set_status(status)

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
        if any(name in self.restart_params for name in changed) and self._restart_law():
            self.get_logger().info(f'law {self.law.name}: restarted (parameters changed)')

    def _restart_law(self) -> bool:
        """Build the law afresh; if its constructor refuses, keep the one in use."""
        try:
            self.law = law.make_law(self.params.values)
        except ValueError as exc:  # a plugin's constructor refused the values
            self.get_logger().error(f'{exc}: the law keeps its previous state')
            return False
        return True

    def destroy_node(self):
        if self.timing is not None:
            self.timing.close()
        super().destroy_node()


def main(args=None):
    return run(ControllerNode, args, 'controller')


if __name__ == '__main__':
    raise SystemExit(main())
