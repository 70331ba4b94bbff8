"""Plant node: the ROV heave dynamics of Eq. 2 (core Plant, RK4) on topics.

Each step integrates one plant period with the latest thrust command and
publishes depth, velocity, measured acceleration and the true disturbance d,
all stamped with the sample's time. Saturation lives in the core plant; this
node makes it visible (/rov/thrust_applied, a counter, a throttled warning).

Both modes follow core/schedule.py: sample j is at t_j = t_0 + j Tp and the
step j -> j+1 applies the command of the latest control tick stamped at or
before t_j. Real-time: a fixed-rate loop on the wall clock (common.PeriodicLoop,
t_0 its first tick's scheduled time); a late tick integrates the steps that
fell due (stamps stay on the t_0 + j Tp grid, so simulated time keeps up with
the clock) and applies, for each, the latest command received with a stamp at
or before t_j (the commands are taken from the subscription's queue at each
tick, not dispatched one by one). Lockstep: the step waits for exactly that
command (common.InputLoop).

Non-finite thrust (NaN/inf) is never integrated: the last valid command stays
in effect, as if the bad message had been lost (zero-order hold). Holding,
rather than dropping to zero, keeps one corrupted message from kicking the
vehicle; a command that stays bad is handled by ``thrust_timeout`` (real-time:
zero thrust once the command in effect is older than that, by its stamp).
"""

from __future__ import annotations

import math
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from .. import topics
from ..core import schedule
from ..core.plant import Plant, PlantParams
from ..core.schedule import NS
from . import common
from .qos import CLOCK_QOS, CONTROL_QOS, LOCKSTEP_LATCHED_QOS, PUBLISH_QOS

SCENARIO = ('mass', 'drag_coefficient', 'external_force', 'noise_std', 'plant_rate',
            'initial_depth', 'initial_velocity', 'thrust_limit', 'seed', 'control_rate',
            'duration')
# Physical constants may change while running (e.g. a step in external_force);
# rates, initial state, seed and noise fix the schedule and the noise sequence.
READ_ONLY = ('noise_std', 'plant_rate', 'initial_depth', 'initial_velocity', 'seed',
             'control_rate', 'duration', 'lockstep', 'stall_warning', 'wait_for_subscribers',
             'subscriber_wait_timeout', 'clock_period', 'cpu_slice')
THRUST_TIMEOUT = common.node_param(
    'thrust_timeout', 'float',
    'real-time: zero thrust once the command in effect is older than this (by its stamp) [s]',
    0.0, 3600.0, True)
WAIT_FOR_SUBSCRIBERS = common.node_param(
    'wait_for_subscribers', 'int',
    'real-time: publish the first sample only once every sample topic has this many '
    'matched subscriptions, e.g. 1 for a recorder started first (0: at once)', 0, 1000)
CLOCK_PERIOD = common.node_param(
    'clock_period', 'float',
    'lockstep: publish /clock every this much simulated time, and at the last sample '
    '(every subscriber of /clock - each node under use_sim_time - takes each one) [s]',
    0.0, 3600.0, True)
SAMPLE_TOPICS = (topics.DEPTH, topics.VELOCITY, topics.ACCELERATION, topics.DISTURBANCE)


class PlantNode(Node):
    """Eq. 2 integrated at ``plant_rate`` (real-time loop) or one step per command (lockstep)."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.params = common.NodeParameters(
            self, SCENARIO,
            [(common.LOCKSTEP, False), (THRUST_TIMEOUT, 0.5), (common.STALL_WARNING, 2.0),
             (common.CPU_SLICE, 1e-4),
             (WAIT_FOR_SUBSCRIBERS, 0), (common.SUBSCRIBER_WAIT_TIMEOUT, 5.0),
             (CLOCK_PERIOD, 0.02)],
            READ_ONLY, self._on_params)
        v = self.params.values
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        # dt from the integer period, exactly as core.simulation does.
        self.plant = Plant(PlantParams.from_values(v), v['initial_depth'],
                           v['initial_velocity'], self.t_p / NS, v['seed'])
        self.lockstep = v['lockstep']
        self._timing = common.timing_log(self)  # rov-depth bench only; None: off

        pub_qos = LOCKSTEP_LATCHED_QOS if self.lockstep else PUBLISH_QOS
        self._pubs = {t: self.create_publisher(common.msg_type(t), t, pub_qos)
                      for t in SAMPLE_TOPICS + (common.THRUST_APPLIED,)}
        if self.lockstep:  # each command is a step: the node's own wait loop
            self.loop = common.InputLoop(self, LOCKSTEP_LATCHED_QOS,
                                                         self._advance)
            self.loop.add(topics.THRUST, self._on_thrust)
        else:  # only the tick reads the commands: taken there, never dispatched
            self._inputs = common.DrainedInputs(self, CONTROL_QOS)
            self._inputs.add(topics.THRUST, self._on_thrust)

        self.u_cmd = 0.0            # command in effect (the last valid one)
        self._timed_out = False
        self.nonfinite_thrusts = 0  # non-finite commands ignored since start
        self._burst = 0             # ... in the current episode
        self._burst_logged_ns = 0   # node clock of its last warning
        self._burst_last_ns = 0     # ... and of its last non-finite command
        self.late_ticks = 0         # real-time: ticks that had steps to catch up
        self.j = 0                  # index of the latest published sample

        if self.lockstep:
            self._clock_pub = self.create_publisher(Clock, common.CLOCK, CLOCK_QOS)
            self._clock_period_ns = int(round(v['clock_period'] * NS))
            self._clock_due_ns = 0
            n_ticks = int(round(v['duration'] * NS)) // self.t_c
            self.n_samples = schedule.sample_for_tick(n_ticks - 1, self.t_p, self.t_c) + 1
            self._thrusts = {}  # tick index -> commanded thrust
            self.done = False
            self._publish_sample(0)
            common.StallMonitor(self, v['stall_warning'], self._waiting_for)
            self.get_logger().info(
                f'lockstep: {self.n_samples} samples at {v["plant_rate"]:g} Hz, '
                f'waiting for thrust')
        else:
            self._commands = common.StampedRecords(('u',))  # valid commands by stamp
            self._t0_ns = None
            self._created_ns = self.get_clock().now().nanoseconds
            # More than this behind (a suspended process): skip the lost time, do not
            # integrate a burst of steps with stale commands.
            self._max_catch_up = max(1, int(0.1 * NS) // self.t_p)
            self.loop = common.PeriodicLoop(self, self.t_p, self._on_timer,
                                            v['cpu_slice'])

    # ------------------------------------------------------------- commands

    def _on_thrust(self, t_ns: int, u: float, received_ns: int = 0) -> None:
        if self._timing is not None:
            self._timing.write(common.TimingLog.THRUST_IN, t_ns, received_ns or time.time_ns())
        if self.lockstep:
            k, rem = divmod(t_ns, self.t_c)
            if rem or k in self._thrusts:
                self.get_logger().warning(
                    f'lockstep: ignored thrust stamped {t_ns} ns (not a new control tick)',
                    throttle_duration_sec=1.0)
                return
            self._thrusts[k] = u  # stepped by _advance, once the queue is taken
        elif self._accept(u):
            self._commands.put(t_ns, 'u', u)

    # An episode of non-finite commands ends after this long without one (node clock):
    # a faulty publisher interleaved with the controller is one episode, not one per
    # message. While it lasts, a reminder at most this often.
    BURST_DEBOUNCE_NS = NS
    BURST_REMINDER_S = 10.0

    def _accept(self, u: float) -> bool:
        """Make ``u`` the command in effect if finite; otherwise count it and hold.

        Logs one warning when an episode of non-finite commands starts, a
        throttled reminder while it lasts, and one summary with its count at
        the first valid command ``BURST_DEBOUNCE_NS`` after its last one.

        Parameters
        ----------
        u : float
            The commanded thrust [N].

        Returns
        -------
        bool
            Whether ``u`` is now the command in effect.
        """
        log = self.get_logger()
        now = self.get_clock().now().nanoseconds
        if not math.isfinite(u):
            self.nonfinite_thrusts += 1
            self._burst += 1
            self._burst_last_ns = now
            if self._burst == 1:
                log.warning(f'non-finite thrust command ({u}) ignored: holding the last '
                            f'valid command {self.u_cmd:.3f} N')
                self._burst_logged_ns = now
            elif now - self._burst_logged_ns >= self.BURST_REMINDER_S * NS:
                # Throttled as well: the node clock may run ahead of the wall (lockstep).
                log.warning(f'non-finite thrust commands continue: {self._burst} ignored '
                            'in this episode', throttle_duration_sec=self.BURST_REMINDER_S)
                self._burst_logged_ns = now
            return False
        if self._burst and now - self._burst_last_ns >= self.BURST_DEBOUNCE_NS:
            log.warning(f'non-finite thrust burst over: {self._burst} commands ignored '
                        f'({self.nonfinite_thrusts} since start), none for '
                        f'{self.BURST_DEBOUNCE_NS / NS:g} s; command now {u:.3f} N')
            self._burst = 0
        self.u_cmd = u
        return True

    def _command_at(self, t_ns: int) -> float:
        """Real-time: the latest valid command stamped at or before ``t_ns``, zero if too old."""
        latest = self._commands.latest(at_or_before=t_ns)
        if latest is None:
            return 0.0  # no command yet: the plant starts unactuated
        age = (t_ns - latest[0]) / NS
        if age > self.params['thrust_timeout']:
            if not self._timed_out:
                self._timed_out = True
                self.get_logger().warning(
                    f'no valid thrust command for {age:.3f} s (thrust_timeout '
                    f'{self.params["thrust_timeout"]:g} s): applying zero thrust')
            return 0.0
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info('valid thrust commands again: timeout resolved')
        return latest[1][0]

    # ---------------------------------------------------------------- steps

    def _step(self, t_ns: int, u: float) -> None:
        """Integrate the step starting at ``t_ns`` with command ``u``; publish what was applied."""
        applied = self.plant.step(u)
        if applied != u:
            self.get_logger().warning(
                f'thrust {u:.1f} N beyond thrust_limit {self.plant.params.thrust_limit:g} N: '
                f'saturated ({self.plant.saturated_steps} steps so far)',
                throttle_duration_sec=1.0)
        self._pubs[common.THRUST_APPLIED].publish(
            common.encode(common.THRUST_APPLIED, t_ns, applied))

    def _publish_sample(self, t_ns: int) -> None:
        p = self.plant
        for topic, value in zip(SAMPLE_TOPICS, (p.z, p.z_dot, p.z_ddot, p.disturbance)):
            self._pubs[topic].publish(common.encode(topic, t_ns, value))
        if self.lockstep and (t_ns >= self._clock_due_ns or self.j + 1 == self.n_samples):
            self._clock_pub.publish(common.encode_clock(t_ns))
            self._clock_due_ns = t_ns + self._clock_period_ns

    def _on_timer(self, scheduled_ns: int) -> None:
        now = self.get_clock().now().nanoseconds
        self._inputs.drain()  # the commands received since the last step
        if self._t0_ns is None:
            # A sample sent before its recorder matched would be lost to it.
            if common.waiting_for_subscribers(
                    self, [self._pubs[t] for t in SAMPLE_TOPICS],
                    self.params['wait_for_subscribers'],
                    self.params['subscriber_wait_timeout'], self._created_ns, now):
                return
            # Sample 0 at this tick's scheduled time, not its actual (late) one: the
            # grid t_0 + j Tp is then the loop's, and each sample is published by the
            # tick scheduled at its stamp, not one period after it.
            self._t0_ns = scheduled_ns
            self._publish_sample(self._t0_ns)
            if self._timing is not None:
                self._timing.write(common.TimingLog.TIMER, now, 1, self._t0_ns)
            return
        due = (scheduled_ns - self._t0_ns) // self.t_p  # latest sample whose time has come
        if due - self.j > self._max_catch_up:
            self.get_logger().warning(
                f'plant {(due - self.j) * self.t_p / NS:.3f} s behind the clock: '
                'skipping the lost time', throttle_duration_sec=1.0)
            self.loop.record.skip(self._t0_ns + self.j * self.t_p, (due - self.j - 1) * self.t_p)
            self._t0_ns += (due - self.j - 1) * self.t_p
            due = self.j + 1
        if due - self.j > 1:
            self.late_ticks += 1
        steps = due - self.j
        while self.j < due:
            t_j = self._t0_ns + self.j * self.t_p
            self._step(t_j, self._command_at(t_j))
            self.j += 1
            self._publish_sample(t_j + self.t_p)
        if self._timing is not None:  # callback time, samples published, newest stamp
            self._timing.write(common.TimingLog.TIMER, now, steps,
                               self._t0_ns + self.j * self.t_p)

    def _advance(self) -> None:
        """Lockstep: step j -> j+1 as long as the thrust of tick_for_step(j) is known."""
        while self.j + 1 < self.n_samples:
            k = schedule.tick_for_step(self.j, self.t_p, self.t_c)
            u = self._thrusts.get(k)
            if u is None:
                return
            self._accept(u)
            self._step(self.j * self.t_p, self.u_cmd)
            self.j += 1
            self._publish_sample(self.j * self.t_p)
            for old in [i for i in self._thrusts if i < k]:
                del self._thrusts[old]
        if not self.done:
            self.done = True
            self.get_logger().info(f'lockstep: done, last sample {self.j} '
                                   f'(t = {self.j * self.t_p / NS:g} s)')

    def _waiting_for(self):
        if self.done:
            return None
        return (f'the thrust of tick {schedule.tick_for_step(self.j, self.t_p, self.t_c)} '
                f'(sample {self.j})')

    def _on_params(self, changed) -> None:
        self.plant.params = PlantParams.from_values(self.params.values)

    def destroy_node(self):
        if self._timing is not None:
            self._timing.close()
        super().destroy_node()


def main(args=None):
    return common.run(PlantNode, args, 'plant')


if __name__ == '__main__':
    raise SystemExit(main())
