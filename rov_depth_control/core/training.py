"""
The estimator's training sample of Algs. 1-3: what it learns from, and when.

At a control tick the estimator learns from the latest plant sample j
(:mod:`.schedule`): the state, sigma = e_dot + lam e, and the target
f = u - m z_ddot ("f <- u - m z_ddot"), the force the model m z_ddot = u did
not explain, with u the thrust over the step that produced z_ddot (the step
starting at t_j - Tp). Which thrust is ``estimator_thrust``'s choice:
``applied``, what the thrusters delivered after dead zone, saturation and lag
(only a vehicle that measures its thrust knows it), or ``commanded``, the
command in effect over that step (all a T200's ESC lets a controller know).
Where the thrusters are ideal both are the same number. Sample 0 has no step
behind it: nothing to learn. ROS-free: the estimator node and
:mod:`.simulation` use it alike.
"""

from __future__ import annotations

import math
from typing import Tuple

from . import law, schedule
from .estimator_base import EstimatorInput

ESTIMATOR_THRUSTS = ('applied', 'commanded')


def has_step_behind(t_j_ns: int, t_p_ns: int) -> bool:
    """Whether plant sample ``t_j_ns`` came out of a step (t_j >= Tp), i.e. has a target."""
    return t_j_ns >= t_p_ns


def uses_applied_thrust(values) -> bool:
    """Whether the target's u is the applied thrust (``estimator_thrust`` = applied)."""
    return values['estimator_thrust'] == 'applied'


def command_tick_for_sample(t_j_ns: int, t_p_ns: int, t_c_ns: int) -> int:
    """
    Return the control tick whose command was in effect over the step ending at sample t_j.

    The step starts at t_j - Tp (:func:`schedule.tick_for_step`); its command
    is /rov/thrust stamped with that tick's time (``estimator_thrust`` =
    commanded). Always an earlier tick than the one that uses sample t_j.
    """
    return schedule.tick_for_step(t_j_ns // t_p_ns - 1, t_p_ns, t_c_ns)


def target(u_applied, mass: float, z_ddot):
    """Return f = u - m z_ddot of Algs. 1-3 [N]; floats or arrays of shape (B,)."""
    return u_applied - mass * z_ddot


def sample(z, z_dot, z_ddot, ref, u_applied, mass: float, lam: float) -> EstimatorInput:
    """
    Return the estimator's input for plant sample ``(z, z_dot, z_ddot)`` and reference ``ref``.

    Parameters
    ----------
    z, z_dot, z_ddot : float or array (B,)
        The plant sample [m, m/s, m/s^2].
    ref : Reference
        The reference of the tick.
    u_applied : float or array (B,)
        The thrust over the step that produced the sample [N], applied or
        commanded (``estimator_thrust``).
    mass, lam : float
        The model's m [kg] and the law's lambda [1/s].

    """
    e, e_dot = law.tracking_error(z, z_dot, ref)
    return EstimatorInput(z, z_dot, law.sliding_variable(e, e_dot, lam),
                          target(u_applied, mass, z_ddot), u_applied)


def screen(inp: EstimatorInput, limit: float) -> Tuple[EstimatorInput, bool]:
    """
    (input, rejected): a finite target beyond ``limit`` [N] becomes NaN, not learned from.

    A sanity bound on received messages (one float): the core estimators
    refuse non-finite samples themselves, so NaN means "no training".
    """
    if math.isfinite(inp.target) and abs(inp.target) > limit:
        return inp._replace(target=math.nan), True
    return inp, False
