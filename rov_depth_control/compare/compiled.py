"""
The comparison's closed loop compiled: :func:`run_chunk`, engine.run_chunk's result, faster.

The loop of :func:`~rov_depth_control.core.simulation.closed_loop` with the
metrics of :class:`~.engine.MetricsObserver`, as numba kernels over a chunk's
seeds: per plant step the thrusters and RK4 of every seed, per control tick
the law, the estimator and the metrics of every seed. It repeats the core's
operations in the core's order (no fused multiply-add: numba emits none
without fastmath), so a chunk gives the numpy engine's numbers bit for bit;
test_compare_compiled checks every scenario and controller. What the core
computes once per run or per instant (the reference, F_ext's timed part,
gains, tables, each seed's vehicle and initial state, the final metrics)
still comes from the core and the observer: the kernels only hold what is
per seed and per step.

The noise is the core's own: each stream of each seed drawn by numpy's
generator (plant.NoiseSource's seeding), so a seed's numbers do not depend
on the chunk, the block or the worker. A worker keeps the last chunk's draws
per stream (:class:`_Streams`) for the scenario's next controller; the
processes of a local run draw each stream once between them
(:mod:`.shared_draws`).

The kernels are :mod:`.kernels`'; the first use on a machine compiles them
(about 35 s), a process's first chunk after that loads them from numba's
cache (about 0.8 s with numba's import).
"""

from __future__ import annotations

import hashlib
import resource
import time
from typing import Any, Dict, Mapping, Tuple

import numpy as np

from . import engine, metrics, shared_draws
from .kernels import (ESTIMATORS, fly_block, LAWS, read, RUN, standard_normals, STATE,
                      transpose_scaled)
from .lanes import LAW_STATE_ROWS, MAX_LENGTH, MAX_UNKNOWNS, padded, STATE_ROWS, TABLES
from .subset import sized
from .tasks import ChunkResult, ChunkTask
from ..core import (estimators, law, plant, schedule, sensors, training,
                    trajectory, variations)
from ..core.elementwise import run_values
from ..core.simulation import Grid, NS

# Control ticks per kernel call: each stream's block is then ~1 MB per 100 seeds.
BLOCK_TICKS = 500
# Seeds whose noise is drawn (row by row) before it is laid out by sample: 10 MB for 40 s.
_DRAW_SEEDS = 64


class _Streams:
    """
    One noise stream of a chunk's seeds, as plant.NoiseSource draws it, handed out in blocks.

    The whole run's draws are made at once and kept, the last per stream id, in
    this process: the next chunk of the same seeds and stream (another controller
    of the scenario: compare orders its tasks so) takes them instead of drawing
    them again. Memory: seeds x samples per stream, bounded by the chunk.
    """

    _kept: Dict[int, Tuple[Any, np.ndarray]] = {}

    def __init__(self, seeds: np.ndarray, std: float, stream: int, total: int):
        self.std = float(std)
        self.next = 0  # index of the first sample not handed out yet
        self.block = np.zeros((0, len(seeds)))
        self.offset = 0
        self.draws = None
        if not self.std:
            return
        key = (tuple(int(s) for s in seeds), self.std, total)
        kept = self._kept.get(stream)
        if kept is not None and kept[0] == key:
            self.draws = kept[1]
            return
        last = self._kept.pop(stream, None)
        if last is not None:
            shared_draws.release(_name(*last[0], stream))
            del last  # freed before the next is drawn
        self.draws = _drawn(seeds, self.std, stream, total, _name(*key, stream))
        self._kept[stream] = (key, self.draws)

    def upto(self, end: int) -> None:
        """Hold the samples [next, end) as the block the kernel reads, (samples, seeds)."""
        if self.draws is not None:
            self.block = self.draws[self.next:end]
        self.offset, self.next = self.next, max(self.next, end)


def _name(seeds: Tuple[int, ...], std: float, total: int, stream: int) -> str:
    """Return the shared file's name of a stream's draws (:mod:`.shared_draws`)."""
    key = repr((seeds, std, total, stream)).encode()
    return f'noise-{hashlib.sha256(key).hexdigest()[:32]}'


def _drawn(seeds: np.ndarray, std: float, stream: int, total: int, name: str) -> np.ndarray:
    """Return ``total`` draws of the stream per seed, times std: (samples, seeds)."""
    rows = np.empty((min(len(seeds), _DRAW_SEEDS), total))

    def draw_part(part: int, draws: np.ndarray) -> None:
        s0 = part * _DRAW_SEEDS
        block = seeds[s0:s0 + _DRAW_SEEDS]
        for s, row in zip(block, rows):
            standard_normals(plant.noise_generator(s, stream), row)
        transpose_scaled(rows[:len(block)], std, draws, s0)

    shape, n_parts = (total, len(seeds)), -(-len(seeds) // _DRAW_SEEDS)
    # The run's other processes draw the same stream now or soon: the parts are shared.
    draws = shared_draws.made(name, shape, n_parts, draw_part)
    if draws is None:  # this process alone
        draws = np.empty(shape)
        for part in range(n_parts):
            draw_part(part, draws)
    return draws


def _packed(values: Mapping[str, Any], batch: int) -> Tuple[np.ndarray, Dict]:
    """Return the kernels' record (RUN) and the estimator's and law's, from the core's objects."""
    grid = Grid(values)
    pp = plant.PlantParams.from_values(values)
    sensor = sensors.DepthSensor(values, 0)  # its constants (its noise is _Streams')
    est = estimators.make_estimator(values['estimator'], values, batch)
    control = law.make_law(values, batch)
    n_w = est.n_weights
    run = np.zeros(1, RUN)  # the kernels' scalars by name
    r = run[0]
    r['dt'], r['mass'], r['lam'] = grid.dt, values['mass'], values['lambda']
    r['thrust_limit'], r['limit_p'] = values['thrust_limit'], pp.thrust_limit
    r['deadband'], r['gain_p'] = pp.thruster_deadband, plant.thruster_gain(pp, grid.dt)
    r['max_step'] = pp.thruster_rate_limit * grid.dt
    r['resolution'] = sensor.resolution
    if not sensor.exact:
        r['g'], r['h'], r['k'], r['period'] = sensor.g, sensor.h, sensor.k, sensor.period
        r['every'], r['conversions'] = sensor.every, sensor.conversions
        r['spacing'] = sensor.every // sensor.conversions  # DepthSensor's conversions apart
    r['settle_tol'], r['recover_tol'] = engine.SETTLE_TOLERANCE, engine.RECOVERY_TOLERANCE
    r['law_id'], r['est_id'] = LAWS[control.name], ESTIMATORS[est.kind]
    r['t_p'], r['t_c'] = grid.t_p, grid.t_c
    r['applied'] = training.uses_applied_thrust(values)
    r['n_w'], r['window'] = n_w, getattr(est, 'window', 1)
    r['length'] = _length(est)
    r['has_accel_noise'] = float(values['accelerometer_noise']) != 0.0
    r['quantized'] = sensor.resolution != 0.0
    floats, names = run_values(type(est))
    record = np.zeros(1, RECORD)  # the estimator's floats by name (RUN_VALUES)
    for name in floats:
        record[name] = getattr(est, name)
    tables = {name: np.asarray(getattr(est, name) if name in names else [0.0], dtype=float)
              for name in TABLES}
    tables['regularizer'] = np.asarray(getattr(est, 'regularizer', np.zeros((n_w, n_w))),
                                       dtype=float)
    tables['record'] = record
    law_record = np.zeros(1, LAW_RECORD)  # the law's floats by name
    for name in run_values(type(control))[0]:
        law_record[name] = getattr(control, name)
    tables['law_record'] = law_record
    return run, tables


# The estimators' floats (RUN_VALUES), one field each: the record the kernel reads them from.
RECORD = np.dtype([(name, np.float64) for name in dict.fromkeys(
    n for kind in ESTIMATORS for n in run_values(estimators.registry()[kind])[0])])
# The laws' floats (RUN_VALUES), likewise.
LAW_RECORD = np.dtype([(name, np.float64) for name in dict.fromkeys(
    n for cls in law.LAWS.values() for n in run_values(cls)[0])])


# name -> (key, value) of the last one made in this process (_remembered).
_LAST: Dict[str, Tuple[Any, Any]] = {}


def _remembered(name: str, key, make):
    """Return make(), or the last one made under ``name`` if it was for an equal key."""
    # A worker flies a scenario's cells one after another (compare orders them so):
    # what depends on the scenario and the seeds only is made once for all of them.
    kept = _LAST.get(name)
    if kept is not None and kept[0] == key:
        return kept[1]
    value = make()
    _LAST[name] = (key, value)
    return value


def _references(tp_, grid: Grid) -> np.ndarray:
    """Return z_d, z_dot_d, z_ddot_d at every control tick, (3, n_ticks)."""
    return np.ascontiguousarray(np.array(
        [trajectory.reference(k * grid.t_c / NS, tp_) for k in range(grid.n_ticks)]).T)


def _timed_force(pp, grid: Grid) -> np.ndarray:
    """Return F_ext's timed parts at every plant sample: the payload's, the waves' [N]."""
    timed = np.zeros((2, grid.n_samples))
    for j in range(grid.n_samples):
        t = j * grid.dt
        timed[0, j] = plant.payload_force(t, pp)
        timed[1, j] = plant.wave_force(t, pp)
    return timed


def _length(est) -> int:
    """Return the estimator's RUN_LENGTH (INDI's delay in ticks), 0 if it has none."""
    name = getattr(type(est), 'RUN_LENGTH', None)
    return int(getattr(est, name)) if name else 0


def supported(values: Mapping[str, Any]) -> bool:
    """Whether the kernel flies this scenario's law and estimator (it flies every world)."""
    kind = values['estimator']
    if values['law'] not in LAWS or kind not in ESTIMATORS:
        return False
    cls = estimators.registry()[kind]
    if not (sized(cls) or kind == 'rbf_pinv' or getattr(cls, 'RUN_LENGTH', None)):
        return True
    est = estimators.make_estimator(kind, values)
    return est.n_weights <= MAX_UNKNOWNS and _length(est) <= MAX_LENGTH


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Fly the seeds of ``task``: engine.run_chunk's result, from the compiled loop."""
    t0 = time.perf_counter()
    values = engine.chunk_values(task)
    seeds = np.asarray(task.seeds, dtype=np.int64)
    metrics = None
    if supported(values):
        metrics, trace, steps = fly(values, seeds, task.trace)
    if metrics is None:  # not the kernel's, or a solve needed the numpy engine's fallback
        result = engine.run_chunk(task)
    else:
        result = ChunkResult(task.scenario, task.controller, seeds, metrics, trace, steps,
                             time.perf_counter() - t0)
    # ru_maxrss is in KiB on Linux.
    return result._replace(peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def fly(values: Mapping[str, Any], seeds: np.ndarray, keep_trace: bool):
    """(metrics, trace, plant steps) of ``values`` on ``seeds``; metrics None: refused."""
    B = len(seeds)
    grid = Grid(values)
    run, tables = _packed(values, B)
    r = run[0]
    draws = _remembered('draws', tuple(seeds.tolist()), lambda: variations.unit_draws(seeds))
    world = variations.vehicle(values, seeds, draws)
    pp = plant.PlantParams.from_values(world)
    lanes = np.stack([np.broadcast_to(np.asarray(x, dtype=float), (B,))
                      for x in (pp.mass, pp.drag_coefficient, pp.external_force,
                                world['accelerometer_bias'], pp.thruster_reverse_ratio)])
    # The seeds' latencies (the sensors' and the command's), in plant samples.
    delays = np.stack([np.broadcast_to(np.asarray(x, dtype=np.int64), (B,))
                       for x in (*sensors.delays(world), plant.command_delay_steps(pp, grid.dt))])
    r['has_bias'] = bool(np.any(lanes[3] != 0.0))
    r['delay'] = int(delays[:2].max())
    r['uniform_delay'] = bool(np.all(delays[:2] == r['delay']))
    r['command_slots'] = int(delays[2].max()) + 1
    r['curve'] = pp.thruster_curve
    r['curved'] = bool(pp.thruster_curve) or bool(np.any(lanes[4] != 1.0))
    n_ticks, n_samples = grid.n_ticks, grid.n_samples
    t_c_s = grid.t_c / NS
    tp_ = trajectory.TrajectoryParams.from_values(values)
    ticks = _remembered('ticks', (tp_, grid.t_c, n_ticks), lambda: _references(tp_, grid))
    events = tp_.events()
    steps = engine.disturbance_steps(values)
    flags = _remembered('flags', (events, steps, grid.t_c, n_ticks), lambda: metrics.tick_flags(
        events, steps, engine.SETTLE_WINDOW, t_c_s, n_ticks))
    obs = engine.MetricsObserver(values, B, keep_trace, flags)
    timed = _remembered('timed', (pp.payload_force, pp.payload_pickup_time, pp.payload_drop_time,
                                  pp.wave_force_amplitude, pp.wave_period, grid.dt, n_samples),
                        lambda: _timed_force(pp, grid))
    state = np.zeros((len(STATE), B))
    # Plant.__init__'s state: at rest on its initial depth and velocity, unactuated.
    state[0], state[1] = values['initial_depth'], values['initial_velocity']
    state[2] = plant.acceleration(state[1], 0.0, pp)
    n_w, window, delay = int(r['n_w']), int(r['window']), int(r['delay'])
    ring = np.zeros((delay + 1, 3, B))  # the sensors' delay line: (slot, z/z_dot/z_ddot, seed)
    commands = np.zeros((int(r['command_slots']), B))  # the command line: (slot, seed)
    weights = np.zeros((n_w, padded(B)))  # whole groups of seeds (lanes.pinv_step)
    pinv = r['est_id'] == ESTIMATORS['rbf_pinv']
    lanes_p = padded(B)  # whole groups of seeds (lanes.pinv_step)
    rows = np.zeros((window, n_w + 1, lanes_p) if pinv else (1, 1, 1))
    normal = np.zeros((n_w, n_w + 1, lanes_p) if pinv else (1, 1, 1))  # the window's sums
    law_state = np.zeros((LAW_STATE_ROWS, lanes_p))  # the law's RUN_STATE (lanes.law_step)
    est_state = np.zeros((STATE_ROWS, lanes_p))  # the estimator's (lanes.estimator_step)
    n_settle, n_recover = len(obs.events), len(obs.recovery.events)
    r['trace_on'], r['n_settle'], r['n_recover'] = keep_trace, n_settle, n_recover
    trace = np.zeros((4, n_ticks if keep_trace else 0))
    # The pressure sensor draws once per conversion (one per reading without averaging).
    every = int(r['every']) if int(r['conversions']) <= 1 else int(r['spacing'])
    streams = [_Streams(seeds, pp.noise_std, 0, n_samples - 1),
               _Streams(seeds, float(values['accelerometer_noise']),
                        sensors.ACCELEROMETER_STREAM, n_samples),
               _Streams(seeds, float(values['depth_sensor_noise']) if every else 0.0,
                        sensors.PRESSURE_STREAM, (n_samples - 1) // every + 1 if every else 0)]
    off = np.zeros(3, dtype=np.int64)

    def draw(last_step: int, last_sample: int):
        streams[0].upto(last_step)
        streams[1].upto(last_sample + 1)
        streams[2].upto(last_sample // every + 1 if every else 0)
        off[:] = [s.offset for s in streams]

    draw(0, 0)  # sample 0's reading
    read(0, state, ring, run, lanes, delays, streams[1].block, streams[2].block, off)
    j = 0
    for k0 in range(0, n_ticks, BLOCK_TICKS):
        k1 = min(n_ticks, k0 + BLOCK_TICKS)
        j_end = schedule.sample_for_tick(k1 - 1, grid.t_p, grid.t_c)
        draw(j_end, j_end)
        j = fly_block(k0, k1, j, run, lanes, delays, ticks, flags, timed, state, ring,
                      commands, weights, rows, normal, obs.sums, obs.last_out, obs.peaks,
                      streams[0].block, streams[1].block,
                      streams[2].block, off, tables['law_record'][0], law_state,
                      tables['record'][0], tables['centers'],
                      tables['q_pow'], tables['r_limits'], tables['regularizer'], est_state,
                      trace)
        if j < 0:
            return None, None, 0
    out_trace = None
    if keep_trace:
        t = np.arange(n_ticks) * t_c_s
        out_trace = {'t': t, 'z': trace[0], 'z_d': ticks[0].copy(), 'u': trace[1],
                     'd': trace[2], 'd_hat': trace[3]}
    return obs.metrics(float(values['thrust_limit'])), out_trace, B * n_samples
