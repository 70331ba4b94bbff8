"""
Table 1 of the paper from topic series: mean squares of u and of the position error.

Samples are aligned by header stamps on the reference's grid (the control
ticks): at each reference stamp t, z is the latest depth sample at or before
t, exactly what the controller used, so in-process and recorded runs are
measured the same way.
"""

from __future__ import annotations

from typing import Dict, Mapping, NamedTuple, Optional

import numpy as np

from .series import by_stamp, Series
from .. import topics
from ..core.controllers import TITLES

# Table 1 of the paper: (control signal u, position error z~) mean squares.
PAPER_TABLE1 = {
    'none': {'u_mse': 13.7273200, 'z_err_mse': 0.0109357},
    'perceptron': {'u_mse': 20.7434139, 'z_err_mse': 0.0074528},
    'rbf_gd': {'u_mse': 20.7395211, 'z_err_mse': 0.0074494},
    'rbf_pinv': {'u_mse': 20.6879134, 'z_err_mse': 0.0074569},
}
CASE_TITLES = TITLES  # the controllers' names as the paper and its baselines call them


class MissingData(ValueError):
    """The series lack what Table 1 needs; the message names it."""


class Aligned(NamedTuple):
    """Series resampled on the reference grid; t [s] from the first reference sample."""

    t: np.ndarray
    z: np.ndarray
    z_d: np.ndarray
    z_err: np.ndarray
    z_err_dot: np.ndarray


def latest_at_or_before(series: Series, stamps_ns: np.ndarray) -> np.ndarray:
    """Value of the latest sample of ``series`` at or before each stamp (NaN if none)."""
    idx = np.searchsorted(series.stamp_ns, stamps_ns, side='right') - 1
    out = series.value[np.clip(idx, 0, None)].astype(float)
    out[idx < 0] = np.nan
    return out


def _require(data: Mapping[str, Series], names) -> None:
    missing = [n for n in names if n not in data or len(data[n].stamp_ns) == 0]
    if missing:
        raise MissingData('missing or empty topic(s): ' + ', '.join(missing))


def window(data: Mapping[str, Series], duration_s: Optional[float]) -> Dict[str, Series]:
    """
    Return every series ordered by stamp and cut to [t0, t0 + duration).

    t0 = the first reference stamp (None: no cut). A real-time run's reference goes on until the
    nodes are stopped; Table 1 is over the scenario's duration.
    """
    data = {k: by_stamp(v) for k, v in data.items()}
    if duration_s is None or topics.REF_DEPTH not in data or not len(
            data[topics.REF_DEPTH].stamp_ns):
        return data
    end = data[topics.REF_DEPTH].stamp_ns[0] + int(round(duration_s * 1e9))
    out = {}
    for k, v in data.items():
        keep = v.stamp_ns < end
        out[k] = Series(v.stamp_ns[keep], v.value[keep],
                        None if v.recv_ns is None else v.recv_ns[keep])
    return out


def align(data: Mapping[str, Series]) -> Aligned:
    """Depth and velocity errors on the reference grid."""
    _require(data, (topics.DEPTH, topics.REF_DEPTH))
    data = {k: by_stamp(v) for k, v in data.items()}
    ref = data[topics.REF_DEPTH]
    stamps = ref.stamp_ns
    z = latest_at_or_before(data[topics.DEPTH], stamps)
    z_err = z - ref.value
    if topics.VELOCITY in data and topics.REF_VELOCITY in data and len(
            data[topics.REF_VELOCITY].stamp_ns):
        z_dot = latest_at_or_before(data[topics.VELOCITY], stamps)
        z_dot_d = latest_at_or_before(data[topics.REF_VELOCITY], stamps)
        z_err_dot = z_dot - z_dot_d
    else:
        z_err_dot = np.full_like(z_err, np.nan)
    t = (stamps - stamps[0]) / 1e9
    return Aligned(t, z, ref.value, z_err, z_err_dot)


def table1_cell(data: Mapping[str, Series], duration_s: Optional[float] = None
                ) -> Dict[str, float]:
    """
    Compute {'u_mse', 'z_err_mse', 'samples'} of one run (one column of Table 1).

    The cells are over ``duration_s`` from the first reference sample (None: all of it).

    Values of shape (n, B) (a batch of runs on one time grid) give arrays of B cells.
    """
    data = window(data, duration_s)
    _require(data, topics.REQUIRED_FOR_TABLE1)
    al = align(data)
    ok = np.isfinite(al.z_err)
    if not ok.any():
        raise MissingData(f'no depth sample at or before any {topics.REF_DEPTH} stamp')
    ref = by_stamp(data[topics.REF_DEPTH]).stamp_ns
    thrust = data[topics.THRUST]
    in_window = (thrust.stamp_ns >= ref[0]) & (thrust.stamp_ns <= ref[-1])
    if not in_window.any():
        raise MissingData(f"no {topics.THRUST} sample within the reference's time span")
    u = thrust.value[in_window]
    u_mse, z_mse = np.mean(u * u, axis=0), np.nanmean(al.z_err ** 2, axis=0)
    if np.ndim(u_mse) == 0:
        return {'u_mse': float(u_mse), 'z_err_mse': float(z_mse), 'samples': int(ok.sum())}
    return {'u_mse': u_mse, 'z_err_mse': z_mse, 'samples': int(ok.all(axis=1).sum())}


def relative_difference(ours: float, paper: float) -> float:
    return (ours - paper) / paper
