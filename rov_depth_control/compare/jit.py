"""
numba for the compiled engine: its cache, its decorators, the core's scalar functions compiled.

``jit`` compiles a kernel; ``inline`` a per-seed helper, inlined into its
caller (a call would pass arrays with their reference counts, several times
per seed and step). Compiled code is cached on disk (numba's cache) under a
directory named by a hash of the compiled files and the core's sources, so a
change of either never loads a stale kernel, and the same sources load it
wherever they are (another clone, another install): :class:`SourcesLocator`.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

from ..core import fpmath, plant
from ..core.simulation import NS

# The files whose functions are compiled: a change of any names a new cache.
_SOURCES = ('jit.py', 'kernels.py', 'kernel_estimators.py', 'lanes.py', 'vector_ir.py')


def _sources_digest() -> str:
    """Return a hash of the compiled files and the core they repeat: a name per version."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted([*(here / n for n in _SOURCES), *(here.parent / 'core').glob('*.py')]):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


_DIGEST = _sources_digest()
_BASE = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
os.environ.setdefault('NUMBA_CACHE_DIR', str(_BASE / 'rov_depth_control' / 'numba'))
# Ours first, then numba's own locators in numba's order (for any other code).
os.environ.setdefault('NUMBA_CACHE_LOCATOR_CLASSES', ','.join((
    f'{__name__}.SourcesLocator', 'UserProvidedCacheLocator', 'InTreeCacheLocator',
    'UserWideCacheLocator', 'IPythonCacheLocator', 'ZipCacheLocator')))
from llvmlite import ir  # noqa: E402, I100
import numba  # noqa: E402, I100, I202  (after NUMBA_* above: numba reads them on import)
from numba.core import caching, config  # noqa: E402
from numba.extending import intrinsic  # noqa: E402
import numpy as np  # noqa: E402

_PACKAGE = Path(__file__).resolve().parents[1]


class SourcesLocator(caching.UserProvidedCacheLocator):
    """
    numba's cache locator for this package's functions: NUMBA_CACHE_DIR/<sources' hash>.

    numba's own locator names the subdirectory by the source file's absolute
    directory, so a fresh clone compiles again (about 25 s). Here it is named
    by the hash of the sources (a kernel inlines the core's functions, whose
    change numba's per-file check would not see), and numba checks each file's
    content hash: neither depends on where the package is.
    """

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(config.CACHE_DIR, _DIGEST)

    @classmethod
    def from_function(cls, py_func, py_file):
        """Return the locator of a function of this package, else None (numba's next)."""
        if _PACKAGE not in Path(py_file).resolve().parents:
            return None
        return super().from_function(py_func, py_file)


jit = numba.njit(cache=True, nogil=True, error_model='numpy')
# Per-seed helpers are inlined into the kernel (a call would pass arrays with their
# reference counts, several times per seed and step).
inline = numba.njit(cache=True, nogil=True, error_model='numpy', inline='always')
NS_F = float(NS)
polynomial = inline(fpmath.polynomial)
rk4 = inline(plant.rk4)


@inline
def maximum(a, b):
    """np.maximum: NaN if either is."""
    if a != a or b != b:
        return math.nan
    return a if a > b else b


@inline
def clip(x, lo, hi):
    """np.clip: NaN stays NaN."""
    return lo if x < lo else (hi if x > hi else x)


@intrinsic
def _float_bits(typingctx, x):
    """Return the IEEE-754 bits of a float64 as an int64 (a bit cast)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return numba.types.int64(numba.types.float64), codegen


@intrinsic
def _bits_float(typingctx, x):
    """Return the float64 whose IEEE-754 bits are an int64 (a bit cast)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return numba.types.float64(numba.types.int64), codegen


# 2^52 + 1023: n + this is exact for an integer n in [-1022, 1023], and its low
# mantissa bits are then n + 1023, the biased exponent of 2^n.
_POW2_SHIFT = 4503599627371519.0
_POW2_BITS = 0x4330000000000000  # the bits of 2^52


@inline
def exp(x):
    """
    fpmath.exp in a form the compiler vectorizes: the same bits for every x.

    The same reduction (in floats: floor kept as a float) and fpmath.polynomial;
    the scaling by 2^n is a multiplication by 2^n built from its bits instead of
    ldexp (a library call that stops vectorization). Both are exact: within
    [-708, 709] the result is a normal float and n lies in [-1021, 1023].
    """
    inside = x >= fpmath._LOW and x <= fpmath._HIGH
    xc = x if inside else 0.0
    n = np.floor(xc * fpmath._INV_LN2 + 0.5)
    r = (xc - n * fpmath._LN2_HI) - n * fpmath._LN2_LO
    y = polynomial(r) * _bits_float((_float_bits(n + _POW2_SHIFT) - _POW2_BITS) << 52)
    if inside:
        return y
    return x if x != x else (0.0 if x < 0.0 else math.inf)


@inline
def quantize(z, resolution):
    """sensors.quantize with floor kept as a float (math.floor's int does not vectorize)."""
    return np.floor(z / resolution + 0.5) * resolution
