"""
One chunk of the comparison matrix: a batch of seeds flown through the core's closed loop.

:func:`run_chunk` flies :func:`~rov_depth_control.core.simulation.closed_loop`
(the loop ``rov-depth simulate`` and, sample for sample, the lockstep node
graph fly) on a batch of seeds, with an observer that keeps running sums and
extremes instead of time series: a chunk's memory does not depend on the
duration, and the matrix's does not depend on the number of seeds.

The metrics (tasks.METRICS) are of the true depth z, not of what the sensors
report: with a pressure sensor the vehicle's own estimate differs from where
it is. At tick k, z is the plant sample the tick used (the latest at or
before t_k), as Table 1 is computed from a bag.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

from .tasks import ChunkResult, ChunkTask
from ..core import controllers, params, plant, trajectory
from ..core.simulation import closed_loop, Grid, NS

# |z - z_d| within this counts as settled [m]: the accuracy a pilot expects of a
# depth hold, ten times the pressure sensor's resolution.
SETTLE_TOLERANCE = 0.02
# peak_abs_error leaves out this long after the start and after each step [s]:
# ten time constants 1/lambda of the paper's law, when what is left of the
# initial error's transient, e0 (1 + lambda t) e^(-lambda t), is below 0.3 mm:
# the peak is then the tracking error the vehicle keeps.
SETTLE_WINDOW = 10.0
TRACE_FIELDS = ('t', 'z', 'z_d', 'u', 'd', 'd_hat')


@functools.lru_cache(maxsize=None)
def scenario_values(scenario: str, overrides: Tuple[Tuple[str, Any], ...] = ()
                    ) -> Mapping[str, Any]:
    """Return the values of ``scenario`` (a name under config/scenarios/ or a path)."""
    return params.load_scenario(params.scenario_file(scenario), dict(overrides))


class MetricsObserver:
    """Observer of closed_loop: running sums and extremes per seed, one seed's trace if asked."""

    def __init__(self, values: Mapping[str, Any], batch: int, trace: bool):
        self.grid = Grid(values)
        self.events = trajectory.TrajectoryParams.from_values(values).events()
        self.plant_params = plant.PlantParams.from_values(values)
        zeros = functools.partial(np.zeros, batch)
        self.sum_e2, self.sum_u2, self.peak_e, self.peak_u = zeros(), zeros(), zeros(), zeros()
        self.settled_ticks = 0  # ticks outside every SETTLE_WINDOW: what peak_e is over
        # Per event: the last tick time at which |e| was beyond the tolerance.
        self.last_out = [np.full(batch, -math.inf) for _ in self.events]
        self.z = None
        self.trace: Optional[Dict[str, List[float]]] = (
            {f: [] for f in TRACE_FIELDS} if trace else None)
        self._d0 = math.nan

    def sample(self, j, pl, reported):
        self.z = pl.z
        if self.trace is not None:  # the true d of seed 0 only: cheap
            self._d0 = float(plant.disturbance(pl.z_dot[0], self.plant_params, pl.t))

    def tick(self, k, ref, u, d_hat):
        t = k * self.grid.t_c / NS
        e = self.z - ref.z
        self.sum_e2 += e * e
        self.sum_u2 += u * u
        np.maximum(self.peak_u, abs(u), out=self.peak_u)
        i = _event_index(self.events, t)
        out = self.last_out[i]
        np.copyto(out, t, where=abs(e) > SETTLE_TOLERANCE)
        if t >= self.events[i] + SETTLE_WINDOW:
            np.maximum(self.peak_e, abs(e), out=self.peak_e)
            self.settled_ticks += 1
        if self.trace is not None:
            for f, x in zip(TRACE_FIELDS, (t, self.z[0], ref.z, u[0], self._d0, d_hat[0])):
                self.trace[f].append(float(x))

    def metrics(self, thrust_limit: float) -> Dict[str, np.ndarray]:
        """Return the per-seed metrics of tasks.METRICS."""
        n = self.grid.n_ticks
        t_c = self.grid.t_c / NS
        last_tick = (n - 1) * t_c
        ends = list(self.events[1:]) + [last_tick + t_c]
        settling = np.zeros_like(self.sum_e2)
        for start, end, out in zip(self.events, ends, self.last_out):
            # Still outside at the interval's last tick: never settled (NaN).
            never = out >= min(end, last_tick + t_c) - t_c - 1e-12
            this = np.where(np.isfinite(out), out + t_c - start, 0.0)
            settling = np.maximum(settling, np.where(never, np.nan, this))
        return {'u_mse': self.sum_u2 / n, 'z_err_mse': self.sum_e2 / n,
                # A run too short to settle has no peak error once settled.
                'peak_abs_error': self.peak_e if self.settled_ticks else np.full_like(
                    self.peak_e, np.nan),
                'settling_time': settling,
                'peak_abs_thrust': self.peak_u.copy(),
                'thrust_margin': self.peak_u / thrust_limit}


def _event_index(events, t: float) -> int:
    i = 0
    while i + 1 < len(events) and t >= events[i + 1]:
        i += 1
    return i


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Fly the seeds of ``task`` and return their metrics (a pure function of the task)."""
    t0 = time.perf_counter()
    values = controllers.configure(scenario_values(task.scenario, task.overrides),
                                   task.controller)
    seeds = np.asarray(task.seeds, dtype=np.int64)
    obs = MetricsObserver(values, len(seeds), task.trace)
    closed_loop(values, seeds, obs)
    trace = None if obs.trace is None else {f: np.asarray(v) for f, v in obs.trace.items()}
    return ChunkResult(task.scenario, task.controller, seeds,
                       obs.metrics(float(values['thrust_limit'])), trace,
                       len(seeds) * obs.grid.n_samples, time.perf_counter() - t0)
