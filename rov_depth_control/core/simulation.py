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
from .estimator_base import NoEstimator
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
    computed at tick k (applied at tick k+1); ``u`` is the commanded thrust,
    ``thrust`` (plant samples) what the thrusters applied over the step to
    each sample (0 at sample 0).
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
    thrust: Optional[np.ndarray] = None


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
    sensor = sensors.DepthSensor(world, seed)  # the seed's own bias and latencies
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
    reference, step, read = trajectory.reference, pl.step, sensor.read
    has_step_behind, sample = training.has_step_behind, training.sample
    observe_sample, observe_tick = observer.sample, observer.tick
    true_state = sensor.reports_true_state  # no call per sample then
    # The law never applies a non-finite estimate (conventional FL instead).
    in_use = modes.estimate_in_use if single else modes.estimates_in_use
    trains = not isinstance(est, NoEstimator)  # conventional FL: d_hat is 0 at every tick
    j = 0  # the latest plant sample
    for k in range(grid.n_ticks):
        tk = k * t_c
        # The steps to sample tk // t_p, the one tick k uses (schedule.sample_for_tick).
        for j in range(j + 1, tk // t_p + 1):
            # ZOH: the command of the latest tick at or before the step's start (k-1 or
            # k-2): schedule.tick_for_step(j - 1, t_p, t_c), inline.
            u_cmd = commands[((j - 1) * t_p) // t_c - k + 2]
            u = step(u_cmd)
            reported = ((pl.z, pl.z_dot, pl.z_ddot) if true_state
                        else read(j, pl.z, pl.z_dot, pl.z_ddot))
            observe_sample(j, pl, reported)
        ref = reference(tk / NS, tp_)
        z, z_dot, z_ddot = reported
        command = control(z, z_dot, ref, d_hat, z_ddot)
        if trains and has_step_behind(j * t_p, t_p):  # sample 0: nothing to learn from yet
            # Algs. 1-3 on sample j; u: the thrust over the step that produced it,
            # applied or commanded (estimator_thrust).
            d_hat = in_use(est.step(sample(z, z_dot, z_ddot, ref, u if applied else u_cmd,
                                           m, lam)))
        commands = [commands[1], command]
        observe_tick(k, ref, command, d_hat)


class _Recorder:
    """
    Observer keeping every sample and tick of one vehicle: the whole time series.

    Series are lists of floats (no tuples kept: the cyclic garbage collector
    would traverse every one), and the true d is computed once at the end
    (:meth:`series`) from the plant's true velocities: the same operations as
    per sample (Plant.disturbance), far fewer calls. The plant's params are
    those of the whole run (closed_loop never replaces them).
    """

    SAMPLES = ('z', 'z_dot', 'z_ddot', 'thrust')  # as reported; the applied thrust
    TICKS = ('z_d', 'z_dot_d', 'z_ddot_d', 'u', 'd_hat')

    def __init__(self, grid: Grid):
        self.z, self.z_dot, self.z_ddot, self.true_z_dot, self.thrust = (
            [0.0] * grid.n_samples for _ in range(5))
        self.z_d, self.z_dot_d, self.z_ddot_d, self.u, self.d_hat = (
            [0.0] * grid.n_ticks for _ in range(5))
        self.plant = None

    def sample(self, j, pl, reported):
        self.z[j], self.z_dot[j], self.z_ddot[j] = reported
        self.true_z_dot[j] = pl.z_dot
        self.thrust[j] = pl.thrust
        self.plant = pl

    def tick(self, k, ref, u, d_hat):
        self.z_d[k], self.z_dot_d[k], self.z_ddot_d[k] = ref
        self.u[k] = u
        self.d_hat[k] = d_hat

    def series(self):
        """Return ({name: samples}, {name: ticks}), each series a float array."""
        p, dt = self.plant.params, self.plant.dt
        if plant.constant_external_force(p) is None:  # F_ext(t): per sample
            d = [plant.disturbance(v, p, j * dt) for j, v in enumerate(self.true_z_dot)]
        else:  # element-wise: the same correctly rounded operations
            d = plant.disturbance(_array(self.true_z_dot), p)
        s = {n: _array(getattr(self, n)) for n in self.SAMPLES}
        s['d'] = np.asarray(d, dtype=float)
        return s, {n: _array(getattr(self, n)) for n in self.TICKS}


def _array(floats) -> np.ndarray:
    """Return a list of floats as an array (fromiter: a third faster than np.array)."""
    return np.fromiter(floats, float, len(floats))


class _BatchRecorder:
    """Observer keeping every sample and tick of a batch of vehicles, as arrays."""

    def __init__(self, grid: Grid, batch: int):
        self.batch = batch
        self.samples = {n: np.empty((grid.n_samples, batch))
                        for n in ('z', 'z_dot', 'z_ddot', 'd', 'thrust')}
        self.ticks = {n: np.empty((grid.n_ticks, batch)) for n in ('u', 'd_hat')}
        self.ticks.update({n: np.empty(grid.n_ticks) for n in ('z_d', 'z_dot_d', 'z_ddot_d')})

    def sample(self, j, pl, reported):
        s = self.samples
        s['z'][j], s['z_dot'][j], s['z_ddot'][j] = reported
        s['d'][j] = pl.disturbance
        s['thrust'][j] = pl.thrust

    def tick(self, k, ref, u, d_hat):
        t = self.ticks
        t['z_d'][k], t['z_dot_d'][k], t['z_ddot_d'][k] = ref
        t['u'][k], t['d_hat'][k] = u, d_hat

    def series(self):
        """Return ({name: samples}, {name: ticks}), every series with the trailing axis B."""
        t = dict(self.ticks)
        for n in ('z_d', 'z_dot_d', 'z_ddot_d'):
            t[n] = np.repeat(t[n][:, None], self.batch, axis=1)
        return self.samples, t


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
    rec = _Recorder(grid) if seeds is None else _BatchRecorder(grid, len(seeds))
    closed_loop(values, seeds, rec)
    s, t = rec.series()
    name = controllers.name_of(values)
    return SimulationResult(name, np.arange(grid.n_samples, dtype=np.int64) * grid.t_p,
                            s['z'], s['z_dot'], s['z_ddot'], s['d'],
                            np.arange(grid.n_ticks, dtype=np.int64) * grid.t_c,
                            t['z_d'], t['z_dot_d'], t['z_ddot_d'], t['u'], t['d_hat'], values,
                            s['thrust'])
