"""
Whether an estimator's step is in the compiled subset: a dry run on stand-in values.

A class that sets ``COMPILED = True`` promises that its step uses only
``self.ops``, arithmetic and comparisons on its input, its weights and its
RUN_VALUES and RUN_TABLES (core/estimator_base.py). The compiled engine runs
such a step on vectors of seeds (:mod:`.lanes`), where a numpy call, an
``if`` on a value or a float conversion cannot work. :func:`refusal` runs the
step once on :class:`Stand` values, which allow exactly those operations and
raise on any other, so that a plugin that breaks the promise flies the numpy
engine with one line saying why, instead of breaking the kernels' compile for
every cell. No numba here: the kernels' cache name (:mod:`.jit`) needs it
before numba is imported.
"""

from __future__ import annotations

from typing import Optional
import warnings

from ..core import elementwise, estimator_base, estimators, plugins


class NotInSubset(TypeError):
    """An operation the compiled subset does not have."""


def _operation(kind: str):
    """Return an operator method giving a Stand of ``kind`` (the other operand checked)."""
    def method(self, other=None):
        if other is not None and not isinstance(other, (Stand, int, float)):
            raise NotInSubset(f'an operation with a {type(other).__name__}')
        return Stand(kind)
    return method


class Stand:
    """A stand-in for one quantity of a group of seeds: the compiled subset's operations only."""

    __slots__ = ('kind',)

    def __init__(self, kind: str = 'float'):
        self.kind = kind

    __add__ = __radd__ = __sub__ = __rsub__ = _operation('float')
    __mul__ = __rmul__ = __truediv__ = __rtruediv__ = _operation('float')
    __neg__ = __abs__ = _operation('float')
    __gt__ = __lt__ = __ge__ = __le__ = __eq__ = __ne__ = _operation('mask')
    __and__ = __rand__ = _operation('mask')
    __hash__ = None

    def __bool__(self):
        raise NotInSubset('a value tested in an if (self.ops.where chooses per seed)')

    def __float__(self):
        raise NotInSubset('a value converted to a Python float')

    def __array__(self, *args, **kwargs):
        raise NotInSubset('numpy called on a value')

    def __array_ufunc__(self, *args, **kwargs):
        raise NotInSubset('numpy called on a value')

    def __iter__(self):
        raise NotInSubset('a value iterated')


class _Table:
    """A table (RUN_TABLES): n entries when iterated, usable in count_below and lookup."""

    def __init__(self, n: int):
        self.n = n

    def __iter__(self):
        return (Stand() for _ in range(self.n))

    def __len__(self):
        return self.n


class _Ops:
    """:class:`.vector_ir.VectorOps`' functions on Stand values."""

    def _check(self, *xs):
        for x in xs:
            if not isinstance(x, (Stand, int, float)):
                raise NotInSubset(f'ops given a {type(x).__name__}')

    def exp_all(self, xs):
        self._check(*xs)
        return [Stand() for _ in xs]

    def isfinite(self, x):
        self._check(x)
        return Stand('mask')

    def where(self, cond, a, b):
        self._check(cond, a, b)
        return Stand()

    def masked(self, mask, xs):
        self._check(mask, *xs)
        return [Stand() for _ in xs]

    def all_of(self, *masks):
        self._check(*masks)
        return Stand('mask')

    def count_false(self, mask):
        return 0

    def clip(self, x, lo, hi):
        self._check(x, lo, hi)
        return Stand()

    def clip_all(self, xs, lim):
        self._check(*xs, lim)
        return [Stand() for _ in xs]

    def count_below(self, table, a):
        self._check(a)
        return Stand('index')

    def lookup(self, table, i):
        self._check(i)
        return Stand()

    def ones(self, batch):
        return Stand()

    def zeros(self, batch):
        return Stand()


def sized(cls) -> bool:
    """Whether the network's size is the instance's (1 to 8), not its class's (n_weights)."""
    return not any('n_weights' in vars(c) for c in cls.__mro__
                   if c is not estimator_base.Estimator)


def refusal(cls) -> Optional[str]:
    """Return why the step of estimator class ``cls`` is not in the compiled subset, or None."""
    n = 2 if sized(cls) else cls.n_weights
    est = object.__new__(cls)
    floats, tables = estimator_base.run_values(cls)
    est.__dict__.update(ops=_Ops(), batch=8, rejected=0, n_weights=n,
                        weights=[Stand() for _ in range(n)])
    for name in floats:
        setattr(est, name, Stand())
    for name in tables:
        setattr(est, name, _Table(n))
    if getattr(cls, 'RUN_LENGTH', None):
        setattr(est, cls.RUN_LENGTH, 2)
    inp = estimator_base.EstimatorInput(*(Stand() for _ in range(5)))
    stateful = bool(elementwise.run_state(cls))
    try:
        if stateful:  # its own reset, then a first step and one after it (lanes._stateful)
            cls.reset(est)
            cls.step(est, inp)
        d_hat = cls.step(est, inp)
    except Exception as exc:  # noqa: B902 (any failure: not in the subset, and why)
        return f'{type(exc).__name__}: {exc}'
    for name in elementwise.run_state(cls):
        value = getattr(est, name, None)
        if not all(isinstance(v, Stand) for v in (value if isinstance(value, tuple)
                                                  else (value,))):
            return f'its state {name} is not a value or a tuple of values after a step'
    weights = getattr(est, 'weights', None)
    if not isinstance(d_hat, Stand):
        return f'its step returned a {type(d_hat).__name__}'
    if not isinstance(weights, list) or len(weights) != n or not all(
            isinstance(w, Stand) for w in weights):
        return f'its weights are not {n} values after a step'
    return None


# (the registry, its compiled plugins) of the last call: one check and warning per registry.
_CHECKED = (None, {})


def compiled_plugins():
    """
    Return the installed estimator plugins whose step the kernels run, by name.

    Those that set COMPILED and pass :func:`refusal`; one that sets it and
    fails gets one warning line naming it, and flies the numpy engine.
    """
    global _CHECKED
    reg = plugins.registry()
    if _CHECKED[0] is reg:
        return _CHECKED[1]
    out = {}
    for name, plugin in reg.estimators.items():
        if not plugin.cls.COMPILED:
            continue
        why = refusal(plugin.cls)
        if why is None:
            out[name] = plugin
        else:
            warnings.warn(f'{plugin.label} sets COMPILED but its step is not in the compiled '
                          f'subset ({why}): it flies the numpy engine', plugins.PluginWarning,
                          stacklevel=2)
    _CHECKED = (reg, out)
    return out


def compiled_kinds():
    """Return the estimators the kernels run (COMPILED, checked), built-in first, in id order."""
    found = compiled_plugins()
    return tuple(k for k, cls in estimators.registry().items()
                 if cls.COMPILED and (k in estimators.ESTIMATORS or k in found))
