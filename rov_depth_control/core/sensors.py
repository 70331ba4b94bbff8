"""
What the vehicle knows of its state: exact, or a pressure sensor and a depth filter.

With ``depth_sensor_rate`` 0 the controller and the estimators see the plant's
state as the paper does: z, z_dot exact and z_ddot with the acceleration noise.
Otherwise a pressure sensor reads the depth every plant_rate/depth_sensor_rate
plant samples with white noise of ``depth_sensor_noise`` [m], and a critically
damped g-h-k filter (Brookner, "Tracking and Kalman Filtering Made Easy", the
fading-memory constant-acceleration tracker) estimates z and z_dot from the
readings; between readings its last estimate holds, as a sensor driver's value
does. With fading-memory factor theta the gains are g = 1 - theta^3,
h = 1.5 (1 - theta^2)(1 - theta), k = 0.5 (1 - theta)^3. z_ddot stays the
IMU's (the plant's noisy acceleration, as in the paper): every ROV has an
accelerometer, and the estimators' target f = u - m z_ddot pairs u with the
acceleration it caused, which a filtered second difference of depth delivers
too late (the learned estimators then drive the thrust into oscillation).
Floats (one vehicle) or arrays (a batch), like the plant.
"""

from __future__ import annotations

from typing import Any, Mapping, Tuple

import numpy as np

from . import schedule
from .plant import NoiseSource


class DepthSensor:
    """
    The state the vehicle reports at each plant sample: ``read(j, z, z_dot, z_ddot)``.

    Parameters
    ----------
    values : mapping
        The scenario (``depth_sensor_rate``, ``depth_sensor_noise``,
        ``depth_filter_theta``, ``plant_rate``).
    seed : int or array of int
        Seed(s); the sensor's noise is its own stream, independent of the plant's.

    """

    def __init__(self, values: Mapping[str, Any], seed):
        rate = float(values['depth_sensor_rate'])
        self.exact = rate == 0.0
        if self.exact:
            return
        self.every = int(round(values['plant_rate'] / rate))  # plant samples per reading
        self.period = schedule.period_ns(values['plant_rate']) * self.every / schedule.NS
        theta = float(values['depth_filter_theta'])
        self.g = 1.0 - theta ** 3
        self.h = 1.5 * (1.0 - theta * theta) * (1.0 - theta)
        self.k = 0.5 * (1.0 - theta) ** 3
        self._noise = NoiseSource(seed, float(values['depth_sensor_noise']), stream=1)
        self._single = np.ndim(seed) == 0
        self.estimate = None  # (z, z_dot, z_ddot) of the filter; z_ddot is its own

    def read(self, j: int, z, z_dot, z_ddot) -> Tuple[Any, Any, Any]:
        """Return what the vehicle reports at plant sample ``j`` of the true (z, z_dot, z_ddot)."""
        if self.exact:
            return z, z_dot, z_ddot
        if j % self.every == 0:
            self._update(z + self._noise.next())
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
