"""
Element-wise functions on floats (one vehicle) or on arrays of shape (B,) (a batch).

The core's algorithms are written once against these, so one source serves a
single run on Python floats (no numpy per-call cost) and a batch of vehicles
on arrays, with the same correctly rounded operations in both (``exp`` from
:mod:`.fpmath`), hence the same bits per vehicle on any CPU.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from . import fpmath


class ScalarOps:
    """Element-wise functions on floats (one vehicle)."""

    exp = staticmethod(fpmath.exp)

    @staticmethod
    def isfinite(x):
        return math.isfinite(x)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def clip_all(xs, lim):
        # The list itself where every entry is within the limits (the usual case);
        # a clipped copy has the same values there.
        if not xs or (max(xs) <= lim and min(xs) >= -lim):
            return xs
        return [-lim if x < -lim else (lim if x > lim else x) for x in xs]

    @staticmethod
    def maximum(a, b):
        return a if a > b else b

    @staticmethod
    def clip(x, lo, hi):
        return lo if x < lo else (hi if x > hi else x)

    @staticmethod
    def reciprocal_positive(x):
        """1 / x for x > 0, NaN otherwise (an LDL^T pivot that is not positive)."""
        return 1.0 / x if x > 0.0 else math.nan

    @staticmethod
    def minimum(a, b):
        return a if a < b else b

    @staticmethod
    def count(mask):
        return int(bool(mask))

    @staticmethod
    def count_below(table, a):
        """How many entries of the ascending ``table`` are < a."""
        return bisect.bisect_left(table, a)

    @staticmethod
    def lookup(table, i):
        return table[int(i)]

    @staticmethod
    def zeros(batch):
        return 0.0

    @staticmethod
    def ones(batch):
        return 1.0


class ArrayOps:
    """The same functions on arrays of shape (B,) (a batch of vehicles)."""

    exp = staticmethod(fpmath.exp_array)
    isfinite = staticmethod(np.isfinite)
    where = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    clip = staticmethod(np.clip)

    @staticmethod
    def reciprocal_positive(x):
        return 1.0 / np.where(x > 0.0, x, np.nan)  # 1 / NaN warns of nothing

    @staticmethod
    def clip_all(xs, lim):
        return [np.clip(x, -lim, lim) for x in xs]

    @staticmethod
    def count(mask):
        return int(np.count_nonzero(mask))

    @staticmethod
    def count_below(table, a):
        return np.searchsorted(table, a, side='left')

    @staticmethod
    def lookup(table, i):
        return np.asarray(table)[i.astype(np.intp)]

    @staticmethod
    def zeros(batch):
        return np.zeros(batch)

    @staticmethod
    def ones(batch):
        return np.ones(batch)


def ops_for(batch):
    """Return :class:`ScalarOps` for ``batch`` None (one vehicle), else :class:`ArrayOps`."""
    return ScalarOps if batch is None else ArrayOps
