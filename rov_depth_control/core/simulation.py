"""
The closed loop of Figure 1 in one process: plant, sensors, reference, law, estimator.

Samples are used as :mod:`.schedule` defines (shared with the node graph).
:func:`closed_loop` runs the loop once and hands every plant sample and
control tick to an observer: :func:`simulate` records the whole time series
(:class:`SimulationResult`), a comparison keeps running metrics only
(``rov_depth_control.compare``), so both fly exactly the same loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional

import numpy as np

from . import (controllers, law, modes, plant, schedule, sensors, training, trajectory,
               variations)
from .estimators import make_estimator

NS = schedule.NS
period_ns = schedule.period_ns


@dataclass
class SimulationResult:
    """
    Time series of one run (or a batch: value arrays then have a trailing axis B).

    ``plant_*`` are sampled at the plant rate, the others at the control ticks.
    Times are in nanoseconds. z, z_dot, z_ddot are what the vehicle reports
    (the sensors' output: the plant's state unless the scenario has a pressure
    sensor), d the true disturbance. ``d_hat`` at tick k is the estimate
    computed at tick k (applied at tick k+1); ``u`` is the commanded thrust.
    """

    kind: str
    plant_t_ns: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    z_ddot: np.ndarray
    d: np.ndarray
    t_ns: np.ndarray
    z_d: np.ndarray
    z_dot_d: np.ndarray
    z_ddot_d: np.ndarray
    u: np.ndarray
    d_hat: np.ndarray
    scenario: Dict[str, Any] = field(default_factory=dict)


class Grid:
    """The run's time grid: plant period, control period, samples and ticks (integer ns)."""

    def __init__(self, values: Mapping[str, Any]):
        self.t_p, self.t_c = period_ns(values['plant_rate']), period_ns(values['control_rate'])
        self.dt = self.t_p / NS
        self.n_ticks = schedule.n_ticks(values['duration'], self.t_c)
        self.n_samples = schedule.sample_for_tick(self.n_ticks - 1, self.t_p, self.t_c) + 1


def closed_loop(values: Mapping[str, Any], seeds, observer) -> None:
    """
    Fly the scenario ``values`` (its ``law`` and ``estimator``) once, feeding ``observer``.

    ``seeds`` None: one vehicle with ``values['seed']`` on floats; an array:
    that many vehicles at once on arrays. The observer gets
    ``sample(j, plant, reported)`` for every plant sample j (``plant`` the
    core Plant, ``reported`` the sensors' (z, z_dot, z_ddot)) and
    ``tick(k, ref, u, d_hat)`` for every control tick.
    """
    grid = Grid(values)
    t_p, t_c = grid.t_p, grid.t_c
    single = seeds is None
    seed = values['seed'] if single else np.asarray(seeds)
    batch = None if single else len(seeds)
    world = variations.vehicle(values, seed)  # each seed's own vehicle, if spread
    pl = plant.Plant(plant.PlantParams.from_values(world), values['initial_depth'],
                     values['initial_velocity'], grid.dt, seed)
    sensor = sensors.DepthSensor(values, seed)
    est = make_estimator(values['estimator'], values, batch)
    control = law.make_law(values, batch).control
    tp_ = trajectory.TrajectoryParams.from_values(values)
    m, lam = values['mass'], values['lambda']  # the nominal model
    applied = training.uses_applied_thrust(values)
    reported = sensor.read(0, pl.z, pl.z_dot, pl.z_ddot)
    observer.sample(0, pl, reported)
    zero = 0.0 if single else np.zeros(batch)
    d_hat = u = u_cmd = zero
    commands = [zero, zero]  # of ticks k-2 and k-1: a step applies one of them (ZOH)
    # Local names: this loop runs 10^4-10^5 times per case.
    tick_for_step, reference, step, read = (schedule.tick_for_step, trajectory.reference,
                                            pl.step, sensor.read)
    has_step_behind, sample = training.has_step_behind, training.sample
    # The law never applies a non-finite estimate (conventional FL instead).
    in_use = modes.estimate_in_use if single else modes.estimates_in_use
    j = 0
    for k in range(grid.n_ticks):
        tk = k * t_c
        while (j + 1) * t_p <= tk:
            # ZOH: the command of the latest tick at or before t_j (k-1 or k-2).
            u_cmd = commands[tick_for_step(j, t_p, t_c) - k + 2]
            u = step(u_cmd)
            j += 1
            reported = read(j, pl.z, pl.z_dot, pl.z_ddot)
            observer.sample(j, pl, reported)
        ref = reference(tk / NS, tp_)
        z, z_dot, z_ddot = reported
        command = control(z, z_dot, ref, d_hat, z_ddot)
        if has_step_behind(j * t_p, t_p):  # sample 0: nothing to learn from yet
            # Algs. 1-3 on sample j; u: the thrust over the step that produced it,
            # applied or commanded (estimator_thrust).
            d_hat = in_use(est.step(sample(z, z_dot, z_ddot, ref, u if applied else u_cmd,
                                           m, lam)))
        commands = [commands[1], command]
        observer.tick(k, ref, command, d_hat)


class _Recorder:
    """Observer keeping every sample and tick: the whole time series."""

    def __init__(self, grid: Grid, batch: Optional[int]):
        def buf(n, shape=()):
            # One vehicle: a list of floats (numpy scalars are slower); a batch: one array.
            return [0.0] * n if batch is None else np.empty((n,) + shape)

        lanes = () if batch is None else (batch,)
        self.samples = {n: buf(grid.n_samples, lanes) for n in ('z', 'z_dot', 'z_ddot', 'd')}
        self.ticks = {n: buf(grid.n_ticks, lanes) for n in ('u', 'd_hat')}
        self.ticks.update({n: buf(grid.n_ticks) for n in ('z_d', 'z_dot_d', 'z_ddot_d')})

    def sample(self, j, pl, reported):
        s = self.samples
        s['z'][j], s['z_dot'][j], s['z_ddot'][j] = reported
        s['d'][j] = pl.disturbance

    def tick(self, k, ref, u, d_hat):
        t = self.ticks
        t['z_d'][k], t['z_dot_d'][k], t['z_ddot_d'][k] = ref
        t['u'][k], t['d_hat'][k] = u, d_hat


def simulate(values: Mapping[str, Any], kind: Optional[str] = None, seeds=None
             ) -> SimulationResult:
    """
    Run one scenario with controller ``kind`` and return its time series.

    Parameters
    ----------
    values : mapping
        Scenario parameters (see :mod:`.params`), e.g. from ``load_scenario``.
    kind : str, optional
        A name of core/controllers.py (default: the law and estimator of ``values``).
    seeds : array of int, optional
        None runs one vehicle with ``values['seed']`` on floats; an array of
        seeds runs that many independent vehicles at once, vectorized.

    Returns
    -------
    SimulationResult
        Series of shape (n,), or (n, B) for B seeds.

    Examples
    --------
    Two seconds of conventional FL: 400 control ticks at 200 Hz.

    >>> import numpy as np
    >>> from rov_depth_control.core.params import load_scenario
    >>> values = load_scenario(None, {'duration': 2.0})
    >>> res = simulate(values, 'none')
    >>> res.kind, res.u.shape, int(res.t_ns[1] - res.t_ns[0])  # tick period [ns]
    ('none', (400,), 5000000)

    Three seeds at once; each column is that seed's single run, bit for bit:

    >>> batch = simulate(values, 'none', seeds=np.array([1, 2, 3]))
    >>> batch.u.shape
    (400, 3)
    >>> bool(np.array_equal(batch.u[:, 0], simulate(dict(values, seed=1), 'none').u))
    True

    """
    values = controllers.configure(values, kind) if kind else dict(values)
    grid = Grid(values)
    rec = _Recorder(grid, None if seeds is None else len(seeds))
    closed_loop(values, seeds, rec)
    s, t = ({n: np.asarray(x, dtype=float) for n, x in d.items()}
            for d in (rec.samples, rec.ticks))
    if seeds is not None:  # every series of a batch has the trailing axis B
        for n in ('z_d', 'z_dot_d', 'z_ddot_d'):
            t[n] = np.repeat(t[n][:, None], len(seeds), axis=1)
    name = controllers.name_of(values)
    return SimulationResult(name, np.arange(grid.n_samples, dtype=np.int64) * grid.t_p,
                            s['z'], s['z_dot'], s['z_ddot'], s['d'],
                            np.arange(grid.n_ticks, dtype=np.int64) * grid.t_c,
                            t['z_d'], t['z_dot_d'], t['z_ddot_d'], t['u'], t['d_hat'], values)
