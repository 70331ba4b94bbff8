"""
Linear time-invariant tools on rational transfer functions: margins and step responses.

A transfer function is a :data:`Rational`, (numerator, denominator) numpy
polynomial coefficients, highest power first; continuous time. What
:mod:`.loops` needs to state each law's loop in its own terms: polynomial
arithmetic, the gain and phase crossovers and margins of a loop gain, the
exact step response of a closed loop and its rise time and overshoot.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np

Rational = Tuple[np.ndarray, np.ndarray]  # (numerator, denominator) coefficients


# Polynomial arithmetic on rationals (numpy coefficients, highest power first).

def rational(num, den=(1.0,)) -> Rational:
    """Return num/den as float coefficient arrays."""
    return np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))


def times(*factors: Rational) -> Rational:
    """Return the product of the factors."""
    num, den = np.array([1.0]), np.array([1.0])
    for n, d in factors:
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den


def trim(p: np.ndarray) -> np.ndarray:
    """Drop leading zero coefficients (an exact 0 from a cancelled term)."""
    nz = np.flatnonzero(p)
    return p[nz[0]:] if len(nz) else np.array([0.0])


def cancel_origin(num: np.ndarray, den: np.ndarray) -> Rational:
    """Cancel common factors s (exact trailing zeros, the integrators' 1/s)."""
    num, den = trim(num), trim(den)
    while len(num) > 1 and len(den) > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    return num, den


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

def expm(a: np.ndarray) -> np.ndarray:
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


def state_space(t_: Rational):
    """Return (A, B, C, D) of b(s)/a(s) (deg b <= deg a) in controllable canonical form."""
    num, den = trim(np.asarray(t_[0], float)), trim(np.asarray(t_[1], float))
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


def step_samples(t_: Rational, dt: float, n: int) -> np.ndarray:
    """Return the unit-step response of t_ at 0, dt, ..., (n-1) dt (exact discretization)."""
    a, b, c, d = state_space(t_)
    order = len(a)
    if order == 0:
        return np.full(n, d)
    # e^([[A, B], [0, 0]] dt) = [[Phi, Gamma], [0, 1]]: x <- Phi x + Gamma for a held 1.
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order], aug[:order, order] = a * dt, b * dt
    e = expm(aug)
    phi, gamma = e[:order, :order], e[:order, order]
    x, y = np.zeros(order), np.empty(n)
    for k in range(n):
        y[k] = c @ x + d
        x = phi @ x + gamma
    return y


def step_at(t_: Rational, t: float) -> float:
    """Return the unit-step response of t_ at time t [s] (one matrix exponential)."""
    a, b, c, d = state_space(t_)
    order = len(a)
    aug = np.zeros((order + 1, order + 1))
    aug[:order, :order], aug[:order, order] = a * t, b * t
    return float(c @ expm(aug)[:order, order] + d)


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


def exact_rise_and_overshoot(t_: Rational) -> Tuple[float, float]:
    """Rise time and overshoot of the unit step of t_, refined on the exact response."""
    poles = np.roots(trim(t_[1]))
    slowest = float(np.min(-poles.real)) if len(poles) else 1.0
    horizon = 30.0 / slowest  # e^-30: the slowest mode has settled
    n = 6001
    dt = horizon / (n - 1)
    y = step_samples(t_, dt, n)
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
            if step_at(t_, mid) >= level * final:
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
            if step_at(t_, a) > step_at(t_, b):
                hi = b
            else:
                lo = a
        peak = max(peak, step_at(t_, 0.5 * (lo + hi)))
    return float(rise), max(0.0, 100.0 * (float(peak) / final - 1.0))
