"""
The compiled engine's estimator step: the core's estimators, every seed of a chunk.

The step of each estimator is the core's own (core/estimators.py,
core/observers.py), run on groups of lanes.WIDTH seeds as vector code
(:func:`.lanes.estimator_step`, :func:`.lanes.pinv_step`); here only the
sample is laid out for the groups and the estimate put in use.
"""

from __future__ import annotations

import math

from .jit import inline, jit
from .lanes import ESTIMATOR_IDS, estimator_step, pinv_step, WIDTH

PINV = ESTIMATOR_IDS['rbf_pinv']


@jit
def estimate(est_id, S, rep, reference, model, applied, weights, rows, count, window, n_w,
             length, inputs, scratch, normal, record, centers, q_pow, r_limits, reg, state):
    """
    One estimator step of every seed: the d_hat row (row 8) from the sample of rows rep...

    inputs (4, padded B): the sample laid out for the groups; reference (2,),
    model (2,), record and the tables: the estimator's (lanes.estimator_step);
    count: its steps so far; length: its RUN_LENGTH; state: its RUN_STATE rows.
    Returns False where an LDL^T solution is not finite (the numpy engine's
    fallback is then needed).
    """
    n_lanes = S.shape[1]
    thrust = S[4] if applied else S[5]  # training.uses_applied_thrust
    for b in range(n_lanes):
        inputs[0, b], inputs[1, b], inputs[2, b] = S[rep, b], S[rep + 1, b], S[rep + 2, b]
        inputs[3, b] = thrust[b]
    check, d_hat = scratch[0], scratch[1]
    finite = True
    if est_id == PINV:
        slot = count % window
        for b in range(0, inputs.shape[1], WIDTH):  # the lanes padded (lanes.padded)
            pinv_step(n_w, slot, window, inputs, reference, model, record, centers, q_pow,
                      r_limits, rows, normal, reg, weights, check, d_hat, b)
        for b in range(n_lanes):
            finite = finite and check[b] == 0.0
    else:
        for b in range(0, inputs.shape[1], WIDTH):
            estimator_step(est_id, n_w, count, length, inputs, reference, model, record,
                           centers, q_pow, r_limits, weights, state, d_hat, b)
    _in_use(d_hat, S[8])
    return finite


@inline
def _in_use(d_hat, d_hat_row):
    """Set d_hat_row to the lanes' estimates where finite, else 0 (modes.estimates_in_use)."""
    for b in range(d_hat_row.shape[0]):
        x = d_hat[b]
        d_hat_row[b] = x if math.isfinite(x) else 0.0
