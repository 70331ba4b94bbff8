"""
The comparison's running metrics per seed, one control tick's update: written once.

Both engines run it: the compiled kernels inline :func:`tick` in their loop
(compare/kernels.py), the numpy engine's MetricsObserver calls
:func:`observe`, the same function compiled alone, once per tick. Which
interval a tick is in (settling after each setpoint event, recovery after
each disturbance step) is known in advance: :func:`tick_flags`.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import inline, jit, maximum

# Running metrics (MetricsObserver's arrays), one row each.
SUMS = ('sum_e2', 'sum_u2', 'peak_e', 'peak_u', 'sum_abs_e', 'sum_settled_e2', 'sum_du2',
        'sum_power', 'saturated', 'sum_thrust_du2', 'sum_thrust_power')


def interval(events, t: float) -> int:
    """Return the interval [events[i], events[i + 1]) of tick time ``t``; -1 before the first."""
    i = -1
    while i + 1 < len(events) and t >= events[i + 1]:
        i += 1
    return i


def tick_flags(settling, recovery, window: float, t_c_s: float, n_ticks: int) -> np.ndarray:
    """
    Return the per-tick flags (4, n_ticks) of the metrics' intervals.

    Rows: the settling interval, whether settled (``window`` [s] after its
    event), the recovery interval (-1: before the first step), whether within
    its window; ``settling`` and ``recovery`` the events' times [s].
    """
    flags = np.zeros((4, n_ticks), dtype=np.int64)
    for k in range(n_ticks):
        t = k * t_c_s
        i = interval(settling, t)
        flags[0, k], flags[1, k] = i, t >= settling[i] + window
        r = interval(recovery, t)
        flags[2, k] = r
        flags[3, k] = r >= 0 and t < recovery[r] + window
    return flags


@inline
def tick(k, commands, z, rz, sums, last_out, peaks, flags, limit, settle_tol, recover_tol,
         n_settle, t_c_s, u_last, thrust, thrust_last):
    """
    Update the running metrics of every seed at control tick k.

    ``commands`` the tick's u, ``z`` the depths, ``rz`` z_d; ``sums`` one row
    per name of :data:`SUMS`; ``last_out`` the last tick each interval's |e|
    was beyond its tolerance (the settling intervals' rows, then the
    recovery's), ``peaks`` the largest |e| within each recovery window;
    ``flags`` :func:`tick_flags`; ``u_last``, ``thrust_last`` the previous
    tick's command and thrust (updated here).
    """
    t = k * t_c_s
    sum_e2, sum_u2, peak_e, peak_u, sum_abs_e = sums[0], sums[1], sums[2], sums[3], sums[4]
    sum_settled_e2, sum_du2, sum_power, saturated = sums[5], sums[6], sums[7], sums[8]
    sum_thrust_du2, sum_thrust_power = sums[9], sums[10]
    i_settle, settled, i_recover, in_window = flags[0, k], flags[1, k], flags[2, k], flags[3, k]
    settle_out = last_out[i_settle]
    recover_out = last_out[n_settle + max(i_recover, 0)]
    peak_r = peaks[max(i_recover, 0)]
    # Passes of a few sums each, with no branch inside: each vectorizes.
    n = commands.shape[0]
    for b in range(n):
        u, e = commands[b], z[b] - rz
        abs_u = abs(u)
        sum_e2[b] = sum_e2[b] + e * e
        sum_abs_e[b] = sum_abs_e[b] + abs(e)
        sum_u2[b] = sum_u2[b] + u * u
        peak_u[b] = maximum(peak_u[b], abs_u)
        saturated[b] = saturated[b] + (1.0 if abs_u > limit else 0.0)
        applied = abs_u if abs_u < limit or abs_u != abs_u else limit
        sum_power[b] = sum_power[b] + applied * math.sqrt(applied)
        f = abs(thrust[b])
        sum_thrust_power[b] = sum_thrust_power[b] + f * math.sqrt(f)
    if k > 0:
        for b in range(n):
            du = commands[b] - u_last[b]
            sum_du2[b] = sum_du2[b] + du * du
            df = thrust[b] - thrust_last[b]
            sum_thrust_du2[b] = sum_thrust_du2[b] + df * df
    for b in range(n):
        u_last[b] = commands[b]
        thrust_last[b] = thrust[b]
        settle_out[b] = t if abs(z[b] - rz) > settle_tol else settle_out[b]
    if settled:
        for b in range(n):
            e = z[b] - rz
            peak_e[b] = maximum(peak_e[b], abs(e))
            sum_settled_e2[b] = sum_settled_e2[b] + e * e
    if i_recover >= 0:
        for b in range(n):
            abs_e = abs(z[b] - rz)
            recover_out[b] = t if abs_e > recover_tol else recover_out[b]
            if in_window:
                peak_r[b] = maximum(peak_r[b], abs_e)


observe = jit(tick.py_func)
