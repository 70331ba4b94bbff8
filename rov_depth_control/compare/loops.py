"""
Tuning stated in the loop's own terms: margins, rise time and overshoot of each law's linear loop.

Every law of :mod:`rov_depth_control.core.law` is linearized on the nominal
plant m z_ddot = u (m = ``mass`` x ``plant_mass_scale``; the drag and F_ext
are disturbances, the thrusters ideal: no saturation, lag, dead band) and
written as a two-degree-of-freedom linear controller acting on the depth z
and the reference z_d with its derivatives,

    u = F(s) z_d - C(s) z,

with z_dot = s z, z_ddot = s^2 z (and the same for z_d). The analysis is in
**continuous time** (Laplace): the laws run at ``control_rate`` (200 Hz) on
samples of a 500 Hz plant, whose sample-and-hold acts as a delay of about
3.4 ms at the loops' frequencies (:func:`sampling_delay`); the continuous
loop leaves it out, so a simulated delay margin is this module's minus that
delay, and a simulated step differs from this module's by its effect.

The loop is broken at the plant input u, where a thruster's or a
computer's delay acts: L(s) = C(s) P(s), P(s) = 1/(m s^2), and the closed
loop is stable when the roots of m s^2 + C(s) (numerators cleared) all have
negative real parts. Per law (e = z - z_d; tracking errors of Eq. 4 and of
core/law.py):

* feedback linearization, Eq. 4, u = m (z_ddot_d - 2 lam e_dot - lam^2 e) + d_hat:
  C = m (2 lam s + lam^2), F = m (s^2 + 2 lam s + lam^2), L = (2 lam s + lam^2)/s^2.
  Every estimator-based FL controller (perceptron, rbf_gd, rbf_pinv, indi,
  indi_naive, exact_model, disturbance_observer, none) has this loop for the
  tracking error as long as d_hat only cancels the disturbance: on the
  nominal plant u - m z_ddot = 0, so the estimators' target carries no
  signal of the loop (exact for the applied thrust, ``estimator_thrust``
  applied; with the commanded thrust the disturbance observer would close a
  loop of its own, not analysed here). They share one row,
  ``feedback_linearization``;
* PID, u = m z_ddot_d - K_D e_dot - K_P e - K_I integral(e):
  C = K_D s + K_P + K_I/s, F = m s^2 + C, L = (K_D s^2 + K_P s + K_I)/(m s^3);
* sliding mode inside its layer and about z_dot = 0 (the drag model
  c z_dot|z_dot| has zero slope there), u = m (z_ddot_d - lam e_dot)
  - (K/phi)(e_dot + lam e): C = (m lam + K/phi) s + (K/phi) lam, F = m s^2 + C;
* ArduSub's cascade (core/ardusub.py), z_dot_t = z_dot_d + kp (z_d - z),
  z_ddot_t = z_ddot_d + kv Fv(s) (z_dot_t - z_dot), a_e = Fa(s) (z_ddot_t - z_ddot),
  u = m A(s) a_e with A = kpa + kia/s + kda s: C = F = m A Fa (s^2 + kv Fv (s + kp)).
  ``ardusub_equal`` has no filters (Fv = Fa = 1); ``ardusub`` has ArduPilot's
  error filters y <- y + alpha (x - y), alpha = dt/(dt + tau), which are the
  backward-Euler discretization of 1/(tau s + 1) with tau = 1/(2 pi f): that
  is the Fv, Fa used here. Its navigation filter is transparent in the
  linear loop: from e = z_m - z^, b^' = -k3 e, v^' = a_m - b^ + k2 e,
  z^' = v^ + k1 e follows (s^3 + k1 s^2 + k2 s + k3) z^ = s a_m
  + (k1 s^2 + k2 s + k3) z_m, so a_m = s^2 z_m (a noiseless, unbiased IMU)
  gives z^ = z_m and v^ = s z_m exactly: the filter's error dynamics are
  driven only by the mismatch between a_m and z_m's second derivative.

The step of the table is a 0.1 m step of the setpoint seen by the feedback
alone: z_d jumps, z_dot_d and z_ddot_d stay 0 (the feed-forward of a true step
is an impulse, which no law applies). On this linear plant it is the
response to an initial error of -0.1 m with the reference at rest, and its
transfer is F_0(s)/(m s^2 + C(s)), F_0 the part of F that acts on z_d itself
(Eq. 4: lam^2/(s + lam)^2, critically damped, no overshoot). With the
package's reference model (core/trajectory.py) and its exact derivatives fed
forward, FL, the PID and sliding mode follow z_d exactly on the nominal
plant (F = m s^2 + C): their step is then the reference model's, not the
loop's; :func:`step_response` gives that response too (``reference_bandwidth``).
The linear models are all rational: numpy polynomials, highest power first.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, List, Mapping, NamedTuple, Optional, Sequence

import numpy as np

from . import lti
from .lti import Rational
from ..core.controllers import CONTROLLERS, FL
from ..core.law import LAWS, make_law
from ..core.schedule import NS, period_ns, sample_for_tick, tick_for_step

STEP = 0.1  # the setpoint step of the table [m]
# The controllers of the table by default: one row per distinct linear loop.
DEFAULT_CONTROLLERS = (FL, 'pid', 'sliding_mode', 'ardusub_equal', 'ardusub')


class LoopRow(NamedTuple):
    """
    One row of the table: a controller's linear loop at its gains.

    Attributes
    ----------
    controller : str
        The controller (``feedback_linearization`` for every FL estimator).
    law : str
        Its law (core/law.py).
    crossover_rad_s : float
        Gain crossover |L(j w_c)| = 1 [rad/s]; of several, the one of the smallest delay margin.
    phase_margin_deg : float
        180 deg + arg L(j w_c), wrapped to (-180, 180] [deg].
    gain_margin_db : float
        -20 log10 |L(j w_p)| at a phase crossover w_p (arg L = -180 deg); of
        several, the nearest to 0 dB; negative: the loop goes unstable when
        its gain is *reduced* by that much (conditionally stable, e.g. the
        PID's 1/s^3 at low frequency); inf if the phase never crosses -180 deg.
    delay_margin_s : float
        The least delay at the plant input that destabilizes the loop,
        min over crossovers of (phase margin mod 2 pi) / w_c [s].
    rise_time_s : float
        10-90 % rise time of the 0.1 m setpoint step [s].
    overshoot_pct : float
        Its overshoot over the final value [%] (0 if none).

    """

    controller: str
    law: str
    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin_db: float
    delay_margin_s: float
    rise_time_s: float
    overshoot_pct: float


class LinearLaw(NamedTuple):
    """A law linearized: u = F(s) z_d - C(s) z, each a :data:`Rational`."""

    law: str
    feedback: Rational  # C(s)
    reference: Rational  # F(s): z_d with its derivatives fed forward
    setpoint: Rational  # F_0(s): the part of F acting on z_d itself


# The laws, linearized (module docstring).

def _over_loop(path: Rational, feedback: Rational, mass: float) -> Rational:
    """Return path / (m s^2 + C): the closed loop from z_d to z."""
    c_num, c_den = feedback
    char = np.polyadd(np.polymul([mass, 0.0, 0.0], c_den), c_num)
    return lti.cancel_origin(np.polymul(path[0], c_den), np.polymul(path[1], char))


def _lowpass(cutoff_hz: float) -> Rational:
    """Return 1/(tau s + 1), tau = 1/(2 pi f), or 1 for no filter (f = 0)."""
    if cutoff_hz <= 0.0:
        return lti.rational([1.0])
    return lti.rational([1.0], [1.0 / (2.0 * math.pi * cutoff_hz), 1.0])


def law_of(controller: str) -> str:
    """Return the law of a controller of core/controllers.py (or of a law's own name)."""
    if controller in CONTROLLERS:
        return CONTROLLERS[controller][0]
    if controller in LAWS:
        return controller
    raise ValueError(f"unknown controller '{controller}' (known: {', '.join(CONTROLLERS)})")


def linear_law(values: Mapping[str, Any], controller: str) -> LinearLaw:
    """
    Return the law of ``controller`` linearized as u = F(s) z_d - C(s) z (module docstring).

    Parameters
    ----------
    values : mapping
        The scenario (core/params.py): ``mass`` and the law's gains.
    controller : str
        A controller of core/controllers.py, or a law's name.

    Returns
    -------
    LinearLaw

    """
    law = law_of(controller)
    # The gains are the core law's own, as it computes them from the scenario.
    made = make_law(dict(values, law=law))
    m = float(values['mass'])
    if law == FL:
        lam = made.params.lam
        # Eq. 4: u = m (z_ddot_d - 2 lam e_dot - lam^2 e).
        feedback = lti.rational([2.0 * m * lam, m * lam * lam])
        return LinearLaw(law, feedback, lti.rational([m, 2.0 * m * lam, m * lam * lam]),
                         lti.rational([m * lam * lam]))
    if law == 'pid':
        kd, kp, ki = made.kd, made.kp, made.ki
        # u = m z_ddot_d - K_D e_dot - K_P e - K_I integral(e), the integral as 1/s.
        return LinearLaw(law, lti.rational([kd, kp, ki], [1.0, 0.0]),
                         lti.rational([m, kd, kp, ki], [1.0, 0.0]),
                         lti.rational([kp, ki], [1.0, 0.0]))
    if law == 'sliding_mode':
        lam, k = made.lam, made.gain / made.boundary
        # Inside the layer: u = m (z_ddot_d - lam e_dot) - (K/phi)(e_dot + lam e).
        d1, d0 = m * lam + k, k * lam
        return LinearLaw(law, lti.rational([d1, d0]), lti.rational([m, d1, d0]),
                         lti.rational([d0]))
    kp, kv, kpa, kia, kda = made.kp, made.kv, made.kpa, made.kia, made.kda
    # y <- y + alpha (x - y), alpha = dt/(dt + tau): backward Euler of 1/(tau s + 1).
    fv, fa = _lowpass(made.velocity_filter_hz), _lowpass(made.acceleration_filter_hz)
    # u = m A Fa (z_ddot_t - z_ddot), z_ddot_t - z_ddot = (s^2 + kv Fv (s + kp)) (z_d - z).
    a = lti.rational([m * kda, m * kpa, m * kia], [1.0, 0.0])
    inner = (np.polyadd(np.polymul([1.0, 0.0, 0.0], fv[1]), np.polymul(kv * fv[0], [1.0, kp])),
             fv[1])
    feedback = lti.cancel_origin(*lti.times(a, fa, inner))
    setpoint = lti.cancel_origin(*lti.times(a, fa, lti.rational(kv * kp * fv[0], fv[1])))
    return LinearLaw(law, feedback, feedback, setpoint)


def loop_gain(values: Mapping[str, Any], controller: str) -> Rational:
    """Return L(s) = C(s) / (m s^2), the loop broken at the plant input, as (num, den)."""
    c_num, c_den = linear_law(values, controller).feedback
    return lti.cancel_origin(c_num, np.polymul([_plant_mass(values), 0.0, 0.0], c_den))


def closed_loop_poles(values: Mapping[str, Any], controller: str) -> np.ndarray:
    """Return the roots of m s^2 + C(s) (numerator cleared): the closed loop's poles."""
    num, den = loop_gain(values, controller)
    return np.roots(lti.trim(np.polyadd(den, num)))


def _plant_mass(values: Mapping[str, Any]) -> float:
    return float(values['mass']) * float(values.get('plant_mass_scale', 1.0))


def _transfer(values: Mapping[str, Any], controller: str,
              reference_bandwidth: Optional[float]) -> Rational:
    """Return z/z_d of the step: the setpoint's (F_0), or through the reference model (F)."""
    lin = linear_law(values, controller)
    m = _plant_mass(values)
    if reference_bandwidth is None:
        return _over_loop(lin.setpoint, lin.feedback, m)
    w = float(reference_bandwidth)
    # core/trajectory.py: z_d = w^2/(s + w)^2 r, its derivatives exact: F(s) acts on it.
    shaped = lti.times(lin.reference, lti.rational([w * w], [1.0, 2.0 * w, w * w]))
    return _over_loop(shaped, lin.feedback, m)


def step_response(values: Mapping[str, Any], controller: str, dt: float, n: int,
                  size: float = STEP, reference_bandwidth: Optional[float] = None
                  ) -> np.ndarray:
    """
    Return the linear loop's depth at t = 0, dt, ..., (n-1) dt after a setpoint step.

    Parameters
    ----------
    values : mapping
        The scenario.
    controller : str
        A controller or a law's name.
    dt : float
        Time step of the samples [s].
    n : int
        Number of samples.
    size : float
        The step [m].
    reference_bandwidth : float or None
        None: the table's step (z_d jumps, no feed-forward); w [rad/s]: the
        step shaped by the reference model of core/trajectory.py with its
        derivatives fed forward, as a steps trajectory flies it.

    Returns
    -------
    numpy.ndarray
        z [m] from z = 0 before the step.

    """
    return size * lti.step_samples(_transfer(values, controller, reference_bandwidth), dt, n)


def sampling_delay(values: Mapping[str, Any]) -> float:
    """
    Return the mean age [s] of the sample behind the thrust the plant applies.

    Plant step j -> j+1 applies the command of tick k = tick_for_step(j),
    computed from sample sample_for_tick(k) (core/schedule.py); averaged
    over the steps of one common period of the two grids, the age at the
    step's middle is the sample-and-hold's delay at frequencies well below
    the control rate (200 Hz law on a 500 Hz plant: 3.4 ms).
    """
    t_p, t_c = period_ns(values['plant_rate']), period_ns(values['control_rate'])
    steps = t_c // math.gcd(t_p, t_c)  # plant steps in one common period
    ages = [(j * t_p + t_p / 2.0) - sample_for_tick(tick_for_step(j, t_p, t_c), t_p, t_c) * t_p
            for j in range(steps)]
    return float(np.mean(ages)) / NS


def loop_row(values: Mapping[str, Any], controller: str) -> LoopRow:
    """
    Return the row of ``controller`` at the gains of ``values``.

    Parameters
    ----------
    values : mapping
        The scenario (core/params.py).
    controller : str
        A controller of core/controllers.py or a law's name; every FL
        controller is reported as ``feedback_linearization`` (one loop).

    Returns
    -------
    LoopRow
        Margins of L = C/(m s^2) and the 0.1 m setpoint step; an unstable
        closed loop has delay margin 0 and nan rise time and overshoot.

    Examples
    --------
    >>> from rov_depth_control.core.params import load_scenario
    >>> row = loop_row(load_scenario(), 'rbf_pinv')
    >>> row.controller, round(row.crossover_rad_s, 3), round(row.phase_margin_deg, 1)
    ('feedback_linearization', 2.058, 76.3)

    """
    law = law_of(controller)
    name = FL if law == FL else controller
    wc, pm, gm, dm = lti.margins(loop_gain(values, controller))
    if np.any(closed_loop_poles(values, controller).real >= 0.0):
        return LoopRow(name, law, wc, pm, gm, 0.0, math.nan, math.nan)
    rise, overshoot = lti.exact_rise_and_overshoot(_transfer(values, controller, None))
    return LoopRow(name, law, wc, pm, gm, dm, rise, overshoot)


def loop_table(values: Mapping[str, Any],
               controllers: Optional[Iterable[str]] = None) -> List[LoopRow]:
    """
    Return one row per distinct controller of ``controllers`` (FL's estimators: one row).

    ``controllers`` defaults to :data:`DEFAULT_CONTROLLERS`.
    """
    rows, seen = [], set()
    for c in DEFAULT_CONTROLLERS if controllers is None else controllers:
        row = loop_row(values, c)
        if row.controller not in seen:
            seen.add(row.controller)
            rows.append(row)
    return rows


def markdown(rows: Sequence[LoopRow]) -> str:
    """Return the rows as a markdown table (delay margin in ms)."""
    lines = ['| controller | law | crossover [rad/s] | phase margin [deg] | gain margin [dB] '
             '| delay margin [ms] | rise time 10-90% [s] | overshoot [%] |',
             '|---|---|---:|---:|---:|---:|---:|---:|']
    for r in rows:
        gm = 'inf' if math.isinf(r.gain_margin_db) else f'{r.gain_margin_db:.1f}'
        lines.append(f'| {r.controller} | {r.law} | {r.crossover_rad_s:.3f} '
                     f'| {r.phase_margin_deg:.1f} | {gm} | {1e3 * r.delay_margin_s:.1f} '
                     f'| {r.rise_time_s:.3f} | {r.overshoot_pct:.2f} |')
    return '\n'.join(lines) + '\n'
