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
before t_k), as Table 1 is computed from a bag; integrals over time are sums
over the ticks times the control period (the command is held over it).
A chunk starts the vehicle on the reference unless its task says otherwise
(:func:`start_on_reference`).
"""

from __future__ import annotations

from dataclasses import replace
import functools
import math
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import metrics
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
# Back within this after a disturbance step counts as recovered [m]: 2.5 Bar30
# resolution steps, above the 2-3 mm a pressure-sensed hold keeps in calm water.
RECOVERY_TOLERANCE = 0.005
TRACE_FIELDS = ('t', 'z', 'z_d', 'u', 'd', 'd_hat')


@functools.lru_cache(maxsize=None)
def scenario_values(scenario: str, overrides: Tuple[Tuple[str, Any], ...] = ()
                    ) -> Mapping[str, Any]:
    """Return the values of ``scenario`` (a name under config/scenarios/ or a path)."""
    return params.load_scenario(params.scenario_file(scenario), dict(overrides))


def start_on_reference(values: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Return ``values`` with the vehicle starting on the reference.

    z(0) = z_d(0) and z_dot(0) = z_dot_d(0).

    A comparison measures how a controller holds and follows a depth; an
    initial error only measures each law's answer to a step nobody flies
    (Table 1's 0.5 m, kept by ``rov-depth simulate``).
    """
    ref = trajectory.reference(0.0, trajectory.TrajectoryParams.from_values(values))
    return dict(values, initial_depth=ref.z, initial_velocity=ref.z_dot)


def chunk_values(task: ChunkTask) -> Dict[str, Any]:
    """Return the scenario values a chunk flies (its controller, its start)."""
    values = controllers.configure(scenario_values(task.scenario, task.overrides),
                                   task.controller)
    return start_on_reference(values) if task.start_on_reference else values


def disturbance_steps(values: Mapping[str, Any]) -> Tuple[float, ...]:
    """Return the times [s] F_ext steps at: the payload's pickup and drop (none at t = 0)."""
    if not values['payload_force'] or values['payload_drop_time'] <= values['payload_pickup_time']:
        return ()
    return tuple(t for t in (values['payload_pickup_time'], values['payload_drop_time'])
                 if t > 0.0)


class _Intervals:
    """Per interval [t_i, t_i+1) of event times: the last tick |e| was beyond a tolerance."""

    def __init__(self, events: Sequence[float], last_out: np.ndarray, peak: np.ndarray):
        self.events = tuple(events)
        self.batch = last_out.shape[1]
        self.last_out = list(last_out)  # rows of the metrics' arrays (metrics.tick fills them)
        self.peak = list(peak[:len(self.events)])  # within SETTLE_WINDOW of each
        self.ticks_in_window = [0 for _ in self.events]

    def times(self, last_tick: float, t_c: float) -> np.ndarray:
        """Return the largest time to stay within the tolerance after an event (NaN: never)."""
        ends = list(self.events[1:]) + [last_tick + t_c]
        out = np.zeros(self.batch)
        for start, end, last in zip(self.events, ends, self.last_out):
            if start > last_tick:  # the run ends before this event
                continue
            # Still outside at the interval's last tick: never settled (NaN).
            never = last >= min(end, last_tick + t_c) - t_c - 1e-12
            this = np.where(np.isfinite(last), last + t_c - start, 0.0)
            out = np.maximum(out, np.where(never, np.nan, this))
        return out

    def peak_error(self) -> np.ndarray:
        """Return the largest |e| within SETTLE_WINDOW of an event (NaN: no tick there)."""
        peaks = [p for p, n in zip(self.peak, self.ticks_in_window) if n]
        return np.max(peaks, axis=0) if peaks else np.full(self.batch, np.nan)


class MetricsObserver:
    """Observer of closed_loop: running sums and extremes per seed, one seed's trace if asked."""

    def __init__(self, values: Mapping[str, Any], batch: int, trace: bool,
                 flags: Optional[np.ndarray] = None):
        self.grid = Grid(values)
        self.t_c = self.grid.t_c / NS
        self.limit = float(values['thrust_limit'])
        self.events = trajectory.TrajectoryParams.from_values(values).events()
        steps = disturbance_steps(values)
        # The arrays metrics.tick updates: the running sums (one row per metrics.SUMS
        # name, also each by its name), the intervals' last ticks out, the peaks.
        self.sums = np.zeros((len(metrics.SUMS), batch))
        for name, row in zip(metrics.SUMS, self.sums):
            setattr(self, name, row)
        self.last_out = np.full((len(self.events) + len(steps), batch), -math.inf)
        self.peaks = np.zeros((max(len(steps), 1), batch))
        self.settling = _Intervals(self.events, self.last_out[:len(self.events)], self.peaks)
        self.recovery = _Intervals(steps, self.last_out[len(self.events):], self.peaks)
        # The ticks' intervals (metrics.tick_flags), given by a caller that has them.
        self.flags = (metrics.tick_flags(self.events, steps, SETTLE_WINDOW, self.t_c,
                                         self.grid.n_ticks) if flags is None else flags)
        self.settled_ticks = int(self.flags[1].sum())  # ticks peak_e is over
        self.recovery.ticks_in_window = [int(((self.flags[2] == i) & (self.flags[3] == 1)).sum())
                                         for i in range(len(steps))]
        self.u_last, self.thrust_last = np.zeros(batch), np.zeros(batch)
        self.thrust = np.zeros(batch)  # what the thrusters applied over the latest step
        self.z = None
        self.trace: Optional[Dict[str, List[float]]] = (
            {f: [] for f in TRACE_FIELDS} if trace else None)
        self._d0 = math.nan
        self._lane0 = (None, None)  # (the plant's params, seed 0's vehicle of them)

    def sample(self, j, pl, reported):
        self.z = pl.z
        self.thrust = pl.thrust
        if self.trace is not None:  # the true d of seed 0 only: cheap
            if self._lane0[0] is not pl.params:
                self._lane0 = (pl.params, _lane0(pl.params))
            self._d0 = float(plant.disturbance(pl.z_dot[0], self._lane0[1], pl.t))

    def tick(self, k, ref, u, d_hat):
        metrics.observe(k, u, self.z, ref.z, self.sums, self.last_out, self.peaks, self.flags,
                        self.limit, SETTLE_TOLERANCE, RECOVERY_TOLERANCE, len(self.events),
                        self.t_c, self.u_last, self.thrust, self.thrust_last)
        if self.trace is not None:
            t = k * self.t_c
            for f, x in zip(TRACE_FIELDS, (t, self.z[0], ref.z, u[0], self._d0, d_hat[0])):
                self.trace[f].append(float(x))

    def metrics(self, thrust_limit: float) -> Dict[str, np.ndarray]:
        """Return the per-seed metrics of tasks.METRICS."""
        n = self.grid.n_ticks
        t_c = self.t_c
        last_tick = (n - 1) * t_c
        nan = np.full_like(self.sum_e2, np.nan)
        settled = self.settled_ticks
        return {'u_mse': self.sum_u2 / n, 'z_err_mse': self.sum_e2 / n,
                # A run too short to settle has no peak error once settled.
                'peak_abs_error': self.peak_e if settled else nan,
                'settling_time': self.settling.times(last_tick, t_c),
                'peak_abs_thrust': self.peak_u.copy(),
                'thrust_margin': self.peak_u / thrust_limit,
                'steady_rms_error': np.sqrt(self.sum_settled_e2 / settled) if settled else nan,
                'iae': self.sum_abs_e * t_c,
                'disturbance_peak_error': self.recovery.peak_error(),
                'recovery_time': (self.recovery.times(last_tick, t_c)
                                  if self.recovery.events and self.recovery.events[0] <= last_tick
                                  else nan),
                'saturated_fraction': self.saturated / n,
                'thrust_chatter': np.sqrt(self.sum_thrust_du2 / (n - 1)) if n > 1 else nan,
                'thrust_energy': self.sum_thrust_power * t_c,
                'command_chatter': np.sqrt(self.sum_du2 / (n - 1)) if n > 1 else nan,
                'command_energy': self.sum_power * t_c}


def _lane0(p: plant.PlantParams) -> plant.PlantParams:
    """Return seed 0's vehicle of a batch's plant (its fields may be per-seed arrays)."""
    return replace(p, **{f: float(np.ravel(getattr(p, f))[0])
                         for f in ('mass', 'drag_coefficient', 'external_force')})


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Fly the seeds of ``task`` and return their metrics (a pure function of the task)."""
    t0 = time.perf_counter()
    values = chunk_values(task)
    seeds = np.asarray(task.seeds, dtype=np.int64)
    obs = MetricsObserver(values, len(seeds), task.trace)
    closed_loop(values, seeds, obs)
    trace = None if obs.trace is None else {f: np.asarray(v) for f, v in obs.trace.items()}
    return ChunkResult(task.scenario, task.controller, seeds,
                       obs.metrics(float(values['thrust_limit'])), trace,
                       len(seeds) * obs.grid.n_samples, time.perf_counter() - t0)
