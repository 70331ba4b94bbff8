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
import operator
from typing import Tuple

import numpy as np

from . import fpmath


class ScalarOps:
    """Element-wise functions on floats (one vehicle)."""

    exp = staticmethod(fpmath.exp)

    @staticmethod
    def exp_all(xs):
        """[exp(x) for x in xs]."""
        exp = fpmath.exp
        return [exp(x) for x in xs]

    @staticmethod
    def all_of(*masks):
        return all(masks)

    @staticmethod
    def count_false(mask):
        return 0 if mask else 1

    @staticmethod
    def masked(mask, xs):
        """Return xs where mask, else zeros (one vehicle: the list itself or zeros)."""
        return xs if mask else [0.0] * len(xs)

    isfinite = staticmethod(math.isfinite)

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

    # How many entries of the ascending table are < a; table[i] (i an int).
    count_below = staticmethod(bisect.bisect_left)
    lookup = staticmethod(operator.getitem)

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
    def exp_all(xs):
        """[exp(x) for x in xs], in one call (the same operations per element)."""
        return list(fpmath.exp_array(np.stack(xs)))

    @staticmethod
    def all_of(*masks):
        return np.logical_and.reduce(masks)

    @staticmethod
    def count_false(mask):
        return int(np.count_nonzero(~mask))

    @staticmethod
    def masked(mask, xs):
        """Each of xs where mask, else 0."""
        return [np.where(mask, x, 0.0) for x in xs]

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


def run_values(cls) -> Tuple[Tuple[str, ...], Tuple[str, ...]]:
    """
    Return the names of the floats and of the tables a step of ``cls`` reads.

    A law's or an estimator's class declares, besides its weights or state,
    what its step reads (RUN_VALUES: floats; RUN_TABLES: float sequences),
    each class its own, collected here along its bases. The compiled engine
    hands values of those names to the class's own methods.
    """
    mro = list(reversed(cls.__mro__))
    floats = [n for c in mro for n in vars(c).get('RUN_VALUES', ())]
    tables = [n for c in mro for n in vars(c).get('RUN_TABLES', ())]
    return tuple(dict.fromkeys(floats)), tuple(dict.fromkeys(tables))


def run_state(cls) -> Tuple[str, ...]:
    """Return the names of the per-vehicle state a step of ``cls`` carries on (RUN_STATE)."""
    mro = list(reversed(cls.__mro__))
    return tuple(dict.fromkeys(n for c in mro for n in vars(c).get('RUN_STATE', ())))
