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
per stream (:class:`_Streams`) for the scenario's next controller.

Compiled code is cached on disk (numba's cache) under a directory named by
a hash of this file and the core's sources, so a change of either never
loads a stale kernel; the first use on a machine compiles (about 8 s), a
process's first chunk after that loads it (about 0.7 s with numba's import).
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
import time
from typing import Any, Dict, Mapping, Tuple

import numpy as np

from . import engine
from .tasks import ChunkResult, ChunkTask
from ..core import (estimators, fpmath, law, plant, schedule, sensors, training, trajectory,
                    variations)
from ..core.simulation import Grid, NS

# Control ticks per kernel call: each stream's block is then ~1 MB per 100 seeds.
BLOCK_TICKS = 500

_LAWS = {'feedback_linearization': 0, 'pid': 1, 'sliding_mode': 2, 'ardusub': 3}
_ESTIMATORS = {'none': 0, 'perceptron': 1, 'rbf_gd': 2, 'rbf_pinv': 3, 'exact_model': 4,
               'disturbance_observer': 5, 'indi': 6}
# The kernel's per-seed state, one row each of a (len(_STATE), B) array.
_STATE = ('z', 'z_dot', 'z_ddot', 'unused', 'thrust', 'u_cmd', 'cmd_k2', 'cmd_k1',
          'd_hat', 'rep_z', 'rep_z_dot', 'rep_z_ddot', 'f_x', 'f_v', 'f_a', 'f_started',
          'law_integral', 'law_last_error', 'u_last', 'command')
_S = {n: i for i, n in enumerate(_STATE)}
# Running metrics (MetricsObserver's arrays), one row each.
_SUMS = ('sum_e2', 'sum_u2', 'peak_e', 'peak_u', 'sum_abs_e', 'sum_settled_e2', 'sum_du2',
         'sum_power', 'saturated')


def _cache_dir() -> str:
    """Return a numba cache directory per version of the kernel and the core it repeats."""
    here = Path(__file__).resolve()
    digest = hashlib.sha256()
    for path in sorted([here, *(here.parent.parent / 'core').glob('*.py')]):
        digest.update(path.read_bytes())
    base = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
    return str(base / 'rov_depth_control' / 'numba' / digest.hexdigest()[:16])


os.environ.setdefault('NUMBA_CACHE_DIR', _cache_dir())
import numba  # noqa: E402, I100, I202  (after NUMBA_CACHE_DIR: numba reads it on import)

_jit = numba.njit(cache=True, nogil=True, error_model='numpy')
# Per-seed helpers are inlined into the kernel (a call would pass arrays with their
# reference counts, several times per seed and step).
_inline = numba.njit(cache=True, nogil=True, error_model='numpy', inline='always')
NS_F = float(NS)
_exp = _inline(fpmath.exp)
_rk4 = _inline(plant.rk4)
_quantize = _inline(sensors.quantize)


@_inline
def _max(a, b):
    """np.maximum: NaN if either is."""
    if a != a or b != b:
        return math.nan
    return a if a > b else b


@_inline
def _clip(x, lo, hi):
    """np.clip: NaN stays NaN."""
    return lo if x < lo else (hi if x > hi else x)


@_inline
def _thrusters(u, thrust, deadband, limit, gain, max_step):
    """Plant.step's thrusters on one seed: dead zone, saturation, lag and rate limit."""
    if deadband != 0.0:
        x = abs(u) - deadband
        if x < 0.0:
            x = 0.0
        u = -x if u < 0.0 else x
    u = _clip(u, -limit, limit)
    if gain != 1.0 or max_step != 0.0:
        step = u - thrust if gain == 1.0 else gain * (u - thrust)
        if max_step != 0.0 and abs(step) > max_step:
            u = thrust + _clip(step, -max_step, max_step)
        elif gain != 1.0:
            u = thrust + step
    return u


@_jit
def _kernel(k0, k1, j, ip, fp, lanes, ticks, tick_flags, timed, state, ring, weights, rows,
            sums, last_out, peaks, noise_p, noise_a, noise_s, off, centers, q_pow, r_limits,
            reg, trace):
    """Fly ticks k0 .. k1-1 of every seed from plant sample j; return the new j (or -1)."""
    law_id, est_id, t_p, t_c = ip[0], ip[1], ip[2], ip[3]
    applied, n_w, window, payload_on, wave_on = ip[6], ip[7], ip[8], ip[12], ip[13]
    count, trace_on, n_settle = ip[14], ip[15], ip[16]
    dt, m, lam, limit = fp[0], fp[1], fp[2], fp[3]
    deadband, limit_p, gain_p, max_step = fp[4], fp[5], fp[6], fp[7]
    payload, c0, c1, c2, c3, c4 = fp[14], fp[15], fp[16], fp[17], fp[18], fp[19]
    c5, c6, c7, c8, c9, c10 = fp[20], fp[21], fp[22], fp[23], fp[24], fp[25]
    w_limit, est_a, est_b, r_stop, rbf_k = fp[27], fp[28], fp[29], fp[30], fp[31]
    settle_tol, recover_tol = fp[32], fp[33]
    mass, drag, ext = lanes[0], lanes[1], lanes[2]
    n_lanes = state.shape[1]
    phi = np.empty((n_w, n_lanes))
    scratch = np.empty((8, n_lanes))
    normal = np.empty((n_w, n_w + 1, n_lanes) if est_id == 3 else (1, 1, 1))
    low = np.empty((n_w, n_w, n_lanes) if est_id == 3 else (1, 1, 1))
    S = state
    c_m = drag / mass  # update()'s c/m, the same quotient every step
    for k in range(k0, k1):
        tk = k * t_c
        while (j + 1) * t_p <= tk:
            # ZOH: the command of tick k-2 (row 6) or k-1 (row 7)
            cmd = S[6 + (j * t_p) // t_c - k + 2]
            f_t = 0.0  # F_ext's timed part at t_j, added as external_force adds it
            if payload_on and timed[0, j] != 0.0:
                f_t = payload
            _plant(S, cmd, noise_p[j - off[0]], ext, f_t, wave_on, timed[1, j], mass, c_m, dt,
                   deadband, limit_p, gain_p, max_step)
            j += 1
            _read(j, S, ring, fp, ip, noise_a, noise_s, off)
        # Control tick k: the law on what the sensors report (core/law.py), then the
        # estimator on sample j (Algs. 1-3) once a step is behind it; a seed's command
        # uses the d_hat of the tick before, so all laws may run before all estimators.
        rz, rzd, rzdd = ticks[0, k], ticks[1, k], ticks[2, k]
        _law(law_id, k, S, rz, rzd, rzdd, m, lam, limit, c0, c1, c2, c3, c4, c5, c6, c7, c8,
             c9, c10)
        if j >= 1 and not _estimate(est_id, S, rz, rzd, m, lam, applied, weights, rows, count,
                                    window, n_w, phi, scratch, normal, low, centers, q_pow,
                                    r_limits, reg, w_limit, est_a, est_b, r_stop, rbf_k):
            return -1  # a non-finite solve: the numpy engine's fallback is needed
        S[6, :] = S[7]
        S[7, :] = S[19]
        _metrics(k, S[7], S[0], rz, sums, last_out, peaks, tick_flags, limit, settle_tol,
                 recover_tol, n_settle, t_c / NS_F, S[18])
        if j >= 1 and est_id == 3:
            count += 1
        if trace_on:  # seed 0's true d = c z_dot|z_dot| - F_ext(t_j) (plant.disturbance)
            f = ext[0]
            if payload_on and timed[0, j] != 0.0:
                f = f + payload
            if wave_on:
                f = f + timed[1, j]
            v = S[1, 0]
            trace[0, k] = S[0, 0]
            trace[1, k] = S[7, 0]
            trace[2, k] = drag[0] * v * abs(v) - f
            trace[3, k] = S[8, 0]
    ip[14] = count
    return j


@_jit
def _law(law_id, k, S, rz, rzd, rzdd, m, lam, limit, c0, c1, c2, c3, c4, c5, c6, c7, c8, c9,
         c10):
    """Write the law's command of every seed at tick k (core/law.py, ardusub.py)."""
    z_row, zd_row, zdd_row, d_hat, out = S[9], S[10], S[11], S[8], S[19]
    integral_row, last_row = S[16], S[17]
    for b in range(S.shape[1]):
        z, z_dot = z_row[b], zd_row[b]
        e, e_dot = z - rz, z_dot - rzd
        if law_id == 0:  # Eq. 4
            u = m * (rzdd - 2.0 * lam * e_dot - lam * lam * e) + d_hat[b]
        elif law_id == 1:  # PID: c0 kd, c1 kp, c2 ki, c3 dt
            pd = m * rzdd - c0 * e_dot - c1 * e
            integral = integral_row[b] + c2 * c3 * e
            u = pd - integral
            if abs(u) > limit and e * u < 0.0:
                u = pd - integral_row[b]
            else:
                integral_row[b] = integral
        elif law_id == 2:  # sliding mode: c0 drag, c1 gain, c2 boundary
            s = e_dot + lam * e
            switching = c1 * _clip(s / c2, -1.0, 1.0)
            u = m * (rzdd - lam * e_dot) + c0 * z_dot * abs(z_dot) - switching
        else:  # ArduSub: c0 kp, c1 kv, c2 kpa, c3 kia, c4 kda, c5 imax, c6 up, c7 dn,
            # c8 accel_max, c9 dt, c10 accel_limit
            wanted = rzd + c0 * (rz - z)
            z_dot_t = _clip(wanted, -c6, c7)
            ff = rzdd if z_dot_t == wanted else 0.0
            z_ddot_t = _clip(ff + c1 * (z_dot_t - z_dot), -c8, c8)
            a_e = z_ddot_t - zdd_row[b]
            integral = _clip(integral_row[b] + c3 * c9 * a_e, -c5, c5)
            pd = c2 * a_e
            if c4 != 0.0 and k > 0:
                pd = pd + c4 * (a_e - last_row[b]) / c9
            last_row[b] = a_e
            a = pd + integral
            if abs(a) > c10 and a_e * a > 0.0:
                u = m * (pd + integral_row[b])
            else:
                integral_row[b] = integral
                u = m * a
        out[b] = u


@_jit
def _plant(S, cmd, w, ext, f_t, wave_on, wave, mass, c_m, dt, deadband, limit, gain, max_step):
    """Plant.step of every seed: the thrusters, then update()'s RK4 with F_ext and the noise."""
    z_, v_, a_, thrust, u_cmd_row = S[0], S[1], S[2], S[4], S[5]
    ideal = deadband == 0.0 and gain == 1.0 and max_step == 0.0
    for b in range(S.shape[1]):
        u_cmd = cmd[b]
        if ideal:  # saturation only: a loop without branches
            u = _clip(u_cmd, -limit, limit)
        else:
            u = _thrusters(u_cmd, thrust[b], deadband, limit, gain, max_step)
        thrust[b] = u
        u_cmd_row[b] = u_cmd
        f = ext[b]
        if f_t != 0.0:
            f = f + f_t
        if wave_on:
            f = f + wave
        z_[b], v_[b], a_[b] = _rk4(z_[b], v_[b], (u + f) / mass[b] + w[b], c_m[b], dt)


@_jit
def _read(j, S, ring, fp, ip, noise_a, noise_s, off):
    """DepthSensor.read of sample j into the reported rows (core/sensors.py)."""
    every, delay, has_bias, has_accel, resolution_on = ip[4], ip[5], ip[9], ip[10], ip[11]
    bias, resolution, g_g, g_h, g_k, g_t = fp[8], fp[9], fp[10], fp[11], fp[12], fp[13]
    if every == 0 and delay == 0 and not (has_bias or has_accel or resolution_on):
        S[9, :] = S[0]  # the paper's sensors: the state itself
        S[10, :] = S[1]
        S[11, :] = S[2]
        return
    for b in range(S.shape[1]):
        z, z_dot, z_ddot = S[0, b], S[1, b], S[2, b]
        if has_bias:
            z_ddot = z_ddot + bias
        if has_accel:
            z_ddot = z_ddot + noise_a[j - off[1], b]
        if every == 0:
            mz, mv = (_quantize(z, resolution) if resolution_on else z), z_dot
        else:
            if j % every == 0:
                y = z + noise_s[j // every - off[2], b]
                if resolution_on:
                    y = _quantize(y, resolution)
                if S[15, b] == 0.0:
                    S[12, b], S[13, b], S[14, b], S[15, b] = y, 0.0, 0.0, 1.0
                else:
                    x, v, a, t = S[12, b], S[13, b], S[14, b], g_t
                    xp = x + t * v + 0.5 * t * t * a
                    vp = v + t * a
                    r = y - xp
                    S[12, b] = xp + g_g * r
                    S[13, b] = vp + g_h / t * r
                    S[14, b] = a + 2.0 * g_k / (t * t) * r
            mz, mv = S[12, b], S[13, b]
        if delay == 0:
            S[9, b], S[10, b], S[11, b] = mz, mv, z_ddot
        else:
            slot = j % (delay + 1)
            ring[b, slot, 0], ring[b, slot, 1], ring[b, slot, 2] = mz, mv, z_ddot
            old = max(0, j - delay) % (delay + 1)
            S[9, b], S[10, b], S[11, b] = ring[b, old, 0], ring[b, old, 1], ring[b, old, 2]


@_jit
def _estimate(est_id, S, rz, rzd, m, lam, applied, weights, rows, count, window, n_w, phi,
              scratch, normal, low, centers, q_pow, r_limits, reg, w_limit, est_a, est_b,
              r_stop, rbf_k):
    """
    One estimator step of every seed (core/estimators.py, the batch path): the d_hat row.

    Loops run over the seeds innermost (weights (n, B), the window (N, n+1, B)), so
    the seeds' exps and solves interleave. Returns False where a Cholesky solution
    is not finite (the numpy engine's fallback is then needed).
    """
    n_lanes = S.shape[1]
    z_row, zd_row, zdd_row, d_hat_row = S[9], S[10], S[11], S[8]
    thrust = S[4] if applied else S[5]  # training.uses_applied_thrust
    sigma, target, total, ok, acc = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    for b in range(n_lanes):
        z, z_dot = z_row[b], zd_row[b]
        e, e_dot = z - rz, z_dot - rzd
        sg = e_dot + lam * e
        tg = thrust[b] - m * zdd_row[b]
        if est_id == 0:
            d_hat = 0.0
        elif est_id == 4:  # the exact drag model; est_a: c
            d_hat = est_a * z_dot * abs(z_dot)
        elif est_id == 6:  # INDI
            d_hat = tg if math.isfinite(z + z_dot + sg + tg) else math.nan
        else:
            sigma[b], target[b], total[b] = sg, tg, z + z_dot + sg + tg
            continue
        d_hat_row[b] = d_hat if math.isfinite(d_hat) else 0.0  # modes.estimates_in_use
    if est_id == 0 or est_id == 4 or est_id == 6:
        return True
    if est_id == 1:  # the perceptron's features (1, z, z_dot)
        phi[0, :] = 1.0
        phi[1, :] = z_row
        phi[2, :] = zd_row
    elif est_id == 5:
        phi[0, :] = 1.0
    else:  # Eq. 11 on sigma
        for i in range(n_w):
            c, p = centers[i], phi[i]
            for b in range(n_lanes):
                d = sigma[b] - c
                p[b] = _exp(rbf_k * d * d)
    for i in range(n_w):
        p = phi[i]
        for b in range(n_lanes):
            total[b] = total[b] + p[b]
    for b in range(n_lanes):
        if math.isfinite(total[b]):
            ok[b] = 1.0
        else:  # trained on as a zero sample: nothing changes (the batch's masking)
            ok[b] = 0.0
            target[b] = 0.0
            for i in range(n_w):
                phi[i, b] = 0.0
    if est_id == 5:  # the disturbance observer; est_a: its gain
        w = weights[0]
        for b in range(n_lanes):
            if ok[b] != 0.0:
                w[b] = w[b] + est_a * (target[b] - w[b])
    elif est_id == 3:
        if not _pinv_train(count, window, n_w, weights, rows, phi, target, normal, low, acc,
                           reg):
            return False
    else:  # the normalized inner loop of Algs. 1-2 in closed form; est_b: the least |x|^2
        norm2, fit = scratch[5], scratch[6]
        norm2[:] = 0.0
        fit[:] = 0.0
        for i in range(n_w):
            p, w = phi[i], weights[i]
            for b in range(n_lanes):
                norm2[b] = norm2[b] + p[b] * p[b]
                fit[b] = fit[b] + w[b] * p[b]
        for b in range(n_lanes):
            r0 = target[b] - fit[b]
            a = abs(r0)
            n = 0
            if a > r_stop:
                n = np.searchsorted(r_limits, a)
            if not (ok[b] != 0.0 and norm2[b] > est_b):
                n = 0
            fit[b] = (1.0 - q_pow[n]) * r0 / (norm2[b] if norm2[b] > est_b else est_b)
        for i in range(n_w):
            p, w = phi[i], weights[i]
            for b in range(n_lanes):
                w[b] = w[b] + fit[b] * p[b]
    d_hat = scratch[7]
    d_hat[:] = 0.0
    for i in range(n_w):
        p, w = phi[i], weights[i]
        for b in range(n_lanes):
            w[b] = _clip(w[b], -w_limit, w_limit)
            d_hat[b] = d_hat[b] + w[b] * p[b]
    for b in range(n_lanes):
        x = d_hat[b] if ok[b] != 0.0 else math.nan
        d_hat_row[b] = x if math.isfinite(x) else 0.0  # modes.estimates_in_use
    return True


@_jit
def _pinv_train(count, window, n_w, weights, rows, phi, target, normal, low, acc, reg):
    """Alg. 3 on every seed: normal equations in slot order, a Cholesky solve; False: NaN."""
    n_lanes = weights.shape[1]
    slot = count % window
    for i in range(n_w):
        rows[slot, i, :] = phi[i]
    rows[slot, n_w, :] = target
    # Each entry's sum over the slots in slot order, as the core's reduction.
    for i in range(n_w):
        for c in range(n_w + 1):
            out, g, r = normal[i, c], rows[0, i], rows[0, c]
            for b in range(n_lanes):
                out[b] = g[b] * r[b]
    for q in range(1, window):
        for i in range(n_w):
            g = rows[q, i]
            for c in range(n_w + 1):
                out, r = normal[i, c], rows[q, c]
                for b in range(n_lanes):
                    out[b] = out[b] + g[b] * r[b]
    # estimators.cholesky_solve on lhs = normal[:, :n] + reg (Eq. 9), rhs normal[:, n].
    for jj in range(n_w):
        d_row = low[jj, jj]
        src, r = normal[jj, jj], reg[jj, jj]
        for b in range(n_lanes):
            acc[b] = src[b] + r
        for q in range(jj):
            lq = low[jj, q]
            for b in range(n_lanes):
                acc[b] = acc[b] - lq[b] * lq[b]
        for b in range(n_lanes):
            d_row[b] = math.sqrt(acc[b]) if acc[b] > 0.0 else math.nan
        for i in range(jj + 1, n_w):
            src, r = normal[i, jj], reg[i, jj]
            for b in range(n_lanes):
                acc[b] = src[b] + r
            for q in range(jj):
                li, lj = low[i, q], low[jj, q]
                for b in range(n_lanes):
                    acc[b] = acc[b] - li[b] * lj[b]
            out = low[i, jj]
            for b in range(n_lanes):
                out[b] = acc[b] / d_row[b]
    sol = normal[:, 0]  # the first column is no longer needed: the solution (n, B)
    for i in range(n_w):  # L y = b
        src = normal[i, n_w]
        for b in range(n_lanes):
            acc[b] = src[b]
        for q in range(i):
            li, y = low[i, q], sol[q]
            for b in range(n_lanes):
                acc[b] = acc[b] - li[b] * y[b]
        out, d = sol[i], low[i, i]
        for b in range(n_lanes):
            out[b] = acc[b] / d[b]
    for i in range(n_w - 1, -1, -1):  # L^T x = y
        y = sol[i]
        for b in range(n_lanes):
            acc[b] = y[b]
        for q in range(i + 1, n_w):
            lq, x = low[q, i], sol[q]
            for b in range(n_lanes):
                acc[b] = acc[b] - lq[b] * x[b]
        d = low[i, i]
        for b in range(n_lanes):
            y[b] = acc[b] / d[b]
    finite = True
    for b in range(n_lanes):
        good = True
        for i in range(n_w):
            good = good and math.isfinite(sol[i, b])
        if good:
            for i in range(n_w):
                weights[i, b] = sol[i, b]
        finite = finite and good
    return finite


@_inline
def _metrics(k, commands, z, rz, sums, last_out, peaks, tick_flags, limit, settle_tol,
             recover_tol, n_settle, t_c_s, u_last):
    """MetricsObserver.tick over the seeds: running sums, extremes, the last tick out."""
    t = k * t_c_s
    sum_e2, sum_u2, peak_e, peak_u, sum_abs_e = sums[0], sums[1], sums[2], sums[3], sums[4]
    sum_settled_e2, sum_du2, sum_power, saturated = sums[5], sums[6], sums[7], sums[8]
    i_settle, settled, i_recover, in_window = (tick_flags[0, k], tick_flags[1, k],
                                               tick_flags[2, k], tick_flags[3, k])
    settle_out = last_out[i_settle]
    recover_out = last_out[n_settle + max(i_recover, 0)]
    peak_r = peaks[max(i_recover, 0)]
    for b in range(commands.shape[0]):
        u = commands[b]
        e = z[b] - rz
        e2 = e * e
        abs_e = abs(e)
        abs_u = abs(u)
        sum_e2[b] = sum_e2[b] + e2
        sum_abs_e[b] = sum_abs_e[b] + abs_e
        sum_u2[b] = sum_u2[b] + u * u
        peak_u[b] = _max(peak_u[b], abs_u)
        saturated[b] = saturated[b] + (1.0 if abs_u > limit else 0.0)
        applied = abs_u if abs_u < limit or abs_u != abs_u else limit
        sum_power[b] = sum_power[b] + applied * math.sqrt(applied)
        if k > 0:
            du = u - u_last[b]
            sum_du2[b] = sum_du2[b] + du * du
        u_last[b] = u
        if abs_e > settle_tol:
            settle_out[b] = t
        if settled:
            peak_e[b] = _max(peak_e[b], abs_e)
            sum_settled_e2[b] = sum_settled_e2[b] + e2
        if i_recover >= 0:
            if abs_e > recover_tol:
                recover_out[b] = t
            if in_window:
                peak_r[b] = _max(peak_r[b], abs_e)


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
        self._kept.pop(stream, None)  # free the last one before drawing the next
        draws = np.empty((len(seeds), total))
        for s, row in zip(seeds, draws):
            np.random.default_rng(int(s) if stream == 0 else (int(s), stream)).standard_normal(
                out=row)
        draws *= self.std
        draws = np.ascontiguousarray(draws.T)  # (samples, seeds): a step reads one row
        self._kept[stream] = (key, draws)
        self.draws = draws

    def upto(self, end: int) -> None:
        """Hold the samples [next, end) as the block the kernel reads, (samples, seeds)."""
        if self.draws is not None:
            self.block = self.draws[self.next:end]
        self.offset, self.next = self.next, max(self.next, end)


def _packed(values: Mapping[str, Any], batch: int) -> Tuple[np.ndarray, np.ndarray, Dict]:
    """Return the kernel's integer and float parameters, from the core's own objects."""
    grid = Grid(values)
    pp = plant.PlantParams.from_values(values)
    sensor = sensors.DepthSensor(values, 0)  # its constants (its noise is _Streams')
    est = estimators.make_estimator(values['estimator'], values, batch)
    control = law.make_law(values, batch)
    n_w = est.n_weights
    fp = np.zeros(34)
    fp[0:4] = grid.dt, values['mass'], values['lambda'], values['thrust_limit']
    fp[4:8] = (pp.thruster_deadband, pp.thrust_limit, plant.thruster_gain(pp, grid.dt),
               pp.thruster_rate_limit * grid.dt)
    fp[8:10] = sensor.bias, sensor.resolution
    if not sensor.exact:
        fp[10:14] = sensor.g, sensor.h, sensor.k, sensor.period
    fp[14] = pp.payload_force
    gains = {
        'feedback_linearization': lambda c: (),
        'pid': lambda c: (c.kd, c.kp, c.ki, c.dt),
        'sliding_mode': lambda c: (c.drag, c.gain, c.boundary),
        'ardusub': lambda c: (c.kp, c.kv, c.kpa, c.kia, c.kda, c.imax, c.speed_up,
                              c.speed_dn, c.accel_max, c.dt, c.accel_limit),
    }[control.name](control)
    fp[15:15 + len(gains)] = gains
    fp[27] = est.weight_limit
    fp[28] = {'exact_model': getattr(est, 'drag', 0.0),
              'disturbance_observer': getattr(est, 'gain', 0.0)}.get(est.kind, 0.0)
    fp[29] = estimators._MIN_FEATURE_NORM2
    fp[30] = getattr(est, '_r_stop', 0.0)
    fp[31] = getattr(est, '_k', 0.0)
    fp[32:34] = engine.SETTLE_TOLERANCE, engine.RECOVERY_TOLERANCE
    ip = np.zeros(19, dtype=np.int64)
    ip[0:9] = (_LAWS[control.name], _ESTIMATORS[est.kind], grid.t_p, grid.t_c,
               0 if sensor.exact else sensor.every, sensor.delay,
               training.uses_applied_thrust(values), n_w, getattr(est, 'window', 1))
    ip[9:14] = (sensor.bias != 0.0, sensor._accel_noise is not None, sensor.resolution != 0.0,
                pp.payload_force != 0.0, pp.wave_force_amplitude != 0.0)
    tables = {
        'centers': np.asarray(getattr(est, 'centers', ()), dtype=float).reshape(-1),
        'q_pow': np.asarray(getattr(est, '_q_pow', [1.0]), dtype=float),
        'r_limits': np.asarray(getattr(est, '_r_limits', [0.0]), dtype=float),
        'reg': np.asarray(getattr(est, '_reg_g_c', np.zeros((n_w, n_w))), dtype=float),
    }
    return ip, fp, tables


def supported(values: Mapping[str, Any]) -> bool:
    """Whether the kernel flies this scenario's law and estimator."""
    return values['law'] in _LAWS and values['estimator'] in _ESTIMATORS


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Fly the seeds of ``task``: engine.run_chunk's result, from the compiled loop."""
    t0 = time.perf_counter()
    values = engine.chunk_values(task)
    seeds = np.asarray(task.seeds, dtype=np.int64)
    if not supported(values):
        return engine.run_chunk(task)
    metrics, trace, steps = fly(values, seeds, task.trace)
    if metrics is None:  # a solve needed the numpy engine's fallback
        return engine.run_chunk(task)
    return ChunkResult(task.scenario, task.controller, seeds, metrics, trace, steps,
                       time.perf_counter() - t0)


def fly(values: Mapping[str, Any], seeds: np.ndarray, keep_trace: bool):
    """(metrics, trace, plant steps) of ``values`` on ``seeds``; metrics None: refused."""
    B = len(seeds)
    grid = Grid(values)
    obs = engine.MetricsObserver(values, B, keep_trace)
    ip, fp, tables = _packed(values, B)
    world = variations.vehicle(values, seeds)
    pp = plant.PlantParams.from_values(world)
    lanes = np.stack([np.broadcast_to(np.asarray(x, dtype=float), (B,))
                      for x in (pp.mass, pp.drag_coefficient, pp.external_force)])
    n_ticks, n_samples = grid.n_ticks, grid.n_samples
    tp_ = trajectory.TrajectoryParams.from_values(values)
    ticks = np.array([trajectory.reference(k * grid.t_c / NS, tp_) for k in range(n_ticks)]).T
    ticks = np.ascontiguousarray(ticks)
    t_c_s = grid.t_c / NS
    flags = np.zeros((4, n_ticks), dtype=np.int64)
    for k in range(n_ticks):
        t = k * t_c_s
        i = obs.settling.index(t)
        flags[0, k], flags[1, k] = i, t >= obs.events[i] + engine.SETTLE_WINDOW
        r = obs.recovery.index(t)
        flags[2, k] = r
        flags[3, k] = r >= 0 and t < obs.recovery.events[r] + engine.SETTLE_WINDOW
    obs.settled_ticks = int(flags[1].sum())
    obs.recovery.ticks_in_window = [int(((flags[2] == i) & (flags[3] == 1)).sum())
                                    for i in range(len(obs.recovery.events))]
    timed = np.zeros((2, n_samples))
    for j in range(n_samples):
        t = j * grid.dt
        timed[0, j] = pp.payload_force and pp.payload_pickup_time <= t < pp.payload_drop_time
        if pp.wave_force_amplitude:
            timed[1, j] = pp.wave_force_amplitude * math.sin(2.0 * math.pi * t / pp.wave_period)
    state = np.zeros((len(_STATE), B))
    # Plant.__init__'s state: at rest on its initial depth and velocity, unactuated.
    state[0], state[1] = values['initial_depth'], values['initial_velocity']
    state[2] = plant.acceleration(state[1], 0.0, pp)
    n_w, window = int(ip[7]), int(ip[8])
    delay = int(ip[5])
    ring = np.zeros((B, delay + 1, 3))
    weights = np.zeros((n_w, B))
    rows = np.zeros((window, n_w + 1, B)) if ip[1] == _ESTIMATORS['rbf_pinv'] else \
        np.zeros((1, 1, B))
    sums = np.zeros((len(_SUMS), B))
    n_settle, n_recover = len(obs.events), len(obs.recovery.events)
    ip[15:18] = keep_trace, n_settle, n_recover
    last_out = np.full((n_settle + n_recover, B), -math.inf)
    peaks = np.zeros((max(n_recover, 1), B))
    trace = np.zeros((4, n_ticks if keep_trace else 0))
    every = int(ip[4])
    streams = [_Streams(seeds, pp.noise_std, 0, n_samples - 1),
               _Streams(seeds, float(values['accelerometer_noise']),
                        sensors._ACCELEROMETER_STREAM, n_samples),
               _Streams(seeds, float(values['depth_sensor_noise']) if every else 0.0,
                        sensors._PRESSURE_STREAM, (n_samples - 1) // every + 1 if every else 0)]
    off = np.zeros(3, dtype=np.int64)

    def draw(last_step: int, last_sample: int):
        streams[0].upto(last_step)
        streams[1].upto(last_sample + 1)
        streams[2].upto(last_sample // every + 1 if every else 0)
        off[:] = [s.offset for s in streams]

    draw(0, 0)  # sample 0's reading
    _read(0, state, ring, fp, ip, streams[1].block, streams[2].block, off)
    j = 0
    for k0 in range(0, n_ticks, BLOCK_TICKS):
        k1 = min(n_ticks, k0 + BLOCK_TICKS)
        j_end = schedule.sample_for_tick(k1 - 1, grid.t_p, grid.t_c)
        draw(j_end, j_end)
        j = _kernel(k0, k1, j, ip, fp, lanes, ticks, flags, timed, state, ring, weights, rows,
                    sums, last_out, peaks, streams[0].block, streams[1].block,
                    streams[2].block, off, tables['centers'], tables['q_pow'],
                    tables['r_limits'], tables['reg'], trace)
        if j < 0:
            return None, None, 0
    for name, row in zip(_SUMS, sums):
        setattr(obs, name, row)
    obs.settling.last_out = list(last_out[:n_settle])
    obs.recovery.last_out = list(last_out[n_settle:])
    obs.recovery.peak = list(peaks[:n_recover])
    out_trace = None
    if keep_trace:
        t = np.arange(n_ticks) * t_c_s
        out_trace = {'t': t, 'z': trace[0], 'z_d': ticks[0].copy(), 'u': trace[1],
                     'd': trace[2], 'd_hat': trace[3]}
    return obs.metrics(float(values['thrust_limit'])), out_trace, B * n_samples
