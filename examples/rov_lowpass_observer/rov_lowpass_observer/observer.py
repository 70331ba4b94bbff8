"""
A disturbance observer of order n: f = u - m z_ddot through n first-order low-pass stages.

d_hat is the last stage of n identical stages, each x_i <- x_i + a (x_(i-1) - x_i)
with x_0 = f and a = 1 - e^(-2 pi f_c Tc), the exact discretization of a
first-order filter at the cut-off f_c. Each stage passes a constant
unchanged, so a constant disturbance is matched exactly in steady state; a
higher order rejects the accelerometer's noise more steeply above f_c at
the price of more lag below it. Order 1 is rov_depth_control's own
``disturbance_observer``, operation for operation.
"""

from __future__ import annotations

import math

from rov_depth_control.core import fpmath
from rov_depth_control.core.estimator_base import Estimator
from rov_depth_control.core.plugins import Parameter


class LowPassObserver(Estimator):
    """d_hat = f = u - m z_ddot through ``lowpass_order`` low-pass stages at ``lowpass_cutoff``."""

    kind = 'lowpass_observer'  # the entry point's name
    title = 'FL, low-pass observer (example plugin)'
    # The scenario names this class reads: a built-in one and its own two.
    OWN_PARAMETERS = ('control_rate', 'lowpass_cutoff', 'lowpass_order')
    NEW_PARAMETERS = (
        Parameter('lowpass_cutoff', 'float', 20.0,
                  'lowpass_observer: cut-off of each of its low-pass stages [Hz]',
                  0.0, 1e5, True),
        Parameter('lowpass_order', 'int', 2,
                  'lowpass_observer: number of identical first-order stages [-]', 1, 8),
    )

    # Its step is written with self.ops and arithmetic only (the compiled subset), and
    # reads, besides its weights, its gain: rov-depth compare flies it compiled.
    COMPILED = True
    RUN_VALUES = ('gain',)

    def __init__(self, values, batch=None):
        tc = 1.0 / float(values['control_rate'])
        # fpmath.exp: the package's correctly rounded exp, so one vehicle and a batch agree.
        self.gain = 1.0 - fpmath.exp(-2.0 * math.pi * float(values['lowpass_cutoff']) * tc)
        self.n_weights = int(values['lowpass_order'])  # one state per stage
        super().__init__(values, batch)

    def features(self, inp):
        # d_hat = w . features is the last stage's state.
        zero, one = self.ops.zeros(self.batch), self.ops.ones(self.batch)
        return [zero] * (self.n_weights - 1) + [one]

    def train(self, phi, target, ok):
        a, where = self.gain, self.ops.where
        x, stages = target, []
        for w in self.weights:  # a rejected sample (not ok) leaves every stage as it was
            w = where(ok, w + a * (x - w), w)
            stages.append(w)
            x = w
        self.weights = stages
