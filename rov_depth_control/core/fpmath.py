"""
exp written with IEEE-754 basic operations only, for floats and arrays alike.

Why: numpy's vectorized ``np.exp`` is CPU-specific (on AVX-512 machines it
rounds differently from the C library's ``exp`` in about 5 % of arguments),
so a batch of runs on arrays and a single run on floats would drift apart by
an ulp on some CPUs and not on others. Multiplication, addition, ``floor`` and
``ldexp`` are correctly rounded everywhere, and Python and numpy never fuse
them, so the two functions below give the same bits on every IEEE-754 machine.

Accuracy: Cody-Waite reduction x = n ln2 + r, |r| <= ln2 / 2, then the Taylor
polynomial of degree 13 (truncation < 6e-18 relative); about 1 ulp overall.
The polynomial's terms of degree 2 to 13 are summed by Estrin's scheme and
the two lowest by Horner's rule: its longest dependent chain is 10
operations where Horner's is 26 (the compiled engine's RBF steps wait on
it, seven exps per tick), and the two lowest steps, which carry the
result's rounding, are Horner's.
Results below exp(-708) (subnormal) are flushed to 0: nothing in the estimators
is that small and meaningful, and subnormal scaling is where libraries differ.
"""

from __future__ import annotations

import math

import numpy as np

_INV_LN2 = 1.4426950408889634
# ln 2 split so that n * _LN2_HI is exact for |n| < 2^11 (fdlibm's constants).
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LOW, _HIGH = -708.0, 709.0
# 1/k! for k = 0 ... 13.
_COEFFS = tuple(1.0 / math.factorial(k) for k in range(14))
(_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10, _C11, _C12, _C13) = _COEFFS


def polynomial(r):
    """e**r for |r| <= ln2 / 2: the Taylor polynomial of degree 13; floats or arrays."""
    # Arithmetic operators only: exp_with runs it on arrays and, in the compiled
    # engine, on vectors of seeds (compare/vector_ir.py).
    r2 = r * r
    r4 = r2 * r2
    low = (_C2 + _C3 * r) + (_C4 + _C5 * r) * r2  # degrees 2-5, over r^2
    mid = (_C6 + _C7 * r) + (_C8 + _C9 * r) * r2  # 6-9, over r^6
    high = (_C10 + _C11 * r) + (_C12 + _C13 * r) * r2  # 10-13, over r^10
    tail = (low + mid * r4) + high * (r4 * r4)
    return (tail * r + _C1) * r + _C0


def exp(x: float) -> float:
    """e**x for a float, bit-identical to :func:`exp_array` element by element."""
    if not _LOW <= x <= _HIGH:
        if x != x:
            return x
        return 0.0 if x < 0.0 else math.inf
    n = math.floor(x * _INV_LN2 + 0.5)
    r = (x - n * _LN2_HI) - n * _LN2_LO
    return math.ldexp(polynomial(r), n)


def exp_with(ops, x):
    """
    e**x element-wise with ``ops``' functions: :func:`exp`'s operations, branch-free.

    ``ops`` gives ``where``, ``all_of``, ``floor`` and ``pow2`` (2^n for a
    whole n); :func:`exp_array` runs it on arrays and the compiled engine on
    vectors of seeds. The scaling by 2^n is exact (the result is a normal float
    for x in [-708, 709]), so this is ``ldexp`` of :func:`exp`.
    """
    inside = ops.all_of(x >= _LOW, x <= _HIGH)
    xc = ops.where(inside, x, 0.0)
    n = ops.floor(xc * _INV_LN2 + 0.5)
    r = (xc - n * _LN2_HI) - n * _LN2_LO
    y = polynomial(r) * ops.pow2(n)
    return ops.where(inside, y, ops.where(x < 0.0, 0.0, ops.where(x > 0.0, math.inf, x)))


class _Arrays:
    """The functions :func:`exp_with` needs, on arrays."""

    where = staticmethod(np.where)
    floor = staticmethod(np.floor)

    @staticmethod
    def all_of(*masks):
        return np.logical_and.reduce(masks)

    @staticmethod
    def pow2(n):
        return np.ldexp(1.0, n.astype(np.int32))


def exp_array(x) -> np.ndarray:
    """e**x element-wise for an array, bit-identical to :func:`exp` on each element."""
    return exp_with(_Arrays, np.asarray(x, dtype=float))
