"""
Plugins installed for a test: the example of examples/, and deliberately faulty ones.

:func:`install_example` lays the example out as ``pip install --target DIR``
does (the package, and a ``.dist-info`` whose ``entry_points.txt`` is the
one its pyproject.toml declares), in milliseconds rather than a build's
seconds, and without writing build files into the checkout. Discovery is
the real one: importlib.metadata finds the entry points on ``sys.path``
(in process, :func:`on_path`) or ``PYTHONPATH`` (a subprocess, :func:`env`).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import shutil
import sys
import tomllib

from rov_depth_control.core import plugins

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'rov_lowpass_observer'


def _dist_info(target: Path, name: str, version: str, entry_points: dict) -> None:
    info = target / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n')
    (info / 'entry_points.txt').write_text(''.join(
        f'[{group}]\n' + ''.join(f'{k} = {v}\n' for k, v in eps.items()) + '\n'
        for group, eps in entry_points.items()))


def install_example(target: Path) -> Path:
    """Install examples/rov_lowpass_observer into ``target`` (a sys.path entry); return it."""
    project = tomllib.loads((EXAMPLE / 'pyproject.toml').read_text())['project']
    for package in ('rov_lowpass_observer',):
        shutil.copytree(EXAMPLE / package, target / package,
                        ignore=shutil.ignore_patterns('__pycache__'))
    _dist_info(target, project['name'], project['version'], project['entry-points'])
    return target


FAULTY = '''
"""Plugins that fail in every way a user's can."""

import math

import numpy as np

from rov_depth_control.core.estimator_base import Estimator
from rov_depth_control.core.law import FeedbackLinearization
from rov_depth_control.core.plugins import Parameter


class ClaimsCompiled(Estimator):
    kind = 'claims_compiled'
    COMPILED = True  # but its step calls numpy: it flies the numpy engine
    n_weights = 0

    def step(self, inp):
        return np.where(np.isfinite(inp.z), inp.z * 0.0, 0.0)


class Raises(Estimator):
    kind = 'raises_after'
    OWN_PARAMETERS = ('raise_after',)
    NEW_PARAMETERS = (Parameter('raise_after', 'int', 3, 'steps before it raises [-]', 0, 100),)

    def __init__(self, values, batch=None):
        self.after = values['raise_after']
        self.calls = 0
        super().__init__(values, batch)

    def step(self, inp):
        self.calls += 1
        if self.calls > self.after:
            raise ZeroDivisionError('the estimate divided by zero')
        return 0.0 if self.batch is None else inp.z * 0.0


class Nan(Estimator):
    kind = 'nan_estimate'

    def step(self, inp):
        return math.nan if self.batch is None else inp.z * math.nan


class BadDefault(Estimator):
    kind = 'bad_default'
    NEW_PARAMETERS = (Parameter('bad_gain', 'float', -1.0, 'a gain [-]', 0.0, 10.0),)


class ReadsUnknown(Estimator):
    kind = 'reads_unknown'
    OWN_PARAMETERS = ('no_such_parameter',)


class Perceptron(Estimator):
    kind = 'perceptron'


class WrongKind(Estimator):
    kind = 'something_else'


class RefusesValues(Estimator):
    kind = 'refuses_values'

    def __init__(self, values, batch=None):
        raise ValueError('this vehicle is too heavy for me')


class RaisingLaw(FeedbackLinearization):
    name = 'raising_law'

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        raise RuntimeError('the law gave up')
'''
FAULTY_ESTIMATORS = {
    'raises_after': 'faulty_plugins:Raises', 'nan_estimate': 'faulty_plugins:Nan',
    'bad_default': 'faulty_plugins:BadDefault', 'reads_unknown': 'faulty_plugins:ReadsUnknown',
    'perceptron': 'faulty_plugins:Perceptron', 'wrong_kind': 'faulty_plugins:WrongKind',
    'refuses_values': 'faulty_plugins:RefusesValues',
    'claims_compiled': 'faulty_plugins:ClaimsCompiled',
    'not_importable': 'no_such_module:Estimator', 'not_a_class': 'faulty_plugins:math',
}


def install_faulty(target: Path) -> Path:
    """Install the distribution rov-faulty-plugins 0.0.1 into ``target``; return it."""
    target.mkdir(parents=True, exist_ok=True)
    (target / 'faulty_plugins.py').write_text(FAULTY.lstrip())
    _dist_info(target, 'rov-faulty-plugins', '0.0.1', {
        plugins.ESTIMATOR_GROUP: FAULTY_ESTIMATORS,
        plugins.LAW_GROUP: {'raising_law': 'faulty_plugins:RaisingLaw'}})
    return target


@contextlib.contextmanager
def on_path(*dirs: Path):
    """Put ``dirs`` on sys.path and read the plugins; afterwards the built-ins alone again."""
    sys.path[:0] = [str(d) for d in dirs]
    try:
        yield plugins.refresh()
    finally:
        for d in dirs:
            sys.path.remove(str(d))
        for name in [m for m in sys.modules
                     if m.split('.')[0] in ('rov_lowpass_observer', 'faulty_plugins')]:
            del sys.modules[name]
        plugins.refresh()


def env(*dirs: Path) -> dict:
    """Return os.environ with ``dirs`` first on PYTHONPATH: a subprocess finds the plugins."""
    path = [str(d) for d in dirs] + [p for p in [os.environ.get('PYTHONPATH')] if p]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(path))
