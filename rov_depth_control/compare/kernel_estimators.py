"""
The compiled engine's estimator kernels: Algs. 1-3 and the baselines, every seed of a chunk.

core/estimators.py and core/observers.py, their batch path, repeated
operation for operation, with the seeds innermost (weights (n, B), the
pseudoinverse's window (N, n+1, B)) so that the seeds' exps and solves
interleave.
"""

from __future__ import annotations

import math

import numpy as np

from . import lanes
from .jit import clip, exp, inline, jit


@jit
def estimate(est_id, S, rep, rz, rzd, m, lam, applied, weights, rows, count, window, n_w, phi,
             scratch, normal, low, centers, q_pow, r_limits, reg, w_limit, est_a, est_b,
             r_stop, rbf_k):
    """
    One estimator step of every seed (core/estimators.py, the batch path): the d_hat row.

    Loops run over the seeds innermost (weights (n, B), the window (N, n+1, B)), so
    the seeds' exps and solves interleave. Returns False where an LDL^T solution
    is not finite (the numpy engine's fallback is then needed).
    """
    n_lanes = S.shape[1]
    z_row, zd_row, zdd_row, d_hat_row = S[rep], S[rep + 1], S[rep + 2], S[8]
    thrust = S[4] if applied else S[5]  # training.uses_applied_thrust
    sigma, target, total, ok, acc = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    # d_hat where it is finite, else 0: modes.estimates_in_use. One loop per
    # estimator, storing selects: each vectorizes.
    if est_id == 0:
        d_hat_row[:] = 0.0
        return True
    if est_id == 4:  # the exact drag model; est_a: c
        for b in range(n_lanes):
            z_dot = zd_row[b]
            d_hat = est_a * z_dot * abs(z_dot)
            d_hat_row[b] = d_hat if math.isfinite(d_hat) else 0.0
        return True
    if est_id == 6:  # INDI
        for b in range(n_lanes):
            z, z_dot = z_row[b], zd_row[b]
            sg = (z_dot - rzd) + lam * (z - rz)
            tg = thrust[b] - m * zdd_row[b]
            d_hat = tg if math.isfinite(z + z_dot + sg + tg) else math.nan
            d_hat_row[b] = d_hat if math.isfinite(d_hat) else 0.0
        return True
    for b in range(n_lanes):
        z, z_dot = z_row[b], zd_row[b]
        sg = (z_dot - rzd) + lam * (z - rz)
        tg = thrust[b] - m * zdd_row[b]
        sigma[b], target[b], total[b] = sg, tg, z + z_dot + sg + tg
    if est_id == 3 and n_w <= lanes.MAX_UNKNOWNS:  # the whole step in registers
        return _pinv_lanes(count, window, n_w, sigma, target, total, centers, rbf_k, rows,
                           normal, reg, weights, w_limit, acc, scratch[7], d_hat_row)
    if est_id == 1:  # the perceptron's features (1, z, z_dot)
        phi[0, :] = 1.0
        phi[1, :n_lanes] = z_row
        phi[2, :n_lanes] = zd_row
    if est_id == 1 or (est_id == 2 and n_w <= lanes.MAX_UNKNOWNS):  # in registers
        d_hat = scratch[7]
        for b in range(0, phi.shape[1], lanes.WIDTH):  # the lanes padded (lanes.padded)
            if est_id == 1:
                lanes.perceptron_step(phi, target, total, weights, r_limits, q_pow, r_stop,
                                      est_b, w_limit, d_hat, b)
            else:
                lanes.gd_step(n_w, sigma, target, total, centers, rbf_k, weights, r_limits,
                              q_pow, r_stop, est_b, w_limit, d_hat, b)
        _in_use(d_hat, d_hat_row)
        return True
    if est_id == 5:
        phi[0, :] = 1.0
    else:  # Eq. 11 on sigma
        for i in range(n_w):
            c, p = centers[i], phi[i]
            for b in range(n_lanes):
                d = sigma[b] - c
                p[b] = exp(rbf_k * d * d)
    for i in range(n_w):
        p = phi[i]
        for b in range(n_lanes):
            total[b] = total[b] + p[b]
    # A sample that is not finite is trained on as a zero sample: nothing changes
    # (the batch's masking).
    for b in range(n_lanes):
        finite = math.isfinite(total[b])
        ok[b] = 1.0 if finite else 0.0
        target[b] = target[b] if finite else 0.0
    for i in range(n_w):
        p = phi[i]
        for b in range(n_lanes):
            p[b] = p[b] if ok[b] != 0.0 else 0.0
    if est_id == 5:  # the disturbance observer; est_a: its gain
        w = weights[0]
        for b in range(n_lanes):
            w[b] = w[b] + est_a * (target[b] - w[b]) if ok[b] != 0.0 else w[b]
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
        r0, a = fit, acc
        for b in range(n_lanes):
            r0[b] = target[b] - fit[b]
            a[b] = abs(r0[b])
        iterations = np.empty(n_lanes, dtype=np.int64)
        _count_below(r_limits, a, iterations)
        for b in range(n_lanes):
            use = a[b] > r_stop and ok[b] != 0.0 and norm2[b] > est_b
            n = iterations[b] if use else 0
            fit[b] = (1.0 - q_pow[n]) * r0[b] / (norm2[b] if norm2[b] > est_b else est_b)
        for i in range(n_w):
            p, w = phi[i], weights[i]
            for b in range(n_lanes):
                w[b] = w[b] + fit[b] * p[b]
    d_hat = scratch[7]
    d_hat[:] = 0.0
    for i in range(n_w):
        p, w = phi[i], weights[i]
        for b in range(n_lanes):
            w[b] = clip(w[b], -w_limit, w_limit)
            d_hat[b] = d_hat[b] + w[b] * p[b]
    for b in range(n_lanes):
        d_hat[b] = d_hat[b] if ok[b] != 0.0 else math.nan
    _in_use(d_hat, d_hat_row)
    return True


@inline
def _pinv_lanes(count, window, n_w, sigma, target, total, centers, rbf_k, rows, normal, reg,
                weights, w_limit, check, d_hat, d_hat_row):
    """Do the rest of estimate for rbf_pinv, a group of seeds at a time (lanes.pinv_step)."""
    slot = count % window
    for b in range(0, rows.shape[2], lanes.WIDTH):  # the lanes padded (lanes.padded)
        lanes.pinv_step(n_w, slot, window, sigma, target, total, centers, rbf_k, rows, normal,
                        reg, weights, w_limit, check, d_hat, b)
    finite = True
    for b in range(d_hat_row.shape[0]):
        finite = finite and check[b] == 0.0
    _in_use(d_hat, d_hat_row)
    return finite


@inline
def _in_use(d_hat, d_hat_row):
    """Set d_hat_row to the lanes' estimates where finite, else 0 (modes.estimates_in_use)."""
    for b in range(d_hat_row.shape[0]):
        x = d_hat[b]
        d_hat_row[b] = x if math.isfinite(x) else 0.0


@jit
def _pinv_train(count, window, n_w, weights, rows, phi, target, normal, low, acc, reg):
    """Alg. 3 on every seed, n > lanes.MAX_UNKNOWNS (the window's sums, a solve); False: NaN."""
    n_lanes = weights.shape[1]
    slot = count % window
    _window_sums(slot, window, n_w, rows, phi, target, normal)
    _ldl_solve(n_w, normal, reg, low, acc)
    # Where every entry of a solution is finite, it is the new weights: x * 0.0 is
    # 0 for a finite x and NaN otherwise (an inf or a NaN), so one sum tells.
    check = acc
    check[:] = 0.0
    for i in range(n_w):
        x = low[i, n_w]
        for b in range(n_lanes):
            check[b] = check[b] + x[b] * 0.0
    for i in range(n_w):
        x, w = low[i, n_w], weights[i]
        for b in range(n_lanes):
            w[b] = x[b] if check[b] == 0.0 else w[b]
    finite = True
    for b in range(n_lanes):
        finite = finite and check[b] == 0.0
    return finite


@inline
def _window_sums(slot, window, n_w, rows, phi, target, normal):
    """Store the sample at ``slot`` and update the window's sums (the solve's entries)."""
    # Only the lower triangle and the right-hand side: all the solve reads.
    if slot == 0:  # the window wrapped: every entry's sum over the slots in slot order
        for i in range(n_w):
            rows[0, i, :] = phi[i]
        rows[0, n_w, :] = target
        for q in range(window):
            for i in range(n_w):
                g = rows[q, i]
                for c in range(i + 1):
                    _add_products(normal[i, c], g, rows[q, c], q == 0)
                _add_products(normal[i, n_w], g, rows[q, n_w], q == 0)
    else:  # the leaving row's products out, the entering row's in
        for i in range(n_w):
            old_i, new_i = rows[slot, i], phi[i]
            for c in range(i + 1):
                _replace_products(normal[i, c], old_i, rows[slot, c], new_i, phi[c])
            _replace_products(normal[i, n_w], old_i, rows[slot, n_w], new_i, target)
        for i in range(n_w):
            rows[slot, i, :] = phi[i]
        rows[slot, n_w, :] = target


@inline
def _ldl_solve(n_w, normal, reg, low, acc):
    """
    normal_equations.ldl_solve as loops over every seed: low[:, n] = x.

    low[i, j] for i > j holds W = L D, low[j, i] L, low[j, j] 1 / d_j.
    """
    n_lanes = acc.shape[0]
    for jj in range(n_w):
        for i in range(jj, n_w):  # column jj of W
            src, r = normal[i, jj], reg[i, jj]
            for b in range(n_lanes):
                acc[b] = src[b] + r
            for q in range(jj):
                w_iq, l_jq = low[i, q], low[q, jj]
                for b in range(n_lanes):
                    acc[b] = acc[b] - w_iq[b] * l_jq[b]
            out = low[i, jj]
            for b in range(n_lanes):
                out[b] = acc[b]
        inv = low[jj, jj]
        for b in range(n_lanes):
            inv[b] = 1.0 / inv[b] if inv[b] > 0.0 else math.nan
        for i in range(jj + 1, n_w):  # column jj of L
            w_ij, out = low[i, jj], low[jj, i]
            for b in range(n_lanes):
                out[b] = w_ij[b] * inv[b]
    for i in range(n_w):  # L y = b
        src = normal[i, n_w]
        for b in range(n_lanes):
            acc[b] = src[b]
        for q in range(i):
            l_iq, y = low[q, i], low[q, n_w]
            for b in range(n_lanes):
                acc[b] = acc[b] - l_iq[b] * y[b]
        out = low[i, n_w]
        for b in range(n_lanes):
            out[b] = acc[b]
    for i in range(n_w - 1, -1, -1):  # D L^T x = y
        y, inv = low[i, n_w], low[i, i]
        for b in range(n_lanes):
            acc[b] = y[b] * inv[b]
        for q in range(i + 1, n_w):
            l_qi, x = low[i, q], low[q, n_w]
            for b in range(n_lanes):
                acc[b] = acc[b] - l_qi[b] * x[b]
        for b in range(n_lanes):
            y[b] = acc[b]


@inline
def _add_products(out, a, b, first):
    """Set out to a * b per seed (the first slot), else to out + a * b (numpy's slot order)."""
    if first:
        for k in range(out.shape[0]):
            out[k] = a[k] * b[k]
    else:
        for k in range(out.shape[0]):
            out[k] = out[k] + a[k] * b[k]


@inline
def _replace_products(out, old_a, old_b, new_a, new_b):
    """Set out to (out - old_a * old_b) + new_a * new_b per seed: a running sum's step."""
    for k in range(out.shape[0]):
        out[k] = (out[k] - old_a[k] * old_b[k]) + new_a[k] * new_b[k]


@inline
def _count_below(table, a, out):
    """Set out[b] to how many entries of the ascending table are < a[b] (np.searchsorted)."""
    # Entry by entry, every seed at once (a vectorized compare and add), until no
    # seed is above the entry: as many passes as the largest count needs.
    out[:] = 0
    for t in range(table.shape[0]):
        limit, above = table[t], 0
        for b in range(out.shape[0]):
            hit = 1 if limit < a[b] else 0
            out[b] = out[b] + hit
            above = above + hit
        if above == 0:
            break
