"""
Estimators that learn nothing: the exact drag model, INDI and the disturbance observer.

INDI comes twice: as published (:class:`Indi`) and as the paper's naive
target (:class:`NaiveIndi`).

The baselines the paper's networks (:mod:`.estimators`) are compared with, behind
the same interface (:class:`.estimator_base.Estimator`) and in the same registry.
"""

from __future__ import annotations

import math


from . import fpmath, plant
from .estimator_base import Estimator


class ExactModel(Estimator):
    """
    An oracle, not an estimator: d_hat = c z_dot|z_dot| with the plant's true c.

    The drag term of Eq. 3 exactly (F_ext not included: nothing models it), so
    FL with it is the best any estimator of the drag can do; with no noise and
    no F_ext only the initial transient's error remains.
    """

    kind = 'exact_model'
    n_weights = 0
    COMPILED = True

    OWN_PARAMETERS = ('drag_coefficient', 'plant_drag_scale')
    RUN_VALUES = ('drag',)

    def __init__(self, values, batch=None):
        self.drag = float(values['drag_coefficient']) * float(values['plant_drag_scale'])
        super().__init__(values, batch)

    def step(self, inp):
        """Return c z_dot|z_dot| [N] (NaN where z_dot is not finite)."""
        return self.drag * inp.z_dot * abs(inp.z_dot)


class NaiveIndi(Estimator):
    """
    The paper's target as an estimate: d_hat = f = u - m z_ddot of the latest sample.

    Nothing is learned: the force the model m z_ddot = u did not explain at
    the latest sample is the estimate for the next tick. This pairs the
    latest thrust with the latest z_ddot whatever the sensors' latency and
    the thrusters' response, as Algs. 1-3's target does; it is INDI only
    where both are instantaneous (:class:`Indi` is INDI as published). The
    perceptron and the gradient-descent RBF network fit the latest sample to
    the threshold, so their d_hat is within sqrt(2 threshold) of this one.
    """

    kind = 'indi_naive'
    n_weights = 0
    COMPILED = True

    def step(self, inp):
        """Return the target f [N] (NaN where an input is not finite)."""
        ok = self.ops.isfinite(inp.z + inp.z_dot + inp.sigma + inp.target)
        return self.ops.where(ok, inp.target, math.nan)


class Indi(Estimator):
    """
    Incremental nonlinear dynamic inversion as published: u and z_ddot time-aligned.

    d_hat = F(u_a(t - D) - m z_ddot_m), with z_ddot_m the measured acceleration
    (which arrives ``measurement_delay`` D late), u_a the thrust the
    thrusters delivered, delayed by ``indi_delay`` so that it pairs with the
    acceleration it caused, and F the same first-order low-pass filter on
    both (``indi_filter_cutoff``; 0: none; one linear filter on u and on
    z_ddot is that filter on their difference). Where the vehicle reports
    only its command (``estimator_thrust`` = commanded), u_a is the command
    through the thrusters' dynamics (the nominal saturation, lag and rate
    limit of :mod:`.plant`, stepped once per control tick). The dead zone is
    left out of that model on purpose: it is a static loss of thrust that
    Eq. 4 does not invert, so d_hat must carry it, as it carries any force
    the model lacks. Sieberling,
    Chu and Mulder 2010; Smeur, Chu and de Croon 2016 (both filter u and the
    measured derivative identically and apply the actuator model to u).
    With no delay, ideal thrusters and no filter it is :class:`NaiveIndi`.
    """

    kind = 'indi'
    n_weights = 1
    COMPILED = True

    OWN_PARAMETERS = ('control_rate', 'indi_delay', 'indi_filter_cutoff', 'estimator_thrust',
                      'thrust_limit', 'thruster_time_constant', 'thruster_rate_limit')
    # The thrusters' model (limit, lag gain, rate limit per tick) and the filter's gain;
    # per vehicle, carried on: the model's thrust and u_a of the last lag_ticks + 1
    # ticks (RUN_LENGTH: how many, a whole number of ticks).
    RUN_VALUES = ('limit', 'model_gain', 'max_step', 'gain')
    RUN_STATE = ('thrust', 'history')
    RUN_LENGTH = 'lag_ticks'

    def __init__(self, values, batch=None):
        tc = 1.0 / float(values['control_rate'])
        self.lag_ticks = delay_ticks(float(values['indi_delay']), float(values['control_rate']))
        cutoff = float(values['indi_filter_cutoff'])
        self.gain = 1.0 if cutoff <= 0.0 else 1.0 - fpmath.exp(-2.0 * math.pi * cutoff * tc)
        # The thrusters alone (mass and drag are not theirs): the nominal ones.
        p = plant.PlantParams(mass=1.0, drag_coefficient=0.0,
                              thrust_limit=float(values['thrust_limit']),
                              thruster_time_constant=float(values['thruster_time_constant']),
                              thruster_rate_limit=float(values['thruster_rate_limit']))
        # Only where the vehicle knows just its command: else u is what was applied,
        # and the model is ideal thrusters (no limit, no lag: u itself, exactly).
        commanded = values['estimator_thrust'] == 'commanded'
        self.limit = p.thrust_limit if commanded else math.inf
        self.model_gain = plant.thruster_gain(p, tc) if commanded else 1.0
        self.max_step = p.thruster_rate_limit * tc if commanded else 0.0
        super().__init__(values, batch)

    def reset(self):
        super().reset()
        self.thrust = self.ops.zeros(self.batch)  # the thrusters' model state [N]
        self.history = None  # u_a of the last lag_ticks + 1 ticks, oldest first, once stepped

    def modelled_thrust(self, u):
        """Return the thrust the thrusters deliver for command ``u``, one tick on [N]."""
        return plant.thruster_response(self.thrust, plant.saturate(u, self.limit, self.ops),
                                       self.model_gain, self.max_step, self.ops)

    def step(self, inp):
        """Return d_hat [N] (NaN where an input is not finite)."""
        if inp.thrust is None:
            raise ValueError("the indi estimator needs the sample's thrust "
                             '(EstimatorInput.thrust)')
        ops = self.ops
        where = ops.where
        ok = ops.isfinite(inp.z + inp.z_dot + inp.sigma + inp.target + inp.thrust)
        self.rejected += ops.count_false(ok)
        # A sample that is not finite leaves the thrusters' model where it was.
        self.thrust = thrust = where(ok, self.modelled_thrust(where(ok, inp.thrust, 0.0)),
                                     self.thrust)
        history = self.history
        started = history is not None
        if not started:  # the first step: no thrust before it
            history = (ops.zeros(self.batch),) * (self.lag_ticks + 1)
        self.history = history = history[1:] + (thrust,)
        # f = u - m z_ddot with u replaced by the thrust D earlier: the pair z_ddot was caused by.
        f = inp.target + (history[0] - inp.thrust)
        w = self.weights[0]
        if started:  # the first sample is taken as it is, then filtered
            f = where(self.gain == 1.0, f, w + self.gain * (f - w))
        self.weights = [where(ok, f, w)]
        return where(ok, f, math.nan)


def delay_ticks(delay: float, control_rate: float) -> int:
    """
    Return ``delay`` [s] in control periods; refused unless a whole number of them.

    >>> delay_ticks(0.02, 200.0)
    4
    >>> delay_ticks(0.012, 200.0)
    Traceback (most recent call last):
    ...
    ValueError: indi_delay 0.012 s is not a whole number of control periods (0.005 s)

    """
    n = delay * control_rate
    ticks = round(n)
    if abs(n - ticks) > 1e-9 * max(1.0, n):
        raise ValueError(f'indi_delay {delay:g} s is not a whole number of control periods '
                         f'({1.0 / control_rate:g} s)')
    return int(ticks)


class DisturbanceObserver(Estimator):
    """
    The textbook disturbance observer: d_hat = low-pass filtered f = u - m z_ddot.

    A first-order filter per control tick, d_hat <- d_hat + a (f - d_hat) with
    a = 1 - e^(-2 pi f_c Tc) (the filter's exact discretization at cut-off f_c):
    a constant disturbance is matched exactly in steady state.
    """

    kind = 'disturbance_observer'
    COMPILED = True
    n_weights = 1

    OWN_PARAMETERS = ('control_rate', 'observer_cutoff')
    RUN_VALUES = ('gain',)

    def __init__(self, values, batch=None):
        tc = 1.0 / float(values['control_rate'])
        self.gain = 1.0 - fpmath.exp(-2.0 * math.pi * float(values['observer_cutoff']) * tc)
        super().__init__(values, batch)

    def features(self, inp):
        return [self.ops.ones(self.batch)]

    def train(self, phi, target, ok):
        w = self.weights[0]
        self.weights = [self.ops.where(ok, w + self.gain * (target - w), w)]
