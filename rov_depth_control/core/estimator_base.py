"""
The estimators' interface (Algs. 1-3): what each sees per control step, and the base class.

Every estimator sees, once per control step, an :class:`EstimatorInput`:
the latest state, the sliding variable sigma = e_dot + lam e and the training
target f = u - m z_ddot (Algs. 1-3, "f <- u - m z_ddot"), the force the model
of Eq. 4 did not explain. It first trains on (features, f), then returns
d_hat = w . features for the next control step. Floats (one vehicle) or
arrays of shape (B,) (a batch), the same code; the kinds and their registry
are :mod:`.estimators`'.
"""

from __future__ import annotations

import math
import operator
from typing import Any, List, Mapping, NamedTuple, Tuple

from . import elementwise
from .elementwise import run_values  # noqa: F401 (the estimators' RUN_VALUES)


class EstimatorInput(NamedTuple):
    """
    z [m], z_dot [m/s], sigma [m/s], target f [N], thrust u [N]; floats or arrays (B,).

    ``thrust`` is the u of the target f = u - m z_ddot (None where unknown:
    only an estimator that separates u from z_ddot, INDI, needs it).
    """

    z: Any
    z_dot: Any
    sigma: Any
    target: Any
    thrust: Any = None


class Estimator:
    """
    Interface: ``step(inp) -> d_hat``, ``reset()``, ``weights`` (n columns).

    Parameters
    ----------
    values : mapping
        Scenario parameters (see :mod:`.params`).
    batch : int or None
        None for one vehicle on floats, B for B vehicles on arrays.

    """

    kind = 'abstract'
    n_weights = 0
    OWN_PARAMETERS = ('weight_limit',)  # scenario names this class reads; its bases add theirs
    # What a step reads of the estimator besides its weights, named (each class adds
    # its own; :func:`run_values`): floats, and tables (float sequences). The compiled
    # engine hands the same names to this class's own step on vector values.
    RUN_VALUES = ('weight_limit',)
    RUN_TABLES: Tuple[str, ...] = ()
    # True: the step uses only ``self.ops``, arithmetic and comparisons on its inputs,
    # weights, RUN_VALUES and RUN_TABLES (no numpy call, no branch on a value), so the
    # compiled engine runs it on vectors of seeds (compare/lanes.py). A class that
    # sets n_weights as a class attribute has that many; else the instance's, 1 to 8.
    COMPILED = False

    def __init__(self, values: Mapping[str, Any], batch=None):
        self.batch = batch
        self.ops = elementwise.ops_for(batch)
        self.weight_limit = float(values['weight_limit'])
        self.reset()

    def reset(self) -> None:
        """Back to the initial weights: zero, i.e. no disturbance assumed."""
        self.weights: List[Any] = [self.ops.zeros(self.batch) for _ in range(self.n_weights)]
        self.rejected = 0

    def features(self, inp: EstimatorInput) -> List[Any]:
        """Return the network's inputs as n columns."""
        raise NotImplementedError

    def train(self, phi: List[Any], target, ok) -> None:
        """Learn from features ``phi`` and ``target`` where ``ok`` (inputs finite)."""
        raise NotImplementedError

    def step(self, inp: EstimatorInput):
        """Train on this sample, then return d_hat [N] (NaN where the input is not finite)."""
        if self.batch is None:  # one vehicle: sample() and estimate() on floats, no masks
            phi = self.features(inp)
            if not math.isfinite(sum(phi, inp.z + inp.z_dot + inp.sigma + inp.target)):
                self.rejected += 1  # not trained on, no estimate
                return math.nan
            self.train(phi, inp.target, True)
            self.weights = w = elementwise.ScalarOps.clip_all(self.weights, self.weight_limit)
            return dot(w, phi)
        phi, target, ok = self.sample(inp)
        self.rejected += self.ops.count_false(ok)
        self.train(phi, target, ok)
        return self.estimate(phi, ok)

    def sample(self, inp: EstimatorInput):
        """
        Return the features, the target and ``ok``; where ``ok`` is false, a zero sample.

        One test for all inputs: a sum is finite iff every term is (or it
        overflowed, which is as absurd an input). Non-finite inputs are not
        learned from (a NaN would poison every weight): a batch trains on a
        zero sample there, which changes no weight of Algs. 1-3.
        """
        phi = self.features(inp)
        ops = self.ops
        ok = ops.isfinite(sum(phi, inp.z + inp.z_dot + inp.sigma + inp.target))
        return ops.masked(ok, phi), ops.where(ok, inp.target, 0.0), ok

    def estimate(self, phi: List[Any], ok):
        """Clip the weights to the weight limit; return d_hat = w . phi, NaN where not ``ok``."""
        ops = self.ops
        self.weights = w = ops.clip_all(self.weights, self.weight_limit)
        return ops.where(ok, dot(w, phi), math.nan)


def dot(a: List[Any], b: List[Any]):
    """Return the sum of the products of two lists of columns (a feature layer's output)."""
    return sum(map(operator.mul, a, b))


class NoEstimator(Estimator):
    """Conventional FL: d_hat = 0."""

    kind = 'none'
    n_weights = 0
    COMPILED = True

    def step(self, inp):
        return self.ops.zeros(self.batch)
