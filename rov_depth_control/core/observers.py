"""
Estimators that learn nothing: the exact drag model, INDI and the disturbance observer.

The baselines the paper's networks (:mod:`.estimators`) are compared with, behind
the same interface (:class:`.estimator_base.Estimator`) and in the same registry.
"""

from __future__ import annotations

import math

import numpy as np

from . import fpmath
from .estimator_base import Estimator


class ExactModel(Estimator):
    """
    An oracle, not an estimator: d_hat = c z_dot|z_dot| with the plant's true c.

    The drag term of Eq. 3 exactly (F_ext not included: nothing models it), so
    FL with it is the best any estimator of the drag can do; with no noise and
    no F_ext only the initial transient's error remains.
    """

    kind = 'exact_model'

    OWN_PARAMETERS = ('drag_coefficient', 'plant_drag_scale')

    def __init__(self, values, batch=None):
        self.drag = float(values['drag_coefficient']) * float(values['plant_drag_scale'])
        super().__init__(values, batch)

    def step(self, inp):
        """Return c z_dot|z_dot| [N] (NaN where z_dot is not finite)."""
        return self.drag * inp.z_dot * abs(inp.z_dot)


class Indi(Estimator):
    """
    Incremental nonlinear dynamic inversion's estimate: d_hat = f = u - m z_ddot of the sample.

    Nothing is learned: the force the model m z_ddot = u did not explain at
    the latest sample is the estimate for the next tick (Sieberling, Chu and
    Mulder 2010; Smeur, Chu and de Croon 2016), i.e. a disturbance observer
    of unit gain (:class:`DisturbanceObserver` with a = 1). The perceptron and
    the gradient-descent RBF network fit the latest sample to the threshold,
    so their d_hat is within sqrt(2 threshold) of this one at every sample.
    """

    kind = 'indi'

    def step(self, inp):
        """Return the target f [N] (NaN where an input is not finite)."""
        ok = self.ops.isfinite(inp.z + inp.z_dot + inp.sigma + inp.target)
        if self.batch is None:
            return inp.target if ok else math.nan
        return np.where(ok, inp.target, np.nan)


class DisturbanceObserver(Estimator):
    """
    The textbook disturbance observer: d_hat = low-pass filtered f = u - m z_ddot.

    A first-order filter per control tick, d_hat <- d_hat + a (f - d_hat) with
    a = 1 - e^(-2 pi f_c Tc) (the filter's exact discretization at cut-off f_c):
    a constant disturbance is matched exactly in steady state.
    """

    kind = 'disturbance_observer'
    n_weights = 1

    OWN_PARAMETERS = ('control_rate', 'observer_cutoff')

    def __init__(self, values, batch=None):
        tc = 1.0 / float(values['control_rate'])
        self.gain = 1.0 - fpmath.exp(-2.0 * math.pi * float(values['observer_cutoff']) * tc)
        super().__init__(values, batch)

    def features(self, inp):
        return [self.ops.ones(self.batch)]

    def train(self, phi, target, ok):
        w = self.weights[0]
        self.weights = [self.ops.where(ok, w + self.gain * (target - w), w)]
