"""
Plant node: the ROV heave dynamics of Eq. 2 (core Plant, RK4) on topics.

==========  ===================================================================
subscribes  /rov/thrust: the command u, stamped with its control tick
computes    one plant period of Eq. 2 per step (core.plant.Plant.step, with
            the thrust saturated at ``thrust_limit`` and the thrusters' lag),
            and what the vehicle's sensors report (core.sensors)
publishes   /rov/depth, /rov/velocity, /rov/acceleration (as reported) and
            /rov/disturbance (the true d), stamped with the sample's time;
            /rov/thrust_applied (after saturation), stamped with the step's
            start; /clock in lockstep
parameters  SCENARIO (core/params.py) and the node's own below
==========  ===================================================================

When a step happens and with which command is :mod:`.plant_stepping`'s
(real time: a fixed-rate loop on the wall clock; lockstep: a step per
command). Non-finite thrust (NaN/inf) is never integrated: the last valid
command stays in effect, as if the bad message had been lost; a command that
stays bad is handled by ``thrust_timeout`` (real time). Saturation lives in
the core plant; this node makes it visible (/rov/thrust_applied, a counter, a
throttled warning).
"""

from __future__ import annotations

import time

from rclpy.node import Node

from .lifecycle import run
from .messages import encode, msg_type, THRUST_APPLIED
from .params import (CPU_SLICE, LOCKSTEP, node_param, NodeParameters, STALL_WARNING,
                     SUBSCRIBER_WAIT_TIMEOUT)
from .plant_stepping import Lockstep, RealTime, ThrustHold
from .timing import timing_log as declare_timing_log
from .. import timing_log, topics
from ..core import schedule
from ..core.plant import Plant, PlantParams
from ..core.schedule import NS
from ..core.sensors import DepthSensor

SCENARIO = ('mass', 'drag_coefficient', 'plant_mass_scale', 'plant_drag_scale',
            'external_force', 'payload_force', 'payload_pickup_time', 'payload_drop_time',
            'wave_force_amplitude', 'wave_period', 'thruster_time_constant', 'noise_std',
            'plant_rate', 'initial_depth', 'initial_velocity', 'thrust_limit', 'seed',
            'depth_sensor_rate', 'depth_sensor_noise', 'depth_filter_theta', 'control_rate',
            'duration')
# Physical constants may change while running (e.g. a step in external_force);
# rates, initial state, seed, noise and the sensor fix the schedule and the noise.
READ_ONLY = ('noise_std', 'plant_rate', 'initial_depth', 'initial_velocity', 'seed',
             'depth_sensor_rate', 'depth_sensor_noise', 'depth_filter_theta',
             'control_rate', 'duration', 'lockstep', 'stall_warning', 'wait_for_subscribers',
             'subscriber_wait_timeout', 'clock_period', 'cpu_slice')
THRUST_TIMEOUT = node_param(
    'thrust_timeout', 'float',
    'real-time: zero thrust once the command in effect is older than this (by its stamp) [s]',
    0.0, 3600.0, True)
WAIT_FOR_SUBSCRIBERS = node_param(
    'wait_for_subscribers', 'int',
    'real-time: publish the first sample only once every sample topic has this many '
    'matched subscriptions, e.g. 1 for a recorder started first (0: at once)', 0, 1000)
CLOCK_PERIOD = node_param(
    'clock_period', 'float',
    'lockstep: publish /clock every this much simulated time, and at the last sample '
    '(every subscriber of /clock - each node under use_sim_time - takes each one) [s]',
    0.0, 3600.0, True)
EXTRA = [(LOCKSTEP, False), (THRUST_TIMEOUT, 0.5), (STALL_WARNING, 2.0), (CPU_SLICE, 1e-4),
         (WAIT_FOR_SUBSCRIBERS, 0), (SUBSCRIBER_WAIT_TIMEOUT, 5.0), (CLOCK_PERIOD, 0.02)]
SAMPLE_TOPICS = (topics.DEPTH, topics.VELOCITY, topics.ACCELERATION, topics.DISTURBANCE)


class PlantNode(Node):
    """Eq. 2 integrated at ``plant_rate`` (real-time loop) or one step per command (lockstep)."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.params = NodeParameters(self, SCENARIO, EXTRA, READ_ONLY, self._on_params)
        v = self.params.values
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        # dt from the integer period, exactly as core.simulation does.
        self.plant = Plant(PlantParams.from_values(v), v['initial_depth'],
                           v['initial_velocity'], self.t_p / NS, v['seed'])
        self.sensor = DepthSensor(v, v['seed'])  # what the vehicle reports of its state
        self.lockstep = v['lockstep']
        self.timing = declare_timing_log(self)  # rov-depth bench only; None: off
        self.thrust = ThrustHold(self)  # the command in effect
        self.j = 0  # index of the latest published sample

        stepping = Lockstep if self.lockstep else RealTime
        self._pubs = {t: self.create_publisher(msg_type(t), t, stepping.PUBLISH_QOS)
                      for t in SAMPLE_TOPICS + (THRUST_APPLIED,)}
        self.sample_publishers = [self._pubs[t] for t in SAMPLE_TOPICS]
        self.stepping = stepping(self, self._on_thrust)  # subscribes /rov/thrust
        self.loop = self.stepping.loop

    def _on_thrust(self, t_ns: int, u: float, received_ns: int = 0) -> None:
        if self.timing is not None:
            self.timing.write(timing_log.THRUST_IN, t_ns, received_ns or time.time_ns())
        self.stepping.on_thrust(t_ns, u)

    def step(self, t_ns: int, u: float) -> None:
        """Integrate the step starting at ``t_ns`` with command ``u``; publish what was applied."""
        applied = self.plant.step(u)
        if applied != u:
            self.get_logger().warning(
                f'thrust {u:.1f} N beyond thrust_limit {self.plant.params.thrust_limit:g} N: '
                f'saturated ({self.plant.saturated_steps} steps so far)',
                throttle_duration_sec=1.0)
        self._pubs[THRUST_APPLIED].publish(encode(THRUST_APPLIED, t_ns, applied))

    def publish_sample(self, t_ns: int) -> None:
        """Publish the plant's state now as the sample stamped ``t_ns``."""
        p = self.plant
        reported = self.sensor.read(p.steps, p.z, p.z_dot, p.z_ddot)
        for topic, value in zip(SAMPLE_TOPICS, reported + (p.disturbance,)):
            self._pubs[topic].publish(encode(topic, t_ns, value))

    @property
    def done(self) -> bool:
        """Lockstep: the last sample is out."""
        return self.stepping.done

    @property
    def nonfinite_thrusts(self) -> int:
        """Non-finite commands ignored since start."""
        return self.thrust.nonfinite

    def _on_params(self, changed) -> None:
        self.plant.params = PlantParams.from_values(self.params.values)

    def destroy_node(self):
        if self.timing is not None:
            self.timing.close()
        super().destroy_node()


def main(args=None):
    return run(PlantNode, args, 'plant')


if __name__ == '__main__':
    raise SystemExit(main())
