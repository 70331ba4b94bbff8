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
  ``depth_sensor_resolution`` q > 0 quantizes the measured depth (the
  reading, or z itself when exact) to q round(z / q), as a sensor's integer
  output does;
* z_ddot: the IMU's, the plant's noisy acceleration (as in the paper) plus a
  constant ``accelerometer_bias`` [m/s^2] and white ``accelerometer_noise``
  [m/s^2 per sample] of its own stream. Every ROV has an accelerometer, and
  the estimators' target f = u - m z_ddot pairs u with the acceleration it
  caused, which a filtered second difference of depth delivers too late;
* ``measurement_delay`` = D plant periods: sample j reports what the sensors
  measured at sample j - D (the first measurement until then). The delay is
  inside the sensor model, so the node graph publishes sample j at t_j, when
  it becomes available, and in-process and node runs see the same stream.

Each term is skipped where its parameter is 0, so the default scenario is the
paper's state exactly. Floats (one vehicle) or arrays (a batch), like the
plant. ``read`` is called once per plant sample, in order.
"""

from __future__ import annotations

from collections import deque
import math
from typing import Any, Mapping, Tuple

import numpy as np

from . import schedule
from .plant import NoiseSource

# Noise streams per seed: 0 the plant's, 1 the pressure sensor's, 2 the accelerometer's.
_PRESSURE_STREAM, _ACCELEROMETER_STREAM = 1, 2


def delay_samples(values: Mapping[str, Any]) -> int:
    """Return ``measurement_delay`` in plant periods D (params checks it is a whole number)."""
    return int(round(float(values['measurement_delay']) * float(values['plant_rate'])))


def quantize(z, resolution: float):
    """Return z rounded to the nearest multiple of ``resolution`` [m], half up (floats, arrays)."""
    x = z / resolution + 0.5
    return (math.floor(x) if isinstance(x, float) else np.floor(x)) * resolution


class DepthSensor:
    """
    The state the vehicle reports at each plant sample: ``read(j, z, z_dot, z_ddot)``.

    Parameters
    ----------
    values : mapping
        The scenario (``depth_sensor_rate``, ``depth_sensor_noise``,
        ``depth_filter_theta``, ``depth_sensor_resolution``,
        ``accelerometer_noise``, ``accelerometer_bias``,
        ``measurement_delay``, ``plant_rate``).
    seed : int or array of int
        Seed(s); each sensor's noise is its own stream, independent of the plant's.

    """

    def __init__(self, values: Mapping[str, Any], seed):
        self._single = np.ndim(seed) == 0
        self.resolution = float(values['depth_sensor_resolution'])
        self.bias = float(values['accelerometer_bias'])
        noise = float(values['accelerometer_noise'])
        self._accel_noise = (NoiseSource(seed, noise, stream=_ACCELEROMETER_STREAM)
                             if noise else None)
        self.delay = delay_samples(values)
        self._queue = deque()  # the last D + 1 measurements, oldest first
        rate = float(values['depth_sensor_rate'])
        self.exact = rate == 0.0
        self.estimate = None  # (z, z_dot, z_ddot) of the filter; z_ddot is its own
        if self.exact:
            return
        self.every = int(round(values['plant_rate'] / rate))  # plant samples per reading
        self.period = schedule.period_ns(values['plant_rate']) * self.every / schedule.NS
        theta = float(values['depth_filter_theta'])
        self.g = 1.0 - theta ** 3
        self.h = 1.5 * (1.0 - theta * theta) * (1.0 - theta)
        self.k = 0.5 * (1.0 - theta) ** 3
        self._noise = NoiseSource(seed, float(values['depth_sensor_noise']),
                                  stream=_PRESSURE_STREAM)

    @property
    def reports_true_state(self) -> bool:
        """Whether :meth:`read` returns the true state as it is (every term's parameter 0)."""
        return (self.exact and not self.resolution and not self.bias
                and self._accel_noise is None and not self.delay)

    def read(self, j: int, z, z_dot, z_ddot) -> Tuple[Any, Any, Any]:
        """Return what the vehicle reports at plant sample ``j`` of the true (z, z_dot, z_ddot)."""
        measured = self.measure(j, z, z_dot, z_ddot)
        if not self.delay:
            return measured
        q = self._queue
        q.append(measured)
        if len(q) > self.delay + 1:
            q.popleft()
        return q[0]  # sample j - D, or the first measurement before that exists

    def measure(self, j: int, z, z_dot, z_ddot) -> Tuple[Any, Any, Any]:
        """Return the sensors' measurement at plant sample ``j`` (before the delay)."""
        if self.bias:
            z_ddot = z_ddot + self.bias
        if self._accel_noise is not None:
            z_ddot = z_ddot + self._accel_noise.next()
        if self.exact:
            return (quantize(z, self.resolution) if self.resolution else z), z_dot, z_ddot
        if j % self.every == 0:
            y = z + self._noise.next()
            self._update(quantize(y, self.resolution) if self.resolution else y)
        return self.estimate[0], self.estimate[1], z_ddot

    def _update(self, y) -> None:
        """Take one reading ``y`` [m] into the g-h-k filter's (z, z_dot, z_ddot)."""
        if self.estimate is None:
            # First reading: the vehicle starts at rest (initial_velocity is not measured).
            zero = 0.0 if self._single else np.zeros_like(y)
            self.estimate = (y, zero, zero)
            return
        x, v, a = self.estimate
        t = self.period
        # Predict over one reading period, then correct by the residual.
        xp = x + t * v + 0.5 * t * t * a
        vp = v + t * a
        r = y - xp
        self.estimate = (xp + self.g * r, vp + self.h / t * r, a + 2.0 * self.k / (t * t) * r)
