"""
The desired depth: the paper's z_d = A (1 - cos(2 pi t / T)), or a pilot's setpoint steps.

Steps are shaped by a critically damped second-order reference model of
natural frequency w (z_d_ddot = w^2 (r - z_d) - 2 w z_d_dot), as a depth-hold
autopilot smooths a pilot's command so that z_dot_d and z_ddot_d exist (Eq. 4
needs both). For a piecewise constant r the model's response is closed form:
a step of size D at t_i adds D (1 - (1 + w tau) e^(-w tau)), tau = t - t_i, so
the reference is a pure function of t, as the trajectory node needs.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping, NamedTuple, Tuple

from . import fpmath


class Reference(NamedTuple):
    """z_d [m], z_dot_d [m/s], z_ddot_d [m/s^2] at one instant."""

    z: float
    z_dot: float
    z_ddot: float


@dataclass(frozen=True)
class TrajectoryParams:
    """The cosine's amplitude [m], period [s]; or the steps' times [s], depths [m], w [rad/s]."""

    amplitude: float = 0.5
    period: float = 20.0
    kind: str = 'cosine'
    setpoint_times: Tuple[float, ...] = (0.0,)
    setpoint_depths: Tuple[float, ...] = (0.0,)
    bandwidth: float = 1.0

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'TrajectoryParams':
        return cls(v['trajectory_amplitude'], v['trajectory_period'], v['trajectory'],
                   tuple(v['setpoint_times']), tuple(v['setpoint_depths']),
                   v['reference_bandwidth'])

    def events(self) -> Tuple[float, ...]:
        """Return the times [s] after which an error is to be removed: the start, each step."""
        if self.kind == 'cosine':
            return (0.0,)
        return tuple(sorted({0.0, *self.setpoint_times}))


def reference(t: float, params: TrajectoryParams) -> Reference:
    """z_d and its first two time derivatives at time ``t`` [s]."""
    if params.kind == 'steps':
        return _steps(t, params)
    w = 2.0 * math.pi / params.period
    a = params.amplitude
    return Reference(a * (1.0 - math.cos(w * t)), a * w * math.sin(w * t),
                     a * w * w * math.cos(w * t))


def _steps(t: float, params: TrajectoryParams) -> Reference:
    w = params.bandwidth
    z = z_dot = z_ddot = 0.0
    previous = 0.0
    for t_i, depth in zip(params.setpoint_times, params.setpoint_depths):
        if t < t_i:
            break
        size, previous = depth - previous, depth
        tau = t - t_i
        decay = fpmath.exp(-w * tau)
        z += size * (1.0 - (1.0 + w * tau) * decay)
        z_dot += size * w * w * tau * decay
        z_ddot += size * w * w * (1.0 - w * tau) * decay
    return Reference(z, z_dot, z_ddot)
