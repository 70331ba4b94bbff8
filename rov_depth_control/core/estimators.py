"""
Online disturbance estimators d_hat behind one interface (Algs. 1-3).

Every estimator sees, once per control step, an :class:`EstimatorInput`:
the latest state, the sliding variable sigma = e_dot + lam e and the training
target f = u - m z_ddot (Algs. 1-3, "f <- u - m z_ddot"), the force the model
of Eq. 4 did not explain. It first trains on (features, f), then returns
d_hat = w . features for the next control step.

One implementation serves one run and a batch of runs: inputs are floats
(one vehicle) or arrays of shape (B,) (B independent vehicles, e.g. Monte
Carlo seeds). Weights are kept as a list of n columns, each a float or an
array of shape (B,), so the per-sample algebra is the same code in both
cases, and a single run does not pay numpy's per-call cost on 1-element arrays.
Both use only correctly rounded operations (``exp`` from :mod:`.fpmath`, no
``log`` or ``pow``), so a batch equals its single runs bit for bit on any CPU.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Mapping, Tuple

import numpy as np

from . import fpmath
from .estimator_base import dot, Estimator, NoEstimator
from .normal_equations import ldl_solve, window_sums
from .observers import DisturbanceObserver, ExactModel, Indi, NaiveIndi

# Smallest diagonal added to the normal equations of Alg. 3 (see RbfPseudoinverse).
_RIDGE = 1e-9

# Below this squared feature norm no neuron is active and a sample carries no
# information about the weights; normalizing by it would blow the step up.
MIN_FEATURE_NORM2 = 1e-9


class _NormalizedInnerLoop(Estimator):
    """
    The inner loop of Algs. 1-2 (``while e > threshold``), in closed form.

    Each inner iteration is w <- w + eta r x / |x|^2 (Eq. 7 with the learning
    rate normalized by |x|^2, i.e. NLMS), which multiplies the residual
    r = f - w.x by exactly q = 1 - eta: for 0 < eta < 2 it can never diverge,
    whatever the size of x. After n iterations w has moved by
    (1 - q^n) r0 x / |x|^2, so the loop is evaluated without looping: n is the
    first count with (q^n r0)^2 / 2 <= threshold, capped at max_iterations.
    q^n comes from a table (n is a whole number), and n from comparing |r0|
    with the table's thresholds, so no ``log`` or ``pow`` is involved.
    """

    OWN_PARAMETERS = ('learning_rate', 'train_threshold', 'train_max_iterations')
    RUN_VALUES = ('r_stop',)
    RUN_TABLES = ('q_pow', 'r_limits')

    def __init__(self, values, batch=None):
        self.eta = float(values['learning_rate'])
        self.threshold = float(values['train_threshold'])
        self.max_iterations = int(values['train_max_iterations'])
        self.r_stop = math.sqrt(2.0 * self.threshold)
        self._q = 1.0 - self.eta  # residual factor per inner iteration
        q_abs = [abs(self._q) ** n for n in range(self.max_iterations + 1)]
        self.q_pow = [self._q ** n for n in range(self.max_iterations + 1)]
        # |q^n r0| <= r_stop  <=>  |r0| <= r_stop / |q|^n: ascending in n.
        self.r_limits = [self.r_stop / p if p > 0.0 else math.inf for p in q_abs[:-1]]
        super().__init__(values, batch)
        self.last_iterations = self.ops.zeros(batch)

    def train(self, phi, target, ok):
        ops = self.ops
        norm2 = dot(phi, phi)
        r0 = target - dot(self.weights, phi)
        a = abs(r0)
        big = norm2 > MIN_FEATURE_NORM2
        # n: the first n whose limit is >= |r0| (0 within r_stop); none without an
        # active neuron (|x|^2 at most the least) or for a rejected sample.
        n = ops.where(ok & big & (a > self.r_stop), ops.count_below(self.r_limits, a), 0)
        self.last_iterations = n * 1.0
        q_n = ops.lookup(self.q_pow, n)
        gain = (1.0 - q_n) * r0 / ops.where(big, norm2, MIN_FEATURE_NORM2)
        self.weights = [w + gain * p for w, p in zip(self.weights, phi)]


class Perceptron(_NormalizedInnerLoop):
    """Rosenblatt's perceptron, Eq. 5 and Alg. 1: d_hat = b + w1 z + w2 z_dot."""

    kind = 'perceptron'
    COMPILED = True
    n_weights = 3

    def features(self, inp):
        return [self.ops.ones(self.batch), inp.z, inp.z_dot]


class _Rbf:
    """Gaussian RBF layer of Eq. 11 on sigma: phi_i = exp(-(sigma - c_i)^2 / (2 gamma^2))."""

    OWN_PARAMETERS = ('rbf_centers', 'rbf_width')
    RUN_VALUES = ('rbf_k',)
    RUN_TABLES = ('centers',)

    def _init_rbf(self, values):
        self.centers = [float(c) for c in values['rbf_centers']]
        self.width = float(values['rbf_width'])
        self.rbf_k = -0.5 / self.width ** 2
        self.n_weights = len(self.centers)

    def features(self, inp):
        s, k = inp.sigma, self.rbf_k
        return self.ops.exp_all([k * (d := s - c) * d for c in self.centers])


class RbfGradientDescent(_Rbf, _NormalizedInnerLoop):
    """RBF network of Eq. 6 trained by gradient descent (delta rule), Eq. 7 and Alg. 2."""

    kind = 'rbf_gd'
    COMPILED = True

    def __init__(self, values, batch=None):
        self._init_rbf(values)
        super().__init__(values, batch)


class RbfPseudoinverse(_Rbf, Estimator):
    """
    RBF network of Eq. 6 with regularized least squares, Eqs. 8-10 and Alg. 3.

    w = (G^T G + phi G_c)^-1 G^T f over the last ``pinv_window`` samples, with
    G_c[i, j] = phi(c_i, c_j) (Haykin's regularization network). A step updates
    the window's sums by two outer products (the leaving and the entering row;
    all N of them once per wrap of the window) and solves n x n by LDL^T.
    """

    kind = 'rbf_pinv'

    OWN_PARAMETERS = ('pinv_regularization', 'pinv_window')

    def __init__(self, values, batch=None):
        self._init_rbf(values)
        self.regularization = float(values['pinv_regularization'])
        self.window = int(values['pinv_window'])
        c = np.asarray(self.centers)
        self.g_c = fpmath.exp_array(self.rbf_k * (c[:, None] - c[None, :]) ** 2)
        # phi G_c of Eq. 9, plus a ridge far below any data term (features are <= 1):
        # with phi = 0 or a numerically singular G_c, a rank-deficient G (e.g. a
        # constant sigma) still gives a unique, minimum-norm-like solution.
        self.regularizer = self.regularization * self.g_c + _RIDGE * np.eye(len(c))
        super().__init__(values, batch)

    def reset(self):
        super().reset()
        n = self.n_weights
        # Ring buffer of augmented rows [phi(sigma_k), f_k] (Eq. 10's G with f beside
        # it); empty rows are zero and add nothing to the normal equations.
        lead = () if self.batch is None else (self.batch,)
        self._normal = np.empty(lead + (n, n + 1))  # [G^T G | G^T f]
        self._lhs = np.empty(lead + (n, n))
        self._gram, self._rhs = self._normal[..., :n], self._normal[..., n]
        if self.batch is not None:
            self._rows = np.zeros(lead + (self.window, n + 1))
            self._products = np.empty(lead + (self.window, n, n + 1))  # per slot, row_i row_j
            # Views made once, not per step: per slot its row as a column and as a row
            # (their product is the outer one) and its products.
            self._outer = [(self._rows[:, q, :n, None], self._rows[:, q, None, :],
                            self._products[:, q, :, :]) for q in range(self.window)]
        else:  # one vehicle: the same sums on floats (normal_equations.WindowSums)
            self._window_sums = window_sums(n)
            self._slot_products = [[0.0] * self._window_sums.size for _ in range(self.window)]
            self._sums = [0.0] * self._window_sums.size
            self._reg_lower = self._window_sums.lower(self.regularizer.tolist())
        self._count = 0
        self.solver_failures = 0

    def train(self, phi, target, ok):
        n = self.n_weights
        slot = self._count % self.window
        self._count += 1
        if self.batch is None:
            return self._train_one(slot, phi, target)
        rows, g = self._rows, self._rows[..., :n]
        normal, (column, row_view, product) = self._normal, self._outer[slot]
        if slot != 0:
            # Eq. 10's sums over the window, updated: the leaving row's products out
            # (kept since it entered), the entering row's in (below).
            np.subtract(normal, product, out=normal)
        # A rejected sample (not ok) enters as a zero row: it changes nothing.
        rows[:, slot, :n] = np.stack(phi, -1)
        rows[:, slot, n] = target
        if slot == 0:
            # At each wrap of the window the sums are recomputed from it, in slot order
            # (a defined order of correctly rounded operations, which the compiled
            # engine repeats; a BLAS product's order is the CPU's): the running sums'
            # rounding never outlives one window.
            np.multiply(g[..., :, :, None], rows[..., :, None, :], out=self._products)
            self._products.sum(axis=-3, out=normal)
        else:
            np.add(normal, np.multiply(column, row_view, out=product), out=normal)
        lhs = np.add(self._gram, self.regularizer, out=self._lhs)  # Eq. 9: G^T G + phi G_c
        # Columns of the batch's matrices: the same code as one vehicle's lists.
        w = np.stack(ldl_solve(self.ops, [[lhs[:, i, j] for j in range(n)]
                                          for i in range(n)],
                               [normal[:, i, n] for i in range(n)]), -1)
        finite = np.isfinite(w).all(axis=-1)
        if not finite.all():
            w = np.where(finite[:, None], w, self._fallback(lhs))
            finite = np.isfinite(w).all(axis=-1)
        old_w = np.stack(self.weights, -1)
        self.weights = list(np.where(finite[:, None], w, old_w).T)

    def _train_one(self, slot, phi, target):
        """:meth:`train` of one vehicle: the batch's sums and solve, entry by entry on floats."""
        sums_of = self._window_sums
        entering = sums_of.products(phi, target)
        if slot == 0:  # the window wrapped: every entry's sum over the slots in slot order
            self._slot_products[0] = entering
            self._sums = np.array(self._slot_products).sum(axis=0).tolist()
        else:
            self._sums = sums_of.update(self._sums, self._slot_products[slot], entering)
            self._slot_products[slot] = entering
        lhs, rhs = sums_of.system(self._sums, self._reg_lower)  # Eq. 9: G^T G + phi G_c
        w = ldl_solve(self.ops, lhs, rhs)
        if not math.isfinite(sum(w)):
            normal = self._normal
            normal[...] = sums_of.full(self._sums)
            w = self._fallback(np.add(self._gram, self.regularizer, out=self._lhs)).tolist()
        if math.isfinite(sum(w)):
            self.weights = w

    def _fallback(self, lhs):
        """Non-finite solution (overflowing sums): minimum-norm least squares instead."""
        self.solver_failures += 1
        with np.errstate(all='ignore'):
            rhs = np.nan_to_num(self._normal[..., self.n_weights])
            return (np.linalg.pinv(np.nan_to_num(lhs)) @ rhs[..., None])[..., 0]


ESTIMATORS: Dict[str, Callable[..., Estimator]] = {
    'none': NoEstimator,
    'perceptron': Perceptron,
    'rbf_gd': RbfGradientDescent,
    'rbf_pinv': RbfPseudoinverse,
    'exact_model': ExactModel,
    'disturbance_observer': DisturbanceObserver,
    'indi': Indi,
    'indi_naive': NaiveIndi,
}


def registry() -> Dict[str, Callable[..., Estimator]]:
    """Return every estimator by name: the built-in ones, then the installed plugins'."""
    from . import plugins  # here: plugins imports params, which imports this module
    found = plugins.registry().estimators
    return {**ESTIMATORS, **{n: p.cls for n, p in found.items()}} if found else ESTIMATORS


def parameters(kind: str) -> Tuple[str, ...]:
    """Return the scenario names estimator ``kind`` reads (OWN_PARAMETERS, NEW_PARAMETERS)."""
    cls = ESTIMATORS[kind] if kind in ESTIMATORS else registry()[kind]  # no plugins at import
    mro = list(reversed(cls.__mro__))
    names = [n for c in mro for n in vars(c).get('OWN_PARAMETERS', ())]
    names += [p.name for c in mro for p in vars(c).get('NEW_PARAMETERS', ())]  # a plugin's
    return tuple(dict.fromkeys(names))


# Every scenario name a built-in estimator reads, in a stable order.
PARAMETERS = tuple(dict.fromkeys(n for kind in ESTIMATORS for n in parameters(kind)))


def all_parameters() -> Tuple[str, ...]:
    """Return every scenario name an estimator reads, the plugins' included."""
    return tuple(dict.fromkeys(n for kind in registry() for n in parameters(kind)))


def make_estimator(kind: str, values: Mapping[str, Any], batch=None) -> Estimator:
    """
    Build the estimator registered as ``kind``; unknown names are refused.

    Parameters
    ----------
    kind : str
        A name of :func:`registry`: :data:`ESTIMATORS` ('none', 'perceptron', ...) or a
        plugin's (core/plugins.py).
    values : mapping
        Scenario parameters (see :mod:`.params`).
    batch : int or None
        None: one vehicle (floats in, float out); an int B: B vehicles (arrays of shape (B,)).

    Returns
    -------
    Estimator

    Raises
    ------
    ValueError
        ``kind`` is not registered (the message lists the known ones).
    PluginError
        ``kind`` is an installed plugin that was left out, or its constructor raised.

    Examples
    --------
    One training step of the perceptron (Alg. 1) on a target f = 5 N: the
    inner loop stops once the residual r satisfies r^2 / 2 <= train_threshold.

    >>> import math
    >>> from rov_depth_control.core.estimator_base import EstimatorInput
    >>> from rov_depth_control.core.params import load_scenario
    >>> values = load_scenario()
    >>> est = make_estimator('perceptron', values)
    >>> d_hat = est.step(EstimatorInput(z=0.0, z_dot=0.1, sigma=0.1, target=5.0))
    >>> abs(d_hat - 5.0) <= math.sqrt(2.0 * values['train_threshold'])
    True

    The exact drag model is c z_dot|z_dot| (c = 250 kg/m): 10 N at 0.2 m/s,
    here for a batch of two vehicles.

    >>> import numpy as np
    >>> oracle = make_estimator('exact_model', values, batch=2)
    >>> inp = EstimatorInput(np.zeros(2), np.array([0.2, -0.2]), np.zeros(2), np.zeros(2))
    >>> np.round(oracle.step(inp), 9).tolist()
    [10.0, -10.0]
    >>> make_estimator('kalman', values)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: unknown estimator 'kalman' (known: none, perceptron, ...)

    """
    cls = ESTIMATORS.get(kind)
    if cls is not None:
        return cls(values, batch)
    from . import plugins
    reg = plugins.registry()
    plugin = reg.estimators.get(kind)
    if plugin is None:
        why = reg.problem('estimator', kind)  # an installed plugin left out, and why
        if why:
            raise plugins.PluginError(why)
        raise ValueError(f"unknown estimator '{kind}' (known: {', '.join(registry())})")
    return plugins.built(plugin, values, batch)
