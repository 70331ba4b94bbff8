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
# 1/k! for k = 13 ... 0, the Horner order.
_COEFFS = tuple(1.0 / math.factorial(k) for k in range(13, -1, -1))
(_C13, _C12, _C11, _C10, _C9, _C8, _C7, _C6, _C5, _C4, _C3, _C2, _C1, _C0) = _COEFFS


def polynomial(r: float) -> float:
    """e**r for |r| <= ln2 / 2: the Taylor polynomial of degree 13 by Horner's rule."""
    # Written out: one expression is several times faster in Python than a loop,
    # and the compiled engine (compare/jit.py) compiles this very function.
    return ((((((((((((_C13 * r + _C12) * r + _C11) * r + _C10) * r + _C9) * r + _C8) * r
                  + _C7) * r + _C6) * r + _C5) * r + _C4) * r + _C3) * r + _C2) * r
            + _C1) * r + _C0


def exp(x: float) -> float:
    """e**x for a float, bit-identical to :func:`exp_array` element by element."""
    if not _LOW <= x <= _HIGH:
        if x != x:
            return x
        return 0.0 if x < 0.0 else math.inf
    n = math.floor(x * _INV_LN2 + 0.5)
    r = (x - n * _LN2_HI) - n * _LN2_LO
    return math.ldexp(polynomial(r), n)


def exp_array(x) -> np.ndarray:
    """e**x element-wise for an array, bit-identical to :func:`exp` on each element."""
    x = np.asarray(x, dtype=float)
    inside = (x >= _LOW) & (x <= _HIGH)
    xc = np.where(inside, x, 0.0)
    n = np.floor(xc * _INV_LN2 + 0.5)
    r = (xc - n * _LN2_HI) - n * _LN2_LO
    # Horner in place: the same operations as exp's, without a temporary per step.
    p = np.full_like(r, _COEFFS[0])
    for c in _COEFFS[1:]:
        np.multiply(p, r, out=p)
        np.add(p, c, out=p)
    out = np.ldexp(p, n.astype(np.int32))
    if not inside.all():
        out = np.where(inside, out, np.where(x < 0.0, 0.0, np.where(x > 0.0, math.inf, x)))
    return out
