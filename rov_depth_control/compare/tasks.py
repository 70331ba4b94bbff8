"""
The unit of work of ``rov-depth compare``: a chunk of seeds of one (scenario, controller) cell.

A :class:`ChunkTask` is plain data (it crosses process and machine boundaries
to Dask workers); its :class:`ChunkResult` is a pure function of it, so the same
seeds give the same bytes wherever a chunk runs.
"""

from __future__ import annotations

from typing import Any, Dict, NamedTuple, Optional, Tuple

import numpy as np


class ChunkTask(NamedTuple):
    """
    Seeds of one cell of the matrix.

    ``trace``: also keep seeds[0]'s time series; ``overrides``: (name, value)
    pairs applied over the scenario's file (e.g. a shorter duration, a gain of
    a sweep); ``start_on_reference``: the vehicle starts at z_d(0), z_dot_d(0)
    instead of the scenario's initial state (engine.start_on_reference).
    """

    scenario: str
    controller: str
    seeds: Tuple[int, ...]
    trace: bool = False
    overrides: Tuple[Tuple[str, Any], ...] = ()
    start_on_reference: bool = True


class ChunkResult(NamedTuple):
    """Per-seed metrics of one chunk (arrays of shape (n,)), and seeds[0]'s trace if asked."""

    scenario: str
    controller: str
    seeds: np.ndarray
    metrics: Dict[str, np.ndarray]
    trace: Optional[Dict[str, np.ndarray]]
    steps: int
    wall_s: float
    # The peak resident memory of the process that ran it, when it ended [MiB]
    # (0: not measured). Where it ran (this process, a pool's or a cluster's).
    peak_rss_mib: float = 0.0


# name -> (unit, what it is); smaller is better for every one.
METRICS: Dict[str, Tuple[str, str]] = {
    'u_mse': ('N^2', 'mean square of the commanded thrust u (Table 1)'),
    'z_err_mse': ('m^2', 'mean square of the depth error z - z_d (Table 1)'),
    'peak_abs_error': ('m', 'largest |z - z_d| once settled'),
    'settling_time': ('s', 'time until |z - z_d| stays within the tolerance, after the '
                           'initial error or a setpoint step (largest)'),
    'peak_abs_thrust': ('N', 'largest commanded |u|'),
    'thrust_margin': ('-', 'peak |u| over the thruster limit (> 1: saturated)'),
    'steady_rms_error': ('m', 'RMS of z - z_d once settled (the ticks of peak_abs_error)'),
    'iae': ('m s', 'integral of |z - z_d| over the run'),
    'disturbance_peak_error': ('m', 'largest |z - z_d| within the settling window after a '
                                    'disturbance step (payload pickup or drop; NaN: none)'),
    'recovery_time': ('s', 'time until |z - z_d| stays within the recovery tolerance after '
                           'a disturbance step (largest; NaN: never)'),
    'saturated_fraction': ('-', 'fraction of control ticks with |u| beyond the thruster limit'),
    'thrust_chatter': ('N', 'RMS of the change of the applied thrust from one control tick '
                            'to the next (what the thrusters deliver)'),
    'thrust_energy': ('N^1.5 s', "integral of |applied thrust|^1.5: a thruster's "
                                 'electrical energy up to a constant'),
    'command_chatter': ('N', 'RMS of the change of the command u from one control tick to '
                             'the next'),
    'command_energy': ('N^1.5 s', 'integral of |u|^1.5 (u clipped to the limit)'),
}
