"""Online disturbance estimators d_hat behind one interface (Algs. 1-3).

Every estimator sees, once per control step, an :class:`EstimatorInput`:
the latest state, the sliding variable sigma = e_dot + lam e and the training
target f = u_prev - m z_ddot_measured (Algs. 1-3, line "f <- u - m z_ddot"),
the force the model of Eq. 4 did not explain. It first trains on (features, f),
then returns d_hat = w . features for the next control step.

All estimators are batched: inputs may be floats (one run) or arrays of shape
(B,) (B independent runs, e.g. Monte Carlo seeds); weights have shape (B, n).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Mapping, NamedTuple

import numpy as np

# Below this squared feature norm no neuron is active and a sample carries no
# information about the weights; normalizing by it would blow the step up.
_MIN_FEATURE_NORM2 = 1e-9


class EstimatorInput(NamedTuple):
    """z [m], z_dot [m/s], sigma [m/s], target f [N]; floats or arrays of shape (B,)."""

    z: Any
    z_dot: Any
    sigma: Any
    target: Any


def _as_batch(x) -> np.ndarray:
    return np.asarray(x, dtype=float).reshape(-1)


class Estimator:
    """Interface: ``step(inp) -> d_hat``, ``reset()``, ``weights`` of shape (B, n)."""

    kind = 'abstract'

    def __init__(self, values: Mapping[str, Any], batch: int = 1):
        self.batch = int(batch)
        self.weight_limit = float(values['weight_limit'])
        self.reset()

    def reset(self) -> None:
        """Back to the initial weights (zero: no disturbance assumed)."""
        self.weights = np.zeros((self.batch, self.n_weights))
        self.rejected = 0

    n_weights = 0

    def features(self, inp: EstimatorInput) -> np.ndarray:
        raise NotImplementedError

    def train(self, phi: np.ndarray, target: np.ndarray, ok: np.ndarray) -> None:
        """Learn from rows ``phi`` (B, n) and targets (B,) where ``ok``."""
        raise NotImplementedError

    def step(self, inp: EstimatorInput):
        """Train on this sample, then return d_hat [N] (float for a single run)."""
        scalar = np.ndim(inp.target) == 0
        phi = self.features(inp)
        target = _as_batch(inp.target)
        # Non-finite inputs are not learned from (a NaN would poison every weight).
        ok = np.isfinite(phi).all(axis=1) & np.isfinite(target)
        if not ok.all():
            self.rejected += int((~ok).sum())
            phi = np.where(ok[:, None], phi, 0.0)
            target = np.where(ok, target, 0.0)
        self.train(phi, target, ok)
        np.clip(self.weights, -self.weight_limit, self.weight_limit, out=self.weights)
        d_hat = np.einsum('bi,bi->b', self.weights, phi)
        d_hat = np.where(ok, d_hat, np.nan)
        return float(d_hat[0]) if scalar else d_hat


class NoEstimator(Estimator):
    """Conventional FL: d_hat = 0."""

    kind = 'none'
    n_weights = 0

    def features(self, inp):
        return np.zeros((self.batch, 0))

    def train(self, phi, target, ok):
        pass

    def step(self, inp):
        return 0.0 if np.ndim(inp.target) == 0 else np.zeros(self.batch)


class _NormalizedInnerLoop(Estimator):
    """The inner loop of Algs. 1-2 (``while e > threshold``), in closed form.

    Each inner iteration is w <- w + eta r x / |x|^2 (Eq. 7 with the learning
    rate normalized by |x|^2, i.e. NLMS), which multiplies the residual
    r = f - w.x by exactly (1 - eta): for 0 < eta < 2 it can never diverge,
    whatever the size of x. After n iterations w has moved by
    (1 - (1 - eta)^n) r0 x / |x|^2, so the loop is evaluated without looping:
    n is the first count with r_n^2 / 2 <= threshold, capped at max_iterations.
    """

    def __init__(self, values, batch=1):
        self.eta = float(values['learning_rate'])
        self.threshold = float(values['train_threshold'])
        self.max_iterations = int(values['train_max_iterations'])
        super().__init__(values, batch)
        self.last_iterations = np.zeros(self.batch, dtype=int)

    def train(self, phi, target, ok):
        norm2 = np.einsum('bi,bi->b', phi, phi)
        ok = ok & (norm2 > _MIN_FEATURE_NORM2)
        r0 = target - np.einsum('bi,bi->b', self.weights, phi)
        n = _iterations_needed(r0, self.eta, self.threshold, self.max_iterations)
        n = np.where(ok, n, 0)
        self.last_iterations = n
        gain = (1.0 - (1.0 - self.eta) ** n) * r0 / np.where(ok, norm2, 1.0)
        self.weights += gain[:, None] * phi


def _iterations_needed(r0, eta, threshold, cap):
    """Smallest n >= 0 with ((1-eta)^n r0)^2 / 2 <= threshold, at most ``cap``."""
    r_stop = math.sqrt(2.0 * threshold)
    a = abs(r0)
    contraction = abs(1.0 - eta)
    with np.errstate(divide='ignore', invalid='ignore'):
        if contraction == 0.0:
            n = np.ones_like(a)
        else:
            n = np.ceil(np.log(r_stop / a) / math.log(contraction))
    n = np.where(a <= r_stop, 0.0, n)
    return np.clip(np.nan_to_num(n, nan=cap, posinf=cap), 0, cap).astype(int)


class Perceptron(_NormalizedInnerLoop):
    """Rosenblatt's perceptron, Eq. 5 and Alg. 1: d_hat = b + w1 z + w2 z_dot."""

    kind = 'perceptron'
    n_weights = 3

    def features(self, inp):
        z, z_dot = _as_batch(inp.z), _as_batch(inp.z_dot)
        z, z_dot = np.broadcast_arrays(z, z_dot)
        return np.stack([np.ones_like(z), z, z_dot], axis=1)


class _Rbf:
    """Gaussian RBF layer of Eq. 11 on sigma: phi_i = exp(-(sigma - c_i)^2 / (2 gamma^2))."""

    def _init_rbf(self, values):
        self.centers = np.asarray(values['rbf_centers'], dtype=float)
        self.width = float(values['rbf_width'])
        self.n_weights = self.centers.size

    def features(self, inp):
        s = _as_batch(inp.sigma)
        if s.size != self.batch:
            s = np.broadcast_to(s, (self.batch,))
        return np.exp(-((s[:, None] - self.centers) ** 2) / (2.0 * self.width ** 2))


class RbfGradientDescent(_Rbf, _NormalizedInnerLoop):
    """RBF network of Eq. 6 trained by gradient descent (delta rule), Eq. 7 and Alg. 2."""

    kind = 'rbf_gd'

    def __init__(self, values, batch=1):
        self._init_rbf(values)
        super().__init__(values, batch)


class RbfPseudoinverse(_Rbf, Estimator):
    """RBF network of Eq. 6 with regularized least squares, Eqs. 8-10 and Alg. 3.

    w = (G^T G + phi G_c)^-1 G^T f over the last ``pinv_window`` samples, with
    G_c[i, j] = phi(c_i, c_j) (Haykin's regularization network). G^T G and
    G^T f are kept as sliding sums, so a step costs O(n^2) plus an n x n solve.
    """

    kind = 'rbf_pinv'

    def __init__(self, values, batch=1):
        self._init_rbf(values)
        self.regularization = float(values['pinv_regularization'])
        self.window = int(values['pinv_window'])
        diff = self.centers[:, None] - self.centers[None, :]
        self.g_c = np.exp(-diff ** 2 / (2.0 * self.width ** 2))
        super().__init__(values, batch)

    def reset(self):
        super().reset()
        n = self.n_weights
        self._rows = np.zeros((self.window, self.batch, n))
        self._targets = np.zeros((self.window, self.batch))
        self._gtg = np.zeros((self.batch, n, n))
        self._gtf = np.zeros((self.batch, n))
        self._count = 0
        self.solver_failures = 0

    def train(self, phi, target, ok):
        slot = self._count % self.window
        if self._count >= self.window:  # the oldest row leaves the window
            old, old_f = self._rows[slot], self._targets[slot]
            self._gtg -= old[:, :, None] * old[:, None, :]
            self._gtf -= old * old_f[:, None]
        phi = np.where(ok[:, None], phi, 0.0)  # a rejected sample enters as a zero row
        self._rows[slot] = phi
        self._targets[slot] = target
        self._gtg += phi[:, :, None] * phi[:, None, :]
        self._gtf += phi * target[:, None]
        self._count += 1
        lhs = self._gtg + self.regularization * self.g_c
        try:
            w = np.linalg.solve(lhs, self._gtf[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            # Singular (phi = 0 and G rank deficient): minimum-norm solution instead.
            self.solver_failures += 1
            w = np.einsum('bij,bj->bi', np.linalg.pinv(lhs), self._gtf)
        finite = np.isfinite(w).all(axis=1)
        self.weights = np.where(finite[:, None], w, self.weights)


ESTIMATORS: Dict[str, Callable[..., Estimator]] = {
    'none': NoEstimator,
    'perceptron': Perceptron,
    'rbf_gd': RbfGradientDescent,
    'rbf_pinv': RbfPseudoinverse,
}


def make_estimator(kind: str, values: Mapping[str, Any], batch: int = 1) -> Estimator:
    """Build the estimator registered as ``kind``; unknown names are refused."""
    try:
        cls = ESTIMATORS[kind]
    except KeyError:
        raise ValueError(f"unknown estimator '{kind}' (known: {', '.join(ESTIMATORS)})") from None
    return cls(values, batch)
