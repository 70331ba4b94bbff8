"""
The delay margin: the smallest added measurement delay at which a loop fails, by bisection.

A loop fails when it goes unstable (a non-finite error or thrust), when it
saturates its thrusters on more than SATURATION_FRACTION of its ticks on
some seed (a loop that holds only by banging its thrusters between the
limits is not a working loop), or when its steady RMS error on some seed
exceeds a stated bound: twice what the same loop keeps without the added
delay, and at least ERROR_BOUND (a loop whose error the delay doubles is one
the delay governs; the floor keeps a loop that holds within a fraction of a
millimetre from failing on noise). The delay is added to the scenario's own,
in whole plant periods (the sensors' delay line, core/sensors.py), so the
bisection runs on integers and ends exactly: the margin is the first delay
that fails, given that failing is monotone in the delay (a longer delay
never helps a loop that a shorter one broke). All (scenario, controller)
cells bisect together, one batch of chunks per round.
"""

from __future__ import annotations

import math
from typing import Callable, Dict, Hashable, Iterable, Mapping, Optional

import numpy as np

# The least bound on the steady RMS error [m]: the settling tolerance of the
# comparison, the accuracy a pilot expects of a depth hold.
ERROR_BOUND = 0.02
GROWTH = 2.0  # the bound is at least this times the loop's error without delay
# The largest fraction of ticks a working loop saturates on: compare's answer's bound.
SATURATION_FRACTION = 0.01


def bound_for(metrics_without_delay: Mapping[str, np.ndarray]) -> float:
    """Return a loop's error bound [m] from its chunk without delay (its worst seed)."""
    err = np.asarray(metrics_without_delay['steady_rms_error'], dtype=float)
    worst = float(np.max(err)) if np.all(np.isfinite(err)) else math.inf
    return max(ERROR_BOUND, GROWTH * worst)


def failed(metrics: Mapping[str, np.ndarray], bound: float = ERROR_BOUND) -> bool:
    """Return whether a loop failed on some seed: unstable, saturated or beyond ``bound``."""
    err = np.asarray(metrics['steady_rms_error'], dtype=float)
    thrust = np.asarray(metrics['peak_abs_thrust'], dtype=float)
    saturated = np.asarray(metrics.get('saturated_fraction', 0.0), dtype=float)
    return bool(not np.all(np.isfinite(err)) or not np.all(np.isfinite(thrust))
                or np.any(err > bound) or np.any(saturated > SATURATION_FRACTION))


def bisect(fails: Callable[[Dict[Hashable, int]], Dict[Hashable, bool]],
           keys: Iterable[Hashable], low: int, high: int) -> Dict[Hashable, Optional[int]]:
    """
    Return per key the smallest integer n in [low, high] with ``fails`` true.

    Parameters
    ----------
    fails
        Evaluates a batch: {key: n} -> {key: failed at n}; assumed monotone in n.
    keys
        The cells to bisect.
    low, high
        The range of n (e.g. delays in plant periods), low <= high.

    Returns
    -------
    dict
        key -> the margin n; ``low`` if it fails already at ``low``; None if it
        does not fail at ``high`` (the margin is beyond the range).

    """
    keys = list(keys)
    at_low = fails({k: low for k in keys})
    at_high = fails({k: high for k in keys if not at_low[k]})
    margin: Dict[Hashable, Optional[int]] = {k: low for k in keys if at_low[k]}
    margin.update({k: None for k, f in at_high.items() if not f})
    # Invariant: ok at a, fails at b.
    open_ = {k: (low, high) for k, f in at_high.items() if f}
    while open_:
        done = {k: b for k, (a, b) in open_.items() if b - a <= 1}
        margin.update(done)
        open_ = {k: ab for k, ab in open_.items() if k not in done}
        if not open_:
            break
        mid = {k: (a + b) // 2 for k, (a, b) in open_.items()}
        result = fails(mid)
        open_ = {k: ((a, mid[k]) if result[k] else (mid[k], b)) for k, (a, b) in open_.items()}
    return {k: margin[k] for k in keys}


def rounds(low: int, high: int) -> int:
    """Return the most evaluations :func:`bisect` makes per key: the ends, then log2(range)."""
    return 2 + (math.ceil(math.log2(high - low)) if high - low > 1 else 0)
