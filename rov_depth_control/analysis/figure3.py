"""Figure 3 of the paper: (a) z and z_d, (b) u, (c) d and d_hat, (d) phase portrait of z~."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use('Agg')  # files only; no display on these machines
import matplotlib.pyplot as plt  # noqa: E402

from .series import Series  # noqa: E402
from .table1 import align, CASE_TITLES  # noqa: E402
from .. import topics  # noqa: E402

_STYLE = {'none': ('tab:red', '-'), 'perceptron': ('tab:blue', '-'),
          'rbf_gd': ('tab:green', '--'), 'rbf_pinv': ('tab:purple', ':')}


def label_panels(ax) -> None:
    """Title, axis labels, grid and legend of Figure 3's four panels (a 2 x 2 axes array)."""
    (a, b), (c, d) = ax
    a.set(title='(a) depth', xlabel='t [s]', ylabel='z [m] (down)')
    b.set(title='(b) control signal', xlabel='t [s]', ylabel='u [N]')
    c.set(title='(c) disturbance and estimate', xlabel='t [s]', ylabel='force [N]')
    d.set(title='(d) phase portrait of the tracking error', xlabel=r'$\tilde z$ [m]',
          ylabel=r'$\dot{\tilde z}$ [m/s]')
    for x in ax.flat:
        x.grid(True, alpha=0.3)
        x.legend(fontsize=7)


def plot_figure3(cases: Mapping[str, Mapping[str, Series]], path: Path) -> None:
    """Write the four panels with every case overlaid, as in the paper."""
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    (a, b), (c, d) = ax
    ref_drawn = d_drawn = False
    for case, data in cases.items():
        color, ls = _STYLE.get(case, ('black', '-'))
        label = CASE_TITLES.get(case, case)
        al = align(data)
        t0 = data[topics.REF_DEPTH].stamp_ns[0]
        if not ref_drawn:
            a.plot(al.t, al.z_d, color='black', lw=1.0, ls='--', label='$z_d$')
            ref_drawn = True
        a.plot(al.t, al.z, color=color, ls=ls, lw=1.2, label=label)
        th = data[topics.THRUST]
        b.plot((th.stamp_ns - t0) / 1e9, th.value, color=color, ls=ls, lw=0.8, label=label)
        if topics.DISTURBANCE in data and not d_drawn:
            dist = data[topics.DISTURBANCE]
            c.plot((dist.stamp_ns - t0) / 1e9, dist.value, color='black', lw=1.0,
                   label='$d$ (' + label + ')')
            d_drawn = True
        if case != 'none' and topics.DISTURBANCE_ESTIMATE in data:
            est = data[topics.DISTURBANCE_ESTIMATE]
            c.plot((est.stamp_ns - t0) / 1e9, est.value, color=color, ls=ls, lw=0.6,
                   label=r'$\hat d$ ' + label)
        d.plot(al.z_err, al.z_err_dot, color=color, ls=ls, lw=0.8, label=label)
    label_panels(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
