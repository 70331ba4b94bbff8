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

from ..core import plant, sensors
from ..core.simulation import NS

# The files whose functions are compiled: a change of any names a new cache.
_SOURCES = ('jit.py', 'kernels.py', 'kernel_estimators.py', 'lanes.py', 'subset.py',
            'vector_ir.py')


def _sources_digest() -> str:
    """Return a hash of the compiled files, the core and the traced plugins: a name per version."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted([*(here / n for n in _SOURCES), *(here.parent / 'core').glob('*.py')]):
        digest.update(path.read_bytes())
    for name, path in _plugin_sources():  # their steps are traced into the kernels
        digest.update(name.encode() + b'\0' + Path(path).read_bytes())
    return digest.hexdigest()[:16]


def _plugin_sources():
    """Return (name, source file) of each installed estimator plugin the kernels run."""
    import inspect
    from .subset import compiled_plugins
    return sorted((name, inspect.getsourcefile(p.cls)) for name, p in compiled_plugins().items())


_DIGEST = _sources_digest()
_BASE = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
os.environ.setdefault('NUMBA_CACHE_DIR', str(_BASE / 'rov_depth_control' / 'numba'))
# Ours first, then numba's own locators in numba's order (for any other code).
os.environ.setdefault('NUMBA_CACHE_LOCATOR_CLASSES', ','.join((
    f'{__name__}.SourcesLocator', 'UserProvidedCacheLocator', 'InTreeCacheLocator',
    'UserWideCacheLocator', 'IPythonCacheLocator', 'ZipCacheLocator')))
import numba  # noqa: E402, I100, I202  (after NUMBA_* above: numba reads them on import)
from numba.core import caching, config  # noqa: E402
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
# The core's functions the kernels run, compiled (their floats' branch).
rk4 = inline(plant.rk4)
dead_zone = inline(plant.dead_zone)
saturate = inline(plant.saturate)
thruster_response = inline(plant.thruster_response)
thrust_curve = inline(plant.thrust_curve)
force_sum = inline(plant.force_sum)
ghk_step = inline(sensors.ghk_step)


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


@inline
def quantize(z, resolution):
    """sensors.quantize with floor kept as a float (math.floor's int does not vectorize)."""
    return np.floor(z / resolution + 0.5) * resolution
