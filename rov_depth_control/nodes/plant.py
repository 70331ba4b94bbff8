"""
Plant node: the ROV heave dynamics of Eq. 2 (core Plant, RK4) on topics.

==========  ===================================================================
subscribes  /rov/thrust: the command u, stamped with its control tick;
            /rov/reference/start (real time, latched): its stamp is the
            world's t = 0
computes    one plant period of Eq. 2 per step (core.plant.Plant.step, with
            the thrust saturated at ``thrust_limit`` and the thrusters' lag),
            and what the vehicle's sensors report (core.sensors)
publishes   /rov/depth, /rov/velocity, /rov/acceleration (as reported) and
            /rov/disturbance (the true d), stamped with the sample's time;
            /rov/thrust_applied (after saturation), stamped with the step's
            start; /rov/plant/status (latched); /clock in lockstep
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

The world (F_ext(t), the noise streams, the sensors) starts with the
experiment: in real time the plant holds the vehicle at its initial state,
as on a launch crane, and publishes that state exactly (status ``holding``)
until the trajectory's /rov/reference/start; sample 0 of the world is then
stamped with the reference's t = 0 (status ``running: ...``, naming the instant and
how long the world was held), so a real-time run meets the world at the
phase the in-process run does. Lockstep starts at t = 0 at once.
Non-finite thrust is never integrated: the last valid command stays in
effect, as if the bad message had been lost; a command that stays bad is
handled by ``thrust_timeout`` (real time).
"""

from __future__ import annotations

import math
from typing import Union

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from .input_buffers import StampedRecords
from .. import graph, timing_log, topics
from ..cdr import encode_clock
from ..core import schedule, variations
from ..core.plant import Plant, PlantParams
from ..core.schedule import NS
from ..core.sensors import DepthSensor
from ..ros.driver import Driver, Lacking, Ready
from ..ros.lifecycle import run
from ..ros.lockstep import Lockstep
from ..ros.node_parameters import NodeParameters
from ..ros.qos import CLOCK_QOS, STATUS_QOS
from ..ros.real_time import real_time
from ..ros.timing_log_param import timing_log as declare_timing_log

SCENARIO = ('mass', 'drag_coefficient', 'plant_mass_scale', 'plant_drag_scale',
            'external_force', 'payload_force', 'payload_pickup_time', 'payload_drop_time',
            'wave_force_amplitude', 'wave_period', 'thruster_time_constant', 'noise_std',
            'plant_rate', 'initial_depth', 'initial_velocity', 'thrust_limit', 'seed',
            'depth_sensor_rate', 'depth_sensor_noise', 'depth_filter_theta', 'control_rate',
            'duration', 'thruster_deadband', 'thruster_rate_limit', 'accelerometer_noise',
            'accelerometer_bias', 'measurement_delay', 'depth_sensor_resolution',
            'depth_sensor_delay', 'depth_sensor_conversions', 'command_delay',
            'thruster_curve', 'thruster_reverse_ratio') + tuple(
                variations.spread_name(n) for n in variations.VARIED)
EXTRA = graph.NODES['plant'].parameters  # the node's own, with their ranges
SAMPLE_TOPICS = topics.SAMPLE_TOPICS + (topics.DISTURBANCE,)
MAX_CATCH_UP = 0.1  # [s] real time further behind (a suspended process): skip the lost time


class PlantNode(Node):
    """Eq. 2 integrated at ``plant_rate`` (real-time loop) or one step per command (lockstep)."""

    driver: Driver  # when the tick runs (real time, lockstep); lifecycle.run spins it
    failed = False  # lifecycle.run's exit code: the node's end is never a failure

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.params = NodeParameters(self, SCENARIO, EXTRA, self._on_params)
        v = self.params.values
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        # dt from the integer period, exactly as core.simulation does.
        self.plant = Plant(self._vehicle(), v['initial_depth'],
                           v['initial_velocity'], self.t_p / NS, v['seed'])
        # What the vehicle reports of its state (the seed's own bias and latencies).
        self.sensor = DepthSensor(variations.vehicle(v, v['seed']), v['seed'])
        self.timing = declare_timing_log(self)  # rov-depth bench only; None: off
        self.thrust = ThrustHold(self)  # the command in effect
        self.commands = StampedRecords(('u',))  # real time: valid commands by stamp
        self.j = 0            # index of the latest sample of the world
        self.t0_ns = None     # the world's t = 0 (None: not started, holding)
        self.hold_since_ns = None  # stamps of the first and the last held sample
        self.held_ns = None
        self._sample0_due = False  # real time: sample 0 of the world not published yet
        self._timed_out = False

        if v['lockstep']:
            n_ticks = schedule.n_ticks(v['duration'], self.t_c)
            self._n_steps = schedule.sample_for_tick(n_ticks - 1, self.t_p, self.t_c)
            self._thrusts = {}  # lockstep: tick index -> commanded thrust
            self.driver = Lockstep(self, self._n_steps, self._lockstep_ready,
                                   self._lockstep_step, v['stall_warning'], what='plant step')
            self.driver.create_subscription(topics.THRUST, self._on_lockstep_thrust)
        else:
            self._max_catch_up = max(1, int(MAX_CATCH_UP * NS) // self.t_p)
            self.driver = real_time(self, v['cpu_slice'])
            self.driver.create_timer(self.t_p, self._tick)
            self.driver.create_subscription(topics.THRUST, self._on_thrust)
            if v['hold_until_reference']:  # latched: a plant that joins late learns t = 0 too
                self.driver.create_subscription(topics.REFERENCE_START, self._on_reference_start,
                                                STATUS_QOS)
        self._pubs = {t: self.driver.create_publisher(t)
                      for t in SAMPLE_TOPICS + (topics.THRUST_APPLIED,)}
        self._status_pub = self.create_publisher(String, topics.PLANT_STATUS, STATUS_QOS)
        if v['lockstep']:
            self._clock_pub = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
            self._clock_due_ns = 0
            self._start_world(0, 'lockstep')
            self._lockstep_sample(0)
            self.get_logger().info(
                f'lockstep: {self._n_steps + 1} samples at {v["plant_rate"]:g} Hz')
        else:
            self.driver.wait_for_subscribers(list(self._pubs.values()), v['wait_for_subscribers'],
                                             v['subscriber_wait_timeout'])
            if v['hold_until_reference']:
                self._status(topics.PLANT_STATUS_HOLDING)

    # -- real time: a tick every plant period on the wall clock ------------------------

    def _tick(self, scheduled_ns: int) -> None:
        """Hold, or integrate every step due by ``scheduled_ns`` (a late tick catches up)."""
        # Callback time for rov-depth bench's log only (no clock read per tick otherwise).
        now = self.get_clock().now().nanoseconds if self.timing is not None else 0
        published = 0
        if self.t0_ns is None:
            if self.params['hold_until_reference']:  # the initial state, on the node's grid
                self._publish(scheduled_ns, self._true_sample())
                self.hold_since_ns = self.hold_since_ns or scheduled_ns
                self.held_ns = scheduled_ns
                if self.timing is not None:
                    self.timing.write(timing_log.TIMER, now, 1, scheduled_ns)
                return
            self._start_world(scheduled_ns, 'node start')
        if self._sample0_due:
            self._sample0_due = False
            published += self._publish(self.t0_ns, self._reading())
        due = self._due(scheduled_ns)
        while self.j < due:
            t_j = self.t0_ns + self.j * self.t_p
            self._step(t_j, self._command_at(t_j))
            self.j += 1
            published += self._publish(t_j + self.t_p, self._reading())
        if self.timing is not None:  # callback time, samples published, newest stamp
            self.timing.write(timing_log.TIMER, now, published, self.t0_ns + self.j * self.t_p)

    def _on_reference_start(self, t_ns: int, _z_d: float, received_ns: int) -> None:
        if self.t0_ns is None:
            late = max(0, received_ns - t_ns) / 1e6
            self._start_world(t_ns, f'reference start, received {late:.1f} ms after it')

    def _on_thrust(self, t_ns: int, u: float, received_ns: int) -> None:
        if self.timing is not None:
            self.timing.write(timing_log.THRUST_IN, t_ns, received_ns)
        if self.thrust.accept(u):
            self.commands.put(t_ns, 'u', u)

    def _command_at(self, t_ns: int) -> float:
        """Return the latest valid command stamped at or before ``t_ns``; zero if too old."""
        latest = self.commands.latest(at_or_before=t_ns)
        if latest is None:
            return 0.0  # no command yet: the world starts unactuated
        timeout = self.params['thrust_timeout']
        age = (t_ns - latest[0]) / NS
        if age > timeout:
            if not self._timed_out:
                self._timed_out = True
                self.get_logger().warning(f'no valid thrust command for {age:.3f} s '
                                          f'(thrust_timeout {timeout:g} s): applying zero thrust')
            return 0.0
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info('valid thrust commands again: timeout resolved')
        return latest[1][0]

    def _due(self, scheduled_ns: int) -> int:
        """Return the latest sample whose time has come, skipping time lost beyond catching up."""
        due = (scheduled_ns - self.t0_ns) // self.t_p
        if due - self.j > self._max_catch_up:
            lost = (due - self.j - 1) * self.t_p
            self.get_logger().warning(f'plant {(due - self.j) * self.t_p / NS:.3f} s behind '
                                      'the clock: skipping the lost time',
                                      throttle_duration_sec=1.0)
            self.driver.skip(self.t0_ns + self.j * self.t_p, lost)
            self.t0_ns += lost
            due = self.j + 1
        return due

    # -- lockstep: step j -> j+1 once the thrust of tick_for_step(j) is in -------------

    def _on_lockstep_thrust(self, t_ns: int, u: float, _received_ns: int) -> None:
        k, rem = divmod(t_ns, self.t_c)
        if rem or k in self._thrusts:
            self.get_logger().warning(f'lockstep: ignored thrust stamped {t_ns} ns (not a new '
                                      'control tick)', throttle_duration_sec=1.0)
            return
        self._thrusts[k] = u

    def _lockstep_ready(self, j: int) -> Union[Ready, Lacking]:
        k = schedule.tick_for_step(j, self.t_p, self.t_c)
        return Ready(self._thrusts[k]) if k in self._thrusts else Lacking((topics.THRUST,))

    def _lockstep_step(self, j: int, u: float) -> None:
        self.thrust.accept(u)
        self._step(j * self.t_p, self.thrust.u)
        self.j = j + 1
        self._lockstep_sample(self.j * self.t_p)
        k = schedule.tick_for_step(j, self.t_p, self.t_c)
        for old in [i for i in self._thrusts if i < k]:
            del self._thrusts[old]

    def _lockstep_sample(self, t_ns: int) -> None:
        """Sample j, and /clock every clock_period of simulated time and at the last one."""
        self._publish(t_ns, self._reading())
        if t_ns >= self._clock_due_ns or self.j == self._n_steps:
            self._clock_pub.publish(encode_clock(t_ns))
            self._clock_due_ns = t_ns + int(round(self.params['clock_period'] * NS))

    # -- the world ---------------------------------------------------------------------

    def _start_world(self, t0_ns: int, why: str) -> None:
        """Start the world's clock: sample 0 is stamped ``t0_ns``, the world's t = 0."""
        self.t0_ns = t0_ns
        if not self.params['lockstep']:
            self._sample0_due = True  # published by the next tick, which catches up from t0
            self.driver.align(t0_ns)  # each sample published by the tick scheduled at its stamp
        if self.hold_since_ns is not None:
            self.commands.prune(t0_ns)  # a command sent while held is not the experiment's
        held = 0.0 if self.hold_since_ns is None else max(0, t0_ns - self.hold_since_ns) / NS
        self._status(topics.plant_running_status(t0_ns, why, held))

    def _step(self, t_ns: int, u: float) -> None:
        """Integrate the step starting at ``t_ns`` with command ``u``; publish what was applied."""
        saturated = self.plant.saturated_steps
        applied = self.plant.step(u)
        if self.plant.saturated_steps != saturated:  # beyond the limit (not the lag, dead zone)
            self.get_logger().warning(
                f'thrust {u:.1f} N beyond thrust_limit {self.plant.params.thrust_limit:g} N: '
                f'saturated ({self.plant.saturated_steps} steps so far)',
                throttle_duration_sec=1.0)
        self._pubs[topics.THRUST_APPLIED].publish(t_ns, applied)

    def _reading(self):
        """Read the sensors: what they report of the state now, and the true d."""
        p = self.plant
        return self.sensor.read(p.steps, p.z, p.z_dot, p.z_ddot) + (p.disturbance,)

    def _true_sample(self):
        """Return the state now, exactly: what the held vehicle publishes (no sensor read)."""
        p = self.plant
        return p.z, p.z_dot, p.z_ddot, p.disturbance

    def _publish(self, t_ns: int, sample) -> int:
        """Publish a sample stamped ``t_ns``, unless a held one was stamped as late; 1 if sent."""
        if self.held_ns is not None and t_ns <= self.held_ns:
            return 0  # the stamps of a topic never go back (the world started mid-tick)
        for topic, value in zip(SAMPLE_TOPICS, sample):
            self._pubs[topic].publish(t_ns, value)
        return 1

    def _status(self, text: str) -> None:
        self._status_pub.publish(String(data=text))
        self.get_logger().info(f'world {text}')

    def _vehicle(self) -> PlantParams:
        """Return the true plant: the scenario's, or the seed's own vehicle where it is spread."""
        v = self.params.values
        return PlantParams.from_values(variations.vehicle(v, v['seed']))

    def _on_params(self, changed) -> None:
        self.plant.params = self._vehicle()

    def destroy_node(self):
        if self.timing is not None:
            self.timing.close()
        super().destroy_node()


class ThrustHold:
    """
    The command in effect: the last valid one (zero-order hold); never a non-finite one.

    Holding, rather than dropping to zero, keeps one corrupted message from
    kicking the vehicle. Each episode of non-finite commands is logged once at
    its start, with a throttled reminder while it lasts and a summary with its
    count at the first valid command ``BURST_DEBOUNCE_NS`` after its last one.
    """

    # An episode ends after this long without a non-finite command (node clock): a
    # faulty publisher interleaved with the controller is one episode, not one per message.
    BURST_DEBOUNCE_NS = NS
    BURST_REMINDER_S = 10.0

    def __init__(self, node):
        self._node = node
        self.u = 0.0                # command in effect [N]
        self.nonfinite = 0          # non-finite commands ignored since start
        self._burst = 0             # ... in the current episode
        self._burst_logged_ns = 0   # node clock of its last warning
        self._burst_last_ns = 0     # ... and of its last non-finite command

    def accept(self, u: float) -> bool:
        """Make ``u`` [N] the command in effect if finite (returns True); else count, hold."""
        log = self._node.get_logger()
        now = self._node.get_clock().now().nanoseconds
        if not math.isfinite(u):
            self.nonfinite += 1
            self._burst += 1
            self._burst_last_ns = now
            if self._burst == 1:
                log.warning(f'non-finite thrust command ({u}) ignored: holding the last '
                            f'valid command {self.u:.3f} N')
                self._burst_logged_ns = now
            elif now - self._burst_logged_ns >= self.BURST_REMINDER_S * NS:
                # Throttled as well: the node clock may run ahead of the wall (lockstep).
                log.warning(f'non-finite thrust commands continue: {self._burst} ignored '
                            'in this episode', throttle_duration_sec=self.BURST_REMINDER_S)
                self._burst_logged_ns = now
            return False
        if self._burst and now - self._burst_last_ns >= self.BURST_DEBOUNCE_NS:
            log.warning(f'non-finite thrust burst over: {self._burst} commands ignored '
                        f'({self.nonfinite} since start), none for '
                        f'{self.BURST_DEBOUNCE_NS / NS:g} s; command now {u:.3f} N')
            self._burst = 0
        self.u = u
        return True


def main(args=None):
    return run(PlantNode, args, 'plant')


if __name__ == '__main__':
    raise SystemExit(main())
