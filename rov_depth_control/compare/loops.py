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
from typing import Any, Iterable, List, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from ..core.controllers import CONTROLLERS, FL
from ..core.schedule import NS, period_ns, sample_for_tick, tick_for_step

STEP = 0.1  # the setpoint step of the table [m]
# The controllers of the table by default: one row per distinct linear loop.
DEFAULT_CONTROLLERS = (FL, 'pid', 'sliding_mode', 'ardusub_equal', 'ardusub')

Rational = Tuple[np.ndarray, np.ndarray]  # (numerator, denominator) coefficients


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


# Polynomial arithmetic on rationals (numpy coefficients, highest power first).

def _rational(num, den=(1.0,)) -> Rational:
    return np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))


def _times(*factors: Rational) -> Rational:
    num, den = np.array([1.0]), np.array([1.0])
    for n, d in factors:
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den


def _trim(p: np.ndarray) -> np.ndarray:
    """Drop leading zero coefficients (an exact 0 from a cancelled term)."""
    nz = np.flatnonzero(p)
    return p[nz[0]:] if len(nz) else np.array([0.0])


def _cancel_origin(num: np.ndarray, den: np.ndarray) -> Rational:
    """Cancel common factors s (exact trailing zeros, the integrators' 1/s)."""
    num, den = _trim(num), _trim(den)
    while len(num) > 1 and len(den) > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    return num, den


def _over_loop(path: Rational, feedback: Rational, mass: float) -> Rational:
    """Return path / (m s^2 + C): the closed loop from z_d to z."""
    c_num, c_den = feedback
    char = np.polyadd(np.polymul([mass, 0.0, 0.0], c_den), c_num)
    return _cancel_origin(np.polymul(path[0], c_den), np.polymul(path[1], char))


def _lowpass(cutoff_hz: float) -> Rational:
    """Return 1/(tau s + 1), tau = 1/(2 pi f), or 1 for no filter (f = 0)."""
    if cutoff_hz <= 0.0:
        return _rational([1.0])
    return _rational([1.0], [1.0 / (2.0 * math.pi * cutoff_hz), 1.0])


# The laws, linearized (module docstring).

def _cascade_gains(values: Mapping[str, Any], law: str):
    """Return kp, kv, kpa, kia, kda and the filters Fv, Fa of ArduSub's cascade."""
    if law == 'ardusub_equal':
        gains = [float(values[n]) for n in ('psc_posz_p', 'psc_velz_p', 'psc_accz_p',
                                            'psc_accz_i', 'psc_accz_d')]
        return (*gains, _rational([1.0]), _rational([1.0]))
    # ArduPilot's units to the law's: the scale 0.1 T / m, T = 2 thrust_limit (core/ardusub.py).
    scale = 0.1 * 2.0 * float(values['thrust_limit']) / float(values['mass'])
    kp, kv = float(values['ardusub_posz_p']), float(values['ardusub_velz_p'])
    names = ('ardusub_accz_p', 'ardusub_accz_i', 'ardusub_accz_d')
    kpa, kia, kda = (scale * float(values[n]) for n in names)
    # y <- y + alpha (x - y), alpha = dt/(dt + tau): backward Euler of 1/(tau s + 1).
    filters = [_lowpass(float(values[n]))
               for n in ('ardusub_velz_filt_hz', 'ardusub_accz_filt_hz')]
    return kp, kv, kpa, kia, kda, filters[0], filters[1]


def law_of(controller: str) -> str:
    """Return the law of a controller of core/controllers.py (or of a law's own name)."""
    if controller in CONTROLLERS:
        return CONTROLLERS[controller][0]
    if controller in (FL, 'pid', 'sliding_mode', 'ardusub', 'ardusub_equal'):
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
    m = float(values['mass'])
    if law == FL:
        lam = float(values['lambda'])
        # Eq. 4: u = m (z_ddot_d - 2 lam e_dot - lam^2 e).
        feedback = _rational([2.0 * m * lam, m * lam * lam])
        return LinearLaw(law, feedback, _rational([m, 2.0 * m * lam, m * lam * lam]),
                         _rational([m * lam * lam]))
    if law == 'pid':
        w = float(values['pid_bandwidth'])
        kd, kp, ki = 3.0 * m * w, 3.0 * m * w * w, m * w ** 3
        # u = m z_ddot_d - K_D e_dot - K_P e - K_I integral(e), the integral as 1/s.
        return LinearLaw(law, _rational([kd, kp, ki], [1.0, 0.0]),
                         _rational([m, kd, kp, ki], [1.0, 0.0]), _rational([kp, ki], [1.0, 0.0]))
    if law == 'sliding_mode':
        lam = float(values['lambda'])
        k = float(values['smc_gain']) / float(values['smc_boundary'])
        # Inside the layer: u = m (z_ddot_d - lam e_dot) - (K/phi)(e_dot + lam e).
        d1, d0 = m * lam + k, k * lam
        return LinearLaw(law, _rational([d1, d0]), _rational([m, d1, d0]), _rational([d0]))
    kp, kv, kpa, kia, kda, fv, fa = _cascade_gains(values, law)
    # u = m A Fa (z_ddot_t - z_ddot), z_ddot_t - z_ddot = (s^2 + kv Fv (s + kp)) (z_d - z).
    a = _rational([m * kda, m * kpa, m * kia], [1.0, 0.0])
    inner = (np.polyadd(np.polymul([1.0, 0.0, 0.0], fv[1]), np.polymul(kv * fv[0], [1.0, kp])),
             fv[1])
    feedback = _cancel_origin(*_times(a, fa, inner))
    setpoint = _cancel_origin(*_times(a, fa, _rational(kv * kp * fv[0], fv[1])))
    return LinearLaw(law, feedback, feedback, setpoint)


def loop_gain(values: Mapping[str, Any], controller: str) -> Rational:
    """Return L(s) = C(s) / (m s^2), the loop broken at the plant input, as (num, den)."""
    c_num, c_den = linear_law(values, controller).feedback
    return _cancel_origin(c_num, np.polymul([_plant_mass(values), 0.0, 0.0], c_den))


def closed_loop_poles(values: Mapping[str, Any], controller: str) -> np.ndarray:
    """Return the roots of m s^2 + C(s) (numerator cleared): the closed loop's poles."""
    num, den = loop_gain(values, controller)
    return np.roots(_trim(np.polyadd(den, num)))


def _plant_mass(values: Mapping[str, Any]) -> float:
    return float(values['mass']) * float(values.get('plant_mass_scale', 1.0))


# Frequency response: crossovers and margins.

_W = np.logspace(-5.0, 6.0, 22001)  # the search grid [rad/s], 2000 points a decade


def _response(l_: Rational, w) -> np.ndarray:
    s = 1j * np.asarray(w, float)
    return np.polyval(l_[0], s) / np.polyval(l_[1], s)


def _roots_on_grid(f, w: np.ndarray, select=None) -> List[float]:
    """Return the zeros of f on ``w``'s sign changes, refined by bisection in log w."""
    y = f(w)
    found = []
    for i in np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) <= 0.0):
        if select is not None and not select(w[i], w[i + 1]):
            continue
        lo, hi = math.log(w[i]), math.log(w[i + 1])
        f_lo = f(np.array([w[i]]))[0]
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            f_mid = f(np.array([math.exp(mid)]))[0]
            if (f_mid <= 0.0) == (f_lo <= 0.0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        found.append(math.exp(0.5 * (lo + hi)))
    return found


def crossovers(l_: Rational) -> List[float]:
    """Return the gain crossovers |L(j w)| = 1 of L = (num, den) [rad/s]."""
    return _roots_on_grid(lambda w: np.log(np.abs(_response(l_, w))), _W)


def margins(l_: Rational) -> Tuple[float, float, float, float]:
    """
    Return (w_c [rad/s], phase margin [deg], gain margin [dB], delay margin [s]) of L.

    The crossover and phase margin are those of the crossover with the
    smallest delay margin (phase margin mod 360 deg over w_c: a delay only
    adds lag); the gain margin is the phase crossover's nearest to 0 dB
    (inf if the phase never crosses -180 deg). No crossover: nan, nan, GM, inf.
    """
    best = (math.nan, math.nan, math.inf)
    for wc in crossovers(l_):
        pm = float(np.angle(-_response(l_, [wc])[0]))  # 180 deg + arg L, in (-pi, pi]
        delay = (pm % (2.0 * math.pi)) / wc
        if delay < best[2]:
            best = (wc, math.degrees(pm), delay)

    def negative_real(w_lo, w_hi):
        return bool(np.all(_response(l_, [w_lo, w_hi]).real < 0.0))

    gm = math.inf
    for wp in _roots_on_grid(lambda w: _response(l_, w).imag, _W, negative_real):
        g = -20.0 * math.log10(abs(_response(l_, [wp])[0]))
        if abs(g) < abs(gm):
            gm = g
    return best[0], best[1], gm, best[2]


# Time response: the closed loop's step, exact for the continuous model.

def _expm(a: np.ndarray) -> np.ndarray:
    """Return e^a of a small square matrix: scaling and squaring with a Taylor series."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0)
    x = a / 2.0 ** squarings
    result, term = np.eye(len(a)), np.eye(len(a))
    for k in range(1, 24):  # ||x|| <= 1/4: the remainder is below 1e-16 relative
        term = term @ x / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _state_space(t_: Rational):
    """Return (A, B, C, D) of b(s)/a(s) (deg b <= deg a) in controllable canonical form."""
    num, den = _trim(np.asarray(t_[0], float)), _trim(np.asarray(t_[1], float))
    num, den = num / den[0], den / den[0]
    n = len(den) - 1
    d = num[0] if len(num) == n + 1 else 0.0
    rest = np.polysub(num, d * den) if d else num
    c = np.zeros(n)
    rest = rest[-n:] if n else rest[:0]
    c[n - len(rest):] = rest
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros(n)
    b[0] = 1.0 if n else 0.0
    return a, b, c, d


def _step_samples(t_: Rational, dt: float, n: int) -> np.ndarray:
    """Return the unit-step response of t_ at 0, dt, ..., (n-1) dt (exact discretization)."""
    a, b, c, d = _state_space(t_)
    order = len(a)
    if order == 0:
        return np.full(n, d)
    # e^([[A, B], [0, 0]] dt) = [[Phi, Gamma], [0, 1]]: x <- Phi x + Gamma for a held 1.
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order], aug[:order, order] = a * dt, b * dt
    e = _expm(aug)
    phi, gamma = e[:order, :order], e[:order, order]
    x, y = np.zeros(order), np.empty(n)
    for k in range(n):
        y[k] = c @ x + d
        x = phi @ x + gamma
    return y


def _step_at(t_: Rational, t: float) -> float:
    """Return the unit-step response of t_ at time t [s] (one matrix exponential)."""
    a, b, c, d = _state_space(t_)
    order = len(a)
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order], aug[:order, order] = a * t, b * t
    return float(c @ _expm(aug)[:order, order] + d)


def _transfer(values: Mapping[str, Any], controller: str,
              reference_bandwidth: Optional[float]) -> Rational:
    """Return z/z_d of the step: the setpoint's (F_0), or through the reference model (F)."""
    lin = linear_law(values, controller)
    m = _plant_mass(values)
    if reference_bandwidth is None:
        return _over_loop(lin.setpoint, lin.feedback, m)
    w = float(reference_bandwidth)
    # core/trajectory.py: z_d = w^2/(s + w)^2 r, its derivatives exact: F(s) acts on it.
    shaped = _times(lin.reference, _rational([w * w], [1.0, 2.0 * w, w * w]))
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
    return size * _step_samples(_transfer(values, controller, reference_bandwidth), dt, n)


def rise_and_overshoot(t: np.ndarray, y: np.ndarray, final: float) -> Tuple[float, float]:
    """
    Return the 10-90 % rise time [s] and the overshoot [%] of samples y(t) toward ``final``.

    The crossing times are interpolated linearly between samples; nan if a
    level is never reached.
    """
    y = np.asarray(y, float) / final
    t = np.asarray(t, float)

    def crossing(level):
        above = np.flatnonzero(y >= level)
        if not len(above):
            return math.nan
        i = above[0]
        if i == 0:
            return float(t[0])
        return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))

    return crossing(0.9) - crossing(0.1), max(0.0, 100.0 * (float(np.max(y)) - 1.0))


def _exact_rise_and_overshoot(t_: Rational) -> Tuple[float, float]:
    """Rise time and overshoot of the unit step of t_, refined on the exact response."""
    poles = np.roots(_trim(t_[1]))
    slowest = float(np.min(-poles.real)) if len(poles) else 1.0
    horizon = 30.0 / slowest  # e^-30: the slowest mode has settled
    n = 6001
    dt = horizon / (n - 1)
    y = _step_samples(t_, dt, n)
    final = float(np.polyval(t_[0], 0.0) / np.polyval(t_[1], 0.0))

    def refine(level):  # the first crossing of level, by bisection between samples
        above = np.flatnonzero(y >= level * final)
        if not len(above):
            return math.nan
        hi = above[0] * dt
        lo = max(0.0, hi - dt)
        if hi == 0.0:
            return 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _step_at(t_, mid) >= level * final:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    rise = refine(0.9) - refine(0.1)
    k = int(np.argmax(y))
    peak = y[k]
    if 0 < k < n - 1:  # golden-section search of the peak between its neighbours
        lo, hi = (k - 1) * dt, (k + 1) * dt
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(60):
            a, b = hi - g * (hi - lo), lo + g * (hi - lo)
            if _step_at(t_, a) > _step_at(t_, b):
                hi = b
            else:
                lo = a
        peak = max(peak, _step_at(t_, 0.5 * (lo + hi)))
    return float(rise), max(0.0, 100.0 * (float(peak) / final - 1.0))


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
    wc, pm, gm, dm = margins(loop_gain(values, controller))
    if np.any(closed_loop_poles(values, controller).real >= 0.0):
        return LoopRow(name, law, wc, pm, gm, 0.0, math.nan, math.nan)
    rise, overshoot = _exact_rise_and_overshoot(_transfer(values, controller, None))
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
