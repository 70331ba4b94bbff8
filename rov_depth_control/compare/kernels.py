"""
The compiled engine's numba kernels: the core's closed loop and running metrics per seed.

:mod:`.compiled` packs a chunk's scalars into one record (:data:`RUN`, named
fields) and calls :func:`fly_block` once per block of control ticks. Per
plant step: the thrusters and RK4 of every seed (:func:`_plant`), the
sensors (:func:`read`); per control tick: the law (:func:`_law`), the
estimator (:func:`.kernel_estimators.estimate`), the metrics
(:func:`.metrics.tick`, the numpy engine's too). The law and the estimator
are the core's own classes' methods, run on groups of seeds as vector code
(:mod:`.lanes`); the
thrusters (dead zone, saturation, response), F_ext's sum, RK4 and the g-h-k
filter's step are the core's functions, compiled (:mod:`.jit`). What is
written here is their order per seed and sample and the sensors' delay line,
in the core's operations and order (no fused multiply-add: numba emits none
without fastmath), so a chunk gives the numpy engine's bits.
"""

from __future__ import annotations

import numpy as np

from .jit import dead_zone, force_sum, inline, jit, NS_F, quantize, rk4, saturate
from .jit import ghk_step, thrust_curve, thruster_response
from .kernel_estimators import estimate
from .lanes import ESTIMATOR_IDS, LAW_IDS, law_step, padded, WIDTH
from .metrics import tick as metrics_tick

LAWS = LAW_IDS
ESTIMATORS = ESTIMATOR_IDS
# The kernels' per-seed state, one row each of a (len(STATE), B) array; the kernels
# index the rows by these positions. With exact sensors the law and the estimator
# read z, z_dot, z_ddot themselves, not the rep_ rows (_reported).
STATE = ('z', 'z_dot', 'z_ddot', 'command', 'thrust', 'u_cmd', 'cmd_k2', 'cmd_k1',
         'd_hat', 'rep_z', 'rep_z_dot', 'rep_z_ddot', 'f_x', 'f_v', 'f_a', 'f_started',
         'law_integral', 'law_last_error', 'u_last', 'thrust_last', 'conv_sum', 'conv_count')
# The per-seed floats of a chunk's vehicles (variations.vehicle), one row each of `lanes`,
# and their latencies in plant samples, one row each of `delays` (ints).
LANES = ('mass', 'drag', 'external_force', 'accelerometer_bias', 'reverse_ratio')
DELAYS = ('imu', 'depth', 'command')
# What the kernels read of a chunk besides its arrays, by name: one record (compiled._run).
_RUN_INTS = ('law_id', 'est_id', 't_p', 't_c', 'every', 'conversions', 'spacing',
             'delay',  # the sensors' longest latency (their delay line: delay + 1 slots)
             'uniform_delay',  # 1: every seed's IMU and depth latency are `delay`
             'command_slots',  # the command line's slots (its longest latency + 1)
             'curved', 'applied', 'n_w', 'window', 'has_bias', 'has_accel_noise', 'quantized',
             'count',  # the estimator's steps so far (the pseudoinverse's window slot)
             'length',  # the estimator's RUN_LENGTH (lanes.estimator_step)
             'trace_on', 'n_settle', 'n_recover')
_RUN_FLOATS = ('dt', 'mass', 'lam', 'thrust_limit', 'deadband', 'limit_p', 'gain_p', 'max_step',
               'curve', 'resolution', 'g', 'h', 'k', 'period', 'settle_tol', 'recover_tol')
RUN = np.dtype([(n, np.int64) for n in _RUN_INTS] + [(n, np.float64) for n in _RUN_FLOATS])


@jit
def fly_block(k0, k1, j, run, lanes, delays, ticks, tick_flags, timed, state, ring, commands,
              weights, rows, normal, sums, last_out, peaks, noise_p, noise_a, noise_s, off,
              law_record, law_state, record, centers, q_pow, r_limits, reg, est_state, trace):
    """Fly ticks k0 .. k1-1 of every seed from plant sample j; return the new j (or -1)."""
    p = run[0]
    law_id, est_id, t_p, t_c = p.law_id, p.est_id, p.t_p, p.t_c
    applied, n_w, window = p.applied, p.n_w, p.window
    count, length, trace_on, n_settle = p.count, p.length, p.trace_on, p.n_settle
    dt, m, lam, limit = p.dt, p.mass, p.lam, p.thrust_limit
    deadband, limit_p, gain_p, max_step = p.deadband, p.limit_p, p.gain_p, p.max_step
    settle_tol, recover_tol = p.settle_tol, p.recover_tol
    curved, curve, n_c = p.curved, p.curve, p.command_slots
    mass, drag, ext, reverse = lanes[0], lanes[1], lanes[2], lanes[4]
    d_c = delays[2]
    n_lanes = state.shape[1]
    delayed = np.zeros(n_lanes)  # the commands reaching the thrusters (a command latency)
    n_pad = padded(n_lanes)  # the estimators' arrays: whole groups of seeds
    inputs = np.zeros((4, n_pad))  # the estimator's sample: z, z_dot, z_ddot, thrust
    scratch = np.zeros((2, n_pad))
    reference = np.zeros(3)  # z_d, z_dot_d, z_ddot_d of the tick
    law_inputs = np.zeros((4, n_pad))  # the law's: z, z_dot, z_ddot, d_hat
    law_out = np.zeros(n_pad)
    model = np.array([m, lam])
    S = state
    rep = _reported(p)  # the rows of what the sensors report
    c_m = drag / mass  # update()'s c/m, the same quotient every step
    for k in range(k0, k1):
        tk = k * t_c
        while (j + 1) * t_p <= tk:
            # ZOH: the command of tick k-2 (row 6) or k-1 (row 7)
            cmd = S[6 + (j * t_p) // t_c - k + 2]
            u_in = cmd
            if n_c > 1:  # Plant's command line: step j's command, out d_c steps later
                slot = j % n_c
                for b in range(n_lanes):
                    commands[slot, b] = cmd[b]
                    delayed[b] = commands[_behind(slot, d_c[b], n_c), b]  # zeros before
                u_in = delayed
            _plant(S, cmd, u_in, noise_p[j - off[0]], ext, timed[0, j], timed[1, j], mass, c_m,
                   dt, deadband, limit_p, gain_p, max_step, curved, curve, reverse)
            j += 1
            if rep != 0:  # exact sensors: nothing to read (_reported)
                read(j, S, ring, run, lanes, delays, noise_a, noise_s, off)
        # Control tick k: the law on what the sensors report (core/law.py), then the
        # estimator on sample j (Algs. 1-3) once a step is behind it; a seed's command
        # uses the d_hat of the tick before, so all laws may run before all estimators.
        rz = ticks[0, k]
        _law(law_id, k, S, rep, ticks, law_inputs, reference, law_record, law_state, law_out)
        if j >= 1 and not estimate(est_id, S, rep, reference, model, applied, weights, rows,
                                   count, window, n_w, length, inputs, scratch, normal, record,
                                   centers, q_pow, r_limits, reg, est_state):
            return -1  # a non-finite solve: the numpy engine's fallback is needed
        S[6, :] = S[7]
        S[7, :] = S[3]
        metrics_tick(k, S[7], S[0], rz, sums, last_out, peaks, tick_flags, limit, settle_tol,
                     recover_tol, n_settle, t_c / NS_F, S[18], S[4], S[19])
        if j >= 1:
            count += 1
        if trace_on:  # seed 0's true d = c z_dot|z_dot| - F_ext(t_j) (plant.disturbance)
            f = force_sum(ext[0], timed[0, j], timed[1, j])
            v = S[1, 0]
            trace[0, k] = S[0, 0]
            trace[1, k] = S[7, 0]
            trace[2, k] = drag[0] * v * abs(v) - f
            trace[3, k] = S[8, 0]
    p.count = count
    return j


@inline
def _law(law_id, k, S, rep, ticks, inputs, reference, record, law_state, out):
    """Write the law's command of every seed at tick k: its own control() (lanes.law_step)."""
    n_lanes = S.shape[1]
    for b in range(n_lanes):
        inputs[0, b], inputs[1, b], inputs[2, b] = S[rep, b], S[rep + 1, b], S[rep + 2, b]
        inputs[3, b] = S[8, b]
    reference[0], reference[1], reference[2] = ticks[0, k], ticks[1, k], ticks[2, k]
    for b in range(0, inputs.shape[1], WIDTH):
        law_step(law_id, k, inputs, reference, record, law_state, out, b)
    for b in range(n_lanes):
        S[3, b] = out[b]


@jit
def _plant(S, cmd, u_in, w, ext, payload, wave, mass, c_m, dt, deadband, limit, gain, max_step,
           curved, curve, reverse):
    """Plant.step of every seed: the thrusters, then update()'s RK4 with F_ext and the noise."""
    if deadband == 0.0 and gain == 1.0 and max_step == 0.0 and not curved:
        # Saturation only: the leaner loop.
        for b in range(S.shape[1]):
            _plant_seed(S, b, cmd[b], saturate(u_in[b], limit), w, ext, payload, wave, mass,
                        c_m, dt)
    else:
        for b in range(S.shape[1]):
            # Plant.step's thrusters: dead zone, saturation, curve, lag and rate limit.
            u = saturate(dead_zone(u_in[b], deadband) if deadband != 0.0 else u_in[b], limit)
            if curved:
                u = thrust_curve(u, curve, reverse[b], limit)
            u = thruster_response(S[4, b], u, gain, max_step)
            _plant_seed(S, b, cmd[b], u, w, ext, payload, wave, mass, c_m, dt)


@inline
def _plant_seed(S, b, u_cmd, u, w, ext, payload, wave, mass, c_m, dt):
    """Seed b's plant step with the thrust u of its command u_cmd."""
    S[4, b] = u
    S[5, b] = u_cmd
    f = force_sum(ext[b], payload, wave)
    S[0, b], S[1, b], S[2, b] = rk4(S[0, b], S[1, b], (u + f) / mass[b] + w[b], c_m[b], dt)


@inline
def _reported(p):
    """Return the first of the state rows the sensors report: 0 (z, z_dot, z_ddot) if exact."""
    exact = (p.every == 0 and p.delay == 0
             and not (p.has_bias or p.has_accel_noise or p.quantized))
    return 0 if exact else 9


@jit
def read(j, S, ring, run, lanes, delays, noise_a, noise_s, off):
    """DepthSensor.read of sample j into the reported rows (core/sensors.py)."""
    p = run[0]
    every, delay, has_bias, has_accel = p.every, p.delay, p.has_bias, p.has_accel_noise
    conversions, spacing = p.conversions, p.spacing
    bias, resolution, resolution_on = lanes[3], p.resolution, p.quantized
    g_g, g_h, g_k, t = p.g, p.h, p.k, p.period
    if _reported(p) == 0:
        return  # the paper's sensors: the law and the estimator read the state itself
    # Each step is one branch-free pass over the seeds (selects, not branches), so
    # that each vectorizes. What is measured now goes to the delay line's slot for
    # sample j, what is reported comes from the slot of sample j - delay.
    now = ring[j % (delay + 1)]
    mz, mv, ma = now[0], now[1], now[2]
    z_, v_, a_ = S[0], S[1], S[2]
    if every == 0:
        for b in range(S.shape[1]):
            mz[b] = quantize(z_[b], resolution) if resolution_on else z_[b]
            mv[b] = v_[b]
    else:
        f_x, f_v, f_a, started = S[12], S[13], S[14], S[15]
        if conversions == 1:
            if j % every == 0:  # a pressure sample: the g-h-k filter's step
                noise = noise_s[j // every - off[2]]
                for b in range(S.shape[1]):
                    y = z_[b] + noise[b]
                    if resolution_on:
                        y = quantize(y, resolution)
                    _filter(f_x, f_v, f_a, started, b, y, t, g_g, g_h, g_k)
        elif j % spacing == 0:  # a conversion (DepthSensor._convert); a reading their mean
            noise = noise_s[j // spacing - off[2]]
            total, count = S[20], S[21]
            for b in range(S.shape[1]):
                y = z_[b] + noise[b]
                total[b] = total[b] + (quantize(y, resolution) if resolution_on else y)
                count[b] = count[b] + 1.0
            if j % every == 0:
                for b in range(S.shape[1]):
                    _filter(f_x, f_v, f_a, started, b, total[b] / count[b], t, g_g, g_h, g_k)
                    total[b] = 0.0
                    count[b] = 0.0
        for b in range(S.shape[1]):
            mz[b] = f_x[b]
            mv[b] = f_v[b]
    for b in range(S.shape[1]):
        ma[b] = a_[b] + bias[b] if has_bias else a_[b]
    if has_accel:
        noise = noise_a[j - off[1]]
        for b in range(S.shape[1]):
            ma[b] = ma[b] + noise[b]
    n = delay + 1
    if p.uniform_delay:
        old = ring[max(0, j - delay) % n]
        S[9, :] = old[0]
        S[10, :] = old[1]
        S[11, :] = old[2]
    else:  # _DelayLine per seed: the depth's (z, z_dot) D_z samples old, the IMU's D_a
        d_a, d_z = delays[0], delays[1]
        slot = j % n
        for b in range(S.shape[1]):
            # Sample max(0, j - D)'s slot: sample 0's until j reaches D.
            s_z = _behind(slot, d_z[b], n) if j >= d_z[b] else 0
            s_a = _behind(slot, d_a[b], n) if j >= d_a[b] else 0
            S[9, b] = ring[s_z, 0, b]
            S[10, b] = ring[s_z, 1, b]
            S[11, b] = ring[s_a, 2, b]


@inline
def _behind(slot, d, n):
    """Return the slot d before ``slot`` in a ring of n (0 <= d < n): (slot - d) mod n."""
    # A select, not the modulo's division: once per seed and plant step.
    k = slot - d
    return k + n if k < 0 else k


@inline
def _filter(f_x, f_v, f_a, started, b, y, t, g, h, k):
    """DepthSensor._update of seed b's reading y: the g-h-k filter's step, at rest first."""
    x, v, a = ghk_step(f_x[b], f_v[b], f_a[b], y, t, g, h, k)
    first = started[b] == 0.0
    f_x[b] = y if first else x
    f_v[b] = 0.0 if first else v
    f_a[b] = 0.0 if first else a
    started[b] = 1.0


@jit
def standard_normals(generator, out):
    """Fill out with generator.standard_normal() draws: numpy's very numbers, compiled."""
    for i in range(out.shape[0]):
        out[i] = generator.standard_normal()


@jit
def transpose_scaled(rows, std, out, first):
    """out[j, first + s] = rows[s, j] * std: seeds' rows of draws laid out by sample."""
    n_seeds, n = rows.shape
    for j0 in range(0, n, 64):  # 64 samples of every seed at a time: cache lines reused
        j1 = min(j0 + 64, n)
        for s in range(n_seeds):
            row = rows[s]
            for j in range(j0, j1):
                out[j, first + s] = row[j] * std
