"""
What the controller applies at a tick: Eq. 4, a hold, conventional FL or the safe output.

Eq. 4 needs a state, a reference and d_hat. :func:`decide` says, from what is
at hand at a tick, which of them the tick uses, and the status the controller
reports (/rov/controller/status):

* ``safe: ...``: no usable state (none, older than its timeout, not finite) or
  no reference: the safe output, zero thrust (the vehicle coasts, drag stops it);
* ``hold: reference stale``: track the last desired depth with zero desired
  velocity and acceleration rather than a stale reference;
* ``fallback: ...``: no usable d_hat (none, stale, not finite): conventional
  FL, d_hat = 0 (the law of Eq. 4 without the estimate);
* ``ok``: Eq. 4 as written.

ROS-free: the controller node (real time with timeouts, lockstep without) and
:mod:`.simulation` (a non-finite estimate) decide alike.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .schedule import NS
from .trajectory import Reference

OK = 'ok'
SAFE_NO_STATE = 'safe: no state'
SAFE_STATE_STALE = 'safe: state stale'
SAFE_STATE_NONFINITE = 'safe: state non-finite'
SAFE_NO_REFERENCE = 'safe: no reference'
SAFE_NONFINITE_COMMAND = 'safe: non-finite command'
HOLD_REFERENCE_STALE = 'hold: reference stale'
FALLBACK_NO_ESTIMATE = 'fallback: no estimate'
FALLBACK_ESTIMATE_STALE = 'fallback: estimate stale'
FALLBACK_ESTIMATE_NONFINITE = 'fallback: estimate non-finite'

# (stamp [ns], values) of the newest usable sample of an input, or None.
Stamped = Optional[Tuple[int, Sequence[float]]]


class Timeouts(NamedTuple):
    """Ages [s] beyond which an input is stale; infinite: never (lockstep)."""

    state: float = math.inf
    reference: float = math.inf
    estimate: float = math.inf


class Mode(NamedTuple):
    """
    What one tick applies.

    Attributes
    ----------
    status : str
        ``ok``, ``safe: ...``, or the ``hold``/``fallback`` notes joined by ``'; '``.
    reference : Reference or None
        The reference Eq. 4 tracks; None in the safe output (zero thrust).
    d_hat : float
        The estimate Eq. 4 adds (0 in the fallback).
    estimate_used : bool
        Whether ``d_hat`` is the input estimate (not the fallback's 0).

    """

    status: str
    reference: Optional[Reference]
    d_hat: float
    estimate_used: bool


def _safe(status: str) -> Mode:
    return Mode(status, None, 0.0, False)


def _stale(t_ns: int, stamp_ns: int, timeout_s: float) -> bool:
    return (t_ns - stamp_ns) / NS > timeout_s


def decide(t_ns: int, state: Stamped, ref: Stamped, estimate: Stamped,
           timeouts: Timeouts = Timeouts()) -> Mode:
    """
    Return the mode of the tick at ``t_ns``.

    Parameters
    ----------
    t_ns : int
        The tick's time [ns], on the inputs' clock.
    state, ref, estimate : (stamp [ns], values) or None
        The newest (z, z_dot) (or (z, z_dot, z_ddot)), (z_d, z_dot_d, z_ddot_d)
        and (d_hat,) at hand.
    timeouts : Timeouts
        Stale beyond these ages (real time); the default never (lockstep).

    Returns
    -------
    Mode
        State first (nothing is safe without it), then the reference, then d_hat.

    """
    if state is None:
        return _safe(SAFE_NO_STATE)
    if _stale(t_ns, state[0], timeouts.state):
        return _safe(SAFE_STATE_STALE)
    if not all(math.isfinite(v) for v in state[1]):
        return _safe(SAFE_STATE_NONFINITE)
    if ref is None:
        return _safe(SAFE_NO_REFERENCE)
    notes = []
    reference = Reference(*ref[1])
    if _stale(t_ns, ref[0], timeouts.reference):
        reference = Reference(reference.z, 0.0, 0.0)
        notes.append(HOLD_REFERENCE_STALE)
    if estimate is None:
        notes.append(FALLBACK_NO_ESTIMATE)
    elif _stale(t_ns, estimate[0], timeouts.estimate):
        notes.append(FALLBACK_ESTIMATE_STALE)
    elif not math.isfinite(estimate[1][0]):
        notes.append(FALLBACK_ESTIMATE_NONFINITE)
    else:
        return Mode('; '.join(notes) or OK, reference, estimate[1][0], True)
    return Mode('; '.join(notes), reference, 0.0, False)


def thrust(mode: Mode, state: Optional[Sequence[float]], control_law) -> Tuple[float, str]:
    """
    (u [N], status) of a tick in ``mode`` with state (z, z_dot) or (z, z_dot, z_ddot).

    The measured acceleration z_ddot goes to the law where the state has it
    (a law with ``needs_acceleration``, ArduSub's, needs it). u of the law
    (core/law.py: Eq. 4 or a baseline), or zero thrust in the safe
    output (``state`` unused, may be None; the law is not called, so a PID's
    integral does not move) and where the law gives a non-finite u
    (``safe: non-finite command``).
    """
    if mode.reference is None:
        return 0.0, mode.status
    u = control_law.control(state[0], state[1], mode.reference, mode.d_hat, *state[2:3])
    if not math.isfinite(u):
        return 0.0, SAFE_NONFINITE_COMMAND
    return u, mode.status


def estimate_in_use(d_hat: float) -> float:
    """Return the d_hat Eq. 4 applies: the estimate if finite, else 0 (the fallback)."""
    return d_hat if math.isfinite(d_hat) else 0.0


def estimates_in_use(d_hat: np.ndarray) -> np.ndarray:
    """:func:`estimate_in_use` of a batch of vehicles, element-wise."""
    return np.where(np.isfinite(d_hat), d_hat, 0.0)
