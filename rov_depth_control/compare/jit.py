"""
numba for the compiled engine: its cache, its decorators, the core's scalar functions compiled.

``jit`` compiles a kernel; ``inline`` a per-seed helper, inlined into its
caller (a call would pass arrays with their reference counts, several times
per seed and step). Compiled code is cached on disk (numba's cache) under a
directory named by a hash of the compiled files and the core's sources, so a
change of either never loads a stale kernel.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

from ..core import fpmath, plant, sensors
from ..core.simulation import NS

# The files whose functions are compiled: a change of any names a new cache.
_SOURCES = ('jit.py', 'kernels.py', 'kernel_estimators.py')


def _cache_dir() -> str:
    """Return a numba cache directory per version of the kernels and the core they repeat."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted([*(here / n for n in _SOURCES), *(here.parent / 'core').glob('*.py')]):
        digest.update(path.read_bytes())
    base = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
    return str(base / 'rov_depth_control' / 'numba' / digest.hexdigest()[:16])


os.environ.setdefault('NUMBA_CACHE_DIR', _cache_dir())
import numba  # noqa: E402, I100, I202  (after NUMBA_CACHE_DIR: numba reads it on import)

jit = numba.njit(cache=True, nogil=True, error_model='numpy')
# Per-seed helpers are inlined into the kernel (a call would pass arrays with their
# reference counts, several times per seed and step).
inline = numba.njit(cache=True, nogil=True, error_model='numpy', inline='always')
NS_F = float(NS)
exp = inline(fpmath.exp)
rk4 = inline(plant.rk4)
quantize = inline(sensors.quantize)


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
