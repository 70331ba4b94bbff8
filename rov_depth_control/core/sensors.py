"""
What the vehicle knows of its state: its sensors, from the plant's true state.

Per plant sample j the sensor model turns the true (z, z_dot, z_ddot) into
what the controller and the estimators see, in this order:

* depth: exact (``depth_sensor_rate`` 0), or a pressure sensor read every
  plant_rate/depth_sensor_rate samples with white noise of
  ``depth_sensor_noise`` [m], whose z and z_dot come from a critically damped
  g-h-k filter (Brookner, "Tracking and Kalman Filtering Made Easy", the
  fading-memory constant-acceleration tracker; fading-memory factor theta:
  g = 1 - theta^3, h = 1.5 (1 - theta^2)(1 - theta), k = 0.5 (1 - theta)^3);
  between readings its last estimate holds, as a sensor driver's value does.
  With ``depth_sensor_conversions`` n > 1 a reading is the mean of n
  conversions spread evenly over its period, each with that noise, as
  ArduPilot's MS56XX driver accumulates the sensor's conversions and its
  frontend averages them (AP_Baro_MS56XX);
  ``depth_sensor_resolution`` q > 0 quantizes the measured depth (the
  reading, or z itself when exact) to q round(z / q), as a sensor's integer
  output does (each conversion);
* z_ddot: the IMU's, the plant's noisy acceleration (as in the paper) plus a
  constant ``accelerometer_bias`` [m/s^2] and white ``accelerometer_noise``
  [m/s^2 per sample] of its own stream. Every ROV has an accelerometer, and
  the estimators' target f = u - m z_ddot pairs u with the acceleration it
  caused, which a filtered second difference of depth delivers too late;
* ``measurement_delay`` = D plant periods: sample j reports what the sensors
  measured at sample j - D (the first measurement until then), the latency
  every sample has (the IMU's, the link's); the depth is
  ``depth_sensor_delay`` later still (its conversion and the driver's
  averaging). The delays are inside the sensor model, so the node graph
  publishes sample j at t_j, when it becomes available, and in-process and
  node runs see the same stream.

Each term is skipped where its parameter is 0, so the default scenario is the
paper's state exactly. Floats (one vehicle) or arrays (a batch), like the
plant; the bias and the delays may differ per seed (core/variations.py: a
batch's ``values`` then hold arrays, each delay rounded to whole plant
periods). ``read`` is called once per plant sample, in order.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Tuple

import numpy as np

from . import schedule
from .plant import NoiseSource

# Noise streams per seed: 0 the plant's, 1 the pressure sensor's, 2 the accelerometer's.
PRESSURE_STREAM, ACCELEROMETER_STREAM = 1, 2


def delay_samples(values: Mapping[str, Any], name: str = 'measurement_delay'):
    """
    Return the delay ``name`` in plant periods: an int, or an int array per seed.

    params checks that a scenario's delay is a whole number of periods; a
    seed's drawn delay is rounded to the nearest one.
    """
    rate = float(values['plant_rate'])
    d = values[name]
    if np.ndim(d) == 0:
        return int(round(float(d) * rate))
    return np.rint(np.asarray(d, dtype=float) * rate).astype(np.int64)


def delays(values: Mapping[str, Any]):
    """
    Return the IMU's and the depth's latency in plant samples, (D_a, D_z).

    D_a is ``measurement_delay``'s, D_z that plus ``depth_sensor_delay``'s:
    ints, or int arrays of one per seed.
    """
    imu = delay_samples(values)
    return imu, imu + delay_samples(values, 'depth_sensor_delay')


def quantize(z, resolution: float):
    """Return z rounded to the nearest multiple of ``resolution`` [m], half up (floats, arrays)."""
    x = z / resolution + 0.5
    return (math.floor(x) if isinstance(x, float) else np.floor(x)) * resolution


def ghk_step(x, v, a, y, t: float, g: float, h: float, k: float):
    """
    Return the g-h-k filter's (z, z_dot, z_ddot) after reading ``y`` [m], ``t`` [s] on.

    Predict over one reading period, then correct by the residual. Arithmetic
    only: floats, arrays, and the compiled engine compiles this very function.
    """
    xp = x + t * v + 0.5 * t * t * a
    vp = v + t * a
    r = y - xp
    return xp + g * r, vp + h / t * r, a + 2.0 * k / (t * t) * r


class DepthSensor:
    """
    The state the vehicle reports at each plant sample: ``read(j, z, z_dot, z_ddot)``.

    Parameters
    ----------
    values : mapping
        The scenario (``depth_sensor_rate``, ``depth_sensor_noise``,
        ``depth_filter_theta``, ``depth_sensor_resolution``,
        ``depth_sensor_conversions``, ``accelerometer_noise``,
        ``accelerometer_bias``, ``measurement_delay``, ``depth_sensor_delay``,
        ``plant_rate``); for a batch, the bias and the delays may be arrays
        (the seeds' own, core/variations.py).
    seed : int or array of int
        Seed(s); each sensor's noise is its own stream, independent of the plant's.

    """

    def __init__(self, values: Mapping[str, Any], seed):
        self._single = np.ndim(seed) == 0
        self.resolution = float(values['depth_sensor_resolution'])
        bias = values['accelerometer_bias']
        self.bias = float(bias) if np.ndim(bias) == 0 else np.asarray(bias, dtype=float)
        self._biased = bool(np.any(self.bias != 0.0))
        noise = float(values['accelerometer_noise'])
        self._accel_noise = (NoiseSource(seed, noise, stream=ACCELEROMETER_STREAM)
                             if noise else None)
        self.delay, self.depth_delay = delays(values)  # of every sample; the depth's
        self._delay_line = _DelayLine(self.delay, self.depth_delay)
        rate = float(values['depth_sensor_rate'])
        self.exact = rate == 0.0
        self.estimate = None  # (z, z_dot, z_ddot) of the filter; z_ddot is its own
        if self.exact:
            return
        self.every = int(round(values['plant_rate'] / rate))  # plant samples per reading
        n = int(values['depth_sensor_conversions'])
        self.conversions = n
        self._spacing = self.every // n  # plant samples between conversions (params checks)
        self._sum, self._count = 0.0, 0  # conversions since the last reading
        self.period = schedule.period_ns(values['plant_rate']) * self.every / schedule.NS
        theta = float(values['depth_filter_theta'])
        self.g = 1.0 - theta ** 3
        self.h = 1.5 * (1.0 - theta * theta) * (1.0 - theta)
        self.k = 0.5 * (1.0 - theta) ** 3
        self._noise = NoiseSource(seed, float(values['depth_sensor_noise']),
                                  stream=PRESSURE_STREAM)

    @property
    def reports_true_state(self) -> bool:
        """Whether :meth:`read` returns the true state as it is (every term's parameter 0)."""
        return (self.exact and not self.resolution and not self._biased
                and self._accel_noise is None and not self._delay_line.delayed)

    def read(self, j: int, z, z_dot, z_ddot) -> Tuple[Any, Any, Any]:
        """Return what the vehicle reports at plant sample ``j`` of the true (z, z_dot, z_ddot)."""
        measured = self.measure(j, z, z_dot, z_ddot)
        line = self._delay_line
        return line.read(j, measured) if line.delayed else measured

    def measure(self, j: int, z, z_dot, z_ddot) -> Tuple[Any, Any, Any]:
        """Return the sensors' measurement at plant sample ``j`` (before the delay)."""
        if self._biased:
            z_ddot = z_ddot + self.bias
        if self._accel_noise is not None:
            z_ddot = z_ddot + self._accel_noise.next()
        if self.exact:
            return (quantize(z, self.resolution) if self.resolution else z), z_dot, z_ddot
        if self.conversions == 1:
            if j % self.every == 0:
                y = z + self._noise.next()
                self._update(quantize(y, self.resolution) if self.resolution else y)
        elif j % self._spacing == 0:
            self._convert(j, z)
        return self.estimate[0], self.estimate[1], z_ddot

    def _convert(self, j: int, z) -> None:
        """Take one conversion at sample ``j``; at a reading's sample, the mean of its own."""
        y = z + self._noise.next()
        self._sum = self._sum + (quantize(y, self.resolution) if self.resolution else y)
        self._count += 1
        if j % self.every == 0:  # the first reading: one conversion so far
            self._update(self._sum / self._count)
            self._sum, self._count = 0.0, 0

    def _update(self, y) -> None:
        """Take one reading ``y`` [m] into the g-h-k filter's (z, z_dot, z_ddot)."""
        if self.estimate is None:
            # First reading: the vehicle starts at rest (initial_velocity is not measured).
            zero = 0.0 if self._single else np.zeros_like(y)
            self.estimate = (y, zero, zero)
            return
        self.estimate = ghk_step(*self.estimate, y, self.period, self.g, self.h, self.k)


class _DelayLine:
    """
    The sensors' latency: what sample j reports was measured D samples earlier.

    The IMU's z_ddot of sample j - D_a, the depth's (z, z_dot) of sample
    j - D_z, sample 0's before that. D_a and D_z are ints, or int arrays of
    one delay per seed.
    """

    def __init__(self, imu_delay, depth_delay):
        self.per_seed = np.ndim(imu_delay) > 0 or np.ndim(depth_delay) > 0
        self.imu, self.depth = imu_delay, depth_delay
        self.delayed = bool(np.any(imu_delay) or np.any(depth_delay))
        self.length = int(max(np.max(imu_delay), np.max(depth_delay))) + 1
        self._slots = [None] * self.length  # measurements by sample j % length
        self._ring = None  # per seed: (length, 3, B)

    def read(self, j: int, measured):
        """Store sample ``j``'s measurement; return what is reported at sample ``j``."""
        n = self.length
        if not self.per_seed:
            self._slots[j % n] = measured
            depth = self._slots[max(0, j - self.depth) % n]
            if self.imu == self.depth:
                return depth
            return depth[0], depth[1], self._slots[max(0, j - self.imu) % n][2]
        if self._ring is None:
            b = np.broadcast(*measured, self.imu, self.depth).shape
            self._ring = np.empty((n, 3) + b)
            self._seeds = np.arange(b[0])
        ring = self._ring
        for i, x in enumerate(measured):
            ring[j % n, i] = x
        s_z = np.maximum(0, j - self.depth) % n
        s_a = np.maximum(0, j - self.imu) % n
        seeds = self._seeds
        return ring[s_z, 0, seeds], ring[s_z, 1, seeds], ring[s_a, 2, seeds]
