"""
Who uses which sample: the timing semantics of the loop, on integer nanoseconds.

Shared by the in-process simulation and the node graph so that both use the
same samples (and the lockstep mode gives the same numbers):

* plant sample j is at t_j = j Tp; the step j -> j+1 applies the command of
  the latest control tick at or before t_j (zero-order hold);
* control tick k is at t_k = k Tc and uses the latest plant sample at or
  before t_k, the reference at t_k and the d_hat published for tick k-1;
* the reference is known ahead: lockstep publishes ref(t_k) up to tick
  k' + 1 + LOCKSTEP_REFERENCE_AHEAD once the thrust of tick k' is out;
* the estimator runs for tick k on that same sample and reference (in
  lockstep as soon as they and the applied thrust below are in); its
  training target f = u - m z_ddot takes u as the thrust the plant applied
  (after saturation) over the step that ended at the sample, i.e. the step
  starting at t_j - Tp: the plant reports it on /rov/thrust_applied stamped
  with that step's start, so the pairing of u with the acceleration it caused
  is exact even when commands arrive late.
"""

from __future__ import annotations

NS = 1_000_000_000
# Lockstep: control ticks of reference published ahead of the newest thrust. It
# keeps the trajectory off the loop's critical path; small, because a burst of
# hundreds of messages can overrun a busy subscriber's transport queue.
LOCKSTEP_REFERENCE_AHEAD = 10


def period_ns(rate_hz: float) -> int:
    """Sample period [ns] of a rate [Hz]."""
    return int(round(NS / rate_hz))


def n_ticks(duration_s: float, t_c: int) -> int:
    """Control ticks in a run of ``duration_s`` [s] at period ``t_c`` [ns]."""
    return int(round(duration_s * NS)) // t_c


def latest_at_or_before(t_ns: int, period: int) -> int:
    """Index of the latest sample of a ``period`` grid at or before ``t_ns``."""
    return t_ns // period


def sample_for_tick(k: int, t_p: int, t_c: int) -> int:
    """Plant sample j used by control tick k."""
    return (k * t_c) // t_p


def tick_for_step(j: int, t_p: int, t_c: int) -> int:
    """Control tick whose command the plant applies over step j -> j+1."""
    return (j * t_p) // t_c
